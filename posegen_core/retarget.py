"""Retargeting a clip of any skeleton to the 24 SMPL joints (Y-up metres, canonical facing at
frame 0): a BVH clip, or a PosedClip of world transforms (what the glTF reader builds).

A joint map names, for each SMPL joint, the clip joint at the same place. Known skeletons
(Bandai-Namco, CMU-style, Mixamo-style) are recognised by their names; joints that a
skeleton lacks (spine3, the hands) are made up from their neighbours.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .bvh import BvhClip
from .errors import PoseGenError
from .motion import Motion
from .skeleton import DEFAULT_REST_OFFSETS, JOINT_NAMES, PARENTS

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
# CMU's capture in the naming of its ASF skeleton (as AnimatedDrawings ships it): the same bones
# as CMU_MAP, but "LeftHip" is the thigh and "LeftShoulder" the upper arm (the collar is "LeftCollar").
CMU_ASF_MAP = {
    **_sided({"pelvis": "Hips", "spine1": "lowerback", "spine2": "Chest", "spine3": "Chest2", "neck": "lowerneck",
              "head": "Head", "hip": "{S}Hip", "knee": "{S}Knee", "ankle": "{S}Ankle", "foot": "{S}Toe",
              "collar": "{S}Collar", "shoulder": "{S}Shoulder", "elbow": "{S}Elbow", "wrist": "{S}Wrist"},
             "Left", "Right"),
    "left_hand": "lhand", "right_hand": "rhand",
}
LAFAN1_MAP = _sided(
    {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head",
     "hip": "{S}UpLeg", "knee": "{S}Leg", "ankle": "{S}Foot", "foot": "{S}Toe",
     "collar": "{S}Shoulder", "shoulder": "{S}Arm", "elbow": "{S}ForeArm", "wrist": "{S}Hand"},
    "Left", "Right",
)
UNREAL_MAP = _sided(  # the UE4/UE5 mannequin
    {"pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02", "spine3": "spine_03", "neck": "neck_01",
     "head": "head", "hip": "thigh_{S}", "knee": "calf_{S}", "ankle": "foot_{S}", "foot": "ball_{S}",
     "collar": "clavicle_{S}", "shoulder": "upperarm_{S}", "elbow": "lowerarm_{S}", "wrist": "hand_{S}"},
    "l", "r",
)
RIGIFY_MAP = _sided(  # Blender's human metarig, and its generated rig's DEF-/ORG- bones (names compare without them)
    {"pelvis": "spine", "spine1": "spine.001", "spine2": "spine.002", "spine3": "spine.003", "neck": "spine.004",
     "head": "spine.006", "hip": "thigh.{S}", "knee": "shin.{S}", "ankle": "foot.{S}", "foot": "toe.{S}",
     "collar": "shoulder.{S}", "shoulder": "upper_arm.{S}", "elbow": "forearm.{S}", "wrist": "hand.{S}"},
    "L", "R",
)
POSER_MAP = _sided(  # Poser / DAZ figures (three.js's pirouette.bvh): no head joint, the neck's End Site is the head's top
    {"pelvis": "hip", "spine1": "abdomen", "spine2": "chest", "neck": "neck", "head": "neck End Site",
     "hip": "{S}thigh", "knee": "{S}shin", "ankle": "{S}foot", "foot": "{S}foot End Site",
     "collar": "{S}collar", "shoulder": "{S}shldr", "elbow": "{S}forearm", "wrist": "{S}hand", "hand": "{S}hand End Site"},
    "l", "r",
)
DAZ_GENESIS_MAP = _sided(  # DAZ's Genesis 3 and 8 figures (Diffeomorphic's import into Blender keeps the names)
    {"pelvis": "hip", "spine1": "abdomenLower", "spine2": "abdomenUpper", "spine3": "chestUpper", "neck": "neckLower",
     "head": "head", "hip": "{S}ThighBend", "knee": "{S}Shin", "ankle": "{S}Foot", "foot": "{S}Toe",
     "collar": "{S}Collar", "shoulder": "{S}ShldrBend", "elbow": "{S}ForearmBend", "wrist": "{S}Hand", "hand": "{S}Mid1"},
    "l", "r",
)
SMPL_MAP = {name: name for name in JOINT_NAMES}  # files PoseGen writes with SMPL names
# VRM's humanoid bones at the SMPL joints (VRM 0.x and 1.0 avatars and VRM animations name their
# nodes' roles with them). VRM has no bone at SMPL's hand joint: the middle finger's base is near.
VRM_BONES = _sided(
    {"pelvis": "hips", "spine1": "spine", "spine2": "chest", "spine3": "upperChest", "neck": "neck", "head": "head",
     "hip": "{S}UpperLeg", "knee": "{S}LowerLeg", "ankle": "{S}Foot", "foot": "{S}Toes", "collar": "{S}Shoulder",
     "shoulder": "{S}UpperArm", "elbow": "{S}LowerArm", "wrist": "{S}Hand", "hand": "{S}MiddleProximal"},
    "left", "right",
)
KNOWN_MAPS: dict[str, dict[str, str]] = {
    "bandai-namco": BANDAI_NAMCO_MAP, "cmu": CMU_MAP, "cmu-asf": CMU_ASF_MAP, "mixamo": MIXAMO_MAP, "lafan1": LAFAN1_MAP,
    "unreal": UNREAL_MAP, "rigify": RIGIFY_MAP, "poser": POSER_MAP, "daz-genesis": DAZ_GENESIS_MAP, "vrm": VRM_BONES,
    "smpl": SMPL_MAP,
}
END_SITE = " End Site"  # a map value "JOINT End Site" names the End Site below JOINT

HAND_LENGTH_RATIO = 0.34  # wrist-to-hand over elbow-to-wrist, as in SMPL's neutral body


class RetargetError(PoseGenError):
    """The clip's skeleton cannot be mapped to SMPL-24."""


# Tool prefixes before a joint's own name: Mixamo without its namespace, 3ds Max Biped,
# Rigify's deform/original bones, Character Creator, generic "jnt_".
_PREFIXES = ("mixamorig_", "mixamorig", "bip01 ", "bip01_", "bip001 ", "def-", "org-", "cc_base_", "jnt_")
_SEPARATORS = str.maketrans("", "", " _-.|")


def _plain(name: str) -> str:
    """How joint names compare: 'mixamorig:LeftArm', 'mixamorig_LeftArm', 'DEF-upper_arm.L',
    'CC_Base_L_Thigh', 'Bip01 L Thigh' lose namespace, tool prefix, separators and case
    ('leftarm', 'upperarml', 'lthigh', 'lthigh')."""
    plain = name.rsplit(":", 1)[-1].strip().lower()
    for prefix in _PREFIXES:
        if plain.startswith(prefix) and len(plain) > len(prefix):
            plain = plain[len(prefix):]
            break
    return plain.translate(_SEPARATORS)


def detect_joint_map(names: Sequence[str], where: str) -> dict[str, str]:
    """The known map whose required joints are all among `names` (compared without namespace,
    prefix, separators or case), as {SMPL joint: known name}; errors say which skeleton it
    looks like and what it lacks, naming `where` (a file, an armature)."""
    present = {_plain(n) for n in names}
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
            near = difflib.get_close_matches(_plain(m), [_plain(n) for n in names], n=1, cutoff=0.5)
            hints.append(f"{m}" + (f" (closest there: {next(n for n in names if _plain(n) == near[0])!r})"
                                   if near else ""))
        raise RetargetError(f"{where}: looks like the {closest} skeleton but lacks {', '.join(hints)}; "
                            "pass joint_map={smpl_name: joint_name}")
    raise RetargetError(
        f"{where}: skeleton not recognised ({len(names)} joints: {', '.join(names[:12])}"
        f"{', ...' if len(names) > 12 else ''}); known skeletons: {', '.join(KNOWN_MAPS)}; "
        "pass joint_map={smpl_name: joint_name}"
    )


# Where several names compare equal (Rigify's generated rig holds ORG-thigh.L, DEF-thigh.L and
# controls such as shoulder.L), the one a prefix marks as the original bone wins, then the
# plain name, then the deform copy: ORG- bones follow the metarig's geometry exactly.
_PREFIX_RANK = {"org-": 0, "": 1, "def-": 2}


def _rank(name: str) -> int:
    plain = name.rsplit(":", 1)[-1].strip().lower()
    return next((r for p, r in _PREFIX_RANK.items() if p and plain.startswith(p)), _PREFIX_RANK[""])


def resolve_joint_map(joint_map: dict[str, str], names: Sequence[str]) -> dict[str, str]:
    """{SMPL joint: name as `names` spell it} for the map's joints that are among them (of
    names that compare equal: ORG-, then plain, then DEF-)."""
    by_plain = {_plain(n): n for n in sorted(names, key=_rank, reverse=True)}  # the best rank is written last
    return {smpl: by_plain[_plain(v)] for smpl, v in joint_map.items() if _plain(v) in by_plain}


@dataclasses.dataclass(frozen=True)
class RetargetOptions:
    """How a BVH (or another tool's glTF) skeleton becomes SMPL joints (see retarget_joints):
    None/"auto" lets PoseGen decide."""
    joint_map: dict[str, str] | None = None
    scale: float | None = None
    up: str = "auto"
    keep_first_frame: bool = False

    @classmethod
    def from_json_map(cls, path: str | None, **kw) -> RetargetOptions:
        """Options with the joint map read from a JSON file {SMPL joint: file joint} (None: detect)."""
        if path is None:
            return cls(**kw)
        import json

        try:
            with open(path, encoding="utf-8") as f:
                joint_map = json.load(f)
        except (OSError, ValueError) as e:
            raise RetargetError(f"{path}: not a readable JSON joint map ({e})") from None
        if not isinstance(joint_map, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in joint_map.items()):
            raise RetargetError(f"{path}: a joint map is a JSON object of names, {{\"pelvis\": \"Hips\", ...}}")
        return cls(joint_map=joint_map, **kw)

    def apply(self, clip: BvhClip | PosedClip, **labels) -> Motion:
        return to_smpl24(clip, self.joint_map, self.scale, self.up, self.keep_first_frame, **labels)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


# Metres per file unit of the units motion files come in: metres, centimetres, millimetres,
# inches, feet, and the CMU conversion's unit (1/0.45 inch).
KNOWN_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "foot": 0.3048, "cmu": 0.0254 / 0.45}
LEG_CHAINS = (("left_hip", "left_knee", "left_ankle"), ("right_hip", "right_knee", "right_ankle"))
_BODY_CHAINS = (*LEG_CHAINS, ("pelvis", "spine1", "spine2", "spine3", "neck", "head"))


def chain_length(joints: np.ndarray, chain: tuple[str, ...]) -> float:
    """Mean length (over frames) of a chain of SMPL joints: joints (T, 24, 3)."""
    idx = [JOINT_NAMES.index(n) for n in chain]
    return float(sum(np.linalg.norm(joints[:, b] - joints[:, a], axis=-1).mean() for a, b in zip(idx, idx[1:])))


def guess_scale(joints: np.ndarray) -> float:
    """Metres per file unit from the legs' and spine's bone lengths (T, 24, 3) against SMPL's:
    the nearest known unit (KNOWN_UNITS) when one is within 25%, otherwise the ratio itself."""
    rest = np.zeros((1, len(JOINT_NAMES), 3))
    for j in range(1, len(JOINT_NAMES)):
        rest[0, j] = rest[0, PARENTS[j]] + DEFAULT_REST_OFFSETS[j]
    ours = sum(chain_length(joints, c) for c in _BODY_CHAINS)
    if not ours > 0:
        raise RetargetError("the skeleton's legs and spine have no length; cannot tell its units (pass scale=)")
    ratio = sum(chain_length(rest, c) for c in _BODY_CHAINS) / ours
    unit = min(KNOWN_UNITS.values(), key=lambda u: abs(np.log(u / ratio)))
    return unit if abs(np.log(unit / ratio)) < np.log(1.25) else ratio


# Rotations taking each possible up axis of a file to +Y, keeping handedness.
_TO_Y_UP = {
    "y": np.eye(3), "-y": np.diag([1.0, -1.0, -1.0]),
    "z": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]), "-z": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]),
    "x": np.array([[0, -1.0, 0], [1.0, 0, 0], [0, 0, 1.0]]), "-x": np.array([[0, 1.0, 0], [-1.0, 0, 0], [0, 0, 1.0]]),
}
UP_AXES = ("auto", *_TO_Y_UP)


def detect_up(joints: np.ndarray) -> str:
    """The file axis (y, -y, z, -z, x, -x) that points from the feet to the head, on average over
    the frames. joints (T, 24, 3) in file axes."""
    feet = joints[:, [JOINT_NAMES.index("left_ankle"), JOINT_NAMES.index("right_ankle")]].mean(axis=1)
    v = (joints[:, JOINT_NAMES.index("head")] - feet).mean(axis=0)
    axis = int(np.argmax(np.abs(v)))
    return ("-" if v[axis] < 0 else "") + "xyz"[axis]


def _fill_coincident(out: np.ndarray, index: dict[str, int]) -> None:
    """Joints mapped to a clip joint that sits on its SMPL parent (CMU's LowerBack, Neck and
    Shoulders have OFFSET 0) would make zero-length bones: place them between the parent and
    their SMPL child in SMPL's proportions instead; a hand on its wrist is made up later."""
    size = float(np.ptp(out[0], axis=0).max()) or 1.0
    for j, name in enumerate(JOINT_NAMES):
        if j == 0 or name not in index:
            continue
        parent = PARENTS[j]
        if np.linalg.norm(out[:, j] - out[:, parent], axis=-1).max() > 1e-6 * size:
            continue
        children = [c for c in range(len(JOINT_NAMES)) if PARENTS[c] == j]
        if not children:
            del index[name]  # a leaf (hand): made up from the wrist
            continue
        child = children[0]
        own, nxt = np.linalg.norm(DEFAULT_REST_OFFSETS[j]), np.linalg.norm(DEFAULT_REST_OFFSETS[child])
        out[:, j] = out[:, parent] + own / (own + nxt) * (out[:, child] - out[:, parent])


def _starts_with_reference_pose(joints: np.ndarray) -> bool:
    """Whether frame 0 is a reference pose (a T-pose the capture tool put first, as in the CMU
    conversion) rather than motion: a jump into frame 1 far larger than any later frame step."""
    if len(joints) < 4:
        return False
    steps = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=-1)  # (T-1,) largest joint move
    size = float(np.ptp(joints[1], axis=0).max()) or 1.0
    later = float(np.median(steps[1:]))
    return bool(steps[0] > 0.1 * size and steps[0] > 8 * max(later, 1e-9))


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


@dataclasses.dataclass(frozen=True, eq=False)
class PosedClip:
    """A skeleton's animation as world transforms, in the file's axes and units: what the
    retargeting reads, whatever the format.

    path: where it came from (for messages); names: J joint names; fps.
    world_positions (T, J, 3), world_rotations (T, J, 3, 3) (unscaled).
    rest_bones (J, 3): each joint's offset from its parent joint at rest, in the joint's own
    rest axes (what its rotation carries along: a BVH's OFFSET, whose rest has no rotation).
    root_placed: whether the clip places its root (a BVH root without position channels does
    not: such a clip is stood on its lowest point).
    """

    path: str
    names: tuple[str, ...]
    world_positions: np.ndarray
    world_rotations: np.ndarray
    rest_bones: np.ndarray
    fps: float
    root_placed: bool = True

    @property
    def num_frames(self) -> int:
        return int(self.world_positions.shape[0])


def bvh_to_posed_clip(clip: BvhClip) -> PosedClip:
    """The clip's joints followed by "JOINT End Site" for each End Site (an End Site moves
    with its joint), as world transforms."""
    ends = sorted(clip.end_sites)
    names = tuple(clip.names) + tuple(clip.names[j] + END_SITE for j in ends)
    positions, rotations, bones = clip.world_positions, clip.world_rotations, clip.offsets
    if ends:
        offsets = np.stack([clip.end_sites[j] for j in ends])
        end_pos = clip.world_positions[:, ends] + np.einsum("tjab,jb->tja", clip.world_rotations[:, ends], offsets)
        positions = np.concatenate([positions, end_pos], axis=1)
        rotations = np.concatenate([rotations, clip.world_rotations[:, ends]], axis=1)
        bones = np.concatenate([bones, offsets])
    root_placed = any(c.lower().endswith("position") for c in clip.channels[0])
    return PosedClip(clip.path, names, positions, rotations, bones, clip.fps, root_placed)


def to_smpl24_joints(clip: BvhClip | PosedClip, joint_map: dict[str, str] | None = None, scale: float | None = None,
                     up: str = "auto", keep_first_frame: bool = False) -> np.ndarray:
    """(T, 24, 3) SMPL joint positions in Y-up metres, canonical facing at frame 0 (see retarget_joints)."""
    return retarget_joints(clip, joint_map, scale, up, keep_first_frame)[0]


def retarget_joints(
    clip: BvhClip | PosedClip, joint_map: dict[str, str] | None = None, scale: float | None = None, up: str = "auto",
    keep_first_frame: bool = False,
) -> tuple[np.ndarray, dict]:
    """(T, 24, 3) SMPL joint positions in Y-up metres, canonical facing at frame 0, and what was
    decided on the way ({"joint_map": ..., "scale": metres per unit, "up": file axis,
    "dropped_first_frame": bool, "lifted_to_floor_m": how far a clip whose root has no position
    channels was raised to stand on its lowest point}).

    joint_map: {SMPL joint: clip joint}, default: the known skeleton whose names the clip has.
    scale: metres per file unit, default guessed from the bone lengths (guess_scale).
    up: the file's up axis (y, -y, z, -z, x, -x), "auto" to detect it from the pose.
    keep_first_frame: keep frame 0 even when it is a reference T-pose (dropped by default).
    """
    if isinstance(clip, BvhClip):
        clip = bvh_to_posed_clip(clip)
    names, pos = list(clip.names), clip.world_positions
    joint_map = detect_joint_map(names, clip.path) if joint_map is None else dict(joint_map)
    unknown = sorted(set(joint_map) - set(JOINT_NAMES))
    if unknown:
        raise RetargetError(f"joint_map names unknown SMPL joints {unknown}; valid: {', '.join(JOINT_NAMES)}")
    up = str(up).lower()
    if up not in UP_AXES:
        raise RetargetError(f"unknown up axis {up!r}; valid: {', '.join(UP_AXES)}")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise RetargetError(f"scale must be a positive number of metres per file unit, got {scale!r}")
    by_plain = {_plain(n): i for i, n in enumerate(names)}
    index: dict[str, int] = {}
    for smpl in JOINT_NAMES:
        src = joint_map.get(smpl)
        if src is not None and _plain(src) in by_plain:
            index[smpl] = by_plain[_plain(src)]
        elif smpl not in OPTIONAL_JOINTS:
            raise RetargetError(f"{clip.path}: joint {src or '(unmapped)'!r} for SMPL {smpl} not in the file")
    out = np.zeros((clip.num_frames, len(JOINT_NAMES), 3))
    for smpl, i in index.items():
        out[:, JOINT_NAMES.index(smpl)] = pos[:, i]
    _fill_coincident(out, index)
    if "spine3" not in index:
        out[:, 9] = 0.5 * (out[:, 6] + out[:, 12])
    for side in _SIDES:
        if f"{side}_hand" in index:
            continue
        wrist_i = index[f"{side}_wrist"]
        wrist, elbow = out[:, JOINT_NAMES.index(f"{side}_wrist")], out[:, JOINT_NAMES.index(f"{side}_elbow")]
        # Carry the forearm's rest direction through the wrist's own rotation: keeps wrist flex.
        forearm_rest = _unit(clip.rest_bones[wrist_i])
        direction = np.einsum("tij,j->ti", clip.world_rotations[:, wrist_i], forearm_rest)
        length = HAND_LENGTH_RATIO * np.linalg.norm(wrist[0] - elbow[0])
        out[:, JOINT_NAMES.index(f"{side}_hand")] = wrist + length * direction
    dropped = not keep_first_frame and _starts_with_reference_pose(out)
    if dropped:
        out = out[1:]
    file_up = detect_up(out) if up == "auto" else up
    out = out @ _TO_Y_UP[file_up].T
    if scale is None:
        scale = guess_scale(out)
    out = canonical_facing(out * scale)
    lifted = 0.0
    if not clip.root_placed:
        # A root without position channels (Poser-style files) has no floor: stand the clip on
        # its lowest point.
        lifted = -float(out[..., 1].min())
        out[..., 1] += lifted
    named = {smpl: names[i] for smpl, i in index.items()}
    return out, {"joint_map": named, "scale": float(scale), "up": file_up, "dropped_first_frame": bool(dropped),
                 "lifted_to_floor_m": lifted}


def to_smpl24(
    clip: BvhClip | PosedClip, joint_map: dict[str, str] | None = None, scale: float | None = None, up: str = "auto",
    keep_first_frame: bool = False, **labels
) -> Motion:
    """A BVH or posed clip as a 24-joint SMPL Motion (Y-up metres, faces +Z at frame 0); the options as
    in retarget_joints, whose decisions go into the Motion's metadata ("retarget")."""
    joints, decided = retarget_joints(clip, joint_map, scale, up, keep_first_frame)
    metadata = dict(labels.pop("metadata", {}))
    metadata.setdefault("source", clip.path)
    metadata["retarget"] = decided
    return Motion.from_joints(joints, fps=clip.fps, metadata=metadata, **labels)
