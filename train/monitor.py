"""The free-running monitor: what the training loss cannot see.

Every few hundred iterations the model samples on its own (no ground truth fed in), for the
actions that show whether it moves like the data: locomotion (leg swing, steps, ankle speed,
turning), waves (wrist swings and speed), how much samples of one action differ, and two
probes of the network itself: how much the per-frame noise changes a walk (0: the latent is
unused) and how many candidate units of the first decoder GRU are saturated. The measures
are taken on the rig joints users receive (Motion.joints), beside the same measures of the
training windows. Given the evaluation classifier, it also takes Table 1's FID on a few
samples of every action, beside the held-out windows' FID at the same count. A score (mean
absolute log-ratio to the data, half of it the FID's where taken) picks the checkpoint that
is exported. The monitor draws from its own seeded generators, so exact resume holds.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from posegen_core import metrics
from posegen_core.features import features_to_lie
from posegen_core.motion import Motion

from .classifier import MotionClassifier, predict
from .model import MotionVAE, make_condition, sample_joints

# Actions and the measures that tell whether each moves like its data (dataset-2 names).
LOCOMOTION = ("walk", "run", "walk-turn-left", "walk-turn-right")
WAVES = ("wave-right-hand", "wave-both-hands")
LOCOMOTION_MEASURES = ("leg_swing", "steps", "ankle_speed")
WAVE_MEASURES = ("right_wrist_waves", "right_wrist_speed")
SHARED_MEASURES = ("pose_diversity", "jitter")
SAMPLES = 16
LONG_FRAMES = 200
SATURATED = math.atanh(0.99)  # |pre-activation| beyond which tanh is within 1% of +-1
FID_SAMPLES_PER_ACTION = 300  # as many as `posegen eval` takes (3000 over 10 actions): fewer are too noisy


def monitored_actions(actions: list[str]) -> list[str]:
    return [a for a in LOCOMOTION + WAVES if a in actions]


def window_measures(windows, idx: np.ndarray, actions, per_action: int = 300, seed: int = 0) -> dict[str, dict[str, float]]:
    """{action: measures} of up to `per_action` random windows of each action among `idx`
    (actions without windows there are left out)."""
    rng = np.random.default_rng(seed)
    out = {}
    for action in actions:
        mine = idx[windows.action[idx] == windows.actions.index(action)]
        if len(mine):
            out[action] = metrics.action_measures(windows.joints[rng.choice(mine, min(per_action, len(mine)), replace=False)],
                                                  windows.fps)
    return out


def data_reference(windows, train_idx: np.ndarray, per_action: int = 300, seed: int = 0) -> dict[str, dict[str, float]]:
    """The measures of up to `per_action` training windows of each monitored action."""
    return window_measures(windows, train_idx, monitored_actions(windows.actions), per_action, seed)


@dataclasses.dataclass
class FidProbe:
    """What the monitor needs for the classifier's FID: the classifier, the Gaussian of its
    features on the training windows (as `posegen eval`), the FID of as many held-out windows
    (the data's own FID at this sample count), the rig's bone lengths and the samples per action."""
    classifier: MotionClassifier
    reference: tuple[np.ndarray, np.ndarray]
    data_fid: float
    bone_lengths: np.ndarray
    per_action: int


def fid_probe(windows, train_idx: np.ndarray, test_idx: np.ndarray, classifier: MotionClassifier,
              seed: int = 0, per_action: int = FID_SAMPLES_PER_ACTION) -> FidProbe:
    reference = metrics.gaussian(predict(classifier, windows.joints[train_idx])[0])
    # As `posegen eval`'s ground-truth row: held-out windows drawn as they come (the actions in
    # the data's own proportions, which the training windows' reference has too).
    held_out = np.random.default_rng(seed).choice(test_idx, per_action * len(windows.actions))
    return FidProbe(classifier, reference, _fid(classifier, windows.joints[held_out], reference),
                    np.linalg.norm(windows.rest_offsets, axis=-1), per_action)


def _fid(classifier: MotionClassifier, joints: np.ndarray, reference) -> float:
    mu, cov = metrics.gaussian(predict(classifier, joints)[0])
    return metrics.frechet_distance(reference[0], reference[1], mu, cov)


def _probe_fid(model: MotionVAE, probe: FidProbe, actions: int, frames: int, g: torch.Generator) -> float:
    """Table 1's FID of probe.per_action free-running samples of every action."""
    labels = np.repeat(np.arange(actions), probe.per_action)
    return _fid(probe.classifier, sample_joints(model, labels, frames, probe.bone_lengths, g), probe.reference)


def _to_joints(features: torch.Tensor, rest_offsets: np.ndarray, fps: float) -> np.ndarray:
    """(B, T, 72) features -> (B, T, 24, 3) rig joints, as the numpy Generator builds them."""
    root, lie = features_to_lie(features.numpy())
    motions = Motion.many_from_lie(root, lie, rest_offsets, fps, [{}] * len(root))
    return np.stack([m.joints for m in motions])


class _SaturationProbe:
    """Counts the saturated candidate (n) units of a GRUCell over the steps it runs."""

    def __init__(self, cell: torch.nn.GRUCell):
        self.cell, self.saturated, self.total = cell, 0, 0
        self.handle = cell.register_forward_hook(self)

    def __call__(self, cell, inputs, output):
        x, h = inputs
        hid = cell.hidden_size
        gi = x @ cell.weight_ih.t() + cell.bias_ih
        gh = h @ cell.weight_hh.t() + cell.bias_hh
        r = torch.sigmoid(gi[:, :hid] + gh[:, :hid])
        n_pre = gi[:, 2 * hid:] + r * gh[:, 2 * hid:]
        self.saturated += int((n_pre.abs() > SATURATED).sum())
        self.total += n_pre.numel()

    def close(self) -> float:
        self.handle.remove()
        return self.saturated / max(self.total, 1)


@torch.no_grad()
def measure(model: MotionVAE, actions: list[str], rest_offsets: np.ndarray, fps: float, frames: int,
            seed: int = 0, fid: FidProbe | None = None) -> dict:
    """Free-running measures of the model: {"actions": {action: measures}, "noise_effect_m",
    "saturation", "long_walk_leg_swing"}, and "fid" given its FidProbe. The same seed gives the
    same noise at every call."""
    was_training = model.training
    model.eval()
    cfg = model.cfg
    g = torch.Generator().manual_seed(seed)
    monitored = monitored_actions(actions)
    labels = torch.tensor([actions.index(a) for a in monitored for _ in range(SAMPLES)])
    cond = make_condition(labels, torch.full_like(labels, -1), frames, cfg)
    eps = torch.randn(len(labels), frames, cfg.dim_z, generator=g)
    eps_init = torch.randn(len(labels), cfg.dim_z, generator=g)
    first_cell = model.dec_grus[0]
    assert isinstance(first_cell, torch.nn.GRUCell)
    probe = _SaturationProbe(first_cell)
    try:
        joints = _to_joints(model.sample(cond, eps, eps_init), rest_offsets, fps)
    finally:
        saturation = probe.close()
    out: dict = {"actions": {}, "saturation": saturation}
    for i, action in enumerate(monitored):
        out["actions"][action] = metrics.action_measures(joints[i * SAMPLES:(i + 1) * SAMPLES], fps)
    if "walk" in monitored:
        i = monitored.index("walk")
        rows = slice(i * SAMPLES, (i + 1) * SAMPLES)
        still = _to_joints(model.sample(cond[rows], torch.zeros_like(eps[rows]), eps_init[rows]), rest_offsets, fps)
        out["noise_effect_m"] = float(np.linalg.norm(still - joints[rows], axis=-1).mean())
        long_cond = make_condition(labels[rows][:8], torch.full((8,), -1), LONG_FRAMES, cfg)
        long_eps = torch.randn(8, LONG_FRAMES, cfg.dim_z, generator=g)
        long_joints = _to_joints(model.sample(long_cond, long_eps, eps_init[rows][:8]), rest_offsets, fps)
        out["long_walk_leg_swing"] = metrics.leg_swing(long_joints[:, -frames:])
    if fid is not None:
        out["fid"] = _probe_fid(model, fid, len(actions), frames, g)
    model.train(was_training)
    return out


def score(row: dict, reference: dict, data_fid: float | None = None) -> float:
    """Mean absolute log-ratio of the generated measures to the data's (0: like the data);
    turning counts as the relative error of the signed heading change. Where the FID is taken,
    the score is half that mean and half the FID's log-ratio to the held-out windows' (data_fid)."""
    errors = []
    for action, ref in reference.items():
        got = row["actions"][action]
        names = SHARED_MEASURES + (LOCOMOTION_MEASURES if action in LOCOMOTION else WAVE_MEASURES)
        for name in names:
            errors.append(abs(math.log((got[name] + 1e-3) / (ref[name] + 1e-3))))
        if action in ("walk-turn-left", "walk-turn-right"):
            errors.append(min(abs(got["turn_deg"] - ref["turn_deg"]) / max(abs(ref["turn_deg"]), 1.0), 3.0))
    motion = float(np.mean(errors))
    if data_fid is not None and "fid" in row:  # Table 1's headline measure weighs as much as all the others
        return 0.5 * motion + 0.5 * abs(math.log(row["fid"] / data_fid))
    return motion


def plot(rows: list[dict], reference: dict, path: str) -> None:
    """Each measure's ratio to the data over the iterations, one line per action, plus the
    score, the noise effect and the decoder saturation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from posegen_core._io import atomic_write

    if not rows:
        return
    its = [r["iteration"] for r in rows]
    names = LOCOMOTION_MEASURES + WAVE_MEASURES + SHARED_MEASURES + ("turn_deg",)
    fig, axes = plt.subplots(3, 4, figsize=(16, 9))
    for ax, name in zip(axes.flat, names):
        for action, ref in reference.items():
            if name in LOCOMOTION_MEASURES and action not in LOCOMOTION or name in WAVE_MEASURES and action not in WAVES:
                continue
            if name == "turn_deg" and "turn" not in action:
                continue
            ratio = [r["actions"][action][name] / ref[name] if ref[name] else float("nan") for r in rows]
            ax.plot(its, ratio, label=action)
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_title(f"{name} (generated / data)")
        ax.set_xlabel("iteration")
    axes.flat[0].legend(fontsize=7)
    extras = (("score", "score (0: like the data)"), ("noise_effect_m", "noise effect on walks (m)"),
              ("saturation", "decoder GRU-1 saturated share"), ("fid", "classifier FID (few samples)"))
    for ax, (key, title) in zip(axes.flat[len(names):], extras):
        ax.plot(its, [r.get(key, float("nan")) for r in rows])
        ax.set_title(title)
        ax.set_xlabel("iteration")
    for ax in axes.flat[len(names) + len(extras):]:
        ax.axis("off")
    fig.tight_layout()
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=72)
    plt.close(fig)
