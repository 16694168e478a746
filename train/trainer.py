"""Training loop with periodic checkpoints and exact resume.

Every random draw of iteration i (batch, noise, teacher-forcing coins, style dropout) comes
from generators seeded by (seed, i), so a run killed at any point and resumed from its last
checkpoint reaches the same weights as an unbroken run.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import os
import signal
import sys
import time
import typing

import numpy as np
import torch

from posegen_core._io import atomic_write
from posegen_core.errors import PoseGenError
from posegen_core.geometry.skeleton import JOINT_NAMES

from . import data as data_mod
from . import metrics, monitor
from .model import ModelConfig, MotionVAE, features_to_joints, fit_take_prior, flushing_denormals, make_condition, widen_hidden, widen_state

# Set to an iteration, the trainer SIGKILLs itself right after that checkpoint (tests of resume).
KILL_AFTER_CHECKPOINT = "POSEGEN_KILL_AFTER_CHECKPOINT"


class TrainingError(PoseGenError):
    """A run that cannot start or resume as asked (other settings, another model's checkpoint)."""


@dataclasses.dataclass
class TrainConfig:
    data: str = "bandai2"
    variant: str = "full"
    gcn_global: bool = False       # gcn/full: the decoder head's global path to the root and the chains' first
                                   # bones (the body's heading; ModelConfig.gcn_global)
    hidden: int = 128              # the GRUs' units (ModelConfig.hidden); more than --init-from's widens it (widen_hidden)
    take_latent: int = 0           # > 0: the decoder also reads a take latent of this size (ModelConfig.dim_take)
    pose_skip: bool = False        # the decoder's output moves a learnt share of the way to the previous frame (ModelConfig.pose_skip)
    pose_skip_lr_scale: float = 100.0  # the skip share's learning rate as a multiple of the rest's (parameter_groups);
                                   # from scratch at lr 1e-3, 100x sent the share past 1 in 12 steps
    lambda_take: float = 1e-3      # weight of the take latent's KL
    iterations: int = 3000
    batch_size: int = 128
    lr: float = 1e-3               # Action2Motion: 2e-4 over 50k iterations; we train ~15x shorter
    lr_final: float = 0.0          # > 0: cosine decay from lr to lr_final over the run (0: constant lr)
    grad_clip: float = 10.0        # max gradient norm, a guard for the higher learning rate
    weight_decay: float = 1e-5
    tf_ratio: float = 0.6          # probability of feeding the model's own previous output
    tf_mode: str = "sequence"      # "sequence": one coin per sequence, all its frames on own outputs or none
                                   # (Action2Motion's trainer); "frame": a coin per frame
    detach_feedback: bool = False  # cut the gradient through fed-back outputs (Action2Motion keeps it)
    lambda_vel: float = 1.0        # weight of the joint-velocity MSE (against jitter in free running)
    lambda_contact: float = 0.0    # weight of the planted feet's steps (against feet that slide or shuffle
                                   # where the data's stand still)
    lambda_free: float = 0.0       # weight of the free-running rollout's motion levels against the data's
                                   # (free_running_gap: restless legs, sliding feet, jitter under the prior's noise)
    free_split: bool = False       # lambda_free's gap averaged over the data's moving and its still joints
                                   # apart (then summed), so a waving wrist counts as much as the still legs
    lambda_rollout: float = 0.0    # weight of the rollouts' joints against their windows' frame by frame; the
                                   # rollouts then start from their window's first frame (see loss_terms)
    lambda_heading: float = 0.0    # weight of the body's turn (hips' and shoulders' line, heading_turn) against
                                   # the data's: frame by frame in the batch, the whole window's in the rollouts
    lambda_ground: float = 0.0     # weight of the rollouts' lower foot's height over their floor against the
                                   # data's (ground_gap: walks whose feet both leave the ground at each bob)
    lambda_slide: float = 0.0      # weight of the rollouts' feet's sliding while on the floor against the
                                   # data's (slide_gap)
    lambda_clearance: float = 0.0  # weight of the rollouts' moving toes' height over the floor against the
                                   # data's (clearance_gap: a swinging toe that drags along the floor)
    lambda_drag: float = 0.0       # weight of the rollouts' toes' speed while they touch the floor against the
                                   # data's (drag_gap: a toe that skims the floor as it leaves or lands)
    lambda_lean: float = 0.0       # weight of the rollouts' trunk lean (deepest and mean) against the data's
                                   # (lean_gap: a bow that hardly bends)
    lambda_stance: float = 0.0     # weight of the rollouts' ankles' spread against the data's (stance_gap:
                                   # legs that drift apart and together where the data's stand)
    lambda_adv: float = 0.0        # weight of a critic's verdict on the rollouts (MotionCritic, least squares;
                                   # the critic is trained beside the model to tell them from data windows)
    lambda_kld: float = 1e-3
    lambda_f: float = 1.0          # weight of the IPG's KL L_f (the paper gives none; 1e-3 lets first poses drift)
    style_dropout: float = 0.1     # train "any style" (zero style vector) this often
    use_styles: bool = True
    seed: int = 0
    checkpoint_every: int = 250
    monitor_every: int = 250       # free-running monitor (train/monitor.py) every this many iterations; 0: off
    threads: int = 1
    init_from: str = ""            # checkpoint.pt of an earlier run: start from its weights and Adam moments
                                   # (or its best.pt: the monitor's chosen weights, fresh moments)
    monitor_classifier: str = ""   # an exported classifier folder: the monitor also takes Table 1's FID, foot skating
                                   # and jitter and counts them in the score
    ema_decay: float = 0.0         # > 0: keep an exponential moving average of the weights with this decay;
                                   # the monitor measures, and export takes, the averaged weights (0: off)
    min_clips: int = 1             # train only the actions with at least this many training clips
    balance: float = 0.0           # draw windows with probability ~ (windows of their action)^-balance:
                                   # 0 as they come, 1 every action equally often


def learning_rate(cfg: TrainConfig, iteration: int) -> float:
    """The lr of one iteration: constant, or cosine from cfg.lr down to cfg.lr_final."""
    if cfg.lr_final <= 0:
        return cfg.lr
    progress = iteration / max(cfg.iterations - 1, 1)
    return cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (1 + math.cos(math.pi * progress))


# Checkpoints written before 2026-12-15 hold the lr as a numpy float: the only non-torch,
# non-builtin objects the weights-only unpickler must be allowed to rebuild.
_NUMPY_SCALARS = [np.core.multiarray.scalar, np.dtype, np.dtypes.Float64DType]  # type: ignore[attr-defined]


def load_checkpoint(path: str, what: str = "checkpoint") -> dict:
    """A training checkpoint (checkpoint.pt, best.pt) read with torch's weights-only unpickler,
    so that nothing in the file can run code; anything else is refused by name."""
    if not os.path.isfile(path):
        raise TrainingError(f"{path}: no such {what}")
    try:
        with torch.serialization.safe_globals(_NUMPY_SCALARS):
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises UnpicklingError, RuntimeError or zip errors for foreign files
        reason = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
        raise TrainingError(f"{path}: not a PoseGen {what} ({reason})") from None
    if not isinstance(state, dict) or "model" not in state:
        raise TrainingError(f"{path}: not a PoseGen {what} (no model weights in it)")
    return state


class WeightAverage:
    """An exponential moving average of a model's parameters (Polyak averaging): the weights a
    run's last few hundred steps wander between, averaged, sample better than any one of them.
    The decay ramps up as (1 + n) / (10 + n) over the run's first steps so that early weights
    are not held for long."""

    def __init__(self, model: MotionVAE, decay: float):
        self.decay = decay
        self.model: MotionVAE = copy.deepcopy(model).requires_grad_(False).eval()
        self.steps = 0

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        self.steps += 1
        decay = min(self.decay, (1 + self.steps) / (10 + self.steps))
        averaged: list[torch.Tensor] = list(self.model.parameters())
        torch._foreach_lerp_(averaged, [p.detach() for p in model.parameters()], 1.0 - decay)

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.steps = int(state["steps"])


def batch_generators(seed: int, iteration: int) -> tuple[np.random.Generator, torch.Generator]:
    """The numpy and torch generators of one iteration."""
    g = torch.Generator()
    g.manual_seed(int(np.random.SeedSequence([seed, iteration]).generate_state(1)[0]))
    return np.random.default_rng([seed, iteration]), g


@functools.lru_cache(maxsize=4)
def _action_weights(actions: bytes, balance: float) -> np.ndarray:
    action = np.frombuffer(actions, np.int64)
    counts = np.bincount(action)
    w = counts[action].astype(np.float64) ** -balance
    return w / w.sum()


def window_weights(windows: data_mod.WindowSet, train_idx: np.ndarray, balance: float) -> np.ndarray:
    """(len(train_idx),) probabilities of drawing each training window: the actions with few
    windows (dataset-1's, 14-15 takes each) drawn more often than their share."""
    return _action_weights(windows.action[train_idx].astype(np.int64).tobytes(), balance)


def draw_batch(windows: data_mod.WindowSet, train_idx: np.ndarray, cfg: TrainConfig, mcfg: ModelConfig, iteration: int):
    """Tensors of one training batch: features, cond, target joints, bone lengths, eps, mask and
    the take latent's noise (B, K; K = 0 without one, drawn last so that the others stay as they were)."""
    rng, g = batch_generators(cfg.seed, iteration)
    if cfg.balance:
        idx = rng.choice(train_idx, size=cfg.batch_size, p=window_weights(windows, train_idx, cfg.balance))
    else:
        idx = rng.choice(train_idx, size=cfg.batch_size, replace=len(train_idx) < cfg.batch_size)
    feats = torch.from_numpy(windows.features[idx])
    frames = feats.shape[1]
    style = windows.style[idx].copy()
    if not cfg.use_styles:
        style[:] = -1
    else:
        style[rng.random(len(idx)) < cfg.style_dropout] = -1
    cond = make_condition(torch.from_numpy(windows.action[idx]), torch.from_numpy(style), frames, mcfg)
    eps = torch.randn(cfg.batch_size, frames, mcfg.dim_z, generator=g)
    if cfg.tf_mode == "sequence":
        own = (torch.rand(cfg.batch_size, 1, generator=g) < cfg.tf_ratio).expand(-1, frames)
    else:
        own = torch.rand(cfg.batch_size, frames, generator=g) < cfg.tf_ratio
    eps_take = torch.randn(cfg.batch_size, mcfg.dim_take, generator=g)
    return (feats, cond, torch.from_numpy(windows.joints[idx]), torch.from_numpy(windows.bone_lengths[idx]), eps, own,
            eps_take)


# The ankles and feet; a target foot moving less than PLANTED_STEP_M in a frame stands.
FOOT_JOINTS = (7, 8, 10, 11)
PLANTED_STEP_M = 0.005


class LossTerms(typing.NamedTuple):
    """One batch's loss (total) and its terms, each a scalar tensor: 0 for a term left off (free is
    measured, and logged, whenever any term runs the rollouts)."""

    total: torch.Tensor
    mse: torch.Tensor
    kl: torch.Tensor
    kl_f: torch.Tensor
    mse_vel: torch.Tensor
    free: torch.Tensor
    heading: torch.Tensor
    ground: torch.Tensor
    slide: torch.Tensor
    clearance: torch.Tensor
    drag: torch.Tensor
    lean: torch.Tensor
    stance: torch.Tensor
    adv: torch.Tensor


class MotionCritic(torch.nn.Module):
    """Tells data windows from rollouts, given their condition: per frame the pelvis-relative
    joints, the pelvis's step (x10) and the condition, through strided convolutions over time, to
    one score per window (B,). joints (B, T, 24, 3), cond (B, T, C)."""

    def __init__(self, cond_dim: int, width: int = 128):
        super().__init__()
        nn = torch.nn
        self.net = nn.Sequential(nn.Conv1d(72 + 3 + cond_dim, width, 5, padding=2), nn.LeakyReLU(0.2),
                                 nn.Conv1d(width, width, 5, stride=2, padding=2), nn.LeakyReLU(0.2),
                                 nn.Conv1d(width, width, 5, stride=2, padding=2), nn.LeakyReLU(0.2),
                                 nn.Conv1d(width, 1, 3, padding=1))

    def forward(self, joints: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        rel = (joints - joints[:, :, :1]).flatten(2)
        step = joints[:, :, 0].diff(dim=1, prepend=joints[:, :1, 0]) * 10.0
        return self.net(torch.cat([rel, step, cond], 2).transpose(1, 2)).mean(dim=(1, 2))


class CriticTraining:
    """The critic of --lambda-adv and its optimizer (Adam, lr CRITIC_LR, beta1 0.5), stepped once
    per training step on least squares: data windows to 1, the step's rollouts to 0. Its state
    is the checkpoint's, so that a run resumes exactly; a run started --init-from another starts a
    fresh critic (the critic is not part of the model)."""

    def __init__(self, cond_dim: int):
        self.critic = MotionCritic(cond_dim)
        self.optimizer = torch.optim.Adam(self.critic.parameters(), lr=CRITIC_LR, betas=(0.5, 0.999))

    def step(self, real: torch.Tensor, real_cond: torch.Tensor, fake: torch.Tensor, fake_cond: torch.Tensor) -> float:
        """One update on data windows and (detached) rollouts, (B, T, 24, 3) with their (B, T, C)
        conditions; returns the critic's loss."""
        loss = (self.critic(real, real_cond) - 1.0).pow(2).mean() + self.critic(fake, fake_cond).pow(2).mean()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return float(loss.detach())

    def state_dict(self) -> dict:
        return {"critic": self.critic.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.critic.load_state_dict(state["critic"])
        self.optimizer.load_state_dict(state["optimizer"])


CRITIC_LR = 1e-4


def loss_terms(model: torch.nn.Module, batch, cfg: TrainConfig, critic: MotionCritic | None = None,
               rollouts: list | None = None) -> LossTerms:
    """LossTerms: Action2Motion's loss (MSE on joints after forward kinematics, prior KL), the
    IPG's L_f, the MSE of the joints' frame-to-frame steps, with lambda_contact the squared steps
    of the feet where the data's stand (planted_steps), with lambda_free the free-running
    rollout's gap to the data's motion levels (free_running_gap), with lambda_heading the body's
    turn against the data's (heading_gap), and with each lambda_<name> of ROLLOUT_GAPS that gap
    of the rollout to its window (the feet's, the trunk's lean, the ankles' spread); 0 for those
    left off. With lambda_adv and a critic (MotionCritic), the critic's least-squares verdict on
    the rollouts (1: taken for data), whose detached joints and condition are appended to
    `rollouts` for the critic's own step (CriticTraining.step).
    The kl returned (and logged) is the per-frame KL plus the take latent's, unweighted (in
    total they are weighted by lambda_kld and lambda_take). batch: draw_batch's (a batch without
    the take latent's noise, for a model without one, may leave it off)."""
    feats, cond, target, lengths, eps, own = batch[:6]
    eps_take = batch[6] if len(batch) > 6 else None
    gaps = {name: feats.new_zeros(()) for name in ROLLOUT_GAPS}
    weights = {name: getattr(cfg, f"lambda_{name}") for name in ROLLOUT_GAPS}
    rolling = bool(cfg.lambda_free or cfg.lambda_heading or cfg.lambda_rollout or cfg.lambda_adv or any(weights.values()))
    n = max(1, int(len(feats) * FREE_SHARE)) if rolling else 0
    # The rollouts take the noise of the batch's last sequences, drawn independently of the
    # first sequences' own posterior noise (n <= half the batch). With a take latent, each
    # rollout reads its window's posterior draw, so that it is held to that take's motion levels
    # and turn (generation draws the latent from its prior). With lambda_rollout it starts from
    # its window's first frame and is held to the window frame by frame: under the prior's noise
    # only what the first frame and the take tell can be matched, so the take has to carry what
    # the window does next.
    pred, kl_frames, kl_f, kl_take, take, rolled_feats = model(
        feats, cond, eps, own, detach_feedback=cfg.detach_feedback, eps_take=eps_take,
        rollout_noise=eps.flip(0)[:n] if rolling else None, rollout_first=feats[:n, 0] if cfg.lambda_rollout else None)
    kl = kl_frames + kl_take
    joints = features_to_joints(pred, lengths)
    frames = feats.shape[1]
    mse = (joints - target).pow(2).mean() * frames  # summed over frames, as Action2Motion
    mse_vel = (joints.diff(dim=1) - target.diff(dim=1)).pow(2).mean() * (frames - 1)
    total = mse + cfg.lambda_kld * kl_frames + cfg.lambda_take * kl_take + cfg.lambda_f * kl_f + cfg.lambda_vel * mse_vel
    if cfg.lambda_contact:
        total = total + cfg.lambda_contact * planted_steps(joints, target)
    free = feats.new_zeros(())
    heading = feats.new_zeros(())
    adv = feats.new_zeros(())
    if cfg.lambda_heading:
        heading = heading_gap(joints, target)
    if rolling:
        rolled = features_to_joints(rolled_feats, lengths[:n])
        if cfg.lambda_rollout:
            total = total + cfg.lambda_rollout * (rolled - target[:n]).pow(2).mean() * frames
        free = free_running_gap(rolled, target[:n], split=cfg.free_split)
        if cfg.lambda_heading:
            heading = heading + heading_gap(rolled, target[:n], whole_window=True)
        for name, gap in ROLLOUT_GAPS.items():
            if weights[name]:
                gaps[name] = gap(rolled, target[:n])
                total = total + weights[name] * gaps[name]
        if cfg.lambda_adv and critic is not None:
            adv = (critic(rolled, cond[:n]) - 1.0).pow(2).mean()
            total = total + cfg.lambda_adv * adv
            if rollouts is not None:
                rollouts.append((rolled.detach(), cond[:n]))
        total = total + cfg.lambda_free * free
    total = total + cfg.lambda_heading * heading
    return LossTerms(total, mse, kl, kl_f, mse_vel, free, heading, **gaps, adv=adv)


# The share of each batch also rolled out freely for lambda_free, and the floors (m per frame,
# m per frame^2) under which a joint counts as still: 1 cm/s and 0.2 m/s^2 at 20 fps.
FREE_SHARE = 0.25
STILL_SPEED_M = 5e-4
STILL_ACCEL_M = 5e-4
# free_running_gap(split=True): a joint the data moves faster than this (m per frame: 10 cm/s at
# 20 fps) is a moving one.
MOVING_SPEED_M = 5e-3


def free_running_gap(joints: torch.Tensor, target: torch.Tensor, split: bool = False) -> torch.Tensor:
    """How far a free-running rollout's motion levels are from its data window's: per joint, the
    squared log ratio of the mean speed and of the mean acceleration (each floored at STILL_*),
    averaged. joints (B, T, 24, 3) rolled out under the window's condition, target (B, T, 24, 3).
    No frame of the rollout matches a frame of the window, so only levels are compared: legs
    that swing where the data's stand, feet that slide and joints that jitter all raise it,
    on the joints where MSE barely notices them (a few millimetres). split: the joints the data
    moves (mean speed over MOVING_SPEED_M) and those it holds still are averaged apart and the
    two means added, so that in an arm action the few moving joints (a waving wrist too slow)
    weigh as much as the many still ones (legs that swing)."""
    def levels(j):
        speed = j.diff(dim=1).norm(dim=-1).mean(dim=1)
        accel = j.diff(dim=1).diff(dim=1).norm(dim=-1).mean(dim=1)
        return speed, accel
    (speed, accel), (speed_t, accel_t) = levels(joints), levels(target)
    gap_speed = torch.log((speed + STILL_SPEED_M) / (speed_t + STILL_SPEED_M)).pow(2)
    gap_accel = torch.log((accel + STILL_ACCEL_M) / (accel_t + STILL_ACCEL_M)).pow(2)
    gap = gap_speed + gap_accel  # (B, 24)
    if not split:
        return gap.mean()
    moving = (speed_t > MOVING_SPEED_M).float()
    still = 1.0 - moving
    per_group = ((gap * moving).sum(1) / moving.sum(1).clamp(min=1.0)
                 + (gap * still).sum(1) / still.sum(1).clamp(min=1.0))
    return per_group.mean()


# The floor (m) added to both lifts that ground_gap compares, so that lifts of a few millimetres count as alike.
GROUND_FLOOR_M = 0.005
LOW_FOOT_M = 0.05  # a foot joint this near the floor touches it (metrics.foot_skating's contact_height)


def foot_lift(joints: torch.Tensor) -> torch.Tensor:
    """(B,) the lower toe's mean height (m) over the window's floor (the lowest it comes), from
    joints (B, T, 24, 3) in Y-up: a few millimetres in a walk, whose one foot always stands."""
    low = joints[:, :, list(metrics.TOES), 1].min(dim=2).values  # the toes: SMPL's left and right foot joints
    return (low - low.min(dim=1, keepdim=True).values).mean(dim=1)


def low_foot_speed(joints: torch.Tensor) -> torch.Tensor:
    """(B,) the ankles' and toes' mean horizontal step (m per frame) in the frame pairs where they
    are within LOW_FOOT_M of the window's floor (the lowest any of them comes): metrics.foot_skating
    per window, in frames. joints (B, T, 24, 3) in Y-up."""
    feet = joints[:, :, list(FOOT_JOINTS)]
    floor = feet[..., 1].amin(dim=(1, 2), keepdim=True)
    low = (feet[..., 1] - floor < LOW_FOOT_M).float()
    pairs = low[:, 1:] * low[:, :-1]
    step = feet[:, 1:, :, [0, 2]].sub(feet[:, :-1, :, [0, 2]]).norm(dim=-1)
    return (step * pairs).sum(dim=(1, 2)) / pairs.sum(dim=(1, 2)).clamp(min=1.0)


def ground_gap(joints: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The squared log ratio of a free-running rollout's foot_lift to its data window's (each
    floored at GROUND_FLOOR_M), averaged over the batch. joints, target (B, T, 24, 3). A window's
    level, not its frames, as free_running_gap's: a run keeps its flight. Measured before this
    term, the bundled model's walks lifted their lower toe 2.0-2.5 cm over the floor on average
    where the data's lift it 0.4-0.5 cm: both feet left the ground at each bob of the pelvis
    (which bobs as the data's), and foot lock, which pins only feet it finds on the ground, could
    not bring them down."""
    return torch.log((foot_lift(joints) + GROUND_FLOOR_M) / (foot_lift(target) + GROUND_FLOOR_M)).pow(2).mean()


def slide_gap(joints: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The squared log ratio of a free-running rollout's low_foot_speed (the feet's sliding while
    they touch the floor) to its data window's (each floored at STILL_SPEED_M), averaged over the
    batch. joints, target (B, T, 24, 3). ground_gap alone brought the feet down sliding: at its
    run's last iteration Table 1's foot skating was 1.64x the data's (one repetition), where the
    model before it, its feet off the floor and so not counted, had 0.77x."""
    return torch.log((low_foot_speed(joints) + STILL_SPEED_M) / (low_foot_speed(target) + STILL_SPEED_M)).pow(2).mean()


# The floor (m) added to both clearances that clearance_gap compares: still feet (both near 0) count as alike.
CLEARANCE_FLOOR_M = 0.01
# The least travel (m, both toes over a window) that swing_clearance divides by, so that a standing toe's
# jitter (a millimetre a frame, some 0.1 m a window) does not weigh its height in full; a walk's toes travel 6 m.
CLEARANCE_TRAVEL_M = 0.5


def toe_heights_and_steps(joints: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per frame pair, (B, T - 1, 2) each: the toes' mean height (m) over the window's floor (the
    lowest either toe comes) and their horizontal step (m). joints (B, T, 24, 3) in Y-up."""
    toes = joints[:, :, list(metrics.TOES)]
    height = toes[..., 1] - toes[..., 1].amin(dim=(1, 2), keepdim=True)
    step = toes[:, 1:, :, [0, 2]].sub(toes[:, :-1, :, [0, 2]]).norm(dim=-1)
    return 0.5 * (height[:, 1:] + height[:, :-1]), step


def swing_clearance(joints: torch.Tensor) -> torch.Tensor:
    """(B,) the toes' height (m) over the window's floor (the lowest either comes) averaged over
    the distance they travel: each frame pair's mean height weighted by the toe's horizontal step
    in it, over at least CLEARANCE_TRAVEL_M. joints (B, T, 24, 3) in Y-up. The data's walks give 5 cm (a standing toe travels
    nothing, a swinging one is lifted); a toe that skims the floor as it swings gives less."""
    mid, step = toe_heights_and_steps(joints)
    return (mid * step).sum(dim=(1, 2)) / step.sum(dim=(1, 2)).clamp(min=CLEARANCE_TRAVEL_M)


def clearance_gap(joints: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The squared log ratio of a free-running rollout's swing_clearance to its data window's
    (each floored at CLEARANCE_FLOOR_M), averaged over the batch. joints, target (B, T, 24, 3).
    With ground_gap and slide_gap (runs/ground2) the lower foot stood on the floor, but the
    swinging toe skimmed it: walks' clearance 4.2 cm against the data's 5.3, and 22% of the toe
    frames within 2 cm of the floor moved faster than 0.5 m/s (the data's 6%)."""
    return torch.log((swing_clearance(joints) + CLEARANCE_FLOOR_M)
                     / (swing_clearance(target) + CLEARANCE_FLOOR_M)).pow(2).mean()


# A toe this near the window's floor (m) touches it (metrics.toe_contact's contact_height), counted softly
# over DRAG_SOFTNESS_M either side, so that lifting a low toe lowers drag_gap too.
DRAG_HEIGHT_M = 0.02
DRAG_SOFTNESS_M = 0.005


def toe_drag(joints: torch.Tensor) -> torch.Tensor:
    """(B,) the toes' mean horizontal step (m per frame) in the frame pairs where they touch the
    floor: each pair weighted by how near its mean height over the window's floor (the lowest
    either toe comes) is to it, a sigmoid that falls from 1 to 0 around DRAG_HEIGHT_M.
    joints (B, T, 24, 3) in Y-up. metrics.toe_contact's slide per window, in frames, made smooth."""
    mid, step = toe_heights_and_steps(joints)
    touch = torch.sigmoid((DRAG_HEIGHT_M - mid) / DRAG_SOFTNESS_M)
    return (step * touch).sum(dim=(1, 2)) / touch.sum(dim=(1, 2)).clamp(min=1.0)


def drag_gap(joints: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The squared log ratio of a free-running rollout's toe_drag to its data window's (each
    floored at STILL_SPEED_M), averaged over the batch. joints, target (B, T, 24, 3). With
    clearance_gap the swinging toes travel as high as the data's on average (walks 5.7 cm
    against 5.3), but 12% of the toe frames within 2 cm of the floor still moved faster than
    0.5 m/s (the data's 6%): the toe skims the floor as it leaves it and as it lands."""
    return torch.log((toe_drag(joints) + STILL_SPEED_M) / (toe_drag(target) + STILL_SPEED_M)).pow(2).mean()


TRUNK = (JOINT_NAMES.index("pelvis"), JOINT_NAMES.index("neck"))


def trunk_bend(joints: torch.Tensor) -> torch.Tensor:
    """(B, T) how far the trunk bends from upright, as 1 - cos of its angle to +Y (pelvis to
    neck, as metrics.torso_lean_deg): 0 upright, 0.55 in a 63-degree bow. joints (B, T, 24, 3)."""
    trunk = joints[:, :, TRUNK[1]] - joints[:, :, TRUNK[0]]
    return 1.0 - trunk[..., 1] / trunk.norm(dim=-1).clamp(min=1e-6)


def lean_gap(joints: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The squared gaps of a free-running rollout's trunk_bend to its data window's, at its
    deepest and on average over the window, summed and averaged over the batch. joints, target
    (B, T, 24, 3). Rolled out, a bow settled at the mean lean of bows at every phase: runs/drag03's
    bows bent 18 degrees at their deepest where the held-out bow bends 64; each rollout
    reads its window's posterior take, which can carry when and how deep."""
    bend, bend_t = trunk_bend(joints), trunk_bend(target)
    return ((bend.amax(dim=1) - bend_t.amax(dim=1)).pow(2) + (bend.mean(dim=1) - bend_t.mean(dim=1)).pow(2)).mean()


# The floor (m) added to both spreads that stance_gap compares: the data's still legs spread 0.4-1.5 mm.
STANCE_FLOOR_M = 5e-4


def ankle_spread(joints: torch.Tensor) -> torch.Tensor:
    """(B,) how much the horizontal distance between the ankles varies over the window: its
    standard deviation over frames (per window, as metrics.leg_swing averages it). joints
    (B, T, 24, 3), Y-up."""
    apart = (joints[:, :, metrics.FEET[0]][..., [0, 2]] - joints[:, :, metrics.FEET[1]][..., [0, 2]]).norm(dim=-1)
    return apart.std(dim=1, correction=0)


def stance_gap(joints: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The squared log ratio of a free-running rollout's ankle_spread to its data window's (each
    floored at STANCE_FLOOR_M), averaged over the batch. joints, target (B, T, 24, 3). With the
    decoder's skip to the previous frame the arm actions' ankles drift by a few millimetres
    (leg swing 2.5 mm in wave-right-hand where the data's is 0.55): too little for
    free_running_gap's speed floor (0.5 mm per frame) to see, 1.1 in this squared log ratio; a walk's
    spread (0.15 m) against its window's barely counts."""
    return torch.log((ankle_spread(joints) + STANCE_FLOOR_M) / (ankle_spread(target) + STANCE_FLOOR_M)).pow(2).mean()


# The rollout terms by their LossTerms field: each weighted by TrainConfig's lambda_<name>.
ROLLOUT_GAPS = {"ground": ground_gap, "slide": slide_gap, "clearance": clearance_gap, "drag": drag_gap, "lean": lean_gap,
                "stance": stance_gap}


# The joint pairs whose line across the body gives its facing: the hips and the shoulders.
HEADING_PAIRS = ((1, 2), (16, 17))


def heading_turn(joints: torch.Tensor) -> torch.Tensor:
    """Radians the body has turned about the vertical since the first frame, (B, T) from joints
    (B, T, 24, 3) in Y-up: the summed line across hips and shoulders, its frame-to-frame signed
    angles added up (so a turn past half a circle keeps counting); positive to the left, as
    posegen's turn_deg."""
    (a0, b0), (a1, b1) = HEADING_PAIRS
    across = (joints[:, :, b0] - joints[:, :, a0] + joints[:, :, b1] - joints[:, :, a1])[..., [0, 2]]
    before, after = across[:, :-1], across[:, 1:]
    cross = before[..., 1] * after[..., 0] - before[..., 0] * after[..., 1]
    step = torch.atan2(cross, (before * after).sum(-1))
    return torch.cat([step.new_zeros(step.shape[0], 1), step.cumsum(1)], 1)


def heading_gap(joints: torch.Tensor, target: torch.Tensor, whole_window: bool = False) -> torch.Tensor:
    """Squared radians between the body's turn (heading_turn) and the target's: frame by frame
    (a reconstruction) or, whole_window, only the window's net turn (a free-running rollout, whose
    frames match none of the window's). joints, target (B, T, 24, 3). The joints' MSE sees a
    heading error only through the few centimetres it moves the hips and shoulders, 38x less
    than the root's path in a GCN run, so a body could walk a curve without turning."""
    turn, turn_t = heading_turn(joints), heading_turn(target)
    if whole_window:
        turn, turn_t = turn[:, -1], turn_t[:, -1]
    return (turn - turn_t).pow(2).mean()


def planted_steps(joints: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Squared horizontal steps (m^2, summed over frames, mean over sequences and feet) of the
    predicted feet in the frames where the target's stand (step under PLANTED_STEP_M).
    joints, target (B, T, 24, 3)."""
    feet = list(FOOT_JOINTS)
    step = joints[:, :, feet].diff(dim=1)[..., [0, 2]]
    planted = (target[:, :, feet].diff(dim=1)[..., [0, 2]].norm(dim=-1) < PLANTED_STEP_M).float()
    return (step.pow(2).sum(-1) * planted).mean() * (joints.shape[1] - 1)


def _progress(it: int, total: int, started: float, first: int, msg: str) -> None:
    rate = (it - first) / max(time.time() - started, 1e-9)
    eta = (total - it) / max(rate, 1e-9)
    bar = "#" * int(30 * it / total) + "-" * (30 - int(30 * it / total))
    sys.stderr.write(f"\r[{bar}] {it}/{total} {rate:.1f} it/s eta {eta / 60:.1f} min {msg}   ")
    sys.stderr.flush()


def save_checkpoint(path: str, model, optimizer, iteration: int, history: list, cfg: TrainConfig, mcfg: ModelConfig,
                    lineage: list, monitor_rows: list, average: WeightAverage | None = None,
                    critic: CriticTraining | None = None) -> None:
    """lineage: the settings and iteration counts of the runs this one started from (--init-from);
    monitor_rows: the free-running monitor's rows so far; average: the weight average, if kept;
    critic: --lambda-adv's, if trained."""
    state = {
        "model": model.state_dict(), "optimizer": optimizer.state_dict(), "iteration": iteration,
        "history": history, "train_config": dataclasses.asdict(cfg), "model_config": dataclasses.asdict(mcfg),
        "lineage": lineage, "monitor": monitor_rows,
    }
    if average is not None:
        state["average"] = average.state_dict()
    if critic is not None:
        state["critic"] = critic.state_dict()
    with atomic_write(path) as f:
        torch.save(state, f)


def build_model(windows: data_mod.WindowSet, cfg: TrainConfig) -> tuple[MotionVAE, ModelConfig]:
    mcfg = ModelConfig(variant=cfg.variant, num_actions=len(windows.actions),
                       num_styles=len(windows.styles) if cfg.use_styles else 0, gcn_global=cfg.gcn_global,
                       hidden=cfg.hidden, dim_take=cfg.take_latent, pose_skip=cfg.pose_skip)
    torch.manual_seed(cfg.seed)
    active = data_mod.active_features(windows.features[windows.subset("train")])
    return MotionVAE(mcfg, windows.feature_mean, windows.feature_std, active), mcfg


def _distributed() -> tuple[int, int]:
    """(rank, world size); joins the gloo process group when started by torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return 0, 1
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("gloo")
    return dist.get_rank(), world


@flushing_denormals
def train(cfg: TrainConfig, out_dir: str, log=print) -> MotionVAE:
    """Train (or resume) into out_dir; returns the model (its weight average if one is kept).

    Under torchrun each of the W processes takes every W-th sample of the batch and DDP
    averages the gradients, which equals the single-process step on the whole batch (with
    lambda_free, each process rolls out a quarter of its own share instead).
    """
    torch.set_num_threads(cfg.threads)
    rank, world = _distributed()
    if cfg.batch_size % world:
        raise TrainingError(f"batch size {cfg.batch_size} does not split over {world} processes")
    if cfg.lambda_adv and world > 1:  # refused before the data is loaded
        raise TrainingError("--lambda-adv trains its critic in one process: run it without torchrun")
    os.makedirs(out_dir, exist_ok=True)
    windows = data_mod.load_or_build(cfg.data, log=log if rank == 0 else None, min_clips=cfg.min_clips)
    train_idx = windows.subset("train")
    model, mcfg = build_model(windows, cfg)
    optimizer = torch.optim.Adam(parameter_groups(model, cfg), lr=cfg.lr, betas=(0.9, 0.999))
    ckpt_path = os.path.join(out_dir, "checkpoint.pt")
    history: list[list[float]] = []
    lineage: list[dict] = []
    monitor_rows: list[dict] = []
    start = 0
    state = None
    if os.path.exists(ckpt_path):
        state = load_checkpoint(ckpt_path)
        # The run may be cut short or extended (with a constant lr) and use another thread count (which
        # changes float rounding only); everything else must match to resume exactly.
        changeable = ("iterations", "checkpoint_every", "threads")
        saved = {**dataclasses.asdict(TrainConfig()), **state["train_config"]}  # settings added since: defaults
        saved = {k: v for k, v in saved.items() if k not in changeable}
        if saved != {k: v for k, v in dataclasses.asdict(cfg).items() if k not in changeable}:
            raise TrainingError(f"{ckpt_path} was written with other settings: {state['train_config']}")
        start, history, lineage = state["iteration"], state["history"], state.get("lineage", [])
        monitor_rows = state.get("monitor", [])
        if rank == 0:
            log(f"resuming {out_dir} at iteration {start}")
    elif cfg.init_from:
        state = _load_init(cfg.init_from, mcfg)
        lineage = state.get("lineage", []) + [{"train_config": state["train_config"], "iterations": state["iteration"]}]
        if rank == 0:
            log(f"starting from the weights of {cfg.init_from} (iteration {state['iteration']})")
    if state is not None:
        weights = widen_state(state["model"], model) if state.get("widen") else state["model"]
        model.load_state_dict(widen_hidden(weights, model) if state.get("widen_hidden") else weights)
        if "optimizer" in state:
            optimizer.load_state_dict(state["optimizer"])
            for group, ours in zip(optimizer.param_groups, parameter_groups(model, cfg)):
                # This run's rates and decay, not those of the run it starts from.
                group["lr_scale"], group["weight_decay"] = ours["lr_scale"], ours["weight_decay"]
    # The average starts from the weights the run starts from; a resumed run takes its saved one.
    average = WeightAverage(model, cfg.ema_decay) if cfg.ema_decay > 0 else None
    if average is not None and start > 0 and state is not None:
        average.load_state_dict(state["average"])
    if rank == 0:
        with open(os.path.join(out_dir, "train_config.json"), "w") as f:
            json.dump(dataclasses.asdict(cfg), f, indent=2)
    reference = monitor.data_reference(windows, train_idx) if cfg.monitor_every and rank == 0 else {}
    probe = _table1_probe(cfg, windows, train_idx) if cfg.monitor_every and rank == 0 else None
    critic = None
    if cfg.lambda_adv:
        critic = CriticTraining(mcfg.cond_dim)
        if start > 0 and state is not None:
            critic.load_state_dict(state["critic"])
    net: torch.nn.Module = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model)
    started = time.time()
    model.train()
    for it in range(start, cfg.iterations):
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(cfg, it) * group["lr_scale"]
        batch = [x[rank::world] for x in draw_batch(windows, train_idx, cfg, mcfg, it)]
        rolled: list = []
        terms = loss_terms(net, batch, cfg, None if critic is None else critic.critic, rolled)
        optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optimizer.step()
        if critic is not None:
            critic.step(batch[2], batch[1], *rolled[0])
        if average is not None:
            average.update(model)
        history.append([it, *(term.item() for term in terms)])  # LossTerms' order
        if rank != 0:
            continue
        if (it + 1) % 10 == 0 or it + 1 == cfg.iterations:
            row = history[-1]
            _progress(it + 1, cfg.iterations, started, start,
                      f"loss {row[1]:.4f} mse {row[2]:.4f} kl {row[3]:.2f} kl_f {row[4]:.2f} vel {row[5]:.4f}"
                      + (f" free {row[6]:.3f}" if cfg.lambda_free else "")
                      + (f" heading {row[7]:.3f}" if cfg.lambda_heading else "")
                      + "".join(f" {name} {row[1 + LossTerms._fields.index(name)]:.3f}"
                                for name in ROLLOUT_GAPS if getattr(cfg, f"lambda_{name}"))
                      + (f" adv {row[-1]:.3f}" if cfg.lambda_adv else ""))
        if cfg.monitor_every and ((it + 1) % cfg.monitor_every == 0 or it + 1 == cfg.iterations):
            _monitor_step(model if average is None else average.model, windows, reference, it + 1, monitor_rows,
                          out_dir, cfg, log, probe)
        if (it + 1) % cfg.checkpoint_every == 0 or it + 1 == cfg.iterations:
            save_checkpoint(ckpt_path, model, optimizer, it + 1, history, cfg, mcfg, lineage, monitor_rows, average, critic)
            plot_losses(history, os.path.join(out_dir, "loss.png"))
            if os.environ.get(KILL_AFTER_CHECKPOINT) == str(it + 1):  # fault injection for the resume test
                os.kill(os.getpid(), signal.SIGKILL)
    if rank == 0:
        sys.stderr.write("\n")
    if world > 1:
        torch.distributed.barrier()
    return model if average is None else average.model


BEST_NAME = "best.pt"


def _table1_probe(cfg: TrainConfig, windows: data_mod.WindowSet, train_idx: np.ndarray) -> monitor.Table1Probe | None:
    if not cfg.monitor_classifier:
        return None
    from posegen_core.sampler.nn import ModelFileError

    from .classifier import load_exported

    try:
        classifier, exported = load_exported(cfg.monitor_classifier)
    except (ModelFileError, OSError) as e:
        raise TrainingError(f"--monitor-classifier {cfg.monitor_classifier}: {e}") from None
    if list(exported.labels) != list(windows.actions):
        raise TrainingError(f"--monitor-classifier {cfg.monitor_classifier}: its labels {exported.labels} are not "
                            f"the data's actions {windows.actions}")
    return monitor.table1_probe(windows, train_idx, windows.subset("test"), classifier, cfg.seed)


# How many training windows per action (a fixed draw) a take model's generated take distributions
# are fitted on, before each monitor step and at export, so that both see the same ones.
TAKE_FIT_WINDOWS = 512


def fit_take_prior_to_windows(model: MotionVAE, windows: data_mod.WindowSet, train_idx: np.ndarray) -> None:
    """fit_take_prior on a fixed draw of training windows (nothing for a model without a take)."""
    if not model.cfg.dim_take:
        return
    rng = np.random.default_rng(0)
    idx = np.sort(np.concatenate([rng.choice(rows, size=min(TAKE_FIT_WINDOWS, len(rows)), replace=False)
                                  for rows in (train_idx[windows.action[train_idx] == a] for a in np.unique(windows.action[train_idx]))]))
    feats = torch.from_numpy(windows.features[idx])
    style = torch.from_numpy(windows.style[idx]) if model.cfg.num_styles else torch.full((len(idx),), -1)
    cond = make_condition(torch.from_numpy(windows.action[idx]), style, feats.shape[1], model.cfg)
    was_training = model.training
    model.eval()
    fit_take_prior(model, feats, cond)
    model.train(was_training)


def _monitor_step(model: MotionVAE, windows: data_mod.WindowSet, reference: dict, iteration: int, rows: list,
                  out_dir: str, cfg: TrainConfig, log, probe: monitor.Table1Probe | None = None) -> None:
    """Run the free-running monitor on `model` (the weights that would be exported), log and plot
    it, and keep the weights of the best score so far in best.pt (what `posegen export` exports)."""
    fit_take_prior_to_windows(model, windows, windows.subset("train"))
    row = monitor.measure(model, windows.actions, windows.rest_offsets, windows.fps, windows.features.shape[1],
                          seed=cfg.seed, table1=probe)
    row["iteration"] = iteration
    table1_data = probe.data if probe is not None else None
    row["score"] = monitor.score(row, reference, table1_data)
    best = min((r["score"] for r in rows), default=float("inf"))
    rows.append(row)
    if row["score"] < best:
        with atomic_write(os.path.join(out_dir, BEST_NAME)) as f:
            torch.save({"model": model.state_dict(), "iteration": iteration, "monitor": row}, f)
    with atomic_write(os.path.join(out_dir, "monitor.json")) as f:
        f.write(json.dumps({"data": reference, "table1_data": table1_data, "rows": rows}, indent=1).encode())
    monitor.plot(rows, reference, os.path.join(out_dir, "monitor.png"), table1_data)
    walk = row["actions"].get("walk", {})
    table1 = ""
    if table1_data is not None:
        got = row["table1"]
        table1 = (f", FID {got['fid']:.3f} (held-out data {table1_data['fid']:.3f}), foot skating "
                  f"{got['foot_skating'] / table1_data['foot_skating']:.2f}x, jitter {got['jitter'] / table1_data['jitter']:.2f}x")
    sys.stderr.write("\n")
    log(f"monitor {iteration}: score {row['score']:.3f}{' (best)' if row['score'] < best else ''}, walk leg swing "
        f"{walk.get('leg_swing', 0):.3f} m (data {reference.get('walk', {}).get('leg_swing', 0):.3f}), steps "
        f"{walk.get('steps', 0):.1f}, noise effect {row.get('noise_effect_m', 0):.4f} m, saturation {row['saturation']:.3f}{table1}")


def parameter_groups(model: MotionVAE, cfg: TrainConfig) -> list[dict]:
    """The optimizer's parameter groups, each with its lr_scale (the share of the scheduled rate
    it takes): the pose skip's at cfg.pose_skip_lr_scale and without weight decay, the rest at 1.
    Adam moves a parameter by about the learning rate per step, so a skip share at the
    fine-tuning rate (1e-4) would take thousands of steps to reach one: 100x. From scratch at
    1e-3, 100x took the share past 1 (each frame overshooting the last) within 12 steps; a
    command that the bundled chain's first run survived sent the joints' MSE to 16000 and NaN
    by iteration 60 with its float sums in another order, and 10x trains smoothly there."""
    skip = [p for name, p in model.named_parameters() if name == "pose_skip"]
    rest = [p for name, p in model.named_parameters() if name != "pose_skip"]
    groups = [{"params": rest, "lr_scale": 1.0, "weight_decay": cfg.weight_decay}]
    if skip:
        groups.append({"params": skip, "lr_scale": cfg.pose_skip_lr_scale, "weight_decay": 0.0})
    return groups


def _load_init(path: str, mcfg: ModelConfig) -> dict:
    """The state of an earlier run's checkpoint, checked to hold the same model. A run's best.pt
    (the weights its monitor chose) comes with no Adam moments: the run's checkpoint.pt beside it
    tells the model and the run, and the optimizer starts fresh."""
    state = load_checkpoint(path, "checkpoint (--init-from)")
    if "optimizer" not in state:
        run_checkpoint = os.path.join(os.path.dirname(path), "checkpoint.pt")
        if not os.path.exists(run_checkpoint):
            raise TrainingError(f"--init-from {path}: weights without a run: no {run_checkpoint} beside them")
        run = load_checkpoint(run_checkpoint, "checkpoint (--init-from)")
        state = {**{k: run[k] for k in ("model_config", "train_config", "lineage") if k in run},
                 "model": state["model"], "iteration": state["iteration"]}
    saved = {**dataclasses.asdict(ModelConfig()), **state["model_config"]}  # fields added since: defaults
    # What a run may add to the model it starts from, and the flag train() widens its weights by:
    # a take latent (widen_state), more hidden units (widen_hidden), the pose skip (added at zero by
    # MotionVAE._load_from_state_dict). Each brings new weights, so Adam's moments start fresh.
    additions = (("dim_take", saved["dim_take"] == 0 and mcfg.dim_take > 0, "widen"),
                 ("hidden", saved["hidden"] < mcfg.hidden, "widen_hidden"),
                 ("pose_skip", not saved["pose_skip"] and mcfg.pose_skip, None))
    for field, added, flag in additions:
        if added:
            saved[field] = getattr(mcfg, field)
            state = {k: v for k, v in state.items() if k != "optimizer"} | ({flag: True} if flag else {})
    if saved != dataclasses.asdict(mcfg):
        raise TrainingError(f"--init-from {path} holds another model: {state['model_config']}, this run needs {dataclasses.asdict(mcfg)}")
    return state


def plot_losses(history: list, path: str) -> None:
    """Loss curves (total, MSE, KL) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.asarray([row[:4] for row in history])  # rows from before the free-running term have 6 entries
    if len(h) == 0:
        return
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    for ax, col, name in zip(axes, (1, 2, 3), ("total", "MSE (joints, summed over frames)", "KL")):
        y = h[:, col]
        k = max(1, len(y) // 200)
        smooth = np.convolve(y, np.ones(k) / k, mode="valid")
        ax.plot(h[: len(smooth), 0] + k // 2, smooth)
        ax.set_title(name)
        ax.set_xlabel("iteration")
        ax.set_yscale("log")
    fig.tight_layout()
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=80)
    plt.close(fig)
