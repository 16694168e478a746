"""Retarget generated motion onto characters in bpy 5.0.1 through the installed add-on: Rigify's
human metarig, and a Mixamo-named armature as an FBX import leaves it (centimetre bones, the
object scaled 0.01 and turned 90 degrees about X, an A-pose, bone rolls all over). Then a
standing action on each (the feet on the floor), the Mixamo-named one turned about each axis
and under a turned empty, and one whose bones are in every rotation mode with its own action
keyed in them (kept playable). Reports JSON (tests/test_blender_addon.py asserts on it).

python blender_character_check.py ZIP OUT_DIR   (bpy 5.0.1; BLENDER_USER_RESOURCES should point at a temp folder)
blender -b --factory-startup -P blender_character_check.py -- LEGACY_ZIP OUT_DIR   (Debian's Blender 3.4.1;
    BLENDER_USER_SCRIPTS and BLENDER_USER_CONFIG should point at temp folders)
"""
import json
import math
import os
import sys
import time

import bpy
import numpy as np
from mathutils import Matrix

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the shared install step beside this script
from blender_install import install_addon  # noqa: E402

addon, zip_path, out = install_addon()
from posegen_core.geometry.kinematics import rest_joint_positions  # noqa: E402  (the add-on put its packages on sys.path)
from posegen_core.geometry.skeleton import JOINT_NAMES, PARENTS  # noqa: E402

scene = bpy.context.scene
s = scene.posegen
report = {}


def try_op(op, **kwargs):
    try:
        return "FINISHED" in op(**kwargs), ""
    except RuntimeError as e:
        return False, str(e)


def select(obj):
    for o in scene.objects:
        o.select_set(o == obj)
    bpy.context.view_layer.objects.active = obj


def posed(obj, frames):
    """World head and tail of every bone at each frame."""
    heads, tails = [], []
    for f in frames:
        scene.frame_set(f)
        heads.append([list(obj.matrix_world @ b.head) for b in obj.pose.bones])
        tails.append([list(obj.matrix_world @ b.tail) for b in obj.pose.bones])
    return heads, tails


def character_report(obj):
    skeleton = addon.character.skeleton_of(obj)
    heads, tails = posed(obj, range(scene.frame_start, scene.frame_start + 40))
    return {"bone_map": {p.joint: p.bone for p in obj.posegen_bones if p.bone}, "pose_bones": [b.name for b in obj.pose.bones],
            "heads": heads, "tails": tails, "matrix_world": [list(r) for r in obj.matrix_world],
            "skeleton": {"names": list(skeleton.names), "parents": skeleton.parents.tolist(), "heads": skeleton.heads.tolist(),
                         "tails": skeleton.tails.tolist(), "rest": skeleton.rest.tolist()},
            "action": obj.animation_data.action.name if obj.animation_data and obj.animation_data.action else None}


s.action, s.frames, s.seed, s.fps_mode, s.foot_lock = "walk", 40, 3, "MODEL", False

# Rigify's human metarig.
bpy.ops.preferences.addon_enable(module="rigify")
bpy.ops.object.armature_human_metarig_add()
metarig = bpy.context.active_object
select(metarig)
report["metarig_bones"] = len(metarig.data.bones)
report["rigify_detect"] = try_op(bpy.ops.posegen.detect_bone_map)
report["rigify_generate"] = try_op(bpy.ops.posegen.generate_on_character)
report["rigify"] = character_report(metarig)
# The keyed metarig through Blender's own glTF and BVH exporters (PoseGen reads both back).
bpy.ops.export_scene.gltf(filepath=os.path.join(out, "metarig.glb"), export_format="GLB", use_selection=True)
bpy.ops.export_anim.bvh(filepath=os.path.join(out, "metarig.bvh"), frame_start=scene.frame_start,
                        frame_end=scene.frame_start + 39)
s.action = "run"  # a second action on the same character: the walk stays on a muted NLA track
report["rigify_second"] = try_op(bpy.ops.posegen.generate_on_character)
report["nla"] = [[t.name, t.mute, [st.action.name for st in t.strips]] for t in metarig.animation_data.nla_tracks]
s.action = "walk"
metarig_name = metarig.name

# The rig Rigify generates from a fresh metarig (one never posed: Rigify reads some bones of a
# posed metarig as they stand): keyed on its FK controls, limbs switched to FK.
bpy.ops.object.armature_human_metarig_add()
bpy.ops.pose.rigify_generate()
generated = bpy.context.active_object
generated_name = generated.name
# A body the rig deforms (an armature modifier): left out of the solve's evaluations, then back.
bpy.ops.mesh.primitive_uv_sphere_add(radius=0.3, location=(0.0, 0.0, 1.0))
body = bpy.context.active_object
body.modifiers.new("Armature", "ARMATURE").object = generated
body.vertex_groups.new(name="DEF-spine.001").add(list(range(len(body.data.vertices))), 1.0, "REPLACE")
select(generated)
report["rigify_generated_detect"] = try_op(bpy.ops.posegen.detect_bone_map)
# Cancelled after the controls are solved and before they are keyed (as Esc closes the modal
# operator's steps): nothing changed. Then cancelled part-way through the frame-by-frame solve
# (the fallback where the rig's mechanism is not modelled), after 5 of 40 frames.
steps = addon.operations.generate_on_character_steps(bpy.context, generated, addon.operations.pipeline.Request.make(
    action="walk", frames=40, seed=3, foot_lock=False))
actions_before = len(bpy.data.actions)
report["rigify_cancel_progress"] = [next(steps)]
steps.close()
solve_from_mechanism = addon.character._solve_from_mechanism
addon.character._solve_from_mechanism = lambda *args: "not modelled (the test)"
steps = addon.operations.generate_on_character_steps(bpy.context, generated, addon.operations.pipeline.Request.make(
    action="walk", frames=40, seed=3, foot_lock=False))
report["rigify_cancel_stepped_progress"] = [next(steps) for _ in range(5)]
steps.close()
addon.character._solve_from_mechanism = solve_from_mechanism
animation = generated.animation_data
report["rigify_cancelled"] = {"actions_added": len(bpy.data.actions) - actions_before,
                              "action": animation.action.name if animation and animation.action else None,
                              "ik_fk": generated.pose.bones["thigh_parent.L"]["IK_FK"],
                              "shoulder_mode": generated.pose.bones["shoulder.L"].rotation_mode,
                              "thigh_rotation": list(generated.pose.bones["thigh_fk.L"].rotation_quaternion),
                              "body_deformed": body.modifiers["Armature"].show_viewport}
started = time.perf_counter()
report["rigify_generated_generate"] = try_op(bpy.ops.posegen.generate_on_character)
report["rigify_generated_seconds"] = time.perf_counter() - started
report["rigify_generated"] = character_report(generated)
report["rigify_generated"]["switches"] = {n: generated.pose.bones[n]["IK_FK"] for n in ("thigh_parent.L", "upper_arm_parent.R")}
report["rigify_generated"]["body_deformed"] = body.modifiers["Armature"].show_viewport
report["rigify_generated"]["control_solve"] = generated.animation_data.action.get("posegen_control_solve")

# A Mixamo-named character as an FBX import leaves it.
# The generator's own proportions (so the walk can land joint on joint), in centimetres, Y-up.
bind = rest_joint_positions(addon.operations.generator().rest_offsets) * 100.0
mixamo = {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head"}
for side, tag in (("left", "Left"), ("right", "Right")):
    mixamo.update({f"{side}_hip": f"{tag}UpLeg", f"{side}_knee": f"{tag}Leg", f"{side}_ankle": f"{tag}Foot",
                   f"{side}_foot": f"{tag}ToeBase", f"{side}_collar": f"{tag}Shoulder", f"{side}_shoulder": f"{tag}Arm",
                   f"{side}_elbow": f"{tag}ForeArm", f"{side}_wrist": f"{tag}Hand", f"{side}_hand": f"{tag}HandMiddle1"})
for side, sign in (("left", 1.0), ("right", -1.0)):  # arms 45 degrees down: an A-pose
    shoulder = bind[JOINT_NAMES.index(f"{side}_shoulder")].copy()
    c, s_ = math.cos(math.radians(45)), math.sin(math.radians(45))
    for part in ("elbow", "wrist", "hand"):
        j = JOINT_NAMES.index(f"{side}_{part}")
        d = bind[j] - shoulder
        bind[j] = shoulder + np.array([c * d[0] + sign * s_ * d[1], -sign * s_ * d[0] + c * d[1], d[2]])
FBX_TURN = Matrix.Rotation(math.radians(90), 4, "X") @ Matrix.Scale(0.01, 4)


def mixamo_character(name, matrix_world=FBX_TURN):
    """The Mixamo-named armature (the same bones and rolls each time), its object placed by matrix_world."""
    arm_data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm_data)
    scene.collection.objects.link(obj)
    select(obj)
    bpy.ops.object.mode_set(mode="EDIT")
    edit = {}
    rng = np.random.default_rng(7)
    for j, joint in enumerate(JOINT_NAMES):
        b = arm_data.edit_bones.new(f"mixamorig:{mixamo[joint]}")
        children = [c for c in range(24) if PARENTS[c] == j]
        main = {0: 3, 9: 12}.get(j, children[0] if children else None)
        head = bind[j]
        tail = bind[main] if main is not None else head + 0.5 * (head - bind[PARENTS[j]])
        b.head, b.tail = (float(head[0]), float(head[1]), float(head[2])), (float(tail[0]), float(tail[1]), float(tail[2]))
        b.roll = float(rng.uniform(-math.pi, math.pi))
        if j:
            b.parent = edit[PARENTS[j]]
        edit[j] = b
    bpy.ops.object.mode_set(mode="OBJECT")
    obj.matrix_world = matrix_world
    return obj


character = mixamo_character("Mixamo character")
report["mixamo_generate"] = try_op(bpy.ops.posegen.generate_on_character)  # no Detect first: detected on the way
report["mixamo"] = character_report(character)
# As a Mixamo character usually reaches a glTF: through Blender's exporter, the object's turn
# and scale on the armature's node.
bpy.ops.export_scene.gltf(filepath=os.path.join(out, "mixamo_blender.glb"), export_format="GLB", use_selection=True)
# The character's animation through PoseGen's writers, read from Blender's evaluated bones.
report["mixamo_export_bvh"] = try_op(bpy.ops.posegen.export_bvh, filepath=os.path.join(out, "mixamo.bvh"), units="cm",
                                     naming="mixamo")
report["mixamo_export_glb"] = try_op(bpy.ops.posegen.export_glb, filepath=os.path.join(out, "mixamo.glb"), body=False)
report["mixamo_export_vrma"] = try_op(bpy.ops.posegen.export_vrma, filepath=os.path.join(out, "mixamo.vrma"))
report["mixamo_export_guides"] = try_op(bpy.ops.posegen.export_guides, filepath=os.path.join(out, "mixamo_guides"),
                                        camera="fixed", width=128, height=192)

# An armature whose bone names no map knows, mapped entirely by hand through the panel's
# operators: Detect says what to do in the panel, Map by hand gives the rows, each row is given
# its bone, and Generate on character animates it like the Mixamo-named one.
unknown = mixamo_character("Unknown names")
for j, joint in enumerate(JOINT_NAMES):
    unknown.data.bones[f"mixamorig:{mixamo[joint]}"].name = f"b{j:02d}"
report["unknown_detect"] = try_op(bpy.ops.posegen.detect_bone_map)
report["unknown_start"] = try_op(bpy.ops.posegen.start_bone_map)
report["unknown_rows"] = [p.joint for p in unknown.posegen_bones]
for pair in unknown.posegen_bones:
    pair.bone = f"b{JOINT_NAMES.index(pair.joint):02d}"
report["unknown_generate"] = try_op(bpy.ops.posegen.generate_on_character)
frames = range(scene.frame_start, scene.frame_start + 20)
report["unknown_heads"] = posed(unknown, frames)[0]
known = mixamo_character("Known names")  # the same armature with the names Detect knows
report["known_generate"] = try_op(bpy.ops.posegen.generate_on_character)
report["known_heads"] = posed(known, frames)[0]
# Timeline on character (the Character box's Timeline button): walk then run keyed on it.
timeline_character = mixamo_character("Mixamo timeline")
settings = scene.posegen
settings.segments.clear()
for action, count in (("walk", 30), ("run", 30)):
    seg = settings.segments.add()
    seg.action, seg.frames = action, count
report["character_timeline"] = try_op(bpy.ops.posegen.generate_on_character, timeline=True)
action = timeline_character.animation_data.action
report["character_timeline_action"] = action.name if action else None
hips = timeline_character.pose.bones["mixamorig:Hips"]
report["character_timeline_hips"] = []
for f in range(scene.frame_start, scene.frame_start + 60):
    scene.frame_set(f)
    report["character_timeline_hips"].append(list(timeline_character.matrix_world @ hips.head))
select(character)

# A wrong edit of the map names the problem and changes nothing; the map is saved with the file.
actions_before = len(bpy.data.actions)
character.posegen_bones[JOINT_NAMES.index("left_knee")].bone = "mixamorig:LeftUpLeg"
report["bad_map"] = try_op(bpy.ops.posegen.generate_on_character)
report["actions_unchanged"] = len(bpy.data.actions) == actions_before
saved = os.path.join(out, "characters.blend")
bpy.ops.wm.save_as_mainfile(filepath=saved, check_existing=False)
bpy.ops.wm.open_mainfile(filepath=saved)
report["map_after_reload"] = {p.joint: p.bone for p in bpy.data.objects[metarig_name].posegen_bones if p.bone}
report["fps"] = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
report["frame_start"] = bpy.context.scene.frame_start

# Motion capture from a file onto the character: CMU's walk (a BVH from the wild, 120 fps, which
# the scene takes on), then a file that is not a motion (refused, nothing changed).
scene = bpy.context.scene
character = bpy.data.objects["Mixamo character"]
select(character)
scene.posegen.fps_mode = "MODEL"
bpy.ops.posegen.detect_bone_map()  # the map edited wrong above, detected again
wild = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "wild")
# Through File > Import's operator, which hands the file to Motion file on character.
report["file_on_character"] = try_op(bpy.ops.posegen.import_motion_file,
                                     filepath=os.path.join(wild, "cmu_07_01_walk_excerpt.bvh"))
heads, tails = posed(character, range(scene.frame_start, scene.frame_start + 25))
report["file_character"] = {"heads": heads, "tails": tails, "pose_bones": [b.name for b in character.pose.bones],
                            "bone_map": {p.joint: p.bone for p in character.posegen_bones if p.bone},
                            "fps": scene.render.fps / scene.render.fps_base, "action": character.animation_data.action.name}
actions_before = len(bpy.data.actions)
report["bad_file_on_character"] = try_op(bpy.ops.posegen.motion_file_on_character, motion_file=os.path.join(wild, "SOURCE.md"))
report["no_file_on_character"] = try_op(bpy.ops.posegen.motion_file_on_character, motion_file="")
report["bad_file_unchanged"] = (len(bpy.data.actions) == actions_before
                                and character.animation_data.action.name == report["file_character"]["action"])
# On the floor, turned any way, the animator's own keys intact (issue 24). A standing action on
# each character: its feet stay where they stand at rest.
s = scene.posegen
s.fps_mode, s.foot_lock, s.seed, s.frames = "MODEL", False, 3, 40
s.action = "wave-right-hand"
bpy.ops.object.armature_human_metarig_add()
standing = {"rigify": bpy.context.active_object, "rigify_generated": bpy.data.objects[generated_name],
            "mixamo": mixamo_character("Mixamo standing")}
for which, obj in standing.items():
    select(obj)
    report[f"{which}_standing_generate"] = try_op(bpy.ops.posegen.generate_on_character)
    report[f"{which}_standing"] = character_report(obj)
    if which == "rigify_generated":
        report["rigify_generated_modes"] = {n: obj.pose.bones[n].rotation_mode for n in ("shoulder.L", "thigh_fk.L", "torso")}
# The same walk on the same characters with their objects turned about Z, X and Y, and under a
# turned, scaled empty: the bones point as the unturned character's, turned.
s.action = "walk"
turns = {"z": Matrix.Rotation(math.radians(90), 4, "Z"), "x": Matrix.Rotation(math.radians(90), 4, "X"),
         "y": Matrix.Rotation(math.radians(90), 4, "Y")}
report["turned"] = {}
for which, turn in turns.items():
    obj = mixamo_character(f"Mixamo turned {which}", turn @ FBX_TURN)
    report["turned"][f"mixamo_{which}"] = [try_op(bpy.ops.posegen.generate_on_character), character_report(obj),
                                           [list(r) for r in turn]]
empty = bpy.data.objects.new("Turned parent", None)
scene.collection.objects.link(empty)
empty.matrix_world = Matrix.Translation((1.0, 2.0, 0.5)) @ Matrix.Rotation(1.2, 4, (0.3, -0.5, 0.8)) @ Matrix.Scale(2.0, 4)
obj = mixamo_character("Mixamo parented", FBX_TURN)
obj.parent = empty  # matrix_parent_inverse stays the identity: the world matrix is the empty's times FBX_TURN
bpy.context.view_layer.update()
report["turned"]["mixamo_parented"] = [try_op(bpy.ops.posegen.generate_on_character), character_report(obj),
                                       [list(r) for r in empty.matrix_world]]
obj = mixamo_character("Mixamo unturned")
report["turned_base_mixamo"] = [try_op(bpy.ops.posegen.generate_on_character), character_report(obj)]
bpy.ops.object.armature_human_metarig_add()
obj = bpy.context.active_object
report["turned_base_rigify"] = [try_op(bpy.ops.posegen.generate_on_character), character_report(obj)]
bpy.ops.object.armature_human_metarig_add()
obj = bpy.context.active_object
obj.matrix_world = turns["z"]
report["turned"]["rigify_z"] = [try_op(bpy.ops.posegen.generate_on_character), character_report(obj),
                                [list(r) for r in turns["z"]]]

# A curve in the scene as the path of a character that stands elsewhere, turned and scaled (an
# FBX armature, its object turned 90 degrees about Z, 1.6x, moved): its hips walk the curve
# where Blender draws it, and the curve's length at the character's own stride.
curve_data = bpy.data.curves.new("Character path", "CURVE")
curve_data.dimensions = "3D"
spline = curve_data.splines.new("POLY")
spline.points.add(2)
for point, co in zip(spline.points, [(0.0, 0.0, 0.0, 1.0), (0.0, 3.0, 0.0, 1.0), (3.0, 3.0, 0.0, 1.0)]):
    point.co = co
path_curve = bpy.data.objects.new("Character path", curve_data)
scene.collection.objects.link(path_curve)
path_curve.location = (1.0, -1.0, 0.0)
walker = mixamo_character("Mixamo on a path", Matrix.Translation((-2.0, 4.0, 0.0)) @ Matrix.Rotation(math.radians(90), 4, "Z")
                          @ Matrix.Scale(1.6, 4) @ FBX_TURN)
s.action, s.path_curve, s.seconds = "walk", path_curve, 0.0
report["path_character"] = try_op(bpy.ops.posegen.generate_on_character)
first, last = (int(round(f)) for f in walker.animation_data.action.frame_range)
report["path_character_hips"] = []
for f in range(first, last + 1):
    scene.frame_set(f)
    report["path_character_hips"].append(list(walker.matrix_world @ walker.pose.bones["mixamorig:Hips"].head))
s.path_curve = None
# The same placed character: Start from current pose at frame 20 of that walk begins a run in
# exactly that pose, where it stands; then two of the run's keys filled between.
scene.frame_set(first + 20)
report["character_pose_at_20"] = posed(walker, [first + 20])[0][0]
select(walker)
s.from_current, s.action = True, "run"
report["character_from_current"] = try_op(bpy.ops.posegen.generate_on_character)
s.from_current = False
report["character_from_current_first"] = posed(walker, [scene.frame_start])[0][0]
first, last = (int(round(f)) for f in walker.animation_data.action.frame_range)
for fc in addon.rig.rig_fcurves(walker)[1]:
    for kp in reversed([kp for kp in fc.keyframe_points if first + 10 < kp.co[0] < first + 30]):
        fc.keyframe_points.remove(kp)
report["character_fill_before"] = posed(walker, [first + 10, first + 30])[0]
scene.frame_set(first + 20)
report["character_fill"] = try_op(bpy.ops.posegen.fill_between_keys, foot_lock=False)
report["character_fill_frames"] = posed(walker, range(first + 10, first + 31))[0]
s.action = "walk"

# An animator's own action, keyed in Euler (and axis-angle, and quaternion on one bone) on
# every bone, then Generate on character: the bones keep their rotation modes, the walk is
# keyed in them, and the earlier action, unmuted on its NLA track, plays as it did.
MODES = ("XYZ", "ZXY", "YXZ", "XZY", "AXIS_ANGLE", "YZX", "QUATERNION", "ZYX")
animator = mixamo_character("Mixamo animator")
for i, pb in enumerate(animator.pose.bones):
    pb.rotation_mode = MODES[i % len(MODES)]
first = scene.frame_start
for k, frame in enumerate((first, first + 13, first + 27, first + 39)):
    for i, pb in enumerate(animator.pose.bones):
        angles = [0.0, 0.0, 0.0] if k in (0, 3) and i % 3 else [0.4 * math.sin(i + k), 0.9 * math.cos(2 * i + k), 0.6 * k - 0.8]
        if pb.rotation_mode == "QUATERNION":
            pb.rotation_quaternion = Matrix.Rotation(angles[1], 3, "Y").to_quaternion()
        elif pb.rotation_mode == "AXIS_ANGLE":
            pb.rotation_axis_angle = (angles[2], 0.6, 0.0, 0.8)
        else:
            pb.rotation_euler = angles
        pb.keyframe_insert({"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(
            pb.rotation_mode, "rotation_euler"), frame=frame)
    animator.pose.bones["mixamorig:Hips"].location = (0.0, 5.0 * k, -3.0 * k)
    animator.pose.bones["mixamorig:Hips"].keyframe_insert("location", frame=frame)
modes_before = {pb.name: pb.rotation_mode for pb in animator.pose.bones}
own_before = posed(animator, range(first, first + 40))
select(animator)
report["animator_generate"] = try_op(bpy.ops.posegen.generate_on_character)
report["animator"] = character_report(animator)
report["animator_modes_kept"] = modes_before == {pb.name: pb.rotation_mode for pb in animator.pose.bones}
report["animator_modes"] = sorted(set(modes_before.values()))
ad = animator.animation_data
ad.action = None
(track,) = ad.nla_tracks
track.mute = False
own_after = posed(animator, range(first, first + 40))
report["animator_own_action"] = {"track": track.name, "before": own_before, "after": own_after}
print("REPORT" + json.dumps(report))
