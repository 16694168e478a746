"""The Blender side of retargeting onto a user's character: read an armature's rest skeleton
for posegen_core.motion.character, keep its bone map on the object (obj.posegen_bones, saved with
the .blend and edited in the panel), key the retargeted pose bones, and read any mapped
armature's animation back as a Motion for PoseGen's writers. The math is in
posegen_core/motion/character.py."""
from __future__ import annotations

import contextlib
from collections.abc import Generator, Iterator

import bpy
import numpy as np
from mathutils import Matrix

from posegen_core.geometry import rotations as rot
from posegen_core.geometry.skeleton import JOINT_NAMES, PARENTS
from posegen_core.motion.character import (
    RIGIFY_FK_SWITCHES,
    CharacterError,
    MechanismBone,
    MechanismUnsupported,
    Skeleton,
    character_to_motion,
    control_matrix,
    controls_of,
    detect_bone_map,
    joint_targets,
    retarget_motion,
    rotation_mode_values,
    solve_controls,
)
from posegen_core.motion.motion import Motion

from . import rig as rig_mod


def skeleton_of(obj) -> Skeleton:
    """The armature's rest skeleton in its own space, bones ordered parents first."""
    if obj is None or obj.type != "ARMATURE":
        raise CharacterError(f"{getattr(obj, 'name', None)!r} is not an armature; select the character's armature")
    bones = list(obj.data.bones)
    order, seen = [], set()

    def visit(bone):
        if bone.name in seen:
            return
        if bone.parent is not None:
            visit(bone.parent)
        seen.add(bone.name)
        order.append(bone)

    for bone in bones:
        visit(bone)
    index = {b.name: i for i, b in enumerate(order)}
    return Skeleton(
        names=tuple(b.name for b in order),
        parents=np.array([index[b.parent.name] if b.parent else -1 for b in order]),
        heads=np.array([list(b.head_local) for b in order], np.float64),
        tails=np.array([list(b.tail_local) for b in order], np.float64),
        rest=np.array([[list(row) for row in b.matrix_local.to_3x3()] for b in order], np.float64),
    )


def bone_map_of(obj) -> dict[str, str]:
    """{SMPL joint: bone}: the map kept on the armature, or one detected from its bone names."""
    saved = {pair.joint: pair.bone for pair in obj.posegen_bones if pair.bone}
    return saved or detect_bone_map(skeleton_of(obj), repr(obj.name))


def keep_bone_map(obj, bone_map: dict[str, str]) -> None:
    """Store the map on the armature, one row per SMPL joint (unmapped ones empty)."""
    obj.posegen_bones.clear()
    for joint in JOINT_NAMES:
        pair = obj.posegen_bones.add()
        pair.joint, pair.bone = joint, bone_map.get(joint, "")


def key_on_character(obj, motion: Motion, bone_map: dict[str, str], start_frame: float,
                     name: str) -> Generator[tuple[int, int], None, object]:
    """Retarget the motion onto the armature and key it as a new action (the earlier one
    kept on a muted NLA track): every bone's rotation and the pelvis bone's location, or on a
    control rig (Rigify's generated rig) the controls that move the mapped bones. The motion
    is laid on the character's own axes (the armature object's turn, scale and parent play no
    part), and every bone is keyed in its own rotation mode (Euler keys for an Euler bone), so
    an earlier action keyed in those modes still plays. A generator: yields (frames done,
    frames) while it solves a control rig, returns the action."""
    skeleton = skeleton_of(obj)
    quats, location = retarget_motion(motion, skeleton, bone_map)
    frames = start_frame + np.arange(motion.num_frames, dtype=np.float64)
    controls = controls_of(skeleton.names, bone_map)
    rig_mod.keep_current_action(obj)
    if controls:
        targets = joint_targets(skeleton, bone_map, quats, location)
        channels, note = yield from _control_channels(obj, skeleton, bone_map, controls, targets, frames)
    else:
        note = ""
        modes = [obj.pose.bones[bone].rotation_mode for bone in skeleton.names]
        channels = _bone_channels(skeleton, bone_map, quats, location, frames, modes)
    action = rig_mod.key_channels(obj, name, channels)
    action["posegen_fps"] = float(motion.fps)
    if note:
        action["posegen_control_solve"] = note
    return action


@contextlib.contextmanager
def _deformed_meshes_paused(obj) -> Iterator[None]:
    """While Blender evaluates the rig over and over (a control rig's solve, reading an
    animation back), the meshes it deforms are left out: their armature modifiers on the rig
    are off in the viewport and back on after, so each evaluation poses the bones alone (a
    skinned, subdivided body made the solve 16 times slower)."""
    paused = [m for o in bpy.data.objects if o.type == "MESH" for m in o.modifiers
              if m.type == "ARMATURE" and m.object == obj and m.show_viewport]
    for m in paused:
        m.show_viewport = False
    try:
        yield
    finally:
        for m in paused:
            m.show_viewport = True


_ROTATION_PATHS = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


def _rotation_channels(bone: str, mode: str, quats: np.ndarray, frames: np.ndarray) -> list:
    """Keys of one bone's rotations (T, 4) WXYZ in its rotation mode (rotation_mode_values)."""
    values = rotation_mode_values(quats, mode)
    path = f'pose.bones["{bone}"].{_ROTATION_PATHS.get(mode, "rotation_euler")}'
    return [(path, i, bone, np.stack([frames, values[:, i]], 1)) for i in range(values.shape[1])]


def _bone_channels(skeleton: Skeleton, bone_map: dict[str, str], quats: np.ndarray, location: np.ndarray,
                   frames: np.ndarray, modes: list[str]) -> list:
    """Keys of the retargeted pose itself: every bone's rotation (in its rotation mode), the
    pelvis bone's location."""
    pelvis = bone_map["pelvis"]
    mapped = set(bone_map.values())
    channels = []
    for b, bone in enumerate(skeleton.names):
        # Bones that only follow their parent hold their rest: a key at each end is enough.
        keyed = slice(None) if bone in mapped else [0, -1]
        channels += _rotation_channels(bone, modes[b], quats[keyed, b], frames[keyed])
    for i in range(3):
        channels.append((f'pose.bones["{pelvis}"].location', i, pelvis, np.stack([frames, location[:, i]], 1)))
    return channels


def _control_channels(obj, skeleton: Skeleton, bone_map: dict[str, str], controls: list[tuple[str, str, str]],
                      targets: np.ndarray, frames: np.ndarray) -> Generator[tuple[int, int], None, tuple[list, str]]:
    """Keys of the controls (controls_of) that bring each mapped bone to its target (T, B, 4,
    4): all frames at once from the rig's mechanism (solve_controls, read at rest and checked
    by Blender at three frames: _solve_from_mechanism), or where that model does not hold,
    found by letting Blender evaluate the rig: frame by frame, joint depth by joint depth
    (a control's constraints and parents may hang on the ones above), each control turned by
    the rotation its bone still lacks and moved as its head mode says. Limbs keyed on FK. The
    controls are solved in quaternions and keyed in their own rotation modes, which they keep.
    Yields once the mechanism's solve is checked, or after each frame stepped; returns the
    channels and how they were solved ("mechanism" or "frame by frame: why")."""
    depth = [0] * len(JOINT_NAMES)
    for j in range(1, len(JOINT_NAMES)):
        depth[j] = depth[PARENTS[j]] + 1
    joint_of = {bone: joint for joint, bone in bone_map.items()}
    levels: dict[float, list] = {}
    for bone, control, head in controls:
        # A control turned from the rest pose alone goes first, on its own: the others at its
        # depth may hang on it (Rigify's chest tweak on the chest's FK control) and are solved
        # after Blender re-evaluates.
        level = depth[JOINT_NAMES.index(joint_of[bone])] - (0.5 if head == "rest" else 0.0)
        levels.setdefault(level, []).append(
            (skeleton.index(bone), obj.pose.bones[bone], obj.pose.bones[control], head))
    keyed = [c for level in levels.values() for _, _, c, _ in level]
    ad = obj.animation_data
    switches = [(bone, prop, value) for bone, (prop, value) in RIGIFY_FK_SWITCHES.items() if bone in obj.pose.bones]
    # What is changed by hand below, put back if the solve fails or is cancelled part-way.
    before = ([(pb, pb.rotation_mode, tuple(pb.rotation_quaternion), tuple(pb.rotation_euler),
                tuple(pb.rotation_axis_angle), tuple(pb.location)) for pb in keyed],
              [(bone, prop, obj.pose.bones[bone].get(prop)) for bone, prop, _ in switches])
    try:
        if ad is not None:
            ad.action = None  # nothing may animate the pose while it is set by hand
        for bone, prop, value in switches:
            obj.pose.bones[bone][prop] = value
        for pb in keyed:
            pb.rotation_mode = "QUATERNION"
        view_layer = bpy.context.view_layer
        rotations = np.zeros((len(frames), len(keyed), 4))
        locations = np.zeros((len(frames), len(keyed), 3))
        with _deformed_meshes_paused(obj):
            for pb in keyed:
                pb.rotation_quaternion, pb.location = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            order = [row for level in sorted(levels) for row in levels[level]]
            solved = _solve_from_mechanism(obj, skeleton, order, targets, keyed)
            if isinstance(solved, str):
                note = f"frame by frame: {solved}"
                print(f"[posegen] {obj.name}: {solved}; solving the controls frame by frame")
            else:
                note = "mechanism"
                rotations, locations = solved
                yield len(frames), len(frames)
            for t in range(len(frames) if isinstance(solved, str) else 0):
                for pb in keyed:  # each frame solved from the rest pose, whatever the frame before left
                    pb.rotation_quaternion, pb.location = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
                for level in sorted(levels):
                    view_layer.update()
                    for b, driven, control, head in levels[level]:
                        new = control_matrix(targets[t, b], np.array(driven.matrix), np.array(control.matrix), head,
                                             np.array(driven.bone.matrix_local), np.array(control.bone.matrix_local))
                        control.matrix = Matrix(new.tolist())
                for i, pb in enumerate(keyed):
                    rotations[t, i] = list(pb.rotation_quaternion)
                    locations[t, i] = list(pb.location)
                yield t + 1, len(frames)
    except BaseException:
        for pb, mode, quat, euler, axis_angle, loc in before[0]:
            pb.rotation_mode, pb.rotation_quaternion, pb.location = mode, quat, loc
            pb.rotation_euler, pb.rotation_axis_angle = euler, axis_angle
        for bone, prop, value in before[1]:
            if value is None:
                del obj.pose.bones[bone][prop]
            else:
                obj.pose.bones[bone][prop] = value
        raise
    modes = [mode for _, mode, *_ in before[0]]
    for pb, mode in zip(keyed, modes):  # back to rest, in the control's own mode: the keys hold the motion
        pb.rotation_quaternion, pb.location = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        pb.rotation_mode = mode
    channels = [c for k, (pb, mode) in enumerate(zip(keyed, modes)) for c in _rotation_channels(pb.name, mode, rotations[:, k], frames)]
    located = {control for _, control, head in controls if head not in ("kept", "rest")}
    channels += [(f'pose.bones["{pb.name}"].location', i, pb.name, np.stack([frames, locations[:, k, i]], 1))
                 for k, pb in enumerate(keyed) if pb.name in located for i in range(3)]
    channels += [(f'pose.bones["{bone}"]["{prop}"]', 0, bone, np.array([[frames[0], value]])) for bone, prop, value in switches]
    return channels, note


def _mechanism_of(obj, names: list[str]) -> dict[str, MechanismBone]:
    """The bones named, every bone their parents and constraints hang on, as the rig stands
    now (evaluated): solve_controls' view of the rig's mechanism."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).pose.bones
    bones: dict[str, MechanismBone] = {}
    todo = list(names)
    while todo:
        name = todo.pop()
        if name in bones:
            continue
        pb = obj.pose.bones[name]
        constraints = []
        for con, con_eval in zip(pb.constraints, evaluated[name].constraints):
            if con.mute:
                continue
            target = getattr(con, "subtarget", "") if getattr(con, "target", None) == obj else ""
            spaces = (con.owner_space, getattr(con, "target_space", "WORLD"))
            kind = con.type
            modelled = (target and getattr(con, "head_tail", 0.0) == 0.0 and getattr(con, "mix_mode", "REPLACE") == "REPLACE"
                        and not getattr(con, "use_offset", False) and not getattr(con, "use_bbone_shape", False)
                        and all(getattr(con, f"use_{a}", True) and not getattr(con, f"invert_{a}", False) for a in "xyz"))
            if kind == "COPY_SCALE":  # modelled as taking the target's scale: all are 1 here (checked below)
                modelled = bool(target)
            if kind == "COPY_TRANSFORMS" and spaces == ("LOCAL", "LOCAL"):
                kind = "COPY_TRANSFORMS_LOCAL"
            elif spaces != ("WORLD", "WORLD"):
                modelled = False
            if kind not in ("COPY_TRANSFORMS", "COPY_TRANSFORMS_LOCAL", "COPY_ROTATION", "COPY_SCALE") or not modelled:
                kind = f"{con.type} ({con.name})"
            constraints.append((kind, target, float(con_eval.influence)))
            if target:
                todo.append(target)
        bone = pb.bone
        bones[name] = MechanismBone(
            parent=pb.parent.name if pb.parent else None, rest=np.array(bone.matrix_local), rest_pose=np.array(pb.matrix),
            basis=np.array(pb.matrix_basis), constraints=tuple(constraints),
            inherit_rotation=bool(bone.use_inherit_rotation))
        if pb.parent is not None:
            todo.append(pb.parent.name)
    return bones


def _solve_from_mechanism(obj, skeleton: Skeleton, order: list, targets: np.ndarray, keyed: list):
    """Every frame's controls at once from the rig's mechanism (solve_controls), read with the
    controls at rest; then Blender evaluates the rig at the first, middle and last frames to
    check that each control and the bone it moves land where the model puts them (within
    1e-4 of the rig's size and 1e-4 of a turn's matrix entries). (rotations (T, K, 4) WXYZ,
    locations (T, K, 3)) of the keyed controls, or why not (the rig is then stepped)."""
    view_layer = bpy.context.view_layer
    view_layer.update()
    rows = [(skeleton.names[b], control.name, head) for b, _, control, head in order]
    try:
        bones = _mechanism_of(obj, [name for row in rows for name in row[:2]])
        basis, expected = solve_controls(bones, rows, {driven: targets[:, skeleton.index(driven)] for driven, _, _ in rows})
    except MechanismUnsupported as e:
        return f"its mechanism is not modelled ({e})"
    frames = len(targets)
    rotations = np.zeros((frames, len(keyed), 4))
    locations = np.zeros((frames, len(keyed), 3))
    for k, pb in enumerate(keyed):
        m = basis[pb.name]
        turns = m[:, :3, :3] / np.linalg.norm(m[:, :3, :3], axis=-2, keepdims=True)
        rotations[:, k] = rot.quat_wxyz_sign_continuous(rot.matrix_to_quat_wxyz(turns))
        locations[:, k] = m[:, :3, 3]
    size = float(np.ptp(skeleton.heads, axis=0).max()) or 1.0
    checked = sorted({0, frames // 2, frames - 1})
    for t in checked:
        for k, pb in enumerate(keyed):
            pb.rotation_quaternion, pb.location = rotations[t, k].tolist(), locations[t, k].tolist()
        view_layer.update()
        for name, want in expected.items():
            got = np.array(obj.pose.bones[name].matrix)
            off_head = np.abs(got[:3, 3] - want[t, :3, 3]).max() / size
            off_turn = np.abs(got[:3, :3] - want[t, :3, :3]).max()
            if off_head > 1e-4 or off_turn > 1e-4:
                return (f"the model's {name!r} is off what Blender evaluates at frame {t} ({off_head * size:.2g} of the "
                        f"rig's units, {off_turn:.2g} in its axes)")
    return rotations, locations


def check_target(obj) -> None:
    if obj is None or obj.type != "ARMATURE":
        raise CharacterError("select the character's armature first")
    if rig_mod.is_posegen_rig(obj):
        raise CharacterError(f"{obj.name!r} is a PoseGen rig; Generate keys it directly (clear 'On selected rig' for new rigs)")


def armature_to_world(obj) -> np.ndarray:
    """(4, 4) the armature's space -> PoseGen's world (Y-up metres): the object's placement,
    turn and scale (its parents' included), then Blender's Z-up turned to Y-up."""
    to_world = np.eye(4)
    to_world[:3, :3] = rig_mod.Y_UP_TO_Z_UP.T
    return to_world @ np.array(obj.matrix_world)


def motion_of_character(context, obj, frames: list[int] | None = None) -> Motion:
    """The armature's current animation as a Motion in PoseGen's world (its placement, units
    and rest pose included): every scene frame of its action's range (or the given frames),
    as Blender evaluates the bones (keys, constraints, drivers), through its bone map."""
    skeleton = skeleton_of(obj)
    bone_map = bone_map_of(obj)
    action = obj.animation_data.action if obj.animation_data else None
    if action is None:
        raise CharacterError(f"{obj.name} has no animation to export")
    if frames is None:
        first, last = (int(round(f)) for f in action.frame_range)
        frames = list(range(first, last + 1))
    mapped = sorted({skeleton.index(b) for b in bone_map.values()})
    bones = [obj.pose.bones[skeleton.names[b]] for b in mapped]
    scene = context.scene
    posed = np.tile(np.eye(4), (len(frames), len(skeleton.names), 1, 1))
    current = scene.frame_current
    try:
        with _deformed_meshes_paused(obj):
            for i, frame in enumerate(frames):
                scene.frame_set(frame)
                posed[i, mapped] = [np.array(pb.matrix) for pb in bones]
    finally:
        scene.frame_set(current)
    fps = scene.render.fps / scene.render.fps_base
    return character_to_motion(skeleton, bone_map, posed, armature_to_world(obj), fps,
                               action=action.get("posegen_action") or action.name)
