"""Forward kinematics: local_to_world is the one numpy place where parent-relative rotations
and offsets (on the SMPL tree, any file's skeleton, a glTF scene's nodes, a character's bones,
the Lie representation's chains) become world rotations and positions; the rig's helpers here,
lie.py, the BVH and glTF readers, the character and directing call it. (Training has a torch
copy of the Lie chains, train/model.py's features_to_joints, for its gradients.)

Y-up metres; quaternions WXYZ.
"""
from __future__ import annotations

import functools
from typing import overload

import numpy as np

from ..errors import PoseGenError
from . import rotations as rot
from .skeleton import BONE_CHILD, NUM_JOINTS, PARENTS


@functools.lru_cache(maxsize=64)
def _levels(parents: tuple[int, ...]) -> tuple[tuple[np.ndarray | int, np.ndarray | int], ...]:
    """The non-root joints grouped by depth, with their parents: a level depends only on earlier
    levels, so each is one array operation (a lone joint by its index: views, not copies, along
    a chain)."""
    depth: list[int] = []
    for j, p in enumerate(parents):
        if p >= j:
            raise PoseGenError(f"joint {j}'s parent {p} does not come before it")
        depth.append(0 if p < 0 else depth[p] + 1)
    out = []
    for d in range(1, max(depth, default=0) + 1):
        joints = [j for j, dj in enumerate(depth) if dj == d]
        out.append((joints[0], parents[joints[0]]) if len(joints) == 1 else (np.array(joints), np.array(parents)[joints]))
    return tuple(out)


@overload
def local_to_world(parents, local_t: np.ndarray, local_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
@overload
def local_to_world(parents, local_t: np.ndarray, local_r: None = None) -> tuple[np.ndarray, None]: ...
@overload
def local_to_world(parents, local_t: None, local_r: np.ndarray) -> tuple[None, np.ndarray]: ...
def local_to_world(parents, local_t, local_r=None):
    """Forward kinematics of any skeleton whose parents come before their children, the one
    numpy place that does it.

    parents (J,) (-1 for roots); local_t (..., J, 3) offsets from the parent (a root's: its
    position), or None for rotations only; local_r (..., J, 3, 3) parent-relative rotations (any
    linear part: a glTF node's scale too), or None for offsets that do not turn
    -> world positions (..., J, 3) and world rotations (..., J, 3, 3) (None where not asked for).
    """
    if local_r is not None:
        local_r = np.asarray(local_r, dtype=np.float64)
    world_r = None if local_r is None else local_r.copy()
    world_p = None
    if local_t is not None:
        local_t = np.asarray(local_t, dtype=np.float64)
        batch = local_t.shape[:-2] if local_r is None else np.broadcast_shapes(local_t.shape[:-2], local_r.shape[:-3])
        world_p = np.broadcast_to(local_t, (*batch, *local_t.shape[-2:])).copy()
    for joints, parent in _levels(tuple(int(p) for p in parents)):
        if world_p is not None:
            step = world_p[..., joints, :] if world_r is None else np.einsum(
                "...ij,...j->...i", world_r[..., parent, :, :], world_p[..., joints, :])
            world_p[..., joints, :] = world_p[..., parent, :] + step
        if world_r is not None:
            world_r[..., joints, :, :] = world_r[..., parent, :, :] @ world_r[..., joints, :, :]
    return world_p, world_r


def local_to_world_matrices(parents, local: np.ndarray) -> np.ndarray:
    """Forward kinematics of affine node transforms (a glTF scene's, scale and all): parents
    (N,) (-1 for roots, parents before their children), local (..., N, 4, 4) whose last rows
    are (0, 0, 0, 1) -> world (..., N, 4, 4)."""
    local = np.asarray(local, dtype=np.float64)
    world = np.zeros(local.shape)
    world[..., :3, 3], world[..., :3, :3] = local_to_world(parents, local[..., :3, 3], local[..., :3, :3])
    world[..., 3, 3] = 1.0
    return world


def rest_joint_positions(rest_offsets: np.ndarray) -> np.ndarray:
    """(24, 3) rest offsets -> (24, 3) rest (bind) positions, feet on y = 0."""
    offsets = np.array(rest_offsets, dtype=np.float64)
    offsets[0] = 0.0
    pos = local_to_world(PARENTS, offsets)[0]
    pos[:, 1] -= pos[:, 1].min()
    return pos


def _rig_rotations(local_quat_wxyz: np.ndarray) -> np.ndarray:
    """The rig's parent-relative rotations (..., 24, 4) WXYZ -> (..., 24, 3, 3), shape checked."""
    q = np.asarray(local_quat_wxyz, dtype=np.float64)
    if q.ndim < 2 or q.shape[-2:] != (NUM_JOINTS, 4):
        raise PoseGenError(f"local_quat_wxyz must have shape (..., {NUM_JOINTS}, 4), got {q.shape}")
    return rot.quat_wxyz_to_matrix(q)


def rig_world_matrices(local_quat_wxyz: np.ndarray) -> np.ndarray:
    """World rotations of the rig's joints: local_quat_wxyz (..., 24, 4) -> (..., 24, 3, 3)."""
    return local_to_world(PARENTS, None, _rig_rotations(local_quat_wxyz))[1]


def rig_to_joints(root_translation: np.ndarray, local_quat_wxyz: np.ndarray, rest_offsets: np.ndarray) -> np.ndarray:
    """Hierarchical forward kinematics of the rig.

    root_translation (..., 3), local_quat_wxyz (..., 24, 4), rest_offsets (24, 3) or, for
    offsets that change per frame (glTF node translations), (..., 24, 3) -> joints (..., 24, 3).
    """
    local_r = _rig_rotations(local_quat_wxyz)
    offsets = np.broadcast_to(np.asarray(rest_offsets, dtype=np.float64), local_r.shape[:-1]).copy()
    offsets[..., 0, :] = root_translation
    return local_to_world(PARENTS, offsets, local_r)[0]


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
