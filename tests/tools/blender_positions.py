"""World joint positions per frame after Blender's own importer reads a .bvh or .glb.

Runs under the bpy module (python blender_positions.py FILE [FPS]) or inside Blender
(blender -b --python blender_positions.py -- FILE [FPS]); glTF stores seconds, so a .glb is
sampled at FPS (the scene rate is set to it before the import). Prints {"names": [...], "animations":
{name: [[[x, y, z] per bone] per frame]}} in Y-up metres (Blender's importers turn Y-up
files to Z-up; this turns them back).
"""
import json
import sys

import bpy

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
path = args[0]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
if len(args) > 1:
    scene.render.fps, scene.render.fps_base = int(args[1]), 1.0
if path.lower().endswith(".bvh"):
    bpy.ops.import_anim.bvh(filepath=path, update_scene_fps=True, update_scene_duration=True, use_fps_scale=False)
    first_frame = 1  # the importer starts the motion at frame 1
else:
    bpy.ops.import_scene.gltf(filepath=path)
    first_frame = 0  # glTF time 0 lands on frame 0
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
names = [b.name for b in arm.data.bones]
actions = [a for a in bpy.data.actions]
result = {"names": names, "fps": scene.render.fps / scene.render.fps_base, "animations": {}}
for action in actions:
    arm.animation_data.action = action
    if hasattr(arm.animation_data, "action_slot") and arm.animation_data.action_slot is None and len(action.slots):
        arm.animation_data.action_slot = action.slots[0]
    start, end = (int(round(v)) for v in action.frame_range)
    frames = []
    for f in range(first_frame, end + 1):
        scene.frame_set(f)
        world = arm.matrix_world
        frames.append([[p[0], p[2], -p[1]] for p in (world @ arm.pose.bones[n].head for n in names)])
    result["animations"][action.name] = frames
print("POSITIONS" + json.dumps(result))
