"""The guide presets in Blender (bpy as a module): the panel's guide export with a preset, and
the batch script's --guide-preset flags. Prints one JSON line; run by tests/test_guide_presets.py."""
import json
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)

import bpy  # noqa: E402

import blender_addon  # noqa: E402
import posegen.pipeline as pipeline  # noqa: E402
from blender_addon import batch, operations, rig  # noqa: E402

blender_addon.register()
context = bpy.context
operations.generate(context, pipeline.Request.make(action="walk", frames=12), 20, body=False)
context.view_layer.objects.active = next(o for o in context.scene.objects if rig.is_posegen_rig(o))
out = tempfile.mkdtemp()
result = {}
for preset in ("stableanimator", "controlnet"):
    folder = os.path.join(out, preset)
    finished = bpy.ops.posegen.export_guides(filepath=folder, preset=preset, camera="fixed") == {"FINISHED"}
    manifest = json.load(open(os.path.join(folder, "posegen_guides.json")))
    result[preset] = {"finished": finished, "canvas": manifest["canvas"], "files": sorted(os.listdir(folder))}
from posegen.exporters.guides.guide_args import guide_options  # noqa: E402

args = batch.parse_args(["--out", out, "--guide-preset", "mimicmotion", "--guide-align", "box"])
result["batch"] = {"preset": guide_options(args).preset, "align": guide_options(args).align}
print("RESULT " + json.dumps(result))
