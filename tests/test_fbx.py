"""FBX through Blender (exporters/fbx.py, blender_addon/fbx_io.py): the panel's File > Export >
PoseGen motion (.fbx), the batch script's --format fbx and `posegen convert` to and from .fbx,
each re-imported by Blender's own FBX importer in bpy 5.0.1 and Debian's Blender 3.4.1; a
missing Blender is one line. The dump-to-Motion math runs without Blender."""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from posegen import pipeline
from posegen_core import Generator
from tests.test_blender_addon import ROOT, _run_check
from tests.test_blender_addon import built as _built  # noqa: F401  (the add-on zip fixture, `built`)


@pytest.fixture(scope="module", params=["bpy-5.0.1", "blender-3.4.1"])
def fbx_run(_built, tmp_path_factory, request):  # noqa: F811  (the imported fixture)
    """(report, arrays) of tests/tools/blender_fbx_check.py through the installed zip: File >
    Export > PoseGen motion (.fbx) of a walk (Mixamo names, the scene's 24 fps) and of one with
    root motion (SMPL names, the model's 20 fps), each re-imported by Blender's own importer."""
    rep, out = _run_check("blender_fbx_check.py", _built[0], tmp_path_factory.mktemp("fbx"),
                          debian_blender=request.param == "blender-3.4.1")
    return rep, dict(np.load(out / "fbx_check.npz"))


def _imported_joints(heads: np.ndarray, bones: list[str], naming: str) -> np.ndarray:
    """Bone heads of Blender's FBX import (Z-up) as the Motion's 24 joints (Y-up)."""
    from posegen.exporters.bvh.writer import joint_names

    h = heads[:, [bones.index(n) for n in joint_names(naming)]]
    return np.stack([h[..., 0], h[..., 2], -h[..., 1]], -1)


@pytest.mark.slow
@pytest.mark.parametrize("case, naming", [("plain", "mixamo"), ("rooted", "smpl")])
def test_panels_fbx_reimports_in_blenders_importer_on_the_motion(fbx_run, case, naming):
    """Every joint within 1e-3 m of the rig's Motion on every frame (measured: ~1.5e-6 m in bpy
    5.0.1 and Blender 3.4.1), the action on the frames it was keyed on, the scene's rate, deform
    bones only and no leaf bones, a root bone with root motion; no temporary file left."""
    rep, arrays = fbx_run
    r = rep[case]
    assert r["generate"][0] and r["export"][0] and r["import"][0], r
    assert r["imported_range"] == r["frame_range"] and r["imported_fps"] == r["fps"] == (24.0 if case == "plain" else 20.0)
    assert r["deform"] and not any(b.endswith("_end") for b in r["bones"]) and r["partials"] == []
    assert len(r["bones"]) == 25 if case == "rooted" else 24
    assert r["bones"][0] == ("root" if case == "rooted" else "mixamorig:Hips")
    want = arrays[f"{case}_joints"]
    got = _imported_joints(arrays[f"{case}_heads"], r["bones"], naming)
    assert got.shape == want.shape and np.abs(got - want).max() < 1e-3
    assert r["leftovers"] == ["PoseGen walk"]  # the export added nothing to the scene


@pytest.mark.slow
@pytest.mark.parametrize("case", ["plain", "rooted"])
def test_an_fbx_is_a_motion_file_inside_blender(fbx_run, case):
    """Blender reads an FBX in-process as PoseGen reads any motion file (pipeline.read): the
    Motion within 1e-3 m of the one exported, at its rate; Motion file on character keys it
    onto an armature (here the re-imported one) and leaves no imported object behind."""
    rep, arrays = fbx_run
    r = rep[case]
    assert np.abs(arrays[f"{case}_read"] - arrays[f"{case}_joints"]).max() < 1e-3
    assert r["read_fps"] == r["fps"] and r["read_frames"] == len(arrays[f"{case}_joints"])
    assert r["on_character"] == [True, ""] and r["objects_added"] == 0 and r["character_action"].endswith("(PoseGen)")
    assert arrays[f"{case}_on_character"].shape == arrays[f"{case}_joints"].shape


@pytest.mark.slow
def test_fbx_export_of_no_armature_is_one_message(fbx_run):
    rep, _ = fbx_run
    ok, message = rep["export_no_armature"]
    assert not ok and "is not an armature" in message and "empty.fbx" not in rep["files"]


@pytest.mark.slow
@pytest.mark.parametrize("runner", ["blender-3.4.1", "bpy-5.0.1"])
def test_batch_writes_fbx_with_root_motion_and_naming(_built, tmp_path, runner):  # noqa: F811
    """blender -b -P batch.py -- --format fbx (and under the bpy module): one FBX with every rig,
    a root bone each (--root-motion), Mixamo's names (--naming); read back through Blender's
    importer every joint within 1e-3 m of the pipeline's motions (rigs stand 1 m apart), the
    model's 20 fps, frames 1-24."""
    from posegen.exporters import fbx

    out = tmp_path / "out"
    flags = ["--action", "walk", "--count", "2", "--frames", "24", "--seed", "2", "--root-motion", "--naming", "mixamo",
             "--format", "fbx,bvh", "--out", str(out)]
    if runner == "blender-3.4.1":
        blender = shutil.which("blender")
        if blender is None:
            pytest.fail("Debian's blender is missing: run `make install` (apt-get install blender python3-numpy)")
        command = [blender, "-b", "--factory-startup", "-P", os.path.join(_built[1], "batch.py"), "--", *flags]
    else:
        command = [sys.executable, os.path.join(ROOT, "blender_addon", "batch.py"), *flags]
    r = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert sorted(n for n in os.listdir(out) if n.endswith(".fbx")) == ["walk.fbx"]
    with open(out / "walk.manifest.json") as f:  # written last, Blender's FBX in it too
        assert "walk.fbx" in json.load(f)["files"]
    dumps = fbx.load_dumps(_fbx_dump(str(out / "walk.fbx"), tmp_path))
    assert [d["names"][0] for d in dumps] == ["root", "root"] and "mixamorig:Hips" in dumps[0]["names"]
    assert [(d["frame_start"], d["frame_end"], d["fps"]) for d in dumps] == [(1, 24, 20.0)] * 2
    expected = pipeline.generate(pipeline.Request.make(action="walk", count=2, frames=24, seed=2, root_motion=True))
    for i, (m, e) in enumerate(zip(fbx.motions_from_dumps(dumps, "walk.fbx"), expected)):
        assert np.abs(m.joints - e.joints - [1.0 * i, 0.0, 0.0]).max() < 1e-3


def _fbx_dump(path: str, tmp, runner: str = "blender-3.4.1") -> str:
    """Blender's own importer (Debian's 3.4.1, or the bpy 5.0.1 module) on an FBX: its
    armatures' bones frame by frame."""
    job = os.path.join(ROOT, "blender_addon", "fbx_job.py")
    dump = str(tmp / "dump.npz")
    if runner == "bpy-5.0.1":
        command = [sys.executable, job, "read", path, dump]
    else:
        blender = shutil.which("blender")
        if blender is None:
            pytest.fail("Debian's blender is missing: run `make install` (apt-get install blender python3-numpy)")
        command = [blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", job, "--", "read", path, dump]
    r = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return dump


# ---- without Blender: the dump-to-Motion math, finding a Blender ----

Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _dump_of(motion, names, placed=None):
    """What blender_addon.fbx_io.dump_armature reads of a rig built for the motion (bones with
    no rest rotation, heads on the joints; Blender's Z-up), placed by `placed`."""
    from posegen_core.geometry.rotations import quat_wxyz_to_matrix
    from posegen_core.geometry.skeleton import PARENTS

    local = quat_wxyz_to_matrix(motion.local_quat_wxyz)
    world = local.copy()
    for j in range(1, 24):
        world[:, j] = world[:, PARENTS[j]] @ local[:, j]
    posed = np.tile(np.eye(4), (motion.num_frames, 24, 1, 1))
    posed[..., :3, :3] = Y_TO_Z @ world @ Y_TO_Z.T
    posed[..., :3, 3] = motion.joints @ Y_TO_Z.T
    from posegen_core.geometry.kinematics import rest_joint_positions

    rest_joints = rest_joint_positions(motion.rest_offsets) @ Y_TO_Z.T
    return {"name": "rig", "action": "walk", "names": list(names), "parents": np.array(PARENTS), "heads": rest_joints,
            "tails": rest_joints + [0.0, 0.0, 0.05], "rest": np.tile(np.eye(3), (24, 1, 1)), "posed": posed,
            "matrix_world": np.eye(4) if placed is None else placed, "fps": motion.fps, "frame_start": 1, "frame_end": motion.num_frames}


@pytest.fixture(scope="module")
def walk():
    return Generator.load().generate("walk", n=1, frames=20, seed=1)[0]


@pytest.mark.parametrize("naming", ["smpl", "mixamo"])
def test_an_armature_in_posegens_names_reads_as_it_stands(walk, naming):
    from posegen.exporters import fbx

    (m,) = fbx.motions_from_dumps([_dump_of(walk, fbx.bone_names(naming))], "x.fbx")
    assert np.abs(m.joints - walk.joints).max() < 1e-6 and m.fps == walk.fps
    assert m.metadata["frame_range"] == [1, 20] and m.metadata["animation"] == "walk"
    moved = np.eye(4)
    moved[:3, 3] = [2.0, 3.0, 0.0]  # Blender's x 2 m, y 3 m: PoseGen's x 2 m, z -3 m
    (m,) = fbx.motions_from_dumps([_dump_of(walk, fbx.bone_names(naming), moved)], "x.fbx")
    assert np.abs(m.joints - walk.joints - [2.0, 0.0, -3.0]).max() < 1e-6


def test_an_armature_of_other_names_is_retargeted_as_bvh_skeletons_are(walk):
    """Bones not in PoseGen's own names (Mixamo's without its prefix, as many tools write them):
    retargeted as a BVH's, upright, facing +Z, every joint where the file's is."""
    from posegen.exporters import fbx

    from posegen_core.motion import retarget

    (m,) = fbx.motions_from_dumps([_dump_of(walk, [n.split(":")[-1] for n in fbx.bone_names("mixamo")])], "x.fbx")
    assert "retarget" in m.metadata and m.num_frames == walk.num_frames
    assert np.abs(m.joints - retarget.canonical_facing(walk.joints)).max() < 1e-3


def test_fbx_without_an_armature_or_animation_is_one_message(walk):
    from posegen.exporters import fbx

    with pytest.raises(fbx.FbxError, match="holds no armature"):
        fbx.motions_from_dumps([], "x.fbx")
    still = _dump_of(walk, fbx.bone_names("smpl"))
    still["posed"] = still["posed"][:0]
    with pytest.raises(fbx.FbxError, match="no armature in it has an animation"):
        fbx.motions_from_dumps([still], "x.fbx")


def test_no_blender_is_one_line_naming_how_to_get_one(monkeypatch, tmp_path):
    from posegen.exporters import fbx

    monkeypatch.delenv(fbx.BLENDER_ENV, raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(fbx.BlenderNotFound, match="apt-get install blender") as e:
        fbx.find_blender()
    assert "\n" not in str(e.value) and fbx.BLENDER_ENV in str(e.value)
    monkeypatch.setenv(fbx.BLENDER_ENV, str(tmp_path / "no-blender"))
    with pytest.raises(fbx.BlenderNotFound, match="is not an executable Blender"):
        fbx.find_blender()


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "posegen", *args], capture_output=True, text=True, timeout=600,
                          env=env, cwd=ROOT)


def test_convert_to_and_from_fbx_without_blender_writes_nothing(walk, tmp_path):
    src = tmp_path / "walk.npz"
    walk.save_npz(str(src))
    env = {k: v for k, v in os.environ.items() if k != "POSEGEN_BLENDER"}
    env["PATH"] = str(tmp_path / "bin")
    for args, target in (((str(src), str(tmp_path / "walk.fbx")), tmp_path / "walk.fbx"),
                         ((os.path.join(ROOT, "tests", "data", "wild", "threevrm_test.vrma"), str(tmp_path / "v.fbx")),
                          tmp_path / "v.fbx")):
        r = _cli("convert", *args, env=env)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "apt-get install blender" in lines[0], r.stderr
        assert not target.exists() and not [n for n in os.listdir(tmp_path) if n.startswith(".")]
    (tmp_path / "walk.fbx").write_bytes(b"Kaydara FBX Binary  \x00")
    r = _cli("convert", str(tmp_path / "walk.fbx"), str(tmp_path / "back.npz"), env=env)
    assert r.returncode == 2 and "apt-get install blender" in r.stderr and not (tmp_path / "back.npz").exists()


@pytest.mark.slow
def test_posegen_convert_to_fbx_and_back_through_debian_blender(tmp_path):
    """`posegen convert X.npz Y.fbx` runs Debian's Blender 3.4.1 on blender_addon/fbx_job.py:
    Blender's importer finds a root bone (root motion), the model's 20 fps, frames 1-30; `posegen
    convert Y.fbx Z.npz` reads it back with every joint within 1e-3 m (measured ~1e-6 m)."""
    from posegen.exporters import fbx

    if shutil.which("blender") is None:
        pytest.fail("Debian's blender is missing: run `make install` (apt-get install blender python3-numpy)")
    (motion,) = pipeline.generate(pipeline.Request.make(action="walk", frames=30, seed=3, root_motion=True))
    motion.save_npz(str(tmp_path / "walk.npz"))
    r = _cli("convert", str(tmp_path / "walk.npz"), str(tmp_path / "walk.fbx"), "--naming", "mixamo")
    assert r.returncode == 0, r.stderr[-3000:]
    assert sorted(os.listdir(tmp_path)) == ["walk.fbx", "walk.npz"]
    (dump,) = fbx.load_dumps(_fbx_dump(str(tmp_path / "walk.fbx"), tmp_path))
    assert dump["names"][:2] == ["root", "mixamorig:Hips"] and (dump["frame_start"], dump["frame_end"]) == (1, 30)
    assert dump["fps"] == 20.0
    r = _cli("convert", str(tmp_path / "walk.fbx"), str(tmp_path / "back.npz"))
    assert r.returncode == 0, r.stderr[-3000:]
    from posegen_core.motion.motion import Motion

    back = Motion.load_npz(str(tmp_path / "back.npz"))
    assert back.fps == 20.0 and back.num_frames == 30 and np.abs(back.joints - motion.joints).max() < 1e-3
    (tmp_path / "broken.fbx").write_bytes(b"not an fbx file at all")
    r = _cli("convert", str(tmp_path / "broken.fbx"), str(tmp_path / "broken.npz"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "broken.fbx" in r.stderr, r.stderr
    assert not (tmp_path / "broken.npz").exists()


KENNEY = os.path.join(ROOT, "tests", "data", "wild", "ufbx_maya_kenney_character_7700_binary.fbx")


@pytest.mark.slow
@pytest.mark.parametrize("runner", ["blender-3.4.1", "bpy-5.0.1"])
def test_a_maya_fbx_walk_from_ufbx_converts_with_no_option(runner, retargeted_clips, tmp_path):
    """ufbx's Maya 2023 export of a Kenney character (tests/data/wild/SOURCE.md): 58 bones, IK
    controls among them, Mixamo-like names (Hips, Spine, Chest, UpperChest, LeftArm, LeftUpLeg,
    LeftToes; no middle finger), a 17-frame walk in place at 24 fps, 3.7 m tall in Blender.
    Through Blender's importer (Debian's 3.4.1 and bpy 5.0.1) with no option: human-sized
    (the unit from the bone lengths), upright, left at +X, a foot on the floor, the hips
    travelling as the file's do, every mapped joint where the file puts it (its bones keep their
    lengths: a rig follows them), the hands inferred and listed; `posegen convert` to .npz."""
    from posegen.exporters import fbx

    from posegen_core.geometry.skeleton import JOINT_NAMES, PARENTS
    from posegen_core.motion import retarget

    (dump,) = fbx.load_dumps(_fbx_dump(KENNEY, tmp_path, runner))
    assert len(dump["names"]) == 58 and (dump["frame_start"], dump["frame_end"], dump["fps"]) == (1, 17, 24.0)
    clips = retargeted_clips
    (m,) = fbx.motions_from_dumps([dump], KENNEY)
    (clip,) = clips
    decided = m.metadata["retarget"]
    jm = decided["joint_map"]
    assert (jm["pelvis"], jm["spine3"], jm["left_collar"], jm["left_shoulder"], jm["left_hip"], jm["left_foot"]) == (
        "Hips", "UpperChest", "LeftShoulder", "LeftArm", "LeftUpLeg", "LeftToes")
    assert decided["inferred"] == ["left_hand", "right_hand"] and set(decided["inferred"]) == set(JOINT_NAMES) - set(jm)
    assert 0.55 < decided["scale"] < 0.65 and decided["up"] == "y"  # 0.589: no known unit, SMPL's bone lengths
    J = {n: i for i, n in enumerate(JOINT_NAMES)}
    j = m.joints
    assert m.num_frames == 17 and m.fps == 24.0
    assert ((j[:, J["head"], 1] - j[:, J["pelvis"], 1]) > 0.6).all()  # upright
    span = j[:, J["head"], 1] - j[:, :, 1].min(axis=1)
    assert 1.35 < span[0] < 1.5 and span.max() < 1.55  # the head joint 1.42 m above the lowest joint at frame 0
    feet = j[:, [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]], 1].min(axis=1)
    assert 0 < feet.min() < 0.02 and (feet < 0.02).sum() >= 5  # a planted foot on the floor, never below it
    assert (j[:, J["left_hip"], 0] > j[:, J["right_hip"], 0]).all()
    assert np.ptp(j[:, J["left_ankle"], 2] - j[:, J["right_ankle"], 2]) > 1.0  # the feet swing past each other
    raw, _ = retarget.retarget_joints(clip, jm, decided["scale"], decided["up"], keep_first_frame=True)
    index = {n: clip.names.index(v) for n, v in jm.items()}
    for c in range(1, len(JOINT_NAMES)):
        a, b = JOINT_NAMES[PARENTS[c]], JOINT_NAMES[c]
        if a in index and b in index:
            lengths = np.linalg.norm(clip.world_positions[:, index[a]] - clip.world_positions[:, index[b]], axis=-1)
            assert np.ptp(lengths) * decided["scale"] < 1e-5, (a, b)
    worst = max(float(np.linalg.norm(j[:, J[n]] - raw[:, J[n]], axis=-1).max()) for n in jm)
    assert worst < 1e-4 and m.metadata["fit_error_m"] < 1e-4  # measured 1.2e-6 m in both Blenders
    ours = np.linalg.norm(np.diff(j[:, 0, [0, 2]], axis=0), axis=-1).sum()
    theirs = np.linalg.norm(np.diff(raw[:, 0, [0, 2]], axis=0), axis=-1).sum()
    assert theirs < 0.05 and ours == pytest.approx(theirs, rel=0.2)  # in place: 1.9 cm in 0.7 s
    if runner == "blender-3.4.1":  # `posegen convert` runs the blender on PATH
        r = _cli("convert", KENNEY, str(tmp_path / "walk.npz"))
        assert r.returncode == 0, r.stderr[-3000:]
        from posegen_core.motion.motion import Motion

        back = Motion.load_npz(str(tmp_path / "walk.npz"))
        assert back.num_frames == 17 and np.abs(back.joints - j).max() < 1e-6
        assert back.metadata["retarget"]["inferred"] == ["left_hand", "right_hand"]
