"""Render the README's motion figure: held-out real clips of both Bandai-Namco datasets beside
motions the bundled model generates for the same actions, each in its real clip's style (or one
drawn, where the clip has none the model knows; named in the titles); stick figures, every 4th frame, seen from the side so that steps show.

    python tools/render_motion_figures.py [--model DIR] [--out docs/real_vs_generated.png]
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv: list[str]) -> int:
    from posegen.exporters.preview import render_strip
    from posegen.train import data as data_mod

    from posegen_core._io import atomic_write
    from posegen_core.motion.motion import Motion
    from posegen_core.sampler.generator import Generator

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default=None, help="model folder (default: the bundled model)")
    p.add_argument("--actions", default="walk,run,walk-turn-left,wave-right-hand,bow")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "real_vs_generated.png"))
    args = p.parse_args(argv)
    gen = Generator.load(args.model)
    windows = data_mod.load_or_build("bandai", log=None, min_clips=5)
    test = windows.subset("test")
    rng = np.random.default_rng(args.seed)
    motions, titles = [], []
    for action in args.actions.split(","):
        idx = rng.choice(test[windows.action[test] == windows.actions.index(action)])
        real_style = windows.styles[windows.style[idx]] if windows.style[idx] >= 0 else None
        motions.append(Motion.from_joints(windows.joints[idx], windows.fps, action=action))
        titles.append(f"{action}: real (held-out test clip{', ' + real_style if real_style else ''})")
        # In the real clip's style where the model has it (a proud bow is shallow in the data too)
        style = real_style if real_style in gen.styles else None
        generated = gen.generate(action, n=1, frames=windows.joints.shape[1], seed=args.seed, style=style)[0]
        motions.append(generated)
        style = f", {generated.style}" if generated.style else ""
        titles.append(f"{action}: generated ({gen.card.get('name', gen.variant)}, seed {args.seed}{style})")
    image = render_strip(motions, every=4, view_deg=75.0, titles=titles)
    with atomic_write(args.out) as f:
        image.save(f, format="png")
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
