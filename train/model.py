"""The conditional temporal VAE: Action2Motion, plus the paper's initial pose generator (IPG)
and multi-scale GCN decoder, switched by `variant` (a2m, ipg, gcn, full).

Shapes: B batch, T frames, P = 72 features per frame, C condition size, Z latent size.
The condition of frame t is [one-hot action, one-hot style (zeros: any style), t / (T - 1)].
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import torch
from torch import nn

from posegen_core.errors import PoseGenError
from posegen_core.geometry.features import FEATURE_DIM
from posegen_core.geometry.skeleton import EDGES, KINEMATIC_CHAINS, NUM_JOINTS, RAW_OFFSETS
from posegen_core.sampler.generator import GCN_GLOBAL_JOINTS, VARIANTS


def flushing_denormals(fn):
    """Run fn with torch flushing subnormal floats to zero, then restore the default. Weights
    of dead units decay to ~1e-37, and their subnormal products make CPU matmuls many times
    slower."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        torch.set_flush_denormal(True)
        try:
            return fn(*args, **kwargs)
        finally:
            torch.set_flush_denormal(False)
    return wrapper


@dataclasses.dataclass
class ModelConfig:
    variant: str = "full"
    num_actions: int = 10
    num_styles: int = 7
    dim_z: int = 30
    hidden: int = 128
    decoder_layers: int = 2
    gcn_channels: int = 32
    gcn_scales: int = 3
    gcn_layers: int = 3
    gcn_global: bool = False  # GCN head: also a linear path from the decoder state to the root and the
                              # first bone of each kinematic chain (the body's heading); see PoseHead
    dim_take: int = 0         # > 0: a take latent of this size, one draw per sequence read by the decoder
                              # at every step (what makes one take differ from another); see MotionVAE
    pose_skip: bool = False   # the decoder's output moves a learnt per-feature share of the way to its
                              # input, the previous frame; see MotionVAE.decoder_step

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise PoseGenError(f"unknown variant {self.variant!r}; valid: {', '.join(VARIANTS)}")
        if self.gcn_global and not self.uses_gcn:
            raise PoseGenError(f"gcn_global is a path of the GCN decoder head; the {self.variant} variant has none")
        if self.dim_take < 0:
            raise PoseGenError(f"dim_take must be 0 (no take latent) or more, got {self.dim_take}")

    @property
    def uses_ipg(self) -> bool:
        return self.variant in ("ipg", "full")

    @property
    def uses_gcn(self) -> bool:
        return self.variant in ("gcn", "full")

    @property
    def sequence_noise_dim(self) -> int:
        """Size of the per-sequence draws (sample's eps_init): the IPG's Z and the take latent's K."""
        return self.dim_z + self.dim_take

    @property
    def cond_dim(self) -> int:
        return self.num_actions + self.num_styles + 1


def multiscale_adjacency(num_scales: int) -> np.ndarray:
    """(K, 24, 24) normalised k-hop adjacencies of the skeleton (MS-G3D): exactly-k-hop
    neighbours plus self loops, D^-1/2 A D^-1/2; scale 0 is the identity."""
    a = np.zeros((NUM_JOINTS, NUM_JOINTS))
    for p, c in EDGES:
        a[p, c] = a[c, p] = 1.0
    eye = np.eye(NUM_JOINTS)
    reach = [eye]
    power = eye.copy()
    for _ in range(1, num_scales):
        power = np.minimum(power @ (a + eye), 1.0)
        reach.append(power)
    scales = [eye]
    for k in range(1, num_scales):
        ak = reach[k] - reach[k - 1] + eye
        d = 1.0 / np.sqrt(ak.sum(axis=1))
        scales.append(ak * d[:, None] * d[None, :])
    return np.stack(scales)


class GaussianHead(nn.Module):
    """h (..., H) -> mu, logvar (..., Z)."""

    def __init__(self, hidden: int, dim_z: int):
        super().__init__()
        self.mu = nn.Linear(hidden, dim_z)
        self.logvar = nn.Linear(hidden, dim_z)

    def forward(self, h):
        return self.mu(h), self.logvar(h)


class MSGCNLayer(nn.Module):
    """Aggregate over every skeleton scale, concatenate, mix; LayerNorm and ReLU.

    y[b, i] = sum_k A_k[i] @ x[b] @ W_k^T, computed as the mix first, x @ [W_0^T ... W_K-1^T],
    then one matmul with the (24, 24 K) adjacency whose column j K + k holds A_k[:, j]: no
    transposed copies of the activations (twice as fast as aggregating first).
    """

    def __init__(self, adjacency: torch.Tensor, c_in: int, c_out: int):
        super().__init__()
        self.register_buffer("adjacency", adjacency)  # (K, 24, 24)
        self.mix = nn.Linear(adjacency.shape[0] * c_in, c_out)  # input ordered (channel, scale)
        self.norm = nn.LayerNorm(c_out)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # Checkpoints and exports from before 2026-12-14 also hold a derived "adjacency_cat".
        state_dict.pop(prefix + "adjacency_cat", None)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, x):  # (B, 24, C)
        scales, joints, _ = self.adjacency.shape
        w = self.mix.weight  # (C_out, C * K), column c * K + k
        w_by_scale = w.view(w.shape[0], -1, scales).permute(1, 2, 0).reshape(w.shape[1] // scales, -1)  # (C, K * C_out)
        xw = (x @ w_by_scale).view(x.shape[0], joints * scales, -1)  # rows j * K + k
        a_rows = self.adjacency.permute(1, 2, 0).reshape(joints, joints * scales)
        return torch.relu(self.norm(torch.matmul(a_rows, xw) + self.mix.bias))


class PoseHead(nn.Module):
    """Decoder output: GRU state (B, H) -> features (B, 72): root linear, bones pi * tanh.

    The GCN head (the paper's) reads every joint's output off its own graph node. With
    cfg.gcn_global a linear map of the GRU state is added to the node outputs (before the
    tanh) of GCN_GLOBAL_JOINTS: one shared path, as the a2m head has, for the root step and the
    heading that the hips and collars must agree on, which the trained GCN models leave unturned
    (docs/EXPERIMENTS.md, "Why the GCN decoder loses turns"; whether the path mends that is not yet
    measured). It starts at zero: a fresh head then computes the paper's.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        bones = FEATURE_DIM - 3
        if cfg.uses_gcn:
            e = cfg.gcn_channels
            self.fc = nn.Sequential(nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, NUM_JOINTS * e), nn.ReLU())
            adj = torch.tensor(multiscale_adjacency(cfg.gcn_scales), dtype=torch.float32)
            self.gcn = nn.ModuleList(MSGCNLayer(adj, e, e) for _ in range(cfg.gcn_layers))
            bound = 1.0 / math.sqrt(e)
            self.joint_weight = nn.Parameter(torch.empty(NUM_JOINTS, e, 3).uniform_(-bound, bound))
            self.joint_bias = nn.Parameter(torch.zeros(NUM_JOINTS, 3))
            if cfg.gcn_global:
                self.global_out = nn.Linear(cfg.hidden, 3 * len(GCN_GLOBAL_JOINTS))
                nn.init.zeros_(self.global_out.weight)
                nn.init.zeros_(self.global_out.bias)
                self.register_buffer("global_joints", torch.tensor(GCN_GLOBAL_JOINTS), persistent=False)
        else:
            self.out = nn.Linear(cfg.hidden, FEATURE_DIM)
            self.bone_fc = nn.Linear(bones, bones)

    def forward(self, h):
        if self.cfg.uses_gcn:
            x = self.fc(h).view(h.shape[0], NUM_JOINTS, self.cfg.gcn_channels)
            for layer in self.gcn:
                x = layer(x)
            y = torch.einsum("bjc,jcd->bjd", x, self.joint_weight) + self.joint_bias
            if self.cfg.gcn_global:
                y = y.index_add(1, self.global_joints, self.global_out(h).view(h.shape[0], len(GCN_GLOBAL_JOINTS), 3))
            return torch.cat([y[:, 0], math.pi * torch.tanh(y[:, 1:].flatten(1))], dim=1)
        y = self.out(h)
        return torch.cat([y[:, :3], math.pi * torch.tanh(self.bone_fc(torch.tanh(y[:, 3:])))], dim=1)


class MotionVAE(nn.Module):
    """Prior E_pr, posterior E_po, decoder D; with IPG also E_f and D_f.

    With cfg.dim_take > 0 the decoder also reads a take latent at every step: one draw per
    sequence, encoded from the posterior GRU's last state (it has seen the whole window), with a
    standard normal prior. Action2Motion's per-frame latent holds each frame's detail given the
    history, and the history carries the rest, so no draw decides how deep a bow goes or how wide
    a wave swings, and the samples of an action average over its takes (a bow 16 degrees deep
    against the data's 38-64). Added to the bundled model for 800 iterations it raised the
    samples' variety by a quarter to a third but not the bow's depth (docs/EXPERIMENTS.md). A
    model widened from one without the latent (widen_state) makes the same motions at the
    latent's mean (zero). Generation draws takes from the Gaussian fitted to the training windows'
    posterior takes of the action and style asked for (take_mean, take_std; fit_take_prior), and
    "any style" draws one of the action's styles first (style_share, any_styles): the take carries
    the style too, and from the action's one distribution an active wave moved its wrist 1.3 m/s
    where the active windows move it 2.3 (from theirs 2.4)."""

    def __init__(self, cfg: ModelConfig, feature_mean: np.ndarray, feature_std: np.ndarray,
                 feature_active: np.ndarray | None = None):
        """feature_active (72,) bool: the features the decoder predicts; the others (constant in
        the data: twists the swing-only Lie representation never sets) are held at their mean,
        so they are neither learnt nor fed back (normalised, they are exactly 0). None: all."""
        super().__init__()
        self.cfg = cfg
        p, c, h, z = FEATURE_DIM, cfg.cond_dim, cfg.hidden, cfg.dim_z
        self.register_buffer("feature_mean", torch.tensor(feature_mean, dtype=torch.float32))
        self.register_buffer("feature_std", torch.tensor(feature_std, dtype=torch.float32))
        active = np.ones(FEATURE_DIM, bool) if feature_active is None else np.asarray(feature_active, bool)
        self.register_buffer("feature_active", torch.tensor(active))
        self.prior_embed = nn.Linear(p + c, h)
        self.prior_gru = nn.GRUCell(h, h)
        self.prior_head = GaussianHead(h, z)
        self.post_embed = nn.Linear(p + c, h)
        self.post_gru = nn.GRU(h, h, batch_first=True)
        self.post_head = GaussianHead(h, z)
        self.dec_embed = nn.Linear(p + c + z + cfg.dim_take, h)
        if cfg.dim_take:
            self.take_head = GaussianHead(h, cfg.dim_take)
            # What generation draws the take from (fit_take_prior): per action and style (the last
            # column: any style) a Gaussian fitted to its training windows' posterior takes; the
            # KL's prior N(0, I) until it is fitted. style_share: each action's windows' share of
            # each style, from which "any style" draws one (all 0: it keeps the any-style column).
            self.register_buffer("take_mean", torch.zeros(cfg.num_actions, cfg.num_styles + 1, cfg.dim_take))
            self.register_buffer("take_std", torch.ones(cfg.num_actions, cfg.num_styles + 1, cfg.dim_take))
            self.register_buffer("style_share", torch.zeros(cfg.num_actions, cfg.num_styles))
        self.dec_grus = nn.ModuleList(nn.GRUCell(h, h) for _ in range(cfg.decoder_layers))
        self.pose_head = PoseHead(cfg)
        if cfg.pose_skip:  # zero: the model it is added to makes the same motions (decoder_step)
            self.pose_skip = nn.Parameter(torch.zeros(p))
        if cfg.uses_ipg:
            self.init_encoder = nn.Sequential(nn.Linear(p + c, h), nn.ReLU(), GaussianHead(h, z))
            self.init_decoder = nn.Sequential(nn.Linear(z, h), nn.ReLU(), nn.Linear(h, p))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # Take models trained before the take distributions were fitted start from the KL's
        # prior; those fitted per action only use that action's distribution for every style
        # (and draw no style for "any style"). Each monitor step and the export fit them again.
        if self.cfg.dim_take and prefix + "take_head.mu.weight" in state_dict:
            columns = self.cfg.num_styles + 1
            for name, fill in (("take_mean", 0.0), ("take_std", 1.0)):
                value = state_dict.get(prefix + name, torch.full((self.cfg.num_actions, self.cfg.dim_take), fill))
                if value.dim() == 2:
                    state_dict[prefix + name] = value[:, None, :].expand(-1, columns, -1).clone()
            state_dict.setdefault(prefix + "style_share", torch.zeros(self.cfg.num_actions, self.cfg.num_styles))
        if self.cfg.pose_skip:  # weights of a model without the skip start without it
            state_dict.setdefault(prefix + "pose_skip", torch.zeros(FEATURE_DIM))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def normalize(self, features):
        return (features - self.feature_mean) / self.feature_std

    # -- pieces shared by training, the reference loop and sampling
    def split_embed(self, layer: nn.Linear):
        """A Linear over [pose, rest] as (pose weight, rest weight, bias): the pose part is
        applied per step, the rest for all frames at once."""
        return layer.weight[:, :FEATURE_DIM], layer.weight[:, FEATURE_DIM:], layer.bias

    def decoder_step(self, x_embedded, states, prev_norm):
        """One decoder step from its embedded input (B, H) and the normalised previous frame it
        read (B, 72); returns features, new states. With cfg.pose_skip the features move
        pose_skip (72,) of the way from the head's output to that frame (raw units; 1: a copy):
        teacher-forced on the data's own frames, the bundled model without it was 2.7 cm from the
        next frame where holding the previous one is 0.4 cm (raise-up-both-hands), so its legs
        could not hold a take's stance. A share rather than a sum, so that a trained model can
        take it up: added to one, a sum doubles what the head already gives, and 250 steps left
        it at -0.2 to 0.1."""
        new = []
        inp = x_embedded
        for cell, s in zip(self.dec_grus, states):
            inp = cell(inp, s)
            new.append(inp)
        pose = self.pose_head(inp)
        if self.cfg.pose_skip:
            pose = pose + self.pose_skip * (prev_norm * self.feature_std + self.feature_mean - pose)
        return torch.where(self.feature_active, pose, self.feature_mean), new

    def feedback(self, out, truth_norm, own_output, detach: bool):
        """The next step's normalised input: the model's own output where own_output (B, 1),
        else the ground truth. Not detached, the loss reaches earlier frames through it."""
        own = self.normalize(out.detach() if detach else out)
        return torch.where(own_output, own, truth_norm)

    def initial_pose(self, first_frame_norm, cond0, eps):
        """IPG training: (mu_f, logvar_f, z_f, p'_0) from the first frame."""
        mu, logvar = self.init_encoder(torch.cat([first_frame_norm, cond0], dim=1))
        z_f = mu + torch.exp(0.5 * logvar) * eps
        return mu, logvar, z_f, self.init_decoder(z_f)

    def encode(self, features, cond):
        """The posterior GRU over whole windows: features (B, T, 72), cond (B, T, C) ->
        (normalised features (B, T, 72), its states (B, T, H)); the take latent's posterior is
        read from the last state."""
        xn = self.normalize(features)
        post_h, _ = self.post_gru(self.post_embed(torch.cat([xn, cond], dim=2)))
        return xn, post_h

    def forward(self, features, cond, eps, own_output_mask, detach_feedback: bool = False, eps_take=None,
                rollout_noise=None, rollout_first=None):
        """Training pass.

        features (B, T, 72) ground truth, cond (B, T, C), eps (B, T, Z) standard normal,
        own_output_mask (B, T) bool: feed the model's own previous output at step t
        (detached from the graph if detach_feedback); eps_take (B, K) standard normal for the
        take latent (cfg.dim_take = K > 0; None: its posterior mean).
        rollout_noise (N, T, Z), N <= B: also run the first N windows freely, as rollout() with
        their condition, their posterior take and this noise (its first frame the IPG's draw),
        rollout_first (N, 72) as rollout's `first`: their rows join the batch's own in one loop
        (a second loop of their own was a quarter of the training step).
        Returns predicted features (B, T, 72), the prior KL summed over frames, the IPG's KL L_f,
        the take latent's KL (scalars, / B; 0 without the part), the take latent drawn from its
        posterior (B, K; None without one) and the rollouts' features (N, T, 72; None without
        rollout_noise).
        """
        bsz, frames, _ = features.shape
        dim_z = self.cfg.dim_z
        xn, post_h = self.encode(features, cond)
        mu_q, logvar_q = self.post_head(post_h)
        z = mu_q + torch.exp(0.5 * logvar_q) * eps
        take, kl_take = None, features.new_zeros(())
        if self.cfg.dim_take:
            mu_t, logvar_t = self.take_head(post_h[:, -1])
            take = mu_t if eps_take is None else mu_t + torch.exp(0.5 * logvar_t) * eps_take
            kl_take = (-0.5 * (1 + logvar_t - mu_t.pow(2) - logvar_t.exp())).sum() / bsz
            z = torch.cat([z, take[:, None].expand(-1, frames, -1)], dim=2)
        n = 0 if rollout_noise is None else rollout_noise.shape[0]
        if rollout_first is not None and not n:
            raise ValueError("rollout_first needs rollout_noise: the first frames of which rollouts?")
        wp_pose, wp_rest, bp = self.split_embed(self.prior_embed)
        wd_pose, wd_rest, bd = self.split_embed(self.dec_embed)
        # Per-frame views by unbind: indexing [:, t] would build a full-size zero gradient
        # for each frame in the backward pass (quadratic in T).
        prior_static = torch.addmm(bp, cond.flatten(0, 1), wp_rest.t()).view(bsz, frames, -1).unbind(1)
        kl_f = features.new_zeros(())
        start = 0
        # The rows of the batch's windows, then the rollouts' (their prior state without gradients,
        # as in rollout(), so that a loss on them cannot buy calm by shrinking the prior's noise).
        prev = xn.new_zeros(bsz + n, FEATURE_DIM)
        h_prior = xn.new_zeros(bsz + n, self.cfg.hidden)
        states = [xn.new_zeros(bsz + n, self.cfg.hidden) for _ in self.dec_grus]
        outputs, rolled = [], []

        def both(mine, free):
            return mine if not n else torch.cat([mine, free])

        def step_outputs(out, t):
            """One step's output split into the windows' (fed back as the mask says) and the
            rollouts' (fed their own); returns the next step's input."""
            mine = out[:bsz] if n else out
            outputs.append(mine)
            fed = self.feedback(mine, xn[:, t], own_output_mask[:, t:t + 1], detach_feedback)
            if not n:
                return fed
            free = rollout_first if t == 0 and rollout_first is not None else out[bsz:]
            rolled.append(free)
            return torch.cat([fed, self.normalize(free)])

        if self.cfg.uses_ipg:
            mu_f, logvar_f, z_f, prev_mine = self.initial_pose(xn[:, 0], cond[:, 0], eps[:, 0])
            kl_f = (-0.5 * (1 + logvar_f - mu_f.pow(2) - logvar_f.exp())).sum() / bsz
            prev = both(prev_mine, self.init_decoder(rollout_noise[:, 0]) if n else None)
            rows = torch.cat([prev, both(cond[:, 0], cond[:n, 0]), both(z_f, rollout_noise[:, 0] if n else None),
                              both(z[:, 0, dim_z:], z[:n, 0, dim_z:])], 1)
            out, states = self.decoder_step(torch.addmm(bd, rows, self.dec_embed.weight.t()), states, prev)
            prev = step_outputs(out, 0)
            start = 1
        dec_static = torch.addmm(bd, torch.cat([cond, z], dim=2).flatten(0, 1), wd_rest.t()).view(bsz, frames, -1).unbind(1)
        mu_ps, logvar_ps = [], []
        for t in range(start, frames):
            h_prior = self.prior_gru(torch.addmm(both(prior_static[t], prior_static[t][:n]), prev, wp_pose.t()), h_prior)
            mu_p, logvar_p = self.prior_head(h_prior)
            mu_ps.append(mu_p[:bsz] if n else mu_p)
            logvar_ps.append(logvar_p[:bsz] if n else logvar_p)
            dec_in = dec_static[t]
            if n:
                z_free = mu_p[bsz:].detach() + torch.exp(0.5 * logvar_p[bsz:].detach()) * rollout_noise[:, t]
                free_in = torch.addmm(bd, torch.cat([cond[:n, t], z_free, z[:n, t, dim_z:]], 1), wd_rest.t())
                dec_in = torch.cat([dec_in, free_in])
                h_prior = torch.cat([h_prior[:bsz], h_prior[bsz:].detach()])
            out, states = self.decoder_step(torch.addmm(dec_in, prev, wd_pose.t()), states, prev)
            prev = step_outputs(out, t)
        mu_p, logvar_p = torch.stack(mu_ps, 1), torch.stack(logvar_ps, 1)
        kl = gaussian_kl(mu_q[:, start:], logvar_q[:, start:], mu_p, logvar_p).sum() / bsz
        return torch.stack(outputs, 1), kl, kl_f, kl_take, take, torch.stack(rolled, 1) if n else None

    @torch.no_grad()
    def sample(self, cond, eps, eps_init=None):
        """Generation: cond (B, T, C), eps (B, T, Z) prior noise, eps_init (B, Z + K): the
        per-sequence draws (None: their means, zeros), the IPG's (first Z) and the take
        latent's (last K, standard normal: the take is take_mean + take_std * draw of the first
        frame's action and style, take_for).
        Returns features (B, T, 72)."""
        return self.rollout(cond, eps, eps_init)

    def take_for(self, cond0, draw=None):
        """The take latent of each sequence: cond0 (B, C) its first frame's condition, draw (B, K)
        standard normal (None: the mean) -> (B, K) take_mean + take_std * draw of its action and
        style (the any-style column where the style vector is zero; a mix of actions or styles
        mixes their distributions)."""
        actions, styles = self.cfg.num_actions, self.cfg.num_styles
        action, style = cond0[:, :actions], cond0[:, actions:actions + styles]
        weight = action[:, :, None] * torch.cat([style, 1.0 - style.sum(1, keepdim=True)], 1)[:, None, :]  # (B, A, S+1)
        take = torch.einsum("bas,ask->bk", weight, self.take_mean)
        if draw is not None:
            take = take + torch.einsum("bas,ask->bk", weight, self.take_std) * draw
        return take

    def any_styles(self, actions: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """(N,) action indices -> (N,) style indices for samples of any style: for a take model,
        drawn in the shares of each action's training windows' styles (style_share), -1 (the
        zero style vector) in the share of its windows without a style label (all of it where
        no shares are fitted); else -1."""
        none = torch.full_like(actions, -1)
        if not self.cfg.dim_take or not self.cfg.num_styles:
            return none
        share = self.get_buffer("style_share")[actions]
        weights = torch.cat([share, (1.0 - share.sum(1, keepdim=True)).clamp(min=0.0)], 1)
        drawn = torch.multinomial(weights, 1, generator=generator)[:, 0]
        return torch.where(drawn < self.cfg.num_styles, drawn, none)

    def rollout(self, cond, eps, eps_init=None, take=None, first=None):
        """Free running as at generation (each step fed the last output, z from the prior), with
        gradients through the decoder: cond (B, T, C), eps (B, T, Z), eps_init (B, Z + K) as for
        sample; take (B, K): the take latent to use in place of eps_init's draw from its prior
        (a training window's posterior draw, so that the rollout is held to that window); first
        (B, 72): a first frame that replaces step 0's output and is read by step 1, as the
        numpy sampler starts from a given pose.
        The prior is run without gradients, so that a loss on the rollout teaches the
        decoder what to make of the prior's noise and cannot buy calm by shrinking the noise.
        Training runs its rollouts as rows of forward's own loop (rollout_noise), which must
        compute what this does (tests/test_training.py holds the two together).
        Returns features (B, T, 72)."""
        bsz, frames, _ = cond.shape
        dim_z = self.cfg.dim_z
        if self.cfg.dim_take and take is None:
            take = self.take_for(cond[:, 0], None if eps_init is None else eps_init[:, dim_z:])
        extra = [take] if self.cfg.dim_take else []
        prev = cond.new_zeros(bsz, FEATURE_DIM)
        h_prior = cond.new_zeros(bsz, self.cfg.hidden)
        states = [cond.new_zeros(bsz, self.cfg.hidden) for _ in self.dec_grus]
        outputs = []
        for t in range(frames):
            if t == 0 and self.cfg.uses_ipg:  # without eps_init the IPG's mean, as the numpy sampler
                z = cond.new_zeros(bsz, dim_z) if eps_init is None else eps_init[:, :dim_z]
                prev = self.init_decoder(z)
            else:
                with torch.no_grad():
                    h_prior = self.prior_gru(self.prior_embed(torch.cat([prev, cond[:, t]], 1)), h_prior)
                    mu, logvar = self.prior_head(h_prior)
                z = mu + torch.exp(0.5 * logvar) * eps[:, t]
            out, states = self.decoder_step(self.dec_embed(torch.cat([prev, cond[:, t], z, *extra], 1)), states, prev)
            if t == 0 and first is not None:
                out = first
            outputs.append(out)
            prev = self.normalize(out)
        return torch.stack(outputs, 1)


@torch.no_grad()
def fit_take_prior(model: MotionVAE, features: torch.Tensor, cond: torch.Tensor, batch: int = 512) -> None:
    """Set the distributions generation draws takes from to the Gaussians of the posterior takes
    of these windows, features (N, T, 72), cond (N, T, C): per action and style (take_mean,
    take_std[a, s]) and per action over all its styles (the any-style column, [a, -1]); per
    dimension the mean of their means, and the spread of their means and their own variances
    together. An action's style without windows gets the action's any-style Gaussian, an action
    without windows keeps its rows. style_share[a]: the action's windows' share of each style.
    With the KL weighted at 1e-3 the posterior takes spread less than the KL's prior N(0, I), and
    they carry the action and the style too: from one Gaussian for all actions, a right turn
    trained from scratch turned -6 degrees in 3 s, from its own -71 (the data's -84); from one per
    action, an active wave's wrist moved 1.3 m/s, from its style's 2.4 (the data's 2.3)."""
    means, variances = [], []
    for s in range(0, len(features), batch):
        _, post_h = model.encode(features[s:s + batch], cond[s:s + batch])
        mu, logvar = model.take_head(post_h[:, -1])
        means.append(mu)
        variances.append(logvar.exp())
    mu, var = torch.cat(means), torch.cat(variances)
    actions, styles = model.cfg.num_actions, model.cfg.num_styles
    action = cond[:, 0, :actions].argmax(1)
    style_vector = cond[:, 0, actions:actions + styles]
    style = torch.where(style_vector.sum(1) > 0, style_vector.argmax(1), -1) if styles else torch.full_like(action, -1)
    take_mean, take_std, share = (model.get_buffer(n) for n in ("take_mean", "take_std", "style_share"))

    def gaussian(rows):
        return mu[rows].mean(0), (var[rows].mean(0) + mu[rows].var(0, unbiased=False)).sqrt()

    for a in action.unique().tolist():
        mine = action == a
        take_mean[a], take_std[a] = gaussian(mine)  # every column, the any-style one and the styles without windows
        share[a] = 0.0
        for s in style[mine].unique().tolist():
            if s >= 0:
                rows = mine & (style == s)
                take_mean[a, s], take_std[a, s] = gaussian(rows)
                share[a, s] = rows.sum() / mine.sum()


def widen_state(state: dict, model: MotionVAE) -> dict:
    """A state dict of a model without a take latent, widened for `model` (the same model with
    cfg.dim_take > 0): the decoder's take inputs and the take encoder as `model` initialised them,
    the rest as it was, so that the model makes the same motions at the take's mean (zero). Not
    zero weights: at zero the take stays unused (its decoder weights and its encoder's gradient
    are each other's factors; 800 iterations left its KL at 0.07-0.4 nats)."""
    own = model.state_dict()
    dim_take = model.cfg.dim_take
    wide = dict(state)
    weight = state["dec_embed.weight"]
    if weight.shape[1] + dim_take != own["dec_embed.weight"].shape[1]:
        raise PoseGenError(f"cannot widen a decoder input of {weight.shape[1]} for a take latent of {dim_take}")
    # (its rows those of the state: a run that also adds hidden units widens them next, widen_hidden)
    wide["dec_embed.weight"] = torch.cat([weight, own["dec_embed.weight"][:len(weight), -dim_take:]], dim=1)
    wide.update({k: v for k, v in own.items() if k.startswith(("take_head.", "take_mean", "take_std", "style_share"))})
    return wide


def widen_hidden(state: dict, model: MotionVAE) -> dict:
    """A state dict of a model with fewer hidden units (cfg.hidden), widened for `model` (the same
    model with more): each old weight in its place, the new units' incoming weights and biases as
    `model` initialised them and every weight that reads a new unit zero, so that the widened
    model makes the same motions and its new units join as the loss finds a use for them (the
    weights out of them learn from their first step: their gradient is the new units' activity).
    Gate-stacked rows (a GRU's 3 H) are widened per gate."""
    old_h = int(state["dec_grus.0.weight_hh"].shape[1])
    new_h = model.cfg.hidden
    if old_h > new_h:
        raise PoseGenError(f"cannot narrow a model of {old_h} hidden units to {new_h}")

    def old_positions(old_size: int, size: int) -> torch.Tensor | slice:
        if old_size == size:
            return slice(None)
        if size == 3 * new_h:  # gate blocks (r, z, n) of a GRU's rows
            return torch.cat([torch.arange(g * new_h, g * new_h + old_h) for g in range(3)])
        return slice(0, old_h)

    wide = {}
    for name, own in model.state_dict().items():
        old = state[name]
        if old.shape == own.shape:
            wide[name] = old
            continue
        out = own.clone()
        if out.dim() == 2:
            if old.shape[1] != out.shape[1]:
                out[:, old_h:] = 0.0  # nothing reads a new unit yet
            out[old_positions(old.shape[0], out.shape[0]), :old.shape[1]] = old
        else:
            out[old_positions(old.shape[0], out.shape[0])] = old
        wide[name] = out
    return wide


def gaussian_kl(mu_q, logvar_q, mu_p, logvar_p):
    """KL(N(mu_q, var_q) || N(mu_p, var_p)) per element."""
    return 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p).pow(2)) / logvar_p.exp() - 1.0)


def make_condition(action, style, frames: int, cfg: ModelConfig):
    """action (B,) long, style (B,) long (-1: none) -> cond (B, T, C)."""
    bsz = action.shape[0]
    onehot_a = torch.nn.functional.one_hot(action, cfg.num_actions).float()
    onehot_s = torch.zeros(bsz, cfg.num_styles)
    has = style >= 0
    if has.any():  # one_hot of an empty tensor fails when there are no styles
        onehot_s[has] = torch.nn.functional.one_hot(style[has], cfg.num_styles).float()
    t = torch.arange(frames, dtype=torch.float32) / max(frames - 1, 1)
    labels = torch.cat([onehot_a, onehot_s], 1)
    return torch.cat([labels[:, None, :].expand(bsz, frames, -1), t[None, :, None].expand(bsz, frames, 1)], 2)


def _rodrigues(x, y, z):
    """so(3) exp of the vectors with components x, y, z (each (...,)) as the 9 entries
    (row-major) of the matrices, each (...,).

    R = I + a K + b (v v^T - |v|^2 I). Tiny 3x3 matrices are slow as tensors on CPU, so
    forward kinematics works on separate entries: a few thousand cheap element-wise ops
    instead of batched matmuls.
    """
    t2 = x * x + y * y + z * z
    small = t2 < 1e-8
    theta = torch.sqrt(t2 + 1e-12)
    a = torch.where(small, 1 - t2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - t2 / 24, (1 - torch.cos(theta)) / (t2 + 1e-12))
    c = 1 - b * t2
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return (c + b * x * x, bxy - a * z, bxz + a * y,
            bxy + a * z, c + b * y * y, byz - a * x,
            bxz - a * y, byz + a * x, c + b * z * z)


def _matmul_entries(m, n):
    """Product of two matrices given as 9-tuples of row-major entries."""
    return tuple(m[3 * i] * n[j] + m[3 * i + 1] * n[3 + j] + m[3 * i + 2] * n[6 + j] for i in range(3) for j in range(3))


def features_to_joints(features, bone_lengths):
    """Torch FK: features (B, T, 72), bone_lengths (B, 24) -> joints (B, T, 24, 3). Training's
    copy of posegen_core.geometry.lie.lie_to_joints (which calls the numpy forward kinematics,
    geometry/kinematics.py): the loss needs its gradients. The components come first (as
    posegen_core's rows), so that each op works on many joints' or a matrix's entries at once:
    the rotations of all 23 joints in one pass, a joint's world matrix and position each as one
    tensor (a joint and an entry at a time, the same arithmetic ran 1.7x slower forward and
    backward: `make bench BENCH=train_step`)."""
    steps = torch.cumsum(features[..., :3], dim=-2)
    rotations = features[..., 3:].unflatten(-1, (NUM_JOINTS - 1, 3)).permute(3, 2, 0, 1).contiguous()  # (3, 23, B, T)
    local = torch.stack(_rodrigues(*rotations)).unbind(1)  # 23 x (9, B, T): joint j at j - 1
    lengths = bone_lengths.t()[:, :, None]  # (24, B, 1)
    joints: list = [None] * NUM_JOINTS
    joints[0] = torch.stack([steps[..., 0], features[..., 1], steps[..., 2]])  # (3, B, T)
    for chain in KINEMATIC_CHAINS:
        world = None
        for parent, child in zip(chain[:-1], chain[1:]):
            mine = local[child - 1]
            world = mine if world is None else torch.stack(_matmul_entries(world.unbind(0), mine.unbind(0)))
            # child = parent + world @ (length * raw offset); raw offsets are signed unit axes.
            axis = int(np.argmax(np.abs(RAW_OFFSETS[child])))
            joints[child] = joints[parent] + lengths[child] * float(RAW_OFFSETS[child, axis]) * world[axis::3]
    return torch.stack(joints).permute(2, 3, 0, 1)  # (24, 3, B, T) -> (B, T, 24, 3)


@torch.no_grad()
def sample_joints(model: MotionVAE, labels: np.ndarray, frames: int, bone_lengths: np.ndarray, g: torch.Generator,
                  batch: int = 1000) -> np.ndarray:
    """(N,) action indices -> (N, T, 24, 3) joints sampled with any style (MotionVAE.any_styles),
    the noise drawn from g batch by batch (`posegen eval` and the monitor's FID)."""
    out = []
    for s in range(0, len(labels), batch):
        a = torch.from_numpy(labels[s:s + batch])
        cond = make_condition(a, model.any_styles(a, g), frames, model.cfg)
        eps = torch.randn(len(a), frames, model.cfg.dim_z, generator=g)
        eps_init = torch.randn(len(a), model.cfg.sequence_noise_dim, generator=g)
        feats = model.sample(cond, eps, eps_init)
        out.append(features_to_joints(feats, torch.from_numpy(bone_lengths).float().expand(len(a), -1)).numpy())
    return np.concatenate(out)
