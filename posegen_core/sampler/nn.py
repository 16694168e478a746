"""Exported network weights in numpy: checked loading and the layers the samplers and the
classifier share (PyTorch's layouts, so a state dict exports as it is)."""
from __future__ import annotations

import hashlib
import io
import json
import os

import numpy as np

from ..errors import PoseGenError


class ModelFileError(PoseGenError):
    """Missing, corrupt or mismatched model files; the message names the file."""


def load_npz_checked(path: str, sha256: str) -> dict[str, np.ndarray]:
    """The float32 arrays of an .npz whose sha256 must be `sha256` (from its card)."""
    with open(path, "rb") as f:
        blob = f.read()
    digest = hashlib.sha256(blob).hexdigest()
    if digest != sha256:
        raise ModelFileError(
            f"{path}: sha256 {digest[:12]}... does not match the card's {str(sha256)[:12]}... "
            "(corrupt file, or weights from another model)"
        )
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as d:
            return {k: flush_tiny(d[k].astype(np.float32)) for k in d.files}
    except Exception as e:  # a zip or npy error from deep inside numpy
        raise ModelFileError(f"{path}: corrupt weights ({e})") from None


# Weights of dead units decay towards 0 in training, down to 1e-37 and below; their
# products with activations are subnormal floats, on which BLAS runs 5-10x slower.
DEAD_WEIGHT = 1e-20


def flush_tiny(a: np.ndarray) -> np.ndarray:
    """Values below DEAD_WEIGHT in magnitude set to 0 (in place): no result changes by more
    than 1e-17, and matmuls keep their speed."""
    a[np.abs(a) < DEAD_WEIGHT] = 0.0
    return a


def load_card_and_weights(card_path: str, weights_path: str, required: tuple[str, ...], what: str = "model"):
    """(card dict, float32 arrays) of a JSON card and its .npz, whose sha256 the card holds."""
    for p in (card_path, weights_path):
        if not os.path.isfile(p):
            raise ModelFileError(f"{p}: {what} file missing")
    try:
        with open(card_path, encoding="utf-8") as f:
            card = json.load(f)
    except (OSError, ValueError) as e:
        raise ModelFileError(f"{card_path}: not a readable {what} card ({e})") from None
    for key in required + ("weights_sha256",):
        if key not in card:
            raise ModelFileError(f"{card_path}: {what} card lacks {key!r}")
    return card, load_npz_checked(weights_path, card["weights_sha256"])


class NamedWeights:
    """Named float32 arrays of an exported network, with checked access."""

    def __init__(self, arrays: dict[str, np.ndarray], path: str):
        self.arrays, self.path = arrays, path
        self._by_layer: dict[str, tuple] = {}

    def transposed(self, *names: str) -> tuple:
        """Contiguous (in, out) copies of Linear/GRU weights, and the biases, made once: the
        samplers call the same layers every frame, where lookups and strided views show."""
        key = "|".join(names)
        if key not in self._by_layer:
            self._by_layer[key] = tuple(np.ascontiguousarray(self[n].T) for n in names)
        return self._by_layer[key]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.arrays[name]
        except KeyError:
            raise ModelFileError(f"{self.path}: weights lack {name!r} (does the card match these weights?)") from None

    def linear(self, prefix: str, x):
        """x (..., in) -> (..., out) with torch's Linear layout."""
        weight, bias = self.transposed(prefix + ".weight", prefix + ".bias")
        y = x @ weight
        y += bias
        return y

    def linear_columns(self, prefix: str, x):
        """x (in, B) -> (out, B) with torch's Linear layout, feature-major: one column per sample."""
        key = f"columns|{prefix}"
        if key not in self._by_layer:
            self._by_layer[key] = (np.ascontiguousarray(self[prefix + ".weight"]), self[prefix + ".bias"][:, None].copy())
        weight, bias = self._by_layer[key]
        y = weight @ x
        y += bias
        return y

    def gru(self, prefix: str, suffix: str = "") -> HalfAngleGRU:
        """The GRU layer `prefix` (torch's names, `suffix` such as "_l0" for a layer of a
        multi-layer GRU), prepared once for stepping."""
        key = f"gru|{prefix}|{suffix}"
        if key not in self._by_layer:
            self._by_layer[key] = (HalfAngleGRU(*(self[f"{prefix}.{name}{suffix}"] for name in
                                                  ("weight_ih", "bias_ih", "weight_hh", "bias_hh"))),)
        return self._by_layer[key][0]


class HalfAngleGRU:
    """A GRU cell with PyTorch's gate layout (r, z, n), stepped in place, on feature-major
    arrays: (features, B), one column per sequence.

    Feature-major, each gate is a contiguous block of rows; numpy's element-wise loops ran
    2-4x slower on the column slices a batch-major (B, 3H) array gives. And sigmoid(a) =
    (1 + tanh(a / 2)) / 2: the r and z gates' weights and biases are stored halved and their
    tanh taken, the halves of r and z folded into the hidden state's n weights (halved too) and
    one final halving. The hidden bias of r and z moves into the input bias (the two are summed
    before the gate). Per step: one product, two tanh and eight in-place array operations.
    """

    def __init__(self, weight_ih: np.ndarray, bias_ih: np.ndarray, weight_hh: np.ndarray, bias_hh: np.ndarray):
        hid = weight_hh.shape[1]
        self.hidden = hid
        self.gate_scale = np.concatenate([np.full(2 * hid, 0.5), np.ones(hid)])[:, None].astype(np.float32)  # (3H, 1)
        # The r and z part of the hidden bias, scaled: it joins the input gates' bias.
        self.hidden_bias_rz = np.concatenate([0.5 * bias_hh[:2 * hid], np.zeros(hid)])[:, None].astype(np.float32)
        self.w_ih = self.scaled_input_weights(weight_ih)  # (3H, in)
        self.b_ih = self.scaled_input_bias(bias_ih)  # (3H, 1)
        self.w_hh = np.ascontiguousarray(0.5 * weight_hh, dtype=np.float32)  # (3H, H): every gate halved
        self.b_hn = (0.5 * bias_hh[2 * hid:, None]).astype(np.float32)

    def scaled_input_weights(self, w: np.ndarray) -> np.ndarray:
        """(3H, in) input-gate weights (W_ih, or one with an embedding folded in) -> the ones
        whose products step() reads."""
        return np.ascontiguousarray(w * self.gate_scale, dtype=np.float32)

    def scaled_input_bias(self, b: np.ndarray) -> np.ndarray:
        """(3H,) input-gate bias (b_ih, or a folded one) -> the (3H, 1) one step() reads."""
        return (b[:, None] * self.gate_scale + self.hidden_bias_rz).astype(np.float32)

    def input_gates(self, x: np.ndarray) -> np.ndarray:
        """x (in, B) -> the gates step() reads (3H, B)."""
        gi = self.w_ih @ x
        gi += self.b_ih
        return gi

    def step(self, gi: np.ndarray, h: np.ndarray) -> np.ndarray:
        """One step: gi (3H, B) the input gates in this cell's scaling (input_gates(), or
        products with scaled_input_weights() plus scaled_input_bias(); overwritten), h (H, B)
        -> the new h (H, B)."""
        hid = self.hidden
        gh = self.w_hh @ h
        rz = gi[:2 * hid]
        rz += gh[:2 * hid]
        np.tanh(rz, out=rz)
        rz += 1.0  # 2 r, 2 z
        n = gh[2 * hid:]
        n += self.b_hn
        n *= rz[:hid]  # r (W_hn h + b_hn)
        n += gi[2 * hid:]
        np.tanh(n, out=n)
        new = h - n
        new *= rz[hid:]
        new *= 0.5
        new += n  # n + z (h - n)
        return new
