"""Stick-figure strips (every k-th frame side by side, like the paper's figures 7-10)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw

from posegen_core._io import atomic_write
from posegen_core.errors import PoseGenError
from posegen_core.geometry.skeleton import EDGES, JOINT_NAMES
from posegen_core.motion.motion import Motion

_LEFT, _RIGHT, _CENTRE = (40, 110, 220), (220, 60, 50), (60, 60, 60)


def _bone_colour(child: int) -> tuple[int, int, int]:
    name = JOINT_NAMES[child]
    return _LEFT if name.startswith("left") else _RIGHT if name.startswith("right") else _CENTRE


def render_strip(
    motions: Sequence[Motion], every: int = 8, cell: int = 120, view_deg: float = 30.0, titles: Sequence[str] | None = None
) -> Image.Image:
    """One row per motion, one figure per `every` frames, viewed from `view_deg` off the front.

    Each figure stands at its own pelvis position (horizontal travel removed), so poses are
    comparable; the row's label shows the motion's action.
    """
    if not motions:
        raise PoseGenError("render_strip needs at least one motion")
    if every < 1:
        raise PoseGenError(f"--every must be at least 1, got {every}")
    a = np.deg2rad(view_deg)
    label_h = 16
    cols = max(len(range(0, m.num_frames, every)) for m in motions)
    img = Image.new("RGB", (cols * cell + 10, len(motions) * (cell + label_h) + 4), "white")
    draw = ImageDraw.Draw(img)
    height = max(float(np.ptp(m.joints[..., 1])) for m in motions) or 1.0
    scale = 0.85 * cell / max(height, 1.2)
    for row, m in enumerate(motions):
        top = row * (cell + label_h) + label_h
        label = (titles[row] if titles else None) or " ".join(x for x in (m.action, m.style) if x) or f"motion {row}"
        draw.text((4, top - label_h + 2), label, fill=(0, 0, 0))
        floor = float(m.joints[..., 1].min())
        for col, t in enumerate(range(0, m.num_frames, every)):
            j = m.joints[t] - [m.joints[t, 0, 0], floor, m.joints[t, 0, 2]]
            sx = j[:, 0] * np.cos(a) + j[:, 2] * np.sin(a)
            px = col * cell + cell / 2 + 5 + sx * scale
            py = top + cell - 6 - j[:, 1] * scale
            draw.line([(col * cell + 8, top + cell - 6), ((col + 1) * cell, top + cell - 6)], fill=(200, 200, 200))
            for p, c in EDGES:
                draw.line([(px[p], py[p]), (px[c], py[c])], fill=_bone_colour(c), width=2)
            draw.text((col * cell + 8, top), str(t), fill=(150, 150, 150))
    return img


def write_strip(motions: Sequence[Motion], path: str, every: int = 8, title: str | None = None, **kw) -> str:
    """Render and write a PNG strip atomically; returns the path."""
    img = render_strip(motions, every=every, **kw)
    if title:
        canvas = Image.new("RGB", (img.width, img.height + 18), "white")
        canvas.paste(img, (0, 18))
        ImageDraw.Draw(canvas).text((4, 3), title, fill=(0, 0, 0))
        img = canvas
    with atomic_write(path) as f:
        img.save(f, format="PNG")
    return path
