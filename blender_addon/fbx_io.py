"""FBX through Blender's own exporter and importer: the thin Blender side of exporters/fbx.py
(which holds the math and the formats' rules, without bpy).

Out: the armatures (and their body meshes) with their actions baked on every frame (no key
reduction), deform bones only, no leaf bones, Y-up -Z-forward axes (Unity's, Unreal's and
Godot's importers convert from it), bones named in SMPL's or Mixamo's names; written to a
hidden temporary beside the target and renamed when complete.
In: Blender's importer into the current scene, every armature's bones read back frame by
frame (exporters.fbx.armature_dump), then everything the import made removed again.
"""
from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence

import bpy
import numpy as np
from posegen.exporters import fbx as fbx_format

from posegen_core.geometry.skeleton import JOINT_NAMES
from posegen_core.motion.motion import Motion

from . import rig as rig_mod

FBX_OPTIONS = dict(object_types={"ARMATURE", "MESH"}, bake_anim=True, bake_anim_use_all_actions=False,
                   bake_anim_use_nla_strips=False, bake_anim_force_startend_keying=True, bake_anim_simplify_factor=0.0,
                   bake_anim_step=1.0, use_armature_deform_only=True, add_leaf_bones=False, primary_bone_axis="Y",
                   secondary_bone_axis="X", axis_forward="-Z", axis_up="Y", apply_unit_scale=True,
                   apply_scale_options="FBX_SCALE_NONE", use_mesh_modifiers=False)
_DATA = ("objects", "armatures", "meshes", "actions", "materials", "images", "textures", "collections")


@contextlib.contextmanager
def _bones_named(objects: Sequence, naming: str) -> Iterator[None]:
    """PoseGen rigs' bones renamed to a naming's joint names for the length of the block (the
    actions' channels follow the names), then back."""
    names = fbx_format.bone_names(naming)
    renamed = []
    try:
        for obj in objects:
            if rig_mod.is_posegen_rig(obj) and names != list(JOINT_NAMES):
                for smpl, name in zip(JOINT_NAMES, names):
                    obj.data.bones[smpl].name = name
                renamed.append(obj)
        yield
    finally:
        for obj in renamed:
            for smpl, name in zip(JOINT_NAMES, names):
                if name in obj.data.bones:
                    obj.data.bones[name].name = smpl


@contextlib.contextmanager
def _keys_shifted(objects: Sequence, by: float) -> Iterator[None]:
    """The objects' current actions' keys (and handles) moved by `by` frames for the length of
    the block, then back."""
    curves = [fc for obj in objects if obj.animation_data and obj.animation_data.action for fc in rig_mod.rig_fcurves(obj)[1]]

    def shift(amount: float) -> None:
        for fc in curves:
            for attribute in ("co", "handle_left", "handle_right"):
                values = np.empty(2 * len(fc.keyframe_points))
                fc.keyframe_points.foreach_get(attribute, values)
                values[0::2] += amount
                fc.keyframe_points.foreach_set(attribute, values)
            fc.update()

    shift(by)
    try:
        yield
    finally:
        shift(-by)


def _action_range(obj) -> tuple[int, int] | None:
    action = obj.animation_data.action if obj.animation_data else None
    return None if action is None else tuple(int(round(f)) for f in action.frame_range)  # type: ignore[return-value]


def export_fbx(context, objects: Sequence, path: str, naming: str = "smpl") -> str:
    """Write the armatures `objects` (their body meshes with them) and their current actions
    to `path`, over their actions' frames at the scene's rate. FbxError naming the problem for
    an object that is no armature or has no animation."""
    path = fbx_format.check_target(path)
    objects = list(objects)
    for obj in objects:
        if obj is None or obj.type != "ARMATURE":
            raise fbx_format.FbxError(f"{getattr(obj, 'name', None)!r} is not an armature; select a PoseGen rig or a "
                                      "character's armature")
    ranges = [r for r in map(_action_range, objects) if r is not None]
    if not ranges:
        raise fbx_format.FbxError(f"{', '.join(o.name for o in objects)}: no animation to export")
    folder, name = os.path.split(path)
    temp = os.path.join(folder, f".{name}.partial.fbx")
    view_layer, scene = context.view_layer, context.scene
    selected = [o for o in view_layer.objects if o.select_get()]
    active, span = view_layer.objects.active, (scene.frame_start, scene.frame_end)
    try:
        for obj in view_layer.objects:
            obj.select_set(False)
        wanted = objects + [c for o in objects for c in o.children if c.type == "MESH"]
        for obj in wanted:
            obj.select_set(True)
        view_layer.objects.active = objects[0]
        # Blender's exporter writes frame f at time f / fps, its importer reads time t to frame
        # t * fps + 1 (its Animation Offset): written one frame early, a file re-imports on the
        # frames it was keyed on, and a scene's first frame 1 is the file's time 0 (where game
        # engines start a clip).
        early = 1 if min(r[0] for r in ranges) >= 1 else 0  # (a scene starts at frame 0 at the earliest)
        scene.frame_start, scene.frame_end = min(r[0] for r in ranges) - early, max(r[1] for r in ranges) - early
        with _bones_named(objects, naming), _keys_shifted(objects, -early):
            result = bpy.ops.export_scene.fbx(filepath=temp, use_selection=True, **FBX_OPTIONS)
        if "FINISHED" not in result:
            raise fbx_format.FbxError(f"Blender's FBX exporter did not finish writing {path}")
        os.replace(temp, path)
    finally:
        if os.path.exists(temp):
            os.remove(temp)
        scene.frame_start, scene.frame_end = span
        for obj in view_layer.objects:
            obj.select_set(obj in selected)
        view_layer.objects.active = active
    return path


def write_motions(context, motions: Sequence[Motion], path: str, naming: str = "smpl") -> str:
    """Motions as PoseGen rigs (a root bone where a motion has root motion) keyed from frame 1
    at the first motion's rate, written to one FBX, the rigs removed again."""
    scene = context.scene
    before = {kind: set(getattr(bpy.data, kind)) for kind in _DATA}
    settings = (scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end)
    try:
        fps = float(motions[0].fps)
        scene.render.fps, scene.render.fps_base = max(1, int(round(fps))), max(1, int(round(fps))) / fps
        rigs = []
        for i, motion in enumerate(motions):
            motion = motion.resampled(fps) if motion.fps != fps else motion
            obj = rig_mod.build_rig(motion, name=f"{motion.action or 'motion'}_{i:03d}", collection=scene.collection)
            rig_mod.key_motion(obj, motion, start_frame=1.0, name=obj.name)
            rigs.append(obj)
        return export_fbx(context, rigs, path, naming)
    finally:
        _remove_new(before)
        scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end = settings


def _remove_new(before: dict) -> None:
    for kind in _DATA:
        data = getattr(bpy.data, kind)
        for block in [b for b in data if b not in before[kind]]:
            data.remove(block)


def dump_armature(context, obj) -> dict:
    """What exporters.fbx.motions_from_dumps reads of one armature: its rest skeleton (armature
    space), its bones' armature-space matrices on every frame of its action, its placement in
    Blender's world, the scene's rate and the frames."""
    from . import character

    skeleton = character.skeleton_of(obj)
    first, last = _action_range(obj) or (0, -1)  # no action: no frames
    frames = range(first, last + 1)
    bones = [obj.pose.bones[n] for n in skeleton.names]
    posed = np.empty((len(frames), len(bones), 4, 4))
    scene = context.scene
    for i, frame in enumerate(frames):
        scene.frame_set(frame)
        posed[i] = [np.array(pb.matrix) for pb in bones]
    action = obj.animation_data.action if obj.animation_data else None
    return {"name": obj.name, "action": action.name if action else obj.name, "names": list(skeleton.names),
            "parents": skeleton.parents, "heads": skeleton.heads, "tails": skeleton.tails, "rest": skeleton.rest,
            "posed": posed, "matrix_world": np.array(obj.matrix_world), "fps": scene.render.fps / scene.render.fps_base,
            "frame_start": first, "frame_end": last}


def import_dumps(context, path: str) -> list[dict]:
    """Import an FBX with Blender's importer, dump every armature it holds (dump_armature),
    and remove all it made: the scene is as it was."""
    scene, view_layer = context.scene, context.view_layer
    before = {kind: set(getattr(bpy.data, kind)) for kind in _DATA}
    settings = (scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end, scene.frame_current)
    selected, active = [o.name for o in view_layer.objects if o.select_get()], view_layer.objects.active
    try:
        try:
            result = bpy.ops.import_scene.fbx(filepath=path)
        except RuntimeError as e:  # Blender's importer reports a bad file as an error
            raise fbx_format.FbxError(f"{path}: Blender's FBX importer could not read it "
                                      f"({str(e).strip().splitlines()[-1]})") from None
        if "FINISHED" not in result:
            raise fbx_format.FbxError(f"{path}: Blender's FBX importer could not read it")
        armatures = sorted((o for o in bpy.data.objects if o not in before["objects"] and o.type == "ARMATURE"),
                           key=lambda o: o.name)
        return [dump_armature(context, o) for o in armatures]
    finally:
        _remove_new(before)
        (scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end) = settings[:4]
        scene.frame_set(settings[4])
        for obj in view_layer.objects:
            obj.select_set(obj.name in selected)
        view_layer.objects.active = active


# Inside Blender, exporters.fbx reads and writes through this Blender, not a second one.
fbx_format.set_host(read=lambda path: import_dumps(bpy.context, path),
                    write=lambda motions, path, naming: write_motions(bpy.context, motions, path, naming))
