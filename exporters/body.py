"""The capsule body: limb capsules in the bind pose, each skinned rigidly to one joint. The
glTF writer and the Blender rig both dress the skeleton with it. Needs trimesh.
"""
from __future__ import annotations

import numpy as np

from posegen_core.errors import PoseGenError
from posegen_core.kinematics import rest_joint_positions
from posegen_core.skeleton import CHILDREN, JOINT_NAMES, NUM_JOINTS, PARENTS

_RADII = (("spine", 0.075), ("neck", 0.05), ("collar", 0.045), ("hip", 0.07), ("knee", 0.06),
          ("ankle", 0.05), ("foot", 0.04), ("shoulder", 0.05), ("elbow", 0.045), ("wrist", 0.04),
          ("hand", 0.035), ("head", 0.05))


class BodyMeshError(PoseGenError):
    """The body mesh cannot be built (trimesh missing)."""


def _bone_radius(child: int) -> float:
    name = JOINT_NAMES[child]
    return next(r for part, r in _RADII if part in name)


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
    parts = []  # (vertices, normals, faces, joint)

    def capsule(a: np.ndarray, b: np.ndarray, radius: float, joint: int) -> None:
        axis = b - a
        length = float(np.linalg.norm(axis))
        if length < 1e-6:
            return
        mesh = trimesh.creation.capsule(height=length, radius=radius, count=[sections, sections])
        # trimesh's capsule is centred on the origin along Z: move it to run from z = 0 to height.
        mesh.apply_translation([0.0, 0.0, 0.5 * length])
        align = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length)
        align[:3, 3] = a
        mesh.apply_transform(align)
        # Normals point away from the capsule's axis segment (no smoothing pass needed).
        along = np.clip((mesh.vertices - a) @ axis / length**2, 0.0, 1.0)
        parts.append((mesh.vertices, mesh.vertices - (a + along[:, None] * axis), mesh.faces, joint))

    head = JOINT_NAMES.index("head")
    for child in range(1, NUM_JOINTS):
        capsule(bind[PARENTS[child]], bind[child], _bone_radius(child), int(PARENTS[child]))
        if not CHILDREN[child] and child != head:
            capsule(bind[child], bind[child] + 0.5 * rest_offsets[child], _bone_radius(child), child)
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    centre = bind[head] + np.array([0.0, 0.03, 0.0])
    sphere.apply_translation(centre)
    parts.append((sphere.vertices, sphere.vertices - centre, sphere.faces, head))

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
