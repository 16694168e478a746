"""Retargeting onto a character's skeleton (posegen_core.character), without Blender: rest-pose
and roll differences, other units and axes, bone maps."""
import numpy as np
import pytest

from posegen_core import rotations as rot
from posegen_core.character import (
    CharacterError,
    Skeleton,
    bone_directions,
    character_to_motion,
    check_bone_map,
    detect_bone_map,
    posed_heads,
    posed_matrices,
    retarget_motion,
)
from posegen_core.generator import Generator
from posegen_core.kinematics import rest_joint_positions
from posegen_core.retarget import MIXAMO_MAP
from posegen_core.skeleton import JOINT_NAMES, PARENTS

Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # Y-up -> Z-up
DIRECTION_CHILD = {0: 3, 9: 12} | {j: c for c in range(24) for j in [PARENTS[c]] if j >= 0 and j not in (0, 9)}


def character(motion, scale=120.0, a_pose_deg=40.0, seed=0, extra_spine=False):
    """A Mixamo-named skeleton from the motion's rest skeleton: `scale` units per metre, arms
    lowered into an A-pose, random bone rolls, Z-up; optionally an unmapped bone between the
    neck and the head."""
    bind = rest_joint_positions(motion.rest_offsets) * scale
    heads = bind.copy()
    for side, sign in (("left", 1.0), ("right", -1.0)):
        shoulder = bind[JOINT_NAMES.index(f"{side}_shoulder")]
        turn = rot.axis_angle_to_matrix(np.array([0.0, 0.0, -sign * np.deg2rad(a_pose_deg)]))
        for part in ("elbow", "wrist", "hand"):
            j = JOINT_NAMES.index(f"{side}_{part}")
            heads[j] = shoulder + turn @ (bind[j] - shoulder)
    tails = np.array([heads[DIRECTION_CHILD[j]] if j in DIRECTION_CHILD else heads[j] + 0.5 * (heads[j] - heads[PARENTS[j]])
                      for j in range(24)])
    names = [f"mixamorig:{MIXAMO_MAP[j]}" for j in JOINT_NAMES]
    parents = list(PARENTS)
    if extra_spine:  # split the neck: Neck (head at the neck joint) -> Neck1 (unmapped) -> Head
        neck, head = JOINT_NAMES.index("neck"), JOINT_NAMES.index("head")
        mid = 0.5 * (heads[neck] + heads[head])
        tails[neck] = mid
        names.append("mixamorig:Neck1")
        heads, tails = np.vstack([heads, mid]), np.vstack([tails, heads[head]])
        parents.append(neck)
        parents[head] = 24
        order = list(range(15)) + [24] + list(range(15, 24))  # the new bone before the head's children
        index = {old: new for new, old in enumerate(order)}
        names = [names[i] for i in order]
        heads, tails = heads[order], tails[order]
        parents = [index[parents[i]] if parents[i] >= 0 else -1 for i in order]
    rng = np.random.default_rng(seed)
    rest = []
    for h, t in zip(heads, tails):
        y = (t - h) / np.linalg.norm(t - h)
        x = np.cross(y, rng.normal(size=3))
        x /= np.linalg.norm(x)
        rest.append(np.stack([x, y, np.cross(x, y)], 1))
    return Skeleton(tuple(names), np.array(parents), heads @ Z_UP.T, tails @ Z_UP.T, Z_UP @ np.array(rest))


@pytest.fixture(scope="module")
def walk():
    return Generator.load().generate("walk", frames=40, seed=1)[0]


def test_bones_point_as_the_motions_bones_whatever_the_rest_pose_and_rolls(walk):
    skeleton = character(walk)
    bone_map = detect_bone_map(skeleton)
    assert bone_map["left_elbow"] == "mixamorig:LeftForeArm" and len(bone_map) == 24
    quats, location = retarget_motion(walk, skeleton, bone_map, to_skeleton=Z_UP)
    assert np.allclose(np.linalg.norm(quats, axis=-1), 1.0)
    for j, child in DIRECTION_CHILD.items():
        source = (walk.joints[:, child] - walk.joints[:, j]) @ Z_UP.T
        source /= np.linalg.norm(source, axis=-1, keepdims=True)
        target = bone_directions(skeleton, quats, [skeleton.index(bone_map[JOINT_NAMES[j]])])[:, 0]
        assert np.degrees(np.arccos(np.clip(np.sum(source * target, -1), -1, 1))).max() < 1e-4, JOINT_NAMES[j]
    # Same proportions (scaled): every joint lands on the motion's, scaled, in the character's units.
    heads = posed_heads(skeleton, quats, location, skeleton.index(bone_map["pelvis"]))
    bind = rest_joint_positions(walk.rest_offsets)
    want = (walk.joints - bind[0]) @ Z_UP.T * 120.0 + skeleton.heads[0]
    assert np.abs(heads - want).max() < 1e-6


def test_bones_between_mapped_ones_follow_their_parent(walk):
    skeleton = character(walk, extra_spine=True)
    bone_map = detect_bone_map(skeleton)
    assert "mixamorig:Neck1" not in bone_map.values()
    quats, _ = retarget_motion(walk, skeleton, bone_map, to_skeleton=Z_UP)
    assert np.allclose(np.abs(quats[:, skeleton.index("mixamorig:Neck1"), 0]), 1.0)  # no turn of its own


def test_root_travel_scales_with_the_legs(walk):
    small, large = character(walk, scale=100.0), character(walk, scale=150.0)
    _, loc_small = retarget_motion(walk, small, detect_bone_map(small), Z_UP)
    _, loc_large = retarget_motion(walk, large, detect_bone_map(large), Z_UP)
    assert np.allclose(loc_large, 1.5 * loc_small)


def _z_up_units_to_world(skeleton, motion, scale=120.0):
    """The affine map from the character's space (Z-up, `scale` units per metre, its pelvis at
    its own rest head) back onto the motion's world, its pelvis at the motion's rest pelvis."""
    to_world = np.eye(4)
    to_world[:3, :3] = Z_UP.T / scale
    to_world[:3, 3] = rest_joint_positions(motion.rest_offsets)[0] - Z_UP.T @ skeleton.heads[0] / scale
    return to_world


def test_a_characters_animation_reads_back_as_the_motion_it_was_given(walk):
    skeleton = character(walk)
    bone_map = detect_bone_map(skeleton)
    quats, location = retarget_motion(walk, skeleton, bone_map, to_skeleton=Z_UP)
    posed = posed_matrices(skeleton, quats, location, skeleton.index(bone_map["pelvis"]))
    back = character_to_motion(skeleton, bone_map, posed, _z_up_units_to_world(skeleton, walk), walk.fps, action="walk")
    assert back.action == "walk" and back.num_frames == walk.num_frames
    assert np.abs(back.joints - walk.joints).max() < 1e-6
    # Its rest is the character's: the A-pose's arms hang 40 degrees below the T-pose's.
    arm = back.rest_offsets[JOINT_NAMES.index("left_elbow")]
    t_arm = walk.rest_offsets[JOINT_NAMES.index("left_elbow")]
    cos = arm @ t_arm / np.linalg.norm(arm) / np.linalg.norm(t_arm)
    assert np.degrees(np.arccos(cos)) == pytest.approx(40.0, abs=1e-6)


def test_an_optional_joint_the_character_lacks_sits_at_its_parent_bones_tail(walk):
    skeleton = character(walk)
    bone_map = {k: v for k, v in detect_bone_map(skeleton).items() if k != "spine3"}
    quats, location = retarget_motion(walk, skeleton, bone_map, to_skeleton=Z_UP)
    posed = posed_matrices(skeleton, quats, location, skeleton.index(bone_map["pelvis"]))
    to_world = _z_up_units_to_world(skeleton, walk)
    back = character_to_motion(skeleton, bone_map, posed, to_world, walk.fps)
    heads = posed[..., :3, 3] @ to_world[:3, :3].T + to_world[:3, 3]
    for joint, bone in bone_map.items():
        assert np.abs(back.joints[:, JOINT_NAMES.index(joint)] - heads[:, skeleton.index(bone)]).max() < 1e-6, joint
    with pytest.raises(CharacterError, match="shape \\(T, 24, 4, 4\\)"):
        character_to_motion(skeleton, bone_map, posed[:, :3], to_world, walk.fps)


def test_bad_bone_maps_are_named(walk):
    skeleton = character(walk)
    bone_map = detect_bone_map(skeleton)
    with pytest.raises(CharacterError, match="lacks: left_knee -> 'mixamorig:LeftKnee'"):
        check_bone_map(skeleton, {**bone_map, "left_knee": "mixamorig:LeftKnee"})
    with pytest.raises(CharacterError, match="several joints: mixamorig:Hips"):
        check_bone_map(skeleton, {**bone_map, "spine1": "mixamorig:Hips"})
    with pytest.raises(CharacterError, match="leaves out left_wrist"):
        check_bone_map(skeleton, {k: v for k, v in bone_map.items() if k != "left_wrist"})
    with pytest.raises(CharacterError, match="unknown SMPL joints \\['tail'\\]"):
        check_bone_map(skeleton, {**bone_map, "tail": "mixamorig:Hips"})
