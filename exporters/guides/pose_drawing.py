"""DWPose skeleton images in numpy (no OpenCV, so it also runs in Blender's Python).

Drawn as DWPose's body drawing draws the OpenPose-18 body (controlnet-aux, and MimicMotion
and Moore-AnimateAnyone after it): 17 limbs as filled ellipses of half-width 4 px in the
limb's colour, the whole canvas then darkened to 60%, then each keypoint as a filled disc of
radius 4 px. MimicMotion scales each colour by the confidence of the keypoints it joins
(`confidence_weighted`); PoseGen's keypoints have confidence 1 (visible) or 0 (not drawn).

The ellipse polygon follows OpenCV's ellipse2Poly (one vertex per degree from its sine table,
rounded, repeats dropped); the polygon fill follows OpenCV's fillConvexPoly (Bresenham outline
drawn left to right, fixed-point scanline spans) and the disc its filled circle (pixels within
the radius). tests/test_pose_guides.py compares the images with controlnet-aux's.
"""
from __future__ import annotations

import functools
import math

import numpy as np

# OpenPose-18 limbs as keypoint index pairs, in DWPose's drawing order (the last two, ear to
# shoulder, are listed there but not drawn).
DWPOSE_LIMBS = ((1, 2), (1, 5), (2, 3), (3, 4), (5, 6), (6, 7), (1, 8), (8, 9), (9, 10), (1, 11), (11, 12),
                (12, 13), (1, 0), (0, 14), (14, 16), (0, 15), (15, 17))
# One RGB colour per limb and per keypoint.
DWPOSE_COLOURS = ((255, 0, 0), (255, 85, 0), (255, 170, 0), (255, 255, 0), (170, 255, 0), (85, 255, 0),
                  (0, 255, 0), (0, 255, 85), (0, 255, 170), (0, 255, 255), (0, 170, 255), (0, 85, 255),
                  (0, 0, 255), (85, 0, 255), (170, 0, 255), (255, 0, 255), (255, 0, 170), (255, 0, 85))
STICK_WIDTH = 4
DISC_RADIUS = 4
LIMB_BRIGHTNESS = 0.6
# UniAnimate's body with foot points (20 keypoints: OpenPose-18, then the left and the right
# foot, each the mean of DWPose's big and small toe): two more limbs, ankle to foot, and two
# more colours (ali-vilab/UniAnimate-DiT dwpose/util.py draw_body_and_foot, commit 884ac92).
FEET_LIMBS = DWPOSE_LIMBS + ((13, 18), (10, 19))
FEET_COLOURS = DWPOSE_COLOURS + ((170, 255, 255), (255, 255, 0))

# (value * 0.6) truncated, as DWPose darkens its float canvas, for every uint8 value
_DARKEN = (np.arange(256) * LIMB_BRIGHTNESS).astype(np.uint8)
# sin of 0..450 degrees as OpenCV's table holds them: 7 decimals, single precision
_SIN_DEG = np.round(np.sin(np.deg2rad(np.arange(451))), 7).astype(np.float32).astype(np.float64)


def ellipse_polygon(centre: tuple[int, int], axes: tuple[int, int], angle_deg: int) -> np.ndarray:
    """Vertices (N, 2) int of the whole ellipse with integer centre (x, y), half-axes
    (a, b) and rotation in whole degrees, one per degree, as OpenCV's ellipse2Poly makes them."""
    angle = angle_deg % 360
    cos_a, sin_a = _SIN_DEG[450 - angle], _SIN_DEG[angle]
    degrees = np.arange(361)
    x = axes[0] * _SIN_DEG[450 - degrees]
    y = axes[1] * _SIN_DEG[degrees]
    points = np.rint(np.stack([centre[0] + x * cos_a - y * sin_a, centre[1] + x * sin_a + y * cos_a], -1)).astype(np.int64)
    keep = np.concatenate([[True], np.any(points[1:] != points[:-1], axis=1)])
    return points[keep]


_XY_SHIFT = 16  # OpenCV's fixed-point fraction bits for polygon edges
_HALF = 1 << (_XY_SHIFT - 1)


def _outline_pixels(points: np.ndarray) -> np.ndarray:
    """(M, 2) pixels of a closed polygon's 8-connected Bresenham edges (vertices (N, 2) int),
    with OpenCV's stepping: each edge drawn left to right; on an edge of major
    length d and minor length e, step k moves the minor axis floor((2 e k + d - 1) / (2 d)) times."""
    start, end = np.roll(points, 1, axis=0), points
    # OpenCV's line iterator runs left to right: an edge going left is drawn from its end.
    backwards = start[:, 0] > end[:, 0]
    start, end = np.where(backwards[:, None], end, start), np.where(backwards[:, None], start, end)
    delta = end - start
    major = (np.abs(delta[:, 1]) > np.abs(delta[:, 0])).astype(np.int64)  # 0: x, 1: y
    rows = np.arange(len(points))
    d_major = np.abs(delta[rows, major])
    d_minor = np.abs(delta[rows, 1 - major])
    edge = np.repeat(rows, d_major + 1)
    k = np.arange(len(edge)) - np.repeat(np.cumsum(d_major + 1) - (d_major + 1), d_major + 1)
    d, e = d_major[edge], d_minor[edge]
    minor_steps = np.where(d > 0, (2 * e * k + d - 1) // np.maximum(2 * d, 1), 0)
    out = np.empty((len(edge), 2), np.int64)
    m = major[edge]
    along = start[edge, m] + np.sign(delta[edge, m]) * k
    across = start[edge, 1 - m] + np.sign(delta[edge, 1 - m]) * minor_steps
    out[:, 0] = np.where(m == 0, along, across)
    out[:, 1] = np.where(m == 0, across, along)
    return out


def _side_x(points: np.ndarray, top: int, step: int, rows: int) -> np.ndarray:
    """Fixed-point x of one side of a convex polygon on each row from its top vertex, as
    OpenCV walks it: from vertex `top` in direction `step` while the edges go down; each edge
    starts at its upper vertex's x and adds a rounded per-row slope. Rows it never reaches
    hold nan. -> (rows,) float (exact integers)."""
    order = np.roll(points[::step] if step == 1 else points[::-1], -(top if step == 1 else len(points) - 1 - top), axis=0)
    dy = np.diff(order[:, 1])
    going_down = np.flatnonzero(dy < 0)
    order = order[:(going_down[0] + 1 if len(going_down) else len(order))]
    x0, y0 = order[:-1, 0], order[:-1, 1]
    span = np.diff(order[:, 1])
    slope = np.trunc(((np.diff(order[:, 0]) << _XY_SHIFT) * 2 + span) / np.maximum(2 * span, 1))  # C division
    x = np.full(rows, np.nan)
    seg = np.repeat(np.arange(len(span)), span)
    k = np.arange(len(seg)) - np.repeat(np.cumsum(span) - span, span)
    x[(y0[seg] - order[0, 1]) + k] = (x0[seg] << _XY_SHIFT) + slope[seg] * k
    return x


def convex_polygon_pixels(points: np.ndarray) -> np.ndarray:
    """(M, 2) integer (x, y) pixels that OpenCV's fillConvexPoly (8-connected, no subpixel
    shift) paints for the convex polygon with integer vertices (N, 2): the outline as
    Bresenham lines, and on each row the span between the two sides' rounded x."""
    pts = np.asarray(points, np.int64)
    top = int(np.argmin(pts[:, 1]))
    y_top, rows = int(pts[top, 1]), int(pts[:, 1].max() - pts[top, 1]) + 1
    sides = np.stack([_side_x(pts, top, 1, rows), _side_x(pts, top, -1, rows)])
    filled = ~np.isnan(sides).any(axis=0)
    y = y_top + np.flatnonzero(filled)
    left = (np.nanmin(sides[:, filled], axis=0).astype(np.int64) + _HALF) >> _XY_SHIFT
    right = (np.nanmax(sides[:, filled], axis=0).astype(np.int64) + _HALF) >> _XY_SHIFT
    count = np.maximum(right - left + 1, 0)
    row = np.repeat(np.arange(len(y)), count)
    x = left[row] + np.arange(len(row)) - np.repeat(np.cumsum(count) - count, count)
    return np.concatenate([np.stack([x, y[row]], -1), _outline_pixels(pts)])


@functools.lru_cache(maxsize=8192)
def _limb_offsets(half_length: int, angle_deg: int) -> np.ndarray:
    """Pixels (M, 2) of a limb ellipse centred on (0, 0); ellipses with integer centres are
    these shifted (the vertices are rounded after adding the centre, all integer steps)."""
    return convex_polygon_pixels(ellipse_polygon((0, 0), (half_length, STICK_WIDTH), angle_deg))


def _paint(canvas: np.ndarray, pixels: np.ndarray, colour) -> None:
    """Set the (x, y) pixels (M, 2) that fall on canvas (H, W, 3) to colour."""
    height, width = canvas.shape[:2]
    ok = (pixels[:, 0] >= 0) & (pixels[:, 0] < width) & (pixels[:, 1] >= 0) & (pixels[:, 1] < height)
    canvas[pixels[ok, 1], pixels[ok, 0]] = colour


@functools.lru_cache(maxsize=16)
def _disc_offsets(radius: int) -> np.ndarray:
    """(N, 2) integer (dx, dy) of a filled disc: the pixels within `radius` of its centre (as OpenCV fills circles)."""
    d = np.arange(-radius, radius + 1)
    dx, dy = np.meshgrid(d, d)
    inside = dx * dx + dy * dy <= radius * radius
    return np.stack([dx[inside], dy[inside]], -1)




def draw_dwpose_body(keypoints: np.ndarray, width: int, height: int, confidence_weighted: bool = False,
                     canvas: np.ndarray | None = None, feet: bool = False) -> np.ndarray:
    """One frame's OpenPose-18 keypoints (18, 3): x, y pixels and confidence (0: absent) ->
    an (height, width, 3) uint8 RGB image on black, or drawn onto `canvas` (then darkened
    with it, as DWPose does). feet: (20, 3) keypoints with UniAnimate's two foot points,
    drawn with their limbs and colours (FEET_LIMBS, FEET_COLOURS)."""
    limbs, colours = (FEET_LIMBS, FEET_COLOURS) if feet else (DWPOSE_LIMBS, DWPOSE_COLOURS)
    image = np.zeros((height, width, 3), np.uint8) if canvas is None else canvas
    kp = np.asarray(keypoints, np.float64)
    for i, (a, b) in enumerate(limbs):
        conf = min(kp[a, 2], kp[b, 2])
        if conf <= 0:
            continue
        (xa, ya), (xb, yb) = kp[a, :2], kp[b, :2]
        length = math.hypot(xa - xb, ya - yb)
        angle = math.degrees(math.atan2(ya - yb, xa - xb))
        centre = np.array([int((xa + xb) / 2), int((ya + yb) / 2)])
        _paint(image, _limb_offsets(int(length / 2), int(angle)) + centre, _colour(colours[i], conf, confidence_weighted))
    if canvas is None:  # black stays black: darken only where limbs were drawn
        drawn = np.flatnonzero(image.any(axis=(1, 2)))
        if len(drawn):
            rows = slice(drawn[0], drawn[-1] + 1)
            image[rows] = _DARKEN[image[rows]]
    else:
        image[:] = _DARKEN[image]
    for k in range(len(colours)):
        if kp[k, 2] > 0:
            centre = np.array([int(kp[k, 0]), int(kp[k, 1])])
            _paint(image, _disc_offsets(DISC_RADIUS) + centre, _colour(colours[k], kp[k, 2], confidence_weighted))
    return image


def _colour(rgb, confidence: float, weighted: bool) -> tuple[int, ...]:
    return tuple(int(c * min(confidence, 1.0)) for c in rgb) if weighted else tuple(rgb)
