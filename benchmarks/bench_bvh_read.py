"""BVH reading: all of Bandai-Namco dataset-2, and the bvhio package on the same files."""
from __future__ import annotations

import os
import time

from posegen_core import bvh, paths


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
    return [
        {"benchmark": f"read all of dataset-2 ({len(files)} files, {size / 1e6:.0f} MB, {frames} frames)",
         "value": ours_all, "unit": "s", "baseline": "-", "baseline_value": None, "ratio": None, "goal": "<= 60 s"},
        {"benchmark": f"BVH read, {len(some)} dataset-2 files (ours incl. world positions)", "value": ours, "unit": "s",
         "baseline": "bvhio.readAsBvh (parse only)", "baseline_value": theirs, "ratio": theirs / ours, "goal": ">= 3x"},
    ]
