"""The panel's Generate as a user clicks it, in Blender's GUI (Debian's 3.4.1 under Xvfb,
events simulated): it runs modal, a rig per tick; Esc part-way leaves the scene as it was;
run again it finishes, and the redo panel holds its settings. Then Motion file on character
onto Rigify's generated rig the same way (modal, Esc part-way changes nothing, run again it
keys the file). Reports JSON for tests/test_blender_addon.py.

xvfb-run blender --factory-startup --enable-event-simulate EMPTY.blend -P blender_modal_check.py -- ZIP OUT_DIR
"""
import json
import os
import sys

import bpy

zip_path, out = sys.argv[sys.argv.index("--") + 1:][:2]
MOTION_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "wild", "fair_jumping_excerpt.bvh")
report: dict = {"rigs_seen": []}
COUNT = 6


def rigs():
    return [o for o in bpy.data.objects if "posegen_rig" in o.keys()]


def view3d():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    return window, area, next(r for r in area.regions if r.type == "WINDOW")


def invoke_generate():
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        return sorted(bpy.ops.posegen.generate("INVOKE_DEFAULT"))


def setup():
    bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
    bpy.ops.preferences.addon_enable(module="posegen")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_end = 24, 1.0, 100
    s = scene.posegen
    s.count, s.frames, s.body, s.seed, s.fps_mode = COUNT, 200, True, 1, "MODEL"
    report["objects_before"] = len(bpy.data.objects)
    report["actions_before"] = len(bpy.data.actions)
    report["invoke"] = invoke_generate()
    return wait_then_cancel


def wait_then_cancel():
    """Once the first rigs stand (and before the last), press Esc."""
    report["rigs_seen"].append(len(rigs()))
    if len(rigs()) < 2:
        return 0.01
    report["rigs_at_cancel"] = len(rigs())
    bpy.context.window_manager.windows[0].event_simulate(type="ESC", value="PRESS")
    return after_cancel


def after_cancel():
    scene = bpy.context.scene
    report["after_cancel"] = {"rigs": len(rigs()), "objects": len(bpy.data.objects), "actions": len(bpy.data.actions),
                              "fps": scene.render.fps / scene.render.fps_base, "frame_end": scene.frame_end}
    report["invoke_again"] = invoke_generate()
    return wait_for_finish


def wait_for_finish():
    """The finished operator lands on the window manager's redo stack."""
    operators = bpy.context.window_manager.operators
    last = operators[-1] if len(operators) else None
    if last is None or last.bl_idname != "POSEGEN_OT_generate":
        return 0.02
    scene = bpy.context.scene
    report["finished"] = {"rigs": len(rigs()), "fps": scene.render.fps / scene.render.fps_base, "frame_end": scene.frame_end,
                          "redo": {name: getattr(last.properties, name) for name in ("seed", "frames", "count", "foot_lock")}
                          if last else None}
    return start_motion_file


def character():
    return bpy.data.objects.get("rig")


def invoke_motion_file():
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region, active_object=character()):
        return sorted(bpy.ops.posegen.motion_file_on_character("INVOKE_DEFAULT"))


def start_motion_file():
    """A motion file onto Rigify's generated rig, which is solved frame by frame: modal too."""
    bpy.ops.preferences.addon_enable(module="rigify")
    bpy.ops.object.armature_human_metarig_add()
    bpy.ops.pose.rigify_generate()
    rig = character()
    bpy.context.view_layer.objects.active = rig
    report["file_actions_before"] = len(bpy.data.actions)
    bpy.context.scene.posegen.motion_file = MOTION_FILE
    report["file_invoke"] = invoke_motion_file()
    return wait_then_cancel_file


def wait_then_cancel_file():
    if character().pose.bones["thigh_fk.L"].rotation_quaternion[0] > 0.999999:  # not solving yet
        return 0.01
    bpy.context.window_manager.windows[0].event_simulate(type="ESC", value="PRESS")
    return after_cancel_file


def after_cancel_file():
    rig = character()
    report["file_after_cancel"] = {"actions_added": len(bpy.data.actions) - report["file_actions_before"],
                                   "action": rig.animation_data.action.name if rig.animation_data and rig.animation_data.action else None,
                                   "thigh_rotation": list(rig.pose.bones["thigh_fk.L"].rotation_quaternion)}
    report["file_invoke_again"] = invoke_motion_file()
    return wait_for_file


def wait_for_file():
    rig = character()
    action = rig.animation_data.action if rig.animation_data else None
    if action is None:
        return 0.02
    report["file_finished"] = {"action": action.name, "frame_range": list(action.frame_range)}
    print("REPORT" + json.dumps(report), flush=True)
    bpy.ops.wm.quit_blender()
    return None


def run(fn):
    """A timer for fn: it returns seconds to be called again, or the next step."""
    def tick():
        nxt = fn()
        if callable(nxt):
            bpy.app.timers.register(run(nxt), first_interval=0.01)
            return None
        return nxt
    return tick


bpy.app.timers.register(run(setup), first_interval=1.0)
