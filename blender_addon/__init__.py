"""PoseGen for Blender: generate human motion from an action label onto a 24-bone rig.

A Blender 4.2+ extension (blender_manifest.toml) that also loads as a legacy add-on (bl_info)
in Blender 3.4 and later. It carries posegen_core, the exporters, the default model and
trimesh in lib/ (the built zip), so it needs no torch and no pip. All math and file formats
live in posegen_core and exporters; this file is the UI.
"""
from __future__ import annotations

import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
# Installed: the packages ride along in lib/. From a checkout: the repository root.
_LIB = os.path.join(_HERE, "lib") if os.path.isdir(os.path.join(_HERE, "lib")) else os.path.dirname(_HERE)
if _LIB not in sys.path:
    sys.path.insert(0, _LIB)
if __name__ == "posegen":
    # Loaded as a legacy add-on (Blender < 4.2) this package is itself named `posegen`, so it
    # shadows the namespace the exporters live in: let lib/posegen serve as part of it.
    __path__.append(os.path.join(_LIB, "posegen"))  # noqa: F821  (__path__ is set for packages)

bl_info = {
    "name": "PoseGen",
    "author": "PoseGen",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D View > Sidebar > PoseGen",
    "description": "Generate human motion from an action label (GCN + initial pose generator VAE, numpy runtime)",
    "category": "Animation",
}

import bpy  # noqa: E402
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, IntProperty, PointerProperty, StringProperty  # noqa: E402

from . import operations  # noqa: E402

# Blender keeps only references to dynamic enum strings: hold the lists here.
_ITEMS: dict[str, list] = {}


def _action_items(self, context):
    if "actions" not in _ITEMS:
        _ITEMS["actions"] = [(a, a, "") for a in operations.generator().actions]
    return _ITEMS["actions"]


def _style_items(self, context):
    if "styles" not in _ITEMS:
        _ITEMS["styles"] = [("ANY", "any style", "")] + [(s, s, "") for s in operations.generator().styles]
    return _ITEMS["styles"]


class POSEGEN_PG_segment(bpy.types.PropertyGroup):
    action: EnumProperty(name="Action", items=_action_items)
    frames: IntProperty(name="Frames", default=60, min=1, max=10_000)


class POSEGEN_PG_settings(bpy.types.PropertyGroup):
    action: EnumProperty(name="Action", items=_action_items)
    style: EnumProperty(name="Style", items=_style_items)
    frames: IntProperty(name="Frames", default=60, min=1, max=10_000)
    fps: IntProperty(name="FPS", default=0, min=0, max=240, description="Scene frame rate (0: the model's own)")
    count: IntProperty(name="Count", default=1, min=1, max=64)
    seed: IntProperty(name="Seed", default=0, min=0)
    on_selected: BoolProperty(name="On selected rig", default=False,
                              description="Add the motion as a new action on the selected PoseGen rig")
    body: BoolProperty(name="Body mesh", default=False, description="Add the skinned capsule body to new rigs")
    to_action: EnumProperty(name="To", items=_action_items)
    steps: IntProperty(name="Steps", default=5, min=2, max=32)
    segments: CollectionProperty(type=POSEGEN_PG_segment)
    segment_index: IntProperty()


def _settings(context):
    return context.scene.posegen


class _PoseGenOperator(bpy.types.Operator):
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context, s):
        raise NotImplementedError

    def execute(self, context):
        try:
            message = self.run(context, _settings(context))
        except operations.USER_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        if message:
            self.report({"INFO"}, message)
        return {"FINISHED"}


class POSEGEN_OT_generate(_PoseGenOperator):
    """Generate motions of the chosen action: new rigs side by side, or a new action on the selected rig"""
    bl_idname = "posegen.generate"
    bl_label = "Generate"

    def run(self, context, s):
        style = None if s.style == "ANY" else s.style
        return operations.generate(context, s.action, style, s.frames, s.count, s.seed, s.fps,
                                   on_rig=context.active_object if s.on_selected else None, body=s.body)


class POSEGEN_OT_interpolate(_PoseGenOperator):
    """Latent interpolation from one action to another, one rig per step"""
    bl_idname = "posegen.interpolate"
    bl_label = "Interpolate"

    def run(self, context, s):
        style = None if s.style == "ANY" else s.style
        return operations.interpolate(context, s.action, s.to_action, s.steps, s.frames, s.seed, style, s.fps, s.body)


class POSEGEN_OT_timeline(_PoseGenOperator):
    """One motion that plays the listed actions in turn"""
    bl_idname = "posegen.timeline"
    bl_label = "Generate timeline"

    def run(self, context, s):
        style = None if s.style == "ANY" else s.style
        segments = [(seg.action, seg.frames) for seg in s.segments]
        return operations.timeline(context, segments, s.seed, style, s.fps, s.body)


class POSEGEN_OT_segment_add(bpy.types.Operator):
    """Add an action to the timeline"""
    bl_idname = "posegen.segment_add"
    bl_label = "Add segment"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s = _settings(context)
        seg = s.segments.add()
        seg.action, seg.frames = s.action, s.frames
        s.segment_index = len(s.segments) - 1
        return {"FINISHED"}


class POSEGEN_OT_segment_remove(bpy.types.Operator):
    """Remove the selected timeline segment"""
    bl_idname = "posegen.segment_remove"
    bl_label = "Remove segment"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s = _settings(context)
        if 0 <= s.segment_index < len(s.segments):
            s.segments.remove(s.segment_index)
            s.segment_index = max(0, s.segment_index - 1)
        return {"FINISHED"}


class POSEGEN_OT_export(bpy.types.Operator):
    """Export the selected PoseGen rig's motion as BVH or GLB"""
    bl_idname = "posegen.export"
    bl_label = "Export"
    bl_options = {"REGISTER"}

    filepath: StringProperty(subtype="FILE_PATH")
    format: EnumProperty(name="Format", items=[("BVH", "BVH", ""), ("GLB", "GLB", "")])
    body: BoolProperty(name="Body mesh (GLB)", default=True)

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = bpy.path.ensure_ext(bpy.path.abspath("//posegen"), "." + self.format.lower())
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            path = operations.export(context.active_object, self.filepath, self.format.lower(), self.body)
        except operations.USER_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"wrote {path}")
        return {"FINISHED"}


class POSEGEN_UL_segments(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "action", text="")
        row.prop(item, "frames", text="")


class POSEGEN_PT_panel(bpy.types.Panel):
    bl_label = "PoseGen"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "PoseGen"

    def draw(self, context):
        s = _settings(context)
        col = self.layout.column()
        for name in ("action", "style", "frames", "fps", "count", "seed", "on_selected", "body"):
            col.prop(s, name)
        col.operator(POSEGEN_OT_generate.bl_idname, icon="ARMATURE_DATA")
        box = self.layout.box()
        box.label(text="Interpolate")
        box.prop(s, "to_action")
        box.prop(s, "steps")
        box.operator(POSEGEN_OT_interpolate.bl_idname)
        box = self.layout.box()
        box.label(text="Timeline")
        row = box.row()
        row.template_list("POSEGEN_UL_segments", "", s, "segments", s, "segment_index", rows=3)
        side = row.column(align=True)
        side.operator(POSEGEN_OT_segment_add.bl_idname, text="", icon="ADD")
        side.operator(POSEGEN_OT_segment_remove.bl_idname, text="", icon="REMOVE")
        box.operator(POSEGEN_OT_timeline.bl_idname)
        box = self.layout.box()
        box.label(text="Export selected rig")
        row = box.row()
        row.operator(POSEGEN_OT_export.bl_idname, text="BVH").format = "BVH"
        row.operator(POSEGEN_OT_export.bl_idname, text="GLB").format = "GLB"


CLASSES = (POSEGEN_PG_segment, POSEGEN_PG_settings, POSEGEN_OT_generate, POSEGEN_OT_interpolate,
           POSEGEN_OT_timeline, POSEGEN_OT_segment_add, POSEGEN_OT_segment_remove, POSEGEN_OT_export,
           POSEGEN_UL_segments, POSEGEN_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.posegen = PointerProperty(type=POSEGEN_PG_settings)


def unregister():
    del bpy.types.Scene.posegen
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
