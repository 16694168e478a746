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
from bpy_extras.object_utils import world_to_camera_view

zip_path, out = sys.argv[1], sys.argv[2]
report = {}
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
report["enabled"] = any(name.endswith("posegen") for name in bpy.context.preferences.addons.keys())
report["operators"] = sorted(n for n in dir(bpy.ops.posegen) if not n.startswith("_"))
addon = next(m for name, m in sys.modules.items() if name.endswith(".posegen") and hasattr(m, "operations"))
report["export_menu"] = any(getattr(f, "__name__", "") == "_export_menu" for f in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize())

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
scene = bpy.context.scene
s = scene.posegen
report["default_action"] = s.action
# The declared options as the panel's settings and each sampling operator hold them (their defaults).
report["option_defaults"] = {
    "settings": {p.identifier: getattr(p, "default", None) for p in s.bl_rna.properties if p.identifier != "rna_type"},
    **{op: {p.identifier: getattr(p, "default", None) for p in getattr(bpy.ops.posegen, op).get_rna_type().properties
            if p.identifier != "rna_type"} for op in ("generate", "timeline", "generate_on_character")}}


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


def rigs_now():
    return sorted((o for o in scene.objects if o.type == "ARMATURE"), key=lambda o: o.name)


# Generate: two rigs side by side from the 3D cursor in the active collection, 30 frames,
# seed 4, at the model's rate, no foot lock (the joints must be the generator's exactly).
collection = bpy.data.collections.new("Characters")
scene.collection.children.link(collection)
bpy.context.view_layer.active_layer_collection = bpy.context.view_layer.layer_collection.children["Characters"]
scene.cursor.location = (2.0, 3.0, 0.0)
scene.frame_end = 10  # shorter than the motion: Generate extends it
s.action, s.frames, s.count, s.seed, s.body, s.fps_mode, s.foot_lock = "walk", 30, 2, 4, True, "MODEL", False
report["generate"] = try_op(bpy.ops.posegen.generate)
rigs = rigs_now()
report["rigs"] = [o.name for o in rigs]
report["rig_collections"] = sorted({c.name for o in rigs for c in o.users_collection})
report["meshes"] = sorted(o.name for o in scene.objects if o.type == "MESH")
report["scene_fps"] = scene.render.fps / scene.render.fps_base
report["frame_range"] = [scene.frame_start, scene.frame_end]
report["rig_joints"] = {}
for obj in rigs:
    frames = [world_joints(obj, scene.frame_start + f)[0] for f in range(30)]
    report["rig_joints"][obj.name] = {"names": world_joints(obj, 1)[1], "frames": frames,
                                      "location": list(obj.matrix_world.translation)}
report["bone_names"] = [b.name for b in rigs[0].data.bones]
report["bone_tails"] = {b.name: list(b.tail_local) for b in rigs[0].data.bones}
report["bone_heads"] = {b.name: list(b.head_local) for b in rigs[0].data.bones}
report["parents"] = {b.name: (b.parent.name if b.parent else None) for b in rigs[0].data.bones}

# Export through PoseGen's operators (the command line's BVH options), and through Blender's
# own exporters; re-import both later.
bpy.context.view_layer.objects.active = rigs[0]
for obj in scene.objects:
    obj.select_set(obj == rigs[0])
report["export_bvh"] = try_op(bpy.ops.posegen.export_bvh, filepath=os.path.join(out, "ours.bvh"))
report["export_bvh_cm_mixamo"] = try_op(bpy.ops.posegen.export_bvh, filepath=os.path.join(out, "ours_cm.bvh"), units="cm",
                                        naming="mixamo", euler="XYZ")
report["export_glb"] = try_op(bpy.ops.posegen.export_glb, filepath=os.path.join(out, "ours.glb"))
report["export_relative_unsaved"] = try_op(bpy.ops.posegen.export_bvh, filepath="//relative.bvh")
bpy.ops.export_anim.bvh(filepath=os.path.join(out, "blender.bvh"), frame_start=1, frame_end=30)
bpy.ops.export_scene.gltf(filepath=os.path.join(out, "blender.glb"), export_format="GLB", use_selection=True)
report["blender_files"] = sorted(f for f in os.listdir(out) if f.startswith("blender"))

# Pose guides with the default camera (the scene's) in a scene that has none: a fitted one.
report["export_guides_no_camera"] = try_op(bpy.ops.posegen.export_guides, filepath=os.path.join(out, "guides_fitted"))
report["guides_fitted_frames"] = len(os.listdir(os.path.join(out, "guides_fitted", "dwpose"))) \
    if os.path.isdir(os.path.join(out, "guides_fitted", "dwpose")) else 0
# Pose guides seen by the scene's camera: the knee's keypoint is where Blender projects the bone.
cam_data = bpy.data.cameras.new("Guide camera")
cam_data.lens, cam_data.shift_x = 35.0, 0.05
camera = bpy.data.objects.new("Guide camera", cam_data)
scene.collection.objects.link(camera)
camera.location = (2.5, -4.0, 1.2)
camera.rotation_euler = (np.radians(85.0), 0.0, np.radians(8.0))
scene.camera = camera
scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 512, 768, 100
report["export_guides"] = try_op(bpy.ops.posegen.export_guides, filepath=os.path.join(out, "guides"), camera="SCENE",
                                 width=512, height=768, mask=True)
frame = 5
bpy.context.scene.frame_set(scene.frame_start + frame)
knee = rigs[0].matrix_world @ rigs[0].pose.bones["left_knee"].head
ndc = world_to_camera_view(scene, camera, knee)
report["blender_knee_pixel"] = [ndc.x * 512, (1 - ndc.y) * 768]
report["guides_files"] = sorted(os.listdir(os.path.join(out, "guides"))) if os.path.isdir(os.path.join(out, "guides")) else []

# Bad input: no scene change, an error message.
count_before = len(bpy.data.objects)
empty = bpy.data.objects.new("not a rig", None)
scene.collection.objects.link(empty)
bpy.context.view_layer.objects.active = empty
report["export_non_rig"] = try_op(bpy.ops.posegen.export_bvh, filepath=os.path.join(out, "x.bvh"))
s.on_selected = True
report["generate_on_non_rig"] = try_op(bpy.ops.posegen.generate)
s.on_selected = False
bpy.context.view_layer.objects.active = rigs[0]
report["export_missing_folder"] = try_op(bpy.ops.posegen.export_bvh, filepath=os.path.join(out, "missing", "x.bvh"))
# A Generate that fails half-way (the body mesh cannot be built) changes nothing, not even the rate.
scene.render.fps, scene.render.fps_base = 25, 1.0
real_add_body = addon.rig.add_body


def broken_add_body(obj):
    raise addon.operations.PoseGenError("body mesh failed (test)")


addon.operations.rig_mod.add_body = broken_add_body
s.count, s.body = 2, True
report["generate_failing"] = try_op(bpy.ops.posegen.generate)
addon.operations.rig_mod.add_body = real_add_body
report["fps_after_failure"] = scene.render.fps / scene.render.fps_base
report["objects_unchanged"] = len(bpy.data.objects) == count_before + 1
report["no_stray_files"] = sorted(os.listdir(out))

# At the scene's own rate (25 fps, kept): keys on whole frames, the motion resampled.
s.count, s.body, s.frames, s.foot_lock, s.fps_mode = 1, False, 40, True, "SCENE"
before = {o.name for o in rigs_now()}
report["generate_scene_fps"] = try_op(bpy.ops.posegen.generate)
new = next(o for o in rigs_now() if o.name not in before)
report["scene_fps_kept"] = scene.render.fps / scene.render.fps_base
action = new.animation_data.action
report["scene_fps_keys"] = sorted({kp.co[0] for fc in addon.rig.rig_fcurves(new)[1] for kp in fc.keyframe_points})
report["scene_fps_joints"] = [world_joints(new, scene.frame_start + f)[0] for f in range(len(report["scene_fps_keys"]))]

# A new action on the selected rig: the earlier one is kept (fake user, muted NLA strip)
# and survives save and reload; the frame range grows to the longer action.
bpy.context.view_layer.objects.active = rigs[0]
s.on_selected, s.frames = True, 80
earlier = rigs[0].animation_data.action.name
actions_before = len(bpy.data.actions)
report["generate_on_rig"] = try_op(bpy.ops.posegen.generate)
report["new_action"] = rigs[0].animation_data.action.name
report["actions_added"] = len(bpy.data.actions) - actions_before
report["frame_end_after_longer"] = scene.frame_end
report["nla"] = [(t.name, t.mute, [st.action.name for st in t.strips]) for t in rigs[0].animation_data.nla_tracks]
saved = os.path.join(out, "scene.blend")
bpy.ops.wm.save_as_mainfile(filepath=saved, check_existing=False)
bpy.ops.wm.open_mainfile(filepath=saved)
report["earlier_action_after_reload"] = earlier in bpy.data.actions and bpy.data.actions[earlier].use_fake_user
os.remove(saved)
scene = bpy.context.scene
s = scene.posegen
s.on_selected = False
s.action, s.to_action, s.steps, s.count, s.body, s.frames = "walk", "run", 3, 1, False, 30
before = len(rigs_now())
report["interpolate"] = try_op(bpy.ops.posegen.interpolate)
report["interpolate_rigs"] = len(rigs_now()) - before
for action, frames in (("walk", 20), ("wave-right-hand", 25)):
    bpy.ops.posegen.segment_add()
    s.segments[-1].action, s.segments[-1].frames = action, frames
s.fps_mode = "MODEL"
report["timeline"] = try_op(bpy.ops.posegen.timeline)
timeline_rig = next(o for o in rigs_now() if o.name.startswith("PoseGen timeline"))
report["timeline_frames"] = len(addon.rig.rig_fcurves(timeline_rig)[1][0].keyframe_points)
# The operator's own properties (what the redo panel edits) override the panel's settings.
before = {o.name for o in rigs_now()}
report["generate_with_properties"] = try_op(bpy.ops.posegen.generate, frames=12, count=2, seed=11)
added = [o for o in rigs_now() if o.name not in before]
report["generated_with_properties"] = [len(added), len(addon.rig.rig_fcurves(added[0])[1][0].keyframe_points)]

# Direct the motion: a Bezier curve in the scene as the path (an L, 3 m then 3 m to the right),
# then the next motion started from the walker's pose at frame 20.
curve_data = bpy.data.curves.new("Path", "CURVE")
curve_data.dimensions = "3D"
spline = curve_data.splines.new("POLY")
spline.points.add(2)
for point, co in zip(spline.points, [(0.0, 0.0, 0.0), (0.0, 3.0, 0.0), (3.0, 3.0, 0.0)]):
    point.co = (*co, 1.0)
path_curve = bpy.data.objects.new("Path", curve_data)
scene.collection.objects.link(path_curve)
path_curve.location = (1.0, 0.0, 0.0)  # the object's transform counts
s.count, s.seed, s.fps_mode, s.foot_lock, s.path_curve, s.seconds = 1, 0, "MODEL", False, path_curve, 0.0
before = {o.name for o in rigs_now()}
report["generate_on_path"] = try_op(bpy.ops.posegen.generate)
walker = next(o for o in rigs_now() if o.name not in before)
keys = len(addon.rig.rig_fcurves(walker)[1][0].keyframe_points)
report["path_pelvis"] = [world_joints(walker, scene.frame_start + f)[0][0] for f in range(keys)]
# The same with root motion: a root bone on the floor carries the travel; the rig reads back the same.
s.root_motion = True
before = {o.name for o in rigs_now()}
report["generate_root_motion"] = try_op(bpy.ops.posegen.generate)
rooted = next(o for o in rigs_now() if o.name not in before)
report["root_bones"] = [b.name for b in rooted.data.bones][:2]
report["root_pelvis"] = [world_joints(rooted, scene.frame_start + f)[0][1] for f in range(keys)]  # bone 0: the root
report["root_heads"] = []
for f in range(keys):
    scene.frame_set(scene.frame_start + f)
    report["root_heads"].append(list(rooted.matrix_world @ rooted.pose.bones["root"].head))
report["root_motion_read_back"] = addon.rig.motion_from_rig(rooted).metadata.get("root_motion", False)
bpy.context.view_layer.objects.active = rooted
report["root_export_glb"] = try_op(bpy.ops.posegen.export_glb, filepath=os.path.join(out, "rooted.glb"), body=False)
s.root_motion = False
s.path_curve = None
# Key every 4 frames: fewer keys, Bezier between them; the message says what it costs, and the
# rig reads back (exports) every frame as Blender's curves give it.
s.key_every, s.action, s.seed, s.path_curve, s.frames, s.foot_lock = 4, "walk", 0, None, 40, False
before = {o.name for o in rigs_now()}
bpy.ops.posegen.generate()
thinned = next(o for o in rigs_now() if o.name not in before)
report["thinned_keys"] = addon.rig.keyed_frames(thinned)
report["thinned_message"] = addon.operations.generate(bpy.context, addon.operations.pipeline.Request.make(
    action="walk", frames=40, seed=0, foot_lock=False), None, key_every=4)
report["thinned_frames"] = addon.rig.motion_from_rig(thinned).num_frames
report["thinned_joints"] = [world_joints(thinned, scene.frame_start + f)[0] for f in range(40)]
report["thinned_location"] = (np.array(thinned.matrix_world.translation) @ Y_UP_TO_Z_UP).tolist()
report["thinned_names"] = world_joints(thinned, scene.frame_start)[1]
s.key_every = 1

# Fill between keys: the walker's keys between frames 10 and 40 (scene frames) deleted, as if an
# animator had keyed two poses; filled with a walk from the pose at 10 into the pose at 40.
sparse = next(o for o in rigs_now() if o.name == walker.name)
for fc in addon.rig.rig_fcurves(sparse)[1]:
    for kp in reversed([kp for kp in fc.keyframe_points if 10 < kp.co[0] < 40]):
        fc.keyframe_points.remove(kp)
report["fill_before"] = {f: world_joints(sparse, f)[0] for f in (5, 10, 40, 45) if f < scene.frame_start + keys}
bpy.context.view_layer.objects.active = sparse
scene.frame_set(20)
report["fill"] = try_op(bpy.ops.posegen.fill_between_keys, foot_lock=False)
report["fill_after"] = {f: world_joints(sparse, f)[0] for f in report["fill_before"]}
report["fill_frames"] = [world_joints(sparse, f)[0] for f in range(10, 41)]
report["fill_keyed"] = addon.rig.keyed_frames(sparse)
report["fill_nla"] = [t.mute for t in sparse.animation_data.nla_tracks]
scene.frame_set(scene.frame_start + 20)
report["pose_at_20"] = world_joints(walker, scene.frame_start + 20)[0]
bpy.context.view_layer.objects.active = walker
s.from_current, s.action = True, "run"
before = {o.name for o in rigs_now()}
report["generate_from_current"] = try_op(bpy.ops.posegen.generate)
runner = next(o for o in rigs_now() if o.name not in before)
report["from_current_first"] = world_joints(runner, scene.frame_start)[0]
s.from_current, s.action = False, "walk"

# Re-import Blender's own exports into an empty scene.
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=os.path.join(out, "blender.bvh"), axis_forward="Y", axis_up="Z", use_fps_scale=False)
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
report["reimport_bvh_bones"] = len(arm.data.bones)
report["reimport_bvh_frames"] = [world_joints(arm, f)[0] for f in range(1, 31)]  # the importer starts at frame 1
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.context.scene.render.fps = int(report["scene_fps"])
bpy.ops.import_scene.gltf(filepath=os.path.join(out, "blender.glb"))
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
report["reimport_glb_bones"] = len(arm.data.bones)
report["reimport_glb"], report["reimport_glb_names"] = world_joints(arm, 10)
print("REPORT" + json.dumps(report))
