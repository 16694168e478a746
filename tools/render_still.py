"""Render the README's still: generated rigs with the skinned body, Workbench, under bpy.

    python tools/render_still.py [OUT.png]
"""
import math
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import bpy  # noqa: E402

from blender_addon import operations  # noqa: E402
from posegen import pipeline  # noqa: E402

out = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "docs", "blender_still.png"))
bpy.ops.wm.read_factory_settings(use_empty=True)
context = bpy.context
scene = context.scene
for i, action in enumerate(("walk", "run", "wave-both-hands", "raise-up-both-hands")):
    operations.generate(context, pipeline.Request.make(action=action, frames=60, count=1, seed=0), body=True)
    rig = context.view_layer.objects.active
    rig.location = (1.1 * i, 0.0, 0.0)
    rig.name = action
scene.frame_set(24)
cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
scene.collection.objects.link(cam)
cam.location = (1.65, -6.5, 1.6)
cam.rotation_euler = (math.radians(85), 0.0, 0.0)
cam.data.lens = 40
scene.camera = cam
floor = bpy.data.meshes.new("floor")
floor.from_pydata([(-3, -3, 0), (7, -3, 0), (7, 7, 0), (-3, 7, 0)], [], [(0, 1, 2, 3)])
scene.collection.objects.link(bpy.data.objects.new("floor", floor))
scene.render.engine = "BLENDER_WORKBENCH"
scene.display.shading.light = "STUDIO"
scene.display.shading.show_shadows = True
scene.render.resolution_x, scene.render.resolution_y = 960, 480
scene.render.filepath = out
for obj in scene.objects:
    if obj.type == "ARMATURE":
        obj.hide_render = True
bpy.ops.render.render(write_still=True)
print(out)
