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

from . import rotations as rot
from .kinematics import local_to_world
from .skeleton import BRANCH_FRAMES, CHILDREN, KINEMATIC_CHAINS, LEVELS, NUM_JOINTS, PARENTS, RAW_OFFSETS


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
    lengths = np.asarray(bone_lengths, dtype=np.float64)
    local = rot.so3_exp(lie)
    bones = np.broadcast_to(lengths[..., None] * RAW_OFFSETS, lie.shape)
    joints = np.zeros(lie.shape, dtype=np.float64)
    joints[..., 0, :] = root_translation
    for chain in KINEMATIC_CHAINS:
        # Each chain starts unturned at its first joint and a joint's rotation turns its own
        # bone (from its parent), so along the chain node k carries joint k+1's rotation (the
        # last node's turns nothing).
        c = list(chain)
        offsets = np.concatenate([joints[..., c[:1], :], bones[..., c[1:], :]], axis=-2)
        turns = local[..., c[1:] + c[-1:], :, :]
        positions = local_to_world(tuple(range(-1, len(c) - 1)), offsets, turns)[0]
        joints[..., c[1:], :] = positions[..., 1:, :]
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
    rest = np.asarray(rest_offsets, dtype=np.float64)
    lead = joints.shape[:-2]
    world = np.zeros(lead + (NUM_JOINTS, 3, 3))
    local = np.zeros(lead + (NUM_JOINTS, 4))
    local[..., 0] = 1.0  # leaves keep the identity
    for level in LEVELS:
        # One array operation for the level's single-child joints; branch joints one by one.
        single = [j for j in level if j not in BRANCH_FRAMES and CHILDREN[j]]
        for j in level:
            if j in BRANCH_FRAMES:
                left, right, up = BRANCH_FRAMES[j]
                offset = joints[..., (left, right, up), :] - joints[..., j, None, :]
                now = _branch_frame(offset[..., 0, :], offset[..., 1, :], offset[..., 2, :])
                at_rest = _branch_frame(rest[left], rest[right], rest[up])
                world[..., j, :, :] = now @ at_rest.T
                turn = world[..., j, :, :]
                if PARENTS[j] >= 0:
                    turn = np.swapaxes(world[..., PARENTS[j], :, :], -1, -2) @ turn
                local[..., j, :] = rot.matrix_to_quat_wxyz(turn)
            elif not CHILDREN[j]:
                world[..., j, :, :] = world[..., PARENTS[j], :, :]
        if single:
            js = np.array(single)
            kids = np.array([CHILDREN[j][0] for j in single])
            parent_world = world[..., PARENTS[js], :, :]
            d_parent = np.einsum("...ji,...j->...i", parent_world, joints[..., kids, :] - joints[..., js, :])
            # Kept as quaternions (the rig's output): no matrix to convert back at the end.
            local[..., js, :] = rot.rotation_between_quat_wxyz(np.broadcast_to(rest[kids], d_parent.shape), d_parent)
            world[..., js, :, :] = parent_world @ rot.quat_wxyz_to_matrix(local[..., js, :])
    return joints[..., 0, :].copy(), local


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
