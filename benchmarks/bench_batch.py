"""`posegen batch`: 2 local Ray workers against 1 on motions with pose guides (the same job,
the same bytes), and the driver's memory as a job grows from 1,000 to 100,000 motions.

Speed: `motions` motions of `frames` frames, npz and OpenPose guides (DWPose images) on a
`guide` canvas, each run on a fresh local Ray cluster (startup included: what a user waits for).
Memory: the driver (planning, bookkeeping, the manifest) under tracemalloc, its shards answered
by a stand-in executor that writes nothing, so that only the driver's own memory is measured.

    python -m benchmarks.run batch            # 2000 motions (the issue's goal: 1.7x)
    POSEGEN_BENCH_BATCH_MOTIONS=200 python -m benchmarks.run batch
"""
from __future__ import annotations

import os
import tempfile
import time
import tracemalloc


def _job(out: str, motions: int, frames: int, guide: str):
    from posegen import batch
    from posegen.cli import _bvh_options, _guide_options, build_parser

    argv = ["batch", "--action", "walk,run", "--count", str(max(1, motions // 2)), "--frames", str(frames),
            "--format", "npz,openpose", "--guide-size", guide, "--out", out, "--quiet"]
    args = build_parser().parse_args(argv)
    return batch.make_job(args, _bvh_options(args), _guide_options(args))


def _timed_run(out: str, workers: int, motions: int, frames: int, guide: str) -> float:
    from posegen import batch

    started = time.perf_counter()
    executor = batch.RayExecutor(workers=workers)
    try:
        batch.run(_job(out, motions, frames, guide), executor)
    finally:
        executor.close()
    return time.perf_counter() - started


class _Stand_in:
    """Answers each shard at once with one made-up record per motion (nothing generated or written)."""

    workers = 1

    def map(self, job, shards):
        for shard in shards:
            yield shard, [{"file": f"{job.stem(shard.action, shard.style, i)}.npz", "sha256": "0" * 64}
                          for i in range(shard.start, shard.stop)]

    def close(self) -> None:
        pass


def driver_peak_bytes(motions: int, tmp: str) -> int:
    """tracemalloc's peak over planning and running a job of `motions` npz motions."""
    from posegen import batch

    job = _job(os.path.join(tmp, f"mem{motions}"), motions, 16, "64x64")
    tracemalloc.start()
    try:
        batch.run(job, _Stand_in(), every=3600.0)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def run(motions: int | None = None, frames: int = 20, guide: str = "128x128") -> list[dict]:
    motions = motions or int(os.environ.get("POSEGEN_BENCH_BATCH_MOTIONS", "2000"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        one = _timed_run(os.path.join(tmp, "one"), 1, motions, frames, guide)
        two = _timed_run(os.path.join(tmp, "two"), 2, motions, frames, guide)
        rows.append({"benchmark": f"batch: {motions} motions x {frames} frames with guides ({guide}), 2 local workers",
                     "value": two, "unit": "s", "baseline": "1 worker", "baseline_value": one, "ratio": one / two,
                     "goal": ">= 1.7x"})
        peaks = {n: driver_peak_bytes(n, tmp) for n in (1000, 10000, 100000)}
        rows.append({"benchmark": "batch: driver's peak memory (tracemalloc), 100,000 motions", "value": peaks[100000] / 2 ** 20,
                     "unit": "MiB", "baseline": "1,000 motions", "baseline_value": peaks[1000] / 2 ** 20,
                     "ratio": peaks[100000] / peaks[1000], "goal": "flat (~1x)"})
        rows.append({"benchmark": "batch: driver's peak memory (tracemalloc), 10,000 motions", "value": peaks[10000] / 2 ** 20,
                     "unit": "MiB", "baseline": "1,000 motions", "baseline_value": peaks[1000] / 2 ** 20,
                     "ratio": peaks[10000] / peaks[1000], "goal": "flat (~1x)"})
    return rows
