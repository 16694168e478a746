"""Pose guides for video models: the DWPose drawing against controlnet-aux's, cameras,
alignment to a reference person, the H.264 video read back by a decoder, and the body maps."""
import json
import os

import numpy as np
import pytest
from PIL import Image
from posegen.exporters.bvh import reader as bvh
from posegen.exporters.guides import openpose, pose_drawing
from posegen.exporters.guides.body_maps import iter_body_maps
from posegen.exporters.guides.png import png_bytes
from posegen.exporters.guides.video import VideoError

from posegen_core.motion import retarget
from posegen_core.sampler.generator import Generator
from tests.tools import controlnet_aux_dwpose


@pytest.fixture(scope="module")
def walk():
    return Generator.load().generate("walk", frames=60, seed=2)[0]


@pytest.fixture(scope="module")
def real_walk():
    from tests.conftest import require_shared

    path = os.path.join(require_shared("data", "bandai-namco", "sample"), "dataset-2_walk_normal_001.bvh")
    return retarget.to_smpl24(bvh.read(path))


def _reference_drawing(keypoints, width, height):
    """controlnet-aux's draw_bodypose on the same keypoints (its input: coordinates over the
    canvas size, and a subset row of keypoint indices, -1 for absent ones)."""
    util = controlnet_aux_dwpose.load()
    subset = np.where(keypoints[:, 2] > 0, np.arange(len(keypoints)), -1)[None].astype(float)
    return util.draw_bodypose(np.zeros((height, width, 3), np.uint8), keypoints[:, :2] / [width, height], subset)


@pytest.mark.parametrize("size", [(512, 768), (333, 257)])
def test_dwpose_drawing_matches_controlnet_aux(walk, real_walk, size):
    """Pixel for pixel, on generated and real motion seen by fixed and orbiting cameras."""
    width, height = size
    diffs = []
    for motion, mode in ((walk, "fixed"), (real_walk, "orbit")):
        cameras = openpose.camera_track(motion, width, height, fov_deg=30.0, mode=mode)
        for kp in openpose.keypoints_2d(motion, cameras, "coco18")[::3]:
            ours = pose_drawing.draw_dwpose_body(kp, width, height)
            theirs = _reference_drawing(kp, width, height)
            diffs.append(int(np.any(ours != theirs, axis=-1).sum()))
    assert len(diffs) > 100 and max(diffs) == 0, diffs


def test_dwpose_drawing_clips_at_the_canvas_edge_as_opencv_does():
    kp = np.zeros((18, 3))
    kp[[1, 2, 3], :] = [[-30.0, 50.0, 1], [60.0, 50.0, 1], [60.0, 130.0, 1]]  # neck off the canvas's left edge
    ours = pose_drawing.draw_dwpose_body(kp, 100, 120)
    theirs = _reference_drawing(kp, 100, 120)
    assert np.any(ours[:, 0] > 0) and np.any(ours != theirs, axis=-1).sum() == 0


def test_confidence_weighted_colours_as_mimicmotion():
    kp = np.zeros((18, 3))
    kp[1] = [50.0, 20.0, 0.5]
    kp[2] = [50.0, 80.0, 1.0]
    full = pose_drawing.draw_dwpose_body(kp, 100, 100)
    weighted = pose_drawing.draw_dwpose_body(kp, 100, 100, confidence_weighted=True)
    limb = tuple(int(int(c * 0.5) * 0.6) for c in pose_drawing.DWPOSE_COLOURS[0])  # limb 0 joins keypoints 1 and 2
    assert tuple(weighted[50, 50]) == limb and tuple(full[50, 50]) == tuple(int(c * 0.6) for c in pose_drawing.DWPOSE_COLOURS[0])
    assert tuple(weighted[20, 50]) == tuple(int(c * 0.5) for c in pose_drawing.DWPOSE_COLOURS[1])


def test_png_writer_round_trips_through_pillow(tmp_path):
    rng = np.random.default_rng(0)
    for image in (rng.integers(0, 256, (37, 53, 3), dtype=np.uint8), rng.integers(0, 256, (20, 9), dtype=np.uint8)):
        path = tmp_path / "x.png"
        path.write_bytes(png_bytes(image))
        assert np.array_equal(np.asarray(Image.open(path)), image)


def _box(points):
    return np.concatenate([points.min(0), points.max(0)])


def test_follow_and_orbit_cameras(real_walk):
    """follow keeps the walker's pelvis still on screen while it crosses the room; orbit
    views it from behind half-way round (its left shoulder then on the image's left)."""
    fixed = openpose.keypoints_2d(real_walk, openpose.camera_track(real_walk, mode="fixed"), "body25")
    follow = openpose.keypoints_2d(real_walk, openpose.camera_track(real_walk, mode="follow"), "body25")
    names = openpose.LAYOUTS["body25"]
    mid, left, right = names.index("mid_hip"), names.index("left_shoulder"), names.index("right_shoulder")
    assert np.ptp(fixed[:, mid, 0]) > 3 * np.ptp(follow[:, mid, 0])
    orbit_cams = openpose.camera_track(real_walk, mode="orbit", orbit_degrees=180.0)
    orbit = openpose.keypoints_2d(real_walk, orbit_cams, "body25")
    root = real_walk.root_translation
    facing_start = np.sign(np.subtract(orbit_cams[0].position, orbit_cams[0].target)[2])
    facing_end = np.sign(np.subtract(orbit_cams[-1].position, orbit_cams[-1].target)[2])
    assert facing_start == -facing_end
    assert np.linalg.norm(np.subtract(orbit_cams[-1].target, orbit_cams[0].target)[[0, 2]]) == pytest.approx(
        np.linalg.norm((root[-1] - root[0])[[0, 2]]), abs=1e-6)
    assert (orbit[0, right, 0] < orbit[0, left, 0]) != (orbit[-1, right, 0] < orbit[-1, left, 0])


def test_alignment_to_a_person_box(walk, tmp_path):
    """The first frame's person (head top to soles) fills the reference box's height, feet
    on its bottom centre; later frames keep the same scale."""
    reference = openpose.Reference(576, 1024, (200.0, 150.0, 420.0, 900.0))
    cameras = openpose.guide_cameras(walk, openpose.GuideOptions(video=True, reference=reference))
    assert (cameras[0].width, cameras[0].height) == (576, 1024)
    px, _ = cameras[0].project(openpose._silhouette_points(walk)[0])
    x0, y0, x1, y1 = _box(px)
    assert y0 == pytest.approx(150.0) and y1 == pytest.approx(900.0) and 0.5 * (x0 + x1) == pytest.approx(310.0)
    assert len({c.focal for c in cameras}) == 1
    folder = openpose.write_pose_guides(walk, str(tmp_path / "g"), openpose.GuideOptions(reference=reference))
    frame = json.load(open(os.path.join(folder, "coco18", "frame_000000_keypoints.json")))
    assert (frame["canvas_width"], frame["canvas_height"]) == (576, 1024)
    assert Image.open(os.path.join(folder, "dwpose", "frame_000000.png")).size == (576, 1024)


def test_alignment_to_a_reference_pose_json(walk, real_walk, tmp_path):
    """A reference image's OpenPose JSON (here: a real clip's first frame seen by another
    camera, written in OpenPose's own layout without a canvas size): the generated first
    frame's keypoint box lands on the reference keypoints' box height and feet."""
    camera = openpose.fit_camera(real_walk, 720, 1280, fov_deg=25.0)
    kp = openpose.keypoints_2d(real_walk, camera, "body25")[0]
    path = tmp_path / "reference_keypoints.json"
    path.write_text(json.dumps({"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": kp.reshape(-1).tolist()}]}))
    reference = openpose.Reference.from_openpose_json(str(path), 720, 1280)
    assert reference.kind == "body25"
    cameras = openpose.guide_cameras(walk, openpose.GuideOptions(reference=reference))
    ours = openpose.keypoints_2d(walk, cameras[0], "body25")[0]
    assert _box(ours[:, :2])[[1, 3]] == pytest.approx(_box(kp[:, :2])[[1, 3]])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"people": [{"pose_keypoints_2d": [1, 2, 3]}]}))
    with pytest.raises(openpose.PoseGuideError, match="want 54 .COCO-18. or 75"):
        openpose.Reference.from_openpose_json(str(bad), 10, 10)
    with pytest.raises(openpose.PoseGuideError, match="not an OpenPose keypoint file"):
        openpose.Reference.from_openpose_json(str(tmp_path / "missing.json"), 10, 10)


def test_guide_video_decodes_to_the_frames(walk, tmp_path):
    """PyAV (FFmpeg's decoder) reads back every frame of dwpose.mp4 at the guide's size and
    fps; each decoded frame is its PNG within H.264's loss (mean 3 levels, measured below)."""
    import av

    options = openpose.GuideOptions(320, 480, video=True, fps=30.0)
    folder = openpose.write_pose_guides(walk, str(tmp_path / "g"), options)
    frames = sorted(os.listdir(os.path.join(folder, "dwpose")))
    with av.open(os.path.join(folder, "dwpose.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264" and float(stream.average_rate) == pytest.approx(30.0)
        decoded = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    assert len(decoded) == len(frames) == walk.resampled(30.0).num_frames
    for i in (0, len(frames) // 2, len(frames) - 1):
        png = np.asarray(Image.open(os.path.join(folder, "dwpose", frames[i])).convert("RGB")).astype(int)
        assert decoded[i].shape == png.shape
        assert np.abs(decoded[i].astype(int) - png).mean() < 3.0


def test_body_maps_agree_with_the_skeleton(walk):
    """Depth, normals and parts from ray casting the capsules: the body covers the joints it
    is built on, the pelvis pixel's depth is the pelvis's depth less about the capsule
    radius, normals are unit and face the camera, and a knee's pixel belongs to the leg."""
    cameras = openpose.camera_track(walk, 256, 384)
    for t, maps in enumerate(iter_body_maps(walk, cameras)):
        if t % 20:
            continue
        cam = cameras[t]
        px, seen = cam.project(walk.joints[t])
        cols, rows = px[seen].astype(int).T
        assert maps.mask[rows, cols].mean() > 0.95
        hit = maps.mask
        v, u = np.nonzero(hit)
        cx, cy = cam.principal_point
        towards_eye = -np.stack([(u + 0.5 - cx) / cam.focal, -(v + 0.5 - cy) / cam.focal, -np.ones(len(u))], -1)
        assert np.allclose(np.linalg.norm(maps.normal[hit], axis=-1), 1.0)
        assert (np.sum(maps.normal[hit] * towards_eye, axis=-1) > -1e-9).all()  # every visible surface faces the eye
        x, y = px[0].astype(int)
        pelvis_depth = ((walk.joints[t, 0] - np.asarray(cam.position)) @ cam.world_to_camera()[2])
        assert pelvis_depth - 0.2 < maps.depth[y, x] < pelvis_depth
        knee = openpose.J["left_knee"]
        x, y = px[knee].astype(int)
        assert maps.part[y, x] in (openpose.J["left_hip"], knee)
        assert maps.depth_image()[~hit].max() == 0 and maps.depth_image()[hit].min() >= 55


def test_guide_options_refuse_what_cannot_be_written(walk):
    with pytest.raises(VideoError, match="even image sides, got 511x768"):
        openpose.GuideOptions(511, 768, video=True)
    with pytest.raises(openpose.PoseGuideError, match="valid: depth, normal, semantic_map, mask"):
        openpose.GuideOptions(maps=("depth", "albedo"))
    with pytest.raises(openpose.PoseGuideError, match="valid: fixed, follow, orbit"):
        openpose.GuideOptions(camera="dolly")
    with pytest.raises(openpose.PoseGuideError, match="x1 > x0"):
        openpose.Reference(100, 100, (50.0, 10.0, 40.0, 90.0))


def test_cli_writes_champs_folders_and_the_video(tmp_path):
    from posegen.cli import main

    out = tmp_path / "out"
    assert main(["generate", "--action", "wave-right-hand", "--frames", "20", "--format", "openpose", "--out", str(out),
                 "--guide-size", "256x384", "--guide-video", "--guide-maps", "all", "--guide-camera", "orbit",
                 "--guide-box", "60,40,200,360", "--no-preview"]) == 0
    folder = out / "wave-right-hand_000_openpose"
    for name in ("dwpose", "depth", "normal", "semantic_map", "mask"):
        files = sorted(os.listdir(folder / name))
        assert len(files) == 20 and Image.open(folder / name / files[0]).size == (256, 384), name
    manifest = json.load(open(out / "wave-right-hand.manifest.json"))["files"]
    assert "wave-right-hand_000_openpose/dwpose.mp4" in manifest
    camera = json.load(open(folder / "camera.json"))
    assert camera["mode"] == "orbit" and len(camera["cameras"]) == 20 and camera["reference"]["box"] == [60, 40, 200, 360]
    assert main(["generate", "--action", "walk", "--format", "openpose", "--out", str(tmp_path / "x"),
                 "--guide-box", "1,2,3"]) == 2


def test_cli_guides_of_a_motion_file_from_another_tool(tmp_path, capsys):
    """`posegen guides`: three-vrm's VRM animation as DWPose guides, the person's right wrist
    (DWPose keypoint 4) swinging down and back up as the file's right arm does; bad flags and
    missing files write nothing."""
    from posegen.cli import main

    vrma = os.path.join(os.path.dirname(__file__), "data", "wild", "threevrm_test.vrma")
    out = tmp_path / "out"
    assert main(["guides", vrma, "--out", str(out), "--guide-size", "384x512", "--guide-camera", "follow"]) == 0
    folder = out / "threevrm_test_000_openpose"
    assert len(os.listdir(folder / "dwpose")) == len(os.listdir(folder / "coco18")) == 91
    assert "threevrm_test_000_openpose/coco18/frame_000000_keypoints.json" in json.load(open(out / "threevrm_test.manifest.json"))["files"]

    def right_wrist_and_shoulder_y(frame: int) -> tuple[float, float]:
        person = json.load(open(folder / "coco18" / f"frame_{frame:06d}_keypoints.json"))["people"][0]["pose_keypoints_2d"]
        return person[4 * 3 + 1], person[2 * 3 + 1]

    wrist, shoulder = right_wrist_and_shoulder_y(0)
    assert abs(wrist - shoulder) < 2  # arms out (image y grows downwards)
    wrist, shoulder = right_wrist_and_shoulder_y(15)
    assert wrist - shoulder > 100  # the right hand down at 0.5 s
    wrist, shoulder = right_wrist_and_shoulder_y(45)
    assert abs(wrist - shoulder) < 2
    assert main(["guides", vrma, "--out", str(tmp_path / "bad"), "--guide-size", "12"]) == 2
    assert main(["guides", str(tmp_path / "missing.bvh"), "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
    assert "--guide-size must look like" in capsys.readouterr().err
