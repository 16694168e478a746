"""The numpy sampler (what Blender and the CLI run) against the torch model on the same batch,
and against itself on OpenBLAS's generic kernel (what OpenBLAS picks on CPUs it does not know)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from benchmarks.timing import best_of

N, FRAMES = 1000, 60


def batch(gen):
    """The benchmark's batch: cond (N, T, C), eps (N, T, Z), eps_init (N, Z); actions in turn."""
    labels = np.zeros((N, len(gen.actions) + len(gen.styles)), np.float32)
    labels[np.arange(N), np.arange(N) % len(gen.actions)] = 1
    eps_init, eps = gen.noise(N, FRAMES, seed=0)
    return gen.condition(labels, FRAMES), eps, eps_init


def time_numpy_sampler() -> float:
    from posegen_core.sampler.generator import Generator

    gen = Generator.load()
    cond, eps, eps_init = batch(gen)
    return best_of(lambda: gen.sample_features(cond, eps, eps_init))


def time_in_subprocess(coretype: str) -> float:
    """time_numpy_sampler() in a fresh process whose OpenBLAS uses the named kernel."""
    code = "import json, benchmarks.bench_sampler as b; print(json.dumps(b.time_numpy_sampler()))"
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, OPENBLAS_CORETYPE=coretype),
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def conversion_stages(gen, feats: np.ndarray) -> dict[str, float]:
    """Seconds of each stage of features_to_motions on the whole batch in this thread: the
    features' split into root and Lie parameters, the kinematics (lie_to_rig in float32, as
    the generator runs it, in the chunks many_from_lie gives each thread; beside it in float64)
    and the Motion objects."""
    from posegen_core.geometry.features import features_to_lie
    from posegen_core.geometry.lie import lie_to_rig
    from posegen_core.motion.motion import MAX_CHUNK, Motion

    root, lie = features_to_lie(feats)
    joints, quats = lie_to_rig(root, lie, gen.rest_offsets, np.float32)
    chunks = [slice(i, i + MAX_CHUNK) for i in range(0, len(feats), MAX_CHUNK)]
    return {"features to root and Lie parameters": best_of(lambda: features_to_lie(feats)),
            "Lie parameters to the rig (lie_to_rig, float32)": best_of(
                lambda: [lie_to_rig(root[c], lie[c], gen.rest_offsets, np.float32) for c in chunks]),
            "the same in float64": best_of(lambda: [lie_to_rig(root[c], lie[c], gen.rest_offsets) for c in chunks]),
            "Motion objects (shared arrays)": best_of(
                lambda: Motion._sharing(gen.fps, joints, quats, gen.rest_offsets, [{}] * N))}


def run() -> list[dict]:
    import torch
    from posegen.train.evaluate import torch_generator

    from posegen_core.sampler.generator import Generator

    gen = Generator.load()
    torch.set_num_threads(2)
    model = torch_generator(gen)
    cond, eps, eps_init = batch(gen)

    ours = best_of(lambda: gen.sample_features(cond, eps, eps_init))
    unsplit = best_of(lambda: gen._sample_part(cond, eps, eps_init))
    theirs = best_of(lambda: model.sample(torch.from_numpy(cond), torch.from_numpy(eps), torch.from_numpy(eps_init)))
    generic = time_in_subprocess("Prescott")
    motions = best_of(lambda: gen.features_to_motions(gen.sample_features(cond, eps, eps_init), [{}] * N))
    feats = gen.sample_features(cond, eps, eps_init)
    stages = conversion_stages(gen, feats)
    one = best_of(lambda: gen.generate(gen.actions[0], n=1, frames=60), repeats=5)
    kernel = os.environ.get("OPENBLAS_CORETYPE", "OpenBLAS's own choice")
    return [
        {"benchmark": f"numpy sampler, {N} x {FRAMES} frames (features; OpenBLAS kernel {kernel})", "value": ours,
         "unit": "s", "baseline": "torch sampler, same batch", "baseline_value": theirs, "ratio": theirs / ours,
         "goal": "<= 1.5 s"},
        {"benchmark": "the same, OpenBLAS kernel chosen from the CPU flags", "value": ours, "unit": "s",
         "baseline": "OpenBLAS generic kernel (Prescott, forced)", "baseline_value": generic, "ratio": generic / ours,
         "goal": "-"},
        {"benchmark": "the same, split over the cores (threads, BLAS on one thread)", "value": ours, "unit": "s",
         "baseline": "the whole batch in one thread (BLAS on its own threads)", "baseline_value": unsplit,
         "ratio": unsplit / ours, "goal": "-"},
        {"benchmark": f"numpy sampler, {N} x {FRAMES} frames to Motions (features, then the Motions)", "value": motions,
         "unit": "s", "baseline": "the features alone (first row)", "baseline_value": ours, "ratio": motions / ours,
         "goal": "<= 1.5x"},
        *({"benchmark": f"  stage: {name} ({N} motions, one thread)", "value": seconds, "unit": "s",
           "baseline": "the features (first row)", "baseline_value": ours, "ratio": seconds / ours, "goal": "-"}
          for name, seconds in stages.items()),
        {"benchmark": "generate() one 60-frame Motion", "value": one * 1000, "unit": "ms",
         "baseline": "-", "baseline_value": None, "ratio": None, "goal": "<= 20 ms"},
    ]
