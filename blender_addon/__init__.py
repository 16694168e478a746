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
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty  # noqa: E402
from bpy_extras.io_utils import ExportHelper, ImportHelper  # noqa: E402
from posegen.exporters.guides import presets as guide_presets  # noqa: E402

import posegen.options as options  # noqa: E402

from . import fbx_io, operations, props  # noqa: E402

# Blender keeps only references to dynamic enum strings: hold the lists here.
_ITEMS: dict[str, list] = {}


def _action_items(self, context):
    if "actions" not in _ITEMS:
        gen = operations.generator()
        clips = gen.card.get("training", {}).get("clips_per_action") or {}
        _ITEMS["actions"] = [(a, a, f"learned from {clips[a]} motion-capture takes" if a in clips else "")
                             for a in gen.actions]
    return _ITEMS["actions"]


def _style_items(self, context):
    if "styles" not in _ITEMS:
        _ITEMS["styles"] = [("ANY", "any style", "")] + [(s, s, "") for s in operations.generator().styles]
    return _ITEMS["styles"]


def _walk_index() -> int:
    """Dynamic enums take their default as an index: the bundled model's `walk`."""
    actions = operations.generator().actions
    return actions.index("walk") if "walk" in actions else 0


FPS_MODES = [("SCENE", "Scene's", "Keep the scene's frame rate; the motion is resampled to it"),
             ("MODEL", "Model's", "Set the scene to the model's own rate"),
             ("CUSTOM", "Custom", "Set the scene to the rate below")]


class POSEGEN_PG_bone_pair(bpy.types.PropertyGroup):
    """One row of a character's bone map: an SMPL joint and the armature's bone at its place."""
    joint: StringProperty(name="Joint")
    bone: StringProperty(name="Bone", description="The armature's bone at this SMPL joint (empty: none)")


class POSEGEN_PG_segment(bpy.types.PropertyGroup):
    action: EnumProperty(name="Action", items=_action_items, default=_walk_index())
    frames: IntProperty(name="Frames", default=60, min=1, max=options.MAX_FRAMES)


def _is_curve(self, obj) -> bool:
    return obj.type == "CURVE"


# The generation options the panel and the operators take from posegen.options (one declaration
# for the command line, the batch script and Blender); action and style are the model's enums
# below, the path a curve object in the scene.
PANEL_OPTIONS = tuple(o for o in options.GENERATE + options.TIMELINE if o.name not in ("action", "style", "path"))
PANEL_OPTIONS = tuple({o.name: o for o in PANEL_OPTIONS}.values())


class POSEGEN_PG_settings(bpy.types.PropertyGroup):
    action: EnumProperty(name="Action", items=_action_items, default=_walk_index())
    style: EnumProperty(name="Style", items=_style_items)
    fps_mode: EnumProperty(name="FPS", items=FPS_MODES, default="SCENE")
    fps: FloatProperty(name="Custom FPS", default=30.0, min=1.0, max=240.0, description="The scene rate to set")
    on_selected: BoolProperty(name="On selected rig", default=False,
                              description="Add the motion as a new action on the selected PoseGen rig (the current "
                                          "action is kept on a muted NLA track)")
    body: BoolProperty(name="Body mesh", default=False, description="Add the skinned capsule body to new rigs")
    key_every: IntProperty(name="Key every", default=1, min=1, max=30,
                           description="Key every Nth frame only (Bezier between), fewer keys to edit; the message "
                                       "says how far the bones then stray from every frame's pose")
    path_curve: PointerProperty(name="Path", type=bpy.types.Object, poll=_is_curve,
                                description="A curve in the scene to walk along (from its first point; the rigs are "
                                            "placed at the origin so that the curve's coordinates hold)")
    from_current: BoolProperty(name="Start from current pose", default=False,
                               description="Start in the selected rig's or character's pose at the current frame, where "
                                           "it stands")
    motion_file: StringProperty(name="Motion file", subtype="FILE_PATH",
                                description="A .bvh, .glb, .vrma or .npz to key on the selected character")
    to_action: EnumProperty(name="To", items=_action_items)
    steps: IntProperty(name="Steps", default=5, min=2, max=32)
    segments: CollectionProperty(type=POSEGEN_PG_segment)
    segment_index: IntProperty()


props.declare(POSEGEN_PG_settings, PANEL_OPTIONS)


def _settings(context):
    return context.scene.posegen


def _style(s) -> str | None:
    return None if s.style == "ANY" else s.style


def _fps(s) -> float | None:
    """The rate to set the scene to, or None to keep the scene's."""
    return {"SCENE": None, "MODEL": operations.generator().fps, "CUSTOM": s.fps}[s.fps_mode]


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


class _SteppedOperator(_PoseGenOperator):
    """An operator that builds rigs one at a time (operations.*_steps). Clicked in the UI it
    runs modal, a rig per timer tick, with progress on the cursor; Esc cancels and leaves the
    scene as it was. The redo panel (F9) and scripts run it through in execute. Its properties
    are the redo panel's; those in SHARED, left unset, come from the sidebar's settings."""
    SHARED: tuple[str, ...] = ()

    def make_steps(self, context, s):
        raise NotImplementedError

    def _steps(self, context):
        s = _settings(context)
        for name in self.SHARED:
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(s, name))
        return self.make_steps(context, s)

    def run(self, context, s):
        return operations.run_steps(self._steps(context))

    def invoke(self, context, event):
        if context.window is None:  # no event loop to tick (background, some scripts): run through
            return self.execute(context)
        self._running = self._steps(context)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.0, window=context.window)
        wm.progress_begin(0.0, 1.0)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _stop(self, context) -> None:
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()

    def modal(self, context, event):
        if event.type == "ESC":
            self._stop(context)
            self._running.close()  # rolls back what was built so far
            self.report({"WARNING"}, "cancelled: nothing was added")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}  # the scene must not change under the rigs being built
        try:
            done, total = next(self._running)
        except StopIteration as finished:
            self._stop(context)
            if finished.value:
                self.report({"INFO"}, finished.value)
            return {"FINISHED"}
        except operations.USER_ERRORS as e:
            self._stop(context)
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        context.window_manager.progress_update(done / total)
        return {"RUNNING_MODAL"}


class _SampledOperator(_SteppedOperator):
    """A stepped operator that samples the model: its options are the declared ones (posegen.options),
    the sidebar's unless set in the redo panel."""
    OPTIONS: tuple[options.Option, ...] = options.GENERATE

    def request(self, context, s, segments=()) -> operations.pipeline.Request:
        """The pipeline's request from this operator's options, the sidebar's action, style and
        path curve, and (Start from current pose) the selected armature's pose at the current frame."""
        wanted = {o.name for o in (options.TIMELINE if segments else options.GENERATE)}
        values = {k: v for k, v in props.values_of(self, self.OPTIONS, skip=("action", "style", "path")).items() if k in wanted}
        for name in ("from_pose", "to_pose"):
            if values.get(name):
                values[name] = bpy.path.abspath(values[name])
        values["style"] = _style(s)
        if not segments:
            values["action"] = s.action
        if s.path_curve is not None:
            values["path"] = operations.curve_waypoints(context, s.path_curve)
        if s.from_current:
            values["from_pose"] = operations.current_pose(context, context.active_object)
        return operations.pipeline.Request.make(segments=segments, **values)


def _sampled(cls, declared: tuple[options.Option, ...]):
    """Give a sampling operator the declared options as its properties, shared with the sidebar."""
    cls.OPTIONS = declared
    props.declare(cls, declared, skip=("action", "style", "path"))
    cls.SHARED = tuple(o.name for o in declared if o.name not in ("action", "style", "path"))
    return cls


class POSEGEN_OT_generate(_SampledOperator):
    """Generate motions of the chosen action: new rigs side by side, or a new action on the selected rig"""
    bl_idname = "posegen.generate"
    bl_label = "Generate"

    def make_steps(self, context, s):
        return operations.generate_steps(context, self.request(context, s), _fps(s),
                                         on_rig=context.active_object if s.on_selected else None, body=s.body,
                                         key_every=s.key_every)


_sampled(POSEGEN_OT_generate, options.GENERATE)


class POSEGEN_OT_detect_bone_map(_PoseGenOperator):
    """Map the 24 SMPL joints to the selected armature's bones from their names (Rigify, Mixamo,
    Unreal, ...); the map is kept on the armature and can be edited below"""
    bl_idname = "posegen.detect_bone_map"
    bl_label = "Detect bone map"

    def run(self, context, s):
        return operations.detect_bone_map(context.active_object)


class POSEGEN_OT_start_bone_map(_PoseGenOperator):
    """Start the selected armature's bone map by hand: one empty row per SMPL joint, each to be
    given the armature's bone at that joint (for skeletons whose names no map knows)"""
    bl_idname = "posegen.start_bone_map"
    bl_label = "Map by hand"

    def run(self, context, s):
        return operations.start_bone_map(context.active_object)


class POSEGEN_OT_generate_on_character(_SampledOperator):
    """Generate a motion and key it on the selected character's armature through its bone map
    (world-space rotations; the root scaled by leg length); the earlier action is kept"""
    bl_idname = "posegen.generate_on_character"
    bl_label = "Generate on character"

    timeline: BoolProperty(name="Timeline", default=False, description="The timeline's actions in turn")

    def make_steps(self, context, s):
        segments = _timeline_segments(s) if self.timeline else ()
        return operations.generate_on_character_steps(context, context.active_object, self.request(context, s, segments),
                                                      _fps(s), key_every=s.key_every)


_sampled(POSEGEN_OT_generate_on_character, PANEL_OPTIONS)


class POSEGEN_OT_fill_between_keys(_SampledOperator):
    """Fill the gap between the selected armature's keys around the current frame with the
    chosen action, from the pose at the key before into the pose at the key after (a PoseGen
    rig or a character); the keys outside the gap stay as they were"""
    bl_idname = "posegen.fill_between_keys"
    bl_label = "Fill between keys"

    def make_steps(self, context, s):
        return operations.fill_between_keys_steps(context, context.active_object, self.request(context, s))


_sampled(POSEGEN_OT_fill_between_keys, options.SAMPLING)


class POSEGEN_OT_motion_file_on_character(_SteppedOperator):
    """Key a motion file (BVH or glTF of any skeleton PoseGen recognises, a VRM animation, a PoseGen
    .npz) on the selected character's armature through its bone map, as Generate on character
    keys a generated motion; the earlier action is kept"""
    bl_idname = "posegen.motion_file_on_character"
    bl_label = "Motion file on character"
    SHARED = ("motion_file",)  # a capture's feet are pinned only when asked: not the sidebar's foot lock

    motion_file: StringProperty(name="Motion file", subtype="FILE_PATH")
    foot_lock: BoolProperty(name="Foot lock", default=False)

    def make_steps(self, context, s):
        fps = s.fps if s.fps_mode == "CUSTOM" else None
        return operations.motion_file_on_character_steps(context, context.active_object, bpy.path.abspath(self.motion_file),
                                                         fps, own_rate=s.fps_mode == "MODEL", foot_lock=self.foot_lock)


class POSEGEN_OT_import_motion_file(bpy.types.Operator, ImportHelper):
    """Key a motion file on the selected character (Motion file on character, from a file browser)"""
    bl_idname = "posegen.import_motion_file"
    bl_label = "Motion file onto character"

    filter_glob: StringProperty(default="*.bvh;*.glb;*.vrm;*.vrma;*.fbx;*.npz", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == "ARMATURE"

    def execute(self, context):
        _settings(context).motion_file = self.filepath
        bpy.ops.posegen.motion_file_on_character("INVOKE_DEFAULT")  # modal where there is a window
        return {"FINISHED"}


class POSEGEN_OT_interpolate(_SteppedOperator):
    """Latent interpolation from one action to another, one rig per step"""
    bl_idname = "posegen.interpolate"
    bl_label = "Interpolate"
    SHARED = ("frames", "steps", "seed", "foot_lock")

    steps: IntProperty(name="Steps", default=5, min=2, max=32)

    def make_steps(self, context, s):
        return operations.interpolate_steps(context, s.action, s.to_action, self.steps, self.frames, self.seed, _style(s),
                                            _fps(s), s.body, foot_lock=self.foot_lock)


props.declare(POSEGEN_OT_interpolate, [options.option(n) for n in ("frames", "seed", "foot_lock")])


def _timeline_segments(s) -> tuple[tuple[str, int], ...]:
    return tuple((seg.action, seg.frames) for seg in s.segments)


class POSEGEN_OT_timeline(_SampledOperator):
    """One motion that plays the listed actions in turn"""
    bl_idname = "posegen.timeline"
    bl_label = "Generate timeline"

    def make_steps(self, context, s):
        return operations.timeline_steps(context, self.request(context, s, _timeline_segments(s)), _fps(s), s.body)


_sampled(POSEGEN_OT_timeline, options.TIMELINE)


class POSEGEN_OT_segment_add(_PoseGenOperator):
    """Add an action to the timeline"""
    bl_idname = "posegen.segment_add"
    bl_label = "Add segment"

    def run(self, context, s):
        seg = s.segments.add()
        seg.action, seg.frames = s.action, s.frames
        s.segment_index = len(s.segments) - 1


class POSEGEN_OT_segment_remove(_PoseGenOperator):
    """Remove the selected timeline segment"""
    bl_idname = "posegen.segment_remove"
    bl_label = "Remove segment"

    def run(self, context, s):
        if 0 <= s.segment_index < len(s.segments):
            s.segments.remove(s.segment_index)
            s.segment_index = max(0, s.segment_index - 1)


class _ExportOperator(bpy.types.Operator, ExportHelper):
    bl_options = {"REGISTER", "PRESET"}

    @classmethod
    def poll(cls, context):
        return context.active_object is not None

    def write(self, context, path: str) -> str:
        raise NotImplementedError

    def execute(self, context):
        try:
            path = self.write(context, operations.output_path(self.filepath))
        except operations.USER_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"wrote {path}")
        return {"FINISHED"}


props.declare(_ExportOperator, options.EXPORT)  # naming, as the batch script's --naming


class POSEGEN_OT_export_fbx(_ExportOperator):
    """Export the selected armatures (PoseGen rigs, with a root bone where generated with root motion,
    or characters) and their animation as FBX for game engines, through Blender's FBX exporter: baked
    on every frame, deform bones only, no leaf bones, Y-up"""
    bl_idname = "posegen.export_fbx"
    bl_label = "Export PoseGen FBX"

    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx", options={"HIDDEN"})

    def write(self, context, path):
        chosen = [o for o in context.selected_objects if o.type == "ARMATURE"] or [context.active_object]
        return fbx_io.export_fbx(context, chosen, bpy.path.ensure_ext(path, ".fbx"), naming=self.naming)


class POSEGEN_OT_export_bvh(_ExportOperator):
    """Export the selected rig's motion as BVH (a PoseGen rig, or a character through its bone map)"""
    bl_idname = "posegen.export_bvh"
    bl_label = "Export PoseGen BVH"

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})
    euler: EnumProperty(name="Rotation order", default="ZXY",
                        items=[(o, o, "") for o in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")])
    units: EnumProperty(name="Units", items=[("m", "Metres", ""), ("cm", "Centimetres", "")])

    def write(self, context, path):
        return operations.export_bvh(context, context.active_object, path, self.euler, self.units, self.naming)


class POSEGEN_OT_export_glb(_ExportOperator):
    """Export the selected rig's motion as binary glTF (a PoseGen rig, or a character through its bone map)"""
    bl_idname = "posegen.export_glb"
    bl_label = "Export PoseGen GLB"

    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb", options={"HIDDEN"})
    body: BoolProperty(name="Body mesh", default=True, description="The skinned capsule body with the skeleton")

    def write(self, context, path):
        return operations.export_glb(context, context.active_object, path, self.body, self.naming)


class POSEGEN_OT_export_vrma(_ExportOperator):
    """Export the selected rig's motion as a VRM animation for VRM avatars (a PoseGen rig, or a character
    through its bone map; fitted onto the T-pose VRM expects)"""
    bl_idname = "posegen.export_vrma"
    bl_label = "Export PoseGen VRM animation"

    filename_ext = ".vrma"
    filter_glob: StringProperty(default="*.vrma", options={"HIDDEN"})

    def write(self, context, path):
        return operations.export_vrma(context, context.active_object, path, self.naming)


class POSEGEN_OT_export_guides(_ExportOperator):
    """Export the selected rig's motion (a PoseGen rig, or a character through its bone map) as pose
    guides for video models (OpenPose JSON, DWPose images, optional video and body maps) seen by
    the scene camera or a fitted one"""
    bl_idname = "posegen.export_guides"
    bl_label = "Export PoseGen pose guides"

    filename_ext = ""
    use_filter_folder = True
    camera: EnumProperty(name="Camera", items=[("SCENE", "Scene camera", "The scene's active camera, frame by frame"),
                                               ("fixed", "Fitted, fixed", "Sees the whole motion"),
                                               ("follow", "Fitted, following", "Moves with the root"),
                                               ("orbit", "Fitted, orbiting", "Circles the root once")])
    width: IntProperty(name="Width", default=512, min=2, max=8192)
    height: IntProperty(name="Height", default=768, min=2, max=8192)
    video: BoolProperty(name="Video (mp4)", default=False, description="Needs PyAV, which Blender's Python lacks")
    depth: BoolProperty(name="Depth", default=False)
    normal: BoolProperty(name="Normal", default=False)
    semantic_map: BoolProperty(name="Body parts", default=False)
    mask: BoolProperty(name="Mask", default=False)
    # The presets and alignments as the --guide-preset / --guide-align flags declare them
    # (exporters/guides/presets.py): a preset sets the size, frame rate, layout and alignment.
    preset: EnumProperty(name="Preset", description=guide_presets.PRESET_HELP,
                         items=[("NONE", "General layout", "PoseGen's own layout, the size above")]
                         + [(p.name, p.model, p.files) for p in guide_presets.PRESETS.values()])
    align: EnumProperty(name="Alignment", description=guide_presets.ALIGN_HELP,
                        items=[("PRESET", "The preset's", "")] + [(a, a.capitalize(), "") for a in guide_presets.ALIGNMENTS])
    reference_pose: StringProperty(name="Reference pose", subtype="FILE_PATH",
                                   description="the OpenPose/DWPose JSON of the reference image (--guide-reference)")
    reference_image: StringProperty(name="Reference image", subtype="FILE_PATH",
                                    description=guide_presets.REFERENCE_IMAGE_HELP)

    def write(self, context, path):
        from posegen.exporters.guides.openpose import GuideOptions

        maps = tuple(m for m in ("depth", "normal", "semantic_map", "mask") if getattr(self, m))
        if self.preset != "NONE":
            preset = guide_presets.PresetOptions(
                camera="fixed" if self.camera == "SCENE" else self.camera, preset=self.preset,
                align=None if self.align == "PRESET" else self.align,
                reference_pose=bpy.path.abspath(self.reference_pose) if self.reference_pose else None,
                reference_image=bpy.path.abspath(self.reference_image) if self.reference_image else None)
            if self.camera == "SCENE":
                self.report({"INFO"}, "guide presets fit a camera to the model's canvas (the scene camera is not used)")
            return operations.export_guides(context, context.active_object, path, preset)
        scene_camera = self.camera == "SCENE" and context.scene.camera is not None
        if self.camera == "SCENE" and not scene_camera:  # no camera in the scene: one fitted to the motion
            self.report({"INFO"}, "the scene has no camera: the guides use one fitted to the motion")
        options = GuideOptions(self.width, self.height, camera="fixed" if self.camera == "SCENE" else self.camera,
                               video=self.video, maps=maps)
        return operations.export_guides(context, context.active_object, path, options, scene_camera=scene_camera)


def _import_menu(self, context):
    self.layout.operator(POSEGEN_OT_import_motion_file.bl_idname, text="PoseGen: motion file onto character")


def _export_menu(self, context):
    self.layout.operator(POSEGEN_OT_export_bvh.bl_idname, text="PoseGen motion (.bvh)")
    self.layout.operator(POSEGEN_OT_export_glb.bl_idname, text="PoseGen motion (.glb)")
    self.layout.operator(POSEGEN_OT_export_fbx.bl_idname, text="PoseGen motion (.fbx)")
    self.layout.operator(POSEGEN_OT_export_vrma.bl_idname, text="PoseGen VRM animation (.vrma)")
    self.layout.operator(POSEGEN_OT_export_guides.bl_idname, text="PoseGen pose guides (folder)")


class POSEGEN_UL_segments(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "action", text="")
        row.prop(item, "frames", text="")


class POSEGEN_UL_bone_map(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        # The joint's name narrow, the bone's search wide: at the sidebar's default width both read.
        row = layout.split(factor=0.38, align=True)
        row.label(text=item.joint.replace("_", " "))
        row.prop_search(item, "bone", data.data, "bones", text="", icon="BONE_DATA")


class POSEGEN_PT_panel(bpy.types.Panel):
    bl_label = "PoseGen"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "PoseGen"

    def draw(self, context):
        s = _settings(context)
        col = self.layout.column()
        for name in ("action", "style", "frames", "seconds", "fps_mode"):
            col.prop(s, name)
        if s.fps_mode == "CUSTOM":
            col.prop(s, "fps")
        for name in ("count", "seed", "on_selected", "body", "foot_lock", "key_every"):
            col.prop(s, name)
        box = col.box()
        box.label(text="Direct the motion")
        box.prop(s, "path_curve")
        if s.path_curve is not None:
            box.prop(s, "speed")
        row = box.row()
        row.prop(s, "loop")
        row.prop(s, "in_place")
        box.prop(s, "root_motion")
        box.prop(s, "from_current")
        if not s.from_current:
            box.prop(s, "from_pose", text="From")
        box.prop(s, "to_pose", text="To")
        col.operator(POSEGEN_OT_generate.bl_idname, icon="ARMATURE_DATA")
        obj = context.active_object
        if obj is not None and obj.type == "ARMATURE":
            col.operator(POSEGEN_OT_fill_between_keys.bl_idname, icon="IPO_EASE_IN_OUT")
        if obj is not None and obj.type == "ARMATURE" and "posegen_rig" not in obj.keys():
            box = self.layout.box()
            box.label(text=f"Character: {obj.name}")
            row = box.row(align=True)
            row.operator(POSEGEN_OT_detect_bone_map.bl_idname, icon="BONE_DATA")
            row.operator(POSEGEN_OT_start_bone_map.bl_idname, icon="GREASEPENCIL")
            box.template_list("POSEGEN_UL_bone_map", "", obj, "posegen_bones", obj, "posegen_bone_index", rows=6)
            row = box.row()
            row.operator(POSEGEN_OT_generate_on_character.bl_idname, icon="ARMATURE_DATA")
            row.operator(POSEGEN_OT_generate_on_character.bl_idname, text="Timeline").timeline = True
            box.prop(s, "motion_file")
            box.operator(POSEGEN_OT_motion_file_on_character.bl_idname, icon="FILE_MOVIE")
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
        box.prop(s, "blend_frames")
        box.operator(POSEGEN_OT_timeline.bl_idname)
        box = self.layout.box()
        box.label(text="Export selected rig")
        row = box.row()
        row.operator(POSEGEN_OT_export_bvh.bl_idname, text="BVH")
        row.operator(POSEGEN_OT_export_glb.bl_idname, text="GLB")
        row.operator(POSEGEN_OT_export_fbx.bl_idname, text="FBX")
        row.operator(POSEGEN_OT_export_vrma.bl_idname, text="VRMA")
        box.operator(POSEGEN_OT_export_guides.bl_idname, text="Pose guides")


CLASSES = (POSEGEN_PG_bone_pair, POSEGEN_PG_segment, POSEGEN_PG_settings, POSEGEN_OT_generate, POSEGEN_OT_fill_between_keys,
           POSEGEN_OT_detect_bone_map, POSEGEN_OT_start_bone_map, POSEGEN_OT_generate_on_character, POSEGEN_OT_motion_file_on_character,
           POSEGEN_OT_import_motion_file,
           POSEGEN_UL_bone_map, POSEGEN_OT_interpolate,
           POSEGEN_OT_timeline, POSEGEN_OT_segment_add, POSEGEN_OT_segment_remove, POSEGEN_OT_export_bvh,
           POSEGEN_OT_export_glb, POSEGEN_OT_export_fbx, POSEGEN_OT_export_vrma, POSEGEN_OT_export_guides, POSEGEN_UL_segments,
           POSEGEN_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.posegen = PointerProperty(type=POSEGEN_PG_settings)
    bpy.types.Object.posegen_bones = CollectionProperty(type=POSEGEN_PG_bone_pair)
    bpy.types.Object.posegen_bone_index = IntProperty()
    bpy.types.TOPBAR_MT_file_export.append(_export_menu)
    bpy.types.TOPBAR_MT_file_import.append(_import_menu)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(_import_menu)
    bpy.types.TOPBAR_MT_file_export.remove(_export_menu)
    del bpy.types.Object.posegen_bone_index
    del bpy.types.Object.posegen_bones
    del bpy.types.Scene.posegen
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
