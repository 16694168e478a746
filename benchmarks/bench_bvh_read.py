"""BVH reading: all of Bandai-Namco dataset-2, and the bvhio package on the same files; and the
peak memory of reading one ~100 MB file, against parsing the same file from its text."""
from __future__ import annotations

import os
import time

from posegen.exporters.bvh import reader as bvh
from posegen.train import paths


def dataset2_files() -> list[str]:
    folder = paths.unpack_bandai_namco(2)
    return sorted(os.path.join(folder, f) for f in os.listdir(folder) if f.endswith(".bvh"))


def run(subset: int = 300) -> list[dict]:
    import bvhio

    files = dataset2_files()
    size = sum(os.path.getsize(f) for f in files)
    started = time.perf_counter()
    frames = sum(bvh.read(f).num_frames for f in files)
    ours_all = time.perf_counter() - started
    # Side by side on an evenly spread subset: bvhio only parses (no world positions),
    # ours parses and runs forward kinematics for every frame.
    some = files[:: max(1, len(files) // subset)]
    started = time.perf_counter()
    for f in some:
        bvh.read(f)
    ours = time.perf_counter() - started
    started = time.perf_counter()
    for f in some:
        bvhio.readAsBvh(f)
    theirs = time.perf_counter() - started
    return memory_rows(files[0]) + [
        {"benchmark": f"read all of dataset-2 ({len(files)} files, {size / 1e6:.0f} MB, {frames} frames)",
         "value": ours_all, "unit": "s", "baseline": "-", "baseline_value": None, "ratio": None, "goal": "<= 60 s"},
        {"benchmark": f"BVH read, {len(some)} dataset-2 files (ours incl. world positions)", "value": ours, "unit": "s",
         "baseline": "bvhio.readAsBvh (parse only)", "baseline_value": theirs, "ratio": theirs / ours, "goal": ">= 3x"},
    ]


def _peak(fn) -> int:
    import tracemalloc

    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def memory_rows(template: str, target_mb: float = 100.0) -> list[dict]:
    """Peak traced memory (numpy's arrays included) of bvh.read on a file of about target_mb,
    made by repeating a dataset-2 clip's frames; the baseline parses the same file's text."""
    import tempfile

    with open(template, encoding="utf-8") as f:
        text = f.read()
    head, _, body = text.partition("MOTION")
    lines = body.strip().splitlines()[2:]
    repeat = max(1, int(target_mb * 1e6 / len("\n".join(lines))))
    frames = lines * repeat
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "big.bvh")
        with open(path, "w", encoding="utf-8") as f:
            f.write(f"{head}MOTION\nFrames: {len(frames)}\nFrame Time: 0.008333\n")
            f.write("\n".join(frames) + "\n")
        del frames, lines
        size = os.path.getsize(path)
        ours = _peak(lambda: bvh.read(path))

        def from_text():
            with open(path, encoding="utf-8") as f:
                bvh.parse(f.read(), path)

        theirs = _peak(from_text)
    return [{"benchmark": f"BVH read peak memory, one {size / 1e6:.0f} MB file (x file size)", "value": ours / size,
             "unit": "x", "baseline": "bvh.parse of the file's text", "baseline_value": theirs / size,
             "ratio": theirs / ours, "goal": "<= 3x the file size"}]
