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


def sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * x))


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
        return x @ weight + bias

    def gru(self, prefix: str, x, h, suffix: str = ""):
        """One GRU step with PyTorch's gate layout (r, z, n): x (B, in), h (B, H) -> (B, H)."""
        w_ih, b_ih = self.transposed(f"{prefix}.weight_ih{suffix}", f"{prefix}.bias_ih{suffix}")
        return self.gru_from_input_gates(prefix, x @ w_ih + b_ih, h, suffix)

    def gru_from_input_gates(self, prefix: str, gi, h, suffix: str = ""):
        """The GRU step given its input's gate pre-activations gi (B, 3H) = x W_ih^T + b_ih."""
        w_hh, b_hh = self.transposed(f"{prefix}.weight_hh{suffix}", f"{prefix}.bias_hh{suffix}")
        gh = h @ w_hh + b_hh
        hid = h.shape[-1]
        rz = sigmoid(gi[..., :2 * hid] + gh[..., :2 * hid])  # both gates in one pass
        r, z = rz[..., :hid], rz[..., hid:]
        n = np.tanh(gi[..., 2 * hid:] + r * gh[..., 2 * hid:])
        return n + z * (h - n)  # = (1 - z) * n + z * h, one array op fewer
