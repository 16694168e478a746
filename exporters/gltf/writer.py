"""Motions -> one binary glTF 2.0 (.glb): a 24-joint skeleton, a skinned body mesh (optional;
without it the file holds the bare joint nodes) and one LINEAR animation per motion; with
root motion (directing.with_root_motion) a root node on the floor above the pelvis.

The skeleton's nodes are the rig of `Motion`: node j has translation rest_offsets[j] and the
animated rotation local_quat_wxyz[:, j] (stored xyzw, as glTF wants), the pelvis node also
the animated root translation. glTF is Y-up metres like posegen_core, so nothing is converted.
"""
from __future__ import annotations

import json
import struct
from collections.abc import Sequence

import numpy as np

from posegen_core._io import atomic_write
from posegen_core.errors import PoseGenError
from posegen_core.geometry.kinematics import rest_joint_positions
from posegen_core.geometry.rotations import quat_wxyz_to_xyzw
from posegen_core.geometry.skeleton import CHILDREN, DEFAULT_REST_OFFSETS, JOINT_NAMES, NUM_JOINTS, PARENTS
from posegen_core.motion.directing import ROOT_BONE, has_root_motion, pelvis_under_root, root_motion_track
from posegen_core.motion.motion import Motion
from posegen_core.motion.retarget import VRM_BONES

from ..body import body_mesh
from ..bvh.writer import joint_names

FLOAT, UINT8, UINT16, UINT32 = 5126, 5121, 5123, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963

# Capsule radius (m) of the bone ending at each joint, by joint name part.
class GltfError(PoseGenError):
    """The motions cannot be written as one glTF file."""


class _Buffer:
    """The GLB binary chunk, its bufferViews and accessors."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.size = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: np.ndarray, target: int | None = None) -> int:
        raw = np.ascontiguousarray(data).tobytes()
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.chunks.append(raw)
        self.size += len(raw)
        return len(self.views) - 1

    def accessor(self, view: int, data: np.ndarray, kind: str, component: int, offset: int = 0,
                 bounds: bool = False, normalized: bool = False) -> int:
        """An accessor over `data` (count, n) stored at `offset` in `view`."""
        acc = {"bufferView": view, "componentType": component, "count": int(data.shape[0]), "type": kind}
        if offset:
            acc["byteOffset"] = offset
        if normalized:
            acc["normalized"] = True
        if bounds:
            flat = data.reshape(data.shape[0], -1)
            acc["min"] = [float(v) for v in flat.min(axis=0)]
            acc["max"] = [float(v) for v in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def add(self, data: np.ndarray, kind: str, component: int, target: int | None = None, bounds: bool = False) -> int:
        return self.accessor(self.view(data, target), data, kind, component, bounds=bounds)

    def blob(self) -> bytes:
        pad = (-self.size) % 4
        return b"".join(self.chunks) + b"\0" * pad


_FLOAT32_SAFE = 1e30  # metres; glTF stores 32-bit floats (max 3.4e38), and the skin's matrices multiply them


def _check(motions: Sequence[Motion]) -> np.ndarray:
    """The shared rest offsets of a non-empty list of Motions."""
    if not motions:
        raise GltfError("no motions to write")
    rest = motions[0].rest_offsets
    for i, m in enumerate(motions):
        if not isinstance(m, Motion):
            raise GltfError(f"item {i} is a {type(m).__name__}, not a Motion")
        if np.max(np.abs(m.rest_offsets - rest)) > 1e-6:
            raise GltfError(f"motion {i} has another rest skeleton than motion 0; one .glb holds one skeleton")
        largest = max(float(np.abs(m.joints).max()), float(np.abs(m.rest_offsets).max()))
        if largest > _FLOAT32_SAFE:
            raise GltfError(f"motion {i} has coordinates of {largest:.3g} m, beyond what glTF's 32-bit floats hold")
    return rest


def animation_names(motions: Sequence[Motion]) -> list[str]:
    """Unique animation names: the action (and style), numbered when repeated."""
    base = [("_".join(x for x in (m.action, m.style) if x) or "motion") for m in motions]
    return [f"{b}_{i:03d}" for i, b in enumerate(base)] if len(motions) > 1 else base


def motions_to_glb(motions: Motion | Sequence[Motion], body: bool = True, naming: str = "smpl",
                   vrm_animation: bool = False) -> bytes:
    """The .glb bytes of one or several motions that share a rest skeleton. vrm_animation: a
    VRM animation (.vrma) of one motion, without a body: the skeleton's humanoid bones named
    in the VRMC_vrm_animation extension (PoseGen's rest is the T-pose VRM expects)."""
    gltf, binary = gltf_and_binary(motions, body, naming, vrm_animation)
    return b"".join(glb_head(gltf, len(binary)) + [binary])


def glb_head(gltf: dict, binary_length: int) -> list[bytes]:
    """The GLB header, JSON chunk and BIN chunk header of a binary chunk of binary_length bytes
    (a multiple of 4): what goes before the binary (posegen.streaming writes it after)."""
    text = json.dumps(gltf, separators=(",", ":")).encode()
    text += b" " * ((-len(text)) % 4)
    total = 12 + 8 + len(text) + 8 + binary_length
    return [struct.pack("<4sII", b"glTF", 2, total), struct.pack("<I4s", len(text), b"JSON"), text,
            struct.pack("<I4s", binary_length, b"BIN\0")]


def gltf_and_binary(motions: Motion | Sequence[Motion], body: bool = True, naming: str = "smpl",
                    vrm_animation: bool = False) -> tuple[dict, bytes]:
    """motions_to_glb's glTF JSON (as a dict) and binary chunk."""
    motions = [motions] if isinstance(motions, Motion) else list(motions)
    if vrm_animation and (len(motions) != 1 or body):
        raise GltfError("a VRM animation holds one motion and no body")
    rest = _check(motions)
    names = joint_names(naming)
    buf = _Buffer()
    bind = rest_joint_positions(rest)

    # Skeleton: the pelvis node sits at its rest height; every other node at its rest offset.
    nodes: list[dict] = []
    for j in range(NUM_JOINTS):
        node = {"name": names[j], "translation": [float(v) for v in (bind[0] if j == 0 else rest[j])]}
        if CHILDREN[j]:
            node["children"] = [c for c in CHILDREN[j]]
        nodes.append(node)
    # Root motion (any motion marked for it; not in a VRM animation, whose humanoid has no root
    # bone): a root node on the floor above the pelvis, the pelvis animated relative to it.
    rooted = not vrm_animation and any(has_root_motion(m) for m in motions)
    if rooted:
        nodes.append({"name": ROOT_BONE, "children": [0]})
    top = NUM_JOINTS if rooted else 0
    gltf: dict = {"asset": {"version": "2.0", "generator": "PoseGen"}, "scene": 0, "nodes": nodes}
    scene_nodes = [top]
    # The skin, with or without a body: importers (Blender's) build an armature from a skin's
    # joints, and leave plain nodes as empties. Bind rotations are the identity, so each
    # inverse bind matrix is a translation (the root's, at the origin, none).
    skin_joints = NUM_JOINTS + int(rooted)
    inverse_bind = np.tile(np.eye(4, dtype=np.float32), (skin_joints, 1, 1))
    inverse_bind[:NUM_JOINTS, :3, 3] = -bind
    # glTF matrices are column-major: store each transposed.
    ibm = buf.add(inverse_bind.transpose(0, 2, 1).reshape(skin_joints, 16), "MAT4", FLOAT)
    gltf["skins"] = [{"name": "PoseGen skeleton", "joints": list(range(skin_joints)), "skeleton": top,
                      "inverseBindMatrices": ibm}]
    if body:
        verts, normals, faces, joint = body_mesh(rest)
        joints4 = np.zeros((len(verts), 4), dtype=np.uint8)
        joints4[:, 0] = joint
        weights4 = np.zeros((len(verts), 4), dtype=np.float32)
        weights4[:, 0] = 1.0
        index_type, index_dtype = (UINT16, np.uint16) if len(verts) < 65536 else (UINT32, np.uint32)
        prim = {
            "attributes": {
                "POSITION": buf.add(verts.astype(np.float32), "VEC3", FLOAT, ARRAY_BUFFER, bounds=True),
                "NORMAL": buf.add(normals.astype(np.float32), "VEC3", FLOAT, ARRAY_BUFFER),
                "JOINTS_0": buf.add(joints4, "VEC4", UINT8, ARRAY_BUFFER),
                "WEIGHTS_0": buf.add(weights4, "VEC4", FLOAT, ARRAY_BUFFER),
            },
            "indices": buf.add(faces.astype(index_dtype).reshape(-1, 1), "SCALAR", index_type, ELEMENT_ARRAY_BUFFER),
            "material": 0,
        }
        gltf["meshes"] = [{"name": "PoseGen body", "primitives": [prim]}]
        gltf["materials"] = [{"name": "PoseGen body", "pbrMetallicRoughness": {
            "baseColorFactor": [0.62, 0.66, 0.72, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.7}}]
        nodes.append({"name": "PoseGen body", "mesh": 0, "skin": 0})
        scene_nodes.append(len(nodes) - 1)
    gltf["scenes"] = [{"name": "PoseGen", "nodes": scene_nodes}]

    animations = []
    for name, m in zip(animation_names(motions), motions):
        times = (np.arange(m.num_frames, dtype=np.float64) / m.fps).astype(np.float32)[:, None]
        time_acc = buf.add(times, "SCALAR", FLOAT, bounds=True)
        pelvis, quats = m.root_translation, m.local_quat_wxyz.copy()
        root_position, root_quat = np.zeros((m.num_frames, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (m.num_frames, 1))
        if rooted and has_root_motion(m):
            root_position, root_quat = root_motion_track(m)
            pelvis, quats[:, 0] = pelvis_under_root(m, root_position, root_quat)
        root_acc = buf.add(pelvis.astype(np.float32), "VEC3", FLOAT)
        # All joints' rotations in one bufferView, joint-major, one accessor per joint.
        quat_xyzw = quat_wxyz_to_xyzw(quats).astype(np.float32).transpose(1, 0, 2)  # (24, T, 4)
        quat_xyzw /= np.linalg.norm(quat_xyzw, axis=-1, keepdims=True)
        view = buf.view(quat_xyzw)
        samplers = [{"input": time_acc, "output": root_acc, "interpolation": "LINEAR"}]
        channels = [{"sampler": 0, "target": {"node": 0, "path": "translation"}}]
        if rooted:
            for path, values in (("translation", root_position), ("rotation", quat_wxyz_to_xyzw(root_quat))):
                samplers.append({"input": time_acc, "output": buf.add(values.astype(np.float32), "VEC3" if path == "translation"
                                                                      else "VEC4", FLOAT), "interpolation": "LINEAR"})
                channels.append({"sampler": len(samplers) - 1, "target": {"node": NUM_JOINTS, "path": path}})
        for j in range(NUM_JOINTS):
            acc = buf.accessor(view, quat_xyzw[j], "VEC4", FLOAT, offset=j * m.num_frames * 16)
            samplers.append({"input": time_acc, "output": acc, "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "rotation"}})
        animations.append({"name": name, "samplers": samplers, "channels": channels, "extras": {"fps": float(m.fps)}})
    gltf["animations"] = animations
    if vrm_animation:
        # SMPL's hand joint is a point on the hand, no VRM bone: it stays a plain node.
        bones = {VRM_BONES[j]: {"node": i} for i, j in enumerate(JOINT_NAMES) if not j.endswith("_hand")}
        gltf["extensionsUsed"] = ["VRMC_vrm_animation"]
        gltf["extensions"] = {"VRMC_vrm_animation": {"specVersion": "1.0", "humanoid": {"humanBones": bones}}}
    gltf["accessors"] = buf.accessors
    gltf["bufferViews"] = buf.views
    binary = buf.blob()
    gltf["buffers"] = [{"byteLength": len(binary)}]
    return gltf, binary


def write_glb(motions: Motion | Sequence[Motion], path: str, body: bool = True, naming: str = "smpl") -> str:
    """Write motions as one .glb atomically; returns the path."""
    return _write(motions_to_glb(motions, body=body, naming=naming), path)


def _write(data: bytes, path: str) -> str:
    with atomic_write(path) as f:
        f.write(data)
    return path


# The bones whose rest direction makes a pose: those of a chain (a parent with one child). The
# offsets from the pelvis and the upper chest to their children place joints, whatever the pose.
_CHAIN_BONES = [j for j in range(1, NUM_JOINTS) if len(CHILDREN[PARENTS[j]]) == 1]


def is_t_pose(rest_offsets: np.ndarray, tolerance_deg: float = 0.1) -> bool:
    """Whether (24, 3) rest offsets hold limbs and spine as SMPL's T-pose does (the rest of
    Motion.from_joints), every chain bone within tolerance_deg."""
    ours, smpl = rest_offsets[_CHAIN_BONES], DEFAULT_REST_OFFSETS[_CHAIN_BONES]
    cos = np.sum(ours * smpl, axis=-1) / np.maximum(np.linalg.norm(ours, axis=-1) * np.linalg.norm(smpl, axis=-1), 1e-12)
    return bool((cos >= np.cos(np.radians(tolerance_deg))).all())


def write_vrma(motion: Motion, path: str, naming: str = "smpl") -> str:
    """Write one motion as a VRM animation (.vrma) atomically, for VRM avatars (three-vrm reads
    it); returns the path. VRM reads rotations against a T-pose rest: a
    motion with another rest (a character's A-pose) is fitted onto SMPL's T-pose first."""
    if not is_t_pose(motion.rest_offsets):
        motion = Motion.from_joints(motion.joints, motion.fps, action=motion.action, style=motion.style,
                                    metadata=motion.metadata)
    return _write(motions_to_glb(motion, body=False, naming=naming, vrm_animation=True), path)
