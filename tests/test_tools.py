"""The figure tools run end to end: they are run by hand when the bundled model changes, so
nothing else would see one break (tools/render_still.py had, when the add-on's generate took a
pipeline.Request)."""
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _image(path: str) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("L"), dtype=np.float64)


@pytest.mark.slow
def test_the_blender_still_renders_the_generated_rigs(tmp_path):
    out = tmp_path / "still.png"
    run = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "render_still.py"), str(out)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    pixels = _image(str(out))
    assert pixels.shape[0] > 100 and pixels.std() > 10  # a picture, not an empty frame


@pytest.mark.slow
def test_the_real_beside_generated_figure_renders(tmp_path):
    from tests.conftest import require_shared

    require_shared("data", "bandai-namco")
    out = tmp_path / "figure.png"
    run = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "render_motion_figures.py"), "--actions", "walk,bow",
                          "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    pixels = _image(str(out))
    assert pixels.shape[0] > 100 and pixels.std() > 10


def test_the_pose_guide_figure_renders_every_guide_of_every_frame_shown(tmp_path):
    out = tmp_path / "guides.png"
    run = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "render_pose_guides.py"), "--frames", "0,5",
                          "--tile", "64x96", "--out", str(out)], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    pixels = _image(str(out))
    assert pixels.shape == (2 * 96, 5 * 64)
    tiles = pixels.reshape(2, 96, 5, 64).transpose(0, 2, 1, 3)
    assert (tiles.reshape(10, -1).max(axis=1) > 100).all()  # each guide of each row has a body in it
    assert not np.array_equal(tiles[0], tiles[1])  # the two frames differ: the body moves


@pytest.mark.slow
def test_the_nearest_window_figure_draws_each_motion_beside_the_window_its_distance_is_to(tmp_path):
    import json

    from tests.conftest import require_shared

    require_shared("data", "bandai-namco")
    out = tmp_path / "nearest.png"
    run = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "plot_nearest_windows.py"), "--action", "wave-right-hand",
                          "--count", "3", "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    rows = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    assert [r["row"] for r in rows] == ["generated", "held-out take"]
    assert all(len(r["nearest_cm"]) == 3 and min(r["nearest_cm"]) > 0 for r in rows)  # no motion is its own window
    pixels = _image(str(out))
    assert pixels.shape[0] > 100 and pixels.std() > 10
    unknown = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "plot_nearest_windows.py"), "--action", "juggle",
                              "--out", str(tmp_path / "x.png")], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert unknown.returncode != 0 and "unknown action 'juggle'" in unknown.stderr and "wave-right-hand" in unknown.stderr
    assert not (tmp_path / "x.png").exists()
