"""Run inside Blender 3.4 (blender -b --factory-startup -P this.py -- ZIP OUT): install the
legacy add-on zip with Blender's own add-on installer, enable it, generate one sample and
print REPORT{json}."""
import json
import os
import sys

import bpy

zip_path, out = sys.argv[sys.argv.index("--") + 1:]
report = {"install": sorted(bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True))}
report["enable"] = sorted(bpy.ops.preferences.addon_enable(module="posegen"))
report["operators"] = sorted(name for name in dir(bpy.ops.posegen) if not name.startswith("_"))
scene = bpy.context.scene
scene.posegen.frames = 20
scene.posegen.count = 1
report["generate"] = sorted(bpy.ops.posegen.generate())
rigs = [o for o in scene.objects if o.type == "ARMATURE"]
report["rigs"] = len(rigs)
report["bones"] = len(rigs[0].data.bones) if rigs else 0
print("REPORT" + json.dumps(report))
sys.stdout.flush()
os._exit(0)
