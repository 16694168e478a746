"""`posegen convert` of a big BVH in bounded memory: the file's MOTION numbers parsed a block
at a time into a temporary file (exporters.bvh.reader.read_frames), the retargeting in passes
over chunks of frames (posegen.retarget_chunks: the decisions that look at every
frame, such as the up axis, the floor and the scale, are made from whole passes, not from a
chunk), and the .npz, .glb or .bvh written chunk by chunk (into temporary files that are then
assembled into the target, for .npz and .glb) through a temporary file renamed into place (never a half-written
file). The result equals the in-memory convert to float rounding (tests/test_streaming.py);
peak memory is measured in benchmarks/bench_convert_memory.py.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from typing import IO

import numpy as np

from posegen_core._io import PARTIAL, atomic_write
from posegen_core.geometry.skeleton import JOINT_NAMES, NUM_JOINTS

# Files at least this big convert in chunks (smaller ones in memory, as before).
STREAM_ABOVE_BYTES = 32 << 20
CHUNK_FRAMES = 4096  # frames per chunk of the retargeting
STREAM_TARGETS = (".npz", ".glb", ".bvh")


def streams(src: str, dst: str, foot_lock: bool = False, chunk_frames: int | None = None) -> bool:
    """Whether convert takes the chunked path for src -> dst: a .bvh into .npz, .glb or .bvh, without
    foot locking (which looks at whole contacts), big (STREAM_ABOVE_BYTES) or asked for."""
    if foot_lock or not src.lower().endswith(".bvh") or os.path.splitext(dst)[1].lower() not in STREAM_TARGETS:
        return False
    if chunk_frames is not None:
        return True
    try:
        return os.path.getsize(src) >= STREAM_ABOVE_BYTES
    except OSError:
        return False


def convert(src: str, dst: str, bvh=None, body: bool = True, retarget=None, foot_lock: bool = False,
            chunk_frames: int | None = None) -> list[str]:
    """What `posegen convert` runs: pipeline.convert, except that a big .bvh (or any .bvh with
    chunk_frames) into .npz, .glb or .bvh converts in chunks (convert_chunked)."""
    from posegen import pipeline
    from posegen.formats import BvhOptions, check_extension

    if not streams(src, dst, foot_lock, chunk_frames):
        return pipeline.convert(src, dst, bvh=bvh, body=body, retarget=retarget, foot_lock=foot_lock)
    from posegen.exporters.bvh.writer import check_bvh_options

    bvh = bvh or BvhOptions()
    check_extension(dst)
    check_bvh_options(bvh.order, bvh.units, bvh.naming)
    return convert_chunked(src, dst, retarget, body=body, naming=bvh.naming, chunk_frames=chunk_frames, bvh_options=bvh)


def _copy(src_path: str, out: IO[bytes]) -> None:
    with open(src_path, "rb") as f:
        shutil.copyfileobj(f, out, 1 << 20)


def convert_chunked(src: str, dst: str, retarget=None, body: bool = True, naming: str = "smpl",
                    chunk_frames: int | None = None, bvh_options=None) -> list[str]:
    """A .bvh into .npz, .glb or .bvh (bvh_options: posegen.formats.BvhOptions), chunk by chunk
    (see the module); returns [dst]."""
    from posegen.exporters.bvh.reader import read_frames
    from posegen.formats import BvhOptions
    from posegen.retarget_chunks import ChunkedMotion

    ext = os.path.splitext(dst)[1].lower()
    folder = os.path.dirname(os.path.abspath(dst))
    if not os.path.isfile(src):
        raise FileNotFoundError(f"no such file: {src}")
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"output folder does not exist: {folder}")
    work = tempfile.mkdtemp(prefix=f".{os.path.basename(dst)}.", suffix=PARTIAL, dir=folder)
    try:
        frames = read_frames(src, work)
        try:
            motion = ChunkedMotion(frames, retarget, chunk_frames or CHUNK_FRAMES)
            if ext == ".npz":
                _write_npz(motion, dst, work)
            elif ext == ".bvh":
                from posegen.exporters.bvh.writer import write_bvh_chunks

                bvh = bvh_options or BvhOptions()
                write_bvh_chunks(dst, motion.rest_offsets, motion.fps, motion.num_frames,
                                 ((c.root_translation, c.local_quat_wxyz) for c in motion.chunks()),
                                 order=bvh.order, units=bvh.units, naming=bvh.naming)
            else:
                _write_glb(motion, dst, work, body, naming)
        finally:
            frames.close()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return [dst]


def _write_npz(motion, dst: str, work: str) -> None:
    """Motion.save_npz's arrays, the frames' ones spilled chunk by chunk then copied into the zip."""
    names = ("joints", "root_translation", "local_quat_wxyz")
    paths = {n: os.path.join(work, n + ".raw") for n in names}
    files = {n: open(p, "wb") for n, p in paths.items()}
    try:
        for c in motion.chunks():
            files["joints"].write(np.ascontiguousarray(c.joints, dtype="<f8").tobytes())
            files["root_translation"].write(np.ascontiguousarray(c.root_translation, dtype="<f8").tobytes())
            files["local_quat_wxyz"].write(np.ascontiguousarray(c.local_quat_wxyz, dtype="<f8").tobytes())
    finally:
        for f in files.values():
            f.close()
    n = motion.num_frames
    shapes = {"joints": (n, NUM_JOINTS, 3), "root_translation": (n, 3), "local_quat_wxyz": (n, NUM_JOINTS, 4)}
    labels = json.dumps({"action": motion.action, "style": motion.style, "metadata": motion.metadata})
    small = {"fps": np.asanyarray(motion.fps), "rest_offsets": motion.rest_offsets,
             "joint_names": np.array(JOINT_NAMES), "labels": np.asanyarray(labels)}
    with atomic_write(dst) as out, zipfile.ZipFile(out, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as z:
        for key in ("fps", "joints", "root_translation", "local_quat_wxyz", "rest_offsets", "joint_names", "labels"):
            with z.open(key + ".npy", "w", force_zip64=True) as w:
                if key in small:
                    np.lib.format.write_array(w, small[key], allow_pickle=False)
                    continue
                header = {"descr": np.lib.format.dtype_to_descr(np.dtype("<f8")), "fortran_order": False,
                          "shape": shapes[key]}
                np.lib.format.write_array_header_1_0(w, header)
                _copy(paths[key], w)


def _write_glb(motion, dst: str, work: str, body: bool, naming: str) -> None:
    """write_glb's file of one motion: the JSON and the static part (skin, body) from a one-frame
    motion of the same rest, the animation's arrays (times, pelvis, each joint's rotations)
    sized to every frame, written from per-array files spilled chunk by chunk."""
    from posegen.exporters.gltf.writer import GltfError, glb_head, gltf_and_binary
    from posegen_core.geometry.rotations import quat_wxyz_to_xyzw
    from posegen_core.motion.motion import Motion

    root_path = os.path.join(work, "root.raw")
    quat_paths = [os.path.join(work, f"q{j:02d}.raw") for j in range(NUM_JOINTS)]
    first = None
    largest = float(np.abs(motion.rest_offsets).max())
    root_f = open(root_path, "wb")
    quat_fs = [open(p, "wb") for p in quat_paths]
    try:
        for c in motion.chunks():
            if first is None:
                first = Motion(fps=motion.fps, joints=c.joints[:1], root_translation=c.root_translation[:1],
                               local_quat_wxyz=c.local_quat_wxyz[:1], rest_offsets=motion.rest_offsets)
            largest = max(largest, float(np.abs(c.joints).max()))
            root_f.write(c.root_translation.astype(np.float32).tobytes())
            q = quat_wxyz_to_xyzw(c.local_quat_wxyz).astype(np.float32).transpose(1, 0, 2)
            q /= np.linalg.norm(q, axis=-1, keepdims=True)
            for j in range(NUM_JOINTS):
                quat_fs[j].write(np.ascontiguousarray(q[j]).tobytes())
    finally:
        root_f.close()
        for f in quat_fs:
            f.close()
    if first is None:
        raise GltfError("no motions to write")
    if largest > 1e30:
        raise GltfError(f"motion 0 has coordinates of {largest:.3g} m, beyond what glTF's 32-bit floats hold")
    gltf, binary = gltf_and_binary([first], body=body, naming=naming)
    n = motion.num_frames
    anim = gltf["animations"][0]
    time_acc = gltf["accessors"][anim["samplers"][0]["input"]]
    root_acc = gltf["accessors"][anim["samplers"][0]["output"]]
    quat_accs = [gltf["accessors"][s["output"]] for s in anim["samplers"][1:]]
    static = gltf["bufferViews"][time_acc["bufferView"]]["byteOffset"]
    views = gltf["bufferViews"]
    views[time_acc["bufferView"]].update(byteOffset=static, byteLength=4 * n)
    views[root_acc["bufferView"]].update(byteOffset=static + 4 * n, byteLength=12 * n)
    views[quat_accs[0]["bufferView"]].update(byteOffset=static + 16 * n, byteLength=16 * NUM_JOINTS * n)
    time_acc.update(count=n, min=[0.0], max=[float((np.arange(n - 1, n, dtype=np.float64) / motion.fps).astype(np.float32)[0])])
    root_acc["count"] = n
    for j, acc in enumerate(quat_accs):
        acc["count"] = n
        acc.pop("byteOffset", None)
        if j:
            acc["byteOffset"] = j * n * 16
    length = static + 16 * n + 16 * NUM_JOINTS * n
    gltf["buffers"] = [{"byteLength": length}]
    with atomic_write(dst) as out:
        for part in glb_head(gltf, length):
            out.write(part)
        out.write(binary[:static])
        for s in range(0, n, CHUNK_FRAMES):
            times = (np.arange(s, min(n, s + CHUNK_FRAMES), dtype=np.float64) / motion.fps).astype(np.float32)
            out.write(times.tobytes())
        _copy(root_path, out)
        for p in quat_paths:
            _copy(p, out)
