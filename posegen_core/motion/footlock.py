"""Foot contact cleanup: find where each foot is planted and pin it there by two-bone leg IK.

A foot is in contact while its toe joint (SMPL's `*_foot`, the ball of the foot) is near the
lowest point it reaches around then and slow. During a contact the toe is held at one point
(the contact's mean ground position, its lowest height); the ankle follows so that the foot
keeps its world orientation, and the hip and knee rotations are solved analytically to reach
the ankle, the knee staying in the leg's own plane. The correction fades in and out over a
few frames beside each contact (smoothstep), and the leg's reach is softened near full
extension so that the knee never snaps straight. The pelvis, spine, arms and the feet's world
orientations are left as they were.

Y-up metres, as everywhere in posegen_core.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import PoseGenError
from ..geometry import rotations as rot
from ..geometry.kinematics import rig_world_matrices
from ..geometry.skeleton import JOINT_NAMES
from .motion import Motion

_J = {name: i for i, name in enumerate(JOINT_NAMES)}
LEGS = {side: (_J[f"{side}_hip"], _J[f"{side}_knee"], _J[f"{side}_ankle"], _J[f"{side}_foot"])
        for side in ("left", "right")}


class FootLockError(PoseGenError):
    """Foot-lock settings out of range."""


@dataclasses.dataclass(frozen=True)
class FootLockOptions:
    """contact_height: a toe lower than this (m) above the clip's floor can be in contact.
    contact_speed: ... and slower than this (m/s, horizontal).
    min_contact_frames: shorter contacts are ignored.
    blend_frames: frames over which the correction fades in before and out after a contact.
    """

    contact_height: float = 0.05
    contact_speed: float = 0.7
    min_contact_frames: int = 2
    blend_frames: int = 2

    def __post_init__(self) -> None:
        if not (self.contact_height > 0 and self.contact_speed > 0):
            raise FootLockError(f"foot lock: contact_height and contact_speed must be positive, got "
                                f"{self.contact_height} m and {self.contact_speed} m/s")
        if self.min_contact_frames < 1 or self.blend_frames < 0:
            raise FootLockError(f"foot lock: min_contact_frames must be >= 1 and blend_frames >= 0, got "
                                f"{self.min_contact_frames} and {self.blend_frames}")


def toe_contacts(joints: np.ndarray, fps: float, options: FootLockOptions = FootLockOptions()) -> np.ndarray:
    """joints (T, 24, 3) -> (T, 2) bool: left and right toe planted."""
    toes = np.asarray(joints, np.float64)[:, [LEGS["left"][3], LEGS["right"][3]]]  # (T, 2, 3)
    floor = toes[..., 1].min()
    if len(toes) > 1:
        speed = np.linalg.norm(np.gradient(toes[..., [0, 2]], axis=0), axis=-1) * fps
    else:
        speed = np.zeros(toes.shape[:2])
    contact = (toes[..., 1] - floor < options.contact_height) & (speed < options.contact_speed)
    for side in range(2):
        for start, stop in _runs(contact[:, side]):
            if stop - start < options.min_contact_frames:
                contact[start:stop, side] = False
    return contact


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(T,) bool -> [(start, stop)] of its runs of True."""
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def toe_corrections(toes: np.ndarray, contact: np.ndarray, blend_frames: int) -> np.ndarray:
    """How far to move one toe in each frame: toes (T, 3), contact (T,) -> (T, 3).

    In a contact the toe goes to the contact's pin (mean ground position, lowest height);
    between contacts the corrections of the neighbouring contacts fade out over
    `blend_frames` (and cross-fade where the gap is shorter than two blends).
    """
    frames = len(toes)
    correction = np.zeros((frames, 3))
    runs = _runs(contact)
    edge_fix: list[tuple[np.ndarray, np.ndarray]] = []  # (correction at start, at end - 1)
    for start, stop in runs:
        # Half-way between where the toe lands and where it lifts: the smallest largest
        # correction at the contact's ends, which the blends then carry.
        pin = 0.5 * (toes[start] + toes[stop - 1])
        pin[1] = toes[start:stop, 1].min()
        correction[start:stop] = pin - toes[start:stop]
        edge_fix.append((correction[start], correction[stop - 1]))
    if blend_frames == 0 or not runs:
        return correction
    t = np.arange(frames)
    for i, (_start, stop) in enumerate(runs):
        # Fade out after this contact, up to the next one.
        gap_end = runs[i + 1][0] if i + 1 < len(runs) else frames
        gap = np.arange(stop, gap_end)
        if len(gap) == 0:
            continue
        after = edge_fix[i][1]
        if i + 1 < len(runs) and len(gap) <= 2 * blend_frames:
            w = _smoothstep((t[gap] - stop + 1) / (len(gap) + 1))[:, None]
            correction[gap] = (1 - w) * after + w * edge_fix[i + 1][0]
        else:
            correction[gap] += _smoothstep(1 - (t[gap] - stop + 1) / (blend_frames + 1))[:, None] * after
    for i, (start, _stop) in enumerate(runs):
        # Fade in before this contact, unless the gap before it was cross-faded above.
        gap_start = runs[i - 1][1] if i > 0 else 0
        if i > 0 and start - gap_start <= 2 * blend_frames:
            continue
        gap = np.arange(gap_start, start)
        correction[gap] += _smoothstep(1 - (start - t[gap]) / (blend_frames + 1))[:, None] * edge_fix[i][0]
    return correction


def two_bone_knee(hip: np.ndarray, knee: np.ndarray, target: np.ndarray, upper: np.ndarray,
                  lower: np.ndarray, softness: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Analytic two-bone IK: hip, knee, target (..., 3), bone lengths upper, lower (...,) ->
    the new knee and the reached ankle (..., 3).

    The knee stays in the plane of hip, target and the old knee. Within `softness` (a share
    of the leg's length) of full extension the reach eases exponentially towards the full
    length instead of snapping straight; targets too close are pushed out to the shortest
    reach.
    """
    to_target = target - hip
    dist = np.linalg.norm(to_target, axis=-1)
    direction = to_target / np.maximum(dist, 1e-9)[..., None]
    full = upper + lower
    soft = softness * full
    knee_start = full - soft
    reach = np.where(dist > knee_start, full - soft * np.exp(-(dist - knee_start) / np.maximum(soft, 1e-9)), dist)
    reach = np.maximum(reach, np.abs(upper - lower) + 1e-6)
    # The knee's side: the old knee's offset perpendicular to the hip-target line.
    old = knee - hip
    side = old - np.sum(old * direction, axis=-1, keepdims=True) * direction
    side_len = np.linalg.norm(side, axis=-1, keepdims=True)
    fallback = np.cross(direction, np.array([1.0, 0.0, 0.0]))  # a straight leg: bend forward (+Z)
    side = np.where(side_len > 1e-6, side / np.maximum(side_len, 1e-12), fallback)
    cos_hip = np.clip((upper ** 2 + reach ** 2 - lower ** 2) / (2 * upper * reach), -1.0, 1.0)
    new_knee = hip + upper[..., None] * (cos_hip[..., None] * direction + np.sqrt(1 - cos_hip ** 2)[..., None] * side)
    return new_knee, hip + reach[..., None] * direction


def foot_lock(motion: Motion, options: FootLockOptions = FootLockOptions()) -> Motion:
    """The motion with planted feet pinned (see the module's docstring); rotations and joints
    stay consistent (the result is built from rotations by rig FK). metadata["foot_lock"]
    records the options and each foot's share of contact frames."""
    joints = motion.joints
    world = rig_world_matrices(motion.local_quat_wxyz)  # (T, 24, 3, 3)
    local = rot.quat_wxyz_to_matrix(motion.local_quat_wxyz)
    contact = toe_contacts(joints, motion.fps, options)
    lengths = motion.bone_lengths
    for side_index, (hip, knee, ankle, toe) in enumerate(LEGS.values()):
        if not contact[:, side_index].any():
            continue
        move = toe_corrections(joints[:, toe], contact[:, side_index], options.blend_frames)
        frames = np.flatnonzero(np.linalg.norm(move, axis=-1) > 1e-9)
        h, k, a = joints[frames, hip], joints[frames, knee], joints[frames, ankle]
        upper = np.full(len(frames), lengths[knee])
        lower = np.full(len(frames), lengths[ankle])
        new_knee, new_ankle = two_bone_knee(h, k, a + move[frames], upper, lower)
        turn_hip = rot.rotation_between(k - h, new_knee - h)  # (F, 3, 3), world frame
        hip_world = turn_hip @ world[frames, hip]
        swung_ankle = np.einsum("fij,fj->fi", turn_hip, a - k)
        knee_world = rot.rotation_between(swung_ankle, new_ankle - new_knee) @ turn_hip @ world[frames, knee]
        parent = world[frames, 0]  # the hips hang from the pelvis
        local[frames, hip] = np.swapaxes(parent, -1, -2) @ hip_world
        local[frames, knee] = np.swapaxes(hip_world, -1, -2) @ knee_world
        # The ankle keeps its world rotation, so the foot keeps its orientation.
        local[frames, ankle] = np.swapaxes(knee_world, -1, -2) @ world[frames, ankle]
    quats = rot.matrix_to_quat_wxyz(local)
    quats *= np.where(np.sum(quats * motion.local_quat_wxyz, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    metadata = {**motion.metadata, "foot_lock": {**dataclasses.asdict(options),
                                                 "contact_share": [round(float(s), 4) for s in contact.mean(axis=0)]}}
    return Motion.from_rotations(motion.root_translation, quats, motion.rest_offsets, motion.fps,
                                 action=motion.action, style=motion.style, metadata=metadata)
