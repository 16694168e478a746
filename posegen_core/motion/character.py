"""A Motion onto someone else's skeleton (a character's armature: Rigify metarig, Mixamo,
Unreal mannequin, any humanoid through a bone map), as per-bone pose rotations in the
skeleton's own convention.

The skeleton is described as Blender describes an armature at rest, in its own space (any
units): per bone its parent, head and tail, and its rest orientation (3x3, columns: the bone's
x, y along the bone, z). A posed bone's armature-space orientation is
    world_b = world_parent · (rest_parent⁻¹ · rest_b) · pose_b,
so pose_b is the bone's rotation relative to its rest, in its own axes.

The transfer is by world-space rotations, so that differences of rest pose (A-pose against the
rig's T-pose) and bone rolls do not matter: each mapped bone turns, in the armature's space,
as its SMPL joint turns in the Motion, after a fixed rotation that lays the bone's rest
direction onto the joint's (towards its child joint). Bones between mapped ones follow their
parent.

The Motion (Y-up, facing +Z, its left at +X) is laid into the skeleton's space by the
character's own axes (character_frame: its left from the right hip to the left, its up along
the spine), never by the armature object's transform, so an object turned, scaled or parented
any way carries the same animation turned with it. The pelvis travels over the floor as the
Motion's root, scaled by the ratio of the legs' lengths; its height comes from the character's
own legs: it is placed, frame by frame, so that the character's feet are as high above where
they stand at rest as the Motion's feet are above where they stand (foot_clearance), so the
feet reach the floor whatever the legs' and feet's proportions.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..errors import PoseGenError
from ..geometry import rotations as rot
from ..geometry.kinematics import local_to_world, rest_joint_positions, rig_world_matrices
from ..geometry.skeleton import BONE_CHILD, JOINT_NAMES, PARENTS
from .motion import Motion
from .retarget import LEG_CHAINS, OPTIONAL_JOINTS, chain_length, detect_joint_map, resolve_joint_map

_J = {name: i for i, name in enumerate(JOINT_NAMES)}


class CharacterError(PoseGenError):
    """The skeleton or the bone map cannot take the motion."""


@dataclasses.dataclass(frozen=True)
class Skeleton:
    """A character's skeleton at rest, in its armature's space.

    names (B,), parents (B,) index or -1, heads and tails (B, 3), rest (B, 3, 3) orientations
    (columns: bone x, y (head to tail), z); parents come before their children.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    rest: np.ndarray

    def __post_init__(self) -> None:
        count = len(self.names)
        shapes = {"parents": (count,), "heads": (count, 3), "tails": (count, 3), "rest": (count, 3, 3)}
        for field, shape in shapes.items():
            if np.shape(getattr(self, field)) != shape:
                raise CharacterError(f"Skeleton.{field} must have shape {shape}, got {np.shape(getattr(self, field))}")
        if any(p >= i for i, p in enumerate(self.parents)):
            raise CharacterError("Skeleton bones must come after their parents")

    def index(self, name: str) -> int:
        return self.names.index(name)


# Rigify's generated rig: ORG- bones follow the metarig's geometry but are driven by constraints,
# so an animation is keyed on the controls an animator would key: per mapped ORG- bone, the
# control that turns it and how that control's head moves (see control_matrix). FK controls
# for the limbs (switched to FK), the neck and the head; the torso carries the whole body. The
# spine's tweak bones turn the lower segments and sit on their heads, since Rigify bends the
# deforming spine between the tweaks' heads; the chest's FK control turns as the segment below
# it, and the upper one carries the chest (and the neck on its tip) onto the target, which
# brings the chest's tweak and the neck's base, hanging from it at rest, onto the joints too.
RIGIFY_CONTROLS: tuple[tuple[str, str, str], ...] = (
    ("ORG-spine", "torso", "rigid"), ("ORG-spine.001", "tweak_spine.001", "follow"),
    ("ORG-spine.002", "spine_fk.002", "rest"), ("ORG-spine.002", "tweak_spine.002", "follow"),
    ("ORG-spine.003", "spine_fk.003", "rigid"), ("ORG-spine.004", "neck", "kept"), ("ORG-spine.006", "head", "kept"),
) + tuple((f"ORG-{bone}.{side}", f"{control}.{side}", "kept") for side in ("L", "R") for bone, control in (
    ("shoulder", "shoulder"), ("upper_arm", "upper_arm_fk"), ("forearm", "forearm_fk"), ("hand", "hand_fk"),
    ("thigh", "thigh_fk"), ("shin", "shin_fk"), ("foot", "foot_fk"), ("toe", "toe_fk")))
RIGIFY_FK_SWITCHES: dict[str, tuple[str, float]] = {
    f"{limb}_parent.{side}": ("IK_FK", 1.0) for limb in ("thigh", "upper_arm") for side in ("L", "R")}


def controls_of(names: Sequence[str], bone_map: dict[str, str]) -> list[tuple[str, str, str]]:
    """[(mapped bone, control, head mode)] for a known control rig (Rigify's generated rig:
    RIGIFY_CONTROLS), or [] where the mapped bones are keyed themselves."""
    present, mapped = set(names), set(bone_map.values())
    controls = [row for row in RIGIFY_CONTROLS if row[0] in mapped and row[1] in present]
    return controls if any(control == "torso" for _, control, _ in controls) else []


def control_matrix(target: np.ndarray, driven_now: np.ndarray, control_now: np.ndarray, head: str = "kept",
                   driven_rest: np.ndarray | None = None, control_rest: np.ndarray | None = None) -> np.ndarray:
    """The armature-space matrix (..., 4, 4) of a control that turns the bone it moves to
    `target`'s orientation, the bone turning with the control: target · driven_now⁻¹ ·
    control_now. The control's head: "kept" where its parent puts it; "rigid" moved with that
    product (the bone follows the control rigidly: the whole body on the torso); "follow" on
    the target's head with the offset it has now (a tweak bone the bone's head sits on).
    "rest": a control that does not move the bone but is to turn as it does (a chain's FK
    control beside its tweak): target · driven_rest⁻¹ · control_rest, from both bones' rest
    matrices (..., 4, 4), its head kept."""
    if head == "rest":
        if driven_rest is None or control_rest is None:
            raise ValueError("head 'rest' needs driven_rest and control_rest")
        out = target @ np.linalg.inv(driven_rest) @ control_rest
    else:
        out = target @ np.linalg.inv(driven_now) @ control_now
    if head in ("kept", "rest"):
        out[..., :3, 3] = control_now[..., :3, 3]
    elif head == "follow":
        out[..., :3, 3] = target[..., :3, 3] + control_now[..., :3, 3] - driven_now[..., :3, 3]
    elif head != "rigid":
        raise ValueError(f"head must be 'kept', 'rigid', 'follow' or 'rest', got {head!r}")
    return out


class MechanismUnsupported(CharacterError):
    """A control rig's mechanism holds a link solve_controls does not model (the controls are
    then solved by letting Blender evaluate the rig)."""


@dataclasses.dataclass(frozen=True)
class MechanismBone:
    """One bone of a control rig as solve_controls models it: its parent (None: none), its rest
    (4, 4) in armature space (Blender's bone.matrix_local), its pose matrix (4, 4) as Blender
    evaluates it with every control at rest (pose_bone.matrix), its own pose (4, 4,
    pose_bone.matrix_basis) and its constraints in order, each (kind, target bone, influence):
    kind "COPY_TRANSFORMS" (world to world), "COPY_TRANSFORMS_LOCAL" (local to local),
    "COPY_ROTATION" or "COPY_SCALE" (world to world, every axis, replacing), any other kind
    not modelled. inherit_rotation: the bone turns with its parent (else only its head is
    carried, its axes stay those of its rest; scales are taken as 1)."""

    parent: str | None
    rest: np.ndarray
    rest_pose: np.ndarray
    basis: np.ndarray
    constraints: tuple[tuple[str, str, float], ...] = ()
    inherit_rotation: bool = True


def _blend(a: np.ndarray, b: np.ndarray, weight: float) -> np.ndarray:
    """Rigid matrices (..., 4, 4) a towards b by weight, as Blender mixes a constraint in by
    its influence: the rotations along the shorter arc, the heads in a line."""
    if weight <= 0.0:
        return a
    shape = np.broadcast_shapes(a.shape, b.shape)
    a, b = np.broadcast_to(a, shape), np.broadcast_to(b, shape)
    if weight >= 1.0:
        return np.array(b)
    out = np.array(a)
    q = rot.quat_wxyz_slerp(rot.matrix_to_quat_wxyz(_unscaled(a)), rot.matrix_to_quat_wxyz(_unscaled(b)), np.asarray(weight))
    scale = (1.0 - weight) * np.linalg.norm(a[..., :3, :3], axis=-2) + weight * np.linalg.norm(b[..., :3, :3], axis=-2)
    out[..., :3, :3] = rot.quat_wxyz_to_matrix(q) * scale[..., None, :]
    out[..., :3, 3] = (1.0 - weight) * a[..., :3, 3] + weight * b[..., :3, 3]
    return out


def _unscaled(m: np.ndarray) -> np.ndarray:
    return m[..., :3, :3] / np.linalg.norm(m[..., :3, :3], axis=-2, keepdims=True)


def solve_controls(bones: dict[str, MechanismBone], controls: Sequence[tuple[str, str, str]],
                   targets: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The poses of a control rig's controls for every frame at once, from the rig's
    mechanism read at rest (bones: MechanismBone of every control, every bone they move and
    every bone their parents and constraints hang on), without evaluating the rig again.

    controls: [(driven bone, control, head mode)] in the order they are solved (parents
    first, as controls_of and control_matrix take them); targets: {driven bone: (T, 4, 4)}.
    Each control is placed by control_matrix from where its parent chain puts it (the chain
    posed at rest, each bone's constraints applied from the controls solved before it), and
    each driven bone follows the control that moves it rigidly, as it does at rest. Returns
    ({control: (T, 4, 4) its pose, as matrix_basis}, {control or driven bone: (T, 4, 4) the
    armature-space matrix Blender should evaluate for it}, the second for checking).
    Raises MechanismUnsupported where the chain holds what is not modelled (another constraint,
    a control with constraints, a control hanging on one solved after it)."""
    frames = len(next(iter(targets.values())))
    keyed = {control for _, control, _ in controls}
    mover = {driven: control for driven, control, head in controls if head != "rest"}
    solved: dict[str, np.ndarray] = {}
    depends_memo: dict[str, bool] = {}
    matrix_memo: dict[str, np.ndarray] = {}

    def bone(name: str) -> MechanismBone:
        if name not in bones:
            raise MechanismUnsupported(f"the rig's mechanism was not read for {name!r}")
        return bones[name]

    def depends(name: str) -> bool:  # moved by any control
        if name not in depends_memo:
            depends_memo[name] = True  # a cycle counts as moving (and fails below)
            b = bone(name)
            depends_memo[name] = (name in keyed or name in mover or (b.parent is not None and depends(b.parent))
                                  or any(target and depends(target) for _, target, _ in b.constraints))
        return depends_memo[name]

    def hung(name: str) -> np.ndarray:  # before its constraints: where its parent puts it, in its own pose
        b = bone(name)
        if b.parent is None:
            return b.rest @ b.basis
        out = matrix(b.parent) @ np.linalg.inv(bone(b.parent).rest) @ b.rest
        if not b.inherit_rotation:  # its head carried by the parent, its axes those of its rest
            out = np.array(out)
            out[..., :3, :3] = b.rest[:3, :3]
        return out @ b.basis

    def matrix(name: str) -> np.ndarray:
        if name in solved:
            return solved[name]
        if name in keyed:
            raise MechanismUnsupported(f"a control hangs on {name!r}, solved after it")
        if name in mover:
            m = mover[name]
            return matrix(m) @ np.linalg.inv(bone(m).rest_pose) @ bone(name).rest_pose
        if not depends(name):
            return bone(name).rest_pose
        if name in matrix_memo:
            return matrix_memo[name]
        b = bone(name)
        out = hung(name)
        for kind, target, influence in b.constraints:
            if influence <= 0.0:
                continue
            if kind == "COPY_TRANSFORMS":
                new = matrix(target)
            elif kind == "COPY_TRANSFORMS_LOCAL":
                t = bone(target)
                if target in keyed or target in mover or t.constraints:
                    raise MechanismUnsupported(f"{name!r} copies the local transform of {target!r}, which moves")
                new = (matrix(b.parent) @ np.linalg.inv(bone(b.parent).rest) if b.parent else np.eye(4)) @ b.rest @ t.basis
            elif kind in ("COPY_ROTATION", "COPY_SCALE"):
                source = matrix(target)
                new = np.array(np.broadcast_to(out, np.broadcast_shapes(out.shape, source.shape)))
                turn, size = (source, out) if kind == "COPY_ROTATION" else (out, source)
                new[..., :3, :3] = _unscaled(turn) * np.linalg.norm(size[..., :3, :3], axis=-2)[..., None, :]
            else:
                raise MechanismUnsupported(f"{name!r} has a {kind} constraint")
            out = _blend(out, new, influence)
        matrix_memo[name] = out
        return out

    basis: dict[str, np.ndarray] = {}
    for driven, control, head in controls:
        if bone(control).constraints:
            raise MechanismUnsupported(f"the control {control!r} has constraints")
        placed = np.broadcast_to(hung(control) @ np.linalg.inv(bone(control).basis), (frames, 4, 4))
        now = placed @ np.linalg.inv(bone(control).rest_pose) @ bone(driven).rest_pose
        new = control_matrix(targets[driven], now, placed, head, bone(driven).rest, bone(control).rest)
        solved[control] = new
        basis[control] = np.linalg.inv(placed) @ new
    expected = {name: np.broadcast_to(matrix(name), (frames, 4, 4)) for name in list(keyed) + list(mover)}
    return basis, expected


def detect_bone_map(skeleton: Skeleton, where: str = "the armature") -> dict[str, str]:
    """{SMPL joint: bone} for a skeleton whose names a known map matches (Rigify, Mixamo,
    Unreal, ...), spelled as the skeleton spells them."""
    return resolve_joint_map(detect_joint_map(list(skeleton.names), where), list(skeleton.names))


def check_bone_map(skeleton: Skeleton, bone_map: dict[str, str]) -> dict[str, int]:
    """{SMPL joint: bone index}; unknown joints, missing bones, a bone used twice or a
    required joint left out raise CharacterError naming them."""
    unknown = sorted(set(bone_map) - set(JOINT_NAMES))
    if unknown:
        raise CharacterError(f"bone map names unknown SMPL joints {unknown}; valid: {', '.join(JOINT_NAMES)}")
    missing = [f"{j} -> {b!r}" for j, b in bone_map.items() if b and b not in skeleton.names]
    if missing:
        raise CharacterError(f"bone map names bones the armature lacks: {', '.join(missing)}")
    used = [b for b in bone_map.values() if b]
    twice = sorted({b for b in used if used.count(b) > 1})
    if twice:
        raise CharacterError(f"bone map uses a bone for several joints: {', '.join(twice)}")
    required = [j for j in JOINT_NAMES if j not in OPTIONAL_JOINTS and not bone_map.get(j)]
    if required:
        raise CharacterError(f"bone map leaves out {', '.join(required)}; map them to bones of the armature")
    return {j: skeleton.index(b) for j, b in bone_map.items() if b}


FOOT_JOINTS = ("left_ankle", "left_foot", "right_ankle", "right_foot")
_SNAP_DEGREES = 30.0


def character_frame(skeleton: Skeleton, bone_map: dict[str, str]) -> np.ndarray:
    """The rotation (3, 3) from PoseGen's world (Y-up, facing +Z, left at +X) into the
    skeleton's space, from the character's own rest: its columns are the character's left (from
    the right hip's head to the left's), up (from between the hips to the neck, made square to
    the left) and front (left x up). Each of left and up within 30 degrees of an axis of the
    skeleton's space is taken as that axis (a leaning spine or uneven hips do not tilt the
    motion), so Z-up armatures get Blender's axes and an FBX import's Y-up bones theirs."""
    index = check_bone_map(skeleton, bone_map)
    heads = skeleton.heads
    hips = heads[index["left_hip"]], heads[index["right_hip"]]
    left = hips[0] - hips[1]
    up = heads[index["neck"]] - 0.5 * (hips[0] + hips[1])
    if np.linalg.norm(left) < 1e-9 or np.linalg.norm(np.cross(left, up)) < 1e-9 * np.linalg.norm(up):
        raise CharacterError("the character's hips coincide or lie along its spine; map left_hip, right_hip and "
                             "neck to the bones at those joints")

    def unit(v: np.ndarray) -> np.ndarray:
        return v / np.linalg.norm(v)

    def snapped(v: np.ndarray, taken: int = -1) -> tuple[np.ndarray, int]:
        axis = int(np.argmax(np.abs(v)))
        if axis != taken and abs(v[axis]) >= np.cos(np.radians(_SNAP_DEGREES)):
            return np.sign(v[axis]) * np.eye(3)[axis], axis
        return v, -1

    left = unit(left)
    up = unit(up - (up @ left) * left)
    left, taken = snapped(left)
    up = unit(up - (up @ left) * left)
    up, _ = snapped(up, taken)
    left = unit(left - (left @ up) * up)
    return np.stack([left, up, np.cross(left, up)], 1)


def foot_clearance(motion: Motion, blend_seconds: float = 0.1) -> np.ndarray:
    """(T,) how high the Motion's feet are above where they stand: 0 while a foot stands (its
    toe planted in that frame: footlock.toe_contacts, near the clip's floor and slow),
    elsewhere the least height of its ankles and toes, each above its own lowest over the clip
    (where it stands on the floor), faded in over blend_seconds beside the contacts (no jump
    where a foot lifts). The flight of a jump or a run; the sway of a standing clip's feet is
    left out."""
    from .footlock import FootLockOptions, toe_contacts

    heights = motion.joints[:, [_J[j] for j in FOOT_JOINTS], 1]
    clearance = (heights - heights.min(axis=0)).min(axis=1)
    # A single frame counts (it sets the body's height, it pins nothing).
    standing = toe_contacts(motion.joints, motion.fps, FootLockOptions(min_contact_frames=1)).any(axis=1)
    if not standing.any():
        return clearance
    frame = np.arange(len(clearance), dtype=np.float64)
    before = np.maximum.accumulate(np.where(standing, frame, -np.inf))  # the last contact so far
    after = np.minimum.accumulate(np.where(standing, frame, np.inf)[::-1])[::-1]  # the next one
    distance = np.minimum(frame - before, after - frame)  # frames to the nearest contact
    fade = np.clip(distance / (max(1.0, round(blend_seconds * motion.fps)) + 1.0), 0.0, 1.0)
    return clearance * fade * fade * (3.0 - 2.0 * fade)


def retarget_motion(motion: Motion, skeleton: Skeleton, bone_map: dict[str, str],
                    to_skeleton: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The motion on the skeleton: pose rotations (T, B, 4) WXYZ of every bone (identity for
    bones that only follow), and the pelvis bone's pose location (T, 3) in its own rest axes,
    skeleton units (its ancestors stay at rest).

    to_skeleton (3, 3): the rotation from PoseGen's Y-up world into the skeleton's space
    (default: character_frame, the character's own axes); scale is taken from the legs. Over
    the floor the pelvis travels as the motion's root, scaled; its height puts the lowest of the
    character's foot points (heads and tails of the ankle and foot bones), each against its rest
    height, as high as foot_clearance puts the motion's, scaled.
    """
    index = check_bone_map(skeleton, bone_map)
    to_sk = character_frame(skeleton, bone_map) if to_skeleton is None else np.asarray(to_skeleton, np.float64)
    frames, bones = motion.num_frames, len(skeleton.names)
    # The motion's joints turn, in the skeleton's space: C W_j C^-1.
    source_world = to_sk @ rig_world_matrices(motion.local_quat_wxyz) @ to_sk.T  # (T, 24, 3, 3)
    bind = rest_joint_positions(motion.rest_offsets)
    joint_of = {b: JOINT_NAMES.index(j) for j, b in index.items()}
    # Bones that are not mapped turn with their parent: each bone's nearest mapped ancestor
    # (itself if mapped; -1: none, at rest) carries its turn, and its rest alignment.
    carrier = np.full(bones, -1)
    for b in range(bones):
        p = skeleton.parents[b]
        carrier[b] = b if b in joint_of else (carrier[p] if p >= 0 else -1)
    mapped = sorted(joint_of)
    slot = {b: k for k, b in enumerate(mapped)}
    align = np.zeros((len(mapped), 3, 3))
    for b in mapped:  # parents first, so a leaf can take its parent's alignment
        j, p = joint_of[b], skeleton.parents[b]
        child = BONE_CHILD.get(j)
        if child is None:  # a leaf joint (head, toes, hands): aligned as its parent bone
            align[slot[b]] = align[slot[carrier[p]]] if p >= 0 and carrier[p] >= 0 else np.eye(3)
        else:
            align[slot[b]] = rot.rotation_between(skeleton.tails[b] - skeleton.heads[b], to_sk @ (bind[child] - bind[j]))
    world = source_world[:, [joint_of[b] for b in mapped]] @ align  # (T, M, 3, 3) turns from rest
    # pose_b = rest_b^-1 world_parent^-1 world_b rest_b (the parent's own rest cancels out); the
    # parent's turn is its carrier's. Bones that only follow have the identity.
    parent_carrier = np.array([carrier[skeleton.parents[b]] if skeleton.parents[b] >= 0 else -1 for b in mapped])
    parent_world = np.where((parent_carrier >= 0)[None, :, None, None],
                            world[:, [slot.get(c, 0) for c in parent_carrier]], np.eye(3))
    rest = skeleton.rest
    mapped_rest = rest[mapped]
    pose = np.swapaxes(mapped_rest, -1, -2)[None] @ np.swapaxes(parent_world, -1, -2) @ world @ mapped_rest[None]
    quats = np.zeros((frames, bones, 4))
    quats[..., 0] = 1.0
    quats[:, mapped] = rot.quat_wxyz_sign_continuous(rot.matrix_to_quat_wxyz(pose))
    # The pelvis: over the floor, the motion's root travel scaled by the legs and turned into the
    # skeleton's space; up, as high as puts the character's feet where the motion's are.
    pelvis = index["pelvis"]
    scale = leg_scale(skeleton, index, motion.rest_offsets)
    travel = motion.root_translation - bind[0]
    travel[:, 1] = 0.0
    up = to_sk[:, 1] / np.linalg.norm(to_sk[:, 1])
    # The feet's points (heads and tails of the ankle and foot bones) with the pelvis at rest:
    # down each leg, a bone's head hangs from its SMPL parent's bone and turns with it.
    heads, tails = skeleton.heads, skeleton.tails
    lowest = np.full(frames, np.inf)
    for side in ("left", "right"):
        pelvis_b, hip, knee, ankle, foot = (index[j] for j in ("pelvis", f"{side}_hip", f"{side}_knee", f"{side}_ankle",
                                                                f"{side}_foot"))
        # points: the five heads down the leg, then the ankle's and the foot's tails; each offset
        # from its parent point turned by the bone it hangs from
        hung = [(pelvis_b, heads[hip] - heads[pelvis_b]), (hip, heads[knee] - heads[hip]),
                (knee, heads[ankle] - heads[knee]), (ankle, heads[foot] - heads[ankle]),
                (ankle, tails[ankle] - heads[ankle]), (foot, tails[foot] - heads[foot])]
        offsets = np.zeros((frames, 1 + len(hung), 3))
        offsets[:, 0] = heads[pelvis_b]
        for k, (bone, offset) in enumerate(hung, start=1):
            offsets[:, k] = world[:, slot[bone]] @ offset
        points, _ = local_to_world((-1, 0, 1, 2, 3, 3, 4), offsets)
        rest_points = np.stack([heads[ankle], heads[foot], tails[ankle], tails[foot]])
        lowest = np.minimum(lowest, ((points[:, 3:] - rest_points) @ up).min(axis=1))
    lift = scale * foot_clearance(motion) - lowest  # (T,) the pelvis up from its rest
    location = (travel @ to_sk.T * scale + lift[:, None] * up) @ rest[pelvis]  # into the pelvis bone's rest axes
    return quats, location


def leg_scale(skeleton: Skeleton, index: dict[str, int], rest_offsets: np.ndarray) -> float:
    """The character's legs (skeleton units) per metre of a motion's legs with rest_offsets:
    the scale retarget_motion gives the pelvis's travel. index: check_bone_map's."""
    legs = np.zeros((1, len(JOINT_NAMES), 3))
    for joint in {j for chain in LEG_CHAINS for j in chain}:
        legs[0, _J[joint]] = skeleton.heads[index[joint]]
    bind = rest_joint_positions(rest_offsets)[None]
    return sum(chain_length(legs, c) for c in LEG_CHAINS) / sum(chain_length(bind, c) for c in LEG_CHAINS)


def world_ground_to_motion(points_xz: np.ndarray, skeleton: Skeleton, bone_map: dict[str, str],
                           rest_offsets: np.ndarray, to_world: np.ndarray) -> tuple[np.ndarray, float]:
    """Where a motion (of rest_offsets, pelvis starting over the origin) must go for
    retarget_motion to put the character's pelvis over the given ground points of the scene:
    points_xz (K, 2) in PoseGen's world (Y-up metres) -> (K, 2) in the motion's, and the
    world's metres per metre of the motion (a speed along the path divides by it). to_world
    (4, 4): armature space -> PoseGen's world, as character_to_motion takes it. The character
    stands upright in the world (its up is the world's)."""
    index = check_bone_map(skeleton, bone_map)
    to_world = np.asarray(to_world, np.float64)
    to_sk = character_frame(skeleton, bone_map)
    scale = leg_scale(skeleton, index, rest_offsets)
    points = np.asarray(points_xz, np.float64)
    world = np.stack([points[:, 0], np.zeros(len(points)), points[:, 1]], axis=1)
    armature = (world - to_world[:3, 3]) @ np.linalg.inv(to_world[:3, :3]).T
    travel = (armature - skeleton.heads[index["pelvis"]]) @ to_sk / scale  # the inverse of retarget_motion's pelvis
    return travel[:, [0, 2]], float(scale * np.cbrt(abs(np.linalg.det(to_world[:3, :3]))))


def world_motion_to_character(motion: Motion, skeleton: Skeleton, bone_map: dict[str, str],
                              to_world: np.ndarray) -> Motion:
    """A motion placed in PoseGen's world (a pose read off the character, its rest the
    character's as it stands in the world; a motion to key back between its keys) as
    retarget_motion must receive it for the character to stand and face there: all of it,
    rest included, turned by the inverse of the turn from the motion's frame into the world
    (the armature's turn and character_frame), and its pelvis over world_ground_to_motion's
    points. to_world as world_ground_to_motion takes it."""
    from .directing import direction_to_heading, yaw_to_quat_wxyz

    ground, _ = world_ground_to_motion(motion.root_translation[:, [0, 2]], skeleton, bone_map, motion.rest_offsets,
                                       to_world)
    forward = np.asarray(to_world, np.float64)[:3, :3] @ character_frame(skeleton, bone_map)[:, 2]  # the motion's +Z
    turn = yaw_to_quat_wxyz(-direction_to_heading(forward[[0, 2]]))
    # A change of frame, not a turn of the body on its rest: every rotation conjugated, the rest
    # offsets and the root turned (so the rest faces +Z, as the retargeting takes a motion's rest).
    quats = rot.quat_wxyz_multiply(rot.quat_wxyz_multiply(turn, motion.local_quat_wxyz), rot.quat_wxyz_conjugate(turn))
    matrix = rot.quat_wxyz_to_matrix(turn)
    root = motion.root_translation @ matrix.T
    root[:, [0, 2]] = ground
    return Motion.from_rotations(root, quats, motion.rest_offsets @ matrix.T, motion.fps, action=motion.action,
                                 style=motion.style, metadata=motion.metadata)


BLENDER_ROTATION_MODES = ("QUATERNION", "XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "AXIS_ANGLE")


def _euler_continuous(angles: np.ndarray) -> np.ndarray:
    """Euler angles (T, 3) of R_i(a) R_j(b) R_k(c), each frame swapped for the equivalent set
    nearest the frame before's: a, b, c each shifted by whole turns, or (a + pi, pi - b, c + pi)."""
    out = np.array(angles, np.float64)
    for t in range(1, len(out)):
        best, distance = out[t], np.inf
        for candidate in (out[t], out[t] + np.array([np.pi, np.pi - 2.0 * out[t, 1], np.pi])):
            candidate = candidate + 2.0 * np.pi * np.round((out[t - 1] - candidate) / (2.0 * np.pi))
            if np.abs(candidate - out[t - 1]).sum() < distance:
                best, distance = candidate, np.abs(candidate - out[t - 1]).sum()
        out[t] = best
    return out


def rotation_mode_values(quat_wxyz: np.ndarray, mode: str) -> np.ndarray:
    """A bone's pose rotations (T, 4) WXYZ as Blender keys them in the bone's rotation mode,
    continuous from frame to frame (keys that interpolate without flips):
    "QUATERNION": (T, 4) WXYZ, signs continuous; an Euler order ("XYZ" ... "ZYX", Blender's:
    "XYZ" turns about X first, R = Rz Ry Rx): (T, 3) angles about X, Y, Z, each frame the
    equivalent set nearest the frame before's; "AXIS_ANGLE": (T, 4) angle and unit axis, the
    axis kept on one side and the angle unwrapped."""
    q = rot.quat_wxyz_sign_continuous(np.asarray(quat_wxyz, np.float64).reshape(-1, 4))
    if mode == "QUATERNION":
        return q
    if mode == "AXIS_ANGLE":
        norm = np.linalg.norm(q[:, 1:], axis=-1)
        angle = 2.0 * np.arctan2(norm, q[:, 0])
        axis = np.zeros((len(q), 3))
        previous = np.array([0.0, 1.0, 0.0])  # Blender's axis at rest
        for t in range(len(q)):
            if norm[t] > 1e-9:
                axis[t] = q[t, 1:] / norm[t]
                if axis[t] @ previous < 0.0:  # the same turn the other way about the other side
                    axis[t], angle[t] = -axis[t], -angle[t]
            else:
                axis[t] = previous
            previous = axis[t]
        return np.concatenate([np.unwrap(angle)[:, None], axis], 1)
    if mode not in BLENDER_ROTATION_MODES:
        raise CharacterError(f"unknown rotation mode {mode!r}; valid: {', '.join(BLENDER_ROTATION_MODES)}")
    order = mode[::-1]  # Blender's XYZ is R = Rz Ry Rx: rotations' order ZYX
    angles = _euler_continuous(rot.matrix_to_euler(rot.quat_wxyz_to_matrix(q), order))
    out = np.zeros((len(q), 3))
    out[:, ["XYZ".index(a) for a in order]] = angles
    return out


def posed_matrices(skeleton: Skeleton, pose_quat_wxyz: np.ndarray, location: np.ndarray | None = None,
                   pelvis: int = 0) -> np.ndarray:
    """Armature-space matrices (T, B, 4, 4) of the posed bones, as Blender's pose_bone.matrix:
    rotation columns the bone's posed axes, translation its head. The pelvis bone's location
    (T, 3, in its rest axes; None: at rest) moves it and what hangs from it; its ancestors
    stay at rest."""
    pose = rot.quat_wxyz_to_matrix(pose_quat_wxyz)
    rest = skeleton.rest
    parents = skeleton.parents
    # Each bone's rotation from its rest, in armature space, and its head's offset from its parent's.
    turns = rest @ pose @ np.swapaxes(rest, -1, -2)
    offsets = np.array([skeleton.heads[b] - (skeleton.heads[p] if p >= 0 else 0.0) for b, p in enumerate(parents)])
    offsets = np.broadcast_to(offsets, pose.shape[:-1]).copy()
    if location is not None:
        offsets[:, pelvis] += location @ rest[pelvis].T
    heads, turned = local_to_world(parents, offsets, turns)
    out = np.zeros(pose.shape[:2] + (4, 4))
    out[..., :3, :3] = turned @ rest
    out[..., :3, 3] = heads
    out[..., 3, 3] = 1.0
    return out


def posed_heads(skeleton: Skeleton, pose_quat_wxyz: np.ndarray, location: np.ndarray, pelvis: int) -> np.ndarray:
    """Bone head positions (T, B, 3) of the posed skeleton, in its space (see posed_matrices)."""
    return posed_matrices(skeleton, pose_quat_wxyz, location, pelvis)[..., :3, 3]


def bone_directions(skeleton: Skeleton, pose_quat_wxyz: np.ndarray, bones: Sequence[int]) -> np.ndarray:
    """Unit head-to-tail directions (T, len(bones), 3) of posed bones, in the skeleton's space."""
    bones = list(bones)
    axes = posed_matrices(skeleton, pose_quat_wxyz)[..., :3, 1][:, bones]  # the bone's y axis runs head to tail
    return axes / np.linalg.norm(axes, axis=-1, keepdims=True)


def joint_targets(skeleton: Skeleton, bone_map: dict[str, str], pose_quat_wxyz: np.ndarray,
                  location: np.ndarray) -> np.ndarray:
    """Armature-space matrices (T, B, 4, 4) the mapped bones of a retargeted pose must reach:
    their orientations as posed_matrices gives them, their heads along the body (each mapped
    bone's head hangs from the bone of its nearest mapped SMPL ancestor, turning with it) rather
    than along the armature's parenting, which on a control rig (Rigify's generated one) runs
    through mechanism bones. Unmapped bones keep posed_matrices' values."""
    index = check_bone_map(skeleton, bone_map)
    pelvis = index["pelvis"]
    out = posed_matrices(skeleton, pose_quat_wxyz, location, pelvis)
    for j, joint in enumerate(JOINT_NAMES):  # parents first
        if joint == "pelvis" or joint not in index:
            continue
        p = PARENTS[j]
        while JOINT_NAMES[p] not in index:  # only optional joints are unmapped: their parents are mapped
            p = PARENTS[p]
        b, a = index[joint], index[JOINT_NAMES[p]]
        turn = out[:, a, :3, :3] @ skeleton.rest[a].T
        out[:, b, :3, 3] = out[:, a, :3, 3] + turn @ (skeleton.heads[b] - skeleton.heads[a])
    return out


def character_to_motion(skeleton: Skeleton, bone_map: dict[str, str], posed: np.ndarray, to_world: np.ndarray,
                        fps: float, **labels) -> Motion:
    """The character's animation as a Motion, for PoseGen's writers (BVH, glTF, pose guides).

    posed (T, B, 4, 4): the armature-space matrices of its bones frame by frame, as Blender
    evaluates them (pose_bone.matrix: keys, constraints and drivers applied); to_world (4, 4):
    armature space -> PoseGen's world (Y-up metres), a rotation times a uniform scale plus a
    shift. The Motion's rest is the character's own (its proportions, its A- or T-pose): each
    joint at its mapped bone's head (an unmapped optional joint at its parent bone's tail), so
    the Motion's joints are the bones' heads wherever a mapped bone's Blender parent is the
    bone of its SMPL parent joint. Each joint turns as its bone turns from rest.
    """
    index = check_bone_map(skeleton, bone_map)
    posed = np.asarray(posed, np.float64)
    if posed.ndim != 4 or posed.shape[1:] != (len(skeleton.names), 4, 4):
        raise CharacterError(f"posed bone matrices must have shape (T, {len(skeleton.names)}, 4, 4), got {posed.shape}")
    to_world = np.asarray(to_world, np.float64)
    scale = np.cbrt(abs(np.linalg.det(to_world[:3, :3])))
    turn_to_world = to_world[:3, :3] / scale

    def place(points: np.ndarray) -> np.ndarray:
        return points @ to_world[:3, :3].T + to_world[:3, 3]

    rest_joints = np.zeros((len(JOINT_NAMES), 3))
    turns = np.zeros((len(posed), len(JOINT_NAMES), 3, 3))
    for j, joint in enumerate(JOINT_NAMES):  # parents first
        if joint in index:
            b = index[joint]
            rest_joints[j] = place(skeleton.heads[b])
            axes = posed[:, b, :3, :3] / np.linalg.norm(posed[:, b, :3, :3], axis=-2, keepdims=True)  # without bone scale
            turns[:, j] = turn_to_world @ axes @ skeleton.rest[b].T @ turn_to_world.T
        else:  # an optional joint the character lacks: at the tail of its parent's bone, turning with it
            parent = PARENTS[j]  # always mapped: spine2 and the wrists are required
            rest_joints[j] = place(skeleton.tails[index[JOINT_NAMES[parent]]])
            turns[:, j] = turns[:, parent]
    offsets = rest_joints.copy()
    offsets[1:] -= rest_joints[PARENTS[1:]]
    local = turns.copy()
    local[:, 1:] = np.swapaxes(turns[:, PARENTS[1:]], -1, -2) @ turns[:, 1:]
    root = place(posed[:, index["pelvis"], :3, 3])
    return Motion.from_rotations(root, rot.quat_wxyz_sign_continuous(rot.matrix_to_quat_wxyz(local)), offsets, fps, **labels)
