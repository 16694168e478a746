"""Rotations on component rows: the layout the batch kinematics in lie.py run in.

A batch of J joints' vectors or quaternions over N frames (any leading dimensions flattened) is
held as an array (C, J, N): component c of joint j is one contiguous row of N numbers, so that a
quaternion product or a rotated vector is a few element-wise operations on long rows. numpy's
stacked products of small (..., 3, 3) or (..., 4) blocks cost several times more per element
(lie_to_rig: 5x on 64 motions of 60 frames).

Quaternions are (w, x, y, z) rows (4, ...); vectors (3, ...); a constant vector may be given
as a (3,) array, broadcast along the rows.
"""
from __future__ import annotations

import numpy as np

from .rotations import rotation_between_quat_wxyz


def to_rows(a: np.ndarray, dtype: type[np.floating] = np.float64) -> np.ndarray:
    """(..., J, C) -> (C, J, N), N the product of the leading dimensions (a copy, of dtype)."""
    a = np.asarray(a, dtype=dtype)
    return np.ascontiguousarray(a.reshape(-1, *a.shape[-2:]).transpose(2, 1, 0))


def from_rows(rows: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """(C, J, N) -> (*lead, J, C), the inverse of to_rows: a new array that owns its data."""
    out = np.stack([c.T for c in rows], -1)  # component by component: faster than one transposed copy
    out.shape = (*lead, *rows.shape[1::-1])  # in place: no view of another array
    return out


def _column(v: np.ndarray) -> np.ndarray:
    """A constant (3,) vector as a (3, 1) column broadcasting along rows; rows unchanged."""
    return v[:, None] if v.ndim == 1 else v


def _out(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The array a row-wise product of a and b is written into (its rows filled in place: each
    term one temporary and an in-place add, no stacked copy; 2x faster for quaternions)."""
    return np.empty((len(a), *np.broadcast_shapes(a.shape[1:], b.shape[1:])), np.result_type(a, b))


def _rows_of(out: np.ndarray) -> np.ndarray:
    """out's component rows as writable views (a single vector's components as length-1 rows)."""
    return out if out.ndim > 1 else out[:, None]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, ...) x (3, ...) -> (3, ...)."""
    a, b = _column(a), _column(b)
    out = _out(a, b)
    x, y, z = _rows_of(out)
    np.multiply(a[1], b[2], out=x)
    x -= a[2] * b[1]
    np.multiply(a[2], b[0], out=y)
    y -= a[0] * b[2]
    np.multiply(a[0], b[1], out=z)
    z -= a[1] * b[0]
    return out


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a b of (4, ...) rows."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    out = _out(a, b)
    w, x, y, z = _rows_of(out)
    np.multiply(aw, bw, out=w)
    w -= ax * bx
    w -= ay * by
    w -= az * bz
    np.multiply(aw, bx, out=x)
    x += ax * bw
    x += ay * bz
    x -= az * by
    np.multiply(aw, by, out=y)
    y -= ax * bz
    y += ay * bw
    y += az * bx
    np.multiply(aw, bz, out=z)
    z += ax * by
    z -= ay * bx
    z += az * bw
    return out


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """(4, ...) -> (4, ...) the inverse rotation of unit quaternions."""
    return np.stack([q[0], -q[1], -q[2], -q[3]])


def quat_rotate(q: np.ndarray, v: np.ndarray, inverse: bool = False) -> np.ndarray:
    """Unit quaternions (4, ...) applied to vectors (3, ...) or one (3,) vector -> (3, ...);
    inverse: their inverse rotations (the conjugates'), without building the conjugates."""
    u = q[1:]
    t = cross(u, v)
    t *= 2.0
    out = cross(u, t)
    out += _column(v)
    if inverse:
        out -= q[0] * t
    else:
        out += q[0] * t
    return out


def axis_angle_to_quat(aa: np.ndarray) -> np.ndarray:
    """so(3) exp map on rows: (3, ...) axis-angle -> (4, ...) unit quaternions. Under an angle
    of 1e-4, sin(t/2)/t is taken as 1/2 (its error there, t^2/48, is under 2e-10)."""
    t2 = aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]
    t = np.sqrt(t2)
    half = 0.5 * t
    out = np.empty((4, *t.shape), t.dtype)
    np.cos(half, out=out[0])
    scale = np.sin(half)
    turned = t2 >= 1e-8
    np.divide(scale, t, out=scale, where=turned)
    scale[~turned] = 0.5
    np.multiply(scale, aa, out=out[1:])
    return out


def rotation_between_quat(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest rotation taking unit directions u, one (3,) or per joint (3, J, 1), to unit
    directions v (3, ...) as unit quaternions (4, ...), w >= 0. Near-opposite directions go to
    rotations.rotation_between_quat_wxyz, which handles them."""
    u = _column(u)
    dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    q = np.concatenate([(1.0 + dot)[None], cross(u, v)])
    opposite = (1.0 + dot) < 1e-10
    if np.any(opposite):
        q[:, opposite] = rotation_between_quat_wxyz(np.broadcast_to(u, v.shape)[:, opposite].T, v[:, opposite].T).T
    return q / np.sqrt((q * q).sum(0))
