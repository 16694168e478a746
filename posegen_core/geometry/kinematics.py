"""Forward kinematics of the rig: the one place where parent-relative rotations and offsets on
the SMPL tree (or any skeleton's, or a glTF scene's node transforms) become world rotations
and joint positions. Motion, the BVH and glTF readers, the glTF writer and the Blender rig use
it; the Lie representation's chain kinematics live in lie.py.

Y-up metres; quaternions WXYZ.
"""
from __future__ import annotations

import numpy as np

from ..errors import PoseGenError
from . import rotations as rot
from .skeleton import BONE_CHILD, LEVELS, NUM_JOINTS, PARENTS


def local_to_world(parents, local_t: np.ndarray, local_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of any skeleton whose parents come before their children (a BVH's).

    parents (J,) (-1 for roots), local_t (..., J, 3) offsets or translations, local_r
    (..., J, 3, 3) parent-relative rotations -> world positions (..., J, 3), rotations (..., J, 3, 3).
    """
    world_p = np.zeros(local_t.shape)
    world_r = np.zeros(local_r.shape)
    for j, p in enumerate(parents):
        if p < 0:
            world_p[..., j, :] = local_t[..., j, :]
            world_r[..., j, :, :] = local_r[..., j, :, :]
        else:
            world_p[..., j, :] = world_p[..., p, :] + np.einsum("...ij,...j->...i", world_r[..., p, :, :], local_t[..., j, :])
            world_r[..., j, :, :] = world_r[..., p, :, :] @ local_r[..., j, :, :]
    return world_p, world_r


def local_to_world_matrices(parents, local: np.ndarray) -> np.ndarray:
    """Forward kinematics of affine node transforms (a glTF scene's, scale and all): parents
    (N,) (-1 for roots, parents before their children), local (..., N, 4, 4) -> world
    (..., N, 4, 4)."""
    world = np.empty(local.shape)
    for j, p in enumerate(parents):
        world[..., j, :, :] = local[..., j, :, :] if p < 0 else world[..., p, :, :] @ local[..., j, :, :]
    return world


def rest_joint_positions(rest_offsets: np.ndarray) -> np.ndarray:
    """(24, 3) rest offsets -> (24, 3) rest (bind) positions, feet on y = 0."""
    rest = np.asarray(rest_offsets, dtype=np.float64)
    pos = np.zeros((NUM_JOINTS, 3))
    for level in LEVELS[1:]:
        pos[level] = pos[PARENTS[level]] + rest[level]
    pos[:, 1] -= pos[:, 1].min()
    return pos


def rig_world_matrices(local_quat_wxyz: np.ndarray) -> np.ndarray:
    """World rotations of the rig's joints: local_quat_wxyz (..., 24, 4) -> (..., 24, 3, 3)."""
    q = np.asarray(local_quat_wxyz, dtype=np.float64)
    if q.ndim < 2 or q.shape[-2:] != (NUM_JOINTS, 4):
        raise PoseGenError(f"local_quat_wxyz must have shape (..., {NUM_JOINTS}, 4), got {q.shape}")
    world = rot.quat_wxyz_to_matrix(q)
    for level in LEVELS[1:]:
        world[..., level, :, :] = world[..., PARENTS[level], :, :] @ world[..., level, :, :]
    return world


def rig_to_joints(root_translation: np.ndarray, local_quat_wxyz: np.ndarray, rest_offsets: np.ndarray) -> np.ndarray:
    """Hierarchical forward kinematics of the rig.

    root_translation (..., 3), local_quat_wxyz (..., 24, 4), rest_offsets (24, 3) or, for
    offsets that change per frame (glTF node translations), (..., 24, 3) -> joints (..., 24, 3).
    """
    world = rig_world_matrices(local_quat_wxyz)
    rest = np.asarray(rest_offsets, dtype=np.float64)
    joints = np.zeros(world.shape[:-2] + (3,))
    joints[..., 0, :] = root_translation
    for level in LEVELS[1:]:
        parents = PARENTS[level]
        joints[..., level, :] = joints[..., parents, :] + np.einsum("...ij,...j->...i", world[..., parents, :, :], rest[..., level, :])
    return joints


def bone_tails(rest_offsets: np.ndarray) -> np.ndarray:
    """(24, 3) rest offsets -> (24, 3) the tail of each joint's bone in the bind pose (feet on
    y = 0): its BONE_CHILD joint; a leaf's bone continues its incoming bone by half its length."""
    rest = np.asarray(rest_offsets, dtype=np.float64)
    heads = rest_joint_positions(rest)
    return np.array([heads[BONE_CHILD[j]] if j in BONE_CHILD else heads[j] + 0.5 * rest[j] for j in range(NUM_JOINTS)])


def local_to_bone_quat_wxyz(local_quat_wxyz: np.ndarray, bone_rest: np.ndarray) -> np.ndarray:
    """The rig's parent-relative rotations (..., 24, 4), whose rest frames are the world's, as
    rotations in bones' own axes (a bone with rest orientation B turns by B^-1 q B), for
    bones whose rest orientations (24, 3, 3) are not the identity (Blender's joint-to-joint
    bones)."""
    b = rot.matrix_to_quat_wxyz(np.asarray(bone_rest, dtype=np.float64))
    return rot.quat_wxyz_multiply(rot.quat_wxyz_conjugate(b), rot.quat_wxyz_multiply(local_quat_wxyz, b))


def bone_to_local_quat_wxyz(bone_quat_wxyz: np.ndarray, bone_rest: np.ndarray) -> np.ndarray:
    """The inverse of local_to_bone_quat_wxyz: B q B^-1."""
    b = rot.matrix_to_quat_wxyz(np.asarray(bone_rest, dtype=np.float64))
    return rot.quat_wxyz_multiply(b, rot.quat_wxyz_multiply(bone_quat_wxyz, rot.quat_wxyz_conjugate(b)))
