import os
import re
import time

import numpy as np
import pytest
from posegen.exporters.bvh import reader as bvh
from posegen.exporters.bvh.reader import BvhError

from posegen_core.geometry import rotations as rot


def small_bvh(order="ZXY", root_order="XYZ", frames=4, newline="\n", seed=0, fmt="{:.6f}"):
    """A 4-joint chain with an End Site; the same rotations written in the given orders."""
    rng = np.random.default_rng(seed)
    mats = rot.so3_exp(rng.normal(scale=0.6, size=(frames, 4, 3)))
    root_pos = rng.normal(size=(frames, 3))
    chans = " ".join(f"{a}rotation" for a in order)
    lines = [
        "HIERARCHY", "ROOT Hips", "{", "\tOFFSET 0 0 0",
        "\tCHANNELS 6 Xposition Yposition Zposition " + " ".join(f"{a}rotation" for a in root_order),
        "\tJOINT Spine", "\t{", "\t\tOFFSET 0 10 0", f"\t\tCHANNELS 3 {chans}",
        "\t\tJOINT Neck", "\t\t{", "\t\t\tOFFSET 0 12.5 1", f"\t\t\tCHANNELS 3 {chans}",
        "\t\t\tEnd Site", "\t\t\t{", "\t\t\t\tOFFSET 0 5 0", "\t\t\t}", "\t\t}", "\t}",
        "\tJOINT Leg", "\t{", "\t\tOFFSET 3 -2 0", f"\t\tCHANNELS 3 {chans}",
        "\t\tEnd Site", "\t\t{", "\t\t\tOFFSET 0 -40 0", "\t\t}", "\t}", "}",
        "MOTION", f"Frames: {frames}", "Frame Time: 0.0333333",
    ]
    for t in range(frames):
        vals = list(root_pos[t]) + list(np.rad2deg(rot.matrix_to_euler(mats[t, 0], root_order)))
        for j in (1, 2, 3):
            vals += list(np.rad2deg(rot.matrix_to_euler(mats[t, j], order)))
        lines.append(" ".join(fmt.format(v) for v in vals))
    return newline.join(lines) + newline


def test_reads_every_sample_clip(sample_files):
    assert len(sample_files) == 24
    for path in sample_files:
        clip = bvh.read(path)
        assert len(clip.names) == 22 and clip.num_frames > 10
        assert clip.world_positions.shape == (clip.num_frames, 22, 3)
        assert np.isfinite(clip.world_positions).all()
        assert abs(clip.fps - 30.0) < 0.01


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_any_channel_order_gives_the_same_pose(order):
    ref = bvh.parse(small_bvh("ZXY"))
    other = bvh.parse(small_bvh(order, root_order=order[::-1]))
    np.testing.assert_allclose(other.world_positions, ref.world_positions, atol=1e-4)


def test_world_positions_follow_the_hierarchy():
    clip = bvh.parse(small_bvh())
    r = clip.world_rotations
    p = clip.world_positions
    np.testing.assert_allclose(p[:, 2], p[:, 1] + np.einsum("tij,j->ti", r[:, 1], [0, 12.5, 1]), atol=1e-9)
    assert clip.end_sites[2].tolist() == [0, 5, 0] and clip.names == ("Hips", "Spine", "Neck", "Leg")


def test_crlf_tabs_and_exponents_parse_the_same():
    ref = bvh.parse(small_bvh())
    crlf = bvh.parse(small_bvh(newline="\r\n"))
    expo = bvh.parse(small_bvh(fmt="{:.6e}"))
    spaced = bvh.parse(small_bvh().replace("\t", "  ").replace(" 0 10 0", "\t0\t1.0E+01\t0"))
    for other in (crlf, expo, spaced):
        np.testing.assert_allclose(other.world_positions, ref.world_positions, atol=1e-4)


def test_position_channels_of_a_joint_replace_its_offset():
    text = small_bvh().replace("CHANNELS 3 Zrotation Xrotation Yrotation\n\t\tJOINT Neck",
                               "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\t\tJOINT Neck", 1)
    lines = text.splitlines()
    start = lines.index("MOTION") + 3
    for i in range(start, len(lines)):
        vals = lines[i].split()
        lines[i] = " ".join(vals[:6] + ["0", "20", "0"] + vals[6:])
    clip = bvh.parse("\n".join(lines) + "\n")
    np.testing.assert_allclose(clip.local_translations[:, 1], np.broadcast_to([0, 20, 0], (4, 3)))


def expect_error(text, pattern, line=None):
    with pytest.raises(BvhError, match=pattern) as err:
        bvh.parse(text, "broken.bvh")
    assert str(err.value).startswith("broken.bvh")
    if line is not None:
        assert err.value.line == line, str(err.value)


def test_bad_input_names_file_and_line():
    good = small_bvh()
    lines = good.splitlines()
    data0 = lines.index("MOTION") + 3
    expect_error(good.split("MOTION")[0], "no MOTION section")
    expect_error("", "empty file")
    expect_error(good.replace("Frames: 4", "Frames: 9"), "Frames: 9 declared but the file holds 4 frames")
    bad = lines.copy()
    bad[data0 + 1] = bad[data0 + 1] + " 1.0"
    expect_error("\n".join(bad), "frame has 16 values, the HIERARCHY declares 15", line=data0 + 2)
    bad = lines.copy()
    bad[data0 + 2] = bad[data0 + 2].replace(bad[data0 + 2].split()[3], "abc", 1)
    expect_error("\n".join(bad), "not a number: 'abc'", line=data0 + 3)
    bad = lines.copy()
    bad[data0] = bad[data0].replace(bad[data0].split()[0], "nan", 1)
    expect_error("\n".join(bad), "non-finite", line=data0 + 1)
    expect_error(good.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation", 1), "not a channel name", line=9)
    expect_error(good.replace("CHANNELS 3", "CHANNELS 4", 1), "found 'JOINT'|channel")
    expect_error(good.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"), "expected a number for Spine OFFSET", line=8)
    expect_error(good[: good.index("JOINT Leg")] + "\nMOTION\nFrames: 0\nFrame Time: 0.1\n", "unexpected end|MOTION|expected")
    expect_error(good.replace("Frame Time: 0.0333333", "Frame Time: -1"), "Frame Time must be positive")
    # A truncated file: cut in the middle of the data.
    expect_error(good[: len(good) - 40], "frame has|declared")


def test_missing_file_is_a_bvh_error(tmp_path):
    with pytest.raises(BvhError, match="cannot open"):
        bvh.read(tmp_path / "nope.bvh")


def _mutations(text: str, rng: np.random.Generator, count: int):
    tokens = re.split(r"(\s+)", text)
    alphabet = ["{", "}", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "6", "3", "-", "1e309", "nan", "x", "", "\n", "MOTION"]
    for _ in range(count):
        kind = rng.integers(5)
        t = list(tokens)
        i = int(rng.integers(len(t)))
        if kind == 0:
            t[i] = str(alphabet[rng.integers(len(alphabet))])
        elif kind == 1:
            del t[i: i + int(rng.integers(1, 20))]
        elif kind == 2:
            t.insert(i, t[int(rng.integers(len(t)))])
        elif kind == 3:
            yield text[: int(rng.integers(len(text)))]
            continue
        else:
            t[i] = t[i][::-1]
        yield "".join(t)


def test_fuzz_10000_mutated_files_never_crash_or_hang():
    """Every mutant either parses to finite arrays or raises BvhError; nothing else."""
    text = small_bvh(frames=3)
    rng = np.random.default_rng(1234)
    started = time.time()
    parsed = failed = 0
    for mutant in _mutations(text, rng, 10_000):
        try:
            clip = bvh.parse(mutant, "fuzz.bvh")
        except BvhError:
            failed += 1
            continue
        assert np.isfinite(clip.world_positions).all()
        parsed += 1
    assert parsed + failed == 10_000 and failed > 1000 and parsed > 100
    assert time.time() - started < 120  # a guard against hangs, not a speed goal


@pytest.mark.slow
def test_reads_all_of_dataset_2():
    from posegen.train import paths

    from tests.conftest import require_shared

    require_shared("data", "bandai-namco", "bandai-namco-motiondataset-2.tar.xz")
    folder = paths.unpack_bandai_namco(2)
    files = sorted(f for f in os.listdir(folder) if f.endswith(".bvh"))
    assert len(files) == 2902
    frames = 0
    for f in files:
        clip = bvh.read(os.path.join(folder, f))
        assert np.isfinite(clip.world_positions).all(), f
        frames += clip.num_frames
    assert frames == 384_931


@pytest.mark.parametrize("ending", ["\n", "\r\n", "\r"])
def test_every_kind_of_line_ending_reads_the_same(tmp_path, ending):
    """LF, CRLF (Windows) and CR only (old Mac tools): the same clip (CR-only files were refused
    after their header: 'declared but the file holds 0 frames')."""
    src = os.path.join(os.path.dirname(__file__), "data", "wild", "cmu_07_01_walk_excerpt.bvh")
    with open(src, encoding="utf-8") as f:
        text = f.read().replace("\r\n", "\n")
    path = tmp_path / "walk.bvh"
    path.write_bytes(text.replace("\n", ending).encode())
    clip, reference = bvh.read(str(path)), bvh.parse(text)
    assert clip.motion.shape == reference.motion.shape and np.array_equal(clip.motion, reference.motion)
