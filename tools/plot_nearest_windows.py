"""Draw the README's realism figure: for an arm action, the moving wrist's height over the pelvis
in motions the bundled model generates (top row) and in held-out real takes (bottom row), each
beside its nearest training window (dashed; the distance of the report's realism measure in the
title), the other wrist in grey. It shows where the arm actions' distance lies: in the course
(a hand that starts half-raised, comes down slowly, stops short of its rest), not in the facing.

    python tools/plot_nearest_windows.py [--model DIR] [--action raise-up-left-hand] [--out docs/nearest_windows.png]
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv: list[str]) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from posegen.train import data as data_mod
    from posegen.train import evaluate, metrics

    from posegen_core._io import atomic_write
    from posegen_core.geometry.skeleton import JOINT_NAMES
    from posegen_core.sampler.generator import Generator

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default=None, help="model folder (default: the bundled model)")
    p.add_argument("--action", default="raise-up-left-hand", help="an action of dataset-2 or dataset-1")
    p.add_argument("--count", type=int, default=6, help="motions per row")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "nearest_windows.png"))
    args = p.parse_args(argv)
    gen = Generator.load(args.model)
    windows = data_mod.load_or_build("bandai", log=None, min_clips=5)
    if args.action not in windows.actions or args.action not in gen.actions:
        raise SystemExit(f"unknown action {args.action!r}; choose one of {', '.join(a for a in gen.actions if a in windows.actions)}")
    bank = evaluate.realism_banks(windows, windows.subset("train"))[args.action]
    test = windows.subset("test")
    held = test[windows.action[test] == windows.actions.index(args.action)]
    held = held[np.linspace(0, len(held) - 1, min(args.count, len(held))).astype(int)]  # spread over the held-out takes
    rows = {"generated": np.stack([m.joints for m in gen.generate(args.action, n=args.count, frames=windows.joints.shape[1],
                                                                   seed=args.seed)]),
            "held-out take": windows.joints[held]}
    side = "left" if "left" in args.action else "right"
    moving, other = JOINT_NAMES.index(f"{side}_wrist"), JOINT_NAMES.index(f"{'right' if side == 'left' else 'left'}_wrist")
    fig, axes = plt.subplots(2, args.count, figsize=(2.6 * args.count, 5.2), sharey=True, squeeze=False)
    for r, (label, joints) in enumerate(rows.items()):
        distance, which = metrics.nearest_windows(joints, bank)
        for c in range(args.count):
            ax = axes[r, c]
            if c >= len(joints):
                ax.axis("off")
                continue
            for joint, colour in ((other, "0.6"), (moving, "C0")):
                ax.plot(joints[c, :, joint, 1] - joints[c, :, 0, 1], color=colour, lw=1.6)
                ax.plot(bank[which[c], :, joint, 1] - bank[which[c], :, 0, 1], color=colour, lw=1.0, ls="--")
            ax.set_title(f"{label}: {distance[c] * 100:.1f} cm", fontsize=9)
            ax.set_xlabel(f"frame ({windows.fps:g} fps)", fontsize=8)
        axes[r, 0].set_ylabel(f"wrist over pelvis (m)\n{side} solid, other grey", fontsize=8)
        print(json.dumps({"row": label, "nearest_cm": [round(float(d) * 100, 2) for d in distance]}))
    fig.suptitle(f"{args.action}: solid, the motion; dashed, its nearest training window", fontsize=10)
    fig.tight_layout()
    with atomic_write(args.out) as f:
        fig.savefig(f, format="png", dpi=72)
    plt.close(fig)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
