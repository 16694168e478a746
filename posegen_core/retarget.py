"""Retargeting a BVH clip to the 24 SMPL joints (Y-up metres, canonical facing at frame 0).

A joint map names, for each SMPL joint, the clip joint at the same place. Known skeletons
(Bandai-Namco, CMU-style, Mixamo-style) are recognised by their names; joints that a
skeleton lacks (spine3, the hands) are made up from their neighbours.
"""
from __future__ import annotations

import numpy as np

from .bvh import BvhClip
from .errors import PoseGenError
from .motion import Motion
from .skeleton import JOINT_NAMES

# The joints every map must provide; spine3 and the hands may be made up.
OPTIONAL_JOINTS = ("spine3", "left_hand", "right_hand")

_SIDES = ("left", "right")


def _sided(template: dict[str, str], left: str, right: str) -> dict[str, str]:
    """Expand {'x_hip': 'UpLeg{S}'} style templates into both sides."""
    out = {}
    for smpl, src in template.items():
        if "{S}" in src:
            for side, tag in zip(_SIDES, (left, right)):
                out[f"{side}_{smpl}"] = src.replace("{S}", tag)
        else:
            out[smpl] = src
    return out


_LIMBS = ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist", "hand")

BANDAI_NAMCO_MAP = _sided(
    {"pelvis": "Hips", "spine1": "Spine", "spine2": "Chest", "neck": "Neck", "head": "Head",
     "hip": "UpperLeg_{S}", "knee": "LowerLeg_{S}", "ankle": "Foot_{S}", "foot": "Toes_{S}",
     "collar": "Shoulder_{S}", "shoulder": "UpperArm_{S}", "elbow": "LowerArm_{S}", "wrist": "Hand_{S}"},
    "L", "R",
)
MIXAMO_MAP = _sided(
    {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head",
     "hip": "{S}UpLeg", "knee": "{S}Leg", "ankle": "{S}Foot", "foot": "{S}ToeBase",
     "collar": "{S}Shoulder", "shoulder": "{S}Arm", "elbow": "{S}ForeArm", "wrist": "{S}Hand",
     "hand": "{S}HandMiddle1"},
    "Left", "Right",
)
CMU_MAP = _sided(
    {"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck", "head": "Head",
     "hip": "{S}UpLeg", "knee": "{S}Leg", "ankle": "{S}Foot", "foot": "{S}ToeBase",
     "collar": "{S}Shoulder", "shoulder": "{S}Arm", "elbow": "{S}ForeArm", "wrist": "{S}Hand",
     "hand": "{S}FingerBase"},
    "Left", "Right",
)
SMPL_MAP = {name: name for name in JOINT_NAMES}  # files PoseGen writes with SMPL names
KNOWN_MAPS: dict[str, dict[str, str]] = {
    "bandai-namco": BANDAI_NAMCO_MAP, "cmu": CMU_MAP, "mixamo": MIXAMO_MAP, "smpl": SMPL_MAP,
}

HAND_LENGTH_RATIO = 0.34  # wrist-to-hand over elbow-to-wrist, as in SMPL's neutral body


class RetargetError(PoseGenError):
    """The clip's skeleton cannot be mapped to SMPL-24."""


def _plain(name: str) -> str:
    """'mixamorig:LeftArm' -> 'leftarm': names compare without namespace and case."""
    return name.rsplit(":", 1)[-1].lower()


def detect_joint_map(clip: BvhClip) -> dict[str, str]:
    """The known map whose required joints all exist in the clip (names without namespace)."""
    present = {_plain(n) for n in clip.names}
    missing_by_map = {}
    for name, joint_map in KNOWN_MAPS.items():
        required = [v for k, v in joint_map.items() if k not in OPTIONAL_JOINTS]
        missing_by_map[name] = [v for v in required if _plain(v) not in present]
        if not missing_by_map[name]:
            return joint_map
    closest = min(missing_by_map, key=lambda n: len(missing_by_map[n]))
    missing = missing_by_map[closest]
    if len(missing) <= 5:  # one known skeleton, a few joints short: name them and what looks like them
        import difflib

        hints = []
        for m in missing:
            near = difflib.get_close_matches(_plain(m), [_plain(n) for n in clip.names], n=1, cutoff=0.5)
            hints.append(f"{m}" + (f" (closest in the file: {next(n for n in clip.names if _plain(n) == near[0])!r})"
                                   if near else ""))
        raise RetargetError(f"{clip.path}: looks like the {closest} skeleton but lacks {', '.join(hints)}; "
                            "pass joint_map={smpl_name: clip_joint_name}")
    raise RetargetError(
        f"{clip.path}: skeleton not recognised ({len(clip.names)} joints: {', '.join(clip.names[:12])}"
        f"{', ...' if len(clip.names) > 12 else ''}); known skeletons: {', '.join(KNOWN_MAPS)}; "
        "pass joint_map={smpl_name: clip_joint_name}"
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _guess_scale(height: float) -> float:
    """Metres per file unit from the body's height in file units."""
    if height < 3.0:
        return 1.0
    if height < 300.0:
        return 0.01
    return 0.001


def canonical_facing(joints: np.ndarray) -> np.ndarray:
    """Rotate (T, 24, 3) Y-up joints about Y so the body faces +Z at frame 0 and move the
    pelvis to x = z = 0 at frame 0 (height is kept). Returns the new array."""
    across = joints[0, 1] - joints[0, 2] + joints[0, 16] - joints[0, 17]  # hips and shoulders, left minus right
    forward = np.cross(across, [0.0, 1.0, 0.0])
    angle = np.arctan2(forward[0], forward[2])  # heading of forward, measured from +Z towards +X
    c, s = np.cos(-angle), np.sin(-angle)
    rot_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    out = joints @ rot_y.T
    out[..., [0, 2]] -= out[0, 0, [0, 2]]
    return out


def to_smpl24_joints(
    clip: BvhClip, joint_map: dict[str, str] | None = None, scale: float | None = None, up: str = "y"
) -> np.ndarray:
    """(T, 24, 3) SMPL joint positions in Y-up metres, canonical facing at frame 0."""
    joint_map = detect_joint_map(clip) if joint_map is None else dict(joint_map)
    unknown = sorted(set(joint_map) - set(JOINT_NAMES))
    if unknown:
        raise RetargetError(f"joint_map names unknown SMPL joints {unknown}; valid: {', '.join(JOINT_NAMES)}")
    by_plain = {_plain(n): i for i, n in enumerate(clip.names)}
    index: dict[str, int] = {}
    for smpl in JOINT_NAMES:
        src = joint_map.get(smpl)
        if src is not None and _plain(src) in by_plain:
            index[smpl] = by_plain[_plain(src)]
        elif smpl not in OPTIONAL_JOINTS:
            raise RetargetError(f"{clip.path}: joint {src or '(unmapped)'!r} for SMPL {smpl} not in the file")
    pos = clip.world_positions
    out = np.zeros((clip.num_frames, len(JOINT_NAMES), 3))
    for smpl, i in index.items():
        out[:, JOINT_NAMES.index(smpl)] = pos[:, i]
    if "spine3" not in index:
        out[:, 9] = 0.5 * (out[:, 6] + out[:, 12])
    for side in _SIDES:
        if f"{side}_hand" in index:
            continue
        wrist_i = index[f"{side}_wrist"]
        wrist, elbow = out[:, JOINT_NAMES.index(f"{side}_wrist")], out[:, JOINT_NAMES.index(f"{side}_elbow")]
        # Carry the forearm's rest direction through the wrist's own rotation: keeps wrist flex.
        forearm_rest = _unit(clip.offsets[wrist_i])
        direction = np.einsum("tij,j->ti", clip.world_rotations[:, wrist_i], forearm_rest)
        length = HAND_LENGTH_RATIO * np.linalg.norm(wrist[0] - elbow[0])
        out[:, JOINT_NAMES.index(f"{side}_hand")] = wrist + length * direction
    if up.lower() == "z":
        out = out[..., [0, 2, 1]] * np.array([1.0, 1.0, -1.0])
    elif up.lower() != "y":
        raise RetargetError(f"unknown up axis {up!r}; valid: y, z")
    if scale is None:
        scale = _guess_scale(float(np.ptp(out[0, :, 1])))
    out = out * scale
    return canonical_facing(out)


def to_smpl24(
    clip: BvhClip, joint_map: dict[str, str] | None = None, scale: float | None = None, up: str = "y", **labels
) -> Motion:
    """A BVH clip as a 24-joint SMPL Motion (Y-up metres, faces +Z at frame 0)."""
    joints = to_smpl24_joints(clip, joint_map, scale, up)
    metadata = dict(labels.pop("metadata", {}))
    metadata.setdefault("source", clip.path)
    return Motion.from_joints(joints, fps=clip.fps, metadata=metadata, **labels)
