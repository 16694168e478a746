"""The capsule body: limb capsules in the bind pose, each skinned rigidly to one joint. The
glTF writer and the Blender rig both dress the skeleton with it. Needs trimesh.
"""
from __future__ import annotations

import numpy as np

from posegen_core.errors import PoseGenError
from posegen_core.geometry.kinematics import rest_joint_positions
from posegen_core.geometry.skeleton import CHILDREN, JOINT_NAMES, NUM_JOINTS, PARENTS

_RADII = (("spine", 0.075), ("neck", 0.05), ("collar", 0.045), ("hip", 0.07), ("knee", 0.06),
          ("ankle", 0.05), ("foot", 0.04), ("shoulder", 0.05), ("elbow", 0.045), ("wrist", 0.04),
          ("hand", 0.035), ("head", 0.05))


class BodyMeshError(PoseGenError):
    """The body mesh cannot be built (trimesh missing)."""


HEAD_RADIUS = 0.1
_HEAD_CENTRE = np.array([0.0, 0.03, 0.0])  # in the head joint's frame


def _bone_radius(child: int) -> float:
    name = JOINT_NAMES[child]
    return next(r for part, r in _RADII if part in name)


def _capsule_layout() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The body's capsules: (N,) start joint, (N,) end joint (-1: the start's leaf tip, -2:
    the head sphere) and (N,) radius. A bone's capsule is moved by its parent joint."""
    head = JOINT_NAMES.index("head")
    start, end, radius = [], [], []
    for child in range(1, NUM_JOINTS):
        start.append(int(PARENTS[child]))
        end.append(child)
        radius.append(_bone_radius(child))
        if not CHILDREN[child] and child != head:
            start.append(child)
            end.append(-1)
            radius.append(_bone_radius(child))
    start.append(head)
    end.append(-2)
    radius.append(HEAD_RADIUS)
    return np.array(start), np.array(end), np.array(radius)


CAPSULE_START, CAPSULE_END, CAPSULE_RADIUS = _capsule_layout()


def posed_capsules(joints: np.ndarray, world_rotations: np.ndarray, rest_offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The body's capsule axes in a pose: joints (..., 24, 3), world rotations (..., 24, 3, 3)
    -> start and end points (..., N, 3), radii CAPSULE_RADIUS. The head is a sphere (start ==
    end); a leaf bone gets a tip half its own length long; the feet's capsules stand on the
    floor at rest, not through it."""
    rest = np.asarray(rest_offsets, dtype=np.float64)
    a, b = _capsule_axes(joints, world_rotations, rest)
    # The capsules round the toes would reach below the floor the feet stand on: each axis end
    # nearer the rest floor than its radius is raised (in its joint's frame) to touch it.
    bind = rest_joint_positions(rest)
    rest_a, rest_b = _capsule_axes(bind, np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), rest)
    floor = bind[:, 1].min()
    up = np.einsum("...nij,j->...ni", world_rotations[..., CAPSULE_START, :, :], np.array([0.0, 1.0, 0.0]))
    for end, at_rest in ((a, rest_a), (b, rest_b)):
        lift = np.maximum(CAPSULE_RADIUS - (at_rest[:, 1] - floor), 0.0)
        lift[CAPSULE_END == -2] = 0.0  # the head sphere
        end += lift[:, None] * up
    return a, b


def _capsule_axes(joints: np.ndarray, world_rotations: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array(joints[..., CAPSULE_START, :])
    b = np.array(a)
    bones = CAPSULE_END >= 0
    b[..., bones, :] = joints[..., CAPSULE_END[bones], :]
    for kind, offsets in ((-1, 0.5 * rest), (-2, np.broadcast_to(_HEAD_CENTRE, rest.shape))):
        at = np.flatnonzero(CAPSULE_END == kind)
        j = CAPSULE_START[at]
        moved = np.einsum("...nij,nj->...ni", world_rotations[..., j, :, :], offsets[j])
        b[..., at, :] = joints[..., j, :] + moved
        if kind == -2:
            a[..., at, :] = b[..., at, :]
    return a, b


def body_mesh(rest_offsets: np.ndarray, sections: int = 10):
    """A body of limb capsules in the bind pose, skinned rigidly.

    Returns (vertices (V, 3), normals (V, 3), faces (F, 3), joint (V,)): the bone from joint p
    to its child is moved by p (the rig turns a child's offset with its parent's rotation),
    the head sphere by the head, a leaf's tip by the leaf.
    """
    try:
        import trimesh
    except ImportError:
        raise BodyMeshError("the body mesh needs trimesh (pip install trimesh; the built Blender add-on carries it); "
                              "write the skeleton alone without the body") from None

    bind = rest_joint_positions(rest_offsets)
    starts, ends = posed_capsules(bind, np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), rest_offsets)
    parts = []  # (vertices, normals, faces, joint)
    for a, b, radius, joint in zip(starts, ends, CAPSULE_RADIUS, CAPSULE_START):
        axis = b - a
        length = float(np.linalg.norm(axis))
        if length < 1e-9:  # the head sphere
            mesh = trimesh.creation.icosphere(subdivisions=2, radius=radius)
            mesh.apply_translation(a)
            parts.append((mesh.vertices, mesh.vertices - a, mesh.faces, int(joint)))
            continue
        mesh = trimesh.creation.capsule(height=length, radius=radius, count=[sections, sections])
        # trimesh's capsule is centred on the origin along Z: move it to run from z = 0 to height.
        mesh.apply_translation([0.0, 0.0, 0.5 * length])
        align = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length)
        align[:3, 3] = a
        mesh.apply_transform(align)
        # Normals point away from the capsule's axis segment (no smoothing pass needed).
        along = np.clip((mesh.vertices - a) @ axis / length**2, 0.0, 1.0)
        parts.append((mesh.vertices, mesh.vertices - (a + along[:, None] * axis), mesh.faces, int(joint)))

    verts, normals, faces, joint = [], [], [], []
    base = 0
    for v, n, f, j in parts:
        verts.append(v)
        normals.append(n)
        faces.append(f + base)
        joint.append(np.full(len(v), j))
        base += len(v)
    n = np.concatenate(normals)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.concatenate(verts), n, np.concatenate(faces), np.concatenate(joint)
