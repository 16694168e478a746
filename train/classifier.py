"""The evaluation classifier in torch: Action2Motion's architecture, trained on a dataset's
training windows, tested on its held-out clips, exported for posegen.train.numpy_classifier; and
the released HumanAct12 classifier loaded into the same model."""
from __future__ import annotations

import hashlib
import io
import json
import os
import time

import numpy as np
import torch
from torch import nn

from posegen_core._io import atomic_write
from posegen_core.sampler.nn import ModelFileError

from . import data as data_mod
from . import metrics
from .numpy_classifier import CARD_NAME, WEIGHTS_NAME, classifier_input


class MotionClassifier(nn.Module):
    """GRU(72 -> hidden, layers) -> Linear(hidden -> 30) -> tanh -> Linear(30 -> classes),
    with Action2Motion's parameter names. The GRU starts from zeros."""

    def __init__(self, classes: int, input_size: int = 72, hidden: int = 128, layers: int = 2, feature_dim: int = 30):
        super().__init__()
        self.recurrent = nn.GRU(input_size, hidden, layers, batch_first=True)
        self.linear1 = nn.Linear(hidden, feature_dim)
        self.linear2 = nn.Linear(feature_dim, classes)

    def features(self, x):
        """x (B, T, 72) -> (B, 30)."""
        out, _ = self.recurrent(x)
        return torch.tanh(self.linear1(out[:, -1]))

    def forward(self, x):
        return self.linear2(self.features(x))


def load_a2m_checkpoint(path: str) -> MotionClassifier:
    """Action2Motion's released classifier (an old torch save with key 'model')."""
    try:  # weights only: nothing in the file can run code
        state = torch.load(path, map_location="cpu", weights_only=True)
        weights = state["model"]
        classes = weights["linear2.weight"].shape[0]
        layers = sum(1 for k in weights if k.startswith("recurrent.weight_ih_l"))
        model = MotionClassifier(classes, weights["recurrent.weight_ih_l0"].shape[1], weights["recurrent.weight_hh_l0"].shape[1],
                                 layers, weights["linear1.weight"].shape[0])
        model.load_state_dict(weights)  # strict: the architecture must match the saved weights
    except Exception as e:
        reason = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
        raise ModelFileError(f"{path}: not an Action2Motion classifier checkpoint ({reason})") from None
    return model.eval()


def export_classifier(model: MotionClassifier, folder: str, card: dict) -> str:
    """Write classifier.npz and classifier.json (the card, with its "labels") for
    posegen.train.numpy_classifier."""
    os.makedirs(folder, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: v.detach().numpy().astype(np.float32) for k, v in model.state_dict().items()})
    blob = buf.getvalue()
    card = {**card, "weights_sha256": hashlib.sha256(blob).hexdigest()}
    with atomic_write(os.path.join(folder, WEIGHTS_NAME)) as f:
        f.write(blob)
    with atomic_write(os.path.join(folder, CARD_NAME)) as f:
        f.write((json.dumps(card, indent=2) + "\n").encode())
    return folder


def load_exported(folder: str):
    """A classifier folder written by export_classifier: the torch model (eval mode), and the
    numpy ActionClassifier (labels, card)."""
    from .numpy_classifier import ActionClassifier

    exported = ActionClassifier.load(folder)
    model = MotionClassifier(len(exported.labels))
    model.load_state_dict({k: torch.from_numpy(v) for k, v in exported.w.arrays.items()})
    return model.eval(), exported


@torch.no_grad()
def predict(model: MotionClassifier, joints: np.ndarray, batch: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """(N, T, 24, 3) joints -> features (N, 30), logits (N, C)."""
    feats, logits = [], []
    for s in range(0, len(joints), batch):
        f = model.features(torch.from_numpy(classifier_input(joints[s:s + batch])))
        feats.append(f)
        logits.append(model.linear2(f))
    return torch.cat(feats).numpy(), torch.cat(logits).numpy()


def train_classifier(data: str = "bandai2", iterations: int = 2000, batch_size: int = 128, lr: float = 1e-3,
                     seed: int = 0, threads: int = 1, log=print, min_clips: int = 1) -> tuple[MotionClassifier, dict]:
    """Train on the training windows (of the actions with at least `min_clips` training clips,
    as the models are trained); returns the model and its card (test accuracy by window and by
    clip, majority vote over a clip's windows)."""
    torch.set_num_threads(threads)
    windows = data_mod.load_or_build(data, log=log, min_clips=min_clips)
    train_idx, test_idx = windows.subset("train"), windows.subset("test")
    torch.manual_seed(seed)
    model = MotionClassifier(len(windows.actions))
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    rng = np.random.default_rng(seed)
    started = time.time()
    for it in range(iterations):
        idx = rng.choice(train_idx, batch_size)
        x = torch.from_numpy(classifier_input(windows.joints[idx]))
        loss = nn.functional.cross_entropy(model(x), torch.from_numpy(windows.action[idx]))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if log and (it + 1) % 250 == 0:
            log(f"classifier {it + 1}/{iterations} loss {loss.item():.4f} ({time.time() - started:.0f} s)")
    model.eval()
    _, logits = predict(model, windows.joints[test_idx])
    pred = logits.argmax(1)
    truth = windows.action[test_idx]
    clips = windows.clip[test_idx]
    clip_correct = [np.bincount(pred[clips == c], minlength=len(windows.actions)).argmax() == truth[clips == c][0]
                    for c in np.unique(clips)]
    card = {
        "labels": list(windows.actions),
        "architecture": "Action2Motion: GRU(72 -> 128, 2 layers, zero start) -> Linear(128 -> 30) -> tanh -> Linear(30 -> C)",
        "data": data, "min_clips": min_clips, "train_windows": int(len(train_idx)), "test_windows": int(len(test_idx)),
        "test_clips": int(len(clip_correct)),
        "test_accuracy_windows": float(np.mean(pred == truth)),
        "test_accuracy_clips": float(np.mean(clip_correct)),
        "training": {"iterations": iterations, "batch_size": batch_size, "lr": lr, "seed": seed},
        "command": f"posegen train-classifier --data {data} --iterations {iterations} --seed {seed} --min-clips {min_clips}",
    }
    return model, card


def table1_measures(classifier: MotionClassifier, joints: np.ndarray, labels: np.ndarray, reference, fps: float,
                    rng: np.random.Generator, to_classifier=None) -> dict[str, float]:
    """Table 1's measures (and leg swing) of (N, T, 24, 3) upright joints with their (N,)
    action labels, against reference = the real features' (mean, covariance); to_classifier
    maps the joints into the frame the classifier was trained in (HumanAct12's camera frame),
    if it is another. What `posegen eval` reports and the training monitor scores."""
    feats, logits = predict(classifier, joints if to_classifier is None else to_classifier(joints).astype(np.float32))
    mu_real, cov_real = reference
    mu_gen, cov_gen = metrics.gaussian(feats)
    return {
        "accuracy": metrics.accuracy(logits, labels),
        "fid": metrics.frechet_distance(mu_real, cov_real, mu_gen, cov_gen),
        "diversity": metrics.diversity(feats, rng),
        "multimodality": metrics.multimodality(feats, labels, rng),
        "foot_skating": metrics.foot_skating(joints, fps),
        "jitter": metrics.jitter(joints, fps),
        "leg_swing": metrics.leg_swing(joints),
    }
