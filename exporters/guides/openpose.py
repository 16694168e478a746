"""Pose guides for pose-guided video models, seen by a pinhole camera (fixed, following the
root, or orbiting it) and optionally aligned to a reference image's person: OpenPose keypoint
JSON (COCO-18, BODY_25; ControlNet's layout), DWPose skeleton images and an H.264 video of
them, and depth / normal / body-part / mask images of the capsule body (Champ's folders).

SMPL has no nose, eyes, ears, toes or heels: those are placed at fixed offsets in the frame
of the head and of each foot (the rig's world rotation of the joint carrying them).
"""
from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import json
import os

import numpy as np

from posegen_core._io import atomic_folder
from posegen_core.errors import PoseGenError
from posegen_core.geometry.kinematics import rig_world_matrices
from posegen_core.geometry.skeleton import JOINT_NAMES
from posegen_core.motion.motion import Motion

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

MAX_GUIDE_SIDE = 8192  # pixels; one RGB guide frame of 8192 x 8192 is 200 MB


class PoseGuideError(PoseGenError):
    """Bad camera or layout settings."""


def _sides_ok(width: int, height: int) -> bool:
    return 1 <= width <= MAX_GUIDE_SIDE and 1 <= height <= MAX_GUIDE_SIDE


@dataclasses.dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera at `position` looking at `target` (Y-up metres); `focal` in pixels,
    principal point `principal` (x, y) pixels, or the image centre when None; `up` the
    world direction that appears upwards (a rolled camera tilts it). Image x runs right, y
    down (OpenPose's pixels)."""

    width: int = 512
    height: int = 512
    focal: float = 600.0
    position: tuple[float, float, float] = (0.0, 1.0, 4.0)
    target: tuple[float, float, float] = (0.0, 0.9, 0.0)
    principal: tuple[float, float] | None = None
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)

    def __post_init__(self) -> None:
        if not _sides_ok(self.width, self.height) or not self.focal > 0:
            raise PoseGuideError(f"camera needs sides of 1 to {MAX_GUIDE_SIDE} pixels and a positive focal length, "
                                 f"got {self.width}x{self.height}, f={self.focal}")
        if np.linalg.norm(np.subtract(self.target, self.position)) < 1e-9:
            raise PoseGuideError("camera position and target are the same point")

    @property
    def principal_point(self) -> tuple[float, float]:
        return self.principal if self.principal is not None else (0.5 * self.width, 0.5 * self.height)

    def world_to_camera(self) -> np.ndarray:
        """(3, 3) rows: image right, image down, viewing direction."""
        forward = np.subtract(self.target, self.position).astype(np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        if np.linalg.norm(right) < 1e-9:
            raise PoseGuideError("camera looks along its up direction; move the target or give another up")
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return np.stack([right, down, forward])

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (..., 3) -> pixels (..., 2) and visible (...,): in front of the camera and
        inside the image."""
        cam = (np.asarray(points) - np.asarray(self.position)) @ self.world_to_camera().T
        depth = cam[..., 2]
        safe = np.where(depth > 1e-6, depth, 1.0)
        cx, cy = self.principal_point
        px = np.stack([self.focal * cam[..., 0] / safe + cx, self.focal * cam[..., 1] / safe + cy], axis=-1)
        inside = (px[..., 0] >= 0) & (px[..., 0] < self.width) & (px[..., 1] >= 0) & (px[..., 1] < self.height)
        return px, (depth > 1e-6) & inside

    def image_similarity(self, scale: float, shift: tuple[float, float], width: int, height: int) -> PinholeCamera:
        """The camera whose image is this one's scaled by `scale` about the origin, then
        shifted by `shift` pixels, on a width x height canvas."""
        cx, cy = self.principal_point
        return dataclasses.replace(self, width=width, height=height, focal=self.focal * scale,
                                   principal=(scale * cx + shift[0], scale * cy + shift[1]))

    def to_json(self) -> dict:
        return {"width": self.width, "height": self.height, "focal": self.focal, "position": list(self.position),
                "target": list(self.target), "up": list(self.up), "principal_point": list(self.principal_point)}


def camera_from_lens(position, forward, up, lens_mm: float, sensor_mm: float, width: int, height: int,
                     sensor_fit: str = "AUTO", shift: tuple[float, float] = (0.0, 0.0)) -> PinholeCamera:
    """A PinholeCamera from a physical camera (as Blender describes one): Y-up position,
    viewing direction and up direction; focal length and sensor size in mm; which image
    side the sensor spans ("AUTO": the longer, "HORIZONTAL", "VERTICAL"); lens shift as a
    share of the longer side (Blender's shift_x, shift_y: the view moves right and up, so the
    principal point moves left and down)."""
    fit = sensor_fit if sensor_fit != "AUTO" else ("HORIZONTAL" if width >= height else "VERTICAL")
    focal = lens_mm / sensor_mm * (width if fit == "HORIZONTAL" else height)
    longer = max(width, height)
    principal = (0.5 * width - shift[0] * longer, 0.5 * height + shift[1] * longer)
    p = np.asarray(position, np.float64)
    tx, ty, tz = (float(v) for v in p + np.asarray(forward, np.float64))
    px, py, pz = (float(v) for v in p)
    ux, uy, uz = (float(v) for v in up)
    return PinholeCamera(width, height, float(focal), (px, py, pz), (tx, ty, tz), principal, (ux, uy, uz))


CAMERA_MODES = ("fixed", "follow", "orbit")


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


def camera_track(motion: Motion, width: int = 512, height: int = 512, fov_deg: float = 40.0, mode: str = "fixed",
                 orbit_degrees: float = 360.0) -> list[PinholeCamera]:
    """One camera per frame. fixed: fit_camera's; follow: fitted to the motion seen from its
    root's ground path, moving with the root; orbit: as follow, also turning `orbit_degrees`
    about the root's vertical axis over the clip (counter-clockwise seen from above)."""
    if mode not in CAMERA_MODES:
        raise PoseGuideError(f"unknown camera mode {mode!r}; valid: {', '.join(CAMERA_MODES)}")
    if mode == "fixed":
        return [fit_camera(motion, width, height, fov_deg)] * motion.num_frames
    ground = motion.root_translation * np.array([1.0, 0.0, 1.0])  # (T, 3) the root's ground path
    local = Motion.from_rotations(motion.root_translation - ground, motion.local_quat_wxyz, motion.rest_offsets, motion.fps)
    base = fit_camera(local, width, height, fov_deg)
    turns = np.deg2rad(orbit_degrees) * np.linspace(0.0, 1.0, motion.num_frames) if mode == "orbit" else \
        np.zeros(motion.num_frames)
    cameras = []
    for t in range(motion.num_frames):
        c, s = np.cos(turns[t]), np.sin(turns[t])
        about_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        target = np.asarray(base.target)
        position = target + about_y @ (np.asarray(base.position) - target)
        px, py, pz = (float(v) for v in position + ground[t])
        tx, ty, tz = (float(v) for v in target + ground[t])
        cameras.append(dataclasses.replace(base, position=(px, py, pz), target=(tx, ty, tz)))
    return cameras


@dataclasses.dataclass(frozen=True)
class Reference:
    """The person in a reference image that the guides are aligned to: the image's size and
    a box (x0, y0, x1, y1) in its pixels, either around the whole person ("person") or around
    their visible OpenPose keypoints of a layout ("coco18", "body25")."""

    width: int
    height: int
    box: tuple[float, float, float, float]
    kind: str = "person"

    def __post_init__(self) -> None:
        x0, y0, x1, y1 = self.box
        if not _sides_ok(self.width, self.height):
            raise PoseGuideError(f"reference image needs sides of 1 to {MAX_GUIDE_SIDE} pixels, got {self.width}x{self.height}")
        if not (x1 > x0 and y1 > y0 and np.all(np.isfinite(self.box))):
            raise PoseGuideError(f"reference box must be x0,y0,x1,y1 with x1 > x0 and y1 > y0, got {self.box}")
        if self.kind not in ("person", *LAYOUTS):
            raise PoseGuideError(f"unknown reference kind {self.kind!r}; valid: person, {', '.join(LAYOUTS)}")

    @classmethod
    def from_openpose_json(cls, path: str, width: int | None = None, height: int | None = None) -> Reference:
        """From the OpenPose / DWPose JSON of the reference image (its first person's
        pose_keypoints_2d, 18 or 25 keypoints; canvas_width/height, else width/height)."""
        try:
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
            flat = np.asarray(data["people"][0]["pose_keypoints_2d"], np.float64)
            width = int(data.get("canvas_width", width))
            height = int(data.get("canvas_height", height))
        except (OSError, ValueError, KeyError, IndexError, TypeError) as e:
            raise PoseGuideError(f"{path}: not an OpenPose keypoint file with a person and a canvas size "
                                 f"({type(e).__name__}: {e})") from None
        layout = {54: "coco18", 75: "body25"}.get(flat.size)
        if layout is None:
            raise PoseGuideError(f"{path}: pose_keypoints_2d holds {flat.size} numbers; want 54 (COCO-18) or 75 (BODY_25)")
        points = flat.reshape(-1, 3)
        seen = points[points[:, 2] > 0, :2]
        if len(seen) < 2:
            raise PoseGuideError(f"{path}: fewer than two keypoints with confidence > 0")
        return cls(width, height, (*seen.min(0), *seen.max(0)), layout)


def _silhouette_points(motion: Motion) -> np.ndarray:
    """(T, K, 3) points on the body's outline: BODY_25's keypoints (toes and heels included)
    and the top of the head."""
    world = rig_world_matrices(motion.local_quat_wxyz)
    head = J["head"]
    top = motion.joints[:, head] + world[:, head] @ np.array([0.0, 0.13, 0.0])
    return np.concatenate([keypoints_3d(motion, "body25"), top[:, None]], axis=1)


def align_to_reference(cameras: list[PinholeCamera], motion: Motion, reference: Reference) -> list[PinholeCamera]:
    """The cameras with their images scaled and shifted (one similarity for all frames) so
    that the first frame's person box has the reference's height and its bottom centre (the
    feet) lands on the reference box's, on the reference's canvas."""
    points = _silhouette_points(motion)[:1] if reference.kind == "person" else keypoints_3d(motion, reference.kind)[:1]
    px, _ = cameras[0].project(points[0])
    (x0, y0), (x1, y1) = px.min(0), px.max(0)
    if y1 - y0 < 1e-6:
        raise PoseGuideError("the first frame's person has no height on screen; cannot align it to the reference")
    rx0, ry0, rx1, ry1 = reference.box
    scale = (ry1 - ry0) / (y1 - y0)
    shift = (0.5 * (rx0 + rx1) - scale * 0.5 * (x0 + x1), ry1 - scale * y1)
    return [c.image_similarity(scale, shift, reference.width, reference.height) for c in cameras]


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


def keypoints_2d(motion: Motion, camera: PinholeCamera | list[PinholeCamera], layout: str = "coco18") -> np.ndarray:
    """(T, K, 3) OpenPose keypoints: x, y pixels and confidence (1 visible, 0 not, with x = y
    = 0); one camera for every frame, or a list with one per frame."""
    points = keypoints_3d(motion, layout)
    if isinstance(camera, PinholeCamera):
        px, visible = camera.project(points)
    else:
        projected = [c.project(p) for c, p in zip(camera, points)]
        px, visible = np.stack([p for p, _ in projected]), np.stack([v for _, v in projected])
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




BODY_MAPS = ("depth", "normal", "semantic_map", "mask")  # Champ's folder names


@dataclasses.dataclass(frozen=True)
class GuideOptions:
    """What write_pose_guides writes. width, height: the canvas (a reference's size replaces
    it); fov_deg: the fitted camera's field of view; camera: one of CAMERA_MODES
    (orbit_degrees for "orbit"); fps: resample the motion first (None: its own); video: an
    H.264 dwpose.mp4 beside the images; maps: any of BODY_MAPS; reference: align to it.
    A subclass may write another layout (write_layout: presets.PresetOptions)."""

    width: int = 512
    height: int = 512
    fov_deg: float = 40.0
    camera: str = "fixed"
    orbit_degrees: float = 360.0
    fps: float | None = None
    video: bool = False
    maps: tuple[str, ...] = ()
    reference: Reference | None = None

    def __post_init__(self) -> None:
        width, height = self.canvas
        if not _sides_ok(width, height) or not 1 <= self.fov_deg < 180:
            raise PoseGuideError(f"pose guides need sides of 1 to {MAX_GUIDE_SIDE} pixels and a field of view of "
                                 f"1 to 179 degrees, got {width}x{height} and {self.fov_deg}")
        if self.camera not in CAMERA_MODES:
            raise PoseGuideError(f"unknown camera mode {self.camera!r}; valid: {', '.join(CAMERA_MODES)}")
        unknown = [m for m in self.maps if m not in BODY_MAPS]
        if unknown:
            raise PoseGuideError(f"unknown body map(s) {', '.join(unknown)}; valid: {', '.join(BODY_MAPS)}")
        if self.fps is not None and not (np.isfinite(self.fps) and self.fps > 0):
            raise PoseGuideError(f"guide fps must be a positive number, got {self.fps}")
        if self.video:
            from .video import check_video_size

            check_video_size(width, height)

    @property
    def canvas(self) -> tuple[int, int]:
        return (self.reference.width, self.reference.height) if self.reference else (self.width, self.height)

    def write_layout(self, motion: Motion, folder: str, cameras: list[PinholeCamera] | None) -> str | None:
        """Write another layout than write_pose_guides' and return its folder; None: the
        general layout (this class)."""
        return None


def guide_cameras(motion: Motion, options: GuideOptions) -> list[PinholeCamera]:
    """The per-frame cameras of the guides: the camera track, aligned to the reference."""
    cameras = camera_track(motion, options.width, options.height, options.fov_deg, options.camera, options.orbit_degrees)
    return align_to_reference(cameras, motion, options.reference) if options.reference else cameras


def write_pose_guides(motion: Motion, folder: str, options: GuideOptions = GuideOptions(),
                      cameras: list[PinholeCamera] | None = None) -> str:
    """Write `folder`/ with, per frame f: coco18/ and body25/frame_{f:06d}_keypoints.json
    (OpenPose / ControlNet JSON), dwpose/frame_{f:06d}.png (DWPose drawing); with
    options.video dwpose.mp4; with options.maps depth/, normal/, semantic_map/, mask/ images
    of the body; and camera.json (each frame's camera). The folder appears complete or not
    at all (built beside it, then renamed). `cameras` (one per frame, after any resampling)
    replace the options' camera track and reference. Options that write their own layout
    (GuideOptions.write_layout) write that instead. Returns the folder."""
    from .png import write_png

    written = options.write_layout(motion, folder, cameras)
    if written is not None:
        return written
    from .pose_drawing import draw_dwpose_body

    if options.fps is not None:
        motion = motion.resampled(options.fps)
    mode = options.camera if cameras is None else "given"
    if cameras is None:
        cameras = guide_cameras(motion, options)
    elif len(cameras) != motion.num_frames:
        raise PoseGuideError(f"{len(cameras)} cameras for {motion.num_frames} frames; give one per frame")
    width, height = cameras[0].width, cameras[0].height
    keypoints = {layout: keypoints_2d(motion, cameras, layout) for layout in LAYOUTS}
    with atomic_folder(folder) as tmp:
        with open(os.path.join(tmp, "camera.json"), "w") as f:
            json.dump({"fps": motion.fps, "frames": motion.num_frames, "mode": mode,
                       "reference": dataclasses.asdict(options.reference) if options.reference else None,
                       "cameras": [c.to_json() for c in cameras]}, f, indent=1)
        for layout, per_frame in keypoints.items():
            os.mkdir(os.path.join(tmp, layout))
            for t, kp in enumerate(per_frame):
                with open(os.path.join(tmp, layout, f"frame_{t:06d}_keypoints.json"), "w") as f:
                    json.dump(openpose_frame(kp, cameras[t]), f)
        os.mkdir(os.path.join(tmp, "dwpose"))
        # PNG compression (zlib) releases the GIL: it runs on a second thread beside the drawing
        # and the video encoder.
        with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
            pending: collections.deque = collections.deque()

            def skeleton_frames():
                for t, kp in enumerate(keypoints["coco18"]):
                    image = draw_dwpose_body(kp, width, height)
                    pending.append(pool.submit(write_png, os.path.join(tmp, "dwpose", f"frame_{t:06d}.png"), image))
                    while len(pending) > 8:  # at most 8 frames wait in memory
                        pending.popleft().result()
                    yield image

            if options.video:
                from .video import write_mp4

                write_mp4(skeleton_frames(), os.path.join(tmp, "dwpose.mp4"), motion.fps)
            else:
                for _ in skeleton_frames():
                    pass
            for done in pending:
                done.result()  # re-raises a failed write here, inside the temporary folder
        if options.maps:
            _write_body_maps(motion, cameras, tmp, options.maps)
    return folder


def _write_body_maps(motion: Motion, cameras: list[PinholeCamera], folder: str, maps: tuple[str, ...]) -> None:
    from .body_maps import iter_body_maps
    from .png import write_png

    for name in maps:
        os.mkdir(os.path.join(folder, name))
    for t, frame in enumerate(iter_body_maps(motion, cameras)):
        images = {"depth": frame.depth_image, "normal": frame.normal_image, "semantic_map": frame.part_image,
                  "mask": frame.mask_image}
        for name in maps:
            write_png(os.path.join(folder, name, f"frame_{t:06d}.png"), images[name]())
