"""Depth, normal, body-part and mask images of the capsule body seen by a pinhole camera, by
casting one ray per pixel at the body's capsules (numpy; no GPU or mesh renderer needed).

Only the pixels of each capsule's screen box are tested, so a frame costs about the body's
area on screen. Conventions, as the pose-guided video tools' preprocessors write them:
depth near = bright (8-bit, the body's own depth range stretched to 255..55, background 0);
normals in camera space (x right, y up, z towards the camera) as RGB = (n + 1) / 2 * 255,
background black; the body-part map one colour per bone (BODY_PART_COLOURS); the mask white.
"""
from __future__ import annotations

import colorsys
import dataclasses
from collections.abc import Iterator

import numpy as np

from posegen_core.geometry.kinematics import rig_world_matrices
from posegen_core.geometry.skeleton import JOINT_NAMES
from posegen_core.motion.motion import Motion

from ..body import CAPSULE_RADIUS, CAPSULE_START, posed_capsules

# One colour per joint: the part of the body that the joint moves (evenly spaced hues).
BODY_PART_COLOURS = np.array([[round(255 * c) for c in colorsys.hsv_to_rgb(i / len(JOINT_NAMES), 0.75, 1.0)]
                              for i in range(len(JOINT_NAMES))], np.uint8)


@dataclasses.dataclass
class BodyMaps:
    """One frame: depth (H, W) metres along the camera axis (inf: no body), normal (H, W, 3)
    camera space (x right, y up, z towards the camera), part (H, W) joint index (-1: none)."""

    depth: np.ndarray
    normal: np.ndarray
    part: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        return self.part >= 0

    def depth_image(self) -> np.ndarray:
        """(H, W) uint8: near bright, far dim, background 0."""
        out = np.zeros(self.depth.shape, np.uint8)
        hit = self.mask
        if hit.any():
            near, far = self.depth[hit].min(), self.depth[hit].max()
            out[hit] = np.round(255 - 200 * (self.depth[hit] - near) / max(far - near, 1e-9)).astype(np.uint8)
        return out

    def normal_image(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        out = np.zeros(self.normal.shape, np.uint8)
        hit = self.mask
        out[hit] = np.round((self.normal[hit] + 1.0) * 127.5).astype(np.uint8)
        return out

    def part_image(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB, one BODY_PART_COLOURS colour per part."""
        out = np.zeros(self.part.shape + (3,), np.uint8)
        out[self.mask] = BODY_PART_COLOURS[self.part[self.mask]]
        return out

    def mask_image(self) -> np.ndarray:
        """(H, W) uint8: 255 on the body."""
        return np.where(self.mask, 255, 0).astype(np.uint8)


def iter_body_maps(motion: Motion, cameras) -> Iterator[BodyMaps]:
    """One BodyMaps per frame of the motion, frame t seen by cameras[t] (PinholeCamera),
    rendered as they are asked for (a 512 x 768 frame holds 16 MB of maps)."""
    world = rig_world_matrices(motion.local_quat_wxyz)
    starts, ends = posed_capsules(motion.joints, world, motion.rest_offsets)
    for t in range(motion.num_frames):
        yield render_frame(starts[t], ends[t], cameras[t])


def render_frame(starts: np.ndarray, ends: np.ndarray, camera) -> BodyMaps:
    """The maps of one pose: capsule axes starts, ends (N, 3) from posed_capsules."""
    width, height = camera.width, camera.height
    rotation = camera.world_to_camera()  # rows: right, down, forward
    origin = np.asarray(camera.position, np.float64)
    a = (starts - origin) @ rotation.T  # capsule ends in camera coordinates (x right, y down, z forward)
    b = (ends - origin) @ rotation.T
    depth = np.full((height, width), np.inf)
    normal = np.zeros((height, width, 3))
    part = np.full((height, width), -1, np.int64)
    cx, cy = camera.principal_point
    for i, radius in enumerate(CAPSULE_RADIUS):
        box = _screen_box(a[i], b[i], radius, camera.focal, cx, cy, width, height)
        if box is None:
            continue
        x0, x1, y0, y1 = box
        u, v = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
        rays = np.stack([(u + 0.5 - cx) / camera.focal, (v + 0.5 - cy) / camera.focal, np.ones(u.shape)], -1)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        t, n = _ray_capsule(rays, a[i], b[i], radius)
        z = t * rays[..., 2]
        closer = z < depth[y0:y1, x0:x1]
        depth[y0:y1, x0:x1][closer] = z[closer]
        normal[y0:y1, x0:x1][closer] = n[closer]
        part[y0:y1, x0:x1][closer] = CAPSULE_START[i]
    normal[..., 1:] *= -1.0  # camera (right, down, forward) -> (right, up, towards the camera)
    return BodyMaps(depth, normal, part)


def _screen_box(a, b, radius, focal, cx, cy, width, height):
    """The pixel box (x0, x1, y0, y1) that a capsule can cover, or None if none."""
    near = min(a[2], b[2]) - radius
    if max(a[2], b[2]) + radius <= 1e-3:
        return None
    if near <= 1e-3:  # reaches behind the camera: test the whole image
        return 0, width, 0, height
    ends = np.stack([a, b])
    px = focal * ends[:, :2] / ends[:, 2:] + [cx, cy]
    pad = focal * radius / near + 2
    x0, y0 = np.floor(px.min(0) - pad).astype(int)
    x1, y1 = np.ceil(px.max(0) + pad).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    return (x0, x1, y0, y1) if x0 < x1 and y0 < y1 else None


def _ray_capsule(rays: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Rays from the origin (..., 3) unit against the capsule a-b of `radius` -> distance to
    the first hit (...,) (inf: missed) and the unit surface normal there (..., 3)."""
    axis = b - a
    length2 = float(axis @ axis)
    oa = -a  # ray origin minus a
    if length2 < 1e-12:
        along = np.zeros(rays.shape[:-1])
    else:
        # A point on the ray at distance t is at axis parameter s(t) = (t (d.axis) + oa.axis) / |axis|^2.
        d_axis = rays @ axis
        oa_axis = float(oa @ axis)
        qa = length2 - d_axis ** 2
        qb = length2 * (rays @ oa) - oa_axis * d_axis
        qc = length2 * float(oa @ oa) - oa_axis ** 2 - radius ** 2 * length2
        disc = qb ** 2 - qa * qc
        with np.errstate(invalid="ignore", divide="ignore"):
            t_side = np.where((disc >= 0) & (qa > 1e-12), (-qb - np.sqrt(np.maximum(disc, 0))) / qa, np.inf)
        s_side = (t_side * d_axis + oa_axis) / length2
        side_ok = np.isfinite(t_side) & (s_side > 0) & (s_side < 1) & (t_side > 0)
        along = np.where(side_ok, s_side, 0.0)
    # The caps (spheres at both ends), for rays that miss the side.
    t_best = np.full(rays.shape[:-1], np.inf)
    centre_best = np.zeros(rays.shape)
    for centre in ((a, b) if length2 >= 1e-12 else (a,)):
        proj = rays @ centre
        disc = proj ** 2 - (float(centre @ centre) - radius ** 2)
        t = np.where(disc >= 0, proj - np.sqrt(np.maximum(disc, 0)), np.inf)
        t = np.where(t > 0, t, np.inf)
        better = t < t_best
        t_best = np.where(better, t, t_best)
        centre_best = np.where(better[..., None], centre, centre_best)
    if length2 >= 1e-12:
        use_side = side_ok & (t_side <= t_best)
        t_best = np.where(use_side, t_side, t_best)
        centre_best = np.where(use_side[..., None], a + along[..., None] * axis, centre_best)
    hit = rays * np.where(np.isfinite(t_best), t_best, 0.0)[..., None]
    n = hit - centre_best
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    return t_best, n
