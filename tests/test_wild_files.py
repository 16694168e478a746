"""Motion files PoseGen did not write (tests/data/wild, see SOURCE.md there), read with no
option given: upright, at human size, feet on the floor, left at +X, travelling forward, and
round-tripping through BVH, glTF and npz; and the invariant every Motion keeps: its joints are
what its rotations produce."""
import os

import numpy as np
import pytest
from posegen.exporters.bvh import reader as bvh
from posegen.train import datasets

from posegen.cli import main
from posegen.formats import read_motions
from posegen_core.geometry import kinematics
from posegen_core.geometry.skeleton import JOINT_NAMES, PARENTS
from posegen_core.motion import retarget
from posegen_core.motion.motion import Motion
from posegen_core.sampler.generator import Generator

WILD = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "wild")
CMU = os.path.join(WILD, "cmu_07_01_walk_excerpt.bvh")
POSER = os.path.join(WILD, "threejs_pirouette_excerpt.bvh")
ROKOKO = os.path.join(WILD, "rokoko_jesse_dance_excerpt.bvh")
FAIR_JUMP = os.path.join(WILD, "fair_jumping_excerpt.bvh")
CMU_ASF = os.path.join(WILD, "cmu_asf_jumping_jacks_excerpt.bvh")
VRMA = os.path.join(WILD, "threevrm_test.vrma")
CESIUM = os.path.join(WILD, "khronos_cesium_man.glb")
J = {n: i for i, n in enumerate(JOINT_NAMES)}


def fk_error(m: Motion) -> float:
    """How far the rig FK of a Motion's rotations lands from its joints (m)."""
    return float(np.abs(kinematics.rig_to_joints(m.root_translation, m.local_quat_wxyz, m.rest_offsets) - m.joints).max())


def test_cmu_walk_converts_upright_at_human_size_with_no_option():
    clip = bvh.read(CMU)
    assert len(clip.names) == 31 and clip.num_frames == 26
    (m,) = read_motions(CMU)
    decided = m.metadata["retarget"]
    assert decided["up"] == "y" and decided["dropped_first_frame"] and m.num_frames == 25
    assert decided["scale"] == pytest.approx(retarget.KNOWN_UNITS["cmu"])  # 1/0.45 inch, from the bone lengths
    j = m.joints
    span = j[:, J["head"], 1] - j[:, :, 1].min(axis=1)  # head joint above the lowest joint
    assert 1.1 < span.min() and span.max() < 1.9
    assert abs(j[..., 1].min()) < 0.05  # feet on the floor
    assert (j[:, J["head"], 1] > j[:, J["pelvis"], 1] + 0.3).all()  # upright
    assert (j[:, J["left_hip"], 0] > j[:, J["right_hip"], 0]).all()  # left side at +X
    assert j[-1, 0, 2] - j[0, 0, 2] > 0.2  # walks forward (+Z) about 0.28 m in 0.2 s
    # CMU's zero-OFFSET joints (LowerBack, Neck, shoulders) make no zero-length bones.
    assert np.linalg.norm(m.rest_offsets[1:], axis=-1).min() > 0.03
    assert fk_error(m) < 1e-4 and m.metadata["fit_error_m"] < 0.05


def test_cmu_reference_pose_is_kept_when_asked_and_options_reach_the_cli(tmp_path, capsys):
    kept = retarget.to_smpl24(bvh.read(CMU), keep_first_frame=True)
    assert kept.num_frames == 26 and not kept.metadata["retarget"]["dropped_first_frame"]
    out = tmp_path / "walk.npz"
    assert main(["convert", CMU, str(out), "--scale", "0.01", "--keep-first-frame"]) == 0
    m = Motion.load_npz(str(out))
    assert m.num_frames == 26 and m.metadata["retarget"]["scale"] == 0.01
    joint_map = tmp_path / "map.json"
    joint_map.write_text('{"pelvis": "Hips"}')
    assert main(["preview", CMU, "--joint-map", str(joint_map), "--out", str(tmp_path / "p.png")]) == 2
    assert "not in the file" in capsys.readouterr().err


@pytest.mark.parametrize("ext", [".bvh", ".glb", ".npz"])
@pytest.mark.parametrize("path", [CMU, POSER, ROKOKO, FAIR_JUMP, CMU_ASF, CESIUM],
                         ids=["cmu", "poser", "rokoko", "fair-z-up", "cmu-asf", "cesium-man-glb"])
def test_wild_files_round_trip_through_every_format(path, ext, tmp_path):
    (original,) = read_motions(path)
    out = str(tmp_path / f"converted{ext}")
    assert main(["convert", path, out]) == 0
    (back,) = read_motions(out)
    assert back.num_frames == original.num_frames
    assert np.abs(back.joints - original.joints).max() < 1e-4


@pytest.mark.parametrize("up", ["z", "-y", "x"])
def test_up_axis_is_detected_from_the_pose(up, tmp_path):
    """The CMU clip turned so that its up axis is another (as Blender's Z-up exporter writes
    it) reads back the same."""
    from posegen.exporters.bvh.writer import write_bvh

    (m,) = read_motions(CMU)
    to_file = retarget._TO_Y_UP[up].T  # Y-up -> the file's axes
    turned = Motion.from_joints(m.joints @ to_file.T, m.fps)
    path = str(tmp_path / "turned.bvh")
    write_bvh(turned, path)
    back, decided = retarget.retarget_joints(bvh.read(path))
    assert decided["up"] == up
    np.testing.assert_allclose(back, m.joints, atol=1e-4)


@pytest.mark.parametrize("naming", ["unreal", "rigify", "lafan1", "rigify-generated", "mixamo-no-namespace", "daz-genesis"])
def test_other_naming_schemes_are_recognised(naming, tmp_path):
    """A PoseGen BVH renamed to another tool's joint names maps back to the same joints."""
    from posegen.exporters.bvh.writer import motion_to_bvh_text

    motion = Generator.load().generate("walk", n=1, frames=12, seed=3)[0]
    text = motion_to_bvh_text(motion)
    source = {"unreal": retarget.UNREAL_MAP, "rigify": retarget.RIGIFY_MAP, "lafan1": retarget.LAFAN1_MAP,
              "rigify-generated": {k: "DEF-" + v for k, v in retarget.RIGIFY_MAP.items()},
              "mixamo-no-namespace": {k: "mixamorig_" + v for k, v in retarget.MIXAMO_MAP.items()},
              "daz-genesis": retarget.DAZ_GENESIS_MAP}[naming]
    for smpl in sorted(JOINT_NAMES, key=len, reverse=True):
        target = source.get(smpl, f"extra_{smpl}")
        text = text.replace(f"JOINT {smpl}\n", f"JOINT {target}\n").replace(f"ROOT {smpl}\n", f"ROOT {target}\n")
    path = tmp_path / "renamed.bvh"
    path.write_text(text)
    back = retarget.to_smpl24(bvh.read(str(path)))
    mapped = [J[k] for k in source]
    expected = retarget.canonical_facing(motion.joints)  # a read clip starts at the origin, facing +Z
    assert np.abs(back.joints[:, mapped] - expected[:, mapped]).max() < 1e-3


def test_every_reader_and_the_generator_make_self_consistent_motions(sample_dir, tmp_path):
    """Motion's invariant: rig FK of local_quat_wxyz gives joints (<= 1e-4 m), whatever made it."""
    from posegen.exporters.gltf.reader import read_glb
    from posegen.exporters.gltf.writer import write_glb

    motions = {"cmu bvh": read_motions(CMU)[0],
               "bandai-namco bvh": read_motions(os.path.join(sample_dir, "dataset-2_walk_normal_001.bvh"))[0],
               "generator": Generator.load().generate("run", n=1, frames=30, seed=0)[0]}
    rng = np.random.default_rng(0)
    wobbly = motions["generator"].joints + rng.normal(scale=0.01, size=motions["generator"].joints.shape)
    motions["non-rigid joints"] = Motion.from_joints(wobbly, 20.0)
    write_glb([motions["generator"]], str(tmp_path / "g.glb"))
    motions["glb"] = read_glb(str(tmp_path / "g.glb"))[0]
    motions["generator"].save_npz(str(tmp_path / "g.npz"))
    motions["npz"] = Motion.load_npz(str(tmp_path / "g.npz"))
    np.save(tmp_path / "P01G01R01F0001T0001A0201.npy", datasets.humanact12_camera_to_y_up(wobbly).astype(np.float32))
    clip = next(datasets.iter_humanact12_npy(tmp_path))
    motions["humanact12"] = Motion.from_joints(clip.joints, clip.fps)
    for name, m in motions.items():
        assert fk_error(m) < 1e-4, name
    assert motions["non-rigid joints"].metadata["fit_error_m"] > 0.005  # the fit cannot follow the wobble, and says so



def test_poser_skeleton_without_a_head_joint_or_root_translation_converts():
    """three.js's Poser-style pirouette: End Sites stand in for the head, toes and hand tips,
    the root has no position channels (the clip is stood on its lowest point), and the rest
    holds as for the CMU walk."""
    (m,) = read_motions(POSER)
    decided = m.metadata["retarget"]
    assert decided["joint_map"]["head"] == "neck End Site" and decided["joint_map"]["left_hip"] == "lthigh"
    assert decided["up"] == "y" and decided["scale"] == 0.01 and decided["lifted_to_floor_m"] > 0.7
    j = m.joints
    assert abs(j[..., 1].min()) < 1e-9  # stood on the floor
    span = j[:, J["head"], 1] - j[:, :, 1].min(axis=1)
    assert 1.1 < span.min() and span.max() < 1.9
    assert (j[:, J["head"], 1] > j[:, J["pelvis"], 1] + 0.3).all()
    assert (j[:, J["left_shoulder"], 0] > j[:, J["right_shoulder"], 0]).all()
    assert fk_error(m) < 1e-4




def test_rokoko_capture_with_bone_local_offsets_converts():
    """A Rokoko capture (via AnimatedDrawings): bones laid along their own +X with the rest
    pose in the rotation channels, fingers under the hands; read upright, human-sized, left
    side at +X, with no option."""
    (m,) = read_motions(ROKOKO)
    decided = m.metadata["retarget"]
    assert decided["joint_map"]["left_hand"] == "LeftHandMiddle1" and decided["scale"] == 0.01 and decided["up"] == "y"
    j = m.joints
    assert 1.4 < j[0, J["head"], 1] - j[0, :, 1].min() < 1.9
    assert abs(j[..., 1].min()) < 0.1 and (j[:, J["head"], 1] > j[:, J["pelvis"], 1] + 0.3).all()
    assert (j[:, J["left_shoulder"], 0] > j[:, J["right_shoulder"], 0]).all()
    assert fk_error(m) < 1e-4


def bone_length(m: Motion, a: str, b: str) -> float:
    return float(np.linalg.norm(m.joints[:, J[b]] - m.joints[:, J[a]], axis=-1).mean())


def test_z_up_capture_jumps_forward_with_no_option():
    """A Z-up capture with Mixamo-style names (AnimatedDrawings' FAIR jump: Spine3 and HandEnd
    joints besides, an unknown unit): read upright, human-sized, jumping about 2 m along +Z
    with both feet leaving the floor."""
    (m,) = read_motions(FAIR_JUMP)
    decided = m.metadata["retarget"]
    assert decided["up"] == "z" and decided["joint_map"]["left_shoulder"] == "LeftArm"
    j = m.joints
    assert 1.4 < j[0, J["head"], 1] - j[0, :, 1].min() < 2.0
    assert j[0, :, 1].min() < 0.05  # standing on the floor before the jump
    assert 1.5 < j[-1, 0, 2] - j[0, 0, 2] < 2.5 and abs(j[-1, 0, 0] - j[0, 0, 0]) < 0.2  # forward, not sideways
    ankles = j[:, [J["left_ankle"], J["right_ankle"]], 1]
    assert ankles.min(axis=1).max() > 0.3  # in flight both feet are off the floor
    assert (j[:, J["left_hip"], 0] > j[:, J["right_hip"], 0]).all()
    assert fk_error(m) < 1e-4


def test_cmu_capture_in_asf_names_maps_shoulder_to_the_upper_arm():
    """CMU's jumping jacks in the naming of its ASF skeleton (LeftHip is the thigh, LeftCollar
    the collar, LeftShoulder the upper arm): recognised in CMU's unit, the arms' bones as long
    as arms, the hands over the head at the top of a jack."""
    (m,) = read_motions(CMU_ASF)
    decided = m.metadata["retarget"]
    assert decided["joint_map"]["left_shoulder"] == "LeftShoulder" and decided["joint_map"]["left_collar"] == "LeftCollar"
    assert decided["scale"] == pytest.approx(retarget.KNOWN_UNITS["cmu"]) and decided["up"] == "y"
    assert 0.25 < bone_length(m, "left_shoulder", "left_elbow") < 0.35  # an upper arm, not a collar bone
    assert bone_length(m, "left_collar", "left_shoulder") < 0.15
    j = m.joints
    assert 1.2 < j[0, J["head"], 1] - j[0, :, 1].min() < 1.9 and j[..., 1].min() < 0.05
    above = j[:, [J["left_wrist"], J["right_wrist"]], 1] > j[:, [J["head"]], 1]
    assert above.all(axis=1).any() and not above.any(axis=1).all()  # hands up and down again
    assert (j[:, J["left_hip"], 0] > j[:, J["right_hip"], 0]).all()
    assert fk_error(m) < 1e-4


def test_vrm_animation_reads_by_its_humanoid_map():
    """three-vrm's test.vrma (a VRM animation, the VRM add-on for Blender's and by hand): the
    nodes are placed by the file's VRMC_vrm_animation humanoid map, its 7 keys in 3 s sampled
    at 30 fps (the rotations by slerp), its first frame kept: a T-pose 1.56 m tall on the
    floor whose right arm swings down by 0.57 m at 0.5 s and back up by 1 s; the left arm stays
    out. It round-trips through every format."""
    (m,) = read_motions(VRMA)
    decided = m.metadata["retarget"]
    assert decided["joint_map"]["left_knee"] == "leftLowerLeg" and decided["joint_map"]["right_hand"] == "rightMiddleProximal"
    assert decided["dropped_first_frame"] is False and decided["up"] == "y"
    assert m.fps == 30.0 and m.num_frames == 91
    j = m.joints
    assert j[0, J["head"], 1] == pytest.approx(1.56, abs=0.01) and abs(j[..., 1].min()) < 1e-3
    drop = j[:, J["right_wrist"], 1] - j[:, J["right_shoulder"], 1]
    assert abs(drop[0]) < 1e-3 and drop[15] == pytest.approx(-0.574, abs=0.005) and np.abs(drop[30:]).max() < 1e-3
    assert np.all(np.diff(drop[:16]) < 0)  # down steadily, between the keys too
    assert np.abs(j[:, J["left_wrist"], 1] - j[:, J["left_shoulder"], 1]).max() < 1e-3
    assert (j[:, J["left_hip"], 0] > j[:, J["right_hip"], 0]).all() and fk_error(m) < 1e-4


@pytest.mark.parametrize("ext", [".bvh", ".glb", ".npz"])
def test_vrm_animation_round_trips_through_every_format(ext, tmp_path):
    (original,) = read_motions(VRMA)
    out = str(tmp_path / f"converted{ext}")
    assert main(["convert", VRMA, out]) == 0
    (back,) = read_motions(out)
    assert back.num_frames == original.num_frames and np.abs(back.joints - original.joints).max() < 1e-4



BOXING = os.path.join(WILD, "assimp_boxing_excerpt.bvh")
BOXING_TOELESS = os.path.join(WILD, "assimp_boxing_toeless_excerpt.bvh")
BOXING_ONE_SPINE = os.path.join(WILD, "assimp_boxing_single_spine_excerpt.bvh")
XSENS = os.path.join(WILD, "pybvh_xsens_test2.bvh")
# How far the Motion's mapped joints may land from the file's: 1e-4 m where the file's mapped
# joints move rigidly as SMPL's rig does; otherwise the file articulates where the rig cannot
# (CMU's zero-length LowerBack and shoulders, its Neck/Neck1; the boxer's collars turning at the
# neck's base; FAIR's four spine joints), and the fit's error (metadata "fit_error_m") is what
# is left, measured here.
MAPPED_WITHIN = {CMU: 6e-3, CMU_ASF: 1.5e-2, FAIR_JUMP: 1e-3, ROKOKO: 1e-4, POSER: 1e-4, XSENS: 1e-4,
                 BOXING: 3.1e-2, BOXING_TOELESS: 3.1e-2, BOXING_ONE_SPINE: 3.1e-2}


def _file_joints(path: str, m: Motion) -> dict[str, np.ndarray]:
    """The file's own positions of the joints the Motion maps, in the Motion's axes and metres."""
    clip = bvh.read(path).to_posed_clip()
    decided = m.metadata["retarget"]
    raw, _ = retarget.retarget_joints(clip, decided["joint_map"], decided["scale"], decided["up"])
    if decided["dropped_first_frame"]:
        raw = raw[1:] if len(raw) > m.num_frames else raw
    return {name: raw[:, J[name]] for name in decided["joint_map"]}


@pytest.mark.parametrize("path", list(MAPPED_WITHIN), ids=[os.path.basename(p)[:-4] for p in MAPPED_WITHIN])
def test_every_wild_bvh_converts_with_no_option(path):
    """Upright, human height, feet on the floor at rest, the hips travelling as the file's do,
    every mapped joint where the file puts it, and what the file lacks listed as inferred."""
    (m,) = read_motions(path)
    decided = m.metadata["retarget"]
    j = m.joints
    above = j[:, J["head"], 1] - j[:, J["pelvis"], 1]
    assert above[0] > 0.3 and (above > 0.1).all()  # upright (FAIR's jumper crouches)
    span = j[:, J["head"], 1] - j[:, :, 1].min(axis=1)
    assert 1.1 < span[0] and span.max() < 2.0  # human height (head joint above the lowest joint)
    feet = j[:, [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]], 1]
    if POSER != path:  # the pirouette spins on one toe, its root unplaced: stood on its lowest point
        assert abs(feet.min(axis=1)[0]) < 0.05 or abs(feet.min()) < 0.05  # on the floor at rest
    assert (j[:, J["left_hip"], 0] > j[:, J["right_hip"], 0]).all() or path == POSER
    file = _file_joints(path, m)
    worst = max(float(np.linalg.norm(j[:, J[n]] - p, axis=-1).max()) for n, p in file.items())
    assert worst < MAPPED_WITHIN[path]
    # The hips travel as the file's own do (within 20%), where they travel at all.
    ours = np.linalg.norm(np.diff(j[:, 0, [0, 2]], axis=0), axis=-1).sum()
    theirs = np.linalg.norm(np.diff(file["pelvis"][:, [0, 2]], axis=0), axis=-1).sum()
    if theirs > 0.05:
        assert ours / theirs == pytest.approx(1.0, abs=0.2)
    assert set(decided["inferred"]) == set(JOINT_NAMES) - set(decided["joint_map"])
    assert fk_error(m) < 1e-4


def test_biovision_skeletons_without_toes_or_with_one_spine_joint_infer_what_they_lack():
    """assimp's boxer (Biovision names: Collar, Shoulder, Elbow, Wrist, Hip, Knee, Ankle; no
    known naming scheme covers it), the same capture without its toes, and with one spine
    joint: mapped by the tree with no option; toes made up ahead of the ankles down to the floor,
    the spine evenly between the hips and the chest, all listed."""
    full, toeless, one_spine = (read_motions(p)[0] for p in (BOXING, BOXING_TOELESS, BOXING_ONE_SPINE))
    assert full.metadata["retarget"]["joint_map"]["left_shoulder"] == "LeftShoulder"
    assert full.metadata["retarget"]["joint_map"]["left_hip"] == "LeftHip"
    assert full.metadata["retarget"]["inferred"] == ["spine2"]
    assert toeless.metadata["retarget"]["inferred"] == ["spine2", "left_foot", "right_foot"]
    assert one_spine.metadata["retarget"]["inferred"] == ["spine1", "spine2"]
    for side in ("left", "right"):
        ankle, toe = J[f"{side}_ankle"], J[f"{side}_foot"]
        made_up = toeless.joints[:, toe] - toeless.joints[:, ankle]
        real = full.joints[:, toe] - full.joints[:, ankle]
        assert made_up[:, 2].mean() > 0.08  # ahead of the ankle (the body faces +Z)
        assert np.abs(toeless.joints[:, toe, 1].min()) < 0.02  # reaches the floor
        # within 7 cm of where the capture put the toes (its feet turn out; the made-up ones face forward)
        assert np.linalg.norm(made_up - real, axis=-1).max() < 0.07
        np.testing.assert_allclose(np.linalg.norm(made_up, axis=-1), np.linalg.norm(made_up[0]), atol=1e-6)  # a bone
    np.testing.assert_allclose(toeless.joints[:, :10], full.joints[:, :10], atol=1e-9)  # the rest is unchanged


def test_a_skeleton_with_more_spine_joints_than_smpl_maps_the_rigid_ones():
    """pybvh's Xsens-style test clip (Chest, Chest2, Chest3, Chest4; CRLF line ends; wrists
    ending in End Sites): the two lower SMPL spine joints go to the file joints that a rig can
    follow, every mapped joint within 1e-4 m, nothing inferred."""
    (m,) = read_motions(XSENS)
    decided = m.metadata["retarget"]
    assert decided["joint_map"]["spine3"] == "Chest4" and decided["joint_map"]["left_hand"] == "LeftWrist End Site"
    assert decided["inferred"] == [] and m.metadata["fit_error_m"] < 1e-4


def test_cesium_man_glb_with_19_joints_converts_with_no_option(retargeted_clips, tmp_path):
    """Khronos's Cesium Man (COLLADA2GLTF; 19 joints named by side and chain only: leg_joint_L_1,
    _2, _3, _5, Skeleton_arm_joint_L__4_, __3_, __2_, torso and neck joints; a walk in place,
    48 keys at 24 fps): its limbs split by their bone lengths, read in glTF's metres (the
    character is 1.5 m tall, shorter-legged than SMPL), upright, left at +X, feet on the floor,
    its hips travelling as the file's do; every mapped joint where the file puts it (the file's
    bones keep their lengths: a rig follows them), the collars, spine2 and hands inferred and
    listed; `posegen convert` to .npz and .bvh with no option."""
    clips = retargeted_clips
    (m,) = read_motions(CESIUM)
    (clip,) = clips
    decided = m.metadata["retarget"]
    assert len(clip.names) == 19 and m.fps == 24.0 and m.num_frames == 48
    jm = decided["joint_map"]
    assert (jm["left_hip"], jm["left_knee"], jm["left_ankle"], jm["left_foot"]) == (
        "leg_joint_L_1", "leg_joint_L_2", "leg_joint_L_3", "leg_joint_L_5")
    assert (jm["left_shoulder"], jm["left_elbow"], jm["left_wrist"]) == (
        "Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_L__3_", "Skeleton_arm_joint_L__2_")
    assert (jm["right_shoulder"], jm["right_wrist"]) == ("Skeleton_arm_joint_R", "Skeleton_arm_joint_R__3_")
    assert (jm["pelvis"], jm["spine3"], jm["neck"], jm["head"]) == (
        "Skeleton_torso_joint_1", "torso_joint_3", "Skeleton_neck_joint_1", "Skeleton_neck_joint_2")
    assert decided["inferred"] == ["spine2", "left_collar", "right_collar", "left_hand", "right_hand"]
    assert set(decided["inferred"]) == set(JOINT_NAMES) - set(jm)
    assert decided["scale"] == 1.0 and decided["up"] == "y"  # glTF's metres, not SMPL's leg length (x1.38)
    j = m.joints
    assert ((j[:, J["head"], 1] - j[:, J["pelvis"], 1]) > 0.45).all()  # upright
    span = j[:, J["head"], 1] - j[:, :, 1].min(axis=1)
    assert 1.1 < span[0] < 1.2 and span.max() < 1.2  # the head joint 1.14 m above the toes at frame 0
    feet = j[:, [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]], 1]
    assert 0 < feet.min(axis=1)[0] < 0.02 and feet.min() > 0  # on the floor, never below it
    assert (j[:, J["left_hip"], 0] > j[:, J["right_hip"], 0]).all()
    assert np.ptp(j[:, J["left_ankle"], 2] - j[:, J["right_ankle"], 2]) > 1.0  # the feet swing past each other
    # The file's own joints (world transforms, same axes and canonical facing): its bones rigid.
    raw, _ = retarget.retarget_joints(clip, jm, decided["scale"], decided["up"], keep_first_frame=True)
    index = {n: clip.names.index(v) for n, v in jm.items()}
    for c in range(1, len(JOINT_NAMES)):
        a, b = JOINT_NAMES[PARENTS[c]], JOINT_NAMES[c]
        if a in index and b in index:
            lengths = np.linalg.norm(clip.world_positions[:, index[a]] - clip.world_positions[:, index[b]], axis=-1)
            assert np.ptp(lengths) < 1e-5, (a, b)
    worst = max(float(np.linalg.norm(j[:, J[n]] - raw[:, J[n]], axis=-1).max()) for n in jm)
    assert worst < 1e-4 and fk_error(m) < 1e-4
    # A walk in place: the hips travel 2 cm in 2 s in the file, and as much here.
    ours = np.linalg.norm(np.diff(j[:, 0, [0, 2]], axis=0), axis=-1).sum()
    theirs = np.linalg.norm(np.diff(raw[:, 0, [0, 2]], axis=0), axis=-1).sum()
    assert theirs < 0.05 and ours == pytest.approx(theirs, rel=0.2)
    for ext in (".npz", ".bvh"):
        out = str(tmp_path / f"cesium{ext}")
        assert main(["convert", CESIUM, out]) == 0
        (back,) = read_motions(out)
        assert back.num_frames == 48 and np.abs(back.joints - j).max() < 1e-4
    assert Motion.load_npz(str(tmp_path / "cesium.npz")).metadata["retarget"]["inferred"] == decided["inferred"]
