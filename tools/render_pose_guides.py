"""Render docs/formats.md's pose-guide figure: a walk the bundled model generates, as the pose
guides `posegen guides --maps ...` writes them (DWPose drawing, depth, normal, body parts, mask;
the following camera), one row per frame shown.

    python tools/render_pose_guides.py [--model DIR] [--frames 0,10,20] [--out docs/pose_guides.png]
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv: list[str]) -> int:
    from posegen.exporters.guides.body_maps import iter_body_maps
    from posegen.exporters.guides.openpose import camera_track, keypoints_2d
    from posegen.exporters.guides.png import png_bytes
    from posegen.exporters.guides.pose_drawing import draw_dwpose_body

    from posegen_core._io import atomic_write
    from posegen_core.motion.motion import Motion
    from posegen_core.sampler.generator import Generator

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default=None, help="model folder (default: the bundled model)")
    p.add_argument("--action", default="walk")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", default="0,10,20", help="the frames shown, one row each")
    p.add_argument("--tile", default="128x192", help="each image's width x height in pixels")
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "pose_guides.png"))
    args = p.parse_args(argv)
    shown = [int(f) for f in args.frames.split(",")]
    width, height = (int(v) for v in args.tile.split("x"))
    (motion,) = Generator.load(args.model).generate(args.action, frames=max(shown) + 1, seed=args.seed)
    # The camera follows the whole walk; only the frames shown are drawn.
    cameras = [camera_track(motion, width, height, mode="follow")[t] for t in shown]
    frames = Motion.from_rotations(motion.root_translation[shown], motion.local_quat_wxyz[shown], motion.rest_offsets, motion.fps)

    def grey(image: np.ndarray) -> np.ndarray:
        return np.repeat(image[..., None], 3, axis=2)

    rows = []
    for keypoints, maps in zip(keypoints_2d(frames, cameras), iter_body_maps(frames, cameras)):
        tiles = [draw_dwpose_body(keypoints, width, height), grey(maps.depth_image()), maps.normal_image(),
                 maps.part_image(), grey(maps.mask_image())]
        rows.append(np.concatenate(tiles, axis=1))
    with atomic_write(args.out) as f:
        f.write(png_bytes(np.concatenate(rows, axis=0), level=9))
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
