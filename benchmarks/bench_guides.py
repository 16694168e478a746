"""Pose guides for a 120-frame walk on a 512 x 768 canvas: DWPose images and the H.264 video.
Baseline: the same frames drawn by controlnet-aux's DWPose drawing (OpenCV), saved by Pillow
and encoded the same way, in the same process."""
from __future__ import annotations

import glob
import os
import tempfile

import numpy as np

from benchmarks.timing import best_of
from tests.tools import controlnet_aux_dwpose


def run(frames: int = 120, width: int = 512, height: int = 768, repeats: int = 3) -> list[dict]:
    from PIL import Image
    from posegen.exporters.guides import openpose, pose_drawing
    from posegen.exporters.guides.video import write_mp4

    from posegen_core.sampler.generator import Generator

    motion = Generator.load().generate("walk", frames=frames, seed=0)[0]
    options = openpose.GuideOptions(width, height, video=True)
    reference = controlnet_aux_dwpose.load()
    with tempfile.TemporaryDirectory() as tmp:
        counter = iter(range(10 ** 6))

        def ours_cold():  # the limb shapes' cache emptied: as in a fresh process
            pose_drawing._limb_offsets.cache_clear()
            openpose.write_pose_guides(motion, os.path.join(tmp, f"ours{next(counter)}"), options)

        ours = best_of(ours_cold, repeats)

        def baseline():
            folder = os.path.join(tmp, f"base{next(counter)}")
            os.mkdir(folder)
            keypoints = openpose.keypoints_2d(motion, openpose.guide_cameras(motion, options), "coco18")

            def images():
                for t, kp in enumerate(keypoints):
                    subset = np.where(kp[:, 2] > 0, np.arange(18), -1)[None].astype(float)
                    image = reference.draw_bodypose(np.zeros((height, width, 3), np.uint8), kp[:, :2] / [width, height], subset)
                    Image.fromarray(image).save(os.path.join(folder, f"frame_{t:06d}.png"), compress_level=1)
                    yield image

            write_mp4(images(), os.path.join(folder, "dwpose.mp4"), motion.fps)

        base = best_of(baseline, repeats)
        assert len(glob.glob(os.path.join(tmp, "ours0", "dwpose", "*.png"))) == frames
    return [{"benchmark": f"pose guides: {frames} DWPose frames {width}x{height} + mp4", "value": ours, "unit": "s",
             "baseline": "controlnet-aux draw_bodypose (OpenCV) + Pillow PNG + same mp4", "baseline_value": base,
             "ratio": base / ours, "goal": "< 2 s"}]
