"""The numpy sampler: runs weights exported by train/export.py with no torch.

A model is a folder (or a .json card path) holding `card.json` (labels, fps, variant, sizes,
training data and licence, the training command, evaluation figures, the weights' sha256)
and `weights.npz` (the prior, decoder and initial pose generator, normalisation statistics
and the rest skeleton). `Generator.load()` with no path loads the bundled default model.
"""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..errors import PoseGenError
from ..geometry.features import FEATURE_DIM, features_to_lie
from ..geometry.skeleton import KINEMATIC_CHAINS, NUM_JOINTS
from ..motion.motion import Motion, drawn_style_metadata
from .nn import ModelFileError, NamedWeights, load_card_and_weights

DEFAULT_MODEL_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "models", "default")
CARD_NAME, WEIGHTS_NAME = "card.json", "weights.npz"
FORMAT_VERSION = 1
MAX_FRAMES = 10000
# count x frames of one call: about 1.5 kB per generated frame (features and the Motion's
# arrays), so the cap keeps a call under ~1.5 GB.
MAX_TOTAL_FRAMES = 1_000_000
VARIANTS = ("a2m", "ipg", "gcn", "full")
# The joints a GCN head's optional global path (card model.gcn_global) writes: the root's step and
# height (joint 0) and the first bone of each kinematic chain (1, 2, 3, 13, 14), an absolute world
# rotation that carries the body's heading (the bones below hold swings relative to it).
GCN_GLOBAL_JOINTS: tuple[int, ...] = (0,) + tuple(sorted({chain[1] for chain in KINEMATIC_CHAINS}))
# Batches of at least this many sequences per core are split over the cores (see sample_features).
SPLIT_ROWS = 64
# A given first pose (sample_features' first_pose) has its features held within this many
# standard deviations of the data's.
FIRST_POSE_SPREAD = 4.0
# The random stream (beside a call's seed) from which any_styles draws styles.
STYLE_DRAW_STREAM = 1

try:  # optional: absent in Blender's Python, where batches are small
    from threadpoolctl import threadpool_limits
except ImportError:
    threadpool_limits = None


class GenerationError(PoseGenError):
    """Bad generation arguments (unknown action or style, bad frame count, ...)."""


def check_card(card: dict, path: str) -> None:
    """A model card's fields have the types and values the sampler needs; ModelFileError
    naming the field otherwise."""
    def bad(field: str, want: str):
        return ModelFileError(f"{path}: card field {field} must be {want}, got {_field(card, field)!r}")

    def positive_int(v) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v > 0

    version = card.get("format_version")
    if not (isinstance(version, int) and not isinstance(version, bool)):
        raise bad("format_version", f"the integer {FORMAT_VERSION}")
    if version != FORMAT_VERSION:
        raise ModelFileError(f"{path}: format_version {version}; this PoseGen reads format_version {FORMAT_VERSION} "
                             "(a model made by another PoseGen version)")
    model = card.get("model")
    if not isinstance(model, dict):
        raise bad("model", "an object (variant, dim_z, hidden, ...)")
    if model.get("variant") not in VARIANTS:
        raise bad("model.variant", f"one of {', '.join(VARIANTS)}")
    needed = ["dim_z", "hidden", "decoder_layers"] + (["gcn_channels", "gcn_layers"] if model["variant"] in ("gcn", "full") else [])
    for key in needed:
        if not positive_int(model.get(key)):
            raise bad(f"model.{key}", "a positive integer")
    dim_take = model.get("dim_take", 0)
    if not (isinstance(dim_take, int) and not isinstance(dim_take, bool) and dim_take >= 0):
        raise bad("model.dim_take", "an integer >= 0 (the take latent's size; 0 or absent: none)")
    if not isinstance(model.get("pose_skip", False), bool):
        raise bad("model.pose_skip", "true or false (the decoder moves a learnt share of the way to the previous frame)")
    if not isinstance(model.get("gcn_global", False), bool) or (model.get("gcn_global") and model["variant"] not in ("gcn", "full")):
        raise bad("model.gcn_global", "true or false (true only for the gcn and full variants)")
    for key in ("actions", "styles"):
        value = card.get(key)
        if not (isinstance(value, list) and all(isinstance(a, str) for a in value)) or (key == "actions" and not value):
            raise bad(key, "a list of names" + (" (at least one)" if key == "actions" else ""))
    fps = card.get("fps")
    if not (isinstance(fps, (int, float)) and not isinstance(fps, bool) and np.isfinite(fps) and fps > 0):
        raise bad("fps", "a positive number")
    if not positive_int(card.get("frames")):
        raise bad("frames", "a positive integer")


def _field(card: dict, dotted: str) -> object:
    value: object = card
    for part in dotted.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    return value


class Generator:
    """Samples Motions for an action (and optionally a style) from a trained model."""

    max_total_frames = MAX_TOTAL_FRAMES  # sequences x frames one sample call takes

    def __init__(self, card: dict, weights: dict[str, np.ndarray], path: str = "<memory>"):
        check_card(card, path)
        self.card = card
        self.path = path
        self.w = NamedWeights(weights, path)
        cfg = card["model"]
        self.variant: str = cfg["variant"]
        self.dim_z: int = int(cfg["dim_z"])
        self.hidden: int = int(cfg["hidden"])
        self.decoder_layers: int = int(cfg["decoder_layers"])
        self.gcn_channels: int = int(cfg.get("gcn_channels", 0))
        self.gcn_layers: int = int(cfg.get("gcn_layers", 0))
        # Models exported before 2026-12-18 have no global path (nor the card field).
        self.gcn_global: bool = bool(cfg.get("gcn_global", False))
        # The take latent (one draw per sequence, read by the decoder at every step); models
        # exported before 2026-12-19 have none.
        self.dim_take: int = int(cfg.get("dim_take", 0))
        # The decoder's output moves pose_skip (72,) of the way to the previous frame
        # (train.model.MotionVAE.decoder_step); models exported before 2026-12-24 have none.
        self.pose_skip: bool = bool(cfg.get("pose_skip", False))
        self.actions: tuple[str, ...] = tuple(card["actions"])
        self.styles: tuple[str, ...] = tuple(card["styles"])
        self.fps: float = float(card["fps"])
        self.trained_frames: int = int(card["frames"])
        self.uses_ipg = self.variant in ("ipg", "full")
        self.uses_gcn = self.variant in ("gcn", "full")
        self.feature_mean = self.w["feature_mean"]
        self.feature_std = self.w["feature_std"]
        # Features the decoder does not predict (constant in the training data) are held at
        # their mean; models exported before 2026-12-15 predict all of them.
        active = weights.get("feature_active")
        self.fixed_features = np.flatnonzero(active < 0.5) if active is not None else np.zeros(0, np.int64)
        self.rest_offsets = self.w["rest_offsets"].astype(np.float64)
        if self.dim_take and weights["take_mean"].ndim == 2:
            self._widen_take_per_style()
        self._check_shapes()
        self._pose_skip = self.w["pose_skip"][:, None] if self.pose_skip else None  # (72, 1), feature-major
        self._gcn = [self._gcn_layer(i) for i in range(self.gcn_layers)] if self.uses_gcn else []
        self._prior_cell = self.w.gru("prior_gru")
        self._dec_cells = [self.w.gru(f"dec_grus.{i}") for i in range(self.decoder_layers)]
        # Each frame's inputs are one feature-major buffer (_sample_part): the last pose (72),
        # the condition (C), a one (the bias), the take latent (K) and z (Z). The prior's input
        # gates are one product with its first rows, the first decoder GRU's with all of them.
        prior, dec = self._input_gates("prior_embed", "prior_gru"), self._input_gates("dec_embed", "dec_grus.0")
        assert prior["rest"] is None and dec["rest"] is not None  # only the decoder reads z and the take
        self._prior_input_weights = np.concatenate([prior["pose"], prior["cond"], prior["bias"]], axis=1)
        self._dec_input_weights = np.concatenate(
            [dec["pose"], dec["cond"], dec["bias"], dec["rest"][:, self.dim_z:], dec["rest"][:, :self.dim_z]], axis=1)
        # The prior's mu and log variance heads as one (2Z, H) product; the log variance
        # weights halved, so that exp gives the standard deviation.
        self._prior_head = (
            np.concatenate([self.w["prior_head.mu.weight"], 0.5 * self.w["prior_head.logvar.weight"]]),
            np.concatenate([self.w["prior_head.mu.bias"], 0.5 * self.w["prior_head.logvar.bias"]])[:, None])

    def _widen_take_per_style(self) -> None:
        """Take models exported before the per-style fit (2026-12-18) carry one take distribution per action: it
        serves every style of the action, and any style draws none (the zero style vector)."""
        arrays = dict(self.w.arrays)
        for name in ("take_mean", "take_std"):
            arrays[name] = np.repeat(arrays[name][:, None, :], len(self.styles) + 1, axis=1)
        arrays.setdefault("style_share", np.zeros((len(self.actions), len(self.styles)), np.float32))
        self.w.arrays = arrays

    def _gcn_layer(self, i: int) -> dict[str, np.ndarray | None]:
        """Layer i of the GCN for joint-major activations (24, B, C), as
        y = x @ W_0 + sum_k (A_k @ x) @ W_k for the scales k > 0: the identity scale 0 needs no
        product over the joints, the others are one product with the stacked adjacency
        (24 (K-1), 24), then one per scale over the channels (weights (C, C_out)), no copies.
        LayerNorm's mean over the output channels is linear in y, so the weights and bias come
        centred over them and y leaves the products with mean zero."""
        pre = f"pose_head.gcn.{i}"
        adjacency, weight = self.w[pre + ".adjacency"], self.w[pre + ".mix.weight"]
        scales, joints, _ = adjacency.shape
        by_scale = weight.reshape(weight.shape[0], -1, scales).transpose(2, 1, 0)  # (K, C, C_out)
        by_scale = by_scale - by_scale.mean(axis=2, keepdims=True)
        bias = self.w[pre + ".mix.bias"]
        first = 1 if np.array_equal(adjacency[0], np.eye(joints, dtype=adjacency.dtype)) else 0
        return {"self_weight": np.ascontiguousarray(by_scale[0]) if first else None,
                "adjacency": np.ascontiguousarray(adjacency[first:].reshape(-1, joints)),
                "weight": np.ascontiguousarray(by_scale[first:]), "bias": bias - bias.mean(),
                "norm_weight": self.w[pre + ".norm.weight"], "norm_bias": self.w[pre + ".norm.bias"]}

    # ------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> Generator:
        """Load a model folder or card; None loads the bundled default model."""
        path = os.fspath(path) if path is not None else DEFAULT_MODEL_DIR
        card_path = path if path.endswith(".json") else os.path.join(path, CARD_NAME)
        folder = os.path.dirname(card_path)
        weights_path = os.path.join(folder, WEIGHTS_NAME)
        card, weights = load_card_and_weights(card_path, weights_path, ("format_version", "model", "actions", "styles", "fps", "frames"))
        check_card(card, card_path)
        return cls(card, weights, card_path)

    def _check_shapes(self) -> None:
        """Every array the sampler reads has the shape the card implies and finite values."""
        p, h, z = FEATURE_DIM, self.hidden, self.dim_z
        c = len(self.actions) + len(self.styles) + 1

        def linear(name: str, n_in: int, n_out: int) -> dict:
            return {f"{name}.weight": (n_out, n_in), f"{name}.bias": (n_out,)}

        def gru(name: str, n_in: int) -> dict:
            return {f"{name}.weight_ih": (3 * h, n_in), f"{name}.weight_hh": (3 * h, h),
                    f"{name}.bias_ih": (3 * h,), f"{name}.bias_hh": (3 * h,)}

        want = {"feature_mean": (p,), "feature_std": (p,), "rest_offsets": (NUM_JOINTS, 3),
                **linear("prior_embed", p + c, h), **gru("prior_gru", h), **linear("prior_head.mu", h, z),
                **linear("prior_head.logvar", h, z), **linear("dec_embed", p + c + z + self.dim_take, h)}
        if self.pose_skip:
            want["pose_skip"] = (p,)
        if self.dim_take:
            takes = (len(self.actions), len(self.styles) + 1, self.dim_take)  # per action and style, the last: any style
            want.update({"take_mean": takes, "take_std": takes, "style_share": (len(self.actions), len(self.styles))})
        for i in range(self.decoder_layers):
            want.update(gru(f"dec_grus.{i}", h))
        if "feature_active" in self.w.arrays:
            want["feature_active"] = (p,)
        if self.uses_ipg:
            want.update({**linear("init_decoder.0", z, h), **linear("init_decoder.2", h, p)})
        if self.uses_gcn:
            e = self.gcn_channels
            want.update({**linear("pose_head.fc.0", h, h), **linear("pose_head.fc.2", h, NUM_JOINTS * e),
                         "pose_head.joint_weight": (NUM_JOINTS, e, 3), "pose_head.joint_bias": (NUM_JOINTS, 3)})
            for i in range(self.gcn_layers):
                pre = f"pose_head.gcn.{i}"
                scales = self.w[pre + ".adjacency"].shape[0] if self.w[pre + ".adjacency"].ndim == 3 else -1
                want.update({pre + ".adjacency": (scales, NUM_JOINTS, NUM_JOINTS), **linear(pre + ".mix", scales * e, e),
                             pre + ".norm.weight": (e,), pre + ".norm.bias": (e,)})
            if self.gcn_global:
                want.update(linear("pose_head.global_out", h, 3 * len(GCN_GLOBAL_JOINTS)))
        else:
            want.update({**linear("pose_head.out", h, p), **linear("pose_head.bone_fc", p - 3, p - 3)})
        for name, shape in want.items():
            got = self.w[name].shape
            if got != shape:
                raise ModelFileError(f"{self.path}: {name} has shape {got}, the card implies {shape}")
            if not np.isfinite(self.w[name]).all():
                raise ModelFileError(f"{self.path}: {name} holds non-finite values (a diverged or corrupt model)")

    # ------------------------------------------------------------ labels
    def _action_vector(self, action: str) -> np.ndarray:
        if action not in self.actions:
            raise GenerationError(f"unknown action {action!r}; valid actions: {', '.join(self.actions)}")
        v = np.zeros(len(self.actions), np.float32)
        v[self.actions.index(action)] = 1.0
        return v

    def _style_vector(self, style: str | None) -> np.ndarray:
        v = np.zeros(len(self.styles), np.float32)
        if style is None:
            return v
        if style not in self.styles:
            valid = ", ".join(self.styles) if self.styles else "none (this model has no styles)"
            raise GenerationError(f"unknown style {style!r}; valid styles: {valid}")
        v[self.styles.index(style)] = 1.0
        return v

    def any_styles(self, action: str | Sequence[str], n: int, seed: int = 0) -> list[str | None]:
        """The styles of n samples of `action` in any style (several actions: styles all of them
        have, for one motion through them). For a take model, drawn (from `seed`) in the shares
        of the action's training windows (their product over several actions), None in the share
        of its windows without a style label, because its takes carry the style: from the
        action's one take distribution an active wave moved its wrist 1.3 m/s where the active
        windows move it 2.3 (from theirs 2.4), and with the zero style vector and the active
        takes 0.9 (the decoder reads the label as much as the take). Otherwise None: the model's
        own any-style condition (the zero style vector it was trained on)."""
        actions = [action] if isinstance(action, str) else list(action)
        for a in actions:
            self._action_vector(a)  # an unknown action is refused with the valid ones
        rows = [self.w["style_share"][self.actions.index(a)] for a in actions] if self.dim_take else []
        seed = self._check_seed(seed)
        if not rows or not self.styles:
            return [None] * n
        unlabelled = np.prod([max(0.0, 1.0 - float(r.sum())) for r in rows])
        weights = np.append(np.prod(rows, axis=0), unlabelled)
        if weights.sum() <= 0:  # no style every action has: the zero style vector
            return [None] * n
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(STYLE_DRAW_STREAM,)))
        choices = (*self.styles, None)
        return [choices[i] for i in rng.choice(len(weights), size=n, p=weights / weights.sum())]

    def label_vector(self, action: str, style: str | None = None) -> np.ndarray:
        """(A + S,) the one-hot action and style (zeros: any style) of the condition."""
        return np.concatenate([self._action_vector(action), self._style_vector(style)])

    def _check_frames(self, frames: int) -> int:
        if not isinstance(frames, (int, np.integer)) or isinstance(frames, bool) or not 1 <= frames <= MAX_FRAMES:
            raise GenerationError(f"frames must be an integer from 1 to {MAX_FRAMES}, got {frames!r}")
        return int(frames)

    def relative_time(self, frames: int) -> np.ndarray:
        """(T,) the condition's time counter: t / (T - 1), as in training. Over more than two
        training windows it runs 0 -> 1 once per window length instead. Stretched over a
        minute, it advanced 20x slower than the model ever saw it, and a run's strides shrank
        to 0.6x by the last seconds; as a sawtooth, the model sees the counter it was trained
        on and keeps its state throughout (restarting from each window's last pose kept the
        strides too, but every restart turned the walk a little: 20-60 degrees a minute)."""
        t = np.arange(frames, dtype=np.float32)
        if frames > 2 * self.trained_frames:
            return (t % self.trained_frames) / max(self.trained_frames - 1, 1)
        return t / max(frames - 1, 1)

    def condition(self, labels: np.ndarray, frames: int) -> np.ndarray:
        """labels (B, A + S) or (B, T, A + S) -> cond (B, T, A + S + 1)."""
        labels = np.asarray(labels, np.float32)
        if labels.ndim == 2:
            labels = np.broadcast_to(labels[:, None, :], (labels.shape[0], frames, labels.shape[1]))
        t = np.broadcast_to(self.relative_time(frames)[None, :, None], labels.shape[:2] + (1,))
        return np.concatenate([labels, t], axis=2).astype(np.float32)

    # ------------------------------------------------------------ network
    def _pose_head(self, h):
        """The decoder's output h (H, B) -> the pose's features (72, B), feature-major as the
        sampler's steps run."""
        w = self.w
        if not self.uses_gcn:
            y = w.linear_columns("pose_head.out", h)
            bones = y[3:]
            np.tanh(bones, out=bones)
            swings = w.linear_columns("pose_head.bone_fc", bones)
            np.tanh(swings, out=bones)
            bones *= np.pi
            return y
        return self._gcn_pose_head(h.T).T

    def _gcn_pose_head(self, h):
        """The GCN head, batch-major: h (B, H) -> (B, 72)."""
        w = self.w
        bsz, joints = h.shape[0], NUM_JOINTS
        x = np.maximum(w.linear("pose_head.fc.0", h), 0.0)
        x = np.maximum(w.linear("pose_head.fc.2", x), 0.0).reshape(bsz, joints, self.gcn_channels)
        x = np.ascontiguousarray(x.transpose(1, 0, 2))  # joint-major (24, B, C)
        for layer in self._gcn:
            flat = x.reshape(joints * bsz, -1)
            weight = layer["weight"]
            agg = (layer["adjacency"] @ x.reshape(joints, -1)).reshape(len(weight), joints * bsz, -1)
            terms = ([(flat, layer["self_weight"])] if layer["self_weight"] is not None else []) + list(zip(agg, weight))
            y = terms[0][0] @ terms[0][1]
            for a, wk in terms[1:]:
                y += a @ wk
            y += layer["bias"]
            # LayerNorm of the already centred y, in place (np.var's overhead shows at B = 1)
            y *= (1.0 / np.sqrt(np.einsum("ij,ij->i", y, y) * (1.0 / y.shape[1]) + 1e-5))[:, None]
            y *= layer["norm_weight"]
            y += layer["norm_bias"]
            x = np.maximum(y, 0.0, out=y).reshape(joints, bsz, -1)
        y = np.matmul(x, w["pose_head.joint_weight"]) + w["pose_head.joint_bias"][:, None, :]  # (24, B, 3)
        if self.gcn_global:
            y[list(GCN_GLOBAL_JOINTS)] += w.linear("pose_head.global_out", h).reshape(bsz, -1, 3).transpose(1, 0, 2)
        return np.concatenate([y[0], np.pi * np.tanh(y[1:].transpose(1, 0, 2).reshape(bsz, -1))], axis=1)

    def _input_gates(self, embed: str, gru: str) -> dict[str, np.ndarray | None]:
        """A GRU's input gates gi = embed([normalised pose, condition, rest]) @ W_ih^T + b_ih
        with the linear embedding folded into W_ih: weights (3H, ..) for the raw (not
        normalised) pose, for the condition and for the rest (None if there is none), and
        one bias. Folding the embedding and the normalisation in saves a product and two
        array ops per frame. All in the GRU cell's own gate scaling (HalfAngleGRU)."""
        weight, bias = self.w[embed + ".weight"].astype(np.float64), self.w[embed + ".bias"].astype(np.float64)
        w_ih, b_ih = self.w[gru + ".weight_ih"].astype(np.float64).T, self.w[gru + ".bias_ih"].astype(np.float64)
        c = len(self.actions) + len(self.styles) + 1
        pose = weight[:, :FEATURE_DIM].T / self.feature_std[:, None]
        cell = self.w.gru(gru)
        f32 = lambda x: cell.scaled_input_weights((x @ w_ih).T)
        return {"pose": f32(pose), "cond": f32(weight[:, FEATURE_DIM:FEATURE_DIM + c].T),
                "rest": f32(weight[:, FEATURE_DIM + c:].T) if weight.shape[1] > FEATURE_DIM + c else None,
                "bias": cell.scaled_input_bias((bias - self.feature_mean @ pose) @ w_ih + b_ih)}

    def sample_features(self, cond: np.ndarray, eps: np.ndarray, eps_init: np.ndarray | None = None,
                        first_pose: np.ndarray | None = None) -> np.ndarray:
        """cond (B, T, C), eps (B, T, Z), eps_init (B, Z + K) -> features (B, T, 72), float32.
        eps_init: the per-sequence draws, the initial pose generator's (first Z) and the take
        latent's (last K, when the model has one); None: both latents' means (zeros).
        first_pose (B, 72) or (72,): features of a given pose that the motion starts from: its
        first frame, in place of the one the model makes from the initial pose generator's pose
        (or, for a2m, from its "no pose" start).

        Large batches run as one part per core in threads, with BLAS held to one thread
        meanwhile: the per-frame products are too small for BLAS to spread well, and numpy's
        element-wise work is single-threaded (benchmarks/bench_sampler.py measures the gain).
        Needs threadpoolctl.
        """
        if eps_init is not None and np.shape(eps_init) != (cond.shape[0], self.dim_z + self.dim_take):
            raise GenerationError(f"eps_init has shape {np.shape(eps_init)}; this model needs ({cond.shape[0]}, "
                                  f"{self.dim_z + self.dim_take}): one row of per-sequence draws per sequence (noise())")
        first = None if first_pose is None else np.broadcast_to(np.asarray(first_pose, np.float32), (cond.shape[0], FEATURE_DIM))
        workers = min(os.cpu_count() or 1, cond.shape[0] // SPLIT_ROWS)
        if threadpool_limits is None or workers < 2:
            return self._sample_part(cond, eps, eps_init, first)
        parts = np.array_split(np.arange(cond.shape[0]), workers)
        part = (lambda x, p: None if x is None else x[p])
        with threadpool_limits(1, user_api="blas"), ThreadPoolExecutor(workers) as pool:
            return np.concatenate(list(pool.map(
                lambda p: self._sample_part(cond[p], eps[p], part(eps_init, p), part(first, p)), parts)))

    def _sample_part(self, cond: np.ndarray, eps: np.ndarray, eps_init: np.ndarray | None,
                     first_pose: np.ndarray | None = None) -> np.ndarray:
        """sample_features of one part of a batch, in this thread."""
        w = self.w
        bsz, frames, _ = cond.shape
        cond = cond.astype(np.float32)
        # Feature-major from here, (features, B): each gate a contiguous block of rows (HalfAngleGRU).
        cond_by_frame = np.ascontiguousarray(cond.transpose(1, 2, 0))  # (T, C, B)
        n_cond = cond.shape[2]
        one_row = FEATURE_DIM + n_cond  # the rows of the buffer (see __init__): pose, condition, one, take, z
        z_start = one_row + 1 + self.dim_take
        inputs = np.empty((z_start + self.dim_z, bsz), np.float32)
        pose_rows, cond_rows = slice(0, FEATURE_DIM), slice(FEATURE_DIM, one_row)
        prior_inputs, z = inputs[:one_row + 1], inputs[z_start:]
        inputs[one_row] = 1.0
        if self.dim_take:  # the take latent is the same in every frame
            # Its distributions are fitted per action and style (the last column: any style,
            # where the style vector is zero); mixed labels mix them.
            actions = len(self.actions)
            style = cond[:, 0, actions:actions + len(self.styles)]
            weight = cond[:, 0, :actions, None] * np.concatenate([style, 1.0 - style.sum(1, keepdims=True)], 1)[:, None, :]
            take = np.einsum("bas,ask->bk", weight, w["take_mean"])
            if eps_init is not None:
                take = take + np.einsum("bas,ask->bk", weight, w["take_std"]) * eps_init[:, self.dim_z:]
            inputs[one_row + 1:z_start] = take.T
        eps_by_frame = np.ascontiguousarray(eps.transpose(1, 2, 0), dtype=np.float32)  # (T, Z, B)
        head, head_b = self._prior_head
        prior_cell, dec_cells = self._prior_cell, self._dec_cells
        # The pose rows hold the previous output in raw feature units; the "no pose" start of a2m is the
        # normalised zero vector, i.e. the feature mean.
        inputs[pose_rows] = self.feature_mean[:, None]
        h_prior = np.zeros((self.hidden, bsz), np.float32)
        states = [np.zeros((self.hidden, bsz), np.float32) for _ in range(self.decoder_layers)]
        out = np.empty((frames, FEATURE_DIM, bsz), np.float32)
        given = None
        if first_pose is not None:
            # A pose from outside the data is held within the range the model saw (its features
            # within FIRST_POSE_SPREAD standard deviations of their mean). The first step runs as
            # always and its output is replaced by the pose, which the second step reads: as in
            # training, where step 0 always reads the initial pose generator's pose and the later
            # steps the data's frames. Fed to step 0 in place of that pose (which the trained
            # decoder there ignores), a pose from CMU's walk made the pelvis drop 35 cm in the
            # first frames; now 6-8 cm. Warming the state up on the held pose for several steps
            # removed the dip but also the momentum (a run from a standing pose shuffled at 1 m/s).
            spread = FIRST_POSE_SPREAD * self.feature_std
            given = np.clip(np.array(first_pose, np.float32), self.feature_mean - spread, self.feature_mean + spread).T
        for t in range(frames):
            inputs[cond_rows] = cond_by_frame[t]
            if t == 0 and self.uses_ipg:
                z_rows = np.zeros((bsz, self.dim_z), np.float32) if eps_init is None else eps_init[:, :self.dim_z].astype(np.float32)
                prev_norm = w.linear("init_decoder.2", np.maximum(w.linear("init_decoder.0", z_rows), 0.0))
                inputs[pose_rows] = (prev_norm * self.feature_std + self.feature_mean).T
                z[:] = z_rows.T
            else:
                h_prior = prior_cell.step(self._prior_input_weights @ prior_inputs, h_prior)
                stats = head @ h_prior  # mu and half the log variance (2Z, B)
                stats += head_b
                np.exp(stats[self.dim_z:], out=z)
                z *= eps_by_frame[t]
                z += stats[:self.dim_z]
            x = states[0] = dec_cells[0].step(self._dec_input_weights @ inputs, states[0])
            for i in range(1, self.decoder_layers):
                states[i] = x = dec_cells[i].step(dec_cells[i].input_gates(x), states[i])
            if t == 0 and given is not None:
                pose = given
            else:
                pose = self._pose_head(x)
                if self._pose_skip is not None:
                    pose += self._pose_skip * (inputs[pose_rows] - pose)
            pose[self.fixed_features] = self.feature_mean[self.fixed_features, None]
            out[t] = inputs[pose_rows] = pose
        return np.ascontiguousarray(out.transpose(2, 0, 1))

    @staticmethod
    def _check_seed(seed: int) -> int:
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise GenerationError(f"seed must be an integer >= 0, got {seed!r}")
        return int(seed)

    def noise(self, n: int, frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """The standard normal draws of `seed` (an integer >= 0): eps_init (n, Z + K), eps (n, T, Z)."""
        self._check_seed(seed)
        if n * frames > MAX_TOTAL_FRAMES:
            raise GenerationError(f"{n} sequences x {frames} frames is more than {MAX_TOTAL_FRAMES:,} frames in one call; "
                                  "generate fewer or shorter sequences per call")
        rng = np.random.default_rng(seed)
        eps_init = rng.standard_normal((n, self.dim_z + self.dim_take)).astype(np.float32)
        return eps_init, rng.standard_normal((n, frames, self.dim_z)).astype(np.float32)

    def features_to_motions(self, features: np.ndarray, labels: Sequence[dict]) -> list[Motion]:
        """(B, T, 72) features -> Motions (pelvis starts above the origin); labels: one dict of
        Motion fields (action, style, metadata) per motion. The kinematics run in float32, as
        the sampler does: about 2x faster than float64, the joints within a micrometre of it."""
        root, lie = features_to_lie(features)
        return Motion.many_from_lie(root, lie, self.rest_offsets, self.fps, labels, dtype=np.float32)

    # ------------------------------------------------------------ public API
    def generate(self, action: str, n: int = 1, frames: int = 60, seed: int = 0, style: str | None = None,
                 first_pose: np.ndarray | None = None, draw_style: bool = True) -> list[Motion]:
        """n Motions of `frames` frames for an action (and style; None: any, see sample). first_pose (72,):
        the features of a pose to start from (posegen_core.motion.directing.pose_features; the
        directed generation in directing.generate_directed uses it, and draws a style to suit the
        pose where this draws it blind)."""
        feats, labels = self.sample(action, n, frames, seed, style, first_pose, draw_style)
        return self.features_to_motions(feats, labels)

    def sample(self, action: str, n: int = 1, frames: int = 60, seed: int = 0, style: str | None = None,
               first_pose: np.ndarray | None = None, draw_style: bool = True) -> tuple[np.ndarray, list[dict]]:
        """What generate() turns into Motions: features (n, frames, 72) and one dict of Motion
        fields per motion (for features_to_motions), so that a caller that keeps only some
        samples converts only those. style None: any style (any_styles, unless not
        draw_style: then the zero style vector; a style drawn is the Motion's style, its
        metadata says it was drawn)."""
        frames = self._check_frames(frames)
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
            raise GenerationError(f"n must be a positive integer, got {n!r}")
        styles = [style] * n if style is not None or not draw_style else self.any_styles(action, n, seed)
        vectors = {s: self.label_vector(action, s) for s in set(styles)}
        labels = np.stack([vectors[s] for s in styles])
        eps_init, eps = self.noise(n, frames, seed)
        feats = self.sample_features(self.condition(labels, frames), eps, eps_init, first_pose)
        meta = {"model": self.card.get("name", "posegen"), "variant": self.variant, "seed": int(seed)}
        return feats, [{"action": action, "style": s, "metadata": {**meta, "sample": i, **drawn_style_metadata(style is None, s)}}
                       for i, s in enumerate(styles)]

    def timeline(
        self, segments: Sequence[tuple[str, int]], seed: int = 0, style: str | None = None, blend_frames: int = 10,
        first_pose: np.ndarray | None = None,
    ) -> Motion:
        """One Motion that plays the actions in turn: [(action, frames), ...].

        Each segment is sampled on its own, from the pose the one before ends in (its features
        as the sampler's first pose; the seed + k for segment k), placed where that one ends
        and blended in over `blend_frames`: every action keeps its own speed and rhythm after a
        seam (one recurrent run through all of them let a run after a wave shuffle at a third
        of its speed). first_pose (72,): the features of the pose the first segment starts from.
        style None: any style, drawn once for all segments (any_styles; from a first pose, drawn
        to suit it: _timeline_style).
        """
        from ..motion import directing

        if not segments:
            raise GenerationError("timeline needs at least one (action, frames) segment")
        checked = [(action, self._check_frames(frames)) for action, frames in segments]
        if sum(f for _, f in checked) > MAX_FRAMES:
            raise GenerationError(f"timeline has {sum(f for _, f in checked)} frames, the limit is {MAX_FRAMES}")
        drawn = style is None
        if drawn:  # one style for the whole timeline, of those all its actions have (else none drawn)
            style = self._timeline_style(checked, seed, first_pose)
        motion: Motion | None = None
        for k, (action, frames) in enumerate(checked):
            start = first_pose if motion is None else directing.pose_features(directing.pose_of(motion, -1))
            extra = 0 if motion is None else 1  # its first frame is the last of the motion so far
            (piece,) = self.generate(action, n=1, frames=frames + extra, seed=seed + k, style=style, first_pose=start,
                                     draw_style=False)
            motion = piece if motion is None else directing.appended(motion, piece, blend_frames)
        assert motion is not None
        meta = {"segments": [[a, int(f)] for a, f in checked], "seed": int(seed), "blend_frames": int(blend_frames),
                **drawn_style_metadata(drawn, style)}
        return dataclasses.replace(motion, action="+".join(a for a, _ in checked), style=style, metadata=meta)

    def _timeline_style(self, segments: Sequence[tuple[str, int]], seed: int, first_pose: np.ndarray | None) -> str | None:
        """The style drawn for a whole timeline (any_styles over its actions). From a given pose a
        take model draws it to suit the pose, as directing.generate_directed does: of
        POSE_CANDIDATES styles, the first whose first segment keeps near the pose's pelvis height
        while the pose blends out (directing.steady_from_pose); the first candidate is the style
        drawn without a pose."""
        from ..motion import directing

        actions = [a for a, _ in segments]
        if first_pose is None or not self.dim_take:
            return self.any_styles(actions, 1, seed)[0]
        candidates = self.any_styles(actions, directing.POSE_CANDIDATES, seed)
        trials = list(dict.fromkeys(candidates))  # a style drawn twice is tried once
        action, frames = segments[0]
        blend = min(frames, max(2, int(round(directing.BLEND_S * self.fps))))
        # The first segment's own first frames (its seed, its condition's time counter over all its
        # frames), cut to the blend: the sampler is causal, so they are the segment's exactly.
        eps_init, eps = self.noise(1, frames, seed)
        labels = np.stack([self.label_vector(action, style) for style in trials])
        cond = self.condition(labels, frames)[:, :blend]
        starts = self.sample_features(cond, np.repeat(eps[:, :blend], len(trials), axis=0),
                                      np.repeat(eps_init, len(trials), axis=0), first_pose)
        steady = directing.steady_from_pose(starts, self.fps)
        return next(style for style in candidates if steady[trials.index(style)])

    def interpolate(
        self, a: str, b: str, steps: int = 5, frames: int = 60, seed: int = 0, style: str | None = None
    ) -> list[Motion]:
        """Latent interpolation (paper section 4.3): `steps` Motions from a sample of action a
        to one of action b. The noise moves between two draws (variance kept); where a != b
        the action labels are interpolated too."""
        frames = self._check_frames(frames)
        if not isinstance(steps, (int, np.integer)) or steps < 2:
            raise GenerationError(f"steps must be an integer of at least 2, got {steps!r}")
        va, vb = self._action_vector(a), self._action_vector(b)
        drawn = style is None
        if drawn:  # one style for the whole strip, of those both actions have
            style = self.any_styles([a, b], 1, seed)[0]
        init, eps = self.noise(2, frames, seed)
        alphas = np.linspace(0.0, 1.0, steps, dtype=np.float32)
        scale = 1.0 / np.sqrt((1 - alphas) ** 2 + alphas ** 2)
        mix = lambda x: ((1 - alphas)[:, None, None] * x[0] + alphas[:, None, None] * x[1]) * scale[:, None, None]
        eps_mix = mix(eps)
        init_mix = mix(init[:, None, :])[:, 0]
        style_v = self._style_vector(style)
        labels = np.stack([np.concatenate([(1 - al) * va + al * vb, style_v]) for al in alphas])
        feats = self.sample_features(self.condition(labels, frames), eps_mix, init_mix)
        return self.features_to_motions(feats, [
            {"action": a if al < 0.5 else b, "style": style,
             "metadata": {"from": a, "to": b, "alpha": float(al), "seed": int(seed), **drawn_style_metadata(drawn, style)}}
            for al in alphas
        ])
