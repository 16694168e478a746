"""The Blender side of retargeting onto a user's character: read an armature's rest skeleton
for posegen_core.character, keep its bone map on the object (obj.posegen_bones, saved with
the .blend and edited in the panel), key the retargeted pose bones, and read any mapped
armature's animation back as a Motion for PoseGen's writers. The math is in
posegen_core/character.py."""
from __future__ import annotations

import numpy as np

from posegen_core.character import CharacterError, Skeleton, character_to_motion, detect_bone_map, retarget_motion
from posegen_core.motion import Motion
from posegen_core.skeleton import JOINT_NAMES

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


def key_on_character(obj, motion: Motion, bone_map: dict[str, str], start_frame: float, name: str):
    """Retarget the motion onto the armature and key it as a new action (the earlier one
    kept on a muted NLA track): every bone's rotation, the pelvis bone's location."""
    skeleton = skeleton_of(obj)
    # PoseGen's Y-up world -> Blender's Z-up world -> the armature's space (its rotation).
    world = np.array(obj.matrix_world)[:3, :3]
    to_object = np.linalg.inv(world / np.linalg.norm(world, axis=0))
    quats, location = retarget_motion(motion, skeleton, bone_map, to_object @ rig_mod.Y_UP_TO_Z_UP)
    frames = start_frame + np.arange(motion.num_frames, dtype=np.float64)
    pelvis = bone_map["pelvis"]
    mapped = set(bone_map.values())
    channels = []
    for b, bone in enumerate(skeleton.names):
        obj.pose.bones[bone].rotation_mode = "QUATERNION"
        # Bones that only follow their parent hold their rest: a key at each end is enough.
        keyed = slice(None) if bone in mapped else [0, -1]
        for i in range(4):
            channels.append((f'pose.bones["{bone}"].rotation_quaternion', i, bone,
                             np.stack([frames[keyed], quats[keyed, b, i]], 1)))
    for i in range(3):
        channels.append((f'pose.bones["{pelvis}"].location', i, pelvis, np.stack([frames, location[:, i]], 1)))
    rig_mod.keep_current_action(obj)
    action = rig_mod.key_channels(obj, name, channels)
    action["posegen_fps"] = float(motion.fps)
    return action


def check_target(obj) -> None:
    if obj is None or obj.type != "ARMATURE":
        raise CharacterError("select the character's armature first")
    if rig_mod.is_posegen_rig(obj):
        raise CharacterError(f"{obj.name!r} is a PoseGen rig; Generate keys it directly (clear 'On selected rig' for new rigs)")


def motion_of_character(context, obj) -> Motion:
    """The armature's current animation as a Motion in PoseGen's world (its placement, units
    and rest pose included): every scene frame of its action's range, as Blender evaluates the
    bones (keys, constraints, drivers), through its bone map."""
    skeleton = skeleton_of(obj)
    bone_map = bone_map_of(obj)
    action = obj.animation_data.action if obj.animation_data else None
    if action is None:
        raise CharacterError(f"{obj.name} has no animation to export")
    first, last = (int(round(f)) for f in action.frame_range)
    mapped = sorted({skeleton.index(b) for b in bone_map.values()})
    bones = [obj.pose.bones[skeleton.names[b]] for b in mapped]
    scene = context.scene
    posed = np.tile(np.eye(4), (last - first + 1, len(skeleton.names), 1, 1))
    current = scene.frame_current
    try:
        for i, frame in enumerate(range(first, last + 1)):
            scene.frame_set(frame)
            posed[i, mapped] = [np.array(pb.matrix) for pb in bones]
    finally:
        scene.frame_set(current)
    to_world = np.eye(4)
    to_world[:3, :3] = rig_mod.Y_UP_TO_Z_UP.T
    to_world = to_world @ np.array(obj.matrix_world)
    fps = scene.render.fps / scene.render.fps_base
    return character_to_motion(skeleton, bone_map, posed, to_world, fps,
                               action=action.get("posegen_action") or action.name)
