"""The numpy sampler (what Blender and the CLI run) against the torch model on the same batch."""
from __future__ import annotations

import numpy as np

from benchmarks.timing import best_of


def run() -> list[dict]:
    import torch

    from posegen_core.generator import Generator
    from train.evaluate import torch_generator

    gen = Generator.load()
    torch.set_num_threads(2)
    model = torch_generator(gen)
    n, frames = 1000, 60
    labels = np.zeros((n, len(gen.actions) + len(gen.styles)), np.float32)
    labels[np.arange(n), np.arange(n) % len(gen.actions)] = 1
    cond = gen.condition(labels, frames)
    eps_init, eps = gen.noise(n, frames, seed=0)

    ours = best_of(lambda: gen.sample_features(cond, eps, eps_init))
    theirs = best_of(lambda: model.sample(torch.from_numpy(cond), torch.from_numpy(eps), torch.from_numpy(eps_init)))
    motions = best_of(lambda: gen.features_to_motions(gen.sample_features(cond, eps, eps_init), [{}] * n), repeats=1)
    one = best_of(lambda: gen.generate(gen.actions[0], n=1, frames=60), repeats=5)
    return [
        {"benchmark": f"numpy sampler, {n} x {frames} frames (features)", "value": ours, "unit": "s",
         "baseline": "torch sampler, same batch", "baseline_value": theirs, "ratio": theirs / ours, "goal": "<= 1.5 s"},
        {"benchmark": f"numpy sampler, {n} x {frames} frames to Motions", "value": motions, "unit": "s",
         "baseline": "-", "baseline_value": None, "ratio": None, "goal": "-"},
        {"benchmark": "generate() one 60-frame Motion", "value": one * 1000, "unit": "ms",
         "baseline": "-", "baseline_value": None, "ratio": None, "goal": "<= 20 ms"},
    ]
