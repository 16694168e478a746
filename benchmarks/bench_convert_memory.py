"""Peak memory of `posegen convert` of a big BVH (issue 28: at most 3x the file's size, to .npz
and to .glb; .bvh beside them), as the ratio of the process's peak resident set to the file's size. The file is
made in a temporary folder by repeating the frames of a real capture (CMU's walk in
tests/data/wild, the densest text per frame there: 96 channels); each convert runs as its own
`python -m posegen convert` process, whose peak RSS comes from os.wait4. The baseline row runs
today's in-memory path (posegen.formats.read_motions + write_file) on the same file.

    python -m benchmarks.bench_convert_memory [MB ...]     (default 100)
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

TEMPLATE = os.path.join(os.path.dirname(__file__), "..", "tests", "data", "wild", "cmu_07_01_walk_excerpt.bvh")
IN_MEMORY = ("import sys; from posegen.formats import read_motions, write_file; "
             "write_file(read_motions(sys.argv[1]), sys.argv[2])")


def make_bvh(path: str, target_bytes: float, template: str = TEMPLATE) -> int:
    """A BVH of about target_bytes: template's frames repeated (written a block at a time)."""
    with open(template, encoding="utf-8") as f:
        head, _, body = f.read().partition("MOTION")
    lines = body.strip().splitlines()
    frames = [ln.strip() for ln in lines[2:] if ln.strip()]
    block = "\n".join(frames) + "\n"
    repeat = max(1, int(target_bytes / len(block)))
    with open(path, "w", encoding="utf-8") as f:
        f.write(f"{head}MOTION\nFrames: {len(frames) * repeat}\n{lines[1].strip()}\n")
        for _ in range(repeat):
            f.write(block)
    return os.path.getsize(path)


def peak_rss(args: list[str]) -> tuple[int, float]:
    """(peak resident bytes, seconds) of one child process."""
    started = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise RuntimeError(f"{' '.join(args)} failed ({proc.returncode})")
    return usage.ru_maxrss * 1024, time.perf_counter() - started  # ru_maxrss: KiB on Linux


def run(sizes_mb: tuple[float, ...] = (100.0,), baseline: bool = True) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for mb in sizes_mb:
            src = os.path.join(tmp, "big.bvh")
            size = make_bvh(src, mb * 1e6)
            for ext in (".npz", ".glb", ".bvh"):
                dst = os.path.join(tmp, "out" + ext)
                peak, seconds = peak_rss([sys.executable, "-m", "posegen", "convert", src, dst])
                rows.append({"benchmark": f"posegen convert {size / 1e6:.0f} MB BVH to {ext} peak RSS (x file size; {seconds:.0f} s)",
                             "value": peak / size, "unit": "x", "baseline": "file size", "baseline_value": 1.0,
                             "ratio": peak / size, "goal": "<= 3x"})
                os.unlink(dst)
            if baseline:
                dst = os.path.join(tmp, "out.npz")
                peak, seconds = peak_rss([sys.executable, "-c", IN_MEMORY, src, dst])
                rows.append({"benchmark": f"in-memory convert (read_motions + write_file) {size / 1e6:.0f} MB BVH to .npz "
                                          f"peak RSS (x file size; {seconds:.0f} s)",
                             "value": peak / size, "unit": "x", "baseline": "file size", "baseline_value": 1.0,
                             "ratio": peak / size, "goal": "-"})
                os.unlink(dst)
            os.unlink(src)
    return rows


if __name__ == "__main__":
    sizes = tuple(float(a) for a in sys.argv[1:]) or (100.0,)
    for row in run(sizes, baseline=sizes == (100.0,)):
        print(f"{row['benchmark']}: {row['value']:.2f}x")
