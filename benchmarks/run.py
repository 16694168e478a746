"""Run every benchmark and print one table (value, baseline run beside it, ratio, goal)."""
from __future__ import annotations

import sys

import posegen_core  # noqa: F401  first: it picks OpenBLAS's kernel before numpy loads (see posegen_core/sampler/_blas.py)
from benchmarks import (
    bench_batch,
    bench_blender,
    bench_bvh_read,
    bench_convert_memory,
    bench_directed,
    bench_eval,
    bench_export,
    bench_guides,
    bench_sampler,
    bench_styles,
    bench_train_step,
)

BENCHMARKS = {"batch": bench_batch, "blender": bench_blender, "bvh_read": bench_bvh_read, "directed": bench_directed, "eval": bench_eval,
              "convert_memory": bench_convert_memory, "export": bench_export,
              "guides": bench_guides, "sampler": bench_sampler, "styles": bench_styles, "train_step": bench_train_step}


def main(names: list[str]) -> int:
    rows = []
    for name in names or BENCHMARKS:
        print(f"running {name} ...", file=sys.stderr, flush=True)
        rows += BENCHMARKS[name].run()
    fmt = lambda v, suffix="": "-" if v is None else f"{v:.3g}{suffix}"
    print("| benchmark | value | unit | baseline | baseline value | ratio | goal |\n|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['benchmark']} | {fmt(r['value'])} | {r['unit']} | {r['baseline']} | {fmt(r['baseline_value'])} | "
              f"{fmt(r['ratio'], 'x')} | {r['goal']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
