import os
import subprocess
import sys

import numpy as np
from PIL import Image

from posegen.cli import main
from posegen_core import Motion


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "posegen.cli", *args], capture_output=True, text=True)


def test_preview_of_a_bvh_file_draws_every_kth_frame(tmp_path, sample_dir):
    out = tmp_path / "strip.png"
    bvh_path = os.path.join(sample_dir, "dataset-2_walk_normal_001.bvh")
    assert main(["preview", bvh_path, "--every", "40", "--out", str(out)]) == 0
    img = Image.open(out)
    frames = 273  # the clip's frame count
    assert img.width >= len(range(0, frames, 40)) * 120
    pixels = np.asarray(img.convert("RGB")).reshape(-1, 3)
    assert (pixels[:, 2] > 150).sum() > 100 and (pixels[:, 0] > 150).sum() > 100  # left (blue) and right (red) bones


def test_preview_of_a_dataset_clip_and_a_motion_file(tmp_path, sample_dir):
    out = tmp_path / "clip.png"
    assert main(["preview", sample_dir, "--clip", "run_elderly", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    joints = np.zeros((5, 24, 3))
    from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS, PARENTS

    for j in range(1, 24):
        joints[:, j] = joints[:, PARENTS[j]] + DEFAULT_REST_OFFSETS[j]
    path = tmp_path / "m.npz"
    Motion.from_joints(joints, fps=20).save_npz(str(path))
    assert main(["preview", str(path), "--every", "1", "--out", str(tmp_path / "m.png")]) == 0


def test_preview_of_a_glb_draws_each_of_its_motions(tmp_path):
    from posegen.exporters.gltf.writer import write_glb

    from posegen_core.sampler.generator import Generator

    path = write_glb(Generator.load().generate("walk", n=2, frames=16, seed=0), str(tmp_path / "w.glb"), body=False)
    one = write_glb(Generator.load().generate("walk", n=1, frames=16, seed=0), str(tmp_path / "one.glb"), body=False)
    assert main(["preview", path, "--every", "4", "--out", str(tmp_path / "two.png")]) == 0
    assert main(["preview", one, "--every", "4", "--out", str(tmp_path / "one.png")]) == 0
    assert Image.open(tmp_path / "two.png").height > Image.open(tmp_path / "one.png").height  # a row per motion


def test_data_stats_counts_clips_per_action_and_style(sample_dir, capsys):
    assert main(["data", "stats", sample_dir]) == 0
    out = capsys.readouterr().out
    lines = {line.split()[0]: line.split() for line in out.splitlines()[1:]}
    assert lines["walk"][-2] == "2" and lines["total"][-2] == "24"


def test_errors_are_one_line_without_traceback(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    r = run_cli("preview", str(bad), "--out", str(tmp_path / "x.png"))
    assert r.returncode == 2 and "Traceback" not in r.stderr and "bad.bvh" in r.stderr
    assert not (tmp_path / "x.png").exists()
    r = run_cli("data", "stats", str(tmp_path / "missing"))
    assert r.returncode == 2 and "unknown dataset" in r.stderr and "Traceback" not in r.stderr
