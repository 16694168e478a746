"""The guide presets in the installed add-on, in bpy 5.0.1 or Debian's Blender 3.4.1: the panel's
File > Export > PoseGen pose guides with a preset (the Preset and Alignment choices' items, the
export of a generated walk, a preset not among them). Prints REPORT {json}; run by
tests/test_guide_presets.py (which runs the batch script's --guide-preset itself).

python blender_guide_presets_check.py ZIP OUT_DIR   (bpy 5.0.1)
blender -b --factory-startup -P blender_guide_presets_check.py -- LEGACY_ZIP OUT_DIR   (Debian's Blender 3.4.1)
"""
import json
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the shared install step beside this script
from blender_install import install_addon  # noqa: E402

addon, zip_path, out = install_addon()

scene = bpy.context.scene
scene.posegen.frames, scene.posegen.seed, scene.posegen.count = 12, 4, 1
report = {"blender": bpy.app.version_string, "generate": "FINISHED" in bpy.ops.posegen.generate()}
rna = bpy.ops.posegen.export_guides.get_rna_type()
report["preset_items"] = [item.identifier for item in rna.properties["preset"].enum_items]
report["align_items"] = [item.identifier for item in rna.properties["align"].enum_items]
for preset in ("stableanimator", "controlnet"):
    folder = os.path.join(out, preset)
    finished = bpy.ops.posegen.export_guides(filepath=folder, preset=preset, camera="fixed") == {"FINISHED"}
    with open(os.path.join(folder, "posegen_guides.json")) as f:
        manifest = json.load(f)
    report[preset] = {"finished": finished, "canvas": manifest["canvas"], "preset": manifest.get("preset"),
                      "files": sorted(os.listdir(folder))}
try:  # a preset the enum does not hold: Blender's own TypeError, nothing written
    bpy.ops.posegen.export_guides(filepath=os.path.join(out, "bad"), preset="no-such-model")
    report["bad_preset"] = "accepted"
except TypeError as e:
    report["bad_preset"] = "no-such-model" in str(e) and not os.path.exists(os.path.join(out, "bad"))

print("REPORT" + json.dumps(report), flush=True)
