"""`posegen convert` of a BVH in chunks (posegen.streaming): the same Motion (to float rounding)
and the same .glb as the in-memory convert, whatever the chunk size; a bad file gives one
error naming the file and line and leaves nothing behind."""
from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest
from posegen.exporters.bvh.reader import BvhError

from posegen import streaming
from posegen_core.motion.motion import Motion

WILD = os.path.join(os.path.dirname(__file__), "data", "wild")
# Files that take the retargeting's decisions every way: a dropped reference frame and hands
# made up (CMU), feet and spine made up from the lowest frame (toeless), z up (FAIR), a root
# without position channels (three.js), a plain one (xsens).
FILES = ("cmu_07_01_walk_excerpt.bvh", "assimp_boxing_toeless_excerpt.bvh", "assimp_boxing_single_spine_excerpt.bvh",
         "fair_jumping_excerpt.bvh", "threejs_pirouette_excerpt.bvh", "pybvh_xsens_test2.bvh",
         "cmu_asf_jumping_jacks_excerpt.bvh")


def _same_motion(a: Motion, b: Motion) -> None:
    for name in ("joints", "root_translation", "local_quat_wxyz", "rest_offsets"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-9, err_msg=name)
    assert a.fps == b.fps
    meta_a, meta_b = dict(a.metadata), dict(b.metadata)
    assert meta_b.pop("fit_error_m") == pytest.approx(meta_a.pop("fit_error_m"), abs=1e-12)
    meta_a["retarget"] = dict(meta_a["retarget"])
    meta_b["retarget"] = dict(meta_b["retarget"])
    assert meta_b["retarget"].pop("scale") == pytest.approx(meta_a["retarget"].pop("scale"), rel=1e-12)
    assert meta_b == meta_a


def _repeated(src: str, dst: str, times: int) -> str:
    """src's frames `times` over (a bigger file of the same skeleton)."""
    with open(src, encoding="utf-8") as f:
        head, _, body = f.read().partition("MOTION")
    header_lines = body.strip().splitlines()
    frames = [ln for ln in header_lines[2:] if ln.strip()] * times
    with open(dst, "w", encoding="utf-8") as f:
        f.write(f"{head}MOTION\nFrames: {len(frames)}\n{header_lines[1]}\n")
        f.write("\n".join(frames) + "\n")
    return dst


@pytest.mark.parametrize("name", FILES)
@pytest.mark.parametrize("chunk", [1, 7, 4096])
def test_chunked_npz_equals_in_memory(tmp_path, name, chunk):
    src = os.path.join(WILD, name)
    streaming.convert(src, str(tmp_path / "a.npz"))
    streaming.convert(src, str(tmp_path / "b.npz"), chunk_frames=chunk)
    _same_motion(Motion.load_npz(str(tmp_path / "a.npz")), Motion.load_npz(str(tmp_path / "b.npz")))
    assert sorted(os.listdir(tmp_path)) == ["a.npz", "b.npz"]  # no temporary left


def _glb(path: str) -> tuple[dict, bytes]:
    with open(path, "rb") as f:
        data = f.read()
    magic, version, total = struct.unpack("<4sII", data[:12])
    assert (magic, version, total) == (b"glTF", 2, len(data))
    n = struct.unpack("<I", data[12:16])[0]
    binary = data[20 + n + 8:]
    assert struct.unpack("<I", data[20 + n:24 + n])[0] == len(binary)
    return json.loads(data[20:20 + n]), binary


def _close(a, b, path="") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert b == pytest.approx(a, abs=1e-9), path
    else:
        assert a == b, path


@pytest.mark.parametrize("name", ["cmu_07_01_walk_excerpt.bvh", "assimp_boxing_toeless_excerpt.bvh", "pybvh_xsens_test2.bvh"])
@pytest.mark.parametrize("body", [True, False])
def test_chunked_glb_equals_in_memory(tmp_path, name, body):
    src = os.path.join(WILD, name)
    streaming.convert(src, str(tmp_path / "a.glb"), body=body)
    streaming.convert(src, str(tmp_path / "b.glb"), body=body, chunk_frames=5)
    (ja, ba), (jb, bb) = _glb(str(tmp_path / "a.glb")), _glb(str(tmp_path / "b.glb"))
    _close(ja, jb)
    assert len(ba) == len(bb)
    # Float32 data (times, pelvis, rotations, the body) to float32 rounding; the indices exactly.
    anim_start = ja["bufferViews"][ja["accessors"][ja["animations"][0]["samplers"][0]["input"]]["bufferView"]]["byteOffset"]
    assert ba[:anim_start] == bb[:anim_start] or body  # the body's vertices follow the rest: rounding
    np.testing.assert_allclose(np.frombuffer(bb[anim_start:], "<f4"), np.frombuffer(ba[anim_start:], "<f4"), atol=1e-6)


@pytest.mark.parametrize("name", ["cmu_07_01_walk_excerpt.bvh", "fair_jumping_excerpt.bvh"])
@pytest.mark.parametrize("units,order", [("m", "ZXY"), ("cm", "XYZ")])
def test_chunked_bvh_equals_in_memory(tmp_path, name, units, order):
    from posegen.exporters.bvh import reader

    from posegen.formats import BvhOptions

    src = os.path.join(WILD, name)
    opts = BvhOptions(order=order, units=units)
    streaming.convert(src, str(tmp_path / "a.bvh"), bvh=opts)
    streaming.convert(src, str(tmp_path / "b.bvh"), bvh=opts, chunk_frames=9)
    a, b = (tmp_path / "a.bvh").read_text().splitlines(), (tmp_path / "b.bvh").read_text().splitlines()
    assert len(a) == len(b) and a.index("MOTION") == b.index("MOTION")
    # The same file up to the 6th decimal's rounding of values equal to 1e-15.
    ca, cb = reader.read(str(tmp_path / "a.bvh")), reader.read(str(tmp_path / "b.bvh"))
    assert ca.names == cb.names and ca.frame_time == cb.frame_time
    np.testing.assert_allclose(cb.offsets, ca.offsets, atol=1.5e-6)
    np.testing.assert_allclose(cb.motion, ca.motion, atol=1.5e-6 * (100 if units == "cm" else 1) + 1e-4)


def test_few_mb_file_small_chunks(tmp_path):
    src = _repeated(os.path.join(WILD, "cmu_07_01_walk_excerpt.bvh"), str(tmp_path / "long.bvh"), 120)
    assert os.path.getsize(src) > 2e6
    streaming.convert(src, str(tmp_path / "a.npz"))
    streaming.convert(src, str(tmp_path / "b.npz"), chunk_frames=256)
    _same_motion(Motion.load_npz(str(tmp_path / "a.npz")), Motion.load_npz(str(tmp_path / "b.npz")))


def test_small_files_convert_in_memory_big_ones_in_chunks(tmp_path, monkeypatch):
    src = os.path.join(WILD, "pybvh_xsens_test2.bvh")
    assert not streaming.streams(src, "x.npz")
    assert streaming.streams(src, "x.npz", chunk_frames=10)
    assert streaming.streams(src, "x.bvh", chunk_frames=10)
    assert not streaming.streams(os.path.join(WILD, "..", "x.npz"), "x.bvh", chunk_frames=10)  # BVH in only
    assert not streaming.streams(src, "x.npz", foot_lock=True, chunk_frames=10)
    monkeypatch.setattr(streaming, "STREAM_ABOVE_BYTES", 1000)
    assert streaming.streams(src, "x.glb")


@pytest.mark.parametrize("bad,message", [("12.5 oops", "not a number: 'oops'"), ("1 2 3", "frame has 3 values")])
def test_bad_line_names_file_and_line(tmp_path, bad, message):
    src = _repeated(os.path.join(WILD, "cmu_07_01_walk_excerpt.bvh"), str(tmp_path / "long.bvh"), 40)
    with open(src, encoding="utf-8") as f:
        lines = f.read().splitlines()
    at = len(lines) - 300  # deep in the file, past the first block of lines
    lines[at] = " ".join(lines[at].split()[:-1] + [bad.split()[-1]]) if "oops" in bad else bad
    with open(src, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    out = tmp_path / "out"
    out.mkdir()
    import posegen.exporters.bvh.reader as reader

    original = reader.read_frames

    def small_blocks(path, spill_dir, block_bytes=4096):
        return original(path, spill_dir, block_bytes)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(reader, "read_frames", small_blocks)
        with pytest.raises(BvhError) as caught:
            streaming.convert(src, str(out / "x.npz"), chunk_frames=64)
    assert str(caught.value).startswith(f"{src}:{at + 1}: ")
    assert message in str(caught.value)
    with pytest.raises(BvhError) as in_memory:
        streaming.convert(src, str(out / "x.npz"))
    assert str(in_memory.value) == str(caught.value)  # the same one error as the in-memory reader
    assert os.listdir(out) == []  # nothing written, no temporary left


def test_frame_count_mismatch(tmp_path):
    src = _repeated(os.path.join(WILD, "pybvh_xsens_test2.bvh"), str(tmp_path / "long.bvh"), 10)
    with open(src, encoding="utf-8") as f:
        text = f.read()
    with open(src, "w", encoding="utf-8") as f:
        f.write(text.replace("Frames: 610", "Frames: 700"))
    with pytest.raises(BvhError, match=r"long\.bvh:\d+: Frames: 700 declared but the file holds 610 frames"):
        streaming.convert(src, str(tmp_path / "x.glb"), chunk_frames=64)
    assert not os.path.exists(tmp_path / "x.glb")
