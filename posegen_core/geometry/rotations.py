"""Rotation conversions, batched over leading dimensions (numpy only).

Conventions: matrices act on column vectors (v' = R v); axis-angle vectors are so(3)
elements (axis * angle, radians); every quaternion names its order: `quat_wxyz` (Blender,
pytorch3d) or `quat_xyzw` (glTF, scipy, roma). Euler orders are strings of three axes in
matrix-product order: "ZXY" means R = Rz(a0) @ Rx(a1) @ Ry(a2), the way BVH channels apply.
"""
from __future__ import annotations

import numpy as np

from ..errors import PoseGenError

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}
_SMALL = 1e-8


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    return np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """so(3) exp map: (..., 3) axis-angle -> (..., 3, 3) rotation matrices.

    Uses Taylor series for sin(t)/t and (1-cos t)/t^2 near t = 0.
    """
    aa = np.asarray(axis_angle, dtype=np.float64)
    t2 = np.sum(aa * aa, axis=-1)
    t = np.sqrt(t2)
    small = t2 < _SMALL
    safe_t = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(safe_t) / safe_t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe_t)) / (safe_t * safe_t))
    # Rodrigues, entry by entry: K^2 = v v^T - |v|^2 I, so R = (1 - b t^2) I + a K + b v v^T
    # (the batched 3x3 products of K @ K cost more than the whole formula).
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    diag = 1.0 - b * t2
    out = np.empty(aa.shape[:-1] + (3, 3))
    out[..., 0, 0], out[..., 1, 1], out[..., 2, 2] = diag + b * x * x, diag + b * y * y, diag + b * z * z
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    ax, ay, az = a * x, a * y, a * z
    out[..., 0, 1], out[..., 1, 0] = bxy - az, bxy + az
    out[..., 0, 2], out[..., 2, 0] = bxz + ay, bxz - ay
    out[..., 1, 2], out[..., 2, 1] = byz - ax, byz + ax
    return out


so3_exp = axis_angle_to_matrix


def matrix_to_quat_wxyz(matrix: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z), w >= 0.

    Picks the best-conditioned of the four candidate formulas per element, so it is stable
    for every angle, pi included.
    """
    m = np.asarray(matrix, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # 4 * q_i^2 for each component, from the diagonal.
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = np.argmax(cand, axis=-1)
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s21, s02, s10 = m[..., 2, 1] + m[..., 1, 2], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1]
    # Each element by its own formula, computed where it is chosen only.
    rows = {0: (None, d21, d02, d10), 1: (d21, None, s10, s02), 2: (d02, s10, None, s21), 3: (d10, s02, s21, None)}
    q = np.empty(m.shape[:-2] + (4,))
    for c, terms in rows.items():
        chosen = best == c
        if not chosen.any():
            continue
        r = np.sqrt(np.maximum(cand[..., c][chosen], _SMALL))
        s = 0.5 / r
        q[chosen] = np.stack([0.5 * r if t is None else t[chosen] * s for t in terms], -1)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return quat_wxyz_standardize(q)


def quat_wxyz_standardize(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) -> the same rotations with w >= 0 (q and -q are one rotation)."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    return np.where(q[..., :1] < 0, -q, q)


def quat_wxyz_sign_continuous(quat_wxyz: np.ndarray) -> np.ndarray:
    """(T, ..., 4) -> (T, ..., 4): the same rotations, signs flipped along time (axis 0) so that
    neighbouring keys interpolate the short way."""
    step = np.where(np.sum(quat_wxyz[1:] * quat_wxyz[:-1], axis=-1) < 0, -1.0, 1.0)  # flips between neighbours
    sign = np.concatenate([np.ones((1,) + step.shape[1:]), np.cumprod(step, axis=0)])
    return quat_wxyz * sign[..., None]


def quat_wxyz_to_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z), normalised first -> (..., 3, 3) matrices."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
    out = np.empty(q.shape[:-1] + (3, 3))  # entry by entry: stacking nine arrays costs more than the products
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
    return out


def quat_wxyz_to_xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) (w, x, y, z) -> (..., 4) (x, y, z, w)."""
    q = np.asarray(quat_wxyz)
    return np.concatenate([q[..., 1:], q[..., :1]], -1)


def quat_xyzw_to_wxyz(quat_xyzw: np.ndarray) -> np.ndarray:
    """(..., 4) (x, y, z, w) -> (..., 4) (w, x, y, z)."""
    q = np.asarray(quat_xyzw)
    return np.concatenate([q[..., 3:], q[..., :3]], -1)


def quat_xyzw_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    """(..., 4) (x, y, z, w) -> (..., 3, 3)."""
    return quat_wxyz_to_matrix(quat_xyzw_to_wxyz(quat_xyzw))


def matrix_to_quat_xyzw(matrix: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 4) (x, y, z, w), w >= 0."""
    return quat_wxyz_to_xyzw(matrix_to_quat_wxyz(matrix))


def quat_wxyz_multiply(a_wxyz: np.ndarray, b_wxyz: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions (w, x, y, z): rotate by b, then a."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a_wxyz, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b_wxyz, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def quat_wxyz_slerp(a_wxyz: np.ndarray, b_wxyz: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Spherical interpolation along the shorter arc: a, b (..., 4) unit, weight (...) in
    [0, 1] (0 gives a) -> (..., 4) unit."""
    a = np.asarray(a_wxyz, dtype=np.float64)
    b = np.asarray(b_wxyz, dtype=np.float64)
    w = np.asarray(weight, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-6  # (almost) the same rotation: linear, then normalised
    safe = np.where(near, 1.0, sin)
    wa = np.where(near, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    wb = np.where(near, w, np.sin(w * theta) / safe)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_wxyz_conjugate(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) -> inverse rotation of unit quaternions (w, -x, -y, -z)."""
    q = np.array(quat_wxyz, dtype=np.float64)
    q[..., 1:] *= -1
    return q


def quat_wxyz_to_axis_angle(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) (w, x, y, z) -> (..., 3) axis-angle with angle in [0, pi]."""
    q = quat_wxyz_standardize(np.asarray(quat_wxyz, dtype=np.float64))
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    small = s < _SMALL
    # angle / sin(angle/2) -> 2 + angle^2/12 as angle -> 0
    factor = np.where(small, 2.0 + angle * angle / 12.0, angle / np.where(small, 1.0, s))
    return v * factor[..., None]


def axis_angle_to_quat_wxyz(axis_angle: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 4) unit quaternions (w, x, y, z)."""
    aa = np.asarray(axis_angle, dtype=np.float64)
    t = np.linalg.norm(aa, axis=-1)
    small = t < _SMALL
    half_sinc = np.where(small, 0.5 - t * t / 48.0, np.sin(t / 2) / np.where(small, 1.0, t))
    return np.concatenate([np.cos(t / 2)[..., None], aa * half_sinc[..., None]], -1)


def matrix_to_axis_angle(matrix: np.ndarray) -> np.ndarray:
    """so(3) log map: (..., 3, 3) -> (..., 3), stable near 0 and near pi (via quaternions)."""
    return quat_wxyz_to_axis_angle(matrix_to_quat_wxyz(matrix))


so3_log = matrix_to_axis_angle


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """(...,) angles -> (..., 3, 3) rotations about one coordinate axis."""
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(np.shape(angle) + (3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3
    m[..., axis, axis] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def check_euler_order(order: str) -> str:
    """Upper-cased order, or a PoseGenError listing the six valid orders."""
    o = str(order).upper()
    if o not in EULER_ORDERS:
        raise PoseGenError(f"unknown Euler order {order!r}; valid orders: {', '.join(EULER_ORDERS)}")
    return o


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) angles in radians, in `order` -> (..., 3, 3) = R_order[0] @ R_order[1] @ R_order[2]."""
    o = check_euler_order(order)
    a = np.asarray(angles, dtype=np.float64)
    r = _axis_rotation(_AXIS[o[0]], a[..., 0])
    r = r @ _axis_rotation(_AXIS[o[1]], a[..., 1])
    return r @ _axis_rotation(_AXIS[o[2]], a[..., 2])


def matrix_to_euler(matrix: np.ndarray, order: str) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) angles (radians) with euler_to_matrix(angles, order) == matrix.

    The middle angle lies in [-pi/2, pi/2]; in gimbal lock the last angle is set to 0.
    """
    o = check_euler_order(order)
    m = np.asarray(matrix, dtype=np.float64)
    i, j, k = (_AXIS[c] for c in o)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # cyclic orders (XYZ, YZX, ZXY) have sign +1
    sin_b = np.clip(sign * m[..., i, k], -1.0, 1.0)
    b = np.arcsin(sin_b)
    cos_b = np.sqrt(np.maximum(1.0 - sin_b * sin_b, 0.0))
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    locked = cos_b < 1e-6
    if np.any(locked):
        # R = R_i(a) R_j(b) with c = 0: read a off M = R @ R_j(b)^T, a rotation about axis i.
        mm = m @ np.swapaxes(_axis_rotation(j, b), -1, -2)
        a_locked = np.arctan2(mm[..., (i + 2) % 3, (i + 1) % 3], mm[..., (i + 1) % 3, (i + 1) % 3])
        a = np.where(locked, a_locked, a)
        c = np.where(locked, 0.0, c)
    return np.stack([a, b, c], -1)


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest rotation taking direction u to direction v: (..., 3), (..., 3) -> (..., 3, 3).

    Neither needs to be unit length. For opposite directions the axis is any perpendicular.
    """
    return quat_wxyz_to_matrix(rotation_between_quat_wxyz(u, v))


def rotation_between_quat_wxyz(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """rotation_between as unit quaternions (..., 4) (w, x, y, z), w >= 0."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    cross = np.cross(u, v)
    dot = np.sum(u * v, axis=-1)
    # Quaternion (1 + dot, cross) normalised is the half-way rotation.
    q = np.concatenate([(1.0 + dot)[..., None], cross], -1)
    opposite = (1.0 + dot) < 1e-10
    if np.any(opposite):
        # Half a turn about any axis perpendicular to u (crossing it with its least aligned basis
        # vector) takes u to -u; then the short, well-conditioned turn from -u to v, which the
        # half-way formula alone loses when u and v are opposite but for a few 1e-8.
        basis = np.eye(3)[np.argmin(np.abs(u), axis=-1)]
        perp = np.cross(u, basis)
        perp = perp / np.linalg.norm(perp, axis=-1, keepdims=True)
        half_turn = np.concatenate([np.zeros_like(dot)[..., None], perp], -1)
        rest = np.concatenate([(1.0 - dot)[..., None], np.cross(-u, v)], -1)
        rest = rest / np.linalg.norm(rest, axis=-1, keepdims=True)
        turned = quat_wxyz_multiply(rest, half_turn)
        q = np.where(opposite[..., None], np.where(turned[..., :1] < 0, -turned, turned), q)  # w >= 0
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
