"""The Blender side of PoseGen: a 24-bone armature for a Motion and its keyframes.

Bones run from joint to joint (kinematics.bone_tails), so the skeleton reads in Pose mode.
A bone's rest orientation B (in posegen_core's Y-up axes, read back from Blender) is then
not the identity, so a Motion's parent-relative quaternion q is keyed as B^-1 q B
(kinematics.local_to_bone_quat_wxyz), and the pelvis location, the root translation less its
rest position, as B^-1 of it. Rigs built before joint-to-joint bones (bones pointing up,
B = identity) read and key the same way.

Keys are written in bulk (foreach_set on keyframe points), on layered actions with slots
(Blender 4.4 and later) or on action.fcurves (3.4 to 4.3).
"""
from __future__ import annotations

import bpy
import numpy as np

from posegen_core.errors import PoseGenError
from posegen_core.geometry.kinematics import bone_tails, bone_to_local_quat_wxyz, local_to_bone_quat_wxyz, rest_joint_positions
from posegen_core.geometry.rotations import quat_wxyz_multiply, quat_wxyz_to_matrix
from posegen_core.geometry.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS
from posegen_core.motion.directing import ROOT_BONE, has_root_motion, pelvis_under_root, root_motion_track
from posegen_core.motion.motion import Motion

RIG_TAG = "posegen_rig"  # custom property that marks an armature as a PoseGen rig
LINEAR = 1  # the enum value of 'LINEAR' in Keyframe.interpolation

# Y-up posegen_core coordinates -> Blender Z-up: (x, y, z) -> (x, -z, y).
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class RigError(PoseGenError):
    """The object is not a PoseGen rig, or its data cannot be read back."""


def layered_actions() -> bool:
    """True on Blender 4.4+ (actions with slots and layers)."""
    return bpy.app.version >= (4, 4, 0)


ROOT_TAG = "posegen_root_motion"  # custom property: the rig has a root bone above the pelvis
ROOT_TAIL = (0.0, -0.25, 0.0)  # the root bone points forward on the floor (Blender's -Y, PoseGen's +Z)


def build_rig(motion: Motion, name: str = "PoseGen rig", collection=None):
    """A new armature object for the motion's rest skeleton (no animation yet), in
    `collection` (default: the active one); a motion with root motion gets a root bone on the
    floor that the pelvis hangs from (directing.root_motion_track)."""
    collection = collection or bpy.context.collection
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    collection.objects.link(obj)
    obj[RIG_TAG] = 1
    obj["posegen_rest_offsets"] = [float(v) for v in motion.rest_offsets.reshape(-1)]
    bind = rest_joint_positions(motion.rest_offsets) @ Y_UP_TO_Z_UP.T
    tails = bone_tails(motion.rest_offsets) @ Y_UP_TO_Z_UP.T
    view_layer = bpy.context.view_layer
    previous = view_layer.objects.active
    view_layer.objects.active = obj
    rooted = has_root_motion(motion)
    if rooted:
        obj[ROOT_TAG] = 1
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        bones: list = []
        root = None
        if rooted:
            root = arm.edit_bones.new(ROOT_BONE)
            root.head, root.tail, root.roll = (0.0, 0.0, 0.0), ROOT_TAIL, 0.0
        for j in range(NUM_JOINTS):
            b = arm.edit_bones.new(JOINT_NAMES[j])
            b.head = bind[j]
            b.tail = tails[j]
            b.roll = 0.0
            if j:
                b.parent = bones[PARENTS[j]]  # not connected: the rig's joints may translate apart
            elif root is not None:
                b.parent = root
            bones.append(b)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = previous
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    arm.display_type = "OCTAHEDRAL"
    obj.show_in_front = True
    return obj


def bone_rest_of(obj, names=JOINT_NAMES) -> np.ndarray:
    """(len(names), 3, 3) each bone's rest orientation in posegen_core's Y-up axes (columns:
    the bone's x, y, z), from Blender's rest matrices."""
    z_up = np.array([[list(r) for r in obj.data.bones[n].matrix_local.to_3x3()] for n in names])
    return Y_UP_TO_Z_UP.T @ z_up


def has_root_bone(obj) -> bool:
    return ROOT_TAG in obj.keys() and ROOT_BONE in obj.pose.bones


def rest_offsets_of(obj) -> np.ndarray:
    """(24, 3) rest offsets a PoseGen rig was built with."""
    return np.asarray(obj["posegen_rest_offsets"], dtype=np.float64).reshape(NUM_JOINTS, 3)


def is_posegen_rig(obj) -> bool:
    return obj is not None and obj.type == "ARMATURE" and RIG_TAG in obj.keys() and \
        all(n in obj.pose.bones for n in JOINT_NAMES)


def _channels(motion: Motion, start_frame: float, bone_rest: np.ndarray,
              root_rest: np.ndarray | None = None) -> list[tuple[str, int, str, np.ndarray]]:
    """(data path, index, bone, keys (T, 2) of frame and value) for every animated channel:
    one key per frame of the motion, from start_frame; bone_rest (24, 3, 3) as bone_rest_of;
    root_rest (3, 3): the root bone's, on a rig with one (the pelvis then keyed relative to it)."""
    frames = start_frame + np.arange(motion.num_frames, dtype=np.float64)
    bind = rest_joint_positions(motion.rest_offsets)
    pelvis, local = motion.root_translation, motion.local_quat_wxyz
    out = []
    if root_rest is not None:
        root_position, root_quat = root_motion_track(motion)
        pelvis, pelvis_quat = pelvis_under_root(motion, root_position, root_quat)
        local = local.copy()
        local[:, 0] = pelvis_quat
        root_location = root_position @ root_rest
        root_rotation = local_to_bone_quat_wxyz(root_quat, root_rest)
        out += [(f'pose.bones["{ROOT_BONE}"].location', i, ROOT_BONE, np.stack([frames, root_location[:, i]], 1))
                for i in range(3)]
        out += [(f'pose.bones["{ROOT_BONE}"].rotation_quaternion', i, ROOT_BONE, np.stack([frames, root_rotation[:, i]], 1))
                for i in range(4)]
    location = (pelvis - bind[0]) @ bone_rest[0]  # B^-1 v for each row v
    quats = local_to_bone_quat_wxyz(local, bone_rest)
    for i in range(3):
        out.append(('pose.bones["pelvis"].location', i, "pelvis", np.stack([frames, location[:, i]], 1)))
    for j, name in enumerate(JOINT_NAMES):
        for i in range(4):
            out.append((f'pose.bones["{name}"].rotation_quaternion', i, name,
                        np.stack([frames, quats[:, j, i]], 1)))
    return out


def new_action(obj, name: str):
    """A new action assigned to obj; returns it and a function (path, index, group) -> F-curve."""
    action = bpy.data.actions.new(name)
    if obj.animation_data is None:
        obj.animation_data_create()
    if layered_actions():
        slot = action.slots.new(id_type="OBJECT", name=obj.name)
        strip = action.layers.new("PoseGen").strips.new(type="KEYFRAME")
        bag = strip.channelbag(slot, ensure=True)
        obj.animation_data.action = action
        obj.animation_data.action_slot = slot
        groups = {}

        def new_fcurve(path, index, group):
            fc = bag.fcurves.new(path, index=index)
            if group not in groups:
                groups[group] = bag.groups.new(group)
            fc.group = groups[group]
            return fc
    else:
        obj.animation_data.action = action

        def new_fcurve(path, index, group):
            return action.fcurves.new(path, index=index, action_group=group)
    return action, new_fcurve


def key_channels(obj, name: str, channels):
    """A new action on obj keyed in bulk, linearly: channels are (data path, index, group,
    keys (T, 2) of frame and value); returns the action."""
    action, new_fcurve = new_action(obj, name)
    for path, index, group, keys in channels:
        fc = new_fcurve(path, index, group)
        fc.keyframe_points.add(len(keys))
        fc.keyframe_points.foreach_set("co", keys.astype(np.float32).ravel())
        fc.keyframe_points.foreach_set("interpolation", np.full(len(keys), LINEAR, dtype=np.int32))
        fc.update()
    return action


def thin_keys(obj, every: int, start_frame: float, scale_m: float = 1.0) -> dict[str, float]:
    """Keep every `every`-th key of the current action from start_frame (and its last), Bezier
    (auto-clamped) between them, for an animator to edit; returns what it costs against the
    full keys, Blender's curves evaluated at every frame: {"rotation_deg": the largest turn of
    a bone away from its full-rate rotation, "location_m": the largest shift of a bone (its
    location channels, in metres by the object's scale `scale_m`)}."""
    _, fcurves = rig_fcurves(obj)
    full: dict[tuple[str, int], np.ndarray] = {}
    for fc in fcurves:
        co = np.zeros(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        keys = co.reshape(-1, 2).astype(np.float64)
        full[(fc.data_path, fc.array_index)] = keys
        last = keys[:, 0].max()
        kept = [i for i, f in enumerate(keys[:, 0]) if round(f - start_frame) % every == 0 or f == last]
        for i in sorted(set(range(len(keys))) - set(kept), reverse=True):
            fc.keyframe_points.remove(fc.keyframe_points[i], fast=True)
        for kp in fc.keyframe_points:
            kp.interpolation = "BEZIER"
            kp.handle_left_type = kp.handle_right_type = "AUTO_CLAMPED"
        fc.update()
    by_path = {(fc.data_path, fc.array_index): fc for fc in fcurves}
    evaluated = {k: np.array([by_path[k].evaluate(f) for f in keys[:, 0]]) for k, keys in full.items()}
    rotation, location = 0.0, 0.0
    for path in {p for p, _ in full}:
        want = np.stack([full[(path, i)][:, 1] for i in range(4) if (path, i) in full], axis=-1)
        got = np.stack([evaluated[(path, i)] for i in range(4) if (path, i) in full], axis=-1)
        if path.endswith("rotation_quaternion") and want.shape[-1] == 4:
            got = got / np.linalg.norm(got, axis=-1, keepdims=True)
            dot = np.clip(np.abs(np.sum(want / np.linalg.norm(want, axis=-1, keepdims=True) * got, axis=-1)), 0.0, 1.0)
            rotation = max(rotation, float(np.degrees(2 * np.arccos(dot)).max()))
        elif path.endswith(("rotation_euler", "rotation_axis_angle")):
            rotation = max(rotation, float(np.degrees(np.abs(got - want)).max()))
        elif path.endswith("location"):
            location = max(location, float(np.linalg.norm(got - want, axis=-1).max() * scale_m))
    return {"rotation_deg": rotation, "location_m": location}


def keyed_frames(obj) -> list[int]:
    """The whole frames the current action holds keys on, in order."""
    _, fcurves = rig_fcurves(obj)
    return sorted({int(round(kp.co[0])) for fc in fcurves for kp in fc.keyframe_points})


def keys_outside(obj, first: float, last: float) -> list[tuple[str, int, str, np.ndarray]]:
    """The current action's keys before `first` and after `last`, per F-curve: (data path,
    index, group, keys (K, 2) of frame and value), as key_channels takes them."""
    _, fcurves = rig_fcurves(obj)
    out = []
    for fc in fcurves:
        co = np.zeros(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        keys = co.reshape(-1, 2).astype(np.float64)
        keys = keys[(keys[:, 0] < first - 1e-3) | (keys[:, 0] > last + 1e-3)]
        if len(keys):
            out.append((fc.data_path, fc.array_index, fc.group.name if fc.group else "", keys))
    return out


def add_keys(obj, channels) -> None:
    """Merge keys (key_channels' channels) into the current action, linearly: each into its
    F-curve, made where the action has none yet."""
    action, fcurves = rig_fcurves(obj)
    by_path = {(fc.data_path, fc.array_index): fc for fc in fcurves}
    for path, index, group, keys in channels:
        fc = by_path.get((path, index))
        if fc is None:
            grouped = {"action_group": group} if group and not layered_actions() else {}
            fc = fcurves.new(path, index=index, **grouped)
        for frame, value in keys.tolist():
            fc.keyframe_points.insert(frame, value, options={"FAST"}).interpolation = "LINEAR"
        fc.update()


def key_motion(obj, motion: Motion, start_frame: float = 0.0, name: str | None = None):
    """Key the motion on a PoseGen rig as a new action, in bulk, frame i of the motion on
    scene frame start_frame + i (resample the motion to the scene's rate first); returns the
    action. The action records the motion's labels and rate, so that reading it back gives
    the same animation names as the command line."""
    if has_root_motion(motion) != has_root_bone(obj):
        raise RigError(f"{obj.name} {'has' if has_root_bone(obj) else 'has no'} root bone; generate root motion "
                       f"{'on it' if has_root_bone(obj) else 'as a new rig'} to match")
    root_rest = bone_rest_of(obj, [ROOT_BONE])[0] if has_root_bone(obj) else None
    action = key_channels(obj, name or (motion.action or "PoseGen"), _channels(motion, start_frame, bone_rest_of(obj), root_rest))
    action["posegen_fps"] = float(motion.fps)
    action["posegen_action"] = motion.action or ""
    action["posegen_style"] = motion.style or ""
    return action


def keep_current_action(obj) -> None:
    """Before a new action replaces obj's: the current one gets a fake user (it survives save
    and reload with no object using it) and a strip on a muted NLA track (it stays in view in
    the NLA editor, ready to be unmuted or blended)."""
    ad = obj.animation_data
    if ad is None or ad.action is None:
        return
    action = ad.action
    action.use_fake_user = True
    track = ad.nla_tracks.new()
    track.name = f"PoseGen: {action.name}"
    start = int(action.frame_range[0])
    strip = track.strips.new(action.name, start, action)
    if layered_actions() and ad.action_slot is not None:
        strip.action_slot = ad.action_slot
    track.mute = True


def add_body(rig):
    """The capsule body of exporters/body.py as a mesh skinned to the rig (vertex groups named
    after the bones, an Armature modifier); returns the mesh object."""
    from posegen.exporters.body import body_mesh

    verts, _normals, faces, joint = body_mesh(rest_offsets_of(rig))
    verts = verts @ Y_UP_TO_Z_UP.T
    mesh = bpy.data.meshes.new(rig.name + " body")
    mesh.from_pydata(verts.tolist(), [], faces.tolist())
    mesh.update()
    mesh.validate()
    body = bpy.data.objects.new(mesh.name, mesh)
    for coll in rig.users_collection:
        coll.objects.link(body)
    for j, name in enumerate(JOINT_NAMES):
        members = np.nonzero(joint == j)[0].tolist()
        if members:
            body.vertex_groups.new(name=name).add(members, 1.0, "REPLACE")
    body.parent = rig
    body.modifiers.new("PoseGen rig", "ARMATURE").object = rig
    return body


def rig_fcurves(obj):
    """The F-curves of the rig's current action (either API)."""
    ad = obj.animation_data
    if ad is None or ad.action is None:
        raise RigError(f"{obj.name} has no animation to export")
    if layered_actions():
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
        if bag is None:
            raise RigError(f"{obj.name}'s action has no keys for it")
        return ad.action, bag.fcurves
    return ad.action, ad.action.fcurves


def motion_from_rig(obj) -> Motion:
    """Read a PoseGen rig's current action back as a Motion (the keys as they are now)."""
    if not is_posegen_rig(obj):
        raise RigError(f"{getattr(obj, 'name', None)!r} is not a PoseGen rig (select one made by PoseGen)")
    action, fcurves = rig_fcurves(obj)
    rest = rest_offsets_of(obj)
    by_path = {(fc.data_path, fc.array_index): fc for fc in fcurves}
    pelvis = by_path.get(('pose.bones["pelvis"].location', 0))
    if pelvis is None:
        raise RigError(f"{obj.name}'s action was not made by PoseGen (no pelvis location keys)")
    count = len(pelvis.keyframe_points)
    co = np.zeros(2 * count, dtype=np.float32)
    pelvis.keyframe_points.foreach_get("co", co)
    keyed = co[0::2]
    # Keys on every frame are read as they are; thinned keys (Key every N) as Blender's curves
    # give every frame between the first and the last.
    every_frame = count < 2 or np.allclose(np.diff(keyed), 1.0, atol=1e-4)
    frames = keyed if every_frame else np.arange(round(keyed[0]), round(keyed[-1]) + 1, dtype=np.float64)

    def values(path: str, index: int) -> np.ndarray:
        fc = by_path.get((path, index))
        if fc is None or len(fc.keyframe_points) != count:
            raise RigError(f"{obj.name}: channel {path}[{index}] is missing or keyed on other frames")
        if not every_frame:
            return np.array([fc.evaluate(f) for f in frames])
        values = np.zeros(2 * count, dtype=np.float32)
        fc.keyframe_points.foreach_get("co", values)
        return values[1::2].astype(np.float64)

    bone_rest = bone_rest_of(obj)
    location = np.stack([values('pose.bones["pelvis"].location', i) for i in range(3)], 1) @ bone_rest[0].T
    bone_quats = np.stack([np.stack([values(f'pose.bones["{n}"].rotation_quaternion', i) for i in range(4)], 1)
                           for n in JOINT_NAMES], 1)
    quats = bone_to_local_quat_wxyz(bone_quats, bone_rest)
    root = location + rest_joint_positions(rest)[0]
    metadata = {}
    if has_root_bone(obj):  # the pelvis hangs from the root bone: back to the world
        root_rest = bone_rest_of(obj, [ROOT_BONE])[0]
        root_position = np.stack([values(f'pose.bones["{ROOT_BONE}"].location', i) for i in range(3)], 1) @ root_rest.T
        root_quat = bone_to_local_quat_wxyz(
            np.stack([values(f'pose.bones["{ROOT_BONE}"].rotation_quaternion', i) for i in range(4)], 1), root_rest)
        root = root_position + np.einsum("tij,tj->ti", quat_wxyz_to_matrix(root_quat), root)
        quats[:, 0] = quat_wxyz_multiply(root_quat, quats[:, 0])
        metadata["root_motion"] = True
    fps = float(action.get("posegen_fps", bpy.context.scene.render.fps / bpy.context.scene.render.fps_base))
    return Motion.from_rotations(root, quats, rest, fps, action=action.get("posegen_action") or action.name,
                                 style=action.get("posegen_style") or None, metadata=metadata)
