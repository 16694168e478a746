"""Directed motion (posegen_core.motion.directing through posegen.pipeline) with the bundled model:
what the options cost beside plain generate(), then the goals' measures of
posegen/evaluate_directed.py (paths, long motions, loops, given poses; `posegen eval
--protocol directed` writes those alone as a report). The data's measures come from the
model's training windows (../shared, cached by train.data), so this needs the train extra and
the data.

    python -m benchmarks.run directed
"""
from __future__ import annotations

import os

import numpy as np

from benchmarks.timing import best_of


def _timing_rows(gen) -> list[dict]:
    from posegen import evaluate_directed, pipeline

    wild = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "data", "wild")
    # The pose as a front end holds it once read (Blender's current pose, a file read once).
    pose = pipeline.read_pose(os.path.join(wild, "cmu_07_01_walk_excerpt.bvh"), -1)
    base: dict[str, object] = {"action": "walk", "frames": 60, "foot_lock": False}
    plain = best_of(lambda: gen.generate("walk", n=1, frames=60), repeats=10)
    cases: dict[str, dict[str, object]] = {
        "path (4 m straight, 60 frames)": {"path": np.array([[0.0, 0.0], [0.0, 4.0]]), "seconds": 3.0},
        "loop (about 60 frames)": {"loop": True}, "from and to a given pose": {"from_pose": pose, "to_pose": pose}}
    rows = [evaluate_directed.row("generate() one 60-frame Motion", plain * 1000, "ms", goal="<= 20 ms")]
    for name, extra in cases.items():
        values = {**base, **extra}
        if "seconds" in values:
            values.pop("frames")
        t = best_of(lambda v=values: pipeline.generate(pipeline.Request.make(**v)), repeats=10)
        rows.append(evaluate_directed.row(f"directed generate, {name}", t * 1000, "ms",
                                          "generate() one 60-frame Motion", plain * 1000, "<= 2x"))
    return rows


def run() -> list[dict]:
    from posegen import evaluate_directed, pipeline

    return _timing_rows(pipeline.generator()) + evaluate_directed.measure()
