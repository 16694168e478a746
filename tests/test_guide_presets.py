"""Guide presets (exporters/guides/presets.py) against what each model's own code reads.

The models' repositories are not installable packages (their scripts import torch, diffusers
and model weights at the top), so their loaders are not run here; each test names the file
and commit whose facts it checks (guide_presets.SOURCES) and checks our files the way that
loader reads them. controlnet-aux (installed) and OpenCV (the drawing the models use) are run.
"""
import json
import os

import cv2
import numpy as np
import pytest
from PIL import Image
from posegen.exporters.bvh import reader as bvh
from posegen.exporters.guides import openpose
from posegen.exporters.guides import presets as gp
from posegen.exporters.guides.openpose import PoseGuideError

from posegen_core.motion import retarget
from posegen_core.sampler.generator import Generator
from tests.test_blender_addon import built as _built  # noqa: F401  (the add-on zip fixture)
from tests.tools import controlnet_aux_dwpose

FRAMES = 12  # at the generator's 20 fps


@pytest.fixture(scope="module")
def walk():
    return Generator.load().generate("walk", frames=FRAMES, seed=3)[0]


@pytest.fixture(scope="module")
def real_walk():
    from tests.conftest import require_shared

    path = os.path.join(require_shared("data", "bandai-namco", "sample"), "dataset-2_walk_normal_001.bvh")
    return retarget.to_smpl24(bvh.read(path))


def _reference(tmp_path, motion, frame=5, width=600, height=900, feet=True, stretch=(14.0, 25.0)):
    """A reference pose of other proportions: a frame of `motion` on its own canvas, arms and
    shins drawn longer (UniAnimate's 20-point body with feet, or COCO-18)."""
    cameras = openpose.camera_track(motion, width, height, 30.0)
    body, feet_pts = gp.body_and_feet(motion, cameras)
    points = gp.with_foot_means(body, feet_pts)[frame]
    points[[3, 4], :2] += stretch  # right elbow and wrist
    points[[10, 19], :2] += (0.0, stretch[1])  # right ankle and foot
    points = points if feet else points[:18]
    path = tmp_path / "reference_pose.json"
    path.write_text(json.dumps({"canvas_width": width, "canvas_height": height,
                                "people": [{"pose_keypoints_2d": points.reshape(-1).tolist()}]}))
    return str(path)


def _write(tmp_path, motion, name, **kw):
    return openpose.write_pose_guides(motion, str(tmp_path / name), gp.PresetOptions(preset=name, **kw))


def _manifest(folder):
    return json.load(open(os.path.join(folder, "posegen_guides.json")))


def _frames_at(fps):
    return int(np.floor((FRAMES - 1) / 20 * fps + 1e-9)) + 1  # Motion.resampled keeps the duration


def test_mimicmotion_layout(tmp_path, walk):
    """Tencent/MimicMotion@62f91e1: configs/test.yaml (resolution 576, num_frames 72,
    frames_overlap 6, fps 15), constants.py (ASPECT_RATIO 9/16: 1024 high), inference.py
    preprocess (the reference image's pose, then the driving poses), pipeline_mimicmotion.py
    (tiles: frame 0 + tile_size - 1 frames, step tile_size - tile_overlap)."""
    folder = _write(tmp_path, walk, "mimicmotion")
    n = _frames_at(15)
    files = sorted(os.listdir(os.path.join(folder, "poses")))
    assert files == [f"{i:04d}.png" for i in range(n + 1)]
    assert {Image.open(os.path.join(folder, "poses", f)).size for f in files} == {(576, 1024)}
    m = _manifest(folder)
    assert m["fps"] == 15 and m["frames"] == n and m["clip_frames"] == 72 and m["clip_overlap"] == 6
    assert gp.clips(200, 72, 6) == [[0, 72], [66, 138], [128, 200]]  # the pipeline's tiles, last one ending at the end


def test_mimicmotion_drawing_is_dwposes_at_2160_resized_in_bgr(walk):
    """Tencent/MimicMotion@62f91e1 mimicmotion/dwpose/util.py draw_pose: drawn on a canvas
    whose shorter side is ref_w=2160, cv2.resize to the size, then cv2.cvtColor BGR2RGB (the
    listed colours reach the model with red and blue swapped)."""
    p = gp.PRESETS["mimicmotion"]
    cameras = openpose.camera_track(walk, 576, 1024, 40.0)
    util = controlnet_aux_dwpose.load()
    for kp in openpose.keypoints_2d(walk, cameras, "coco18")[::4]:
        points = np.concatenate([kp, np.zeros((2, 3))])
        ours = gp.draw(p, points, 576, 1024)
        s = 2160 / 576
        big = util.draw_bodypose(np.zeros((int(1024 * s), 2160, 3), np.uint8), kp[:, :2] / [576, 1024],
                                 np.where(kp[:, 2] > 0, np.arange(18), -1)[None].astype(float))
        theirs = cv2.cvtColor(cv2.resize(big, (576, 1024)), cv2.COLOR_BGR2RGB)
        assert np.abs(ours.astype(int) - theirs).max() <= 1  # OpenCV's fixed-point bilinear rounds


def test_unianimate_layout_and_limb_alignment(tmp_path, walk):
    """ali-vilab/UniAnimate-DiT@884ac92: run_align_pose.py writes str(i).zfill(4) + '.jpg'
    and pose.jpg at W=512, H=768 (cv2.imwrite); inference_unianimate_wan_480p.py reads
    sorted(os.listdir(dir)) without pose.jpg, max_frames 81, saves at fps=15. Each limb of the
    first frame then has the reference pose's length (within 2%)."""
    folder = _write(tmp_path, walk, "unianimate", reference_pose=_reference(tmp_path, walk))
    n = _frames_at(15)
    listing = sorted(os.listdir(folder))
    read = [f for f in listing if f.endswith(".jpg") and f != "pose.jpg"]
    assert read == [f"{i:04d}.jpg" for i in range(n)] and "pose.jpg" in listing
    assert {Image.open(os.path.join(folder, f)).size for f in read + ["pose.jpg"]} == {(512, 768)}
    m = _manifest(folder)
    assert m["clip_frames"] == 81 and m["alignment"]["method"] == "limbs"
    ref, first = m["alignment"]["reference_limb_lengths"], m["alignment"]["first_frame_limb_lengths"]
    assert len(ref) == len(gp.LIMB_TREE) == 19 and set(first) == set(ref)
    assert max(abs(first[k] / ref[k] - 1) for k in ref) < 0.02


@pytest.mark.parametrize("feet", [True, False])
def test_limb_alignment_on_real_motion(tmp_path, real_walk, feet):
    """Every limb of the first frame within 2% of the reference's, the foot limbs too when
    the reference has feet (a COCO-18 reference leaves them as they are, and says so)."""
    ref = gp.ReferencePose.from_json(_reference(tmp_path, real_walk, frame=30, feet=feet)).on_canvas(512, 768)
    cameras = openpose.camera_track(real_walk, 512, 768, 40.0)
    points = gp.with_foot_means(*gp.body_and_feet(real_walk, cameras))
    aligned, info = gp.align_limbs(points, ref.points)
    want, got = gp.limb_lengths(ref.points), gp.limb_lengths(aligned[0])
    assert len(want) == (19 if feet else 17) and set(want) <= set(got)
    assert max(abs(got[k] / want[k] - 1) for k in want) < 0.02
    assert info["limbs_kept"] == ([] if feet else ["13-18", "10-19"])
    before = gp.limb_lengths(points[0])
    assert max(abs(before[k] / want[k] - 1) for k in want) > 0.05  # the reference's proportions differ
    assert np.allclose(aligned[0, 1, :2], ref.points[1, :2])  # the neck on the reference's


def test_unianimate_feet_drawing_as_opencv_draws_its_rule():
    """ali-vilab/UniAnimate-DiT@884ac92 dwpose/util.py draw_body_and_foot: 19 limbs (the 17
    of OpenPose-18, then ankle to foot, left and right) as cv2.ellipse2Poly/fillConvexPoly
    sticks of half-width 4, the canvas times 0.6, then 20 discs of radius 4; 20 colours."""
    rng = np.random.default_rng(1)
    from posegen.exporters.guides.pose_drawing import FEET_COLOURS, FEET_LIMBS, draw_dwpose_body

    for _ in range(5):
        kp = np.concatenate([rng.uniform([20, 20], [300, 400], (20, 2)), (rng.random((20, 1)) > 0.1)], axis=1)
        ours = draw_dwpose_body(kp, 320, 420, feet=True)
        canvas = np.zeros((420, 320, 3), np.uint8)
        for i, (a, b) in enumerate(FEET_LIMBS):
            if kp[a, 2] > 0 and kp[b, 2] > 0:
                (xa, ya), (xb, yb) = kp[a, :2], kp[b, :2]
                length = ((xa - xb) ** 2 + (ya - yb) ** 2) ** 0.5
                angle = np.degrees(np.arctan2(ya - yb, xa - xb))
                poly = cv2.ellipse2Poly((int((xa + xb) / 2), int((ya + yb) / 2)), (int(length / 2), 4), int(angle), 0, 360, 1)
                cv2.fillConvexPoly(canvas, poly, FEET_COLOURS[i])
        canvas = (canvas * 0.6).astype(np.uint8)
        for k in range(20):
            if kp[k, 2] > 0:
                cv2.circle(canvas, (int(kp[k, 0]), int(kp[k, 1])), 4, FEET_COLOURS[k], thickness=-1)
        assert np.array_equal(ours, canvas)
    assert FEET_LIMBS[17:] == ((13, 18), (10, 19)) and FEET_COLOURS[18:] == ((170, 255, 255), (255, 255, 0))


def test_wan_animate_layout(tmp_path, walk):
    """Wan-Video/Wan2.2@42bf4cf: process_pipepline.py writes src_pose.mp4, src_face.mp4
    (512x512 face crops) and src_ref.png at fps 30 (preprocess_data.py), the canvas the
    reference image resized to the area 1280x720 with sides divisible by 16; animate.py reads
    them with decord, clip_len 77 (wan_animate_14B.py frame_num), refert_num 1, and pads to
    get_valid_len: 1 + k * 76 frames."""
    av = pytest.importorskip("av")
    image = tmp_path / "me.jpg"
    Image.new("RGB", (720, 1280), (90, 60, 30)).save(image)
    folder = _write(tmp_path, walk, "wan-animate", reference_image=str(image))
    n = _frames_at(30)
    assert sorted(os.listdir(folder)) == ["dwpose_keypoints.json", "posegen_guides.json", "src_face.mp4",
                                          "src_pose.mp4", "src_ref.png"]
    assert Image.open(os.path.join(folder, "src_ref.png")).size == (720, 1280)
    for name, size in (("src_pose.mp4", (720, 1280)), ("src_face.mp4", (512, 512))):
        with av.open(os.path.join(folder, name)) as c:
            frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
            assert (len(frames), frames[0].shape[1::-1]) == (n, size) and c.streams.video[0].average_rate == 30
    assert gp.wan_canvas(1280, 720) == (1280, 720) and gp.wan_canvas(720, 1280) == (720, 1280)
    m = _manifest(folder)
    assert m["clip_frames"] == 77 and m["clip_overlap"] == 1
    for real in (n, 77, 78, 200):
        last = gp.clips(real, 77, 1, pad=True)[-1][1]
        assert last >= real and (last - 1) % 76 == 0  # get_valid_len's target length


def test_stableanimator_layout(tmp_path, walk):
    """Francis-Rings/StableAnimator@020e7f2: README.md (poses/, faces/, reference.png;
    frame_i.png; ffmpeg -framerate 20), command_basic_infer.sh (576x1024, tile_size 16,
    frames_overlap 4), inference_basic.py load_images_from_folder (the .png files sorted by
    int(name.split('_')[1].split('.')[0]))."""
    image = tmp_path / "me.png"
    Image.new("RGB", (576, 1024), (10, 20, 30)).save(image)
    folder = _write(tmp_path, walk, "stableanimator", reference_image=str(image))
    n = _frames_at(20)
    for sub in ("poses", "faces"):
        names = [f for f in os.listdir(os.path.join(folder, sub)) if f.endswith(".png")]
        names.sort(key=lambda x: int(x.split("_")[1].split(".")[0]))
        assert names == [f"frame_{i}.png" for i in range(n)]
        assert {Image.open(os.path.join(folder, sub, f)).size for f in names} == {(576, 1024)}
    assert not np.asarray(Image.open(os.path.join(folder, "faces", "frame_0.png"))).any()  # no face: an empty mask
    assert os.path.isfile(os.path.join(folder, "reference.png"))
    m = _manifest(folder)
    assert (m["clip_frames"], m["clip_overlap"], m["colours"]) == (16, 4, "RGB")


def test_champ_layout(tmp_path, walk):
    """fudan-generative-vision/champ@02e5533: inference.yaml (512x512; guidance_types depth,
    normal, semantic_map, dwpose), inference.py combine_guidance_data (each type's folder
    sorted, equal lengths asserted), render_condition_maps.py (one name per frame in each)."""
    folder = _write(tmp_path, walk, "champ")
    listings = {sub: sorted(os.listdir(os.path.join(folder, sub))) for sub in ("depth", "normal", "semantic_map", "dwpose", "mask")}
    assert len({tuple(v) for v in listings.values()}) == 1 and len(listings["dwpose"]) == _frames_at(24)
    assert Image.open(os.path.join(folder, "normal", listings["normal"][0])).size == (512, 512)
    with pytest.raises(PoseGuideError, match="per-limb"):
        _write(tmp_path, walk, "champ", align="limbs", reference_pose=_reference(tmp_path, walk))


def test_controlnet_layout_read_by_controlnet_aux(tmp_path, walk):
    """ControlNet's OpenPose condition: COCO-18 JSON at 512x512, and the DWPose image that
    controlnet-aux's draw_bodypose makes of that JSON's keypoints, pixel for pixel."""
    folder = _write(tmp_path, walk, "controlnet", reference_pose=_reference(tmp_path, walk, feet=False))
    util = controlnet_aux_dwpose.load()
    names = sorted(os.listdir(os.path.join(folder, "coco18")))
    assert len(names) == FRAMES
    for t in (0, FRAMES - 1):
        data = json.load(open(os.path.join(folder, "coco18", names[t])))
        kp = np.asarray(data["people"][0]["pose_keypoints_2d"]).reshape(18, 3)
        assert (data["canvas_width"], data["canvas_height"]) == (512, 512)
        subset = np.where(kp[:, 2] > 0, np.arange(18), -1)[None].astype(float)
        theirs = util.draw_bodypose(np.zeros((512, 512, 3), np.uint8), kp[:, :2] / 512, subset)
        ours = np.asarray(Image.open(os.path.join(folder, "dwpose", f"frame_{t:06d}.png")))
        assert np.array_equal(ours, theirs)


def test_dwpose_json_marks_hands_and_face_absent_and_derives_the_feet(tmp_path, walk):
    folder = _write(tmp_path, walk, "controlnet")
    data = json.load(open(os.path.join(folder, "dwpose_keypoints.json")))
    assert "ankle and toe joints" in data["feet"] and "SMPL-24 has neither" in data["absent"]
    frame = data["frames"][0]
    cand, score = np.asarray(frame["candidate"]), np.asarray(frame["score"])
    assert cand.shape == (134, 2) and np.all(cand[24:] == -1) and np.all(score[24:] == 0)
    assert np.all(score[:24] == 1) and np.all((cand[:24] >= 0) & (cand[:24] <= 1))
    big_toe, heel, ankle = cand[18] * 512, cand[20] * 512, cand[13] * 512  # left foot, DWPose's order
    assert big_toe[1] > ankle[1] and heel[1] > ankle[1]  # below the ankle on screen


def test_bad_input_one_clear_error_and_nothing_written(tmp_path, walk):
    from posegen.cli import main

    with pytest.raises(PoseGuideError, match="valid: mimicmotion, unianimate"):
        gp.PresetOptions(preset="animatediff")
    with pytest.raises(PoseGuideError, match="needs the reference's pose"):
        _write(tmp_path, walk, "unianimate")
    image = tmp_path / "me.png"
    Image.new("RGB", (8, 8)).save(image)
    with pytest.raises(PoseGuideError, match="not the image"):
        _write(tmp_path, walk, "unianimate", reference_pose=str(image))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"canvas_width": 5, "canvas_height": 5, "people": [{"pose_keypoints_2d": [1, 2, 3]}]}))
    with pytest.raises(PoseGuideError, match="want 54"):
        _write(tmp_path, walk, "mimicmotion", reference_pose=str(bad))
    assert not (tmp_path / "unianimate").exists() and not (tmp_path / "mimicmotion").exists()
    assert main(["generate", "--frames", "8", "--format", "openpose", "--out", str(tmp_path / "x"),
                 "--guide-preset", "unianimate"]) == 2
    assert main(["generate", "--frames", "8", "--format", "openpose", "--out", str(tmp_path / "y"),
                 "--guide-align", "limbs"]) == 2
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())


def test_cli_preset_end_to_end(tmp_path, walk):
    from posegen.cli import main

    ref = _reference(tmp_path, walk)
    out = tmp_path / "out"
    assert main(["generate", "--frames", "10", "--format", "openpose", "--out", str(out), "--no-preview",
                 "--guide-preset", "unianimate", "--guide-reference", ref]) == 0
    folder = out / "walk_000_openpose"
    assert (folder / "pose.jpg").is_file() and _manifest(str(folder))["preset"] == "unianimate"


@pytest.mark.slow
@pytest.mark.parametrize("runner", ["bpy-5.0.1", "blender-3.4.1"])
def test_presets_in_the_panel_and_the_batch_script(_built, runner, tmp_path):  # noqa: F811
    """The installed add-on's guide export with a preset (bpy 5.0.1's extension, Debian's
    Blender 3.4.1's legacy add-on): the Preset and Alignment choices hold every preset and
    alignment, a preset sets the canvas and the layout, one not among them is Blender's own
    error; and the batch script's --guide-preset / --guide-align flags (the CLI's declarations)
    in the same Blender write that preset's folder."""
    import shutil
    import subprocess
    import sys

    from tests.test_blender_addon import ROOT, _run_check

    debian = runner == "blender-3.4.1"
    (tmp_path / "panel").mkdir()
    result, _ = _run_check("blender_guide_presets_check.py", _built[0], tmp_path / "panel", debian_blender=debian)
    assert result["blender"].startswith("3.4.1" if debian else "5.0") and result["generate"]
    assert result["preset_items"] == ["NONE", *gp.PRESETS] and result["align_items"] == ["PRESET", *gp.ALIGNMENTS]
    assert result["stableanimator"] == {"finished": True, "canvas": [576, 1024], "preset": "stableanimator", "files": [
        "dwpose_keypoints.json", "faces", "posegen_guides.json", "poses"]}
    assert result["controlnet"]["canvas"] == [512, 512] and "coco18" in result["controlnet"]["files"]
    assert result["bad_preset"] is True
    flags = ["--action", "walk", "--count", "1", "--frames", "12", "--format", "openpose",
             "--guide-preset", "unianimate", "--guide-align", "box", "--out", str(tmp_path / "batch")]
    if debian:
        blender = shutil.which("blender")
        assert blender is not None, "Debian's blender is missing: run `make install`"
        command = [blender, "-b", "--factory-startup", "-P", os.path.join(_built[1], "batch.py"), "--", *flags]
    else:
        command = [sys.executable, os.path.join(ROOT, "blender_addon", "batch.py"), *flags]
    r = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    manifest = _manifest(str(tmp_path / "batch" / "walk_000_openpose"))
    # UniAnimate aligns by its limbs; the flag asks for the box (no reference needed)
    assert (manifest["preset"], manifest["canvas"], manifest["alignment"]["method"]) == ("unianimate", [512, 768], "box")
    assert (tmp_path / "batch" / "walk_000_openpose" / "0000.jpg").is_file()
