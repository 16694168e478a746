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
from .skeleton import BRANCH_FRAMES, CHILDREN, KINEMATIC_CHAINS, NUM_JOINTS, PARENTS, RAW_OFFSETS


def _check_joints(joints: np.ndarray, name: str = "joints") -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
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
    return rows.from_rows(_chain_joint_rows(root_translation, lie, bone_lengths), lead)


def _length_rows(bone_lengths: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """(24,) -> (24, 1); (..., 24) -> (24, N): bone lengths broadcasting along the rows."""
    lengths = np.asarray(bone_lengths, dtype=np.float64)
    if lengths.ndim == 1:
        return lengths[:, None]
    return np.ascontiguousarray(np.broadcast_to(lengths, (*lead, NUM_JOINTS)).reshape(-1, NUM_JOINTS).T)


def _chain_joint_rows(root_translation: np.ndarray, lie: np.ndarray, bone_lengths: np.ndarray) -> np.ndarray:
    """lie_to_joints on rows: root (..., 3), lie (..., 24, 3) -> joint rows (3, 24, N)."""
    lead = lie.shape[:-2]
    lengths = _length_rows(bone_lengths, lead)
    turn = rows.axis_angle_to_quat(rows.to_rows(lie))  # (4, 24, N)
    joints = np.empty((3, NUM_JOINTS, turn.shape[-1]))
    joints[:, 0] = np.broadcast_to(np.asarray(root_translation, dtype=np.float64), (*lead, 3)).reshape(-1, 3).T
    for chain in KINEMATIC_CHAINS:
        # Each chain starts unturned at its first joint and a joint's rotation turns its own
        # bone (from its parent): bone k is turned by the rotations of joints 1..k.
        world = turn[:, chain[1]]
        for k in range(1, len(chain)):
            j = chain[k]
            if k > 1:
                world = rows.quat_multiply(world, turn[:, j])
            axis = int(np.argmax(np.abs(RAW_OFFSETS[j])))  # the raw offsets are signed unit axes
            joints[:, j] = joints[:, chain[k - 1]] + (lengths[j] * RAW_OFFSETS[j, axis]) * rows.quat_axis(world, axis)
    return joints


def _branch_frame(left: np.ndarray, right: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Orthonormal frame (columns x, y, z) with x along left-right and y towards up."""
    x = left - right
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = up - np.sum(up * x, axis=-1, keepdims=True) * x
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], -1)


def joints_to_rig(joints: np.ndarray, rest_offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions -> parent-relative rotations of a rig with the given rest offsets.

    joints (..., 24, 3), rest_offsets (24, 3) parent-relative, rest rotations identity.
    Returns root_translation (..., 3) and local_quat_wxyz (..., 24, 4).
    """
    joints = _check_joints(joints)
    local, _ = _rig_rows(rows.to_rows(joints), np.asarray(rest_offsets, dtype=np.float64))
    return joints[..., 0, :].copy(), rows.from_rows(local, joints.shape[:-2])


def lie_to_rig(root_translation: np.ndarray, lie: np.ndarray, rest_offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Action2Motion's pose on the rig: the chains' joints (lie_to_joints with the rest bone
    lengths), their rig rotations (joints_to_rig) and the rig's own forward kinematics, in one
    pass on rows. root_translation (..., 3), lie (..., 24, 3), rest_offsets (24, 3)
    -> joints (..., 24, 3) (the rig's FK, so that rotations and joints agree), local_quat_wxyz
    (..., 24, 4)."""
    lie = _check_joints(lie, "lie")
    rest = np.asarray(rest_offsets, dtype=np.float64)
    chain = _chain_joint_rows(root_translation, lie, np.linalg.norm(rest, axis=-1))
    local, rig = _rig_rows(chain, rest)
    return rows.from_rows(rig, lie.shape[:-2]), rows.from_rows(local, lie.shape[:-2])


def _rig_rows(joints: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """joints_to_rig on rows: joint rows (3, 24, N), rest offsets (24, 3) -> the rig's local
    rotations (4, 24, N) and the joints of its forward kinematics (3, 24, N)."""
    n = joints.shape[-1]
    world = np.empty((4, NUM_JOINTS, n))
    local = np.zeros((4, NUM_JOINTS, n))
    local[0] = 1.0  # leaves keep the identity
    rig = np.empty((3, NUM_JOINTS, n))
    rig[:, 0] = joints[:, 0]
    for j in range(NUM_JOINTS):  # parents come before their children
        parent = PARENTS[j]
        if j in BRANCH_FRAMES:
            left, right, up = BRANCH_FRAMES[j]
            offset = (joints[:, (left, right, up)] - joints[:, j, None]).transpose(1, 2, 0)
            now = _branch_frame(offset[0], offset[1], offset[2])
            world[:, j] = rot.matrix_to_quat_wxyz(now @ _branch_frame(rest[left], rest[right], rest[up]).T).T
            turn = world[:, j] if parent < 0 else rows.quat_multiply(rows.quat_conjugate(world[:, parent]), world[:, j])
            local[:, j] = np.where(turn[0] < 0, -turn, turn)
            for child in CHILDREN[j]:
                rig[:, child] = rig[:, j] + rows.quat_rotate(world[:, j], rest[child])
        elif CHILDREN[j]:  # leaves turn nothing (identity) and no bone hangs from them
            kid = CHILDREN[j][0]
            bone = joints[:, kid] - joints[:, j]
            direction = bone / np.maximum(np.sqrt((bone * bone).sum(0)), 1e-12)
            seen = rows.quat_rotate(rows.quat_conjugate(world[:, parent]), direction)  # in the parent's frame
            local[:, j] = rows.rotation_between_quat(rest[kid] / np.linalg.norm(rest[kid]), seen)
            if CHILDREN[kid]:  # a leaf's own rotation is the identity: it needs no world rotation above it
                world[:, j] = rows.quat_multiply(world[:, parent], local[:, j])
            # The rotation takes the rest bone onto the joints' direction exactly, so the rig's
            # FK places the child along it at the rest length.
            rig[:, kid] = rig[:, j] + np.linalg.norm(rest[kid]) * direction
    return local, rig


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
