"""FBX out of the installed add-on and back through Blender's own importer, in bpy 5.0.1 or
Debian's Blender 3.4.1: a generated walk (and one with root motion) exported by File > Export
> PoseGen motion (.fbx) in Mixamo's and SMPL's names, re-imported into an empty scene with
Blender's FBX importer at its defaults, every bone's world head read frame by frame; then
the re-imported armature (a character now) takes the FBX by Motion file on character.
Writes OUT_DIR/fbx_check.npz and prints REPORT {json} (tests/test_blender_addon.py asserts).

python blender_fbx_check.py ZIP OUT_DIR   (bpy 5.0.1)
blender -b --factory-startup -P blender_fbx_check.py -- LEGACY_ZIP OUT_DIR   (Debian's Blender 3.4.1)
"""
import json
import os
import sys

import bpy
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the shared install step beside this script
from blender_install import install_addon  # noqa: E402

addon, zip_path, out = install_addon()

scene = bpy.context.scene
s = scene.posegen
report = {"blender": bpy.app.version_string}
arrays = {}


def op(fn, **kwargs):
    try:
        return "FINISHED" in fn(**kwargs), ""
    except RuntimeError as e:
        return False, str(e).strip().splitlines()[-1]


def clear():
    """An empty scene at Blender's defaults (24 fps, frames 1-250), the add-on kept."""
    for kind in ("objects", "armatures", "meshes", "actions", "materials"):
        data = getattr(bpy.data, kind)
        for block in list(data):
            data.remove(block)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end = 24, 1.0, 1, 250
    return scene


def world_heads(obj, frames):
    out = []
    for f in frames:
        scene.frame_set(f)
        out.append([list(obj.matrix_world @ b.head) for b in obj.pose.bones])
    return np.array(out)


for case, root, naming, rate in (("plain", False, "mixamo", "SCENE"), ("rooted", True, "smpl", "MODEL")):
    scene = clear()
    s = scene.posegen
    s.frames, s.seed, s.count, s.root_motion, s.foot_lock, s.fps_mode = 30, 4, 1, root, True, rate  # 24 fps, 20 fps
    ok = op(bpy.ops.posegen.generate)
    rig = bpy.context.active_object
    motion = addon.rig.motion_from_rig(rig)
    arrays[f"{case}_joints"] = motion.joints
    path = os.path.join(out, f"{case}.fbx")
    written = op(bpy.ops.posegen.export_fbx, filepath=path, naming=naming)
    rep = {"generate": ok, "export": written, "fps": scene.render.fps / scene.render.fps_base,
           "frame_range": [int(round(f)) for f in rig.animation_data.action.frame_range], "leftovers":
           sorted(o.name for o in bpy.data.objects), "partials": sorted(n for n in os.listdir(out) if n.startswith("."))}
    # Blender's own importer, defaults, into an empty scene.
    scene = clear()
    rep["import"] = op(bpy.ops.import_scene.fbx, filepath=path)
    arm = next(o for o in scene.objects if o.type == "ARMATURE")
    action = arm.animation_data.action
    first, last = (int(round(f)) for f in action.frame_range)
    rep.update(imported_fps=scene.render.fps / scene.render.fps_base, imported_range=[first, last],
               bones=[b.name for b in arm.pose.bones], deform=all(b.use_deform for b in arm.data.bones))
    arrays[f"{case}_heads"] = world_heads(arm, range(first, last + 1))
    # The imported armature is a character now: the FBX keys onto it by Motion file on character.
    for o in scene.objects:
        o.select_set(o == arm)
    bpy.context.view_layer.objects.active = arm
    objects_before = len(bpy.data.objects)
    scene.posegen.motion_file = path
    scene.posegen.fps_mode = "MODEL"
    rep["on_character"] = op(bpy.ops.posegen.motion_file_on_character)
    rep["objects_added"] = len(bpy.data.objects) - objects_before
    rep["character_action"] = arm.animation_data.action.name
    back = addon.character.motion_of_character(bpy.context, arm)
    arrays[f"{case}_on_character"] = back.joints
    # The file read in-process, as the pipeline reads it inside Blender.
    (read,) = addon.operations.pipeline.read(path)
    arrays[f"{case}_read"] = read.joints
    rep["read_fps"], rep["read_frames"] = read.fps, read.num_frames
    report[case] = rep

# Bad input: one message, nothing written.
clear()
bpy.ops.object.empty_add()
report["export_no_armature"] = op(bpy.ops.posegen.export_fbx, filepath=os.path.join(out, "empty.fbx"))
report["files"] = sorted(os.listdir(out))
np.savez(os.path.join(out, "fbx_check.npz"), **arrays)
print("REPORT" + json.dumps(report), flush=True)
