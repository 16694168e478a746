"""What the panel's buttons and the batch script do, without any UI: sample with the numpy
Generator, build and key rigs, export. A failure removes whatever it had created, so the
scene is as it was."""
from __future__ import annotations

import contextlib
import os
from collections.abc import Generator as StepGenerator
from collections.abc import Iterator
from typing import TypeVar

import bpy
import numpy as np
from mathutils import Matrix

import posegen.pipeline as pipeline
from posegen.formats import FormatError
from posegen_core.errors import PoseGenError
from posegen_core.motion.motion import Motion
from posegen_core.sampler.generator import Generator

from . import rig as rig_mod

# Every user-facing PoseGen error subclasses PoseGenError; OSError covers unwritable or missing paths.
USER_ERRORS = (PoseGenError, OSError)
SPACING = 1.0  # metres between rigs placed side by side

def generator(model: str | None = None) -> Generator:
    """The Generator for a model folder (None: the bundled default), loaded once."""
    return pipeline.generator(model)


@contextlib.contextmanager
def _undo_on_error(context):
    """Collect new objects, armatures, meshes and actions; if the block fails, remove them
    and put back the scene's frame rate and range and each object's action."""
    before = {kind: set(getattr(bpy.data, kind)) for kind in ("objects", "armatures", "meshes", "actions")}
    scene, render = context.scene, context.scene.render
    settings = (render.fps, render.fps_base, scene.frame_start, scene.frame_end)
    actions = {o.name: o.animation_data.action for o in bpy.data.objects if o.animation_data}
    try:
        yield
    except BaseException:
        for kind in ("objects", "actions", "armatures", "meshes"):
            collection = getattr(bpy.data, kind)
            for block in [b for b in collection if b not in before[kind]]:
                collection.remove(block)
        render.fps, render.fps_base, scene.frame_start, scene.frame_end = settings
        for name, action in actions.items():
            bpy.data.objects[name].animation_data.action = action
        raise


def _scene_rate(context, fps: float | None) -> float:
    """The scene's frame rate; with fps given, the scene is set to it first."""
    render = context.scene.render
    if fps:
        render.fps = int(round(fps))
        render.fps_base = render.fps / fps
    return render.fps / render.fps_base


def _at_scene_rate(context, motions: list[Motion], fps: float | None) -> list[Motion]:
    """The motions (feet already locked by the pipeline if asked) at the scene's rate, which
    is set to fps first if given: every key lands on a whole frame."""
    return pipeline.at_rate(motions, _scene_rate(context, fps))


def _extend_frame_range(context, last_frame: int) -> None:
    if context.scene.frame_end < last_frame:
        context.scene.frame_end = last_frame


# A stepwise operation: yields (done, total) after each rig, returns its closing message.
Steps = StepGenerator[tuple[int, int], None, str]
Result = TypeVar("Result")


def run_steps(steps: StepGenerator[tuple[int, int], None, Result]) -> Result:
    """Run a stepwise operation (see generate_steps) to its end; what it returns."""
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def _add_rigs(context, motions: list[Motion], fps: float | None, body: bool, name: str,
              at_origin: bool = False) -> Iterator[tuple[int, int]]:
    """New rigs keyed with the motions, side by side from the 3D cursor (at_origin: where the
    motions stand, as on a path laid out in the scene), in the active collection; keys from
    the scene's start frame, whose range grows to hold them. Yields (rigs done, rigs) after
    each rig."""
    start = context.scene.frame_start
    cursor = np.zeros(3) if at_origin else np.array(context.scene.cursor.location)
    spacing = 0.0 if at_origin else SPACING
    rigs = []
    for i, motion in enumerate(_at_scene_rate(context, motions, fps)):
        obj = rig_mod.build_rig(motion, name=f"{name} {i:03d}" if len(motions) > 1 else name,
                                collection=context.collection)
        rig_mod.key_motion(obj, motion, start_frame=start)
        obj.matrix_world = Matrix.Translation((cursor + np.array([spacing * i, 0.0, 0.0])).tolist())
        if body:
            rig_mod.add_body(obj)
        rigs.append(obj)
        _extend_frame_range(context, start + motion.num_frames - 1)
        yield i + 1, len(motions)
    for obj in context.view_layer.objects:
        obj.select_set(False)
    for obj in rigs:
        obj.select_set(True)
    context.view_layer.objects.active = rigs[-1]


# The operations that build rigs run in steps, one rig each: the panel's operators advance them
# from a modal timer (progress shown, Esc cancels); closing a step generator part-way rolls
# back everything it made (_undo_on_error sees the GeneratorExit). run_steps runs one through.

def _thinned(context, objects, every: int) -> str:
    """Thin the keys PoseGen just made on each object to every `every`-th frame (rig.thin_keys);
    what it costs, for the operator's message ("" for every frame)."""
    if every <= 1:
        return ""
    worst = {"rotation_deg": 0.0, "location_m": 0.0}
    for obj in objects:
        scale = float(np.mean([v.length for v in obj.matrix_world.to_3x3().col]))
        cost = rig_mod.thin_keys(obj, every, context.scene.frame_start, scale)
        worst = {k: max(worst[k], cost[k]) for k in worst}
    return (f"; keys every {every} frames: bones within {worst['rotation_deg']:.2f} degrees and "
            f"{100 * worst['location_m']:.1f} cm of every frame's")


def generate_steps(context, request: pipeline.Request, fps: float | None = None, on_rig=None, body: bool = False,
                   key_every: int = 1) -> Steps:
    """Generate the request's motions (posegen.pipeline: directed, feet locked if asked) as new
    rigs, or one as a new action on the PoseGen rig `on_rig` (whose earlier action is kept on
    a muted NLA track). fps: set the scene to this rate (None: keep the scene's); the motions
    are resampled to the scene's rate."""
    if on_rig is not None and not rig_mod.is_posegen_rig(on_rig):
        raise rig_mod.RigError(f"{on_rig.name!r} is not a PoseGen rig; select one made by PoseGen or clear 'On selected rig'")
    if on_rig is not None:
        request = pipeline.Request({**request.values, "count": 1}, request.model)
    motions = pipeline.generate(request)
    action, style = request.values["action"], request.values["style"]
    with _undo_on_error(context):
        if on_rig is not None:
            rest = rig_mod.rest_offsets_of(on_rig)
            root = motions[0].root_translation
            if _placed(request):  # placed in the world: in the rig's own frame, less the object's place
                root = root - rig_mod.Y_UP_TO_Z_UP.T @ np.array(on_rig.matrix_world)[:3, 3]
            motion = Motion.from_rotations(root, motions[0].local_quat_wxyz, rest, motions[0].fps, action=action, style=style,
                                           metadata=motions[0].metadata)
            (motion,) = _at_scene_rate(context, [motion], fps)
            rig_mod.keep_current_action(on_rig)
            rig_mod.key_motion(on_rig, motion, start_frame=context.scene.frame_start)
            _extend_frame_range(context, context.scene.frame_start + motion.num_frames - 1)
            return f"new action {action} on {on_rig.name}" + _thinned(context, [on_rig], key_every)
        yield from _add_rigs(context, motions, fps, body, f"PoseGen {action}", at_origin=_placed(request))
        cost = _thinned(context, list(context.selected_objects), key_every)
    return f"{len(motions)} {action} rig(s), {motions[0].num_frames} frames" + cost


def _placed(request: pipeline.Request) -> bool:
    """Whether the request's motions stand where they must in the scene (on a path, from or to
    a given pose): their rigs go at the origin, not at the cursor."""
    v = request.values
    return any(v.get(k) is not None for k in ("path", "from_pose", "to_pose"))


def generate(context, *args, **kwargs) -> str:
    """generate_steps, run through."""
    return run_steps(generate_steps(context, *args, **kwargs))


def interpolate_steps(context, a: str, b: str, steps: int, frames: int, seed: int, style: str | None,
                      fps: float | None = None, body: bool = False, model: str | None = None,
                      foot_lock: bool = False) -> Steps:
    """Latent interpolation from action a to b, one new rig per step."""
    motions = pipeline.foot_locked(generator(model).interpolate(a, b, steps=steps, frames=frames, seed=seed, style=style),
                                   foot_lock)
    with _undo_on_error(context):
        yield from _add_rigs(context, motions, fps, body, f"PoseGen {a} to {b}")
    return f"{steps} rigs from {a} to {b}"


def timeline_steps(context, request: pipeline.Request, fps: float | None = None, body: bool = False) -> Steps:
    """One new rig whose motion plays the request's segments in turn (directed as a whole)."""
    (motion,) = pipeline.generate(request)
    with _undo_on_error(context):
        yield from _add_rigs(context, [motion], fps, body, "PoseGen timeline", at_origin=_placed(request))
    return f"timeline of {len(request.segments)} segment(s), {motion.num_frames} frames"


def detect_bone_map(obj) -> str:
    """Detect the character's bone map from its bone names and keep it on the armature."""
    from posegen_core.motion.character import detect_bone_map as detect
    from posegen_core.motion.retarget import RetargetError

    from . import character

    character.check_target(obj)
    try:
        bone_map = detect(character.skeleton_of(obj), repr(obj.name))
    except RetargetError as e:  # the library's advice is for Python; in the panel, say what to do there
        detail = str(e).split("; pass joint_map")[0]
        raise RetargetError(f"{detail}: map the bones by hand in the Character box (Map by hand, then pick each "
                            "joint's bone in the list)") from None
    character.keep_bone_map(obj, bone_map)
    return f"{len(bone_map)} of 24 SMPL joints mapped to bones of {obj.name}"


def start_bone_map(obj) -> str:
    """An empty bone map on the armature, one row per SMPL joint, to fill by hand (a map kept
    there already stays as it is)."""
    from . import character

    character.check_target(obj)
    if len(obj.posegen_bones):
        return f"{obj.name} has a bone map already: edit its rows"
    character.keep_bone_map(obj, {})
    return f"24 empty rows on {obj.name}: pick each joint's bone"


def generate_on_character_steps(context, obj, request: pipeline.Request, fps: float | None = None,
                                key_every: int = 1) -> Steps:
    """Generate the request's motion (one; directed, feet locked if asked) and key it on the
    user's armature through its bone map (kept on the armature, or detected), as a new
    action; the earlier action stays on a muted NLA track. On a control rig it steps frame by
    frame."""
    from . import character

    character.check_target(obj)
    request = _on_character_ground(obj, request)
    (motion,) = pipeline.generate(pipeline.Request({**request.values, "count": 1}, request.model, request.segments))
    name = "+".join(a for a, _ in request.segments) if request.segments else request.values["action"]
    message = yield from _key_on_character(context, obj, motion, f"{name} (PoseGen)", fps)
    return message + _thinned(context, [obj], key_every)


def _on_character_ground(obj, request: pipeline.Request) -> pipeline.Request:
    """The request with its path (scene ground points), speed and given poses (placed in the
    scene) where the motion must go for the character, wherever it stands, however it is turned
    and scaled and whatever its legs' length, to walk the path and start and end in the poses
    in the scene (posegen_core.motion.character.world_ground_to_motion, world_motion_to_character)."""
    from posegen_core.motion.character import world_ground_to_motion, world_motion_to_character

    from . import character

    v = request.values
    if all(v.get(k) is None for k in ("path", "from_pose", "to_pose")):
        return request
    skeleton, bone_map, to_world = character.skeleton_of(obj), character.bone_map_of(obj), character.armature_to_world(obj)
    direction = request.direction()
    poses = {k: None if pose is None else world_motion_to_character(pose, skeleton, bone_map, to_world)
             for k, pose in (("from_pose", direction.from_pose), ("to_pose", direction.to_pose))}
    changed: dict = {**poses, "path": None}
    if direction.path is not None:
        # The motion ends up on the start pose's skeleton if there is one, else on the model's.
        rest = (direction.from_pose or direction.to_pose or pipeline.generator(request.model)).rest_offsets
        changed["path"], metres = world_ground_to_motion(direction.path, skeleton, bone_map, rest, to_world)
        changed["speed"] = None if v.get("speed") is None else v["speed"] / metres
    return pipeline.Request({**v, **changed}, request.model, request.segments)


def motion_file_on_character_steps(context, obj, path: str, fps: float | None = None, own_rate: bool = False,
                                   foot_lock: bool = False) -> Steps:
    """Key the first motion of a file (BVH or glTF of any skeleton the retargeting knows, VRM
    animations, PoseGen's .npz) on the user's armature as generate_on_character_steps keys a
    generated one: motion capture onto a character. own_rate: the scene takes the file's rate."""
    from . import character

    character.check_target(obj)
    if not path:
        raise FormatError("choose a motion file first (.bvh, .glb, .vrma or .npz)")
    motion = pipeline.read(path, foot_lock=foot_lock)[0]
    name = os.path.splitext(os.path.basename(path))[0]
    if motion.metadata.get("animation"):  # a glTF file's animation: its name too
        name += f": {motion.metadata['animation']}"
    return (yield from _key_on_character(context, obj, motion, f"{name} (PoseGen)", motion.fps if own_rate else fps))


def _key_on_character(context, obj, motion: Motion, name: str, fps: float | None) -> Steps:
    """Key the motion (feet already locked if asked) on the character at the scene's rate."""
    from . import character

    bone_map = character.bone_map_of(obj)
    with _undo_on_error(context):
        (motion,) = _at_scene_rate(context, [motion], fps)
        yield from character.key_on_character(obj, motion, bone_map, context.scene.frame_start, name)
        if not obj.posegen_bones:
            character.keep_bone_map(obj, bone_map)
        _extend_frame_range(context, context.scene.frame_start + motion.num_frames - 1)
    return f"{name.removesuffix(' (PoseGen)')} on {obj.name} ({len(bone_map)} bones mapped)"


def output_path(path: str) -> str:
    """An export path as the user typed it: `//` is the .blend file's folder (refused while the
    file is unsaved, as it has no folder yet), `~` the home folder."""
    if path.startswith("//") and not bpy.data.filepath:
        raise FormatError(f"{path!r} is relative to the .blend file, which is not saved yet; save it or give a full path")
    return os.path.expanduser(bpy.path.abspath(path))


def motion_of(context, obj) -> tuple[Motion, bool]:
    """The selected armature's current animation as a Motion, and whether it is already placed
    in the world: a PoseGen rig's keys as they are (in the rig's own frame), or any other
    armature through its bone map (kept or detected), as Blender evaluates it."""
    if obj is None or obj.type != "ARMATURE":
        raise rig_mod.RigError(f"{getattr(obj, 'name', None)!r} is not an armature; select a PoseGen rig or a character's armature")
    if rig_mod.is_posegen_rig(obj):
        return rig_mod.motion_from_rig(obj), False
    from . import character

    return character.motion_of_character(context, obj), True


def export_bvh(context, obj, path: str, euler: str = "ZXY", units: str = "m", naming: str = "smpl") -> str:
    """Write the armature's current action as .bvh (the command line's options)."""
    from posegen.exporters.bvh.writer import write_bvh

    motion, _ = motion_of(context, obj)
    return write_bvh(motion, bpy.path.ensure_ext(path, ".bvh"), order=euler, units=units, naming=naming)


def export_glb(context, obj, path: str, body: bool = True, naming: str = "smpl") -> str:
    """Write the armature's current action as .glb."""
    from posegen.exporters.gltf.writer import write_glb

    motion, _ = motion_of(context, obj)
    return write_glb(motion, bpy.path.ensure_ext(path, ".glb"), body=body, naming=naming)


def export_vrma(context, obj, path: str, naming: str = "smpl") -> str:
    """Write the armature's current action as a VRM animation (.vrma)."""
    from posegen.exporters.gltf.writer import write_vrma

    motion, _ = motion_of(context, obj)
    return write_vrma(motion, bpy.path.ensure_ext(path, ".vrma"), naming=naming)


def scene_cameras(context, frames: int, width: int, height: int) -> list:
    """The scene's active camera at each of `frames` frames from the scene's start, as
    PinholeCameras (Y-up metres) with the camera's lens, sensor fit and shift."""
    from posegen.exporters.guides.openpose import camera_from_lens

    camera = context.scene.camera
    if camera is None or camera.type != "CAMERA":
        raise FormatError("the scene has no active camera; add one or choose a fitted camera")
    if camera.data.type != "PERSP":
        raise FormatError(f"camera {camera.name!r} is {camera.data.type.lower()}; pose guides need a perspective camera")
    z_up_to_y_up = rig_mod.Y_UP_TO_Z_UP.T
    current = context.scene.frame_current
    out = []
    try:
        for f in range(frames):
            context.scene.frame_set(context.scene.frame_start + f)
            m = np.array(camera.matrix_world)
            rotation = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)  # without the object's scale
            data = camera.data
            sensor = data.sensor_height if data.sensor_fit == "VERTICAL" else data.sensor_width
            out.append(camera_from_lens(z_up_to_y_up @ m[:3, 3], z_up_to_y_up @ -rotation[:, 2], z_up_to_y_up @ rotation[:, 1],
                                        data.lens, sensor, width, height, data.sensor_fit, (data.shift_x, data.shift_y)))
    finally:
        context.scene.frame_set(current)
    return out


def export_guides(context, obj, folder: str, options, scene_camera: bool = False) -> str:
    """Write the armature's current action as a pose-guide folder (exporters/guides/openpose.py),
    seen by the scene's camera or a camera fitted to the motion."""
    from posegen.exporters.guides.openpose import write_pose_guides

    motion, placed = motion_of(context, obj)
    if scene_camera:
        # A PoseGen rig's keys: one per scene frame from the start; the object's placement moves it.
        if not placed:
            placement = np.array(obj.matrix_world)
            if np.abs(placement[:3, :3] - np.eye(3)).max() > 1e-6:
                raise FormatError(f"{obj.name} is rotated or scaled; pose guides from the scene camera need it unrotated")
            offset = rig_mod.Y_UP_TO_Z_UP.T @ placement[:3, 3]
            motion = Motion.from_rotations(motion.root_translation + offset, motion.local_quat_wxyz, motion.rest_offsets,
                                           motion.fps, action=motion.action, style=motion.style)
        cameras = scene_cameras(context, motion.num_frames, *options.canvas)
        return write_pose_guides(motion, folder, options, cameras=cameras)
    return write_pose_guides(motion, folder, options)


def curve_waypoints(context, curve) -> np.ndarray:
    """(K, 2) ground waypoints (x, z, Y-up metres) of a curve object as Blender evaluates it
    (Bezier handles, modifiers and the object's transform included): its first spline's points
    in order, the curve's height ignored."""
    evaluated = curve.evaluated_get(context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    try:
        points = np.array([list(v.co) for v in mesh.vertices], dtype=np.float64).reshape(-1, 3)
        edges = np.array([list(e.vertices) for e in mesh.edges], dtype=np.int64).reshape(-1, 2)
    finally:
        evaluated.to_mesh_clear()
    if len(points) < 2:
        raise FormatError(f"curve {curve.name!r} has no length to walk along; draw a path with at least two points")
    order = _polyline_order(len(points), edges)
    world = points[order] @ np.array(curve.matrix_world)[:3, :3].T + np.array(curve.matrix_world)[:3, 3]
    y_up = world @ rig_mod.Y_UP_TO_Z_UP  # Z-up (x, y, z) -> Y-up (x, z, -y)
    return y_up[:, [0, 2]]


def _polyline_order(count: int, edges: np.ndarray) -> list[int]:
    """The vertices of the first chain of edges, from one end to the other (a closed curve:
    round once, back to its first vertex)."""
    if len(edges) == 0:
        return list(range(count))
    neighbours: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        neighbours.setdefault(a, []).append(b)
        neighbours.setdefault(b, []).append(a)
    ends = [v for v, n in neighbours.items() if len(n) == 1]
    start = min(ends) if ends else int(edges[0, 0])
    order, previous = [start], None
    while True:
        nxt = [v for v in neighbours[order[-1]] if v != previous and (v not in order or (v == start and len(order) > 2))]
        if not nxt:
            break
        previous = order[-1]
        order.append(nxt[0])
        if nxt[0] == start:
            break
    return order


def current_pose(context, obj) -> Motion:
    """The selected armature's pose at the scene's current frame, where it stands in the
    world (Y-up), as a one-frame Motion: a PoseGen rig's keys or a character's evaluated bones."""
    from posegen_core.motion import directing

    motion, placed = motion_of(context, obj)
    frame = min(max(context.scene.frame_current - context.scene.frame_start, 0), motion.num_frames - 1)
    pose = directing.pose_of(motion, frame, source=obj.name)
    if not placed:  # a PoseGen rig's keys are in the rig's own frame: add the object's place
        offset = rig_mod.Y_UP_TO_Z_UP.T @ np.array(obj.matrix_world)[:3, 3]
        pose = Motion.from_rotations(pose.root_translation + offset, pose.local_quat_wxyz, pose.rest_offsets, pose.fps,
                                     action=pose.action, metadata=pose.metadata)
    return pose


def _in_character_frame(obj, motion: Motion) -> Motion:
    """A motion placed in the scene, as the character's keys must hold it to stand there."""
    from posegen_core.motion.character import world_motion_to_character

    from . import character

    return world_motion_to_character(motion, character.skeleton_of(obj), character.bone_map_of(obj),
                                     character.armature_to_world(obj))


def key_span(obj, frame: int) -> tuple[int, int]:
    """The keyed frames of the armature's current action around `frame`: the last at or
    before it and the first after it."""
    keyed = rig_mod.keyed_frames(obj)
    before, after = [f for f in keyed if f <= frame], [f for f in keyed if f > frame]
    if not before or not after:
        raise FormatError(f"Fill between keys needs a key at or before frame {frame} and one after it on {obj.name}; "
                          f"its action has keys on frames {keyed[:8]}{' ...' if len(keyed) > 8 else ''}")
    return before[-1], after[0]


def fill_between_keys_steps(context, obj, request: pipeline.Request, span: tuple[int, int] | None = None) -> Steps:
    """In-betweening on the user's own animation: a motion of the request's action from the
    armature's pose at the key before the current frame into its pose at the key after it
    (posegen.pipeline with both poses given: their place and facing kept, the ends blended),
    keyed between the two. A PoseGen rig or a character (through its bone map); the keys
    outside the two stay as they were, the action as it was before stays on a muted NLA track."""
    from posegen_core.motion import directing

    from . import character

    if obj is None or obj.type != "ARMATURE":
        raise rig_mod.RigError("select a PoseGen rig or a character's armature first")
    first, last = span or key_span(obj, context.scene.frame_current)
    poses = character.motion_of_character(context, obj, [first, last])
    rate = _scene_rate(context, None)
    gen = generator(request.model)
    frames = max(2, int(round((last - first) / rate * gen.fps)) + 1)
    values = {**request.values, "count": 1, "frames": frames, "seconds": None, "path": None, "loop": False,
              "in_place": False, "from_pose": directing.pose_of(poses, 0), "to_pose": directing.pose_of(poses, 1)}
    (motion,) = pipeline.generate(pipeline.Request(values, request.model))
    # As long as the gap between the keys: its rate set so that it spans them exactly.
    motion = Motion.from_rotations(motion.root_translation, motion.local_quat_wxyz, motion.rest_offsets,
                                   (frames - 1) * rate / (last - first), action=motion.action, metadata=motion.metadata)
    (motion,) = pipeline.at_rate([motion], rate)
    # The user's keys stay as they were, the two filled between included (on a character the
    # retargeting would put the pelvis where the feet stand, a centimetre or so off the keyed pose).
    outside = rig_mod.keys_outside(obj, first + 0.5, last - 0.5)
    name = f"{request.values['action']} between {first} and {last} (PoseGen)"
    with _undo_on_error(context):
        if rig_mod.is_posegen_rig(obj):
            offset = rig_mod.Y_UP_TO_Z_UP.T @ np.array(obj.matrix_world)[:3, 3]  # the keys are in the rig's own frame
            motion = Motion.from_rotations(motion.root_translation - offset, motion.local_quat_wxyz,
                                           rig_mod.rest_offsets_of(obj), motion.fps, action=motion.action)
            rig_mod.keep_current_action(obj)
            rig_mod.key_motion(obj, motion, start_frame=first, name=name)
        else:
            yield from character.key_on_character(obj, _in_character_frame(obj, motion), character.bone_map_of(obj),
                                                  first, name)
        rig_mod.add_keys(obj, outside)
    return f"{motion.num_frames - 2} frames of {request.values['action']} between keys {first} and {last} on {obj.name}"
