"""Generation measures: Action2Motion's FID, accuracy, diversity and multimodality on the
classifier's features, and two motion-quality measures the paper lacks (foot skating,
jitter). numpy only."""
from __future__ import annotations

import numpy as np

from .skeleton import JOINT_NAMES

class EvaluationError(ValueError):
    """Missing models or data, or an unknown protocol."""


FEET = (JOINT_NAMES.index("left_ankle"), JOINT_NAMES.index("right_ankle"),
        JOINT_NAMES.index("left_foot"), JOINT_NAMES.index("right_foot"))


def _sqrt_psd(a: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(a)
    return (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T


def frechet_distance(mu1, cov1, mu2, cov2) -> float:
    """|mu1 - mu2|^2 + tr(C1 + C2 - 2 (C1 C2)^1/2); the trace of the root is taken as that of
    (C1^1/2 C2 C1^1/2)^1/2, which is symmetric (no complex square roots)."""
    s1 = _sqrt_psd(np.asarray(cov1, np.float64))
    middle = s1 @ np.asarray(cov2, np.float64) @ s1
    tr_root = np.sqrt(np.clip(np.linalg.eigvalsh((middle + middle.T) / 2), 0.0, None)).sum()
    return float(np.sum((np.asarray(mu1) - np.asarray(mu2)) ** 2) + np.trace(cov1) + np.trace(cov2) - 2 * tr_root)


def gaussian(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, D) -> mean (D,), covariance (D, D)."""
    f = np.asarray(features, np.float64)
    return f.mean(0), np.cov(f, rowvar=False)


def fid(real: np.ndarray, generated: np.ndarray) -> float:
    return frechet_distance(*gaussian(real), *gaussian(generated))


def accuracy(logits: np.ndarray, labels: np.ndarray) -> float:
    return float(np.mean(np.argmax(logits, 1) == np.asarray(labels)))


def diversity(features: np.ndarray, rng: np.random.Generator, pairs: int = 200) -> float:
    """Mean L2 distance between `pairs` random pairs of samples."""
    a = rng.integers(0, len(features), pairs)
    b = rng.integers(0, len(features), pairs)
    return float(np.linalg.norm(features[a] - features[b], axis=1).mean())


def multimodality(features: np.ndarray, labels: np.ndarray, rng: np.random.Generator, pairs: int = 20) -> float:
    """Mean over classes of the mean L2 distance between `pairs` same-label pairs."""
    per_class = []
    for c in np.unique(labels):
        idx = np.nonzero(labels == c)[0]
        a, b = rng.choice(idx, pairs), rng.choice(idx, pairs)
        per_class.append(np.linalg.norm(features[a] - features[b], axis=1).mean())
    return float(np.mean(per_class))


def foot_skating(joints: np.ndarray, fps: float, contact_height: float = 0.05) -> float:
    """Mean horizontal speed (m/s) of ankle and toe joints while they touch the ground.

    joints (B, T, 24, 3), Y-up. Each sequence's ground is its lowest foot point; a foot
    joint is in contact in a frame pair when it is within `contact_height` of the ground in
    both frames.
    """
    feet = np.asarray(joints, np.float64)[:, :, FEET]  # (B, T, 4, 3)
    ground = feet[..., 1].min(axis=(1, 2), keepdims=True)
    low = feet[..., 1] - ground < contact_height
    contact = low[:, 1:] & low[:, :-1]
    speed = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=1), axis=-1) * fps
    return float(speed[contact].mean()) if contact.any() else 0.0


def leg_swing(joints: np.ndarray) -> float:
    """How far the legs swing (m): the standard deviation over frames of the horizontal
    distance between the two ankles, averaged over sequences. joints (B, T, 24, 3), Y-up.
    Stepping opens and closes that distance by tens of centimetres; gliding keeps it fixed."""
    j = np.asarray(joints, np.float64)
    apart = np.linalg.norm(j[:, :, FEET[0], [0, 2]] - j[:, :, FEET[1], [0, 2]], axis=-1)  # (B, T)
    return float(apart.std(axis=1).mean())


def jitter(joints: np.ndarray, fps: float) -> float:
    """Mean joint acceleration magnitude (m/s^2): |x[t+1] - 2 x[t] + x[t-1]| * fps^2."""
    j = np.asarray(joints, np.float64)
    return float(np.linalg.norm(j[:, 2:] - 2 * j[:, 1:-1] + j[:, :-2], axis=-1).mean() * fps * fps)


def mean_interval(values) -> tuple[float, float]:
    """Mean and the half-width of its 95% interval (1.96 standard errors), over repetitions."""
    v = np.asarray(values, np.float64)
    return float(v.mean()), float(1.96 * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
