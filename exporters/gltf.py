"""Motions -> one binary glTF 2.0 (.glb): a 24-joint skeleton, a skinned body mesh (optional;
without it the file holds the bare joint nodes) and one LINEAR animation per motion.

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
from posegen_core.kinematics import rest_joint_positions, rig_to_joints
from posegen_core.motion import Motion
from posegen_core.rotations import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz
from posegen_core.skeleton import CHILDREN, JOINT_NAMES, NUM_JOINTS

from .body import body_mesh
from .bvh import joint_names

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


def motions_to_glb(motions: Motion | Sequence[Motion], body: bool = True, naming: str = "smpl") -> bytes:
    """The .glb bytes of one or several motions that share a rest skeleton."""
    motions = [motions] if isinstance(motions, Motion) else list(motions)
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
    gltf: dict = {"asset": {"version": "2.0", "generator": "PoseGen"}, "scene": 0, "nodes": nodes}
    scene_nodes = [0]
    # The skin, with or without a body: importers (Blender's) build an armature from a skin's
    # joints, and leave plain nodes as empties. Bind rotations are the identity, so each
    # inverse bind matrix is a translation.
    inverse_bind = np.tile(np.eye(4, dtype=np.float32), (NUM_JOINTS, 1, 1))
    inverse_bind[:, :3, 3] = -bind
    # glTF matrices are column-major: store each transposed.
    ibm = buf.add(inverse_bind.transpose(0, 2, 1).reshape(NUM_JOINTS, 16), "MAT4", FLOAT)
    gltf["skins"] = [{"name": "PoseGen skeleton", "joints": list(range(NUM_JOINTS)), "skeleton": 0, "inverseBindMatrices": ibm}]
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
        root_acc = buf.add(m.root_translation.astype(np.float32), "VEC3", FLOAT)
        # All joints' rotations in one bufferView, joint-major, one accessor per joint.
        quat_xyzw = quat_wxyz_to_xyzw(m.local_quat_wxyz).astype(np.float32).transpose(1, 0, 2)  # (24, T, 4)
        quat_xyzw /= np.linalg.norm(quat_xyzw, axis=-1, keepdims=True)
        view = buf.view(quat_xyzw)
        samplers = [{"input": time_acc, "output": root_acc, "interpolation": "LINEAR"}]
        channels = [{"sampler": 0, "target": {"node": 0, "path": "translation"}}]
        for j in range(NUM_JOINTS):
            acc = buf.accessor(view, quat_xyzw[j], "VEC4", FLOAT, offset=j * m.num_frames * 16)
            samplers.append({"input": time_acc, "output": acc, "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "rotation"}})
        animations.append({"name": name, "samplers": samplers, "channels": channels, "extras": {"fps": float(m.fps)}})
    gltf["animations"] = animations
    gltf["accessors"] = buf.accessors
    gltf["bufferViews"] = buf.views
    binary = buf.blob()
    gltf["buffers"] = [{"byteLength": len(binary)}]

    text = json.dumps(gltf, separators=(",", ":")).encode()
    text += b" " * ((-len(text)) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join([
        struct.pack("<4sII", b"glTF", 2, total),
        struct.pack("<I4s", len(text), b"JSON"), text,
        struct.pack("<I4s", len(binary), b"BIN\0"), binary,
    ])


def write_glb(motions: Motion | Sequence[Motion], path: str, body: bool = True, naming: str = "smpl") -> str:
    """Write motions as one .glb atomically; returns the path."""
    data = motions_to_glb(motions, body=body, naming=naming)
    with atomic_write(path) as f:
        f.write(data)
    return path


_COMPONENTS = {FLOAT: np.float32, UINT8: np.uint8, UINT16: np.uint16, UINT32: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942


def _parse_glb(data: bytes, path: str) -> tuple[dict, bytes]:
    """(JSON, binary chunk) of a GLB container, checked as a careful importer does: magic,
    version 2, the declared lengths within the file, chunk types, UTF-8 JSON object."""
    if len(data) < 20 or data[:4] != b"glTF":
        raise GltfError(f"{path}: not a binary glTF (.glb) file")
    version, total = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise GltfError(f"{path}: glTF container version {version}; PoseGen reads version 2")
    if total > len(data):
        raise GltfError(f"{path}: truncated: the header declares {total} bytes, the file has {len(data)}")
    json_len, json_type = struct.unpack_from("<II", data, 12)
    if json_type != _JSON_CHUNK or 20 + json_len > total:
        raise GltfError(f"{path}: the first chunk is not a JSON chunk within the file")
    try:
        gltf = json.loads(data[20:20 + json_len].decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise GltfError(f"{path}: the JSON chunk is not valid UTF-8 JSON ({e})") from None
    if not isinstance(gltf, dict):
        raise GltfError(f"{path}: the JSON chunk is a {type(gltf).__name__}, not an object")
    binary = b""
    rest = 20 + json_len
    if total - rest >= 8:
        bin_len, bin_type = struct.unpack_from("<II", data, rest)
        if bin_type != _BIN_CHUNK or rest + 8 + bin_len > total:
            raise GltfError(f"{path}: the second chunk is not a binary chunk within the file")
        binary = data[rest + 8:rest + 8 + bin_len]
    return gltf, binary


class _Doc:
    """Checked access to a glTF document: every missing, mistyped or out-of-range field is a
    GltfError naming the file and the field (e.g. `accessors[3].count`)."""

    def __init__(self, gltf: dict, binary: bytes, path: str):
        self.gltf, self.binary, self.path = gltf, binary, path

    def fail(self, where: str, problem: str):
        return GltfError(f"{self.path}: {where} {problem}")

    def items(self, key: str) -> list:
        value = self.gltf.get(key, [])
        if not isinstance(value, list):
            raise self.fail(key, "must be a list")
        return value

    def item(self, key: str, index, where: str) -> dict:
        items = self.items(key)
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(items):
            raise self.fail(where, f"refers to {key}[{index!r}], which does not exist ({len(items)} in the file)")
        if not isinstance(items[index], dict):
            raise self.fail(f"{key}[{index}]", "must be an object")
        return items[index]

    def field(self, obj: dict, key: str, where: str, kind, default=None, minimum=None):
        value = obj.get(key, default)
        ok = isinstance(value, kind) and not isinstance(value, bool)
        if not ok or (minimum is not None and value < minimum):
            want = {int: "an integer", str: "a string", list: "a list", dict: "an object"}.get(kind, str(kind))
            raise self.fail(f"{where}.{key}", f"must be {want}{f' >= {minimum}' if minimum is not None else ''}, got {value!r}")
        return value

    def accessor(self, index) -> np.ndarray:
        """(count, width) float64 values of an accessor, bounds-checked against its view and the binary chunk."""
        where = f"accessors[{index}]"
        acc = self.item("accessors", index, where)
        view_index = self.field(acc, "bufferView", where, int, minimum=0)
        view = self.item("bufferViews", view_index, f"{where}.bufferView")
        kind = self.field(acc, "type", where, str)
        component = self.field(acc, "componentType", where, int)
        if kind not in _WIDTH or component not in _COMPONENTS:
            raise self.fail(where, f"has type {kind!r} / componentType {component}; PoseGen reads "
                                   f"{', '.join(_WIDTH)} of {', '.join(map(str, _COMPONENTS))}")
        width, dtype = _WIDTH[kind], np.dtype(_COMPONENTS[component])
        count = self.field(acc, "count", where, int, minimum=1)
        view_where = f"bufferViews[{view_index}]"
        view_start = self.field(view, "byteOffset", view_where, int, default=0, minimum=0)
        view_length = self.field(view, "byteLength", view_where, int, minimum=1)
        stride = self.field(view, "byteStride", view_where, int, default=width * dtype.itemsize, minimum=width * dtype.itemsize)
        offset = self.field(acc, "byteOffset", where, int, default=0, minimum=0)
        extent = offset + (count - 1) * stride + width * dtype.itemsize
        if extent > view_length or view_start + view_length > len(self.binary):
            raise self.fail(where, "runs past the end of its bufferView or of the binary chunk")
        rows: np.ndarray = np.ndarray((count, width), dtype, buffer=self.binary, offset=view_start + offset,
                                      strides=(stride, dtype.itemsize))
        with np.errstate(invalid="ignore", over="ignore"):  # a NaN bit pattern warns in the cast; refused below
            values = rows.astype(np.float64)
        if not np.isfinite(values).all():
            raise self.fail(where, "holds non-finite values")
        return values


def read_glb(path: str) -> list[Motion]:
    """The motions of a .glb with a 24-joint skeleton named like ours (SMPL or Mixamo names),
    ours or another tool's (Blender's, three.js's): one Motion per animation, sampled at its key
    times; translation and rotation channels drive it, unit scale channels are ignored. Every
    malformed or unsupported part is a GltfError naming the file and the field."""
    try:
        with open(path, "rb") as f:
            doc = _Doc(*_parse_glb(f.read(), path), path)
    except IsADirectoryError:
        raise GltfError(f"{path}: is a folder, not a .glb file") from None
    nodes_all = doc.items("nodes")
    node_names = [n.get("name", "") if isinstance(n, dict) else "" for n in nodes_all]
    for naming in ("smpl", "mixamo"):
        names = joint_names(naming)
        if all(n in node_names for n in names):
            break
    else:
        missing = [n for n in JOINT_NAMES if n not in node_names]
        raise GltfError(f"{path}: no 24-joint SMPL skeleton (missing nodes: {', '.join(missing[:6])}"
                        f"{' ...' if len(missing) > 6 else ''})")
    index = [node_names.index(n) for n in names]
    nodes = [doc.item("nodes", i, f"nodes[{i}]") for i in index]
    for j, (i, node) in enumerate(zip(index, nodes)):
        children = doc.field(node, "children", f"nodes[{i}]", list, default=[])
        want = {index[c] for c in CHILDREN[j]}
        if not want <= set(children):
            raise GltfError(f"{path}: node {node_names[i]!r} lacks its SMPL children ({', '.join(names[c] for c in CHILDREN[j])})")
    rest_t = np.array([_vector(doc, n, "translation", 3, [0.0, 0.0, 0.0], i) for i, n in zip(index, nodes)])
    rest_q = np.array([_vector(doc, n, "rotation", 4, [0.0, 0.0, 0.0, 1.0], i) for i, n in zip(index, nodes)])
    if any(not np.allclose(_vector(doc, n, "scale", 3, [1.0, 1.0, 1.0], i), 1.0, atol=1e-6) for i, n in zip(index, nodes)):
        raise GltfError(f"{path}: scaled skeleton nodes are not supported")
    identity_rest = np.allclose(rest_q, [0.0, 0.0, 0.0, 1.0], atol=1e-7)
    motions = []
    for a, anim in enumerate(doc.items("animations")):
        where = f"animations[{a}]"
        if not isinstance(anim, dict):
            raise doc.fail(where, "must be an object")
        tracks = _animation_tracks(doc, anim, where, index)
        if not tracks["translation"] and not tracks["rotation"]:
            continue
        key_times = max([*tracks["translation"].values(), *tracks["rotation"].values()], key=lambda tv: len(tv[0]))[0]
        fps = _frame_rate(doc, anim, where, key_times)

        def at_keys(track, default, j, key_times=key_times):
            if j not in track:
                return np.broadcast_to(default, (len(key_times), len(default)))
            t, v = track[j]
            return np.stack([np.interp(key_times, t, v[:, k]) for k in range(v.shape[1])], axis=1)

        local_t = np.stack([at_keys(tracks["translation"], rest_t[j], j) for j in range(NUM_JOINTS)], axis=1)
        local_q = np.stack([at_keys(tracks["rotation"], rest_q[j], j) for j in range(NUM_JOINTS)], axis=1)
        norms = np.linalg.norm(local_q, axis=-1, keepdims=True)
        if (norms < 1e-6).any():
            raise doc.fail(where, "has a zero rotation quaternion")
        local_q /= norms
        name = anim.get("name", f"animation {a}")
        meta = {"source": path, "animation": str(name)}
        if identity_rest and not any(j in tracks["translation"] for j in range(1, NUM_JOINTS)):
            motions.append(Motion.from_rotations(local_t[:, 0], quat_xyzw_to_wxyz(local_q), rest_t, fps, metadata=meta))
        else:
            joints = rig_to_joints(local_t[:, 0], quat_xyzw_to_wxyz(local_q), local_t)
            motions.append(Motion.from_joints(joints, fps, metadata=meta))
    if not motions:
        raise GltfError(f"{path}: no animation drives the skeleton")
    return motions


def _vector(doc: _Doc, node: dict, key: str, size: int, default: list, i: int) -> np.ndarray:
    value = node.get(key, default)
    if not (isinstance(value, list) and len(value) == size and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                                    for v in value)):
        raise doc.fail(f"nodes[{i}].{key}", f"must be {size} numbers, got {value!r}")
    out = np.asarray(value, dtype=np.float64)
    if not np.isfinite(out).all():
        raise doc.fail(f"nodes[{i}].{key}", "holds non-finite values")
    return out


def _animation_tracks(doc: _Doc, anim: dict, where: str, index: list[int]) -> dict[str, dict]:
    """{"translation": {joint: (times, values)}, "rotation": {...}} of the skeleton's channels."""
    tracks: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = {"translation": {}, "rotation": {}}
    samplers = doc.field(anim, "samplers", where, list)
    for c, ch in enumerate(doc.field(anim, "channels", where, list)):
        ch_where = f"{where}.channels[{c}]"
        if not isinstance(ch, dict):
            raise doc.fail(ch_where, "must be an object")
        target = doc.field(ch, "target", ch_where, dict)
        node, kind = target.get("node"), target.get("path")
        if node not in index:
            continue
        s = doc.field(ch, "sampler", ch_where, int, minimum=0)
        if s >= len(samplers) or not isinstance(samplers[s], dict):
            raise doc.fail(f"{ch_where}.sampler", f"refers to sampler {s}, which does not exist")
        sampler, s_where = samplers[s], f"{where}.samplers[{s}]"
        times = doc.accessor(doc.field(sampler, "input", s_where, int, minimum=0))
        values = doc.accessor(doc.field(sampler, "output", s_where, int, minimum=0))
        if times.shape[1] != 1 or (len(times) > 1 and not (np.diff(times[:, 0]) > 0).all()):
            raise doc.fail(f"{s_where}.input", "must be scalar key times that increase")
        width = {"translation": 3, "rotation": 4, "scale": 3}.get(kind)
        if width is None:
            continue  # morph target weights: nothing of the skeleton
        if values.shape != (len(times), width):
            raise doc.fail(f"{s_where}.output", f"holds {values.shape[0]} x {values.shape[1]} values for {len(times)} "
                                                f"{kind} keys")
        if kind == "scale":
            if not np.allclose(values, 1.0, atol=1e-6):
                raise doc.fail(ch_where, "animates the scale of a skeleton node; PoseGen reads unscaled skeletons")
            continue
        tracks[kind][index.index(node)] = (times[:, 0], values)
    return tracks


def _frame_rate(doc: _Doc, anim: dict, where: str, key_times: np.ndarray) -> float:
    """The animation's frame rate: PoseGen's own files record it (extras.fps); otherwise from
    the key spacing (30 for a single key)."""
    extras = anim.get("extras")
    if isinstance(extras, dict) and "fps" in extras:
        fps = extras["fps"]
        if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not (np.isfinite(fps) and fps > 0):
            raise doc.fail(f"{where}.extras.fps", f"must be a positive number, got {fps!r}")
        return float(fps)
    if len(key_times) < 2:
        return 30.0
    return round(1.0 / float(np.median(np.diff(key_times))), 3)
