"""The whole Table-1 evaluation: ground truth and every model in models/ (five rows), 3000
samples, 20 repetitions, as `posegen eval` runs it."""
from __future__ import annotations

import os
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(samples: int = 3000, repetitions: int = 20) -> list[dict]:
    from posegen.train.evaluate import evaluate_bandai

    started = time.perf_counter()
    report = evaluate_bandai(os.path.join(ROOT, "models"), os.path.join(ROOT, "models", "classifier-bandai2"),
                             samples=samples, repetitions=repetitions, log=None)
    seconds = time.perf_counter() - started
    return [{"benchmark": f"Table-1 evaluation, {len(report['rows'])} rows x {samples} samples x {repetitions} repetitions",
             "value": seconds, "unit": "s", "baseline": "-", "baseline_value": None, "ratio": None, "goal": "<= 600 s"}]
