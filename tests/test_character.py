"""Retargeting onto a character's skeleton (posegen_core.motion.character), without Blender: rest-pose
and roll differences, other units and axes, bone maps."""
import numpy as np
import pytest

from posegen_core.geometry import rotations as rot
from posegen_core.geometry.kinematics import rest_joint_positions
from posegen_core.geometry.skeleton import JOINT_NAMES, PARENTS
from posegen_core.motion.character import (
    CharacterError,
    Skeleton,
    bone_directions,
    character_to_motion,
    check_bone_map,
    detect_bone_map,
    posed_heads,
    posed_matrices,
    retarget_motion,
    world_ground_to_motion,
)
from posegen_core.motion.motion import Motion
from posegen_core.motion.retarget import MIXAMO_MAP
from posegen_core.sampler.generator import Generator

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
    # Same proportions (scaled): every joint lands on the motion's, scaled, in the character's
    # units, over the floor; up, the whole body stands where the character's feet put it.
    heads = posed_heads(skeleton, quats, location, skeleton.index(bone_map["pelvis"]))
    bind = rest_joint_positions(walk.rest_offsets)
    # (To 1e-4 units, a micrometre at this scale: the generated joints come from float32
    # kinematics, the heads from its rotations.)
    want = (walk.joints - bind[0]) @ Z_UP.T * 120.0 + skeleton.heads[0]
    assert np.abs(heads - want)[..., :2].max() < 1e-4
    shift = heads[..., 2] - want[..., 2]
    assert np.abs(shift - shift[:, :1]).max() < 1e-4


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


def test_a_path_in_the_scene_maps_to_where_the_motion_must_walk(walk):
    """The character (150 units per metre of the motion's legs, in an armature scaled to 0.01,
    turned 90 degrees and moved) walks the scene's ground points when the motion walks the
    points world_ground_to_motion gives: its pelvis lands on them, and 1.5 m of the scene is a
    metre of the motion."""
    skeleton = character(walk, scale=150.0)
    bone_map = detect_bone_map(skeleton)
    turn = rot.axis_angle_to_matrix(np.array([0.0, np.pi / 2, 0.0]))
    to_world = np.eye(4)
    to_world[:3, :3] = turn @ Z_UP.T * 0.01
    to_world[:3, 3] = [3.0, 0.0, -2.0]
    points = np.array([[3.0, -2.0], [3.5, 1.0], [6.0, 2.0], [4.0, 4.0]])
    ground, metres = world_ground_to_motion(points, skeleton, bone_map, walk.rest_offsets, to_world)
    assert metres == pytest.approx(1.5)
    root = np.repeat(walk.root_translation[:1], len(points), axis=0)
    root[:, [0, 2]] = ground
    moved = type(walk).from_rotations(root, walk.local_quat_wxyz[:len(points)], walk.rest_offsets, walk.fps)
    _, location = retarget_motion(moved, skeleton, bone_map)
    pelvis = check_bone_map(skeleton, bone_map)["pelvis"]
    armature = skeleton.heads[pelvis] + location @ skeleton.rest[pelvis].T
    world = armature @ to_world[:3, :3].T + to_world[:3, 3]
    assert np.abs(world[:, [0, 2]] - points).max() < 1e-9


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
    # The motion it was given, up to the height its feet put the pelvis at, frame by frame.
    assert np.abs(back.joints - walk.joints)[..., [0, 2]].max() < 1e-6
    shift = back.joints[..., 1] - walk.joints[..., 1]
    assert np.abs(shift - shift[:, :1]).max() < 1e-6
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


def test_names_that_compare_equal_resolve_to_the_original_bone():
    from posegen_core.motion.retarget import RIGIFY_MAP, resolve_joint_map

    names = ["DEF-thigh.L", "thigh.L", "ORG-thigh.L", "DEF-shin.L"]
    resolved = resolve_joint_map(RIGIFY_MAP, names)
    assert resolved["left_hip"] == "ORG-thigh.L" and resolved["left_knee"] == "DEF-shin.L"
    assert resolve_joint_map(RIGIFY_MAP, ["thigh.L", "DEF-thigh.L"])["left_hip"] == "thigh.L"


def test_rigify_controls_are_found_only_on_a_generated_rig():
    from posegen_core.motion.character import RIGIFY_CONTROLS, controls_of
    from posegen_core.motion.retarget import RIGIFY_MAP

    bone_map = {"pelvis": "ORG-spine", "left_hip": "ORG-thigh.L", "left_knee": "ORG-shin.L"}
    names = ["root", "torso", "thigh_fk.L", "ORG-spine", "ORG-thigh.L", "ORG-shin.L"]
    assert controls_of(names, bone_map) == [("ORG-spine", "torso", "rigid"), ("ORG-thigh.L", "thigh_fk.L", "kept")]
    assert controls_of([n for n in names if n != "torso"], bone_map) == []  # no torso: not a generated rig
    assert controls_of(["spine", "thigh.L"], {"pelvis": "spine", "left_hip": "thigh.L"}) == []  # the metarig
    assert {bone for bone, _, _ in RIGIFY_CONTROLS} == {f"ORG-{bone}" for bone in RIGIFY_MAP.values()}  # each has a control


def _random_pose(rng):
    m = np.eye(4)
    m[:3, :3] = rot.axis_angle_to_matrix(rng.normal(size=3))
    m[:3, 3] = rng.normal(size=3)
    return m


@pytest.mark.parametrize("head", ["rigid", "kept", "follow"])
def test_control_matrix_brings_a_rigidly_driven_bone_to_its_target(head):
    from posegen_core.motion.character import control_matrix

    rng = np.random.default_rng(3)
    control, offset, target = _random_pose(rng), _random_pose(rng), _random_pose(rng)
    driven = control @ offset  # the bone follows the control rigidly
    new = control_matrix(target, driven, control, head)
    lands = new @ offset
    assert np.allclose(lands[:3, :3], target[:3, :3])  # the bone turns onto the target
    if head == "rigid":
        assert np.allclose(lands, target)
    elif head == "kept":
        assert np.allclose(new[:3, 3], control[:3, 3])
    else:  # the control keeps its offset from the bone's head, which lands on the target's
        assert np.allclose(new[:3, 3] - target[:3, 3], control[:3, 3] - driven[:3, 3])
    with pytest.raises(ValueError, match="'kept', 'rigid', 'follow' or 'rest'"):
        control_matrix(target, driven, control, "moved")


def test_control_matrix_rest_turns_a_control_as_a_bone_it_does_not_move():
    """'rest': the control turns from its rest as the bone turns from its own (Rigify's chest
    FK control beside the tweak that carries the bone), whatever either stands at now."""
    from posegen_core.motion.character import control_matrix

    rng = np.random.default_rng(4)
    driven_rest, control_rest, target, driven_now, control_now = (_random_pose(rng) for _ in range(5))
    new = control_matrix(target, driven_now, control_now, "rest", driven_rest, control_rest)
    turn = target[:3, :3] @ driven_rest[:3, :3].T  # the bone's turn from its rest, in armature space
    assert np.allclose(new[:3, :3], turn @ control_rest[:3, :3]) and np.allclose(new[:3, 3], control_now[:3, 3])
    with pytest.raises(ValueError, match="needs driven_rest and control_rest"):
        control_matrix(target, driven_now, control_now, "rest")


def test_joint_targets_hang_heads_from_the_body_not_from_mechanism_bones(walk):
    from posegen_core.motion.character import joint_targets

    skeleton = character(walk)
    bone_map = detect_bone_map(skeleton)
    quats, location = retarget_motion(walk, skeleton, bone_map, to_skeleton=Z_UP)
    plain = joint_targets(skeleton, bone_map, quats, location)
    assert np.allclose(plain, posed_matrices(skeleton, quats, location, skeleton.index(bone_map["pelvis"])))
    # The same skeleton with the left knee's bone parented to a mechanism bone at the root, as
    # a control rig's ORG- bones are: its pose no longer says where the knee is, the body does.
    knee = skeleton.index(bone_map["left_knee"])
    names = skeleton.names + ("MCH-knee",)
    parents = np.append(skeleton.parents, -1)
    parents[knee] = len(names) - 1
    order = [len(names) - 1] + list(range(len(names) - 1))
    index = {old: new for new, old in enumerate(order)}
    rigged = Skeleton(tuple(names[i] for i in order), np.array([index[parents[i]] if parents[i] >= 0 else -1 for i in order]),
                      np.vstack([skeleton.heads, skeleton.heads[knee]])[order], np.vstack([skeleton.tails, skeleton.tails[knee]])[order],
                      np.concatenate([skeleton.rest, skeleton.rest[knee][None]])[order])
    quats2, location2 = retarget_motion(walk, rigged, bone_map, to_skeleton=Z_UP)
    targets = joint_targets(rigged, bone_map, quats2, location2)
    for joint in ("left_knee", "left_ankle", "right_knee"):
        b, b2 = skeleton.index(bone_map[joint]), rigged.index(bone_map[joint])
        assert np.allclose(targets[:, b2], plain[:, b], atol=1e-9), joint


def _turned(skeleton, turn):
    """The skeleton with its armature space turned (heads, tails and rest orientations)."""
    return Skeleton(skeleton.names, skeleton.parents, skeleton.heads @ turn.T, skeleton.tails @ turn.T, turn @ skeleton.rest)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_motion_is_laid_on_the_characters_own_axes(walk, axis):
    """character_frame reads the character's left and up from its hips and spine (a Z-up
    armature: Blender's axes), so the retargeted pose (bone-local rotations and the pelvis's
    location in its own axes) is the same whichever way the skeleton's space is turned."""
    from posegen_core.motion.character import character_frame

    skeleton = character(walk)
    bone_map = detect_bone_map(skeleton)
    assert np.allclose(character_frame(skeleton, bone_map), Z_UP)
    turn = np.round(rot.axis_angle_to_matrix(np.eye(3)[axis] * np.pi / 2))
    turned = _turned(skeleton, turn)
    assert np.allclose(character_frame(turned, bone_map), turn @ Z_UP)
    quats, location = retarget_motion(walk, skeleton, bone_map)
    quats2, location2 = retarget_motion(walk, turned, bone_map)
    assert np.abs(quats2 - quats).max() < 1e-9 and np.abs(location2 - location).max() < 1e-9
    # A leaning spine and uneven hips (10 degrees off) do not tilt the motion.
    lean = rot.axis_angle_to_matrix(np.array([0.17, 0.0, 0.1]))
    heads = skeleton.heads.copy()
    spine = [skeleton.index(bone_map[j]) for j in ("spine1", "spine2", "spine3", "neck", "head")]
    heads[spine] = (heads[spine] - heads[0]) @ lean.T + heads[0]
    leaning = Skeleton(skeleton.names, skeleton.parents, heads, skeleton.tails, skeleton.rest)
    assert np.allclose(character_frame(leaning, bone_map), Z_UP)


def _long_legged(walk):
    """The Mixamo-named character with other legs than the motion's: thighs 0.8 times, shins
    1.4 times as long, in a 100-units-per-metre Z-up space."""
    skeleton = character(walk, scale=100.0)
    heads, tails = skeleton.heads.copy(), skeleton.tails.copy()
    for side in ("Left", "Right"):
        index = {part: skeleton.index(f"mixamorig:{side}{part}") for part in ("UpLeg", "Leg", "Foot", "ToeBase")}
        below = [index["Leg"], index["Foot"], index["ToeBase"]]
        thigh = heads[index["Leg"]] - heads[index["UpLeg"]]
        heads[below] -= 0.2 * thigh
        tails[index["UpLeg"]] -= 0.2 * thigh
        tails[below[1:]] -= 0.2 * thigh
        shin = heads[index["Foot"]] - heads[index["Leg"]]
        heads[below[1:]] += 0.4 * shin
        tails[below] += 0.4 * shin
    floor = heads[:, 2].min()
    heads[:, 2] -= floor
    tails[:, 2] -= floor
    return Skeleton(skeleton.names, skeleton.parents, heads, tails, skeleton.rest)


def _foot_heights(skeleton, bone_map, quats, location):
    """(T,) how high the feet are above where they stand at rest: the least height of their
    points (heads and tails of the ankle and foot bones) each above its rest height, in the
    skeleton's units (Z-up); and the pelvis bone's head height (T,)."""
    posed = posed_matrices(skeleton, quats, location, skeleton.index(bone_map["pelvis"]))
    rest = posed_matrices(skeleton, np.tile([1.0, 0.0, 0.0, 0.0], (1, len(skeleton.names), 1)))
    points, at_rest = [], []
    for joint in ("left_ankle", "left_foot", "right_ankle", "right_foot"):
        b = skeleton.index(bone_map[joint])
        for m, out in ((posed, points), (rest, at_rest)):
            turn = m[:, b, :3, :3] @ skeleton.rest[b].T
            out += [m[:, b, 2, 3], m[:, b, 2, 3] + (turn @ (skeleton.tails[b] - skeleton.heads[b]))[:, 2]]
    return (np.array(points) - np.array(at_rest)).min(0), posed[:, skeleton.index(bone_map["pelvis"]), 2, 3]


def _with_a_hop(motion, start: int = 24, stop: int = 36, height: float = 0.12):
    """The motion with its whole body lifted in a parabola of `height` metres over frames
    start..stop: a hop, both feet off the ground (the data's runs lift the lower toe only 2.5-8
    cm, mostly within what counts as standing)."""
    joints = motion.joints.copy()
    t = np.arange(stop - start) / (stop - start - 1)
    joints[start:stop, :, 1] += (4 * height * t * (1 - t))[:, None]
    return Motion.from_joints(joints, motion.fps, rest_offsets=motion.rest_offsets)


@pytest.mark.parametrize("action", ["wave-right-hand", "walk", "run", "hop"])
def test_feet_stand_where_they_stand_at_rest_on_other_legs(action):
    """On legs of other proportions than the motion's (thighs 0.8, shins 1.4 times): the feet as
    high over where they stand as the motion's, scaled; standing, the lowest foot point stays
    within 1 cm of its rest height in every frame (3-6 cm up with the root's height scaled as
    its travel); in a walk the standing foot within 2 cm of the floor in 95% of the frames; a
    hop's flight lifts it as the motion's does."""
    from posegen_core.motion.character import foot_clearance

    motion = Generator.load().generate("walk" if action == "hop" else action, frames=60, seed=3)[0]
    if action == "hop":
        motion = _with_a_hop(motion)
    skeleton = _long_legged(motion)
    bone_map = detect_bone_map(skeleton)
    quats, location = retarget_motion(motion, skeleton, bone_map)
    low, pelvis = _foot_heights(skeleton, bone_map, quats, location)
    low /= 100.0  # metres
    clearance = foot_clearance(motion)
    legs = float(np.sum([np.linalg.norm(skeleton.heads[skeleton.index(f"mixamorig:{s}{b}")]
                                        - skeleton.heads[skeleton.index(f"mixamorig:{s}{a}")])
                         for s in ("Left", "Right") for a, b in (("UpLeg", "Leg"), ("Leg", "Foot"))]))
    bind = rest_joint_positions(motion.rest_offsets)
    source = sum(np.linalg.norm(bind[JOINT_NAMES.index(f"{s}_{b}")] - bind[JOINT_NAMES.index(f"{s}_{a}")])
                 for s in ("left", "right") for a, b in (("hip", "knee"), ("knee", "ankle")))
    assert np.abs(low - clearance * legs / source / 100.0).max() < 1e-6  # the feet as high as the motion's, scaled
    if action == "wave-right-hand":
        assert np.abs(low).max() < 0.01
    elif action == "walk":
        assert np.mean(np.abs(low) < 0.02) >= 0.95 and np.median(np.abs(low)) < 0.005
    elif action == "hop":
        assert low.max() > 0.05  # the flight
    # The old placement (the root's height scaled as its travel) floated the feet: 3-6 cm up.
    travel_only = (motion.root_translation[:, 1] - bind[0, 1]) * legs / source + skeleton.heads[0, 2]
    if action == "wave-right-hand":
        assert (travel_only - pelvis).min() > 2.5  # centimetres


def test_foot_clearance_is_nought_while_a_foot_stands_and_fades_in():
    from posegen_core.motion.character import foot_clearance
    from posegen_core.motion.footlock import toe_contacts

    motion = _with_a_hop(Generator.load().generate("walk", frames=60, seed=3)[0])
    clearance = foot_clearance(motion)
    contacts = toe_contacts(motion.joints, motion.fps).any(axis=1)
    assert contacts.any() and (clearance[contacts] == 0).all() and clearance.max() > 0.05
    feet = motion.joints[:, [JOINT_NAMES.index(j) for j in ("left_ankle", "left_foot", "right_ankle", "right_foot")], 1]
    raw = (feet - feet.min(0)).min(1)
    assert (clearance <= raw + 1e-12).all()
    assert np.abs(np.diff(clearance)).max() < 1.5 * np.abs(np.diff(raw)).max()  # no jump where a foot lifts


@pytest.mark.parametrize("mode", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "AXIS_ANGLE", "QUATERNION"])
def test_rotation_mode_values_key_the_same_turns_without_jumps(mode):
    """Keys in a bone's own rotation mode (Blender's: Euler "XYZ" turns about X first, R = Rz Ry
    Rx): the same rotations, and from frame to frame no jump (one and a half turns about the
    outer axis go on past pi instead of wrapping to -pi; the axis of an axis-angle stays on its side)."""
    from posegen_core.motion.character import rotation_mode_values

    t = np.linspace(0.0, 1.0, 120)[:, None]
    outer = "XYZ".index(mode[2]) if mode[0] in "XYZ" else 2
    wobble = np.concatenate([0.3 * np.sin(4 * t), 0.4 * np.cos(3 * t), 0.2 * np.sin(5 * t)], 1)
    wobble[:, outer] = 0.0
    spin = np.zeros((len(t), 3))
    spin[:, outer] = 3.0 * np.pi * t[:, 0]
    quats = rot.quat_wxyz_multiply(rot.axis_angle_to_quat_wxyz(spin), rot.axis_angle_to_quat_wxyz(wobble))
    quats[::7] *= -1  # either sign of a quaternion is the same turn
    values = rotation_mode_values(quats, mode)
    want = rot.quat_wxyz_to_matrix(quats)

    def about(axis, angle):
        return rot.axis_angle_to_matrix(np.eye(3)[axis] * angle[:, None])

    steps = np.abs(np.diff(values, axis=0))
    if mode == "QUATERNION":
        got = rot.quat_wxyz_to_matrix(values)
    elif mode == "AXIS_ANGLE":
        assert np.allclose(np.linalg.norm(values[:, 1:], axis=-1), 1.0)
        got = rot.axis_angle_to_matrix(values[:, 1:] * values[:, :1])
        steps = steps[np.abs(np.sin(values[1:, 0] / 2)) > 0.3]  # the axis of a near-rest turn may swing
    else:
        axes = ["XYZ".index(a) for a in mode]
        got = about(axes[2], values[:, axes[2]]) @ about(axes[1], values[:, axes[1]]) @ about(axes[0], values[:, axes[0]])
        assert np.ptp(values[:, outer]) > 2.5 * np.pi
    assert np.abs(got - want).max() < 1e-9
    assert steps.max() < 0.15, steps.max()
    with pytest.raises(CharacterError, match="unknown rotation mode 'QUAT'"):
        rotation_mode_values(quats, "QUAT")


def _mechanism_rig(constraints=(("COPY_ROTATION", "root", 0.5),)):
    """A small control rig: a torso control carrying an ORG bone, and an FK control on a
    mechanism bone under the torso that half copies the (still) root's rotation, carrying the
    second ORG bone; all at rest with the identity turn."""
    from posegen_core.motion.character import MechanismBone

    def placed(z):
        m = np.eye(4)
        m[2, 3] = z
        return m

    rests = {"root": (None, placed(0.0)), "torso": (None, placed(1.0)), "org_a": ("torso", placed(1.0)),
             "mch": ("torso", placed(1.5)), "fk_b": ("mch", placed(1.5)), "org_b": ("fk_b", placed(1.5))}
    return {name: MechanismBone(parent, rest, rest, np.eye(4), tuple(constraints) if name == "mch" else ())
            for name, (parent, rest) in rests.items()}


def test_solve_controls_from_a_mechanism():
    """Every frame's controls at once from a rig's mechanism: the torso carries its ORG bone
    onto the target, head and turn; the FK control under a bone that half copies another's
    rotation turns its ORG bone to the target's turn, and the pose it is given is the one
    that, under that mechanism bone, puts it where the solve says."""
    from posegen_core.motion.character import solve_controls

    rng = np.random.default_rng(0)
    frames = 5
    quats = rng.normal(size=(2, frames, 4))
    turns = rot.quat_wxyz_to_matrix(quats / np.linalg.norm(quats, axis=-1, keepdims=True))
    targets = {name: np.tile(np.eye(4), (frames, 1, 1)) for name in ("org_a", "org_b")}
    for k, name in enumerate(targets):
        targets[name][:, :3, :3] = turns[k]
    targets["org_a"][:, :3, 3] = rng.normal(size=(frames, 3))
    bones = _mechanism_rig()
    basis, expected = solve_controls(bones, [("org_a", "torso", "rigid"), ("org_b", "fk_b", "kept")], targets)
    np.testing.assert_allclose(expected["org_a"], targets["org_a"], atol=1e-12)
    np.testing.assert_allclose(expected["org_b"][:, :3, :3], turns[1], atol=1e-12)
    mch = expected["torso"] @ np.linalg.inv(bones["torso"].rest) @ bones["mch"].rest
    half = rot.quat_wxyz_slerp(rot.matrix_to_quat_wxyz(mch[:, :3, :3]), np.array([1.0, 0.0, 0.0, 0.0]), np.full(frames, 0.5))
    mch[:, :3, :3] = rot.quat_wxyz_to_matrix(half)
    np.testing.assert_allclose(mch @ basis["fk_b"], expected["fk_b"], atol=1e-12)
    np.testing.assert_allclose(expected["org_b"][:, :3, 3], mch[:, :3, 3], atol=1e-12)  # its head kept


def test_solve_controls_refuses_what_it_does_not_model():
    from posegen_core.motion.character import MechanismUnsupported, solve_controls

    targets = {name: np.tile(np.eye(4), (2, 1, 1)) for name in ("org_a", "org_b")}
    rows = [("org_a", "torso", "rigid"), ("org_b", "fk_b", "kept")]
    with pytest.raises(MechanismUnsupported, match="IK"):
        solve_controls(_mechanism_rig((("IK (IK)", "root", 1.0),)), rows, targets)
    with pytest.raises(MechanismUnsupported, match="solved after"):
        solve_controls(_mechanism_rig((("COPY_ROTATION", "fk_b", 1.0),)), rows, targets)
