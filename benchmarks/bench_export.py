"""Export of one 10,000-frame motion."""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np


def run(frames: int = 10_000) -> list[dict]:
    from exporters.bvh import write_bvh
    from posegen_core import Motion
    from posegen_core.skeleton import DEFAULT_REST_OFFSETS

    rng = np.random.default_rng(0)
    lie = np.cumsum(rng.normal(scale=0.02, size=(frames, 24, 3)), axis=0)
    lie[:, 0] = 0
    root = np.cumsum(rng.normal(scale=0.01, size=(frames, 3)), axis=0) + [0, 0.9, 0]
    motion = Motion.from_lie(root, lie, DEFAULT_REST_OFFSETS, fps=20)
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        write_bvh(motion, os.path.join(tmp, "long.bvh"))
        bvh_s = time.perf_counter() - started
    return [{"benchmark": f"BVH export, one {frames}-frame motion", "value": bvh_s, "unit": "s", "baseline": "-",
             "baseline_value": None, "ratio": None, "goal": "<= 0.5 s"}]
