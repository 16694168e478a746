"""The Blender add-on for real: the zip built by Blender's extension tool, installed into
bpy 5.0.1 with Blender's installer, its operators run (layered actions); and the batch script
through Debian's Blender 3.4.1 (`blender -b`, legacy action.fcurves) and under the bpy module."""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from posegen.exporters.bvh import reader as bvh
from posegen.exporters.gltf.reader import read_glb
from posegen.exporters.gltf.writer import animation_names

from posegen import pipeline
from posegen_core import Generator
from posegen_core.geometry.skeleton import JOINT_NAMES, PARENTS
from posegen_core.motion import retarget

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(zip path, staged add-on folder) built by tools/build_addon.py."""
    tmp = tmp_path_factory.mktemp("addon")
    r = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "build_addon.py"), "--out", str(tmp / "dist"),
                        "--stage", str(tmp / "stage")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Success parsing TOML" in r.stdout  # blender_ext.py validate
    return r.stdout.strip().splitlines()[-1], str(tmp / "stage" / "posegen")


@pytest.fixture(scope="module")
def legacy_zip(built):
    path = built[0][:-len(".zip")] + "-legacy.zip"
    assert os.path.isfile(path)
    return path


def test_legacy_zip_installs_with_blender_341s_add_on_installer(legacy_zip, tmp_path):
    """Debian's Blender 3.4.1 (legacy add-ons, action.fcurves): Preferences' installer takes the
    legacy zip, the add-on enables under its module name posegen and generates a rig."""
    blender = shutil.which("blender")
    if blender is None:
        pytest.fail("Debian's blender is missing: run `make install` (apt-get install blender python3-numpy)")
    env = {**os.environ, "BLENDER_USER_SCRIPTS": str(tmp_path / "scripts"), "BLENDER_USER_CONFIG": str(tmp_path / "config")}
    r = subprocess.run([blender, "-b", "--factory-startup", "-P", os.path.join(ROOT, "tests", "tools", "blender_legacy_install.py"),
                        "--", legacy_zip, str(tmp_path)], capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    rep = json.loads(next(line for line in r.stdout.splitlines() if line.startswith("REPORT"))[len("REPORT"):])
    assert "Blender 3.4" in r.stdout
    assert rep["install"] == ["FINISHED"] and rep["enable"] == ["FINISHED"], rep
    assert {"generate", "export_bvh", "export_glb", "export_guides", "interpolate"} <= set(rep["operators"])
    assert rep["generate"] == ["FINISHED"] and rep["rigs"] == 1 and rep["bones"] == 24


def test_generate_clicked_in_the_gui_shows_progress_and_esc_cancels_cleanly(legacy_zip, tmp_path):
    """Debian's Blender 3.4.1 with its GUI (Xvfb, simulated events): Generate of 6 bodied rigs
    of 200 frames runs modal, a rig per tick; Esc after two rigs removes them and puts the
    scene's rate and range back; run again it finishes and the redo panel (F9) holds the
    settings it ran with. Motion file on character onto Rigify's generated rig runs modal the
    same way: Esc once it solves adds nothing, run again it keys the file's 61 frames."""
    blender, xvfb = shutil.which("blender"), shutil.which("xvfb-run")
    if blender is None or xvfb is None:
        pytest.fail("Debian's blender or xvfb-run is missing: run `make install` (apt-get install blender xvfb xauth)")
    env = {**os.environ, "BLENDER_USER_SCRIPTS": str(tmp_path / "scripts"), "BLENDER_USER_CONFIG": str(tmp_path / "config")}
    empty = tmp_path / "empty.blend"  # opening a file skips the splash screen
    subprocess.run([blender, "-b", "--factory-startup", "--python-expr",
                    f"import bpy; bpy.ops.wm.save_as_mainfile(filepath={str(empty)!r})"], check=True, capture_output=True, env=env)
    r = subprocess.run([xvfb, "-a", "-s", "-screen 0 1280x800x24", blender, "--factory-startup", "--enable-event-simulate",
                        str(empty), "-P", os.path.join(ROOT, "tests", "tools", "blender_modal_check.py"), "--", legacy_zip,
                        str(tmp_path)], capture_output=True, text=True, timeout=300, env=env)
    lines = [line for line in r.stdout.splitlines() if line.startswith("REPORT")]
    assert lines, r.stdout[-3000:] + r.stderr[-3000:]
    rep = json.loads(lines[0][len("REPORT"):])
    assert rep["invoke"] == rep["invoke_again"] == ["RUNNING_MODAL"]
    assert 2 <= rep["rigs_at_cancel"] < 6 and rep["rigs_seen"] == sorted(rep["rigs_seen"])  # rigs came one by one
    assert rep["after_cancel"] == {"rigs": 0, "objects": 0, "actions": 0, "fps": 24.0, "frame_end": 100}
    assert rep["finished"] == {"rigs": 6, "fps": 20.0, "frame_end": 200,
                               "redo": {"seed": 1, "frames": 200, "count": 6, "foot_lock": True}}
    # Motion file on character onto Rigify's generated rig (the FAIR jump, 61 frames): modal,
    # cancelled once it solves, then to the end.
    assert rep["file_invoke"] == rep["file_invoke_again"] == ["RUNNING_MODAL"]
    assert rep["file_after_cancel"] == {"actions_added": 0, "action": None, "thigh_rotation": [1.0, 0.0, 0.0, 0.0]}
    assert rep["file_finished"]["action"] == "fair_jumping_excerpt (PoseGen)" and rep["file_finished"]["frame_range"][1] - \
        rep["file_finished"]["frame_range"][0] == 60


def _run_check(script: str, zip_path: str, tmp, debian_blender: bool = False) -> tuple[dict, object]:
    """Run one of tests/tools' bpy scripts on the built zip, installed into a fresh user folder:
    in bpy 5.0.1 with Blender's extension installer, or (debian_blender) the legacy zip in
    Debian's Blender 3.4.1 with its add-on installer; its REPORT and its output folder."""
    out = tmp / "out"
    out.mkdir()
    path = os.path.join(ROOT, "tests", "tools", script)
    if debian_blender:
        blender = shutil.which("blender")
        if blender is None:
            pytest.fail("Debian's blender is missing: run `make install` (apt-get install blender python3-numpy)")
        legacy = zip_path[:-len(".zip")] + "-legacy.zip"
        command = [blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", path, "--", legacy, str(out)]
        env = {**os.environ, "BLENDER_USER_SCRIPTS": str(tmp / "scripts"), "BLENDER_USER_CONFIG": str(tmp / "config")}
    else:
        command = [sys.executable, path, zip_path, str(out)]
        env = {**os.environ, "BLENDER_USER_RESOURCES": str(tmp / "user")}
    r = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=str(tmp))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return json.loads(next(line for line in r.stdout.splitlines() if line.startswith("REPORT"))[len("REPORT"):]), out


@pytest.fixture(scope="module")
def addon_run(built, tmp_path_factory):
    """(report, output folder, expected Motions) of one run of tests/tools/blender_addon_check.py:
    the zip installed into bpy 5.0.1, its operators driven."""
    rep, out = _run_check("blender_addon_check.py", built[0], tmp_path_factory.mktemp("addon-run"))
    return rep, out, Generator.load().generate("walk", n=2, frames=30, seed=4)


def test_extension_installs_and_enables_in_bpy(addon_run):
    rep, _, _ = addon_run
    assert rep["enabled"] and {"generate", "interpolate", "timeline", "export_bvh", "export_glb", "export_guides"} <= set(rep["operators"])
    assert rep["export_menu"] and rep["default_action"] == "walk"


def test_generated_rigs_follow_the_generator(addon_run):
    """Two rigs side by side from the 3D cursor, in the active collection, whose joints follow
    the Generator's motions (same seed) exactly, keyed from the scene's start frame."""
    rep, _, expected = addon_run
    assert rep["generate"] == [True, ""] and len(rep["rigs"]) == 2 and len(rep["meshes"]) == 2
    assert rep["rig_collections"] == ["Characters"]
    assert rep["scene_fps"] == expected[0].fps and rep["frame_range"] == [1, 30]
    for i, name in enumerate(sorted(rep["rig_joints"])):
        rig = rep["rig_joints"][name]
        joints = np.asarray(rig["frames"])[:, [rig["names"].index(n) for n in JOINT_NAMES]]
        assert rig["location"] == pytest.approx([2.0 + 1.0 * i, 3.0, 0.0])
        joints -= np.array([2.0 + 1.0 * i, 0.0, -3.0])  # the cursor, Z-up (x, y) -> Y-up (x, -z)
        assert np.abs(joints - expected[i].joints).max() < 1e-4, name
    assert sorted(rep["bone_names"]) == sorted(JOINT_NAMES)
    assert all(rep["parents"][n] == (JOINT_NAMES[PARENTS[j]] if j else None) for j, n in enumerate(JOINT_NAMES))


def test_bones_run_from_joint_to_joint(addon_run):
    """Each bone's tail is its child joint (the spine's for the pelvis and spine3), so the
    skeleton reads in Pose mode; the joints above still follow the Generator exactly."""
    from posegen_core.geometry.skeleton import BONE_CHILD

    rep, _, _ = addon_run
    for j, child in BONE_CHILD.items():
        tail, head = np.asarray(rep["bone_tails"][JOINT_NAMES[j]]), np.asarray(rep["bone_heads"][JOINT_NAMES[child]])
        assert np.abs(tail - head).max() < 1e-5, JOINT_NAMES[j]


def test_export_operators_write_the_command_lines_files(addon_run):
    rep, out, expected = addon_run
    assert rep["export_bvh"] == [True, ""] and rep["export_glb"] == [True, ""] and rep["export_bvh_cm_mixamo"] == [True, ""]
    clip = bvh.read(str(out / "ours.bvh"))
    assert np.abs(clip.world_positions[:, [clip.index(n) for n in JOINT_NAMES]] - expected[0].joints).max() < 1e-4
    cm = bvh.read(str(out / "ours_cm.bvh"))
    assert cm.names[0] == "mixamorig:Hips" and tuple(cm.channels[0][3:]) == ("Xrotation", "Yrotation", "Zrotation")
    assert np.abs(cm.world_positions[:, 0] / 100 - expected[0].joints[:, 0]).max() < 1e-4
    assert np.abs(read_glb(str(out / "ours.glb"))[0].joints - expected[0].joints).max() < 1e-4
    ok, message = rep["export_relative_unsaved"]
    assert not ok and "not saved yet" in message


def test_pose_guides_from_the_scene_camera_match_blenders_projection(addon_run):
    """The guide keypoint of the left knee lands where Blender's own camera projection puts
    the bone (lens, shift, rotation of the scene camera), within 0.5 px."""
    rep, out, _ = addon_run
    assert rep["export_guides"] == [True, ""]
    assert rep["export_guides_no_camera"] == [True, ""] and rep["guides_fitted_frames"] == 30  # no camera: a fitted one
    assert {"camera.json", "coco18", "body25", "dwpose", "mask"} <= set(rep["guides_files"])
    frame = json.load(open(out / "guides" / "body25" / "frame_000005_keypoints.json"))
    kp = np.asarray(frame["people"][0]["pose_keypoints_2d"]).reshape(25, 3)
    from posegen.exporters.guides.openpose import LAYOUTS

    knee = kp[LAYOUTS["body25"].index("left_knee")]
    assert knee[2] == 1 and np.abs(knee[:2] - rep["blender_knee_pixel"]).max() < 0.5, (knee, rep["blender_knee_pixel"])
    assert json.load(open(out / "guides" / "camera.json"))["mode"] == "given"


def test_blenders_own_exporters_take_the_rig_and_reimport_the_pose(addon_run):
    rep, _, expected = addon_run
    assert rep["blender_files"] == ["blender.bvh", "blender.glb"]
    rig0 = rep["rig_joints"][sorted(rep["rig_joints"])[0]]
    frame10 = np.asarray(rig0["frames"][10]) - np.array([2.0, 0.0, -3.0])
    assert rep["reimport_bvh_bones"] == rep["reimport_glb_bones"] == 24
    assert np.abs(np.asarray(rep["reimport_bvh_frames"][10]) - frame10).max() < 1e-4  # Blender's BVH leaves the placement out
    glb = np.asarray(rep["reimport_glb"])[[rep["reimport_glb_names"].index(n) for n in rig0["names"]]]
    # glTF keeps scene time: the import's frame 10 is the rig's scene frame 10 (its 10th key, index 9).
    assert np.abs(glb - np.asarray(rig0["frames"][9])).max() < 1e-4


def test_read_glb_takes_blenders_own_glb_export(addon_run):
    """Blender writes scale channels and bone rest rotations, and every action of the file (the
    selected rig's first): read_glb follows them to the rig's motion."""
    rep, out, expected = addon_run
    motions = read_glb(str(out / "blender.glb"))
    motion = next(m for m in motions if m.metadata["animation"] == "walk")
    assert motion.num_frames == expected[0].num_frames and motion.fps == pytest.approx(expected[0].fps, rel=1e-3)
    assert np.abs(motion.joints - motion.joints[0, 0] - (expected[0].joints - expected[0].joints[0, 0])).max() < 1e-3


def test_bad_input_gives_a_message_and_changes_nothing(addon_run):
    rep, _, _ = addon_run
    assert rep["export_non_rig"][0] is False and "'not a rig' is not an armature" in rep["export_non_rig"][1]
    assert rep["generate_on_non_rig"][0] is False and "not a PoseGen rig" in rep["generate_on_non_rig"][1]
    assert rep["export_missing_folder"][0] is False and "does not exist" in rep["export_missing_folder"][1]
    assert rep["generate_failing"][0] is False and "body mesh failed" in rep["generate_failing"][1]
    assert rep["fps_after_failure"] == 25.0 and rep["objects_unchanged"]
    assert rep["no_stray_files"] == ["blender.bvh", "blender.glb", "guides", "guides_fitted", "ours.bvh", "ours.glb", "ours_cm.bvh"]


def test_generate_keeps_the_scene_rate_and_keys_whole_frames(addon_run):
    """At the scene's 25 fps (kept): a 40-frame walk at the model's 20 fps becomes 49 keys,
    one per whole frame, whose poses are the foot-locked motion resampled to 25 fps."""
    from posegen_core.motion.footlock import foot_lock

    rep, _, _ = addon_run
    assert rep["generate_scene_fps"] == [True, ""] and rep["scene_fps_kept"] == 25.0
    keys = rep["scene_fps_keys"]
    assert keys == [float(k) for k in range(1, len(keys) + 1)]
    want = foot_lock(Generator.load().generate("walk", frames=40, seed=4)[0]).resampled(25.0)
    assert len(keys) == want.num_frames == 49
    rig = np.asarray(rep["scene_fps_joints"])
    names = rep["rig_joints"][sorted(rep["rig_joints"])[0]]["names"]
    rig = rig[:, [names.index(n) for n in JOINT_NAMES]] - np.array([2.0, 0.0, -3.0])
    assert np.abs(rig - want.joints).max() < 1e-4


def test_new_action_on_a_rig_keeps_the_earlier_one(addon_run):
    rep, _, _ = addon_run
    assert rep["generate_on_rig"] == [True, ""] and rep["actions_added"] == 1
    assert rep["frame_end_after_longer"] == 99  # 80 frames at the model's 20 fps are 99 at the scene's 25
    (track,) = rep["nla"]
    assert track[1] is True and track[2] == ["walk"]  # muted, holding the earlier action
    assert rep["earlier_action_after_reload"]


def test_interpolation_and_timeline(addon_run):
    rep, _, _ = addon_run
    assert rep["interpolate"] == [True, ""] and rep["interpolate_rigs"] == 3
    assert rep["timeline"] == [True, ""] and rep["timeline_frames"] == 45
    assert rep["generate_with_properties"] == [True, ""] and rep["generated_with_properties"] == [2, 12]


def test_a_curve_in_the_scene_is_the_path_and_the_next_motion_starts_from_the_current_pose(addon_run):
    """Generate with a curve object as the path: the pelvis follows the curve as Blender places it
    (object moved 1 m along X) from its first point to its last; then, the walker selected at
    frame 20, Start from current pose begins a run in exactly that pose, where it stands."""
    rep = addon_run[0]
    assert rep["generate_on_path"] == [True, ""]
    pelvis = np.asarray(rep["path_pelvis"])  # Y-up world: the curve's (x, y) are (x, -z) here
    corner = np.array([[1.0, 0.0], [1.0, -3.0], [4.0, -3.0]])
    dense = np.concatenate([np.linspace(corner[i], corner[i + 1], 300) for i in range(2)])
    distance = np.linalg.norm(pelvis[:, None, [0, 2]] - dense[None], axis=-1).min(axis=1)
    assert distance.mean() < 0.05 and distance.max() < 0.15, (distance.mean(), distance.max())
    assert np.linalg.norm(pelvis[0, [0, 2]] - corner[0]) < 0.1 and np.linalg.norm(pelvis[-1, [0, 2]] - corner[-1]) < 0.1
    assert rep["generate_from_current"] == [True, ""]
    assert np.abs(np.asarray(rep["from_current_first"]) - np.asarray(rep["pose_at_20"])).max() < 1e-4


def test_root_motion_on_the_rig_is_a_root_bone_under_the_pelvis(addon_run):
    """Root motion in the panel: the rig gets a root bone the pelvis hangs from, on the floor
    under the pelvis every frame; the rig's pelvis walks the same path as without it, and its
    GLB export (read back by PoseGen) holds the root node."""
    rep, out, _ = addon_run
    assert rep["generate_root_motion"] == [True, ""] and rep["root_bones"] == ["root", "pelvis"]
    pelvis, heads = np.asarray(rep["root_pelvis"]), np.asarray(rep["root_heads"]) @ Y_UP_TO_Z_UP
    assert np.abs(pelvis - np.asarray(rep["path_pelvis"])).max() < 1e-4
    assert np.abs(heads[:, 1]).max() < 1e-6 and np.abs(heads[:, [0, 2]] - pelvis[:, [0, 2]]).max() < 1e-4
    assert rep["root_motion_read_back"] and rep["root_export_glb"] == [True, ""]
    (motion,) = read_glb(os.path.join(out, "rooted.glb"))
    assert np.abs(motion.joints[:, 0] - pelvis).max() < 1e-4


def test_fill_between_keys_walks_from_one_keyed_pose_into_the_next(addon_run):
    """Fill between keys on a rig whose keys between frames 10 and 40 were deleted: the keys
    outside stay as they were (frames 5, 10, 40, 45 unchanged), every frame between is keyed,
    nothing jumps at either key, the earlier action is kept on a muted NLA track."""
    rep = addon_run[0]
    assert rep["fill"] == [True, ""], rep["fill"]
    for frame, joints in rep["fill_before"].items():
        assert np.abs(np.asarray(rep["fill_after"][frame]) - np.asarray(joints)).max() < 1e-4, frame
    assert set(range(10, 41)) <= set(rep["fill_keyed"])
    joints = np.asarray(rep["fill_frames"])
    speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=1) * 20.0  # the scene runs at the model's 20 fps
    assert speed.max() < 5.0, speed.max()  # the data's 99th percentile of joint speed is 4.2-4.7 m/s
    assert rep["fill_nla"] and all(rep["fill_nla"])


def test_key_every_n_frames_keys_fewer_frames_and_says_what_it_costs(addon_run):
    """Key every 4 frames: keys on frames 1, 5, ... and the last, Bezier between; the message
    gives the bones' largest stray from every frame's pose, and the rig, as Blender evaluates
    it (and as it reads back for export: all 40 frames), stays within it of the motion."""
    import re

    rep = addon_run[0]
    keys = rep["thinned_keys"]
    assert keys[:3] == [1, 5, 9] and keys[-1] == 40 and len(keys) == 11
    found = re.search(r"keys every 4 frames: bones within ([\d.]+) degrees and ([\d.]+) cm", rep["thinned_message"])
    assert found, rep["thinned_message"]
    assert 0.0 < float(found[1]) < 30.0 and rep["thinned_frames"] == 40  # 20 fps keyed at 5 per second: a wrist strays
    (motion,) = pipeline.generate(pipeline.Request.make(action="walk", frames=40, seed=0, foot_lock=False))
    order = [rep["thinned_names"].index(n) for n in JOINT_NAMES]  # the rig's bones are in depth-first order
    joints = np.asarray(rep["thinned_joints"])[:, order] - np.asarray(rep["thinned_location"])
    error = np.linalg.norm(joints - motion.joints, axis=-1)
    assert error[::4].max() < 1e-4 and 1e-4 < error.max() < 0.15, error.max()  # exact on the keys, within cm between


def test_cli_batch_and_panel_take_the_same_declared_options(addon_run):
    """Each generation option is declared once (posegen.options): the CLI's flags, the batch
    script's flags, the panel's settings and the sampling operators' properties all hold it,
    with the one default (Blender shows an unset number as 0, an unset file as "")."""
    from posegen import options
    from posegen.cli import build_parser

    rep = addon_run[0]["option_defaults"]
    sys.path.insert(0, os.path.join(ROOT, "blender_addon"))
    try:
        import batch
    finally:
        sys.path.pop(0)
    batch_args = batch.parse_args(["--out", "x"])
    cli = build_parser()
    for command, declared, operators in (("generate", options.GENERATE, ("generate",)),
                                         ("timeline", options.TIMELINE, ("timeline", "generate_on_character"))):
        extra = ["--segment", "walk:10"] if command == "timeline" else []
        cli_args = cli.parse_args([command, *extra])
        for o in declared:
            assert getattr(cli_args, o.name) == o.default, (command, o.name)
            if command == "generate":
                assert getattr(batch_args, o.name) == o.default, o.name
            if o.name in ("action", "style", "path"):  # the model's enums and a curve object in Blender
                continue
            for holder in ("settings",) + operators:
                got = rep[holder][o.name]
                assert got == pytest.approx(o.blender_default) if o.kind == "float" else got == o.blender_default, (holder, o.name)
    assert options.option("foot_lock").default is True and rep["settings"]["foot_lock"] is True
    for o in options.EXPORT:  # the file options: the command line's and the batch script's flags
        for args in (cli.parse_args(["convert", "a.npz", "b.bvh"]), batch_args):
            assert getattr(args, o.name) == o.default, o.name


def _check_batch_output(out, count, frames):
    names = sorted(os.listdir(out))
    assert names == ["walk.blend", "walk.glb", "walk.manifest.json"] + [f"walk_{i:03d}.bvh" for i in range(count)]
    with open(os.path.join(out, "walk.manifest.json")) as f:  # written last: Blender's .blend in it too
        assert sorted(json.load(f)["files"]) == [n for n in names if n != "walk.manifest.json"]
    # The batch generates through the pipeline with the declared defaults (foot lock on).
    expected = pipeline.generate(pipeline.Request.make(action="walk", count=count, frames=frames, seed=2))
    motions = read_glb(os.path.join(out, "walk.glb"))
    # as the CLI names them: the action and the style each drew, numbered
    assert [m.metadata["animation"] for m in motions] == animation_names(expected)
    assert animation_names(expected) == ["_".join(x for x in ("walk", m.style) if x) + f"_{i:03d}" for i, m in enumerate(expected)]
    for m, e in zip(motions, expected):
        assert np.abs(m.joints - e.joints).max() < 1e-4
    clip = bvh.read(os.path.join(out, f"walk_{count - 1:03d}.bvh"))
    assert np.abs(clip.world_positions[:, [clip.index(n) for n in JOINT_NAMES]] - expected[-1].joints).max() < 1e-4


def test_batch_runs_in_debian_blender_341_on_the_legacy_api(built, tmp_path):
    blender = shutil.which("blender")
    if blender is None:
        pytest.fail("Debian's blender is missing: run `make install` (apt-get install blender python3-numpy)")
    _, staged = built
    out = tmp_path / "out"
    flags = ["--action", "walk", "--count", "3", "--frames", "24", "--seed", "2", "--body", "--format", "glb,bvh,blend"]
    r = subprocess.run([blender, "-b", "--factory-startup", "-P", os.path.join(staged, "batch.py"), "--", *flags, "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "Blender 3.4" in r.stdout and "[posegen] done" in r.stdout
    _check_batch_output(str(out), 3, 24)
    r = subprocess.run([blender, "-b", "--factory-startup", "-P", os.path.join(staged, "batch.py"), "--",
                        "--action", "fly", "--out", str(tmp_path / "bad")], capture_output=True, text=True, timeout=600)
    assert r.returncode != 0 and "unknown action 'fly'" in r.stderr and "Traceback" not in r.stderr + r.stdout


def test_batch_under_the_bpy_module_with_the_same_flags(tmp_path):
    out = tmp_path / "out"
    flags = ["--action", "walk", "--count", "2", "--frames", "24", "--seed", "2", "--format", "glb,bvh,blend"]
    r = subprocess.run([sys.executable, os.path.join(ROOT, "blender_addon", "batch.py"), *flags, "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Blender 5.0" in r.stdout
    _check_batch_output(str(out), 2, 24)
    for bad, message in ((["--frames", "0"], "frames must be"), (["--format", "fbz"], "unknown format"),
                         (["--out", str(out / "walk.glb")], "")):
        r = subprocess.run([sys.executable, os.path.join(ROOT, "blender_addon", "batch.py"), "--action", "walk", "--out",
                            str(tmp_path / "bad"), *bad], capture_output=True, text=True, timeout=600)
        assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, (bad, r.stderr)


def test_blenders_own_z_up_bvh_reads_back_upright(addon_run):
    """Blender's BVH exporter writes Blender's Z-up axes: read with no option, the file comes
    back upright and on the rig's motion (which starts at the origin facing +Z)."""
    from posegen_core.motion import retarget

    _, out, expected = addon_run
    motion = retarget.to_smpl24(bvh.read(str(out / "blender.bvh")))
    assert motion.metadata["retarget"]["up"] == "z" and motion.metadata["retarget"]["scale"] == 1.0
    want = retarget.canonical_facing(expected[0].joints)
    assert np.abs(motion.joints - want).max() < 1e-3


def test_batch_writes_pose_guides_with_the_command_lines_flags(tmp_path):
    out = tmp_path / "out"
    flags = ["--action", "run", "--frames", "16", "--format", "openpose", "--foot-lock", "--guide-size", "256x384",
             "--guide-maps", "mask", "--guide-video", "--guide-camera", "follow"]
    r = subprocess.run([sys.executable, os.path.join(ROOT, "blender_addon", "batch.py"), *flags, "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    folder = out / "run_000_openpose"
    assert sorted(os.listdir(folder)) == ["body25", "camera.json", "coco18", "dwpose", "dwpose.mp4", "mask"]
    assert len(os.listdir(folder / "dwpose")) == len(os.listdir(folder / "mask")) == 16
    assert json.load(open(folder / "camera.json"))["mode"] == "follow"
    r = subprocess.run([sys.executable, os.path.join(ROOT, "blender_addon", "batch.py"), "--action", "run", "--format",
                        "openpose", "--guide-size", "255x384", "--guide-video", "--out", str(tmp_path / "bad")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and "even image sides" in r.stderr and "Traceback" not in r.stderr


@pytest.fixture(scope="module", params=["bpy-5.0.1", "blender-3.4.1"])
def character_run(built, tmp_path_factory, request):
    """The report of tests/tools/blender_character_check.py: generated walks retargeted onto
    Rigify's human metarig, the rig Rigify generates from it, and a Mixamo-named FBX-style
    armature through the installed zip, in bpy 5.0.1 (layered actions) and in Debian's Blender
    3.4.1 (its own Rigify, legacy action.fcurves)."""
    return _run_check("blender_character_check.py", built[0], tmp_path_factory.mktemp("characters"),
                      debian_blender=request.param == "blender-3.4.1")


Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _worst_bone_direction_error(motion, heads, tails, names, bone_map) -> float:
    """Degrees: the largest angle between a mapped bone (head to tail, Blender's world) and its
    SMPL joint's bone in the motion (to its child; the pelvis to spine1, spine3 to the neck)."""
    worst = 0.0
    for j, bone in bone_map.items():
        child = {"pelvis": "spine1", "spine3": "neck"}.get(j) or next(
            (c for c in JOINT_NAMES if PARENTS[JOINT_NAMES.index(c)] == JOINT_NAMES.index(j)), None)
        if child is None or (j == "spine3" and "spine3" not in bone_map):
            continue
        source = (motion.joints[:, JOINT_NAMES.index(child)] - motion.joints[:, JOINT_NAMES.index(j)]) @ Y_UP_TO_Z_UP.T
        b = names.index(bone)
        target = tails[:, b] - heads[:, b]
        cos = np.sum(source * target, -1) / np.linalg.norm(source, axis=-1) / np.linalg.norm(target, axis=-1)
        worst = max(worst, float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max()))
    return worst


@pytest.mark.parametrize("which", ["rigify", "mixamo"])
def test_generated_walk_retargets_onto_characters(character_run, which):
    """On the 159-bone metarig and the Mixamo-named armature (A-pose, random rolls, cm bones in
    a 0.01-scaled object turned 90 degrees): every mapped bone points where its SMPL joint's
    bone points in the generated walk (the goal: within 10 degrees; measured: under 0.01), the
    posed bones are where posegen_core.motion.character puts them, and the feet step and travel."""
    from posegen.train import metrics

    from posegen_core.motion.character import Skeleton, posed_heads, retarget_motion

    run = character_run[0]
    rep = run[which]
    assert run[f"{which}_generate"] == [True, ""]
    motion = Generator.load().generate("walk", frames=40, seed=3)[0]
    names, heads, tails = rep["pose_bones"], np.asarray(rep["heads"]), np.asarray(rep["tails"])
    bone_map = rep["bone_map"]
    assert len(bone_map) >= 22 and bone_map["left_knee"] in names
    assert _worst_bone_direction_error(motion, heads, tails, names, bone_map) < 0.01
    sk = rep["skeleton"]
    skeleton = Skeleton(tuple(sk["names"]), np.asarray(sk["parents"]), np.asarray(sk["heads"]), np.asarray(sk["tails"]),
                        np.asarray(sk["rest"]))
    world = np.asarray(rep["matrix_world"])
    quats, location = retarget_motion(motion, skeleton, bone_map)  # on the character's own axes, whatever its object
    predicted = posed_heads(skeleton, quats, location, skeleton.index(bone_map["pelvis"]))
    in_world = predicted @ world[:3, :3].T + world[:3, 3]
    order = [skeleton.names.index(n) for n in names]
    assert np.abs(in_world[:, order] - heads).max() < 1e-4
    ankles = np.stack([heads[:, names.index(bone_map[f"{side}_ankle"])] for side in ("left", "right")], 1)
    travel = np.linalg.norm(ankles[-1, :, :2] - ankles[0, :, :2], axis=-1)
    assert (travel > 1.0).all(), travel  # both feet travel over a metre in 2 s
    assert metrics.count_swings(np.linalg.norm(ankles[:, 0] - ankles[:, 1], axis=-1)[None], 0.05)[0] >= 2


def test_a_motion_file_keys_onto_a_character(character_run):
    """Motion file on character (from File > Import's operator): CMU's walk (BVH from the wild, 120 fps) keyed on the
    Mixamo-named character through the same retargeting (every mapped bone within 0.01
    degrees of the file's, read as `posegen convert` reads it), the scene at the file's rate;
    a file that is not a motion is refused by name and changes nothing."""
    from posegen.formats import read_motions

    rep = character_run[0]
    assert rep["file_on_character"] == [True, ""]
    run = rep["file_character"]
    (motion,) = read_motions(os.path.join(ROOT, "tests", "data", "wild", "cmu_07_01_walk_excerpt.bvh"))
    assert motion.fps == pytest.approx(120.0, abs=0.01) and run["fps"] == pytest.approx(motion.fps, rel=1e-6)
    assert motion.num_frames == 25 and run["action"].startswith("cmu_07_01_walk_excerpt")
    worst = _worst_bone_direction_error(motion, np.asarray(run["heads"]), np.asarray(run["tails"]), run["pose_bones"],
                                        run["bone_map"])
    assert worst < 0.01, worst
    ok, message = rep["bad_file_on_character"]
    assert not ok and "SOURCE.md: unknown file type '.md'" in message and rep["bad_file_unchanged"]
    ok, message = rep["no_file_on_character"]
    assert not ok and "choose a motion file first" in message


def test_mixamo_joints_land_on_the_generated_walk(character_run):
    """The Mixamo-named character has the generator's proportions in an A-pose: its bone
    heads land on the generated walk's joints (the goal: within 2 cm at the limbs' ends), the
    whole body only lowered frame by frame to where its feet stand: the walk's toe joints stand
    3-4 cm above its floor (and it floats a little), this character's at its floor (0-7 cm)."""
    rep = character_run[0]["mixamo"]
    motion = Generator.load().generate("walk", frames=40, seed=3)[0]
    heads = np.asarray(rep["heads"])
    names = rep["pose_bones"]
    want = motion.joints @ Y_UP_TO_Z_UP.T  # the object's 90-degree turn makes its Y-up bones Z-up
    got = np.stack([heads[:, names.index(rep["bone_map"][j])] for j in JOINT_NAMES], 1)
    shift = np.median(got[..., 2] - want[..., 2], axis=1)
    assert (shift < 0.0).all() and shift.min() > -0.08, shift
    got[..., 2] -= shift[:, None]
    ends = [JOINT_NAMES.index(f"{side}_{part}") for side in ("left", "right") for part in ("wrist", "hand", "ankle", "foot")]
    error = np.linalg.norm(got - want, axis=-1)
    assert error[:, ends].max() < 0.02 and error.max() < 1e-3, error.max(0)


def test_an_armature_of_unknown_bone_names_is_mapped_by_hand_in_the_panel(character_run):
    """Bone names no map knows: Detect bone map says to map them by hand in the panel (no
    Python hint), Map by hand gives one empty row per SMPL joint, and once each row has its
    bone, Generate on character moves the armature exactly as the same armature with the names
    Detect knows."""
    rep = character_run[0]
    ok, message = rep["unknown_detect"]
    assert not ok and "map the bones by hand in the Character box" in message and "joint_map=" not in message
    assert rep["unknown_start"] == [True, ""] and rep["unknown_rows"] == list(JOINT_NAMES)
    assert rep["unknown_generate"] == [True, ""] and rep["known_generate"] == [True, ""]
    assert np.abs(np.asarray(rep["unknown_heads"]) - np.asarray(rep["known_heads"])).max() < 1e-4


def test_a_timeline_keys_on_a_character(character_run):
    """The Character box's Timeline: walk 30 frames then run 30, keyed on the Mixamo-named
    character as one action, whose hips walk, then run faster."""
    rep = character_run[0]
    assert rep["character_timeline"] == [True, ""] and rep["character_timeline_action"] == "walk+run (PoseGen)"
    hips = np.asarray(rep["character_timeline_hips"])  # Blender's Z-up world, the scene at the model's 20 fps
    speed = np.linalg.norm(np.diff(hips[:, :2], axis=0), axis=-1) * 20.0
    assert 0.5 < speed[5:25].mean() < speed[40:].mean(), (speed[5:25].mean(), speed[40:].mean())


def test_character_actions_are_kept_and_the_map_is_saved(character_run):
    rep = character_run[0]
    assert rep["metarig_bones"] == 159 and rep["rigify_detect"] == [True, ""]
    (track,) = rep["nla"]
    assert track[1] is True and track[2] == ["walk (PoseGen)"] and rep["rigify_second"] == [True, ""]
    ok, message = rep["bad_map"]
    assert not ok and "uses a bone for several joints: mixamorig:LeftUpLeg" in message and rep["actions_unchanged"]
    assert rep["map_after_reload"] == rep["rigify"]["bone_map"]


def test_a_characters_animation_exports_through_posegens_writers(character_run):
    """The Mixamo character's action (cm bones in a 0.01-scaled, turned object) through the
    export operators: the BVH's joints are the character's evaluated bone heads in metres,
    Y-up (its A-pose kept as the rest); the GLB reads back as the same motion; the guides hold
    one pose per frame; the VRM animation, in the T-pose, holds the same joints."""
    from posegen.exporters.bvh import reader as bvh
    from posegen.exporters.gltf.reader import read_glb

    rep, out = character_run
    assert rep["mixamo_export_bvh"] == rep["mixamo_export_glb"] == rep["mixamo_export_guides"] == [True, ""]
    heads, names, bone_map = np.asarray(rep["mixamo"]["heads"]), rep["mixamo"]["pose_bones"], rep["mixamo"]["bone_map"]
    want = np.stack([heads[:, names.index(bone_map[j])] for j in JOINT_NAMES], 1) @ Y_UP_TO_Z_UP  # Z-up -> Y-up
    clip = bvh.read(out / "mixamo.bvh")
    assert clip.num_frames == 40 and clip.names[0] == "mixamorig:Hips"
    got = clip.world_positions[:, [clip.index(f"mixamorig:{bone_map[j].split(':')[1]}") for j in JOINT_NAMES]] / 100.0
    assert np.abs(got - want).max() < 1e-4
    arm = clip.offsets[clip.index("mixamorig:LeftForeArm")]
    assert np.degrees(np.arctan2(-arm[1], arm[0])) == pytest.approx(45.0, abs=0.01)  # the A-pose's arm
    (motion,) = read_glb(str(out / "mixamo.glb"))
    assert np.abs(motion.joints - want).max() < 1e-4
    assert len(os.listdir(out / "mixamo_guides" / "coco18")) == 40
    # The VRM animation: fitted onto the T-pose from the A-pose, the same joints (facing +Z).
    assert rep["mixamo_export_vrma"] == [True, ""]
    (vrma,) = read_glb(str(out / "mixamo.vrma"))
    assert np.abs(vrma.joints[:, :22] - retarget.canonical_facing(want)[:, :22]).max() < 1e-3


def test_blenders_own_glb_exports_of_characters_read_as_they_stand(character_run):
    """Blender's own glTF exporter (each Blender's), as other tools' glbs come: the Mixamo-named
    character (its object turned and scaled 0.01, so on the armature's node) reads as its
    evaluated bone heads in Y-up metres; the keyed Rigify metarig (159 bones, no skin) is
    retargeted in glTF's metres to the same joints as Blender's BVH export of it read through
    PoseGen's BVH reader in metres (to 1e-4 m; measured: 3e-6): a BVH says no unit, and read
    with none it is scaled to SMPL's bone lengths (x0.80, the metarig's legs and spine being
    longer)."""
    from posegen.exporters.gltf.reader import read_glb

    from posegen.formats import read_motions

    rep, out = character_run
    heads, names, bone_map = np.asarray(rep["mixamo"]["heads"]), rep["mixamo"]["pose_bones"], rep["mixamo"]["bone_map"]
    want = np.stack([heads[:, names.index(bone_map[j])] for j in JOINT_NAMES], 1) @ Y_UP_TO_Z_UP  # Z-up -> Y-up
    # Blender 4.4+ writes every action of the file onto the armature: take the character's own.
    (motion,) = [m for m in read_glb(str(out / "mixamo_blender.glb")) if m.metadata["animation"] == rep["mixamo"]["action"]]
    assert motion.num_frames == 40 and np.abs(motion.joints - want).max() < 1e-4
    (walk,) = [m for m in read_glb(str(out / "metarig.glb")) if m.metadata["animation"] == rep["rigify"]["action"]]
    (from_bvh,) = read_motions(str(out / "metarig.bvh"), retarget.RetargetOptions(scale=1.0))
    assert walk.metadata["retarget"]["joint_map"]["left_knee"] == "shin.L" and walk.fps == from_bvh.fps == 20.0
    assert walk.num_frames == from_bvh.num_frames == 40 and np.abs(walk.joints - from_bvh.joints).max() < 1e-4
    assert walk.metadata["retarget"]["scale"] == 1.0
    assert read_motions(str(out / "metarig.bvh"))[0].metadata["retarget"]["scale"] == pytest.approx(0.80, abs=0.02)


def test_generated_walk_keys_rigifys_generated_rig_on_its_controls(character_run):
    """Rigify's generated rig (700+ bones, ORG- bones driven by constraints; each Blender's own
    Rigify): the walk
    is keyed on its FK, torso and spine-tweak controls with the limbs switched to FK, and the
    deforming bones follow: limbs as the generated walk's to 0.01 degrees (measured: under
    1e-3), the spine and neck, which Rigify bends between its tweaks, to 0.1 (measured: 0.03;
    19 at the neck before the chest's FK controls carried it); every mapped joint within 1 mm of
    where the metarig keyed with the same walk puts it (it was 14 cm at the head); the feet
    travel and step. A body the rig deforms is left out of the solve's evaluations and deforms
    again after it (and after a cancel)."""
    from posegen.train import metrics

    rep = character_run[0]
    assert rep["rigify_generated_detect"] == rep["rigify_generated_generate"] == [True, ""]
    # Cancelled part-way first, and left the rig as it was: once the controls of all 40 frames
    # were solved from the rig's mechanism, and part-way through the frame-by-frame fallback.
    assert rep["rigify_cancel_progress"] == [[40, 40]]
    assert rep["rigify_cancel_stepped_progress"] == [[i, 40] for i in range(1, 6)]
    assert rep["rigify_cancelled"] == {"actions_added": 0, "action": None, "ik_fk": 0.0, "shoulder_mode": "YXZ",
                                       "thigh_rotation": [1.0, 0.0, 0.0, 0.0], "body_deformed": True}
    run = rep["rigify_generated"]
    assert run["control_solve"] == "mechanism"  # solved from the rig's mechanism, not stepped
    assert run["switches"] == {"thigh_parent.L": 1.0, "upper_arm_parent.R": 1.0}
    assert run["body_deformed"]  # the body the rig deforms, left out of the solve, deforms again
    bone_map, names = run["bone_map"], run["pose_bones"]
    assert bone_map["left_knee"] == "ORG-shin.L" and len(names) > 700
    motion = Generator.load().generate("walk", frames=40, seed=3)[0]
    heads, tails = np.asarray(run["heads"]), np.asarray(run["tails"])
    errors = {}
    for j, bone in bone_map.items():
        child = {"pelvis": "spine1", "spine3": "neck"}.get(j) or next(
            (c for c in JOINT_NAMES if PARENTS[JOINT_NAMES.index(c)] == JOINT_NAMES.index(j)), None)
        if child is None:
            continue
        source = (motion.joints[:, JOINT_NAMES.index(child)] - motion.joints[:, JOINT_NAMES.index(j)]) @ Y_UP_TO_Z_UP.T
        deform = names.index(bone.replace("ORG-", "DEF-"))
        target = tails[:, deform] - heads[:, deform]
        cos = np.sum(source * target, -1) / np.linalg.norm(source, axis=-1) / np.linalg.norm(target, axis=-1)
        errors[j] = float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max())
    trunk = {"pelvis", "spine1", "spine2", "spine3", "neck"}
    assert max(e for j, e in errors.items() if j not in trunk) < 0.01, errors
    assert max(errors[j] for j in trunk) < 0.1, errors
    metarig = rep["rigify"]  # the same walk keyed directly on the (identical) metarig's bones
    meta_heads = np.asarray(metarig["heads"])
    for j, bone in bone_map.items():
        gap = np.linalg.norm(heads[:, names.index(bone)] - meta_heads[:, metarig["pose_bones"].index(metarig["bone_map"][j])], axis=-1)
        assert gap.max() < 1e-3, (j, gap.max())
    ankles = np.stack([heads[:, names.index(f"DEF-foot.{side}")] for side in ("L", "R")], 1)
    assert (np.linalg.norm(ankles[-1, :, :2] - ankles[0, :, :2], axis=-1) > 1.0).all()
    assert metrics.count_swings(np.linalg.norm(ankles[:, 0] - ankles[:, 1], axis=-1)[None], 0.05)[0] >= 2


def _rest_world(rep, bone, end="heads"):
    """A bone's head (or tail) at rest in Blender's world, from a character report."""
    world, sk = np.asarray(rep["matrix_world"]), rep["skeleton"]
    return world[:3, :3] @ np.asarray(sk[end][sk["names"].index(bone)]) + world[:3, 3]


def _feet_above_rest(rep):
    """(T,) how high a character's feet are above where they stand at rest (world metres): the
    least height of their points (heads and tails of the ankle and foot bones) each above its
    own rest height; and those points (T, 8, 3) in the world, with their rest heights (8,)."""
    names, heads, tails = rep["pose_bones"], np.asarray(rep["heads"]), np.asarray(rep["tails"])
    points, rest = [], []
    for joint in ("left_ankle", "left_foot", "right_ankle", "right_foot"):
        bone = rep["bone_map"][joint]
        for posed, end in ((heads, "heads"), (tails, "tails")):
            points.append(posed[:, names.index(bone)])
            rest.append(_rest_world(rep, bone, end)[2])
    points, rest = np.stack(points, 1), np.array(rest)
    return (points[..., 2] - rest).min(axis=1), points, rest


def _implied_hips(rep, motion):
    """(T,) the pelvis height (world) that the motion's leg pose implies on this character:
    its thighs and shins (their rest lengths) along the motion's, from its hip joints down,
    the feet below the ankles as Blender posed them, the lowest foot point (each against its
    rest height) as high above its rest as the motion's feet are above where they stand
    (foot_clearance), scaled by the legs' lengths."""
    from posegen_core.geometry.kinematics import rest_joint_positions
    from posegen_core.motion.character import foot_clearance

    names, heads, bone_map = rep["pose_bones"], np.asarray(rep["heads"]), rep["bone_map"]
    _, points, rest = _feet_above_rest(rep)
    joints, bind = motion.joints @ Y_UP_TO_Z_UP.T, rest_joint_positions(motion.rest_offsets)
    pelvis = heads[:, names.index(bone_map["pelvis"])]

    def length(a, b):
        return np.linalg.norm(_rest_world(rep, bone_map[b]) - _rest_world(rep, bone_map[a]))

    chains = [(f"{side}_hip", f"{side}_knee", f"{side}_ankle") for side in ("left", "right")]
    legs = sum(length(a, b) for chain in chains for a, b in zip(chain, chain[1:]))
    source = sum(np.linalg.norm(bind[JOINT_NAMES.index(b)] - bind[JOINT_NAMES.index(a)]) for chain in chains
                 for a, b in zip(chain, chain[1:]))
    best = np.full(len(pelvis), -np.inf)
    for k, chain in enumerate(chains):
        hip = heads[:, names.index(bone_map[chain[0]])]
        drop = pelvis[:, 2] - hip[:, 2]  # the pelvis above the hip joint, rigid
        for a, b in zip(chain, chain[1:]):
            step = joints[:, JOINT_NAMES.index(b)] - joints[:, JOINT_NAMES.index(a)]
            drop -= length(a, b) * step[:, 2] / np.linalg.norm(step, axis=-1)
        ankle = heads[:, names.index(bone_map[chain[2]])]
        for p in range(4 * k, 4 * k + 4):  # this side's foot points, below its ankle as posed
            best = np.maximum(best, rest[p] + drop + ankle[:, 2] - points[:, p, 2])
    return best + foot_clearance(motion) * legs / source, pelvis[:, 2]


@pytest.mark.parametrize("which", ["rigify", "rigify_generated", "mixamo"])
def test_characters_stand_on_the_floor_they_stand_on_at_rest(character_run, which):
    """On the metarig, Rigify's generated rig and the Mixamo-named armature: in a standing
    action (wave-right-hand) the lowest foot point (each against its rest height) within 1 cm
    of its rest height in 95% of the frames (measured: 100%; it was 0%, 6.4 cm up at the median
    on the metarig), in a walk the standing foot within 2 cm in 95% of the frames (it was 7.6
    cm up at the median); the hips within 2% of the height the motion's leg pose implies on the
    character's own legs (it was 9.6% above)."""
    run = character_run[0]
    for action, rep in (("wave-right-hand", run[f"{which}_standing"]), ("walk", run[which])):
        if action == "wave-right-hand":
            assert run[f"{which}_standing_generate"] == [True, ""]
        motion = Generator.load().generate(action, frames=40, seed=3)[0]
        above, _, _ = _feet_above_rest(rep)
        if action == "wave-right-hand":
            assert np.mean(np.abs(above) <= 0.01) >= 0.95, above
        else:
            assert np.mean(np.abs(above) <= 0.02) >= 0.95, above
        implied, pelvis = _implied_hips(rep, motion)
        assert (np.abs(pelvis - implied) / implied).max() < 0.02, (action, pelvis, implied)


def _bone_directions(rep):
    directions = np.asarray(rep["tails"]) - np.asarray(rep["heads"])
    return directions / np.linalg.norm(directions, axis=-1, keepdims=True)


def test_a_character_walks_a_curve_in_the_scene_wherever_it_stands_turned_and_scaled(character_run):
    """Generate on character with a curve as the path: the FBX-style armature stands 6 m away,
    turned 90 degrees and scaled 1.6x; its hips walk the curve (an L, 3 m then 3 m, moved 1 m
    along X and -1 m along Y) from its first point to its last, in Blender's world, its corner
    rounded as every path's is (over directing.CORNER_RADIUS_M at the character's scale: the
    rounding alone keeps the hips up to 16 cm inside the sharp corner)."""
    from posegen_core.motion import directing

    rep = character_run[0]
    assert rep["path_character"] == [True, ""]
    hips = np.asarray(rep["path_character_hips"])[:, :2]  # Blender's Z-up world: the ground is (x, y)
    corner = np.array([[1.0, -1.0], [1.0, 2.0], [4.0, 2.0]])
    dense = directing.make_path(corner, corner_radius=1.6 * directing.CORNER_RADIUS_M).points
    distance = np.linalg.norm(hips[:, None] - dense[None], axis=-1).min(axis=1)
    assert distance.mean() < 0.05 and distance.max() < 0.15, (distance.mean(), distance.max())
    assert np.linalg.norm(hips[0] - corner[0]) < 0.1 and np.linalg.norm(hips[-1] - corner[-1]) < 0.1


def test_a_placed_character_starts_from_its_current_pose_and_fills_between_its_keys_where_it_stands(character_run):
    """The same character (6 m away, turned 90 degrees, 1.6x): Start from current pose at frame
    20 begins a run in that pose there, every bone; Fill between keys (the run's keys
    between frames 10 and 30 deleted, filled with a run) keeps the two keyed poses and moves
    smoothly between them (a motion keyed in the world's frame instead of the character's jumps
    by metres)."""
    rep = character_run[0]
    assert rep["character_from_current"] == [True, ""]
    start, pose = np.asarray(rep["character_from_current_first"]), np.asarray(rep["character_pose_at_20"])
    # Every bone where it was relative to the hips, the hips over the same spot; their height is
    # the retargeting's, from where the legs put the feet (1.3 cm higher here).
    assert np.abs((start - start[:1]) - (pose - pose[:1])).max() < 2e-3
    assert np.abs(start[0, :2] - pose[0, :2]).max() < 2e-3 and abs(start[0, 2] - pose[0, 2]) < 0.02
    assert rep["character_fill"] == [True, ""]
    filled = np.asarray(rep["character_fill_frames"])
    before = np.asarray(rep["character_fill_before"])
    assert np.abs(filled[[0, -1]] - before).max() < 2e-3
    steps = np.linalg.norm(np.diff(filled, axis=0), axis=-1).max(axis=1)
    assert steps.max() < 0.6, steps.round(3)  # a run's fastest joints (its feet: 0.46 m a frame), not a jump


@pytest.mark.parametrize("which", ["mixamo_z", "mixamo_x", "mixamo_y", "mixamo_parented", "rigify_z"])
def test_a_turned_character_gets_the_same_animation_turned(character_run, which):
    """The same walk on the same character with its object turned 90 degrees about Z (it was
    the hips one behind the other), X or Y, or parented under a turned, scaled empty: every
    bone's world direction within 0.1 degrees of the unturned character's, turned (measured:
    under 0.001; it was 90)."""
    run = character_run[0]
    ok, rep, turn = run["turned"][which]
    assert ok == [True, ""]
    base = run["turned_base_" + which.split("_")[0]]
    assert base[0] == [True, ""] and base[1]["pose_bones"] == rep["pose_bones"]
    turn = np.asarray(turn)[:3, :3]
    turn = turn / np.linalg.norm(turn, axis=0)
    cos = np.sum(_bone_directions(rep) * (_bone_directions(base[1]) @ turn.T), -1)
    worst = float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max())
    assert worst < 0.1, worst


def test_an_animators_euler_keyed_action_survives_generate_on_character(character_run):
    """A Mixamo-named armature whose bones are in every rotation mode (the six Euler orders,
    axis-angle, quaternion), its own action keyed in them on every bone: Generate on character
    keeps every bone's mode and keys the walk in it (every mapped bone within 0.01 degrees of
    the walk's), and the earlier action, unmuted on its NLA track, plays as before: every bone
    within 1e-4 m (it was 0.84 m off when every bone was switched to quaternions). Rigify's
    generated rig keeps its controls' modes too (the shoulder's YXZ)."""
    run = character_run[0]
    assert run["animator_generate"] == [True, ""] and run["animator_modes_kept"]
    assert len(run["animator_modes"]) == 8
    rep = run["animator"]
    motion = Generator.load().generate("walk", frames=40, seed=3)[0]
    worst = _worst_bone_direction_error(motion, np.asarray(rep["heads"]), np.asarray(rep["tails"]), rep["pose_bones"],
                                        rep["bone_map"])
    assert worst < 0.01, worst
    own = run["animator_own_action"]
    assert own["track"].startswith("PoseGen: ")
    for before, after in zip(own["before"], own["after"]):  # heads, then tails
        assert np.abs(np.asarray(after) - np.asarray(before)).max() < 1e-4
    assert np.ptp(np.asarray(own["before"][0]), axis=0).max() > 0.1  # the action moves the bones
    assert run["rigify_generated_modes"] == {"shoulder.L": "YXZ", "thigh_fk.L": "QUATERNION", "torso": "QUATERNION"}
