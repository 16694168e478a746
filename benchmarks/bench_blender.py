"""Blender (bpy 5.0.1 module): bulk keyframing of 24 bones x 1000 frames against
keyframe_insert on the same data, Generate of one 60-frame sample from click to keyed rig, and
a retarget of the 1000 frames onto Rigify's human metarig (math and keys), and 100 frames onto
the rig Rigify generates (solved on its controls) against the same frames on the metarig, and
with a skinned body on that rig against the bare rig.
The measurements run in one bpy process (benchmarks/blender_keyframes.py)."""
from __future__ import annotations

import json
import os
import subprocess
import sys


def run(frames: int = 1000) -> list[dict]:
    script = os.path.join(os.path.dirname(__file__), "blender_keyframes.py")
    r = subprocess.run([sys.executable, script, str(frames)], capture_output=True, text=True, timeout=1800)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")), None)
    if line is None:
        raise RuntimeError(f"blender_keyframes.py failed: {r.stderr[-2000:]}")
    res = json.loads(line[len("RESULT"):])
    return [
        {"benchmark": f"keyframing 24 bones x {frames} frames (foreach_set)", "value": res["bulk_s"], "unit": "s",
         "baseline": "pose_bone.keyframe_insert, same data", "baseline_value": res["keyframe_insert_s"],
         "ratio": res["keyframe_insert_s"] / res["bulk_s"], "goal": ">= 20x"},
        {"benchmark": "Generate, one 60-frame sample, click to keyed rig (bpy)", "value": res["click_s"], "unit": "s",
         "baseline": "first click (loads the model)", "baseline_value": res["first_click_s"], "ratio": None,
         "goal": "<= 0.3 s"},
        {"benchmark": f"retarget {frames} frames onto the {res['metarig_bones']}-bone metarig, keyed", "value": res["retarget_s"],
         "unit": "s", "baseline": "-", "baseline_value": None, "ratio": None, "goal": "< 1 s"},
        {"benchmark": f"retarget {res['rig_frames']} frames onto Rigify's generated rig ({res['generated_bones']} bones), "
                      "keyed on its controls", "value": res["generated_s"], "unit": "s",
         "baseline": "the same frames keyed on the metarig", "baseline_value": res["metarig_short_s"],
         "ratio": res["generated_s"] / res["metarig_short_s"], "goal": "<= 10x"},
        {"benchmark": "the same, the rig deforming a subdivided 130k-vertex body", "value": res["generated_body_s"],
         "unit": "s", "baseline": "the bare rig", "baseline_value": res["generated_s"],
         "ratio": res["generated_body_s"] / res["generated_s"], "goal": "<= 1.5x"},
    ]
