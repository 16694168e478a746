"""Pose guides laid out as each pose-guided video model's own preprocessing writes them
(`--guide-preset`): its canvas, frame rate, clip length and overlap, folder and file names,
drawing and colour order, and its alignment to the reference person: the box alignment of
openpose.align_to_reference, or UniAnimate's per-limb alignment (align_limbs).

The facts come from each model's repository at the commit in SOURCES (tests/test_guide_presets.py
checks the files against them). SMPL-24 has no hands and no face: DWPose's 42 hand and 68 face
points are written absent the way DWPose marks an undetected point (coordinates -1, score 0),
and no hand or face is drawn. DWPose's six foot points (big toe, small toe, heel of each
foot) are derived from SMPL's ankle and toe joints (foot_points_3d); UniAnimate's two foot
points are the mean of each foot's big and small toe, as its preprocessing takes them.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np

from posegen_core._io import atomic_folder
from posegen_core.geometry.kinematics import rig_world_matrices
from posegen_core.motion.motion import Motion

from .openpose import (
    MAX_GUIDE_SIDE,
    GuideOptions,
    J,
    PinholeCamera,
    PoseGuideError,
    Reference,
    align_to_reference,
    camera_track,
    keypoints_2d,
)

# repository -> commit the facts below were read at
SOURCES = {
    "Tencent/MimicMotion": "62f91e1f4ab750e1ab0d96c08f2d199b6e84e8b1",
    "ali-vilab/UniAnimate-DiT": "884ac92aab496a6f0fdc5733eec1799519fb0cc1",
    "Wan-Video/Wan2.2": "42bf4cfaa384bc21833865abc2f9e6c0e67233dc",
    "Francis-Rings/StableAnimator": "020e7f23a768410e0183ce943397d96a609f4ec1",
    "fudan-generative-vision/champ": "02e5533dcb7027622943d011e7c6ebbe4e1536ab",
    "huggingface/controlnet_aux": "0.0.10 (the installed package)",
}
ALIGNMENTS = ("box", "limbs")


@dataclasses.dataclass(frozen=True)
class Preset:
    """One model's layout. width x height: the canvas the files are drawn on; fps: the frame
    rate its frames stand for; clip, overlap: the frames it generates at once and how many
    of them the next clip shares (0, 0: it takes the whole sequence); align: its alignment;
    bgr: the model reads the skeleton with red and blue swapped (its preprocessing writes
    OpenCV's BGR canvas as RGB or the other way round); hires: DWPose drawn on a canvas whose
    shorter side is 2160 px, then resized (MimicMotion's draw_pose, ref_w=2160)."""

    name: str
    model: str
    width: int
    height: int
    fps: float | None
    clip: int
    overlap: int
    align: str
    bgr: bool
    hires: bool
    files: str
    sources: tuple[str, ...]
    notes: str = ""


PRESETS = {p.name: p for p in (
    Preset("mimicmotion", "MimicMotion", 576, 1024, 15.0, 72, 6, "box", True, True,
           "poses/0000.png (the reference pose), poses/0001.png... (the motion): the pose_pixels its pipeline takes",
           ("Tencent/MimicMotion configs/test.yaml: resolution 576, num_frames 72, frames_overlap 6, sample_stride 2, fps 15",
            "Tencent/MimicMotion constants.py: ASPECT_RATIO 9/16 (576 -> 1024 high)",
            "Tencent/MimicMotion inference.py preprocess: the reference image's pose first, then the video's",
            "Tencent/MimicMotion mimicmotion/dwpose/util.py draw_pose: ref_w=2160, resized, BGR2RGB",
            "Tencent/MimicMotion mimicmotion/pipelines/pipeline_mimicmotion.py: tiles of tile_size frames, "
            "frame 0 in each, step tile_size - tile_overlap"),
           "each 72-frame tile is frame 0 (the reference pose) and 71 motion frames"),
    Preset("unianimate", "UniAnimate-DiT", 512, 768, 15.0, 81, 8, "limbs", True, False,
           "0000.jpg, 0001.jpg... (DWPose body with foot points) and pose.jpg (the reference's pose)",
           ("ali-vilab/UniAnimate-DiT run_align_pose.py: draw_pose(H=768, W=512), str(i).zfill(4)+'.jpg', pose.jpg, "
            "cv2.imwrite; per-limb ratios from the first frame; foot = mean of big and small toe",
            "ali-vilab/UniAnimate-DiT examples/unianimate_wan/inference_unianimate_wan_480p.py: height 832, width 480, "
            "max_frames 81, sorted(os.listdir) without pose.jpg, save_video fps=15",
            "ali-vilab/UniAnimate-DiT examples/unianimate_wan/inference_unianimate_wan_long_video_480p.py: "
            "context_size 21, context_overlap 4 ((4-2)*4 = 8 frames overlapped)"),
           "the model resizes the 512x768 pose images to 480x832"),
    Preset("wan-animate", "Wan2.2-Animate", 1280, 720, 30.0, 77, 1, "box", False, False,
           "src_pose.mp4, src_face.mp4 (512x512, black: SMPL has no face), src_ref.png (--guide-reference-image)",
           ("Wan-Video/Wan2.2 wan/modules/animate/preprocess/preprocess_data.py: resolution_area 1280x720, fps 30",
            "Wan-Video/Wan2.2 wan/modules/animate/preprocess/process_pipepline.py: src_pose.mp4, src_face.mp4 "
            "(512x512 crops), src_ref.png",
            "Wan-Video/Wan2.2 wan/configs/wan_animate_14B.py: frame_num 77, sample_fps 30",
            "Wan-Video/Wan2.2 wan/animate.py: clip_len 77, refert_num 1 (README), get_valid_len pads to "
            "1 + k * (clip_len - refert_num)"),
           "a reference image's area is fitted to 1280x720 with sides divisible by 16 (resize_by_area)"),
    Preset("stableanimator", "StableAnimator", 576, 1024, 20.0, 16, 4, "box", False, True,
           "poses/frame_0.png..., faces/frame_0.png... (black masks: SMPL has no face), reference.png",
           ("Francis-Rings/StableAnimator README.md: poses/, faces/, reference.png; frame_i.png; 576x1024 or 512x512; "
            "ffmpeg -framerate 20",
            "Francis-Rings/StableAnimator command_basic_infer.sh: --width=576 --height=1024 --tile_size=16 "
            "--frames_overlap=4",
            "Francis-Rings/StableAnimator inference_basic.py load_images_from_folder: *.png sorted by "
            "int(name.split('_')[1].split('.')[0])",
            "Francis-Rings/StableAnimator DWPose/skeleton_extraction.py: draw_pose ref_w=2160, BGR2RGB, cv2.imwrite")),
    Preset("champ", "Champ", 512, 512, 24.0, 0, 0, "box", False, False,
           "dwpose/, depth/, normal/, semantic_map/, mask/ with 0000.png... (the same names in each)",
           ("fudan-generative-vision/champ configs/inference/inference.yaml: width 512, height 512, guidance_types "
            "depth normal semantic_map dwpose",
            "fudan-generative-vision/champ inference.py combine_guidance_data: sorted(Path(folder/type).iterdir()), "
            "equal lengths asserted",
            "fudan-generative-vision/champ scripts/data_processors/smpl/render_condition_maps.py: depth, normal, "
            "semantic_map, mask folders, one name per frame",
            "fudan-generative-vision/champ utils/video_utils.py save_videos_grid fps=24")),
    Preset("controlnet", "ControlNet (OpenPose)", 512, 512, None, 0, 0, "box", False, False,
           "coco18/frame_000000_keypoints.json (OpenPose COCO-18 JSON), dwpose/frame_000000.png",
           ("huggingface/controlnet_aux dwpose/util.py draw_bodypose (tests/test_pose_guides.py: pixel for pixel)",)),
)}
PRESET_NAMES = tuple(PRESETS)
# The flags' help (guide_args) and the panel's menu (blender_addon) read these.
PRESET_HELP = ("lay the guides out as this model's own preprocessing writes them (size, frame rate, clips, "
               "folders, file names, alignment): " + ", ".join(PRESET_NAMES))
ALIGN_HELP = ("box: one scale and shift (the reference's person box); limbs: UniAnimate's per-limb lengths of the "
              "reference pose (default: the preset's)")
REFERENCE_IMAGE_HELP = "the reference image, copied where the preset's model reads it (src_ref.png, reference.png)"


def preset(name: str) -> Preset:
    if name not in PRESETS:
        raise PoseGuideError(f"unknown guide preset {name!r}; valid: {', '.join(PRESET_NAMES)}")
    return PRESETS[name]


# ---- keypoints ------------------------------------------------------------------------------

# OpenPose-18 limbs as (parent, child), from the neck outwards, and the two foot limbs of
# UniAnimate's 20-point body (ankle -> foot): the tree align_limbs walks.
LIMB_TREE = ((1, 2), (2, 3), (3, 4), (1, 5), (5, 6), (6, 7), (1, 8), (8, 9), (9, 10), (1, 11), (11, 12), (12, 13),
             (1, 0), (0, 14), (14, 16), (0, 15), (15, 17), (13, 18), (10, 19))
DWPOSE_POINTS = 134  # body 18, feet 6, face 68, hands 2 x 21 (DWPose's candidate after its neck)
FOOT_NOTE = ("feet (18-23: left big toe, small toe, heel, right big toe, small toe, heel) derived from SMPL's ankle "
             "and toe joints: the toes 30% (big) and 20% (small) of the ankle-to-toe-joint vector beyond the toe "
             "joint, 2 cm inside and 3 cm outside it; the heel 35% of that vector behind the ankle on the ground "
             "and 80% of the way down to the toe joint's height")
ABSENT_NOTE = ("face (24-91) and hands (92-112 left, 113-133 right) absent: SMPL-24 has neither; written as DWPose "
               "marks an undetected point (x = y = -1, score 0)")


def foot_points_3d(motion: Motion) -> np.ndarray:
    """(T, 6, 3) DWPose's foot points (left big toe, small toe, heel, right big toe, small
    toe, heel), Y-up metres, from each ankle and toe joint (FOOT_NOTE)."""
    world = rig_world_matrices(motion.local_quat_wxyz)
    out = []
    for side, outward_x in (("left", 1.0), ("right", -1.0)):
        ankle, toe = motion.joints[:, J[f"{side}_ankle"]], motion.joints[:, J[f"{side}_foot"]]
        along = toe - ankle
        outward = world[:, J[f"{side}_foot"]] @ np.array([outward_x, 0.0, 0.0])
        flat = along * np.array([1.0, 0.0, 1.0])
        heel = ankle - 0.35 * flat
        heel = heel + np.array([0.0, 1.0, 0.0]) * (0.8 * (toe[:, 1:2] - ankle[:, 1:2]))
        out += [toe + 0.3 * along - 0.02 * outward, toe + 0.2 * along + 0.03 * outward, heel]
    return np.stack(out, axis=1)


def _project(points: np.ndarray, cameras: list[PinholeCamera]) -> np.ndarray:
    projected = [c.project(p) for c, p in zip(cameras, points)]
    px, visible = np.stack([p for p, _ in projected]), np.stack([v for _, v in projected])
    out = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)
    out[~visible] = 0.0
    return out


def body_and_feet(motion: Motion, cameras: list[PinholeCamera]) -> tuple[np.ndarray, np.ndarray]:
    """(T, 18, 3) OpenPose-18 and (T, 6, 3) DWPose foot keypoints: pixels and confidence (0:
    absent, x = y = 0)."""
    return keypoints_2d(motion, cameras, "coco18"), _project(foot_points_3d(motion), cameras)


def with_foot_means(body: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """(..., 20, 3) UniAnimate's body with foot points: OpenPose-18, then each foot's mean of
    its big and small toe (absent unless both are there)."""
    means = []
    for a, b in ((0, 1), (3, 4)):
        both = np.minimum(feet[..., a, 2], feet[..., b, 2]) > 0
        m = 0.5 * (feet[..., a, :] + feet[..., b, :])
        m[..., 2] = both
        m[~both] = 0.0
        means.append(m)
    return np.concatenate([body, np.stack(means, axis=-2)], axis=-2)


def dwpose_frame(body: np.ndarray, feet: np.ndarray, width: int, height: int) -> dict:
    """One frame as DWPose's detector returns it (its candidate over the canvas size, 134
    points, -1 where not detected, and their scores)."""
    candidate = -np.ones((DWPOSE_POINTS, 2))
    score = np.zeros(DWPOSE_POINTS)
    for start, points in ((0, body), (18, feet)):
        seen = points[:, 2] > 0
        idx = np.flatnonzero(seen) + start
        candidate[idx] = points[seen, :2] / [width, height]
        score[idx] = 1.0
    return {"candidate": [[round(float(x), 6), round(float(y), 6)] for x, y in candidate],
            "score": [float(s) for s in score]}


# ---- the reference pose -----------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ReferencePose:
    """The reference image's person as OpenPose / DWPose keypoints: (20, 3) pixels and
    confidence in UniAnimate's body-with-feet order (feet absent when the file has none),
    on a width x height canvas."""

    points: np.ndarray
    width: int
    height: int
    source: str

    @classmethod
    def from_json(cls, path: str) -> ReferencePose:
        """From an OpenPose JSON (people[0].pose_keypoints_2d: 18 points, COCO-18 / ControlNet;
        20, UniAnimate's body with feet; or 25, BODY_25) with canvas_width / canvas_height
        (or width / height)."""
        if os.path.splitext(path)[1].lower() in (".png", ".jpg", ".jpeg", ".webp", ".bmp"):
            raise PoseGuideError(f"{path}: --guide-reference takes the reference's pose, not the image: run DWPose "
                                 "on the image (controlnet_aux's DWposeDetector, sd-webui-controlnet's JSON) and "
                                 "give that OpenPose JSON; the image itself goes to --guide-reference-image")
        try:
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
            flat = np.asarray(data["people"][0]["pose_keypoints_2d"], np.float64)
            width = int(data.get("canvas_width", data.get("width")))
            height = int(data.get("canvas_height", data.get("height")))
        except (OSError, ValueError, KeyError, IndexError, TypeError) as e:
            raise PoseGuideError(f"{path}: not an OpenPose keypoint file with a person and a canvas size "
                                 f"({type(e).__name__}: {e})") from None
        if flat.size not in (54, 60, 75) or not np.all(np.isfinite(flat)):
            raise PoseGuideError(f"{path}: pose_keypoints_2d holds {flat.size} numbers; want 54 (COCO-18), "
                                 "60 (UniAnimate's 18 + 2 feet) or 75 (BODY_25)")
        if not (1 <= width <= MAX_GUIDE_SIDE and 1 <= height <= MAX_GUIDE_SIDE):
            raise PoseGuideError(f"{path}: canvas {width}x{height}; want sides of 1 to {MAX_GUIDE_SIDE} pixels")
        p = flat.reshape(-1, 3)
        p[p[:, 2] <= 0] = 0.0
        if len(p) == 25:  # BODY_25 -> COCO-18 (+ feet: the toes' means)
            from .openpose import LAYOUTS

            names = LAYOUTS["body25"]
            body = p[[names.index(n) for n in LAYOUTS["coco18"]]]
            feet = p[[names.index(n) for n in ("left_big_toe", "left_small_toe", "left_heel", "right_big_toe",
                                               "right_small_toe", "right_heel")]]
            p = with_foot_means(body, feet)
        elif len(p) == 18:
            p = np.concatenate([p, np.zeros((2, 3))])
        if (p[:, 2] > 0).sum() < 2:
            raise PoseGuideError(f"{path}: fewer than two keypoints with confidence > 0")
        return cls(p, width, height, os.path.abspath(path))

    def on_canvas(self, width: int, height: int) -> ReferencePose:
        """The pose on another canvas: scaled to cover it, centred, the overhang cropped (as
        MimicMotion's preprocessing resizes and centre-crops the reference image)."""
        s = max(width / self.width, height / self.height)
        shift = np.array([0.5 * (width - s * self.width), 0.5 * (height - s * self.height)])
        p = self.points.copy()
        seen = p[:, 2] > 0
        p[seen, :2] = s * p[seen, :2] + shift
        return ReferencePose(p, width, height, self.source)

    def box(self) -> Reference:
        seen = self.points[self.points[:, 2] > 0, :2]
        return Reference(self.width, self.height, (*seen.min(0), *seen.max(0)), "coco18")


def _length(p: np.ndarray, a: int, b: int) -> float:
    return float(np.hypot(*(p[b, :2] - p[a, :2])))


def align_limbs(points: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, dict]:
    """UniAnimate's alignment (run_align_pose.py), on (T, 20, 3) body-with-feet keypoints: the
    whole sequence scaled in x by the shoulders' width and in y by the torso's height of the
    reference over the first frame's; then each limb of LIMB_TREE, from the neck out, scaled
    by the reference's length over the first frame's, carrying the limbs beyond it; then
    shifted so the first frame's neck lands on the reference's. The first frame's limbs then
    have the reference's lengths; later frames keep their own changes of length. A limb
    absent from the reference or the first frame keeps its length (listed in the report)."""
    out = np.array(points, np.float64)
    ref = np.asarray(reference, np.float64)
    seen = out[..., 2] > 0
    first = out[0]
    need = [1, 2, 5, 8, 11]
    if not (np.all(first[need, 2] > 0) and np.all(ref[need, 2] > 0)):
        raise PoseGuideError("limb alignment needs the neck, both shoulders and both hips in the reference pose and "
                             "in the motion's first frame; use --guide-align box")
    span = lambda p: (p[5, 0] - p[2, 0], 0.5 * (p[8, 1] + p[11, 1]) - 0.5 * (p[2, 1] + p[5, 1]))  # noqa: E731
    (rw, rh), (fw, fh) = span(ref), span(first)
    if abs(fw) < 1e-6 or abs(fh) < 1e-6:
        raise PoseGuideError("the first frame's shoulders or torso have no width or height on screen; "
                             "use --guide-align box")
    scale = np.array([rw / fw, rh / fh])
    out[..., :2] *= scale
    ratios, kept = {}, []
    first = out[0].copy()
    for a, b in LIMB_TREE:
        here, there = _length(first, a, b), _length(ref, a, b)
        ok = first[a, 2] > 0 and first[b, 2] > 0 and ref[a, 2] > 0 and ref[b, 2] > 0 and here > 1e-6
        ratios[f"{a}-{b}"] = round(there / here, 6) if ok else None
        if not ok:
            kept.append(f"{a}-{b}")
    for a, b in LIMB_TREE:
        r = ratios[f"{a}-{b}"]
        if r is None:
            continue
        moved = (out[:, b, :2] - out[:, a, :2]) * (r - 1.0)  # (T, 2)
        below = _subtree(b)
        out[:, below, :2] += moved[:, None, :]
    out[..., :2] += ref[1, :2] - out[0, 1, :2]
    out[~seen] = 0.0
    return out, {"method": "limbs", "xy_scale": [float(v) for v in scale], "limb_ratios": ratios,
                 "limbs_kept": kept}


def _subtree(joint: int) -> list[int]:
    out, stack = [], [joint]
    while stack:
        j = stack.pop()
        out.append(j)
        stack += [b for a, b in LIMB_TREE if a == j]
    return out


def limb_lengths(points: np.ndarray) -> dict[str, float]:
    """{"a-b": pixels} of the limbs of LIMB_TREE present in (20, 3) keypoints."""
    return {f"{a}-{b}": _length(points, a, b) for a, b in LIMB_TREE if points[a, 2] > 0 and points[b, 2] > 0}


# ---- clips ------------------------------------------------------------------------------------

def clips(frames: int, clip: int, overlap: int, pad: bool = False) -> list[list[int]]:
    """[first, last + 1) of each clip the model generates: windows of `clip` frames, each
    sharing `overlap` with the one before; the last one ends at the last frame (MimicMotion,
    StableAnimator) or, `pad`, runs past it into frames the model pads (Wan2.2-Animate)."""
    if clip <= 0 or frames <= clip:
        return [[0, frames if not pad or clip <= 0 else clip]]
    step = clip - overlap
    starts = list(range(0, frames - clip + 1, step))
    if starts[-1] + clip < frames:
        starts.append(starts[-1] + step if pad else frames - clip)
    return [[s, s + clip] for s in starts]


# ---- drawing ------------------------------------------------------------------------------------

def resize_linear(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint8 -> (height, width, 3) by bilinear interpolation at pixel centres, no
    antialiasing (OpenCV's INTER_LINEAR, which MimicMotion's and StableAnimator's draw_pose use)."""
    h, w = image.shape[:2]

    def axis(n_out, n_in):
        x = np.clip((np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5, 0, n_in - 1)
        i0 = np.floor(x).astype(int)
        i1 = np.minimum(i0 + 1, n_in - 1)
        return i0, i1, x - i0

    y0, y1, fy = axis(height, h)
    x0, x1, fx = axis(width, w)
    fx3 = fx[None, :, None]

    def rows(r):  # the needed pixels only, before going to floats
        picked = image[r]
        return picked[:, x0].astype(np.float32) * (1 - fx3) + picked[:, x1].astype(np.float32) * fx3

    out = rows(y0) * (1 - fy)[:, None, None] + rows(y1) * fy[:, None, None]
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def draw(p: Preset, points: np.ndarray, width: int, height: int) -> np.ndarray:
    """One frame's skeleton as the preset's model reads it: (20, 3) body-with-feet keypoints."""
    from .pose_drawing import draw_dwpose_body

    feet = p.name == "unianimate"
    kp = points if feet else points[:18]
    if p.hires:
        short = min(width, height)
        s = 2160 / short if short != 2160 else 1.0
        big = kp.copy()
        big[:, :2] *= s
        image = resize_linear(draw_dwpose_body(big, int(width * s), int(height * s)), width, height)
    else:
        image = draw_dwpose_body(kp, width, height, feet=feet)
    return image[..., ::-1].copy() if p.bgr else image


# ---- writing ------------------------------------------------------------------------------------

def wan_canvas(width: int, height: int, area: int = 1280 * 720, divisor: int = 16) -> tuple[int, int]:
    """A reference image's size fitted to Wan2.2-Animate's resolution area: its aspect, sides
    divisible by `divisor`, at most `area` pixels."""
    h = math.sqrt(area * height / width)
    w = area / h
    return int(w // divisor) * divisor, int(h // divisor) * divisor


def _pil():
    try:
        from PIL import Image
    except ImportError:
        raise PoseGuideError("--guide-reference-image needs Pillow (pip install pillow), which this Python lacks "
                             "(Blender's); leave the image out and put it beside the guides yourself") from None
    return Image


@dataclasses.dataclass(frozen=True)
class PresetOptions(GuideOptions):
    """GuideOptions for a model's layout: preset (PRESETS; its canvas and frame rate replace
    width, height and fps), align (ALIGNMENTS; None: the preset's), reference_pose (the
    reference image's OpenPose JSON), reference_image (copied where the model reads it)."""

    preset: str = ""
    align: str | None = None
    reference_pose: str | None = None
    reference_image: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_options(self)

    def write_layout(self, motion: Motion, folder: str, cameras: list[PinholeCamera] | None) -> str | None:
        if cameras is not None:
            raise PoseGuideError("guide presets fit their own camera to the model's canvas; "
                                 "leave the scene camera out or the preset off")
        return write_preset_guides(motion, folder, self)


def check_options(options: PresetOptions) -> Preset:
    """The preset of options, after the checks that need no file read: one error naming the
    problem and the choices."""
    p = preset(options.preset or "")
    align = options.align or p.align
    if align not in ALIGNMENTS:
        raise PoseGuideError(f"unknown guide alignment {align!r}; valid: {', '.join(ALIGNMENTS)}")
    if align == "limbs" and not options.reference_pose:
        raise PoseGuideError(f"--guide-align limbs (the {p.name} preset's) needs the reference's pose: "
                             "--guide-reference POSE.json; or use --guide-align box")
    if align == "limbs" and p.name == "champ":
        raise PoseGuideError("Champ's depth, normal and body-part maps are rendered in 3D and cannot follow a "
                             "per-limb alignment; use --guide-align box")
    if options.reference_image and not os.path.isfile(options.reference_image):
        raise PoseGuideError(f"--guide-reference-image: no such file: {options.reference_image}")
    return p


def preset_canvas(p: Preset, options: PresetOptions) -> tuple[int, int]:
    if p.name == "wan-animate" and options.reference_image:
        with _pil().open(options.reference_image) as im:
            return wan_canvas(*im.size)
    return p.width, p.height


def write_preset_guides(motion: Motion, folder: str, options: PresetOptions) -> str:
    """Write `folder` in the layout of options.preset (PRESETS), with posegen_guides.json (the
    preset, canvas, frame rate, clips, alignment and sources) and dwpose_keypoints.json (each
    frame as DWPose's detector gives it, its notes on the feet and the absent hands and face).
    Complete or not at all. Returns the folder."""
    p = check_options(options)
    align = options.align or p.align
    reference = ReferencePose.from_json(options.reference_pose) if options.reference_pose else None
    if p.name == "wan-animate":
        from .video import check_video_size

        try:
            import av  # noqa: F401
        except ImportError:
            from .video import VideoError

            raise VideoError("the wan-animate preset writes src_pose.mp4: pip install av") from None
    width, height = preset_canvas(p, options)
    if p.name == "wan-animate":
        check_video_size(width, height)
    fps = p.fps or options.fps
    if fps is not None:
        motion = motion.resampled(fps)
    cameras = camera_track(motion, width, height, options.fov_deg, options.camera, options.orbit_degrees)
    ref = reference.on_canvas(width, height) if reference is not None else None
    report: dict = {"method": align, "reference": ref.source if ref else None}
    if ref is not None and align == "box":
        cameras = align_to_reference(cameras, motion, ref.box())
    body, feet = body_and_feet(motion, cameras)
    points = with_foot_means(body, feet)
    if ref is not None and align == "limbs":
        aligned, info = align_limbs(points, ref.points)
        report.update(info)
        # the toes and heels move with their foot point (toes) or ankle (heel)
        for k, (foot, ankle) in enumerate(((18, 13), (19, 10))):
            for j in range(3):
                carrier = ankle if j == 2 else foot
                shift = aligned[:, carrier, :2] - points[:, carrier, :2]
                feet[:, 3 * k + j, :2] += shift
        points, body = aligned, aligned[:, :18].copy()
        outside = ~((points[..., 0] >= 0) & (points[..., 0] < width) & (points[..., 1] >= 0) & (points[..., 1] < height))
        points[outside] = 0.0
        body[outside[:, :18]] = 0.0
    if ref is not None:
        report["reference_limb_lengths"] = {k: round(v, 3) for k, v in limb_lengths(ref.points).items()}
        report["first_frame_limb_lengths"] = {k: round(v, 3) for k, v in limb_lengths(points[0]).items()}

    frames = motion.num_frames
    manifest = {
        "preset": p.name, "model": p.model, "canvas": [width, height], "fps": motion.fps, "frames": frames,
        "files": p.files, "clip_frames": p.clip, "clip_overlap": p.overlap,
        "clips": clips(frames + (1 if p.name == "mimicmotion" else 0), p.clip, p.overlap, pad=p.name == "wan-animate"),
        "colours": "BGR (as the model reads them)" if p.bgr else "RGB", "alignment": report,
        "sources": {"repositories": SOURCES, "facts": list(p.sources)}, "notes": p.notes,
        "absent": ABSENT_NOTE, "feet": FOOT_NOTE,
    }
    with atomic_folder(folder) as tmp:
        _write_layout(p, tmp, motion, cameras, points, body, feet, ref, options, width, height)
        with open(os.path.join(tmp, "dwpose_keypoints.json"), "w") as f:
            json.dump({"layout": "DWPose wholebody: candidate (134, 2) over the canvas size, -1 where absent; score",
                       "feet": FOOT_NOTE, "absent": ABSENT_NOTE, "canvas": [width, height],
                       "frames": [dwpose_frame(b, ft, width, height) for b, ft in zip(body, feet)]}, f)
        with open(os.path.join(tmp, "posegen_guides.json"), "w") as f:
            json.dump(manifest, f, indent=1)
    return folder


def _write_layout(p: Preset, tmp: str, motion: Motion, cameras, points, body, feet, ref, options: PresetOptions,
                  width: int, height: int) -> None:
    from .png import write_png

    def image_file(path: str, image: np.ndarray) -> None:
        if path.endswith(".jpg"):
            try:
                from PIL import Image

                Image.fromarray(image).save(path, quality=95)  # OpenCV's imwrite JPEG quality
                return
            except ImportError:  # Blender's Python: PNG data under the .jpg name, which Pillow (the loader's) reads
                pass
        write_png(path, image)

    def reference_image(name: str) -> None:
        if options.reference_image:
            with _pil().open(options.reference_image) as im:
                im.convert("RGB").save(os.path.join(tmp, name))

    ref_points = ref.points if ref is not None else points[0]  # no reference: the first frame's pose
    if p.name == "mimicmotion":
        os.mkdir(os.path.join(tmp, "poses"))
        for i, kp in enumerate([ref_points, *points]):
            image_file(os.path.join(tmp, "poses", f"{i:04d}.png"), draw(p, kp, width, height))
    elif p.name == "unianimate":
        for i, kp in enumerate(points):
            image_file(os.path.join(tmp, f"{i:04d}.jpg"), draw(p, kp, width, height))
        image_file(os.path.join(tmp, "pose.jpg"), draw(p, ref_points, width, height))
    elif p.name == "wan-animate":
        from .video import write_mp4

        write_mp4((draw(p, kp, width, height) for kp in points), os.path.join(tmp, "src_pose.mp4"), motion.fps)
        black = np.zeros((512, 512, 3), np.uint8)
        write_mp4((black for _ in points), os.path.join(tmp, "src_face.mp4"), motion.fps)
        reference_image("src_ref.png")
    elif p.name == "stableanimator":
        for sub in ("poses", "faces"):
            os.mkdir(os.path.join(tmp, sub))
        black = np.zeros((height, width, 3), np.uint8)
        for i, kp in enumerate(points):
            image_file(os.path.join(tmp, "poses", f"frame_{i}.png"), draw(p, kp, width, height))
            image_file(os.path.join(tmp, "faces", f"frame_{i}.png"), black)
        reference_image("reference.png")
    elif p.name == "champ":
        from .body_maps import iter_body_maps

        for sub in ("dwpose", "depth", "normal", "semantic_map", "mask"):
            os.mkdir(os.path.join(tmp, sub))
        for i, (kp, frame) in enumerate(zip(points, iter_body_maps(motion, cameras))):
            name = f"{i:04d}.png"
            image_file(os.path.join(tmp, "dwpose", name), draw(p, kp, width, height))
            for sub, image in (("depth", frame.depth_image), ("normal", frame.normal_image),
                               ("semantic_map", frame.part_image), ("mask", frame.mask_image)):
                image_file(os.path.join(tmp, sub, name), image())
        reference_image("reference.png")
    else:  # controlnet: COCO-18 OpenPose JSON (ControlNet's) and the DWPose drawing of it
        from .openpose import openpose_frame

        for sub in ("coco18", "dwpose"):
            os.mkdir(os.path.join(tmp, sub))
        for t, kp in enumerate(body):
            with open(os.path.join(tmp, "coco18", f"frame_{t:06d}_keypoints.json"), "w") as f:
                json.dump(openpose_frame(kp, cameras[t]), f)
            image_file(os.path.join(tmp, "dwpose", f"frame_{t:06d}.png"), draw(p, points[t], width, height))
