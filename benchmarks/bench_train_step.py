"""Training step: the batched pass of train/model.py against a plain per-frame loop.

Baseline: the same model, loss and batch, stepped one frame at a time the straightforward
way (posterior GRU frame by frame, forward kinematics and MSE per frame). Both run forward
and backward in this process; the figure is trained frames per second.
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
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
