"""Action2Motion's action classifier in numpy: GRU(72 -> 128, 2 layers) over the joint
sequence -> Linear(128 -> 30) -> tanh (the 30-d feature FID is computed on) -> Linear(30 -> C).

The GRU starts from zeros, so features are deterministic. Input: (B, T, 24, 3) joints in
metres with the root of frame 0 subtracted (done here).

A classifier is a folder with `classifier.json` (labels, the data it was trained on, its
test accuracy, the weights' sha256) and `classifier.npz` (torch's state-dict names:
recurrent.weight_ih_l0 ..., linear1.*, linear2.*).
"""
from __future__ import annotations

import os

import numpy as np

from posegen_core.sampler.nn import ModelFileError, NamedWeights, load_card_and_weights

CARD_NAME, WEIGHTS_NAME = "classifier.json", "classifier.npz"


def classifier_input(joints: np.ndarray) -> np.ndarray:
    """(B, T, 24, 3) joints -> (B, T, 72) with frame 0's root subtracted."""
    j = np.asarray(joints, dtype=np.float32)
    return (j - j[:, :1, :1, :]).reshape(j.shape[0], j.shape[1], -1)


class ActionClassifier:
    def __init__(self, card: dict, weights: dict[str, np.ndarray], path: str = "<memory>"):
        self.card, self.path = card, path
        self.w = NamedWeights(weights, path)
        self.labels: tuple[str, ...] = tuple(card["labels"])
        self.layers = sum(1 for k in weights if k.startswith("recurrent.weight_ih_l"))
        self.hidden = self.w["recurrent.weight_hh_l0"].shape[1]
        if self.w["linear2.weight"].shape[0] != len(self.labels):
            raise ModelFileError(f"{path}: {self.w['linear2.weight'].shape[0]} outputs for {len(self.labels)} labels")

    @classmethod
    def load(cls, folder: str) -> ActionClassifier:
        card_path = os.path.join(folder, CARD_NAME)
        card, weights = load_card_and_weights(card_path, os.path.join(folder, WEIGHTS_NAME), ("labels",), "classifier")
        return cls(card, weights, card_path)

    def features(self, joints: np.ndarray, batch: int = 1000) -> np.ndarray:
        """(B, T, 24, 3) joints -> (B, 30) tanh features."""
        x = classifier_input(joints)
        cells = [self.w.gru("recurrent", f"_l{k}") for k in range(self.layers)]
        out = []
        for s in range(0, x.shape[0], batch):
            by_frame = np.ascontiguousarray(x[s:s + batch].transpose(1, 2, 0))  # (T, 72, B): the cells are feature-major
            h = [np.zeros((self.hidden, by_frame.shape[2]), np.float32) for _ in range(self.layers)]
            for inp in by_frame:
                for k, cell in enumerate(cells):
                    h[k] = inp = cell.step(cell.input_gates(inp), h[k])
            out.append(np.tanh(self.w.linear("linear1", h[-1].T)))
        return np.concatenate(out).astype(np.float32)

    def logits(self, features: np.ndarray) -> np.ndarray:
        """(B, 30) features -> (B, C) class scores."""
        return self.w.linear("linear2", features)

    def predict(self, joints: np.ndarray) -> np.ndarray:
        """(B, T, 24, 3) -> (B,) label indices."""
        return np.argmax(self.logits(self.features(joints)), axis=1)
