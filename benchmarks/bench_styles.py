"""Do the bundled model's styles change its motion? For every style, a small classifier
learns to tell that style's samples from the normal style's (same action, 48 each) and is
scored on samples it did not see (0.5: no difference; 1: always told apart); beside it, the
same test on the data's own windows of that style against normal. Features per sequence: the
pelvis-relative joints' mean and spread over frames, the pelvis's height and its speed.

    python -m benchmarks.run styles
"""
from __future__ import annotations

import numpy as np

SAMPLES = 48
ACTIONS = ("walk", "bow", "bye", "run", "wave-right-hand")  # the first the style has data for is measured


def sequence_features(joints: np.ndarray, fps: float) -> np.ndarray:
    """(N, T, 24, 3) -> (N, F): what a style changes: posture, amplitude, height, speed."""
    rel = joints - joints[:, :, :1]
    speed = np.linalg.norm(np.diff(joints[:, :, 0, [0, 2]], axis=1), axis=-1).mean(axis=1, keepdims=True) * fps
    return np.concatenate([rel.mean(axis=1).reshape(len(joints), -1), rel.std(axis=1).reshape(len(joints), -1),
                           joints[:, :, 0, 1].mean(axis=1, keepdims=True), speed], axis=1)


def held_out_accuracy(a: np.ndarray, b: np.ndarray, folds: int = 4, seed: int = 0) -> float:
    """Accuracy of a ridge-regularised logistic regression telling the rows of a from b, over
    `folds`-fold cross-validation (numpy; features standardised on each training part)."""
    x = np.concatenate([a, b])
    y = np.concatenate([np.ones(len(a)), np.zeros(len(b))])
    order = np.random.default_rng(seed).permutation(len(x))
    correct = 0
    for k in range(folds):
        test = order[k::folds]
        train = np.setdiff1d(order, test)
        mean, std = x[train].mean(axis=0), x[train].std(axis=0) + 1e-6
        xt, xs = (x[train] - mean) / std, (x[test] - mean) / std
        w, bias = np.zeros(x.shape[1]), 0.0
        for _ in range(300):  # gradient descent on the mean logistic loss + 1e-2 |w|^2
            p = 1.0 / (1.0 + np.exp(-(xt @ w + bias)))
            w -= 0.1 * (xt.T @ (p - y[train]) / len(train) + 1e-2 * w)
            bias -= 0.1 * float(np.mean(p - y[train]))
        correct += int(np.sum(((xs @ w + bias) > 0) == (y[test] > 0.5)))
    return correct / len(x)


def _sampled(gen, action: str, style: str, seed: int) -> np.ndarray:
    return np.stack([m.joints for m in gen.generate(action, n=SAMPLES, frames=60, seed=seed, style=style)])


def _windows(windows, mask: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(0)
    return windows.joints[rng.choice(np.flatnonzero(mask), min(SAMPLES, int(mask.sum())), replace=False)]


def run() -> list[dict]:
    from posegen.train import data as data_mod

    from posegen import pipeline

    gen = pipeline.generator()
    settings = gen.card["training"]["settings"]
    windows = data_mod.load_or_build(settings["data"], log=None, min_clips=settings.get("min_clips", 1))
    normal = windows.styles.index("normal")
    # The control: normal against normal (other noise) must not be told apart.
    control = held_out_accuracy(sequence_features(_sampled(gen, "walk", "normal", 1), gen.fps),
                                sequence_features(_sampled(gen, "walk", "normal", 2), gen.fps))
    rows = [{"benchmark": "control: normal told from normal (walk, other samples)", "value": control, "unit": "",
             "baseline": "-", "baseline_value": None, "ratio": None, "goal": "about 0.5"}]
    for style in [s for s in gen.styles if s != "normal"]:
        s = windows.styles.index(style)
        action = next((a for a in ACTIONS if a in windows.actions and
                       ((windows.style == s) & (windows.action == windows.actions.index(a))).sum() >= 8), None)
        if action is None:
            continue
        a = windows.actions.index(action)
        fake = held_out_accuracy(sequence_features(_sampled(gen, action, style, 1), gen.fps),
                                 sequence_features(_sampled(gen, action, "normal", 2), gen.fps))
        real = held_out_accuracy(sequence_features(_windows(windows, (windows.style == s) & (windows.action == a)), windows.fps),
                                 sequence_features(_windows(windows, (windows.style == normal) & (windows.action == a)), windows.fps))
        rows.append({"benchmark": f"style {style} told from normal ({action}), held-out accuracy", "value": fake,
                     "unit": "", "baseline": "the data's windows, the same test", "baseline_value": real,
                     "ratio": fake / real if real else None, "goal": "> 0.75 (0.5: no difference)"})
    return rows
