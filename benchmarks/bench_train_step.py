"""Training step: the batched pass of train/model.py against plain ways of doing the same.

- Action2Motion's loss against the same model, loss and batch stepped one frame at a time the
  straightforward way (posterior GRU frame by frame, forward kinematics and MSE per frame); the
  figure is trained frames per second.
- The bundled recipe's loss (the ipg model with a take latent and the pose skip, the free-running
  rollouts and their gaps) on one process's half of a batch, against the same loss with the
  rollouts run as a loop of their own (MotionVAE.rollout) beside the training pass.
- Forward kinematics (forward and backward), a level of the chains at a time against a joint at a
  time.
All run forward and backward in this process, on one thread.
"""
from __future__ import annotations

import time

import numpy as np
import torch
from posegen.train.model import ModelConfig, MotionVAE, features_to_joints, gaussian_kl, make_condition


def make_batch(cfg: ModelConfig, batch_size: int = 128, frames: int = 60, seed: int = 0):
    """A synthetic batch shaped like trainer.draw_batch's."""
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(batch_size, frames, 72, generator=g) * 0.3
    action = torch.randint(0, cfg.num_actions, (batch_size,), generator=g)
    style = torch.randint(-1, cfg.num_styles, (batch_size,), generator=g)
    cond = make_condition(action, style, frames, cfg)
    lengths = torch.rand(batch_size, 24, generator=g) * 0.3 + 0.05
    target = features_to_joints(feats, lengths).detach()
    eps = torch.randn(batch_size, frames, cfg.dim_z, generator=g)
    own = (torch.rand(batch_size, 1, generator=g) < 0.6).expand(-1, frames)
    return feats, cond, target, lengths, eps, own


def reference_loss(model: MotionVAE, batch, cfg):
    """The per-frame loop: every network stepped once per frame, FK and MSE per frame.
    cfg: the trainer's TrainConfig (loss weights, feedback detached or not)."""
    feats, cond, target, lengths, eps, own = batch
    bsz, frames, _ = feats.shape
    hid = model.cfg.hidden
    xn = model.normalize(feats)
    h_post = feats.new_zeros(1, bsz, hid)
    h_prior = feats.new_zeros(bsz, hid)
    states = [feats.new_zeros(bsz, hid) for _ in model.dec_grus]
    prev = feats.new_zeros(bsz, 72)
    root_xz = feats.new_zeros(bsz, 3)
    mse = feats.new_zeros(())
    mse_vel = feats.new_zeros(())
    last_joints = None
    kl = feats.new_zeros(())
    kl_f = feats.new_zeros(())
    for t in range(frames):
        o, h_post = model.post_gru(model.post_embed(torch.cat([xn[:, t], cond[:, t]], 1))[:, None], h_post)
        mu_q, logvar_q = model.post_head(o[:, 0])
        if t == 0 and model.cfg.uses_ipg:
            mu_f, logvar_f, z, prev = model.initial_pose(xn[:, 0], cond[:, 0], eps[:, 0])
            kl_f = (-0.5 * (1 + logvar_f - mu_f.pow(2) - logvar_f.exp())).sum() / bsz
        else:
            h_prior = model.prior_gru(model.prior_embed(torch.cat([prev, cond[:, t]], 1)), h_prior)
            mu_p, logvar_p = model.prior_head(h_prior)
            z = mu_q + torch.exp(0.5 * logvar_q) * eps[:, t]
            kl = kl + gaussian_kl(mu_q, logvar_q, mu_p, logvar_p).sum() / bsz
        out, states = model.decoder_step(model.dec_embed(torch.cat([prev, cond[:, t], z], 1)), states, prev)
        joints = features_to_joints(out[:, None], lengths)[:, 0] + root_xz[:, None, :]
        root_xz = root_xz + out[:, :3] * torch.tensor([1.0, 0.0, 1.0])
        mse = mse + (joints - target[:, t]).pow(2).mean()
        if last_joints is not None:
            mse_vel = mse_vel + ((joints - last_joints) - (target[:, t] - target[:, t - 1])).pow(2).mean()
        last_joints = joints
        fed = model.normalize(out.detach() if cfg.detach_feedback else out)
        prev = torch.where(own[:, t:t + 1], fed, xn[:, t])
    return mse + cfg.lambda_kld * kl + cfg.lambda_f * kl_f + cfg.lambda_vel * mse_vel, mse, kl, kl_f, mse_vel


def _frames_per_second(loss_fn, model, batch, repeats: int) -> float:
    from posegen.train.trainer import TrainConfig

    cfg = TrainConfig(lambda_f=1.0)
    loss_fn(model, batch, cfg)[0].backward()  # warm-up
    started = time.perf_counter()
    for _ in range(repeats):
        model.zero_grad(set_to_none=True)
        loss_fn(model, batch, cfg)[0].backward()
    return repeats * batch[0].shape[0] * batch[0].shape[1] / (time.perf_counter() - started)


def per_joint_features_to_joints(features, bone_lengths):
    """model.features_to_joints on strided views of the features (each entry a (B, T) slice of
    them, as it was before it copied them into contiguous blocks): the baseline."""
    from posegen.train.model import _matmul_entries, _rodrigues

    from posegen_core.geometry.skeleton import KINEMATIC_CHAINS, NUM_JOINTS, RAW_OFFSETS

    steps = torch.cumsum(features[..., :3], dim=-2)
    local = [_rodrigues(*v.unbind(-1)) for v in features[..., 3:].unflatten(-1, (NUM_JOINTS - 1, 3)).unbind(-2)]
    lengths = bone_lengths[:, None, :].unbind(-1)
    joints: list = [None] * NUM_JOINTS
    joints[0] = (steps[..., 0], features[..., 1], steps[..., 2])
    for chain in KINEMATIC_CHAINS:
        world = None
        for parent, child in zip(chain[:-1], chain[1:]):
            world = local[child - 1] if world is None else _matmul_entries(world, local[child - 1])
            axis = int(np.argmax(np.abs(RAW_OFFSETS[child])))
            scale = lengths[child] * float(RAW_OFFSETS[child, axis])
            joints[child] = tuple(joints[parent][r] + scale * world[3 * r + axis] for r in range(3))
    return torch.stack([torch.stack(j, -1) for j in joints], -2)


def recipe_config():
    """The trainer's settings of the bundled recipe's last run (every rollout term on)."""
    from posegen.train.trainer import TrainConfig

    return TrainConfig(lambda_contact=10, lambda_free=0.06, free_split=True, lambda_heading=0.1, lambda_ground=0.05,
                       lambda_slide=0.05, lambda_clearance=1.0, lambda_drag=0.3, lambda_lean=30, lambda_stance=0.2)


class SeparateRollouts(torch.nn.Module):
    """A MotionVAE whose training pass runs its rollouts by MotionVAE.rollout after the batch's
    own loop, as the trainer did before they joined its rows: the baseline. loss_terms takes it
    in the model's place, so both rows compute the same loss."""

    def __init__(self, model: MotionVAE):
        super().__init__()
        self.model = model

    def forward(self, features, cond, eps, own_output_mask, detach_feedback=False, eps_take=None,
                rollout_noise=None, rollout_first=None):
        *own_pass, _ = self.model(features, cond, eps, own_output_mask, detach_feedback, eps_take)
        if rollout_noise is None:
            return (*own_pass, None)
        n, take = len(rollout_noise), own_pass[4]
        rolled = self.model.rollout(cond[:n], rollout_noise, rollout_noise[:, 0], None if take is None else take[:n],
                                    rollout_first)
        return (*own_pass, rolled)


def _steps_per_second(model, batch, cfg, repeats: int) -> float:
    from posegen.train.trainer import loss_terms

    loss_terms(model, batch, cfg).total.backward()  # warm-up
    started = time.perf_counter()
    for _ in range(repeats):
        model.zero_grad(set_to_none=True)
        loss_terms(model, batch, cfg).total.backward()
    return repeats / (time.perf_counter() - started)


def _kinematics_per_second(fk, features, lengths, repeats: int) -> float:
    fk(features, lengths).sum().backward()
    started = time.perf_counter()
    for _ in range(repeats):
        fk(features, lengths).pow(2).sum().backward()
    return repeats / (time.perf_counter() - started)


def run(repeats: int = 3) -> list[dict]:
    from posegen.train.trainer import loss_terms

    torch.set_num_threads(1)
    rows = []
    for variant in ("a2m", "full"):
        torch.manual_seed(0)
        cfg = ModelConfig(variant=variant)
        model = MotionVAE(cfg, np.zeros(72), np.ones(72))
        batch = make_batch(cfg)
        fast = _frames_per_second(loss_terms, model, batch, repeats)
        slow = _frames_per_second(reference_loss, model, batch, repeats)
        rows.append({"benchmark": f"train step ({variant}, batch 128 x 60, 1 thread)", "value": fast,
                     "unit": "trained frames/s", "baseline": "per-frame GRUCell loop", "baseline_value": slow,
                     "ratio": fast / slow, "goal": ">= 3x"})
    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=18, num_styles=19, dim_take=8, pose_skip=True)
    model = MotionVAE(cfg, np.zeros(72), np.ones(72))
    recipe = recipe_config()
    batch = (*make_batch(cfg, batch_size=64), torch.randn(64, cfg.dim_take))
    fast = _steps_per_second(model, batch, recipe, 3 * repeats)
    slow = _steps_per_second(SeparateRollouts(model), batch, recipe, 3 * repeats)
    rows.append({"benchmark": "train step, the bundled recipe's loss (ipg, take 8, pose skip, rollouts; 64 x 60, 1 thread)",
                 "value": fast, "unit": "steps/s", "baseline": "the rollouts as a loop of their own",
                 "baseline_value": slow, "ratio": fast / slow, "goal": ">= 1.1x"})
    features, lengths = batch[0].clone().requires_grad_(), batch[3]
    fast = _kinematics_per_second(features_to_joints, features, lengths, 10 * repeats)
    slow = _kinematics_per_second(per_joint_features_to_joints, features, lengths, 10 * repeats)
    rows.append({"benchmark": "forward kinematics, forward and backward (64 x 60 frames, 1 thread)", "value": fast,
                 "unit": "calls/s", "baseline": "the same ops on strided views", "baseline_value": slow, "ratio": fast / slow,
                 "goal": ">= 2x"})
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
