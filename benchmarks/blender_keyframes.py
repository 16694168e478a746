"""Inside bpy: bulk keyframing against keyframe_insert on the same data, Generate from click
to keyed rig, a retarget of the same motion onto Rigify's 159-bone human metarig, and 100
frames keyed on the rig Rigify generates from it (on its controls) against the metarig, bare and
deforming a skinned body. Prints
RESULT <json>. Run by bench_blender.py."""
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import bpy  # noqa: E402

import blender_addon  # noqa: E402
from blender_addon import rig  # noqa: E402
from posegen_core import Generator  # noqa: E402
from posegen_core.geometry.kinematics import rest_joint_positions  # noqa: E402
from posegen_core.geometry.skeleton import JOINT_NAMES  # noqa: E402

frames = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
bpy.ops.wm.read_factory_settings(use_empty=True)
motion = Generator.load().generate("walk", frames=frames, seed=0)[0]

obj = rig.build_rig(motion)
started = time.perf_counter()
rig.key_motion(obj, motion)
bulk = time.perf_counter() - started

obj2 = rig.build_rig(motion, name="keyframe_insert rig")
obj2.animation_data_create()
obj2.animation_data.action = bpy.data.actions.new("keyframe_insert")
location = motion.root_translation - rest_joint_positions(motion.rest_offsets)[0]
bones = [obj2.pose.bones[n] for n in JOINT_NAMES]
started = time.perf_counter()
for f in range(frames):
    for j, pb in enumerate(bones):
        pb.rotation_quaternion = motion.local_quat_wxyz[f, j]
        pb.keyframe_insert("rotation_quaternion", frame=f)
    bones[0].location = location[f]
    bones[0].keyframe_insert("location", frame=f)
insert = time.perf_counter() - started

blender_addon.register()
scene = bpy.context.scene
scene.posegen.action, scene.posegen.frames, scene.posegen.count = "walk", 60, 1
started = time.perf_counter()
bpy.ops.posegen.generate()
first_click = time.perf_counter() - started  # includes loading the model once
clicks = []
for seed in range(1, 6):
    scene.posegen.seed = seed
    started = time.perf_counter()
    bpy.ops.posegen.generate()
    clicks.append(time.perf_counter() - started)
from blender_addon import character, operations  # noqa: E402

bpy.ops.preferences.addon_enable(module="rigify")
bpy.ops.object.armature_human_metarig_add()
metarig = bpy.context.active_object
bone_map = character.bone_map_of(metarig)
retargets = []
for _ in range(3):
    started = time.perf_counter()
    operations.run_steps(character.key_on_character(metarig, motion, bone_map, 1, "walk (PoseGen)"))
    retargets.append(time.perf_counter() - started)
# Rigify's generated rig: keyed on its controls, solved from the rig's mechanism (checked by
# Blender at three frames); the same frames keyed directly on the metarig are the baseline.
rig_frames = min(frames, 100)
bpy.ops.object.armature_human_metarig_add()
bpy.ops.pose.rigify_generate()
generated = bpy.context.active_object
generated_map = character.bone_map_of(generated)
first = Generator.load().generate("walk", frames=rig_frames, seed=0)[0]
started = time.perf_counter()
operations.run_steps(character.key_on_character(generated, first, generated_map, 1, "walk (PoseGen)"))
generated_s = time.perf_counter() - started
started = time.perf_counter()
operations.run_steps(character.key_on_character(metarig, first, bone_map, 1, "walk (PoseGen)"))
metarig_short_s = time.perf_counter() - started
# The same with a body the rig deforms: a subdivided sphere (130k vertices) on an armature modifier.
bpy.ops.mesh.primitive_uv_sphere_add(segments=256, ring_count=128, radius=0.3, location=(0.0, 0.0, 1.0))
body = bpy.context.active_object
body.modifiers.new("Subdivision", "SUBSURF").levels = 1
body.modifiers.new("Armature", "ARMATURE").object = generated
body.vertex_groups.new(name="DEF-spine.001").add(list(range(len(body.data.vertices))), 1.0, "REPLACE")
started = time.perf_counter()
operations.run_steps(character.key_on_character(generated, first, generated_map, 1, "walk (PoseGen)"))
generated_body_s = time.perf_counter() - started
print("RESULT" + json.dumps({"frames": frames, "bulk_s": bulk, "keyframe_insert_s": insert,
                             "first_click_s": first_click, "click_s": min(clicks), "retarget_s": min(retargets),
                             "metarig_bones": len(metarig.data.bones), "rig_frames": rig_frames,
                             "generated_bones": len(generated.data.bones), "generated_s": generated_s,
                             "metarig_short_s": metarig_short_s, "generated_body_s": generated_body_s}))
