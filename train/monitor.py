"""The free-running monitor: what the training loss cannot see.

Every few hundred iterations the model samples on its own (no ground truth fed in), for the
actions that show whether it moves like the data: locomotion (leg swing, steps, ankle speed,
turning), waves (wrist swings and speed), how much samples of one action differ, and two
probes of the network itself: how much the per-frame noise changes a walk (0: the latent is
unused) and how many candidate units of the first decoder GRU are saturated. The measures
are taken on the rig joints users receive (Motion.joints), beside the same measures of the
training windows. Given the evaluation classifier, it also takes Table 1's FID, foot skating
and jitter on samples of every action, beside the held-out windows' at the same count. A
score (mean absolute log-ratio to the data, half of it Table 1's where taken) picks the
checkpoint that is exported. The monitor draws from its own seeded generators, so exact
resume holds.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from posegen_core.geometry.features import features_to_lie
from posegen_core.motion.motion import Motion

from . import metrics
from .classifier import MotionClassifier, predict, table1_measures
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
TABLE1_MEASURES = ("fid", "foot_skating", "jitter")  # Table 1's measures that have a data value to match


MAX_OTHER_ACTIONS = 6  # a dataset with none of the named actions (your own mocap): its first few


def monitored_actions(actions: list[str]) -> list[str]:
    """The actions the monitor samples: the locomotion and waves the data has, or, in data that
    has none of them, its first MAX_OTHER_ACTIONS actions (scored on the shared measures and
    the wrists')."""
    named = [a for a in LOCOMOTION + WAVES if a in actions]
    return named or list(actions[:MAX_OTHER_ACTIONS])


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
class Table1Probe:
    """What the monitor needs for Table 1's measures: the classifier, the Gaussian of its
    features on the training windows (as `posegen eval`), the measures of as many held-out
    windows (`data`: the data's own FID at this sample count, its foot skating and jitter), the
    rig's bone lengths and the samples per action."""
    classifier: MotionClassifier
    reference: tuple[np.ndarray, np.ndarray]
    data: dict[str, float]
    bone_lengths: np.ndarray
    per_action: int


def table1_probe(windows, train_idx: np.ndarray, test_idx: np.ndarray, classifier: MotionClassifier,
                 seed: int = 0, per_action: int = FID_SAMPLES_PER_ACTION) -> Table1Probe:
    reference = metrics.gaussian(predict(classifier, windows.joints[train_idx])[0])
    # As `posegen eval`'s ground-truth row: held-out windows drawn as they come (the actions in
    # the data's own proportions, which the training windows' reference has too).
    held_out = np.random.default_rng(seed).choice(test_idx, per_action * len(windows.actions))
    measured = _table1(classifier, windows.joints[held_out], windows.action[held_out], reference, windows.fps)
    return Table1Probe(classifier, reference, measured, np.linalg.norm(windows.rest_offsets, axis=-1), per_action)


def _table1(classifier: MotionClassifier, joints: np.ndarray, labels: np.ndarray, reference, fps: float) -> dict[str, float]:
    """TABLE1_MEASURES of (N, T, 24, 3) joints with their (N,) labels."""
    measured = table1_measures(classifier, joints, labels, reference, fps, np.random.default_rng(0))
    return {name: measured[name] for name in TABLE1_MEASURES}


def _probe_table1(model: MotionVAE, probe: Table1Probe, actions: int, frames: int, fps: float,
                  g: torch.Generator) -> dict[str, float]:
    """TABLE1_MEASURES of probe.per_action free-running samples of every action."""
    labels = np.repeat(np.arange(actions), probe.per_action)
    return _table1(probe.classifier, sample_joints(model, labels, frames, probe.bone_lengths, g), labels, probe.reference, fps)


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
            seed: int = 0, table1: Table1Probe | None = None) -> dict:
    """Free-running measures of the model: {"actions": {action: measures}, "noise_effect_m",
    "saturation", "long_walk_leg_swing"}, and "table1" (TABLE1_MEASURES) given its probe. The
    same seed gives the same noise at every call."""
    was_training = model.training
    model.eval()
    cfg = model.cfg
    g = torch.Generator().manual_seed(seed)
    monitored = monitored_actions(actions)
    labels = torch.tensor([actions.index(a) for a in monitored for _ in range(SAMPLES)], dtype=torch.long)
    cond = make_condition(labels, model.any_styles(labels, g), frames, cfg)
    eps = torch.randn(len(labels), frames, cfg.dim_z, generator=g)
    eps_init = torch.randn(len(labels), cfg.sequence_noise_dim, generator=g)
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
        long_cond = make_condition(labels[rows][:8], model.any_styles(labels[rows][:8], g), LONG_FRAMES, cfg)
        long_eps = torch.randn(8, LONG_FRAMES, cfg.dim_z, generator=g)
        long_joints = _to_joints(model.sample(long_cond, long_eps, eps_init[rows][:8]), rest_offsets, fps)
        out["long_walk_leg_swing"] = metrics.leg_swing(long_joints[:, -frames:])
    if table1 is not None:
        out["table1"] = _probe_table1(model, table1, len(actions), frames, fps, g)
    model.train(was_training)
    return out


def score(row: dict, reference: dict, table1_data: dict[str, float] | None = None) -> float:
    """Mean absolute log-ratio of the generated measures to the data's (0: like the data);
    turning counts as the relative error of the signed heading change. Where Table 1's measures
    are taken, the score is half that mean and half the sum of their absolute log-ratios to the
    held-out windows' (table1_data)."""
    errors = []
    for action, ref in reference.items():
        got = row["actions"][action]
        names = SHARED_MEASURES + (LOCOMOTION_MEASURES if action in LOCOMOTION else WAVE_MEASURES)
        for name in names:
            errors.append(abs(math.log((got[name] + 1e-3) / (ref[name] + 1e-3))))
        if action in ("walk-turn-left", "walk-turn-right"):
            errors.append(min(abs(got["turn_deg"] - ref["turn_deg"]) / max(abs(ref["turn_deg"]), 1.0), 3.0))
    motion = float(np.mean(errors))
    if table1_data is not None and "table1" in row:  # Table 1 weighs as much as all the per-action measures
        return 0.5 * motion + 0.5 * sum(abs(math.log(row["table1"][k] / table1_data[k])) for k in TABLE1_MEASURES)
    return motion


def plot(rows: list[dict], reference: dict, path: str, table1_data: dict[str, float] | None = None) -> None:
    """Each measure's ratio to the data over the iterations, one line per action, plus the
    score, the noise effect, the decoder saturation and Table 1's measures (FID as it is,
    the others as ratios to table1_data)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from posegen_core._io import atomic_write

    if not rows:
        return
    its = [r["iteration"] for r in rows]
    names = LOCOMOTION_MEASURES + WAVE_MEASURES + SHARED_MEASURES + ("turn_deg",)
    fig, axes = plt.subplots(4, 4, figsize=(16, 12))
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
    table1 = table1_data or {}
    extras = [("score (0: like the data)", [r["score"] for r in rows]),
              ("noise effect on walks (m)", [r.get("noise_effect_m", float("nan")) for r in rows]),
              ("decoder GRU-1 saturated share", [r["saturation"] for r in rows])]
    if "fid" in table1:
        extras.append((f"Table 1 FID (held-out data {table1['fid']:.3f})",
                       [r.get("table1", {}).get("fid", float("nan")) for r in rows]))
    for key in TABLE1_MEASURES[1:]:
        if key in table1:
            extras.append((f"Table 1 {key} (generated / data)",
                           [r.get("table1", {}).get(key, float("nan")) / table1[key] for r in rows]))
    for ax, (title, values) in zip(axes.flat[len(names):], extras):
        ax.plot(its, values)
        ax.set_title(title)
        ax.set_xlabel("iteration")
    for ax in axes.flat[len(names) + len(extras):]:
        ax.axis("off")
    fig.tight_layout()
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=72)
    plt.close(fig)
