"""Install the built add-on zip into a fresh bpy 5.0.1 session with Blender's extension
installer, drive its operators and report what happened as JSON (tests/test_blender_addon.py
asserts on it).

python blender_addon_check.py ZIP OUT_DIR   (BLENDER_USER_RESOURCES should point at a temp folder)
"""
import json
import os
import sys

import bpy
import numpy as np

zip_path, out = sys.argv[1], sys.argv[2]
report = {}
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
report["enabled"] = any(name.endswith("posegen") for name in bpy.context.preferences.addons.keys())
report["operators"] = sorted(n for n in dir(bpy.ops.posegen) if not n.startswith("_"))

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
scene = bpy.context.scene
s = scene.posegen


def world_joints(obj, frame):
    bpy.context.scene.frame_set(frame)
    names = [b.name for b in obj.pose.bones]
    heads = np.array([list(obj.matrix_world @ obj.pose.bones[n].head) for n in names])
    return (heads @ Y_UP_TO_Z_UP).tolist(), names


def try_op(op, **kwargs):
    """Run an operator; (ok, error text)."""
    try:
        result = op(**kwargs)
        return "FINISHED" in result, ""
    except RuntimeError as e:
        return False, str(e)


# Generate: two rigs side by side, 30 frames, seed 4.
s.action, s.frames, s.count, s.seed, s.body = "walk", 30, 2, 4, True
report["generate"] = try_op(bpy.ops.posegen.generate)
rigs = sorted((o for o in scene.objects if o.type == "ARMATURE"), key=lambda o: o.name)
report["rigs"] = [o.name for o in rigs]
report["meshes"] = sorted(o.name for o in scene.objects if o.type == "MESH")
report["scene_fps"] = scene.render.fps / scene.render.fps_base
report["frame_range"] = [scene.frame_start, scene.frame_end]
report["rig_joints"] = {}
for obj in rigs:
    frames = []
    for f in range(30):
        joints, names = world_joints(obj, f)
        frames.append(joints)
    report["rig_joints"][obj.name] = {"names": names, "frames": frames, "x": obj.matrix_world.translation[0]}
report["bone_names"] = [b.name for b in rigs[0].data.bones]
report["parents"] = {b.name: (b.parent.name if b.parent else None) for b in rigs[0].data.bones}

# Export through PoseGen's operator, and through Blender's own exporters; re-import both.
bpy.context.view_layer.objects.active = rigs[0]
for obj in scene.objects:
    obj.select_set(obj == rigs[0])
report["export_bvh"] = try_op(bpy.ops.posegen.export, filepath=os.path.join(out, "ours.bvh"), format="BVH")
report["export_glb"] = try_op(bpy.ops.posegen.export, filepath=os.path.join(out, "ours.glb"), format="GLB")
bpy.ops.export_anim.bvh(filepath=os.path.join(out, "blender.bvh"), frame_start=0, frame_end=29)
bpy.ops.export_scene.gltf(filepath=os.path.join(out, "blender.glb"), export_format="GLB", use_selection=True)
report["blender_files"] = sorted(f for f in os.listdir(out) if f.startswith("blender"))

# Bad input: no scene change, an error message.
count_before = len(bpy.data.objects)
empty = bpy.data.objects.new("not a rig", None)
scene.collection.objects.link(empty)
bpy.context.view_layer.objects.active = empty
report["export_non_rig"] = try_op(bpy.ops.posegen.export, filepath=os.path.join(out, "x.bvh"), format="BVH")
s.on_selected = True
report["generate_on_non_rig"] = try_op(bpy.ops.posegen.generate)
s.on_selected = False
bpy.context.view_layer.objects.active = rigs[0]
report["export_missing_folder"] = try_op(bpy.ops.posegen.export, filepath=os.path.join(out, "missing", "x.bvh"), format="BVH")
report["objects_unchanged"] = len(bpy.data.objects) == count_before + 1
report["no_stray_files"] = sorted(os.listdir(out))

# A new action on the selected rig, an interpolation and a timeline.
s.on_selected = True
actions_before = len(bpy.data.actions)
report["generate_on_rig"] = try_op(bpy.ops.posegen.generate)
report["new_action"] = rigs[0].animation_data.action.name
report["actions_added"] = len(bpy.data.actions) - actions_before
s.on_selected = False
s.action, s.to_action, s.steps, s.count, s.body = "walk", "run", 3, 1, False
before = len([o for o in scene.objects if o.type == "ARMATURE"])
report["interpolate"] = try_op(bpy.ops.posegen.interpolate)
report["interpolate_rigs"] = len([o for o in scene.objects if o.type == "ARMATURE"]) - before
for action, frames in (("walk", 20), ("wave-right-hand", 25)):
    bpy.ops.posegen.segment_add()
    s.segments[-1].action, s.segments[-1].frames = action, frames
report["timeline"] = try_op(bpy.ops.posegen.timeline)
report["timeline_frames"] = scene.frame_end + 1

# Re-import Blender's own exports into an empty scene.
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=os.path.join(out, "blender.bvh"), axis_forward="Y", axis_up="Z", use_fps_scale=False)
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
report["reimport_bvh_bones"] = len(arm.data.bones)
report["reimport_bvh"], _ = world_joints(arm, 11)
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.context.scene.render.fps = int(report["scene_fps"])
bpy.ops.import_scene.gltf(filepath=os.path.join(out, "blender.glb"))
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
report["reimport_glb_bones"] = len(arm.data.bones)
report["reimport_glb"], report["reimport_glb_names"] = world_joints(arm, 10)
print("REPORT" + json.dumps(report))
