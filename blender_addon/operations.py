"""What the panel's buttons and the batch script do, without any UI: sample with the numpy
Generator, build and key rigs, export. A failure removes whatever it had created, so the
scene is as it was."""
from __future__ import annotations

import contextlib

import bpy
from posegen.exporters.formats import FormatError

from posegen_core.errors import PoseGenError
from posegen_core.generator import Generator
from posegen_core.motion import Motion

from . import rig as rig_mod

# Every user-facing PoseGen error subclasses PoseGenError; OSError covers unwritable or missing paths.
USER_ERRORS = (PoseGenError, OSError)
SPACING = 1.0  # metres between rigs placed side by side

_generators: dict[str | None, Generator] = {}


def generator(model: str | None = None) -> Generator:
    """The Generator for a model folder (None: the bundled default), loaded once."""
    if model not in _generators:
        _generators[model] = Generator.load(model)
    return _generators[model]


@contextlib.contextmanager
def _undo_on_error():
    """Collect new objects, armatures, meshes and actions; remove them if the block fails."""
    before = {kind: set(getattr(bpy.data, kind)) for kind in ("objects", "armatures", "meshes", "actions")}
    try:
        yield
    except BaseException:
        for kind in ("objects", "actions", "armatures", "meshes"):
            collection = getattr(bpy.data, kind)
            for block in [b for b in collection if b not in before[kind]]:
                collection.remove(block)
        raise


def _scene_fps(context, motion: Motion, fps: int) -> float:
    """Set the scene rate (the motion's own when fps is 0) and return it."""
    rate = fps or motion.fps
    context.scene.render.fps = int(round(rate))
    context.scene.render.fps_base = context.scene.render.fps / rate
    return rate


def _add_rigs(context, motions: list[Motion], fps: int, body: bool, name: str) -> list:
    rate = _scene_fps(context, motions[0], fps)
    rigs = []
    for i, motion in enumerate(motions):
        obj = rig_mod.build_rig(motion, name=f"{name} {i:03d}" if len(motions) > 1 else name)
        rig_mod.key_motion(obj, motion, fps=rate)
        rig_mod.place(obj, SPACING * i)
        if body:
            rig_mod.add_body(obj)
        rigs.append(obj)
    context.scene.frame_start = 0
    context.scene.frame_end = max(int(round((m.num_frames - 1) * rate / m.fps)) for m in motions)
    for obj in context.view_layer.objects:
        obj.select_set(False)
    for obj in rigs:
        obj.select_set(True)
    context.view_layer.objects.active = rigs[-1]
    return rigs


def generate(context, action: str, style: str | None, frames: int, count: int, seed: int, fps: int = 0,
             on_rig=None, body: bool = False, model: str | None = None) -> str:
    """Generate `count` motions as new rigs, or one as a new action on the PoseGen rig `on_rig`."""
    gen = generator(model)
    if on_rig is not None and not rig_mod.is_posegen_rig(on_rig):
        raise rig_mod.RigError(f"{on_rig.name!r} is not a PoseGen rig; select one made by PoseGen or clear 'On selected rig'")
    motions = gen.generate(action, n=1 if on_rig is not None else count, frames=frames, seed=seed, style=style)
    with _undo_on_error():
        if on_rig is not None:
            rest = rig_mod.rest_offsets_of(on_rig)
            motion = Motion.from_rotations(motions[0].root_translation, motions[0].local_quat_wxyz, rest,
                                           motions[0].fps, action=action, style=style)
            rig_mod.key_motion(on_rig, motion, fps=_scene_fps(context, motion, fps))
            return f"new action {action} on {on_rig.name}"
        _add_rigs(context, motions, fps, body, f"PoseGen {action}")
    return f"{len(motions)} {action} rig(s), {frames} frames"


def interpolate(context, a: str, b: str, steps: int, frames: int, seed: int, style: str | None, fps: int = 0,
                body: bool = False, model: str | None = None) -> str:
    motions = generator(model).interpolate(a, b, steps=steps, frames=frames, seed=seed, style=style)
    with _undo_on_error():
        _add_rigs(context, motions, fps, body, f"PoseGen {a} to {b}")
    return f"{steps} rigs from {a} to {b}"


def timeline(context, segments: list[tuple[str, int]], seed: int, style: str | None, fps: int = 0,
             body: bool = False, model: str | None = None) -> str:
    motion = generator(model).timeline(segments, seed=seed, style=style)
    with _undo_on_error():
        _add_rigs(context, [motion], fps, body, "PoseGen timeline")
    return f"timeline of {len(segments)} segment(s), {motion.num_frames} frames"


def export(obj, path: str, fmt: str, body: bool = True) -> str:
    """Write the PoseGen rig's current action as .bvh or .glb."""
    from posegen.exporters.bvh import write_bvh
    from posegen.exporters.gltf import write_glb

    if fmt not in ("bvh", "glb"):
        raise FormatError(f"unknown export format {fmt!r}; valid: bvh, glb")
    motion = rig_mod.motion_from_rig(obj)
    path = bpy.path.abspath(path)
    if not path.lower().endswith("." + fmt):
        path += "." + fmt
    return write_bvh(motion, path) if fmt == "bvh" else write_glb(motion, path, body=body)
