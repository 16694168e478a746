"""Reading binary glTF 2.0 (.glb, and VRM's .vrm and .vrma): PoseGen's own files, other tools'
re-exports of them, and characters from other tools (a Mixamo character through Blender,
Unreal, Rigify, VRM avatars and VRM animations by their humanoid map, ...), whose skeletons are
retargeted onto the 24 SMPL joints as BVH files from the wild are.

Every node's transform counts, the nodes above the skeleton included (an FBX import's
armature, turned 90 degrees and scaled 0.01, is one), scale and all. Every malformed or
unsupported part is a GltfError naming the file and the field.
"""
from __future__ import annotations

import dataclasses
import json
import struct

import numpy as np

from posegen_core.geometry.kinematics import local_to_world_matrices
from posegen_core.geometry.rotations import (
    matrix_to_quat_wxyz,
    quat_wxyz_sign_continuous,
    quat_wxyz_slerp,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_matrix,
    quat_xyzw_to_wxyz,
)
from posegen_core.geometry.skeleton import CHILDREN
from posegen_core.motion.motion import Motion
from posegen_core.motion.retarget import VRM_BONES, PosedClip, RetargetOptions, detect_joint_map, resolve_joint_map

from ..bvh.reader import MAX_ABS_VALUE
from ..bvh.writer import joint_names
from .writer import FLOAT, UINT8, UINT16, UINT32, GltfError

_COMPONENTS = {FLOAT: np.float32, UINT8: np.uint8, UINT16: np.uint16, UINT32: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942
_PATHS = {"translation": 3, "rotation": 4, "scale": 3}  # the animated node properties, and their widths
_INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
_MIN_VOLUME = 1e-18  # |det| of a joint's world 3x3: a scale of 1e-6 on every axis, far below any real rig
MAX_FRAMES = 200_000  # frames sampled from one animation: 1.9 hours at 30 fps, 28 minutes at 120
_DENSE_FPS = 10.0  # keys at least this often are a baked clip's frames; sparser ones are sampled at 30 fps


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


def read_glb(path: str, options: RetargetOptions | None = None) -> list[Motion]:
    """The motions of a .glb, one per animation that drives its skeleton, sampled at its frame
    rate (_frame_rate). A skeleton holding the 24 SMPL joints in PoseGen's names (SMPL or Mixamo), each
    with its SMPL children, reads as it stands; any other (or any, given `options`: a joint
    map, scale, up axis, as for BVH) is retarget.to_smpl24's, from its joints' world
    transforms: Y-up metres, facing +Z at frame 0."""
    try:
        with open(path, "rb") as f:
            doc = _Doc(*_parse_glb(f.read(), path), path)
    except IsADirectoryError:
        raise GltfError(f"{path}: is a folder, not a .glb file") from None
    nodes = doc.items("nodes")
    parents, depth = _node_tree(doc, nodes)
    names = [n["name"] if isinstance(n.get("name"), str) else "" for n in nodes]  # nodes are objects: _node_tree
    skeleton = _skeleton(doc, len(nodes))
    vrm = _vrm_nodes(doc, len(nodes))
    if vrm and (options is None or options.joint_map is None):
        # The file says which node is which bone: that map, whatever the nodes are called.
        names = _unique(names)
        skeleton = sorted(set(skeleton) | set(vrm.values()))
        options = dataclasses.replace(options or RetargetOptions(), joint_map={j: names[i] for j, i in vrm.items()})
    ours = None if options not in (None, RetargetOptions()) else _our_joints(doc, names)
    # A glTF animation is an authored clip: its first frame is never a capture's reference pose.
    retarget = dataclasses.replace(options or RetargetOptions(), keep_first_frame=True)
    if ours is not None:
        joints = ours
    else:  # only the nodes the map takes are sampled (a skin may hold hundreds); the map is found once
        skeleton_names = [names[j] or f"node {j}" for j in skeleton]
        wanted = retarget.joint_map or detect_joint_map(skeleton_names, path, _skeleton_parents(skeleton, parents),
                                                        _rest_positions(doc, nodes, parents, depth, skeleton)[None])
        found = resolve_joint_map(wanted, skeleton_names)
        retarget = dataclasses.replace(retarget, joint_map={**wanted, **found})  # a name not found: retargeting says so
        taken = set(found.values())
        joints = [j for j, name in zip(skeleton, skeleton_names) if name in taken]
    joint_names = [names[j] or f"node {j}" for j in joints]
    order, place, rest, sub_parents, rows = _rest_subtree(doc, nodes, parents, depth, joints)
    joints_rest = local_to_world_matrices(sub_parents, rest)[rows]
    _check_world(doc, joints_rest[None], joints, names, "the rest pose")
    rest_bones = _rest_bones(joints_rest, _skeleton_parents(joints, parents))  # what the retargeting reads
    motions = []
    for a, anim in enumerate(doc.items("animations")):
        where = f"animations[{a}]"
        if not isinstance(anim, dict):
            raise doc.fail(where, "must be an object")
        tracks = _animation_tracks(doc, anim, where, place)
        if not any(tracks.values()):
            continue
        fps = _frame_rate(doc, anim, where, tracks)
        key_times = _sample_times(doc, tracks, fps, where)
        local = _local_matrices(doc, nodes, order, rest, tracks, key_times)
        world = local_to_world_matrices(sub_parents, local)[:, rows]
        _check_world(doc, world, joints, names, where)
        meta = {"source": path, "animation": str(anim.get("name", f"animation {a}"))}
        if ours is not None:
            motions.append(_our_motion(world, local[:, rows], rest[rows], tracks, rows, fps, meta))
        else:
            clip = PosedClip(path, tuple(joint_names), world[..., :3, 3], _unscaled(world), rest_bones, fps, unit=1.0)
            motions.append(retarget.apply(clip, metadata=meta))
    if not motions:
        raise GltfError(f"{path}: no animation drives the skeleton")
    return motions


def _rest_subtree(doc: _Doc, nodes: list, parents: list[int], depth: list[int], joints: list[int]):
    """The joints and every node above them, parents before children: (order: their node indices,
    place: {node: position in order}, rest (N, 4, 4) local rest matrices, sub_parents (N,) in
    order's positions, rows: the joints' positions in order)."""
    needed: set[int] = set()
    for j in joints:
        while j >= 0 and j not in needed:
            needed.add(j)
            j = parents[j]
    order = sorted(needed, key=lambda i: (depth[i], i))
    place = {i: k for k, i in enumerate(order)}
    rest = np.stack([_rest_matrix(doc, nodes, i) for i in order])
    sub_parents = [place[parents[i]] if parents[i] >= 0 else -1 for i in order]
    return order, place, rest, sub_parents, [place[j] for j in joints]


def _rest_positions(doc: _Doc, nodes: list, parents: list[int], depth: list[int], joints: list[int]) -> np.ndarray:
    """(J, 3) the joints' places in the scene at rest (what an unknown skeleton's limbs are
    split by: skeleton_roles.structural_map)."""
    _, _, rest, sub_parents, rows = _rest_subtree(doc, nodes, parents, depth, joints)
    return local_to_world_matrices(sub_parents, rest)[rows, :3, 3]


def _check_world(doc: _Doc, world: np.ndarray, joints: list[int], names: list[str], where: str) -> None:
    """The joints' world transforms (T, J, 4, 4) place them within MAX_ABS_VALUE of the origin
    and keep them apart: a zero scale (or one beyond the values' precision) collapses a joint's
    bones to a point."""
    reach = np.abs(world[..., :3, 3]).max(axis=(0, 2))
    volume = np.abs(np.linalg.det(world[..., :3, :3])).min(axis=0)
    for k, j in enumerate(joints):
        label = f"nodes[{j}] ({names[j] or 'unnamed'})"
        if not reach[k] <= MAX_ABS_VALUE:
            raise doc.fail(label, f"lies {reach[k]:.3g} from the origin in {where}; PoseGen reads scenes within {MAX_ABS_VALUE:g}")
        if not volume[k] > _MIN_VOLUME:
            raise doc.fail(label, f"is scaled to nothing in {where} (a zero scale on it or above it)")


def _vrm_nodes(doc: _Doc, count: int) -> dict[str, int]:
    """{SMPL joint: node} from a VRM file's humanoid map (VRMC_vrm_animation, VRMC_vrm or VRM
    0.x's VRM extension), {} where the file has none."""
    extensions = doc.gltf.get("extensions")
    if not isinstance(extensions, dict):
        return {}
    bones: dict = {}
    for key in ("VRMC_vrm_animation", "VRMC_vrm"):  # VRM 1.0: {"hips": {"node": 3}, ...}
        human = extensions.get(key, {}).get("humanoid", {}).get("humanBones") if isinstance(extensions.get(key), dict) else None
        if isinstance(human, dict):
            bones = {b: v.get("node") if isinstance(v, dict) else None for b, v in human.items()}
            where = f"extensions.{key}.humanoid.humanBones"
            break
    else:  # VRM 0.x: [{"bone": "hips", "node": 3}, ...]
        vrm0 = extensions.get("VRM")
        human = vrm0.get("humanoid", {}).get("humanBones") if isinstance(vrm0, dict) and isinstance(vrm0.get("humanoid"), dict) else None
        if not isinstance(human, list):
            return {}
        bones = {b["bone"]: b.get("node") for b in human if isinstance(b, dict) and isinstance(b.get("bone"), str)}
        where = "extensions.VRM.humanoid.humanBones"
    out = {}
    for smpl, bone in VRM_BONES.items():
        if bone in bones:
            node = bones[bone]
            if not isinstance(node, int) or isinstance(node, bool) or not 0 <= node < count:
                raise doc.fail(f"{where}.{bone}", f"refers to node {node!r}, which does not exist ({count} in the file)")
            out[smpl] = node
    return out


def _unique(names: list[str]) -> list[str]:
    """The node names, unnamed and repeated ones told apart by their index."""
    seen: dict[str, int] = {}
    for n in names:
        seen[n] = seen.get(n, 0) + 1
    return [n if n and seen[n] == 1 else f"{n or 'node'} {i}" for i, n in enumerate(names)]


def _node_tree(doc: _Doc, nodes: list) -> tuple[list[int], list[int]]:
    """(N,) each node's parent (-1 for roots) and depth below its root; a node with two
    parents, or in a cycle of children, is an error."""
    parents = [-1] * len(nodes)
    for i, node in enumerate(nodes):
        if not isinstance(node, dict):
            raise doc.fail(f"nodes[{i}]", "must be an object")
        for c in doc.field(node, "children", f"nodes[{i}]", list, default=[]):
            if not isinstance(c, int) or isinstance(c, bool) or not 0 <= c < len(nodes) or c == i:
                raise doc.fail(f"nodes[{i}].children", f"refers to node {c!r}, which is not another node of the file")
            if parents[c] >= 0:
                raise doc.fail(f"nodes[{c}]", f"has two parents (nodes {parents[c]} and {i})")
            parents[c] = i
    depth = [0 if p < 0 else -1 for p in parents]
    level = [i for i, p in enumerate(parents) if p < 0]
    while level:  # down from the roots; a node never reached hangs in a cycle
        level = [c for i in level for c in nodes[i].get("children", []) if depth[c] < 0]
        for c in level:
            depth[c] = depth[parents[c]] + 1
    if -1 in depth:
        raise doc.fail(f"nodes[{depth.index(-1)}]", "is its own ancestor (a cycle of children)")
    return parents, depth


def _skeleton(doc: _Doc, count: int) -> list[int]:
    """The skeleton's nodes: every skin's joints (in order, once each), or every node where the
    file has no skin."""
    joints: list[int] = []
    seen: set[int] = set()
    for s, skin in enumerate(doc.items("skins")):
        if not isinstance(skin, dict):
            raise doc.fail(f"skins[{s}]", "must be an object")
        for j in doc.field(skin, "joints", f"skins[{s}]", list):
            if not isinstance(j, int) or isinstance(j, bool) or not 0 <= j < count:
                raise doc.fail(f"skins[{s}].joints", f"refers to node {j!r}, which does not exist ({count} in the file)")
            if j not in seen:
                seen.add(j)
                joints.append(j)
    return joints or list(range(count))


def _our_joints(doc: _Doc, names: list[str]) -> list[int] | None:
    """The nodes of the 24 SMPL joints in SMPL order, where the file names them as PoseGen does
    and each holds its SMPL children; else None."""
    for naming in ("smpl", "mixamo"):
        wanted = joint_names(naming)
        if all(n in names for n in wanted):
            index = [names.index(n) for n in wanted]
            nodes = doc.items("nodes")
            if all({index[c] for c in CHILDREN[j]} <= set(nodes[i].get("children", [])) for j, i in enumerate(index)):
                return index
    return None


def _skeleton_parents(joints: list[int], parents: list[int]) -> list[int]:
    """Each joint's nearest ancestor among the joints (its index there), -1 for none: also the
    tree a skeleton that no known naming covers is mapped by."""
    place = {j: k for k, j in enumerate(joints)}
    out = []
    for j in joints:
        p = parents[j]
        while p >= 0 and p not in place:
            p = parents[p]
        out.append(place[p] if p >= 0 else -1)
    return out


def _trs_matrix(translation: np.ndarray, rotation_xyzw: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(..., 3), (..., 4), (..., 3) -> (..., 4, 4) T · R · S, as glTF composes a node."""
    out = np.zeros(translation.shape[:-1] + (4, 4))
    out[..., :3, :3] = quat_xyzw_to_matrix(rotation_xyzw) * scale[..., None, :]
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def _rest_trs(doc: _Doc, node: dict, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rotation = _vector(doc, node, "rotation", 4, [0.0, 0.0, 0.0, 1.0], i)
    return (_vector(doc, node, "translation", 3, [0.0, 0.0, 0.0], i), _unit_quat(doc, rotation, f"nodes[{i}].rotation"),
            _vector(doc, node, "scale", 3, [1.0, 1.0, 1.0], i))


def _rest_matrix(doc: _Doc, nodes: list, i: int) -> np.ndarray:
    """(4, 4) a node's own transform: its matrix (column-major) or its TRS."""
    node = nodes[i]
    if "matrix" in node:
        m = _vector(doc, node, "matrix", 16, [], i).reshape(4, 4).T
        if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0]):
            raise doc.fail(f"nodes[{i}].matrix", "is not an affine transform (its last row is not 0 0 0 1)")
        return m
    return _trs_matrix(*_rest_trs(doc, node, i))


def _unit_quat(doc: _Doc, q: np.ndarray, where: str) -> np.ndarray:
    norms = np.linalg.norm(q, axis=-1, keepdims=True)
    if (norms < 1e-6).any():
        raise doc.fail(where, "has a zero rotation quaternion")
    return q / norms


def _local_matrices(doc: _Doc, nodes: list, order: list[int], rest: np.ndarray, tracks: dict, key_times: np.ndarray) -> np.ndarray:
    """(T, n, 4, 4) the nodes' own transforms at the sample times: animated properties as
    their samplers interpolate them (rotations renormalised), the rest from the node."""
    local = np.broadcast_to(rest, (len(key_times),) + rest.shape).copy()
    for k, i in enumerate(order):
        if not any(k in tracks[kind] for kind in _PATHS):
            continue
        if "matrix" in nodes[i]:
            raise doc.fail(f"nodes[{i}]", "has a matrix and is animated (glTF allows only TRS on animated nodes)")
        trs = list(_rest_trs(doc, nodes[i], i))
        for n, kind in enumerate(_PATHS):
            if k in tracks[kind]:
                trs[n] = _sample(tracks[kind][k], key_times, rotation=kind == "rotation")
        trs = [np.broadcast_to(x, (len(key_times), x.shape[-1])) for x in trs]
        local[:, k] = _trs_matrix(trs[0], _unit_quat(doc, trs[1], f"the rotation of nodes[{i}]"), trs[2])
    return local


def _our_motion(world: np.ndarray, local: np.ndarray, rest: np.ndarray, tracks: dict, rows: list[int], fps: float,
                meta: dict) -> Motion:
    """A Motion of PoseGen's 24 joints from their world and own transforms (T, 24, 4, 4) and
    own rest transforms (24, 4, 4) (rows: their places in `tracks`). PoseGen's own files (no
    rest rotation or scale, only the pelvis translated, nothing above it that moves it) keep
    their rotations; any other is read from the joints' positions."""
    plain = (np.allclose(rest[:, :3, :3], np.eye(3), atol=1e-7) and np.allclose(world[:, 0], local[:, 0])
             and set(tracks["translation"]) & set(rows) <= {rows[0]} and not set(tracks["scale"]) & set(rows))
    if plain:
        quats = quat_wxyz_sign_continuous(matrix_to_quat_wxyz(local[..., :3, :3]))
        return Motion.from_rotations(local[:, 0, :3, 3], quats, rest[:, :3, 3], fps, metadata=meta)
    return Motion.from_joints(world[..., :3, 3], fps, metadata=meta)


def _unscaled(m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) affine transforms -> (..., 3, 3) their rotations (never scaled to nothing: _check_world)."""
    r = m[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def _rest_bones(rest: np.ndarray, parents: list[int]) -> np.ndarray:
    """PosedClip.rest_bones from the joints' rest world transforms (J, 4, 4) and their parents
    among them: each joint's offset from its parent in its own rest axes."""
    rest_p = rest[:, :3, 3]
    from_parent = np.array([rest_p[j] - (rest_p[p] if p >= 0 else 0.0) for j, p in enumerate(parents)])
    return np.einsum("jba,jb->ja", _unscaled(rest), from_parent)


def _vector(doc: _Doc, node: dict, key: str, size: int, default: list, i: int) -> np.ndarray:
    value = node.get(key, default)
    if not (isinstance(value, list) and len(value) == size and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                                    for v in value)):
        raise doc.fail(f"nodes[{i}].{key}", f"must be {size} numbers, got {value!r}")
    try:
        out = np.asarray(value, dtype=np.float64)
    except OverflowError:  # an integer beyond any float
        out = np.array([np.inf])
    if not np.isfinite(out).all():
        raise doc.fail(f"nodes[{i}].{key}", "holds non-finite values")
    return out


def _animation_tracks(doc: _Doc, anim: dict, where: str, place: dict[int, int]) -> dict[str, dict]:
    """{"translation": {k: (times, values, interpolation)}, "rotation": {...}, "scale": {...}} of
    the channels that animate the nodes of `place` (k: place[node]); values (K, 1, W),
    or (K, 3, W) for CUBICSPLINE (in-tangent, value, out-tangent)."""
    tracks: dict[str, dict[int, tuple[np.ndarray, np.ndarray, str]]] = {kind: {} for kind in _PATHS}
    samplers = doc.field(anim, "samplers", where, list)
    for c, ch in enumerate(doc.field(anim, "channels", where, list)):
        ch_where = f"{where}.channels[{c}]"
        if not isinstance(ch, dict):
            raise doc.fail(ch_where, "must be an object")
        target = doc.field(ch, "target", ch_where, dict)
        node, kind = target.get("node"), target.get("path")
        if not isinstance(node, int) or node not in place or not isinstance(kind, str) or kind not in _PATHS:
            continue  # another node's, or morph target weights: nothing of the skeleton
        s = doc.field(ch, "sampler", ch_where, int, minimum=0)
        if s >= len(samplers) or not isinstance(samplers[s], dict):
            raise doc.fail(f"{ch_where}.sampler", f"refers to sampler {s}, which does not exist")
        sampler, s_where = samplers[s], f"{where}.samplers[{s}]"
        times = doc.accessor(doc.field(sampler, "input", s_where, int, minimum=0))
        values = doc.accessor(doc.field(sampler, "output", s_where, int, minimum=0))
        if times.shape[1] != 1 or (len(times) > 1 and not (np.diff(times[:, 0]) > 0).all()):
            raise doc.fail(f"{s_where}.input", "must be scalar key times that increase")
        interpolation = sampler.get("interpolation", "LINEAR")
        if interpolation not in _INTERPOLATIONS:
            raise doc.fail(f"{s_where}.interpolation", f"is {interpolation!r}; valid: {', '.join(_INTERPOLATIONS)}")
        per_key = 3 if interpolation == "CUBICSPLINE" else 1  # in-tangent, value, out-tangent per key
        if values.shape != (per_key * len(times), _PATHS[kind]):
            raise doc.fail(f"{s_where}.output", f"holds {values.shape[0]} x {values.shape[1]} values for {len(times)} "
                                                f"{interpolation} {kind} keys")
        values = values.reshape(len(times), per_key, -1)
        if kind == "rotation":
            norms = np.linalg.norm(values[:, per_key // 2], axis=-1)
            if (norms < 1e-6).any():
                raise doc.fail(f"{s_where}.output", "holds a zero rotation quaternion")
            values[:, per_key // 2] /= norms[:, None]
        tracks[kind][place[node]] = (times[:, 0], values, interpolation)
    return tracks


def _sample(track: tuple[np.ndarray, np.ndarray, str], at: np.ndarray, rotation: bool = False) -> np.ndarray:
    """A channel's (K,) key times and (K, 1 or 3, W) key values sampled at `at` (S,) -> (S, W),
    as its interpolation says (held at either end); LINEAR rotations (xyzw) by slerp."""
    times, values, interpolation = track
    if interpolation == "CUBICSPLINE":
        points = values[:, 1]
    else:
        points = values[:, 0]
    if len(times) == 1:
        return np.repeat(points, len(at), axis=0)
    k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    span = times[k + 1] - times[k]
    s = np.clip((at - times[k]) / span, 0.0, 1.0)[:, None]
    if interpolation == "STEP":
        return np.where(at[:, None] >= times[k + 1][:, None], points[k + 1], points[k])
    if interpolation == "LINEAR" and rotation:
        a, b = quat_xyzw_to_wxyz(points[k]), quat_xyzw_to_wxyz(points[k + 1])
        return quat_wxyz_to_xyzw(quat_wxyz_slerp(a, b, s[:, 0]))
    if interpolation == "LINEAR":
        return (1 - s) * points[k] + s * points[k + 1]
    # Hermite between the keys, tangents scaled by the span (glTF's CUBICSPLINE).
    out_tangent, in_tangent = values[k, 2] * span[:, None], values[k + 1, 0] * span[:, None]
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * points[k] + (s3 - 2 * s2 + s) * out_tangent
            + (-2 * s3 + 3 * s2) * points[k + 1] + (s3 - s2) * in_tangent)


def _frame_rate(doc: _Doc, anim: dict, where: str, tracks: dict) -> float:
    """The animation's frame rate: PoseGen's own files record it (extras.fps); otherwise from
    the densest channel's key spacing, or 30 where keys are sparser than _DENSE_FPS (an
    authored clip, sampled between its keys)."""
    extras = anim.get("extras")
    if isinstance(extras, dict) and "fps" in extras:
        fps = extras["fps"]
        if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not 0 < fps <= MAX_FRAMES:
            raise doc.fail(f"{where}.extras.fps", f"must be a number of frames per second in (0, {MAX_FRAMES}], got {fps!r}")
        return float(fps)
    spacings = [float(np.median(np.diff(t))) for kind in tracks.values() for t, _, _ in kind.values() if len(t) > 1]
    if not spacings or 1.0 / min(spacings) < _DENSE_FPS:
        return 30.0
    return round(1.0 / min(spacings), 3)


def _sample_times(doc: _Doc, tracks: dict, fps: float, where: str) -> np.ndarray:
    """(T,) times at `fps` from the first key of any channel to the last."""
    firsts = [t[0] for kind in tracks.values() for t, _, _ in kind.values()]
    lasts = [t[-1] for kind in tracks.values() for t, _, _ in kind.values()]
    start, end = float(min(firsts)), float(max(lasts))
    count = int(round((end - start) * fps)) + 1
    if count > MAX_FRAMES:
        raise doc.fail(where, f"lasts {end - start:.6g} s: {count} frames at {fps:g} fps, beyond the {MAX_FRAMES} "
                              "PoseGen reads from one animation")
    return start + np.arange(count) / fps
