"""The model's per-frame feature vector, shared by training (torch) and the numpy sampler.

A frame is 72 numbers: the root as (dx, y, dz), the pelvis's horizontal step since the
previous frame and its height, then the Lie vectors of joints 1..23 (69 numbers). The
root is a step rather than Action2Motion's absolute position so that sequences longer than
the trained 60 frames stay inside the range the model has seen.
"""
from __future__ import annotations

import numpy as np

from .skeleton import NUM_JOINTS

FEATURE_DIM = 3 + 3 * (NUM_JOINTS - 1)


def lie_to_features(root_translation: np.ndarray, lie: np.ndarray) -> np.ndarray:
    """(..., T, 3) root, (..., T, 24, 3) Lie -> (..., T, 72) features."""
    root = np.asarray(root_translation, dtype=np.float64)
    step = np.diff(root, axis=-2, prepend=root[..., :1, :])
    step[..., 1] = root[..., 1]
    bones = np.asarray(lie)[..., 1:, :].reshape(lie.shape[:-2] + (3 * (NUM_JOINTS - 1),))
    return np.concatenate([step, bones], axis=-1)


def features_to_lie(features: np.ndarray, start_xz: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(..., T, 72) features -> root_translation (..., T, 3) float64, lie (..., T, 24, 3) in
    the features' own float type if float32 (the sampler's: the kinematics run in float32 and
    read it without a float64 copy), else float64.

    The horizontal steps are summed from `start_xz` ((..., 2), default the origin).
    """
    f = np.asarray(features)  # float32 from the sampler: each part is cast once, where it is copied
    root = np.cumsum(f[..., :3], axis=-2, dtype=np.float64)
    root[..., 1] = f[..., 1]
    if start_xz is not None:
        root[..., [0, 2]] += np.asarray(start_xz)[..., None, :]
    lie = np.empty(f.shape[:-1] + (NUM_JOINTS, 3), np.float32 if f.dtype == np.float32 else np.float64)
    lie[..., 0, :] = 0.0
    lie[..., 1:, :] = f[..., 3:].reshape(f.shape[:-1] + (NUM_JOINTS - 1, 3))
    return root, lie
