"""Generation measures: Action2Motion's FID, accuracy, diversity and multimodality on the
classifier's features, and two motion-quality measures the paper lacks (foot skating,
jitter). numpy only."""
from __future__ import annotations

import numpy as np

from posegen_core.errors import PoseGenError
from posegen_core.geometry.skeleton import JOINT_NAMES
from posegen_core.motion.directing import heading


class EvaluationError(PoseGenError):
    """Missing models or data, or an unknown protocol."""


LABEL_MIXES = ("uniform", "data")  # the generated labels: an equal number per action, or the data's proportions


def sample_labels(action_of_windows: np.ndarray, actions: int, samples: int, mix: str) -> np.ndarray:
    """(samples,) sorted action labels: an equal number per action ("uniform"; samples // actions
    each), or in the proportions of action_of_windows ("data"; largest remainders rounded up)."""
    if mix == "uniform":
        return np.repeat(np.arange(actions), samples // actions)
    if mix != "data":
        raise EvaluationError(f"unknown label mix {mix!r}; valid: {', '.join(LABEL_MIXES)}")
    share = np.bincount(action_of_windows, minlength=actions) / len(action_of_windows)
    counts = np.floor(share * samples).astype(int)
    counts[np.argsort(counts - share * samples)[:samples - counts.sum()]] += 1
    return np.repeat(np.arange(actions), counts)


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


TOES = (JOINT_NAMES.index("left_foot"), JOINT_NAMES.index("right_foot"))


def foot_lift(joints: np.ndarray) -> float:
    """The lower toe's mean height (m) over its sequence's floor (the lowest its toes come),
    averaged over sequences: joints (B, T, 24, 3), Y-up. A few millimetres in a walk, whose one
    foot always stands; more where both feet leave the ground (a run's flight, or a walk whose
    pelvis bobs without its knees bending)."""
    low = np.asarray(joints, np.float64)[:, :, list(TOES), 1].min(axis=2)
    return float((low - low.min(axis=1, keepdims=True)).mean())


def toe_contact(joints: np.ndarray, fps: float, contact_height: float = 0.02) -> tuple[float, float]:
    """The share of toe frame pairs in contact and the toes' mean horizontal speed (m/s) in
    them: joints (B, T, 24, 3), Y-up. A toe (SMPL's `*_foot` joint) is in contact in a frame
    pair when it is within `contact_height` of its sequence's floor (the lowest toe point) in
    both frames."""
    toes = np.asarray(joints, np.float64)[:, :, TOES]  # (B, T, 2, 3)
    floor = toes[..., 1].min(axis=(1, 2), keepdims=True)
    low = toes[..., 1] - floor < contact_height
    contact = low[:, 1:] & low[:, :-1]
    speed = np.linalg.norm(np.diff(toes[..., [0, 2]], axis=1), axis=-1) * fps
    return float(contact.mean()), float(speed[contact].mean()) if contact.any() else 0.0


def leg_swing(joints: np.ndarray) -> float:
    """How far the legs swing (m): the standard deviation over frames of the horizontal
    distance between the two ankles, averaged over sequences. joints (B, T, 24, 3), Y-up.
    Stepping opens and closes that distance by tens of centimetres; gliding keeps it fixed."""
    j = np.asarray(joints, np.float64)
    apart = np.linalg.norm(j[:, :, FEET[0], [0, 2]] - j[:, :, FEET[1], [0, 2]], axis=-1)  # (B, T)
    return float(apart.std(axis=1).mean())


_J = {name: i for i, name in enumerate(JOINT_NAMES)}
# A swing counts as a step or a wave when the signal rises and falls again by this much (m).
SWING_THRESHOLD = 0.03


def ankle_distance(joints: np.ndarray) -> np.ndarray:
    """(..., T, 24, 3) Y-up joints -> (..., T) horizontal distance between the ankles (m)."""
    j = np.asarray(joints, np.float64)
    return np.linalg.norm(j[..., _J["left_ankle"], :][..., [0, 2]] - j[..., _J["right_ankle"], :][..., [0, 2]], axis=-1)


def count_swings(signal: np.ndarray, threshold: float = SWING_THRESHOLD) -> np.ndarray:
    """(..., T) -> (...,) the number of peaks that rise at least `threshold` above the lowest
    point since the previous peak and fall at least `threshold` below them afterwards: a
    hysteresis count that ignores wobbles smaller than the threshold."""
    x = np.asarray(signal, np.float64)
    flat = x.reshape(-1, x.shape[-1])
    low, high = flat[:, 0].copy(), flat[:, 0].copy()
    rising = np.zeros(len(flat), bool)  # a rise of >= threshold from `low` is under way, `high` its top
    count = np.zeros(len(flat), np.int64)
    for v in flat.T[1:]:
        high = np.where(rising, np.maximum(high, v), high)
        peaked = rising & (v <= high - threshold)
        count += peaked
        low = np.where(peaked, v, np.minimum(low, v))
        start = ~rising & (v >= low + threshold)
        rising = (rising & ~peaked) | start
        high = np.where(start, v, high)
    return count.reshape(x.shape[:-1])


def steps_per_window(joints: np.ndarray) -> float:
    """Mean number of steps per sequence: swings of the ankle distance. joints (B, T, 24, 3)."""
    return float(count_swings(ankle_distance(joints)).mean())


def relative_speed(joints: np.ndarray, joint: str, fps: float) -> float:
    """Mean speed (m/s) of a joint relative to the pelvis. joints (B, T, 24, 3)."""
    j = np.asarray(joints, np.float64)
    rel = j[:, :, _J[joint]] - j[:, :, _J["pelvis"]]
    return float(np.linalg.norm(np.diff(rel, axis=1), axis=-1).mean() * fps)


def heading_change_deg(joints: np.ndarray) -> float:
    """Mean signed heading change from first to last frame (degrees, + left). joints (B, T, 24, 3)."""
    h = heading(joints)
    return float(np.degrees(h[:, -1] - h[:, 0]).mean())


def wrist_sway(joints: np.ndarray, side: str = "right") -> np.ndarray:
    """(..., T, 24, 3) -> (..., T) the wrist's sideways position (m) relative to spine3 along
    the body's left axis (the hip line): the signal a wave swings."""
    j = np.asarray(joints, np.float64)
    left = j[..., _J["left_hip"], :] - j[..., _J["right_hip"], :]
    left[..., 1] = 0.0
    left /= np.maximum(np.linalg.norm(left, axis=-1, keepdims=True), 1e-9)
    return np.sum((j[..., _J[f"{side}_wrist"], :] - j[..., _J["spine3"], :]) * left, axis=-1)


def waves_per_window(joints: np.ndarray, side: str = "right") -> float:
    """Mean number of side-to-side wrist swings per sequence. joints (B, T, 24, 3)."""
    return float(count_swings(wrist_sway(joints, side)).mean())


def pose_diversity(joints: np.ndarray, rng: np.random.Generator | None = None, pairs: int = 200) -> float:
    """Mean distance (m) between the pelvis-relative joints of two samples, over frames,
    joints and all pairs (or `pairs` random pairs when there are many). joints (B, T, 24, 3)."""
    j = np.asarray(joints, np.float64)
    rel = j - j[:, :, :1]
    n = len(rel)
    if n < 2:
        return 0.0
    a, b = np.triu_indices(n, 1)
    if len(a) > pairs:
        pick = (rng or np.random.default_rng(0)).choice(len(a), pairs, replace=False)
        a, b = a[pick], b[pick]
    return float(np.mean([np.linalg.norm(rel[i] - rel[k], axis=-1).mean() for i, k in zip(a, b)]))


def ground_speed(joints: np.ndarray, fps: float) -> float:
    """Mean speed (m/s) of the pelvis over the ground. joints (B, T, 24, 3)."""
    j = np.asarray(joints, np.float64)
    return float(np.linalg.norm(np.diff(j[:, :, 0][..., [0, 2]], axis=1), axis=-1).mean() * fps)


def travel_direction_deg(joints: np.ndarray) -> float:
    """Where the body goes relative to where it faces at its first frame (degrees, mean over
    sequences as a direction): 0 forward, 180 backward, +90 towards its left. joints (B, T, 24, 3)."""
    j = np.asarray(joints, np.float64)
    step = j[:, -1, 0, [0, 2]] - j[:, 0, 0, [0, 2]]
    relative = np.arctan2(step[:, 0], step[:, 1]) - heading(j)[:, 0]
    weight = np.linalg.norm(step, axis=-1)
    return float(np.degrees(np.angle(np.sum(weight * np.exp(1j * relative)))))


def torso_lean_deg(joints: np.ndarray) -> float:
    """How far the trunk bends from upright at its deepest (degrees: pelvis to neck against
    +Y, the largest over frames, averaged over sequences): a bow's depth. joints (B, T, 24, 3)."""
    j = np.asarray(joints, np.float64)
    trunk = j[:, :, _J["neck"]] - j[:, :, _J["pelvis"]]
    cos = trunk[..., 1] / np.maximum(np.linalg.norm(trunk, axis=-1), 1e-12)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max(axis=1).mean())


def hand_height(joints: np.ndarray) -> float:
    """How high the hands go above the shoulders (m: the higher wrist's height over its
    shoulder, the largest over frames, averaged over sequences): a wave or a guiding arm."""
    j = np.asarray(joints, np.float64)
    above = np.maximum(j[:, :, _J["right_wrist"], 1] - j[:, :, _J["right_shoulder"], 1],
                       j[:, :, _J["left_wrist"], 1] - j[:, :, _J["left_shoulder"], 1])
    return float(above.max(axis=1).mean())


def nearest_distance(query: np.ndarray, bank: np.ndarray, chunk: int = 32) -> np.ndarray:
    """(Q,) for each query sequence the mean joint distance (m) to its nearest sequence in the
    bank: the pelvis-relative poses frame by frame, joints and frames averaged. query (Q, T,
    24, 3), bank (N, T, 24, 3), both turned alike (facing +Z at frame 0, as training windows
    and samples are). A generated motion as near its training data as a new real take is
    (held out) is real-looking; one much nearer replays the data."""
    return nearest_windows(query, bank, chunk)[0]


def nearest_windows(query: np.ndarray, bank: np.ndarray, chunk: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """nearest_distance's distances (Q,) and which bank sequence each is to (Q,) int."""
    rel = lambda x: (np.asarray(x, np.float32) - np.asarray(x, np.float32)[:, :, :1]).reshape(len(x), -1, 3)
    q, b = rel(query), rel(bank)
    best = np.full(len(q), np.inf)
    which = np.zeros(len(q), np.int64)
    for start in range(0, len(b), chunk):
        part = b[start:start + chunk]
        d = np.linalg.norm(q[:, None] - part[None], axis=-1).mean(axis=-1)  # (Q, chunk)
        nearer = d.min(axis=1) < best
        which[nearer] = start + d.argmin(axis=1)[nearer]
        best = np.minimum(best, d.min(axis=1))
    return best, which


def action_measures(joints: np.ndarray, fps: float) -> dict[str, float]:
    """The per-action motion measures of a set of sequences of one action (B, T, 24, 3):
    leg swing, steps, ankle and wrist speeds relative to the pelvis, heading change, wrist
    waves, sample diversity, jitter, foot skating and the lower foot's lift over the floor,
    speed and direction of travel, the trunk's lean and the hands' height."""
    return {
        "speed": ground_speed(joints, fps),
        "travel_deg": travel_direction_deg(joints),
        "lean_deg": torso_lean_deg(joints),
        "hand_height": hand_height(joints),
        "leg_swing": leg_swing(joints),
        "steps": steps_per_window(joints),
        "ankle_speed": 0.5 * (relative_speed(joints, "left_ankle", fps) + relative_speed(joints, "right_ankle", fps)),
        "turn_deg": heading_change_deg(joints),
        "right_wrist_waves": waves_per_window(joints, "right"),
        "right_wrist_speed": relative_speed(joints, "right_wrist", fps),
        "left_wrist_waves": waves_per_window(joints, "left"),
        "left_wrist_speed": relative_speed(joints, "left_wrist", fps),
        "pose_diversity": pose_diversity(joints),
        "jitter": jitter(joints, fps),
        "foot_skating": foot_skating(joints, fps),
        "foot_lift": foot_lift(joints),
    }


def jitter(joints: np.ndarray, fps: float) -> float:
    """Mean joint acceleration magnitude (m/s^2): |x[t+1] - 2 x[t] + x[t-1]| * fps^2."""
    j = np.asarray(joints, np.float64)
    return float(np.linalg.norm(j[:, 2:] - 2 * j[:, 1:-1] + j[:, :-2], axis=-1).mean() * fps * fps)


def mean_interval(values) -> tuple[float, float]:
    """Mean and the half-width of its 95% interval (1.96 standard errors), over repetitions."""
    v = np.asarray(values, np.float64)
    return float(v.mean()), float(1.96 * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
