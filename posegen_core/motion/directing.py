"""Directed motion: a generated Motion put on a path, made a seamless loop, kept in place, or
started from and ended in given poses.

Everything here works on a finished Motion and is exact where it can be: the root follows
the path's curve, a loop's last frame flows into its first, a given pose is the first (last)
frame to the float. The body's own movement (the steps, the sway, the arms) is the model's;
what changes is where the body is and where it faces, frame by frame, and near given poses a
blend into them. Foot lock (footlock.py) afterwards plants the feet that the re-placing moves.

Conventions: Y-up metres; headings are yaw angles about +Y, 0 facing +Z, positive turning
towards +X (the body's left at rest), as heading measures them. A path is waypoints
(K, 2) of (x, z) on the ground.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import PoseGenError
from ..geometry import rotations as rot
from ..geometry.features import features_to_lie
from ..geometry.lie import lie_to_joints
from ..geometry.skeleton import JOINT_NAMES, NUM_JOINTS
from .motion import Motion, drawn_style_metadata

MAX_COORDINATE_M = 10_000.0  # a waypoint beyond 10 km is a unit mistake, not a set
CORNER_RADIUS_M = 0.25       # the path's corners are rounded over about this much of it
TRAVEL_SMOOTHING_S = 0.5     # the body's travel, its steps' sway smoothed away, over this long
MIN_TRAVEL_M_PER_S = 0.25    # slower than this on average, an action does not travel (waves, bows)
MAX_SWAY_M = 0.08            # on a path, the pelvis strays at most this far from its smoothed travel
BLEND_S = 0.75               # a given pose blends into the generated motion over this long at least,
BLEND_SPEED = 1.0            # and longer where a joint would move faster than this (m/s) only to blend


class DirectionError(PoseGenError):
    """A path, loop or pose request that cannot be met as given."""


# ------------------------------------------------------------------ small geometry

def yaw_to_quat_wxyz(yaw: np.ndarray) -> np.ndarray:
    """(...,) yaw angles about +Y (radians) -> (..., 4) quaternions (w, x, y, z)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    q = np.zeros(yaw.shape + (4,))
    q[..., 0], q[..., 2] = np.cos(yaw / 2), np.sin(yaw / 2)
    return q


def rotate_xz(xz: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(..., 2) ground vectors (x, z) turned by (...,) yaw about +Y -> (..., 2)."""
    xz = np.asarray(xz, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * xz[..., 0] + s * xz[..., 1], -s * xz[..., 0] + c * xz[..., 1]], axis=-1)


def direction_to_heading(xz: np.ndarray) -> np.ndarray:
    """(..., 2) ground directions -> (...,) headings (radians)."""
    xz = np.asarray(xz, dtype=np.float64)
    return np.arctan2(xz[..., 0], xz[..., 1])


def smooth(values: np.ndarray, sigma: float, wrap: bool = False) -> np.ndarray:
    """Gaussian smoothing along axis 0 with standard deviation `sigma` samples; past the ends
    the values go on as their point reflection (a straight line stays itself to the end), or
    wrap round for a closed curve. (N, ...) -> (N, ...)."""
    values = np.asarray(values, dtype=np.float64)
    if sigma <= 0 or len(values) < 2:
        return values.copy()
    radius = min(int(np.ceil(3 * sigma)), len(values) - 1)
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    pad = [(radius, radius)] + [(0, 0)] * (values.ndim - 1)
    padded = np.pad(values, pad, mode="wrap") if wrap else np.pad(values, pad, mode="reflect", reflect_type="odd")
    out = np.zeros_like(values)
    for k, w in enumerate(kernel):
        out += w * padded[k:k + len(values)]
    return out


def smoothstep(x: np.ndarray) -> np.ndarray:
    """0 -> 0, 1 -> 1, flat at both ends (3x^2 - 2x^3), clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def heading(joints: np.ndarray) -> np.ndarray:
    """(..., T, 24, 3) -> (..., T) the body's yaw about +Y (radians, unwrapped over frames) from
    the hip line: 0 facing +Z, positive turning left (towards +X)."""
    j = np.asarray(joints, np.float64)
    left = j[..., JOINT_NAMES.index("left_hip"), :] - j[..., JOINT_NAMES.index("right_hip"), :]
    # forward = left x up = (-left_z, 0, left_x)
    return np.unwrap(np.arctan2(-left[..., 2], left[..., 0]), axis=-1)


def facing(motion: Motion) -> np.ndarray:
    """(T,) the body's heading each frame (radians, unwrapped)."""
    return heading(motion.joints)


def _rebuilt(motion: Motion, root: np.ndarray, quats: np.ndarray, **metadata) -> Motion:
    return Motion.from_rotations(root, quats, motion.rest_offsets, motion.fps, action=motion.action,
                                 style=motion.style, metadata={**motion.metadata, **metadata})


def turned_and_moved(motion: Motion, yaw: np.ndarray | float, pivot_xz: np.ndarray, target_xz: np.ndarray) -> Motion:
    """Each frame t turned by yaw[t] about the vertical through pivot_xz[t], which is moved to
    target_xz[t]. yaw (T,) or scalar, pivot_xz and target_xz (T, 2) or (2,)."""
    frames = motion.num_frames
    yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), (frames,))
    pivot = np.broadcast_to(np.asarray(pivot_xz, dtype=np.float64), (frames, 2))
    target = np.broadcast_to(np.asarray(target_xz, dtype=np.float64), (frames, 2))
    # A turn about the vertical and a shift move every joint rigidly: no forward kinematics needed.
    joints = motion.joints.copy()
    joints[..., [0, 2]] = rotate_xz(joints[..., [0, 2]] - pivot[:, None], yaw[:, None]) + target[:, None]
    quats = motion.local_quat_wxyz.copy()
    quats[:, 0] = rot.quat_wxyz_multiply(yaw_to_quat_wxyz(yaw), quats[:, 0])
    return dataclasses.replace(motion, joints=joints, root_translation=joints[:, 0], local_quat_wxyz=quats)


# ------------------------------------------------------------------ paths

@dataclasses.dataclass(frozen=True)
class Path:
    """A smoothed ground path: points (N, 2) about 2 cm apart, their arc length (N,) and the
    heading of the tangent (N,)."""

    points: np.ndarray
    arc_length: np.ndarray
    tangent_heading: np.ndarray

    @property
    def length(self) -> float:
        return float(self.arc_length[-1])

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (..., 2) and tangent headings (...,) at arc lengths s (...,), clipped to the path."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        xz = np.stack([np.interp(s, self.arc_length, self.points[:, k]) for k in (0, 1)], axis=-1)
        return xz, np.interp(s, self.arc_length, self.tangent_heading)

    def distance_to(self, xz: np.ndarray) -> np.ndarray:
        """(..., 2) ground points -> (...,) their distance to the path (to its sampled points)."""
        xz = np.asarray(xz, dtype=np.float64)
        flat = xz.reshape(-1, 2)
        d = np.sqrt(((flat[:, None, :] - self.points[None, :, :]) ** 2).sum(-1)).min(axis=1)
        return d.reshape(xz.shape[:-1])


def check_waypoints(waypoints, source: str = "path") -> np.ndarray:
    """Waypoints as a (K, 2) float array of (x, z); DirectionError naming the problem otherwise."""
    try:
        points = np.asarray(waypoints, dtype=np.float64)
    except (TypeError, ValueError):
        raise DirectionError(f"{source}: waypoints must be a list of [x, z] pairs of numbers") from None
    if points.ndim != 2 or points.shape[1] != 2:
        raise DirectionError(f"{source}: waypoints must be a list of [x, z] pairs, got an array of shape {points.shape}")
    if len(points) < 2:
        raise DirectionError(f"{source}: a path needs at least two waypoints, got {len(points)}")
    bad = np.argwhere(~np.isfinite(points))
    if len(bad):
        raise DirectionError(f"{source}: waypoint {int(bad[0, 0])} is not a finite number")
    far = np.argwhere(np.abs(points) > MAX_COORDINATE_M)
    if len(far):
        raise DirectionError(f"{source}: waypoint {int(far[0, 0])} lies beyond {MAX_COORDINATE_M / 1000:g} km "
                             f"({points[far[0, 0]].tolist()}); waypoints are in metres")
    return points


def make_path(waypoints, corner_radius: float = CORNER_RADIUS_M, spacing: float = 0.02) -> Path:
    """The polyline through the waypoints (K, 2), sampled every `spacing` metres and smoothed
    so that its corners round over about `corner_radius`; its ends stay at the first and last
    waypoints. A path whose last waypoint is its first is closed (a loop round a circle)."""
    points = check_waypoints(waypoints)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
    points = points[keep]
    if len(points) < 2:
        raise DirectionError("path: all waypoints are the same point; a path needs some length")
    closed = len(points) > 2 and np.linalg.norm(points[-1] - points[0]) < 1e-6
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    samples = max(int(np.ceil(s[-1] / spacing)) + 1, 2)
    s_even = np.linspace(0.0, s[-1], samples)
    dense = np.stack([np.interp(s_even, s, points[:, k]) for k in (0, 1)], axis=-1)
    sigma = corner_radius / (s[-1] / (samples - 1))
    if closed:
        smoothed = smooth(dense[:-1], sigma, wrap=True)
        smoothed = np.concatenate([smoothed, smoothed[:1]])
    else:
        # Hold the ends: smooth the offset from the straight chord, which is zero at both ends.
        chord = dense[0] + (s_even / s_even[-1])[:, None] * (dense[-1] - dense[0])
        offset = smooth(dense - chord, sigma)
        ramp = smoothstep(np.minimum(s_even, s_even[-1] - s_even) / max(corner_radius, 1e-9))[:, None]
        smoothed = chord + offset * ramp + (dense - chord) * (1 - ramp)
    steps = np.diff(smoothed, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(steps, axis=1))])
    heading = np.unwrap(direction_to_heading(np.concatenate([steps, steps[-1:]])))
    return Path(smoothed, arc, heading)


def travel(motion: Motion, smoothing_s: float = TRAVEL_SMOOTHING_S) -> tuple[np.ndarray, np.ndarray]:
    """The body's travel over the ground without its steps' sway: base (T, 2) the smoothed
    pelvis path, and progress (T,) the distance along it so far (metres)."""
    base = smooth(motion.root_translation[:, [0, 2]], smoothing_s * motion.fps)
    progress = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(base, axis=0), axis=1))])
    return base, progress


def travel_speed(motion: Motion) -> float:
    """Mean speed over the ground (m/s) of the smoothed pelvis."""
    _, progress = travel(motion)
    return float(progress[-1] / max(motion.duration, 1e-9))


def travel_direction(motion: Motion) -> float:
    """The direction the body travels in, relative to where it faces (radians; 0 forward, pi
    backward, +pi/2 towards its left), averaged over the motion weighted by speed."""
    base, _ = travel(motion)
    step = np.diff(base, axis=0)
    weight = np.linalg.norm(step, axis=1)
    relative = direction_to_heading(step) - smooth(facing(motion), TRAVEL_SMOOTHING_S * motion.fps)[:-1]
    return float(np.angle(np.sum(weight * np.exp(1j * relative))))


def follow_path(motion: Motion, path: Path) -> Motion:
    """The motion carried along `path`: its own travel (smoothed pelvis path) is laid onto the
    path's curve from the path's start, stretched so that the last frame reaches the path's
    end, and the body turned each frame so that its direction of travel follows the tangent
    (a walk faces along the path, a walk-back backs along it). The steps' sway and the body's
    own small turns in each stride are kept. DirectionError if the motion does not travel."""
    speed = travel_speed(motion)
    if speed < MIN_TRAVEL_M_PER_S:
        raise DirectionError(f"{motion.action or 'this motion'} does not travel (its pelvis moves {speed:.2f} m/s "
                             f"over the ground, under {MIN_TRAVEL_M_PER_S} m/s): a path needs a walk, run or "
                             "other locomotion")
    base, progress = travel(motion)
    # The steps' sway about the travel stays; a wider swerve of the sample's own (a run that
    # veers 20 cm for a stride) would leave the path: held within MAX_SWAY_M of it.
    offset = motion.root_translation[:, [0, 2]] - base
    size = np.linalg.norm(offset, axis=1, keepdims=True)
    if (size > MAX_SWAY_M).any():
        root = motion.root_translation.copy()
        root[:, [0, 2]] = base + offset * np.minimum(1.0, MAX_SWAY_M / np.maximum(size, 1e-12))
        motion = _rebuilt(motion, root, motion.local_quat_wxyz)
    along = progress * (path.length / max(progress[-1], 1e-9))
    target, tangent = path.at(along)
    body = smooth(facing(motion), TRAVEL_SMOOTHING_S * motion.fps)
    yaw = tangent - (body + travel_direction(motion))
    moved = turned_and_moved(motion, yaw, base, target)
    return dataclasses.replace(moved, metadata={**moved.metadata, "path_length_m": path.length})


def frames_for_path(path: Path, speed: float, fps: float) -> int:
    """How many frames a motion at `speed` (m/s) takes to cover the path."""
    if not (np.isfinite(speed) and speed > 0):
        raise DirectionError(f"speed must be a positive number of metres per second, got {speed!r}")
    return max(int(np.ceil(path.length / speed * fps)) + 1, 2)


# ------------------------------------------------------------------ in place and loops

def in_place(motion: Motion) -> Motion:
    """The motion with its travel over the ground removed: the pelvis keeps its sway about
    the origin but goes nowhere (a loop's travel, a straight line per cycle, is removed exactly)."""
    if motion.metadata.get("loop"):
        root_xz = motion.root_translation[:, [0, 2]]
        per_frame = np.asarray(motion.metadata["loop_travel_m"]) / motion.num_frames
        drift = root_xz[0] + np.arange(motion.num_frames)[:, None] * per_frame
    else:
        drift, _ = travel(motion)
    root = motion.root_translation.copy()
    root[:, [0, 2]] -= drift
    extra = {"loop_travel_m": [0.0, 0.0]} if motion.metadata.get("loop") else {}
    return _rebuilt(motion, root, motion.local_quat_wxyz, in_place=True, **extra)


def joints_to_body_frame(joints: np.ndarray) -> np.ndarray:
    """(..., T, 24, 3) joints -> the same relative to the pelvis on the ground (its x and z),
    turned so the body faces +Z each frame."""
    rel = joints - joints[..., :1, :] * np.array([1.0, 0.0, 1.0])
    h = heading(joints)
    xz = rotate_xz(rel[..., [0, 2]], -h[..., None])
    return np.stack([xz[..., 0], rel[..., 1], xz[..., 1]], axis=-1)


def loop_cut(joints: np.ndarray, frames: int, search: float = 0.25) -> tuple[int, int]:
    """(start, length): the stretch of a motion's joints (T, 24, 3) whose end flows best into
    its start, of about `frames` frames (within +-search of it): the pose and the joints'
    velocities (in the body's own frame) at start and start + length as alike as the motion
    allows, and little natural change of velocity at the last frame."""
    pose = joints_to_body_frame(joints)
    vel = np.diff(pose, axis=0)
    change = np.linalg.norm(np.diff(vel, axis=0), axis=-1).mean(axis=1)  # (T - 2,) how much each frame's velocity changes
    lo, hi = max(2, int(frames * (1 - search))), int(np.ceil(frames * (1 + search)))
    best, best_cost = (0, frames), np.inf
    for length in range(lo, hi + 1):
        starts = np.arange(1, len(joints) - 2 - length)
        if len(starts) == 0:
            continue
        d_pose = np.linalg.norm(pose[starts] - pose[starts + length], axis=-1).mean(axis=1)
        d_vel = np.linalg.norm(vel[starts] - vel[starts + length], axis=-1).mean(axis=1) * 6.0
        # The seam keeps what the closing cannot smooth: the closing gives the last frame's step
        # into the seam the start's velocity, so the motion's own change of velocity at the last
        # frame stays (a foot striking the floor there, a wrist at the end of its swing).
        d_change = change[starts + length - 2] * 40.0
        # and the step across the seam is the start's own: best where the body moves slowly (a
        # wave cut mid-swing steps twice its median step there)
        d_speed = np.linalg.norm(vel[starts], axis=-1).mean(axis=1) * 6.0
        cost = d_pose + d_vel + d_change + d_speed + 1e-3 * np.abs(length - frames) / frames
        i = int(np.argmin(cost))
        if cost[i] < best_cost:
            best, best_cost = (int(starts[i]), length), float(cost[i])
    return best


# The span (s) before the seam over which a loop's velocity mismatch is closed (closing_curve).
# Over the cycle's second half the bump grows with the cycle: closing a run's legs over 30 frames
# made them swing 1.15x the cut's own (1.36x in one of 8 seeds); over 0.8 s, 1.02x (1.18x), with the
# seam's velocity jump still under 1.2x the median change and the jitter as the cut's.
VELOCITY_CLOSING_S = 0.8


def closing_curve(mismatch: np.ndarray, velocity_mismatch: np.ndarray, length: int,
                  velocity_frames: int | None = None) -> np.ndarray:
    """The correction that closes a loop of `length` frames: c (length, ...) with c = 0 and
    flat at the first frame, and at the frame after the last (the first again) c = -mismatch
    with slope -velocity_mismatch per frame, so that both the value and its velocity flow
    through the seam. The value's part eases in over the whole cycle (smoothstep); the
    velocity's part is a bump over the last `velocity_frames` frames (at least 2; None, or more
    than half the cycle: its second half). The bump's height is about 0.15 x velocity_mismatch per frame
    of its span: spread over all the cycle, a velocity mismatch of a few degrees per frame grew
    into tens of degrees mid-cycle and made a walk loop's legs swing 1.3x wider.
    mismatch, velocity_mismatch (...)."""
    shape = (length,) + (1,) * np.ndim(mismatch)
    s = (np.arange(length) / length).reshape(shape)
    d, v = np.asarray(mismatch, dtype=np.float64), np.asarray(velocity_mismatch, dtype=np.float64)
    k = max(2, length // 2 if velocity_frames is None else min(length // 2, velocity_frames))
    u = np.minimum((length - np.arange(length)) / k, 1.0).reshape(shape)  # 1 -> 0 over the last k frames
    # Scaled so that the last frame's step into the seam is -v exactly (unscaled: (1 - 1/k)^2 of it).
    return -d * (3 * s ** 2 - 2 * s ** 3) + v * k * u * (1 - u) ** 2 / (1 - 1 / k) ** 2


def make_loop(motion: Motion, frames: int) -> Motion:
    """A seamless cycle of about `frames` frames cut from `motion` (which should be longer:
    loop_cut searches it): the frame after the last would be the first again. What is left of
    the difference between the cut's end and its start, in each joint's rotation, the pelvis
    height and its step over the ground, and in their velocities, is closed over the cycle
    (closing_curve), so neither the pose nor its velocity jumps at the seam; the heading's
    remainder goes with the pelvis's rotation, which turns the steps with it. The pelvis
    travels the same straight distance each cycle (metadata loop_travel_m: the (x, z) a game
    engine adds per cycle)."""
    start, length = loop_cut(motion.joints, frames)
    end = start + length  # the frame the loop returns to its start at
    q = motion.local_quat_wxyz
    log_delta = lambda a, b: rot.quat_wxyz_to_axis_angle(rot.quat_wxyz_multiply(a, rot.quat_wxyz_conjugate(b)))
    mismatch = log_delta(q[end], q[start])  # (24, 3)
    velocity_mismatch = log_delta(q[end], q[end - 1]) - log_delta(q[start + 1], q[start])
    span = max(2, int(round(VELOCITY_CLOSING_S * motion.fps)))
    correction = rot.axis_angle_to_quat_wxyz(closing_curve(mismatch, velocity_mismatch, length, span))
    quats = rot.quat_wxyz_multiply(correction, q[start:end])
    heading_before = facing(motion)[start:end]
    root = motion.root_translation[start:end + 1].copy()
    height = root[:, 1]
    root = root[:length]
    root[:, 1] += closing_curve(height[-1] - height[0], (height[-1] - height[-2]) - (height[1] - height[0]), length, span)
    looped = _rebuilt(motion, root, quats)
    # The pelvis's steps turn with the heading the correction took away, and the last step
    # flows into the first.
    turn = facing(looped) - heading_before
    steps = np.diff(motion.root_translation[start:end + 1, [0, 2]], axis=0)
    steps = rotate_xz(steps, np.concatenate([turn, turn[-1:]])[:length])
    slope = closing_curve(np.zeros(2), steps[-1] - steps[0], length + 1, span)
    steps = steps + np.diff(slope, axis=0)
    xz = motion.root_translation[start, [0, 2]] + np.concatenate([[[0.0, 0.0]], np.cumsum(steps[:-1], axis=0)])
    root[:, [0, 2]] = xz
    return _rebuilt(motion, root, quats, loop=True, loop_travel_m=steps.sum(axis=0).tolist(), loop_cut=[start, length])


def seam_jumps(motion: Motion) -> dict[str, float]:
    """How much a loop jumps where it wraps round (its last frame into its first, moved on by
    the cycle's travel), each over the motion's own frame-to-frame change: "position", the
    joints' step across the seam over the larger of the median step and the mean of the two
    steps beside the seam (a seam in a wave's fast phase steps as its neighbours do, however
    still the rest of the wave is: measured, 1.41 mm between 1.25 and 1.39, the wave's median
    0.85), and "velocity", the change of their velocity there over the median change."""
    shift = np.zeros(3)
    shift[[0, 2]] = motion.metadata.get("loop_travel_m", [0.0, 0.0])
    p = motion.joints
    wrap = p[0] + shift - p[-1]
    v = np.diff(p, axis=0)
    step = np.linalg.norm(v, axis=-1).mean(axis=1)
    change = np.linalg.norm(np.diff(v, axis=0), axis=-1).mean(axis=1)
    seam_change = max(np.linalg.norm(wrap - v[-1], axis=-1).mean(), np.linalg.norm(v[0] - wrap, axis=-1).mean())
    beside = 0.5 * (step[0] + step[-1])
    return {"position": float(np.linalg.norm(wrap, axis=-1).mean() / max(np.median(step), beside, 1e-12)),
            "velocity": float(seam_change / max(np.median(change), 1e-12))}


# ------------------------------------------------------------------ from and to given poses

def pose_of(motion: Motion, frame: int, source: str = "motion") -> Motion:
    """Frame `frame` of `motion` (negative counts from the end) as a one-frame Motion, with
    the motion's skeleton. DirectionError naming the frames there are otherwise."""
    if not isinstance(frame, (int, np.integer)) or isinstance(frame, bool):
        raise DirectionError(f"{source}: the pose's frame must be a whole number, got {frame!r}")
    if not -motion.num_frames <= frame < motion.num_frames:
        raise DirectionError(f"{source}: no frame {frame}; it holds frames 0 to {motion.num_frames - 1}")
    f = int(frame) % motion.num_frames
    return Motion.from_rotations(motion.root_translation[f:f + 1], motion.local_quat_wxyz[f:f + 1], motion.rest_offsets,
                                 motion.fps, action=motion.action, style=motion.style,
                                 metadata={"pose_of": source, "frame": f})


def pose_features(pose: Motion) -> np.ndarray:
    """(72,) the model's features of a pose's first frame, turned to face +Z over the origin
    as the training windows start: what Generator.generate(first_pose=...) starts from."""
    from ..geometry import lie
    from ..geometry.features import lie_to_features
    from .retarget import canonical_facing

    root, lie_params = lie.joints_to_lie(canonical_facing(pose.joints[:1]))
    return lie_to_features(root, lie_params)[0].astype(np.float32)


def _leg_length(rest_offsets: np.ndarray) -> float:
    """The left thigh and shin (the knee's and the ankle's rest offsets), metres."""
    lengths = np.linalg.norm(rest_offsets, axis=-1)
    return float(lengths[4] + lengths[7])


def joints_to_skeleton(joints: np.ndarray, from_rest: np.ndarray, to_rest: np.ndarray) -> np.ndarray:
    """(..., T, 24, 3) joints of a skeleton with rest offsets from_rest -> the same pose on
    to_rest (24, 3): each bone keeps its world direction, with to_rest's lengths; the pelvis's
    height and travel scale with the legs."""
    from ..geometry.kinematics import local_to_world
    from ..geometry.skeleton import PARENTS

    rest = np.asarray(to_rest, dtype=np.float64)
    scale = _leg_length(rest) / max(_leg_length(np.asarray(from_rest, dtype=np.float64)), 1e-9)
    lengths = np.linalg.norm(rest, axis=-1)
    offsets = np.zeros_like(joints)
    offsets[..., 0, :] = joints[..., 0, :] * scale
    bones = joints[..., 1:, :] - joints[..., PARENTS[1:], :]
    offsets[..., 1:, :] = bones / np.maximum(np.linalg.norm(bones, axis=-1, keepdims=True), 1e-12) * lengths[1:, None]
    return local_to_world(PARENTS, offsets)[0]


def on_skeleton(motion: Motion, rest_offsets: np.ndarray) -> Motion:
    """The motion on another skeleton (a given pose's): joints_to_skeleton, then the rig's
    rotations for it."""
    return Motion.from_joints(joints_to_skeleton(motion.joints, motion.rest_offsets, rest_offsets), motion.fps,
                              rest_offsets=rest_offsets, action=motion.action, style=motion.style,
                              metadata=dict(motion.metadata))


def _blend_weights(frames: int, fps: float, at_start: bool, blend_frames: int | None = None) -> np.ndarray:
    """(T,) 0 at the given pose's frame rising to 1 over BLEND_S or blend_frames (at most a
    third of the motion)."""
    want = int(round(BLEND_S * fps)) if blend_frames is None else blend_frames
    k = max(2, min(want, frames // 3 if frames >= 6 else frames - 1))
    w = smoothstep(np.arange(frames) / k)
    return w if at_start else w[::-1]


def _blended_into(motion: Motion, pose: Motion, at_start: bool, blend_frames: int | None = None) -> Motion:
    """The motion cross-faded with the held pose at its first (or last) frame: there every
    joint's rotation and the pelvis are the pose's exactly; the motion takes over over
    BLEND_S (each rotation and the pelvis's height blended from the pose's to the motion's,
    the pelvis's place over the ground shifted by the difference fading out, so a travelling
    motion keeps its speed)."""
    i = 0 if at_start else -1
    if blend_frames is None:
        # A pose far from where the motion is over the blend (a wave raising its hand at once
        # from a walking pose) blends in for longer, so that no joint hurries.
        base = int(round(BLEND_S * motion.fps))
        near = motion.joints[:base] if at_start else motion.joints[-base:]
        rel = lambda j: j - j[..., :1, :]
        far = float(np.linalg.norm(rel(pose.joints[:1]) - rel(near), axis=-1).max())
        blend_frames = max(base, int(np.ceil(1.5 * far * motion.fps / BLEND_SPEED)))
    w = _blend_weights(motion.num_frames, motion.fps, at_start, blend_frames)
    q = motion.local_quat_wxyz
    held = np.broadcast_to(pose.local_quat_wxyz[0], q.shape)
    quats = rot.quat_wxyz_slerp(held, q, np.repeat(w[:, None], NUM_JOINTS, 1))
    root = motion.root_translation + (1 - w)[:, None] * (pose.root_translation[0] - motion.root_translation[i])
    # The height cross-fades as the rotations do (a motion that rises or sinks away from the pose
    # does so only as it takes over); over the ground the shift fades, so travel keeps its speed.
    root[:, 1] = (1 - w) * pose.root_translation[0, 1] + w * motion.root_translation[:, 1]
    return _rebuilt(motion, root, quats)


def _moved_to(pose: Motion, motion: Motion, frame: int) -> Motion:
    """The pose moved and turned to where the motion stands and faces at `frame`."""
    return turned_and_moved(pose, facing(motion)[frame] - facing(pose)[0], pose.root_translation[0, [0, 2]],
                            motion.root_translation[frame, [0, 2]])


def start_from(motion: Motion, pose: Motion, place: bool = True) -> Motion:
    """The motion (generated from the pose's features: it starts near the pose, facing +Z at
    the origin) put on the pose's skeleton, where the pose stands and facing where it faces
    (place False: the pose is taken to where the motion starts instead, as on a path), its
    first frame the pose exactly, blending into the motion over BLEND_S."""
    placed = motion if np.allclose(motion.rest_offsets, pose.rest_offsets) else on_skeleton(motion, pose.rest_offsets)
    if place:
        placed = _moved_to_pose(placed, pose)
    else:
        pose = _moved_to(pose, placed, 0)
    out = _blended_into(placed, pose, at_start=True)
    return dataclasses.replace(out, metadata={**out.metadata, "from_pose": pose.metadata})


def end_in(motion: Motion, pose: Motion, keep_start: bool, place: bool = True) -> Motion:
    """The motion ending in the pose, its facing and (with keep_start) still starting where it
    starts: keep_start False moves and turns the whole motion so that it ends where the pose
    stands; True bends its course progressively (a turn and a shift growing from nothing at
    the first frame) so that it arrives there. place False: the pose is taken to where the
    motion ends instead (as on a path). Its last frame is the pose exactly, blended in over
    BLEND_S."""
    if not np.allclose(motion.rest_offsets, pose.rest_offsets):
        motion = on_skeleton(motion, pose.rest_offsets)
    if not place:
        out = _blended_into(motion, _moved_to(pose, motion, -1), at_start=False)
        return dataclasses.replace(out, metadata={**out.metadata, "to_pose": pose.metadata})
    turn = float(facing(pose)[0] - facing(motion)[-1])
    turn = float(np.angle(np.exp(1j * turn)))
    if keep_start:
        ramp = smoothstep(np.arange(motion.num_frames) / max(motion.num_frames - 1, 1))
        start_xz = motion.root_translation[0, [0, 2]]
        bent = turned_and_moved(motion, turn * ramp, start_xz, start_xz)
        shift = pose.root_translation[0, [0, 2]] - bent.root_translation[-1, [0, 2]]
        placed = turned_and_moved(bent, np.zeros(motion.num_frames), np.zeros(2), ramp[:, None] * shift)
    else:
        placed = turned_and_moved(motion, turn, motion.root_translation[-1, [0, 2]], pose.root_translation[0, [0, 2]])
    out = _blended_into(placed, pose, at_start=False)
    return dataclasses.replace(out, metadata={**out.metadata, "to_pose": pose.metadata})


def appended(first: Motion, then: Motion, blend_frames: int) -> Motion:
    """`first` followed by `then`, a motion that starts in first's last pose (sampled from its
    features): `then` moved and turned to where first ends, its first frame made that pose
    exactly and blended into over blend_frames, then joined (first's last frame is then's
    first: the result has first + then - 1 frames)."""
    end = pose_of(first, -1)
    placed = _blended_into(_moved_to_pose(then, end), end, at_start=True, blend_frames=max(blend_frames, 2))
    root = np.concatenate([first.root_translation, placed.root_translation[1:]])
    quats = np.concatenate([first.local_quat_wxyz, placed.local_quat_wxyz[1:]])
    return _rebuilt(first, root, quats)


def _moved_to_pose(motion: Motion, pose: Motion) -> Motion:
    """The motion moved and turned so that its first frame stands and faces where the pose does."""
    return turned_and_moved(motion, facing(pose)[0] - facing(motion)[0], motion.root_translation[0, [0, 2]],
                            pose.root_translation[0, [0, 2]])


# ------------------------------------------------------------------ all of it

POSE_CANDIDATES = 4  # samples drawn per motion that must end in a pose (the closest is kept) or start from one in a drawn style
PELVIS_SLACK_M = 0.015  # from a given pose, candidates whose pelvis leaves its height this much more than the steadiest's are not kept
MAX_SECONDS = 500.0     # 10,000 frames at the bundled model's 20 fps


@dataclasses.dataclass(frozen=True)
class Direction:
    """What a directed motion must do. Lengths: `seconds` or `frames` (neither: from the path
    at the action's speed, or `speed`; without a path 60 frames). path: waypoints (K, 2);
    from_pose / to_pose: one-frame Motions (pose_of)."""

    frames: int | None = None
    seconds: float | None = None
    path: np.ndarray | None = None
    speed: float | None = None
    loop: bool = False
    in_place: bool = False
    from_pose: Motion | None = None
    to_pose: Motion | None = None

    def check(self) -> None:
        """DirectionError naming what cannot go together or is out of range."""
        if self.seconds is not None and not (np.isfinite(self.seconds) and 0 < self.seconds <= MAX_SECONDS):
            raise DirectionError(f"seconds must be a number above 0 and at most {MAX_SECONDS:g}, got {self.seconds!r}")
        if self.frames is not None and self.seconds is not None:
            raise DirectionError("give the length as frames or as seconds, not both")
        if self.speed is not None and not (np.isfinite(self.speed) and 0 < self.speed <= 20):
            raise DirectionError(f"speed must be a number of metres per second above 0 and at most 20, got {self.speed!r}")
        if self.speed is not None and self.path is None:
            raise DirectionError("speed applies to a path: give a path too")
        if self.path is not None:
            check_waypoints(self.path)
            if self.loop or self.in_place:
                raise DirectionError("a path cannot go with loop or in place: a path travels, a loop or an in-place "
                                     "motion stays on its spot")
        if self.loop and (self.from_pose is not None or self.to_pose is not None):
            raise DirectionError("a loop has no first or last pose of its own: leave out from_pose and to_pose")


def action_speed(gen, action: str, style: str | None = None, seed: int = 0) -> float:
    """The action's own speed over the ground (m/s): four 3-second samples measured."""
    return float(np.mean([travel_speed(m) for m in gen.generate(action, n=4, frames=60, seed=seed, style=style)]))


def planned_frames(gen, action: str, direction: Direction, style: str | None = None, seed: int = 0,
                   path: Path | None = None) -> int:
    """How many frames the directed motion has (path: the direction's, made once by the caller)."""
    if direction.seconds is not None:
        return max(2, int(round(direction.seconds * gen.fps)))
    if direction.frames is not None:
        return int(direction.frames)
    if direction.path is not None:
        speed = direction.speed or action_speed(gen, action, style, seed)
        if speed < MIN_TRAVEL_M_PER_S:
            raise DirectionError(f"{action} does not travel (its samples move {speed:.2f} m/s over the ground): a path "
                                 "needs a walk, run or other locomotion")
        return frames_for_path(path or make_path(direction.path), speed, gen.fps)
    return 60


def steady_from_pose(candidates: np.ndarray, fps: float) -> np.ndarray:
    """(..., C) True where a candidate keeps near its given first pose's pelvis height while the
    pose blends out (BLEND_S): candidates (..., C, T, 72) features started from one pose per
    (...), each in its own style. A candidate is ruled out when its pelvis leaves the pose's
    height PELVIS_SLACK_M more than the steadiest's does; the slack keeps a bobbing run as
    eligible as a smoother one."""
    height = candidates[..., :max(2, int(round(BLEND_S * fps))), 1]  # the pelvis height feature
    departure = np.abs(height - height[..., :1]).max(axis=-1)
    return departure <= departure.min(axis=-1, keepdims=True) + PELVIS_SLACK_M


def generate_directed(gen, action: str, direction: Direction, n: int = 1, seed: int = 0,
                      style: str | None = None) -> list[Motion]:
    """n Motions of an action as `direction` asks: sampled by gen (a Generator), started from a
    given pose's features, then looped, kept in place, laid on the path and blended into the
    given poses (in that order). Feet are not locked here: the pipeline does that after."""
    direction.check()
    path = make_path(direction.path) if direction.path is not None else None
    drawn = style is None and path is not None
    if drawn:  # the path's timing takes the speed of the style walked: one style drawn for all n
        style = gen.any_styles(action, 1, seed)[0]
    frames = planned_frames(gen, action, direction, style, seed, path)
    sampled = frames + (max(frames // 2, int(gen.fps)) if direction.loop else 0)  # room for loop_cut's search
    first = pose_features(direction.from_pose) if direction.from_pose is not None else None
    # A style drawn per sample from a given pose is drawn to suit it: of each motion's candidates
    # (each its own style) only those whose pelvis keeps near the pose's height are kept (the
    # first of them, or the one that ends nearest the end pose). Drawn blind, a masculine walk (its
    # pelvis 3.3-3.5 cm under a CMU walk pose's on average, a normal walk's 2.2-2.5) took that
    # pose's pelvis down 6.3 cm in its first 15 frames.
    suit_start = first is not None and style is None and not drawn and bool(gen.dim_take)
    draws = POSE_CANDIDATES if direction.to_pose is not None or suit_start else 1
    limit = gen.max_total_frames
    if draws > 1 and n * draws * sampled > limit:  # named in the user's count, not the candidates'
        raise DirectionError(f"{n} motions x {sampled} frames with a given pose: {draws} candidates are drawn per "
                             f"motion, {n * draws * sampled:,} frames, more than {limit:,} in one call; "
                             "generate fewer or shorter motions per call")
    feats, labels = gen.sample(action, n=n * draws, frames=sampled, seed=seed, style=style, first_pose=first,
                               draw_style=not drawn)
    if drawn:
        labels = [{**label, "metadata": {**label["metadata"], **drawn_style_metadata(drawn, style)}} for label in labels]
    lengths = np.linalg.norm(gen.rest_offsets, axis=-1)
    if draws > 1:
        gap = np.zeros((n, draws))
        if suit_start:
            gap[~steady_from_pose(feats.reshape(n, draws, *feats.shape[1:]), gen.fps)] = np.inf
        if direction.to_pose is not None:  # of those, the one that ends nearest the pose (mean joint distance, m)
            ends = lie_to_joints(*features_to_lie(feats[:, -1]), lengths)
            gap += np.linalg.norm(joints_to_body_frame(ends[:, None]) - joints_to_body_frame(direction.to_pose.joints[:1]),
                                  axis=-1).mean(axis=(1, 2)).reshape(n, draws)
        keep = np.arange(n) * draws + gap.argmin(axis=1)
        feats, labels = feats[keep], [labels[k] for k in keep]
    if direction.from_pose is None:
        motions = gen.features_to_motions(feats, labels)
    else:  # straight onto the pose's skeleton: one inverse kinematics, not two
        rest = direction.from_pose.rest_offsets
        chain = lie_to_joints(*features_to_lie(feats), lengths)
        motions = [Motion.from_joints(j, gen.fps, rest_offsets=rest, **label)
                   for j, label in zip(joints_to_skeleton(chain, gen.rest_offsets, rest), labels)]
    out = []
    for i, m in enumerate(motions):
        m = directed(make_loop(m, frames) if direction.loop else m, direction, path)
        out.append(dataclasses.replace(m, metadata={**m.metadata, "sample": i}))
    return out


def directed(motion: Motion, direction: Direction, path: Path | None = None) -> Motion:
    """A sampled motion (looped already, if asked) kept in place, laid on the path (made from
    direction.path unless given) and blended into the given poses, in that order."""
    if path is None and direction.path is not None:
        path = make_path(direction.path)
    if direction.in_place:
        motion = in_place(motion)
    if path is not None:
        motion = follow_path(motion, path)
    if direction.from_pose is not None:
        motion = start_from(motion, direction.from_pose, place=path is None)
    if direction.to_pose is not None:
        motion = end_in(motion, direction.to_pose, keep_start=direction.from_pose is not None, place=path is None)
    return motion


# ------------------------------------------------------------------ root motion

ROOT_BONE = "root"


def root_motion_track(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """The root bone game engines read root motion from (Unity's and Unreal's convention): on
    the floor under the pelvis, turning with the body's facing smoothed over a stride. Returns
    its position (T, 3) (y = 0) and rotation (T, 4) wxyz. An in-place motion's root stays at
    the origin and only turns."""
    position = np.zeros((motion.num_frames, 3))
    if not motion.metadata.get("in_place"):
        position[:, [0, 2]] = motion.root_translation[:, [0, 2]]
    return position, yaw_to_quat_wxyz(smooth(facing(motion), TRAVEL_SMOOTHING_S * motion.fps))


def pelvis_under_root(motion: Motion, root_position: np.ndarray, root_quat_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pelvis relative to a root bone (root_motion_track): its translation (T, 3) and
    rotation (T, 4) wxyz in the root's frame, so that root then pelvis give the Motion's pelvis."""
    inverse = rot.quat_wxyz_conjugate(root_quat_wxyz)
    matrix = rot.quat_wxyz_to_matrix(inverse)
    translation = np.einsum("tij,tj->ti", matrix, motion.root_translation - root_position)
    return translation, rot.quat_wxyz_multiply(inverse, motion.local_quat_wxyz[:, 0])


def has_root_motion(motion: Motion) -> bool:
    """Whether the motion asks its writers for a root bone (the pipeline's root_motion option)."""
    return bool(motion.metadata.get("root_motion"))


def with_root_motion(motion: Motion) -> Motion:
    """The motion marked for a root bone in the files it is written to (BVH, glTF, the Blender rig)."""
    return dataclasses.replace(motion, metadata={**motion.metadata, "root_motion": True})
