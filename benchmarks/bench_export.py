"""Export of one 10,000-frame motion: BVH (against Blender's own BVH exporter on the same
animation, run right after in a bpy process) and GLB."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import numpy as np

from benchmarks.timing import best_of


def long_motion(frames: int):
    from posegen_core import Motion
    from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS

    rng = np.random.default_rng(0)
    lie = np.cumsum(rng.normal(scale=0.02, size=(frames, 24, 3)), axis=0)
    lie[:, 0] = 0
    root = np.cumsum(rng.normal(scale=0.01, size=(frames, 3)), axis=0) + [0, 0.9, 0]
    return Motion.from_lie(root, lie, DEFAULT_REST_OFFSETS, fps=20)


def run(frames: int = 10_000, repeats: int = 3) -> list[dict]:
    from posegen.exporters.bvh.writer import write_bvh
    from posegen.exporters.gltf.writer import write_glb

    motion = long_motion(frames)
    with tempfile.TemporaryDirectory() as tmp:
        bvh_path = os.path.join(tmp, "long.bvh")
        bvh_s = best_of(lambda: write_bvh(motion, bvh_path), repeats)
        glb_s = best_of(lambda: write_glb(motion, os.path.join(tmp, "long.glb")), repeats)
        script = os.path.join(os.path.dirname(__file__), "blender_bvh_export.py")
        r = subprocess.run([sys.executable, script, bvh_path, os.path.join(tmp, "blender.bvh")],
                           capture_output=True, text=True, timeout=1800)
        line = next((ln for ln in r.stdout.splitlines() if ln.startswith("SECONDS")), None)
        if line is None:
            raise RuntimeError(f"Blender's BVH export failed: {r.stderr[-1000:]}")
        blender_s = float(line.split()[1])
    return [
        {"benchmark": f"BVH export, one {frames}-frame motion", "value": bvh_s, "unit": "s",
         "baseline": "Blender 5.0.1 BVH exporter (bpy), same animation", "baseline_value": blender_s,
         "ratio": blender_s / bvh_s, "goal": "<= 0.5 s; >= 5x"},
        {"benchmark": f"GLB export, one {frames}-frame motion (with body)", "value": glb_s, "unit": "s", "baseline": "-",
         "baseline_value": None, "ratio": None, "goal": "<= 0.5 s"},
    ]
