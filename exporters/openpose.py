"""Pose guides for pose-guided video models: OpenPose keypoint JSON (COCO-18, BODY_25) seen by
a pinhole camera, and OpenPose-style skeleton images (black background) as a PNG sequence.

SMPL has no nose, eyes, ears, toes or heels: those are placed at fixed offsets in the frame
of the head and of each foot (the rig's world rotation of the joint carrying them).
"""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from posegen_core._io import atomic_folder
from posegen_core.errors import PoseGenError
from posegen_core.kinematics import rig_world_matrices
from posegen_core.motion import Motion
from posegen_core.skeleton import JOINT_NAMES

J = {name: i for i, name in enumerate(JOINT_NAMES)}

# Points SMPL lacks: (carrying joint, offset in that joint's rest frame, metres). Rest frame:
# the body faces +Z, its left is +X, up is +Y.
_EXTRA = {
    "nose": ("head", (0.0, 0.03, 0.11)),
    "left_eye": ("head", (0.035, 0.07, 0.09)),
    "right_eye": ("head", (-0.035, 0.07, 0.09)),
    "left_ear": ("head", (0.075, 0.05, 0.0)),
    "right_ear": ("head", (-0.075, 0.05, 0.0)),
    "left_big_toe": ("left_ankle", (-0.01, -0.08, 0.19)),
    "left_small_toe": ("left_ankle", (0.05, -0.08, 0.17)),
    "left_heel": ("left_ankle", (0.0, -0.07, -0.05)),
    "right_big_toe": ("right_ankle", (0.01, -0.08, 0.19)),
    "right_small_toe": ("right_ankle", (-0.05, -0.08, 0.17)),
    "right_heel": ("right_ankle", (0.0, -0.07, -0.05)),
}

# OpenPose keypoint orders. "neck" is OpenPose's (between the shoulders), "mid_hip" the
# pelvis.
LAYOUTS = {
    "coco18": ("nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "left_elbow",
               "left_wrist", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle",
               "right_eye", "left_eye", "right_ear", "left_ear"),
    "body25": ("nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "left_elbow",
               "left_wrist", "mid_hip", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee",
               "left_ankle", "right_eye", "left_eye", "right_ear", "left_ear", "left_big_toe", "left_small_toe",
               "left_heel", "right_big_toe", "right_small_toe", "right_heel"),
}

# OpenPose's COCO-18 drawing: limbs as (keypoint, keypoint) and one colour per limb/point.
COCO_LIMBS = ((1, 2), (1, 5), (2, 3), (3, 4), (5, 6), (6, 7), (1, 8), (8, 9), (9, 10), (1, 11), (11, 12),
              (12, 13), (1, 0), (0, 14), (14, 16), (0, 15), (15, 17))
COCO_COLOURS = ((255, 0, 0), (255, 85, 0), (255, 170, 0), (255, 255, 0), (170, 255, 0), (85, 255, 0), (0, 255, 0),
                (0, 255, 85), (0, 255, 170), (0, 255, 255), (0, 170, 255), (0, 85, 255), (0, 0, 255),
                (85, 0, 255), (170, 0, 255), (255, 0, 255), (255, 0, 170), (255, 0, 85))


MAX_GUIDE_SIDE = 8192  # pixels; one RGB guide frame of 8192 x 8192 is 200 MB


class PoseGuideError(PoseGenError):
    """Bad camera or layout settings."""


@dataclasses.dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera at `position` looking at `target` (Y-up metres); `focal` in pixels,
    principal point at the image centre. Image x runs right, y down (OpenPose's pixels)."""

    width: int = 512
    height: int = 512
    focal: float = 600.0
    position: tuple[float, float, float] = (0.0, 1.0, 4.0)
    target: tuple[float, float, float] = (0.0, 0.9, 0.0)

    def __post_init__(self) -> None:
        if not (1 <= self.width <= MAX_GUIDE_SIDE and 1 <= self.height <= MAX_GUIDE_SIDE) or not self.focal > 0:
            raise PoseGuideError(f"camera needs sides of 1 to {MAX_GUIDE_SIDE} pixels and a positive focal length, "
                                 f"got {self.width}x{self.height}, f={self.focal}")
        if np.linalg.norm(np.subtract(self.target, self.position)) < 1e-9:
            raise PoseGuideError("camera position and target are the same point")

    def world_to_camera(self) -> np.ndarray:
        """(3, 3) rows: image right, image down, viewing direction."""
        forward = np.subtract(self.target, self.position).astype(np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 1.0, 0.0])
        if np.linalg.norm(right) < 1e-9:
            raise PoseGuideError("camera looks straight up or down; move the target")
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return np.stack([right, down, forward])

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (..., 3) -> pixels (..., 2) and visible (...,): in front of the camera and
        inside the image."""
        cam = (np.asarray(points) - np.asarray(self.position)) @ self.world_to_camera().T
        depth = cam[..., 2]
        safe = np.where(depth > 1e-6, depth, 1.0)
        px = np.stack([self.focal * cam[..., 0] / safe + 0.5 * self.width,
                       self.focal * cam[..., 1] / safe + 0.5 * self.height], axis=-1)
        inside = (px[..., 0] >= 0) & (px[..., 0] < self.width) & (px[..., 1] >= 0) & (px[..., 1] < self.height)
        return px, (depth > 1e-6) & inside


def fit_camera(motion: Motion, width: int = 512, height: int = 512, fov_deg: float = 40.0, margin: float = 0.15) -> PinholeCamera:
    """A static camera in front of the motion (on +Z, the rest facing) that keeps every frame
    in view with `margin` to spare."""
    lo, hi = motion.joints.reshape(-1, 3).min(0), motion.joints.reshape(-1, 3).max(0)
    centre = 0.5 * (lo + hi)
    focal = 0.5 * min(width, height) / np.tan(np.deg2rad(fov_deg) / 2)
    half_w, half_h = 0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1])
    need = (1 + margin) * max(half_w * focal / (0.5 * width), half_h * focal / (0.5 * height))
    # `need` from the nearest joints' plane, so the nearest joints fit too.
    return PinholeCamera(width, height, float(focal), (float(centre[0]), float(centre[1]), float(hi[2] + need)),
                         (float(centre[0]), float(centre[1]), float(centre[2])))


def keypoints_3d(motion: Motion, layout: str = "coco18") -> np.ndarray:
    """(T, K, 3) world positions of the layout's keypoints."""
    if layout not in LAYOUTS:
        raise PoseGuideError(f"unknown keypoint layout {layout!r}; valid: {', '.join(LAYOUTS)}")
    world = rig_world_matrices(motion.local_quat_wxyz)
    joints = motion.joints
    out = []
    for name in LAYOUTS[layout]:
        if name == "neck":
            out.append(0.5 * (joints[:, J["left_shoulder"]] + joints[:, J["right_shoulder"]]))
        elif name == "mid_hip":
            out.append(joints[:, J["pelvis"]])
        elif name in J:  # keypoints that are SMPL joints of the same name
            out.append(joints[:, J[name]])
        else:
            carrier, offset = _EXTRA[name]
            out.append(joints[:, J[carrier]] + world[:, J[carrier]] @ np.asarray(offset))
    return np.stack(out, axis=1)


def keypoints_2d(motion: Motion, camera: PinholeCamera, layout: str = "coco18") -> np.ndarray:
    """(T, K, 3) OpenPose keypoints: x, y pixels and confidence (1 visible, 0 not, with x = y = 0)."""
    px, visible = camera.project(keypoints_3d(motion, layout))
    out = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)
    out[~visible] = 0.0
    return out


def openpose_frame(keypoints: np.ndarray, camera: PinholeCamera) -> dict:
    """One frame's OpenPose JSON (one person): keypoints (K, 3)."""
    return {
        "version": 1.3,
        "canvas_width": camera.width,
        "canvas_height": camera.height,
        "people": [{
            "person_id": [-1],
            "pose_keypoints_2d": [round(float(v), 3) for v in keypoints.reshape(-1)],
            "face_keypoints_2d": [], "hand_left_keypoints_2d": [], "hand_right_keypoints_2d": [],
            "pose_keypoints_3d": [], "face_keypoints_3d": [], "hand_left_keypoints_3d": [], "hand_right_keypoints_3d": [],
        }],
    }


def draw_coco18(keypoints: np.ndarray, width: int, height: int, stick: int = 4):
    """A PIL image of one frame's COCO-18 keypoints (K, 3) in OpenPose's colours: limbs at 60%
    brightness, joints as discs, black background."""
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (width, height), (0, 0, 0))
    draw = ImageDraw.Draw(image)
    for i, (a, b) in enumerate(COCO_LIMBS):
        if keypoints[a, 2] > 0 and keypoints[b, 2] > 0:
            colour = tuple(int(0.6 * c) for c in COCO_COLOURS[i])
            draw.line([tuple(keypoints[a, :2]), tuple(keypoints[b, :2])], fill=colour, width=2 * stick)
    for k in range(len(keypoints)):
        if keypoints[k, 2] > 0:
            x, y = keypoints[k, :2]
            draw.ellipse([x - stick, y - stick, x + stick, y + stick], fill=COCO_COLOURS[k])
    return image


def write_pose_guides(motion: Motion, folder: str, camera: PinholeCamera | None = None,
                      layouts: tuple[str, ...] = ("coco18", "body25"), images: bool = True) -> str:
    """Write `folder`/ with, per frame f, {layout}/frame_{f:06d}_keypoints.json for each layout
    and images/frame_{f:06d}.png (COCO-18), plus camera.json. The folder appears complete or
    not at all (built beside it, then renamed). Returns the folder."""
    camera = camera or fit_camera(motion)
    per_layout = {layout: keypoints_2d(motion, camera, layout) for layout in layouts}
    if images and "coco18" not in per_layout:
        per_layout["coco18"] = keypoints_2d(motion, camera, "coco18")
    with atomic_folder(folder) as tmp:
        with open(os.path.join(tmp, "camera.json"), "w") as f:
            json.dump({**dataclasses.asdict(camera), "fps": motion.fps, "frames": motion.num_frames}, f, indent=2)
        for layout in layouts:
            os.mkdir(os.path.join(tmp, layout))
            for t, kp in enumerate(per_layout[layout]):
                with open(os.path.join(tmp, layout, f"frame_{t:06d}_keypoints.json"), "w") as f:
                    json.dump(openpose_frame(kp, camera), f)
        if images:
            os.mkdir(os.path.join(tmp, "images"))
            for t, kp in enumerate(per_layout["coco18"]):
                draw_coco18(kp, camera.width, camera.height).save(os.path.join(tmp, "images", f"frame_{t:06d}.png"))
    return folder
