"""Action2Motion's Lie-algebra pose representation and the hierarchical rig it drives.

Two kinematic views of one pose:
- Chain view (Action2Motion): root translation + one so(3) vector per joint. Each kinematic
  chain starts from the identity, so the vectors hold the swing of each bone away from
  its raw rest direction; positions follow from bone lengths alone.
- Rig view: root translation + one parent-relative rotation per joint on the SMPL tree
  (arms children of the collars and spine3), applied to rest offsets, as an armature, BVH
  or glTF skin does it. `joints_to_rig` picks the rotations with the least twist that
  reproduce the joints; at the two branching joints (pelvis, spine3) the rotation is the
  frame of the children, exact whenever the children move rigidly (as in motion capture).
"""
from __future__ import annotations

import numpy as np

from . import _rows as rows
from . import rotations as rot
from .skeleton import BRANCH_FRAMES, CHILDREN, KINEMATIC_CHAINS, LEVELS, NUM_JOINTS, PARENTS, RAW_OFFSETS


def _check_joints(joints: np.ndarray, name: str = "joints", dtype: type[np.floating] | None = np.float64) -> np.ndarray:
    """joints (..., 24, 3) as an array of dtype (None: as given, for callers that convert it once themselves)."""
    j = np.asarray(joints, dtype=dtype)
    if j.ndim < 2 or j.shape[-2:] != (NUM_JOINTS, 3):
        raise ValueError(f"{name} must have shape (..., {NUM_JOINTS}, 3), got {j.shape}")
    return j


def joints_to_lie(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Action2Motion inverse kinematics.

    joints: (..., 24, 3) world positions.
    Returns root_translation (..., 3) and lie (..., 24, 3); lie[..., 0, :] is zero.
    """
    joints = _check_joints(joints)
    local = np.zeros(joints.shape[:-2] + (NUM_JOINTS, 3, 3))
    local[..., :, :, :] = np.eye(3)
    world = {chain: np.broadcast_to(np.eye(3), joints.shape[:-2] + (1, 3, 3)) for chain in KINEMATIC_CHAINS}
    # Link k of every chain at once (the chains are independent: each starts from the identity).
    for k in range(max(len(c) for c in KINEMATIC_CHAINS) - 1):
        chains = [c for c in KINEMATIC_CHAINS if len(c) > k + 1]
        parents = np.array([c[k] for c in chains])
        children = np.array([c[k + 1] for c in chains])
        direction = joints[..., children, :] - joints[..., parents, :]
        swing = rot.rotation_between(np.broadcast_to(RAW_OFFSETS[children], direction.shape), direction)
        before = np.concatenate([world[c] for c in chains], axis=-3)
        local[..., children, :, :] = np.swapaxes(before, -1, -2) @ swing
        world.update({c: swing[..., i:i + 1, :, :] for i, c in enumerate(chains)})
    lie = rot.so3_log(local)
    lie[..., 0, :] = 0.0
    return joints[..., 0, :].copy(), lie


def lie_to_joints(root_translation: np.ndarray, lie: np.ndarray, bone_lengths: np.ndarray) -> np.ndarray:
    """Action2Motion forward kinematics.

    root_translation (..., 3), lie (..., 24, 3), bone_lengths (24,) or (..., 24)
    -> joints (..., 24, 3).
    """
    lie = _check_joints(lie, "lie")
    lead = lie.shape[:-2]
    bones = _chain_bone_rows(lie, bone_lengths)
    joints = np.empty_like(bones)
    joints[:, 0] = _root_rows(root_translation, lead)
    for level in LEVELS[1:]:
        joints[:, level] = joints[:, PARENTS[level]] + bones[:, level]
    return rows.from_rows(joints, lead)


def _root_rows(root_translation: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """(..., 3) -> (3, N)."""
    return np.broadcast_to(np.asarray(root_translation, dtype=np.float64), (*lead, 3)).reshape(-1, 3).T


def _length_rows(bone_lengths: np.ndarray, lead: tuple[int, ...], dtype: type[np.floating] = np.float64) -> np.ndarray:
    """(24,) -> (24, 1); (..., 24) -> (24, N): bone lengths broadcasting along the rows."""
    lengths = np.asarray(bone_lengths, dtype=dtype)
    if lengths.ndim == 1:
        return lengths[:, None]
    return np.ascontiguousarray(np.broadcast_to(lengths, (*lead, NUM_JOINTS)).reshape(-1, NUM_JOINTS).T)


def _chain_bone_rows(lie: np.ndarray, bone_lengths: np.ndarray, dtype: type[np.floating] = np.float64) -> np.ndarray:
    """The chains' bones on rows: lie (..., 24, 3) -> bone rows (3, 24, N) of dtype, joint j's
    bone the vector from its parent to it (the pelvis's: zero)."""
    lengths = _length_rows(bone_lengths, lie.shape[:-2], dtype)
    turn = rows.axis_angle_to_quat(rows.to_rows(lie, dtype))  # (4, 24, N)
    offsets = RAW_OFFSETS.astype(dtype)
    bones = np.empty((3, NUM_JOINTS, turn.shape[-1]), dtype)
    bones[:, 0] = 0.0
    # Each chain starts unturned at its first joint and a joint's rotation turns its own bone
    # (from its parent): bone k is turned by the rotations of joints 1..k. The chains turn
    # independently, so link k of every chain is one operation (few operations, each on many
    # numbers: the Python between them holds the GIL that the conversion's threads share).
    world = turn[:, CHAIN_LINKS[0][0]]
    for k, (links, chains) in enumerate(CHAIN_LINKS):
        if k:
            world = rows.quat_multiply(world[:, chains], turn[:, links])
        bones[:, links] = lengths[links] * rows.quat_rotate(world, offsets[links].T[:, :, None])
    return bones


def _branch_frame(left: np.ndarray, right: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Orthonormal frame (columns x, y, z) with x along left-right and y towards up."""
    x = left - right
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = up - np.sum(up * x, axis=-1, keepdims=True) * x
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], -1)


def _branch_turn_rows(left: np.ndarray, right: np.ndarray, up: np.ndarray, rest_frame: np.ndarray) -> np.ndarray:
    """The rotation taking a branch's rest frame (3, 3), columns x, y, z, onto the frame of its
    children's offsets left, right, up (3, N) rows (_branch_frame's), as quaternion rows (4, N):
    x onto x by the shortest turn, then about x until y meets y."""
    x = left - right
    x /= np.sqrt((x * x).sum(0))
    y = up - (up * x).sum(0) * x
    y /= np.sqrt((y * y).sum(0))
    onto_x = rows.rotation_between_quat(rest_frame[:, 0], x)
    y_turned = rows.quat_rotate(onto_x, rest_frame[:, 1])  # perpendicular to x, as y is
    # y_turned and y both lie across x, so the shortest turn between them is about x; where
    # they are opposite that turn is the half turn about x itself.
    about_x = np.concatenate([(1.0 + (y_turned * y).sum(0))[None], rows.cross(y_turned, y)])
    opposite = about_x[0] < 1e-10
    about_x[0, opposite] = 0.0
    about_x[1:, opposite] = x[:, opposite]
    about_x /= np.sqrt((about_x * about_x).sum(0))
    return rows.quat_multiply(about_x, onto_x)


def joints_to_rig(joints: np.ndarray, rest_offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions -> parent-relative rotations of a rig with the given rest offsets.

    joints (..., 24, 3), rest_offsets (24, 3) parent-relative, rest rotations identity.
    Returns root_translation (..., 3) and local_quat_wxyz (..., 24, 4).
    """
    joints = _check_joints(joints)
    local, _ = _rig_rows_of_joints(joints, rest_offsets)
    return joints[..., 0, :].copy(), rows.from_rows(local, joints.shape[:-2])


def fit_rig(joints: np.ndarray, rest_offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """joints_to_rig together with the joints its rotations give on the rig (the rig's FK,
    which the fit computes on the way): joints (..., 24, 3), rest_offsets (24, 3) ->
    local_quat_wxyz (..., 24, 4), rig joints (..., 24, 3). They equal the input where its
    bones keep the rest lengths and its branches move rigidly; elsewhere they show the fit's error."""
    joints = _check_joints(joints)
    local, rig = _rig_rows_of_joints(joints, rest_offsets)
    return rows.from_rows(local, joints.shape[:-2]), rows.from_rows(rig, joints.shape[:-2])


def _rig_rows_of_joints(joints: np.ndarray, rest_offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """_rig_rows of joint positions (..., 24, 3)."""
    at = rows.to_rows(joints)
    bones = at - at[:, PARENTS.clip(min=0)]
    return _rig_rows(at[:, 0], bones, np.asarray(rest_offsets, dtype=np.float64))


def lie_to_rig(root_translation: np.ndarray, lie: np.ndarray, rest_offsets: np.ndarray,
               dtype: type[np.floating] = np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Action2Motion's pose on the rig: the chains' bones (lie_to_joints with the rest bone
    lengths), their rig rotations (joints_to_rig) and the rig's own forward kinematics, in one
    pass on rows. root_translation (..., 3), lie (..., 24, 3), rest_offsets (24, 3)
    -> joints (..., 24, 3) (the rig's FK, so that rotations and joints agree), local_quat_wxyz
    (..., 24, 4). dtype: the float type of the kinematics and of the rotations returned
    (float32: about 2x faster, half the bytes on every row; for features that are float32 themselves,
    the sampler's). The joints are float64 either way: the body is solved about its pelvis and
    the root added after, so that float32's error stays that of a body's size (under a
    micrometre) however far the motion travels."""
    lie = _check_joints(lie, "lie", dtype=None)  # _chain_bone_rows casts it to dtype once, on its rows
    rest = np.asarray(rest_offsets, dtype=np.float64)
    lead = lie.shape[:-2]
    bones = _chain_bone_rows(lie, np.linalg.norm(rest, axis=-1), dtype)
    local, rig = _rig_rows(np.zeros((3, bones.shape[-1]), dtype), bones, rest.astype(dtype))
    joints = rows.from_rows(rig, lead).astype(np.float64, copy=False)
    joints += np.broadcast_to(np.asarray(root_translation, dtype=np.float64), (*lead, 3))[..., None, :]
    return joints, rows.from_rows(local, lead)


def _rig_rows(root: np.ndarray, bones: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """joints_to_rig on rows: the root's rows (3, N) and each joint's bone from its parent
    (3, 24, N), rest offsets (24, 3) -> the rig's local rotations (4, 24, N) and the joints of
    its forward kinematics (3, 24, N)."""
    n, dtype = bones.shape[-1], bones.dtype
    world = np.empty((4, NUM_JOINTS, n), dtype)
    local = np.zeros((4, NUM_JOINTS, n), dtype)
    local[0] = 1.0  # leaves keep the identity
    rig = np.empty((3, NUM_JOINTS, n), dtype)
    rig[:, 0] = root
    rest_length = np.linalg.norm(rest, axis=-1)
    rest_direction = (rest / np.maximum(rest_length, 1e-12)[:, None]).T[:, :, None]  # (3, 24, 1)
    for level, single, kids, above_leaf in RIG_LEVELS:
        for j in level:
            if j not in BRANCH_FRAMES:
                continue
            left, right, up = BRANCH_FRAMES[j]  # children of j: their bones are their offsets from it
            world[:, j] = _branch_turn_rows(bones[:, left], bones[:, right], bones[:, up],
                                            _branch_frame(rest[left], rest[right], rest[up]))
            parent = PARENTS[j]
            turn = world[:, j] if parent < 0 else rows.quat_multiply(rows.quat_conjugate(world[:, parent]), world[:, j])
            local[:, j] = np.where(turn[0] < 0, -turn, turn)
            for child in CHILDREN[j]:
                rig[:, child] = rig[:, j] + rows.quat_rotate(world[:, j], rest[child])
        if not len(single):
            continue
        # The level's joints with one child, at once (leaves turn nothing: the identity).
        bone = bones[:, kids]
        direction = bone / np.maximum(np.sqrt((bone * bone).sum(0)), 1e-12)
        parent_world = world[:, PARENTS[single]]
        seen = rows.quat_rotate(parent_world, direction, inverse=True)  # in the parent's frame
        turn = rows.rotation_between_quat(rest_direction[:, kids], seen)
        local[:, single] = turn
        keep = ~above_leaf  # a leaf's rotation is the identity: no world rotation is needed above it
        world[:, single[keep]] = rows.quat_multiply(parent_world[:, keep], turn[:, keep])
        # The rotation takes the rest bone onto the bone's direction exactly, so the rig's FK
        # places the child along it at the rest length.
        rig[:, kids] = rig[:, single] + rest_length[kids][:, None] * direction
    return local, rig


def _rig_levels() -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], ...]:
    """Per tree level: its joints, those with one child (not branching), their children, and
    which of those children are leaves."""
    out = []
    for level in LEVELS:
        single = np.array([j for j in level if j not in BRANCH_FRAMES and CHILDREN[j]], dtype=np.int64)
        kids = np.array([CHILDREN[j][0] for j in single], dtype=np.int64)
        out.append((level, single, kids, np.array([not CHILDREN[k] for k in kids], dtype=bool)))
    return tuple(out)


def _chain_links() -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Per link k = 1, 2, ...: the joints at link k of the chains that have one, and where each
    of those chains sits among the chains of link k - 1."""
    out = []
    previous = list(range(len(KINEMATIC_CHAINS)))
    for k in range(1, max(len(c) for c in KINEMATIC_CHAINS)):
        chains = [i for i, c in enumerate(KINEMATIC_CHAINS) if len(c) > k]
        out.append((np.array([KINEMATIC_CHAINS[i][k] for i in chains]), np.array([previous.index(i) for i in chains])))
        previous = chains
    return tuple(out)


RIG_LEVELS = _rig_levels()
CHAIN_LINKS = _chain_links()


def rest_offsets_from_joints(joints: np.ndarray, template: np.ndarray | None = None) -> np.ndarray:
    """A rig rest pose that fits a clip: (T, 24, 3) joints -> (24, 3) rest offsets.

    Bone lengths are the clip's (mean over frames). Children of the branching joints keep
    the clip's own shape in their branch frame (so rigid clips are reproduced exactly);
    every other bone points along the template's rest direction (default T-pose).
    """
    from .skeleton import DEFAULT_REST_OFFSETS

    joints = _check_joints(joints).reshape(-1, NUM_JOINTS, 3)
    template = DEFAULT_REST_OFFSETS if template is None else np.asarray(template, dtype=np.float64)
    offsets = joints - joints[:, PARENTS.clip(min=0), :]
    lengths = np.linalg.norm(offsets, axis=-1).mean(axis=0)
    rest = template / np.maximum(np.linalg.norm(template, axis=-1, keepdims=True), 1e-12) * lengths[:, None]
    rest[0] = 0.0
    for left, right, up in BRANCH_FRAMES.values():
        rel = offsets[:, (left, right, up), :]
        frame = _branch_frame(rel[:, 0], rel[:, 1], rel[:, 2])
        # Express the children in the branch's own frame; that frame is the identity at rest.
        local = np.einsum("tji,tkj->tki", frame, rel).mean(axis=0)
        rest[[left, right, up]] = local
    return rest
