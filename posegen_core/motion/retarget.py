"""Retargeting a clip of any skeleton to the 24 SMPL joints (Y-up metres, canonical facing at
frame 0): a BVH clip, or a PosedClip of world transforms (what the glTF reader builds).

A joint map names, for each SMPL joint, the clip joint at the same place. Known skeletons
(Bandai-Namco, CMU-style, Mixamo-style) are recognised by their names; joints that a
skeleton lacks (spine3, the hands) are made up from their neighbours.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from ..errors import PoseGenError
from ..geometry.kinematics import rest_joint_positions
from ..geometry.skeleton import DEFAULT_REST_OFFSETS, JOINT_NAMES, PARENTS
from .motion import Motion

# The joints every character map must provide; spine3 and the hands may be made up.
OPTIONAL_JOINTS = ("spine3", "left_hand", "right_hand")
# The joints a clip must provide (with the neck or the head); the rest are inferred from their
# neighbours when the clip lacks them (_infer_missing) and listed in metadata["retarget"]["inferred"].
REQUIRED_CLIP_JOINTS = tuple(f"{s}_{j}" for s in ("left", "right")
                             for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")) + ("pelvis",)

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
# The limbs of MotionBuilder's naming, which Mixamo, CMU's BVH conversion and LAFAN1 keep.
_MOTIONBUILDER_LIMBS = {"hip": "{S}UpLeg", "knee": "{S}Leg", "ankle": "{S}Foot", "collar": "{S}Shoulder",
                        "shoulder": "{S}Arm", "elbow": "{S}ForeArm", "wrist": "{S}Hand"}
MIXAMO_MAP = _sided(
    {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head",
     **_MOTIONBUILDER_LIMBS, "foot": "{S}ToeBase", "hand": "{S}HandMiddle1"},
    "Left", "Right",
)
CMU_MAP = _sided(
    {"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck", "head": "Head",
     **_MOTIONBUILDER_LIMBS, "foot": "{S}ToeBase", "hand": "{S}FingerBase"},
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
     **_MOTIONBUILDER_LIMBS, "foot": "{S}Toe"},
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


def detect_joint_map(names: Sequence[str], where: str, parents: Sequence[int] | None = None,
                     positions: np.ndarray | None = None) -> dict[str, str]:
    """The known map whose required joints are all among `names` (compared without namespace,
    prefix, separators or case), as {SMPL joint: known name}; else, given the tree (`parents`,
    one index per name, -1 for a root; `positions` (T, J, 3) to choose among spine joints), the
    joints that the tree and the names' words find
    (skeleton_roles.structural_map: a skeleton with fewer joints, whose missing ones the
    retargeting infers). Errors say which skeleton it looks like and what it lacks, naming
    `where` (a file, an armature)."""
    present = {_plain(n) for n in names}
    missing_by_map = {}
    for name, joint_map in KNOWN_MAPS.items():
        required = [v for k, v in joint_map.items() if k not in OPTIONAL_JOINTS]
        missing_by_map[name] = [v for v in required if _plain(v) not in present]
        if not missing_by_map[name]:
            return joint_map
    why = ""
    if parents is not None:
        from .skeleton_roles import structural_map

        found, why_not = structural_map(names, parents, positions)
        if found:
            return found
        why = f" ({why_not})"
    closest = min(missing_by_map, key=lambda n: len(missing_by_map[n]))
    missing = missing_by_map[closest]
    if len(missing) <= 5:  # one known skeleton, a few joints short: name them and what looks like them
        import difflib

        hints = []
        for m in missing:
            near = difflib.get_close_matches(_plain(m), [_plain(n) for n in names], n=1, cutoff=0.5)
            hints.append(f"{m}" + (f" (closest there: {next(n for n in names if _plain(n) == near[0])!r})"
                                   if near else ""))
        raise RetargetError(f"{where}: looks like the {closest} skeleton but lacks {', '.join(hints)}{why}; "
                            "pass joint_map={smpl_name: joint_name}")
    raise RetargetError(
        f"{where}: skeleton not recognised{why} ({len(names)} joints: {', '.join(names[:12])}"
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


# SMPL joint pairs that a rig holds at a fixed distance: its bones, and the children of its two
# branching joints (the pelvis's and spine3's frames are made of them).
_RIGID_PAIRS = tuple((JOINT_NAMES[PARENTS[j]], JOINT_NAMES[j]) for j in range(1, len(JOINT_NAMES))) + (
    ("left_hip", "right_hip"), ("left_hip", "spine1"), ("right_hip", "spine1"),
    ("left_collar", "right_collar"), ("left_collar", "neck"), ("right_collar", "neck"))


def _non_rigidity(clip: PosedClip, joint_map: dict[str, str]) -> float:
    """How far (file units, the worst over the pairs) the distance between two mapped joints that
    an SMPL rig keeps apart by a fixed length changes over the clip: 0 when a rig can follow the
    mapped joints exactly."""
    by_plain = {_plain(n): i for i, n in enumerate(clip.names)}
    index = {k: by_plain[_plain(v)] for k, v in joint_map.items() if _plain(v) in by_plain}
    worst = 0.0
    for a, b in _RIGID_PAIRS:
        if a in index and b in index:
            d = np.linalg.norm(clip.world_positions[:, index[a]] - clip.world_positions[:, index[b]], axis=-1)
            worst = max(worst, float(np.ptp(d)))
    return worst


def _most_rigid_map(clip: PosedClip, known: dict[str, str]) -> dict[str, str]:
    """The detected map, or the one the skeleton's tree gives (skeleton_roles.structural_map)
    when a known naming scheme maps the joints of this file less rigidly (FAIR's Mixamo names
    with a Spine3 joint where the arms branch, CMU's Neck and Neck1): the map whose joints a
    rig can follow exactly."""
    if clip.parents is None or known not in KNOWN_MAPS.values():
        return known
    from .skeleton_roles import structural_map

    tree, _ = structural_map(clip.names, clip.parents, clip.world_positions)
    size = float(np.ptp(clip.world_positions[0], axis=0).max())
    worst = _non_rigidity(clip, known)
    if tree and worst > 1e-4 * size and _non_rigidity(clip, tree) < 0.5 * worst:
        return tree
    return known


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

    def apply(self, clip: PosedClip | Posable, **labels) -> Motion:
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


def guess_scale(joints: np.ndarray, declared: Sequence[float] = ()) -> float:
    """Metres per file unit from the legs' and spine's bone lengths (T, 24, 3) against SMPL's:
    of the units the file can only be in (`declared`: glTF's metres; metres or centimetres for
    a file in SMPL's names, as PoseGen writes them), the nearest to that ratio when within a
    factor of 2 of it (a child, a stylised character such as Cesium Man, 1.5 m tall with short
    legs); else the nearest known unit (KNOWN_UNITS) when one is within 25%, otherwise the ratio
    itself."""
    rest = rest_joint_positions(DEFAULT_REST_OFFSETS)[None]
    ours = sum(chain_length(joints, c) for c in _BODY_CHAINS)
    if not ours > 0:
        raise RetargetError("the skeleton's legs and spine have no length; cannot tell its units (pass scale=)")
    ratio = sum(chain_length(rest, c) for c in _BODY_CHAINS) / ours
    near = min(declared, key=lambda u: abs(np.log(u / ratio)), default=None)
    if near is not None and abs(np.log(near / ratio)) < np.log(2.0):
        return near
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
    Shoulders have OFFSET 0), or on its other side's (a Biovision collar at the neck's base),
    would make zero-length bones or no left-to-right axis: place them between the parent and
    their SMPL child in SMPL's proportions instead; a hand on its wrist is made up later."""
    size = float(np.ptp(out[0], axis=0).max()) or 1.0

    def apart(a: int, b: int) -> bool:
        return bool(np.linalg.norm(out[:, a] - out[:, b], axis=-1).max() > 1e-6 * size)

    def on_mirror(name: str) -> bool:
        mirror = name.replace("left_", "right_") if name.startswith("left_") else name.replace("right_", "left_")
        return mirror != name and mirror in index and not apart(JOINT_NAMES.index(name), JOINT_NAMES.index(mirror))

    fill = [j for j, name in enumerate(JOINT_NAMES)
            if j and name in index and (not apart(j, PARENTS[j]) or on_mirror(name))]
    for j in fill:  # parents before children (JOINT_NAMES is in tree order)
        name, parent = JOINT_NAMES[j], PARENTS[j]
        children = [c for c in range(len(JOINT_NAMES)) if PARENTS[c] == j]
        if not children:
            del index[name]  # a leaf (hand): made up from the wrist
            continue
        child = children[0]
        own, nxt = np.linalg.norm(DEFAULT_REST_OFFSETS[j]), np.linalg.norm(DEFAULT_REST_OFFSETS[child])
        out[:, j] = out[:, parent] + own / (own + nxt) * (out[:, child] - out[:, parent])


def _attach(out: np.ndarray, j: int, frame_joint: int, clip: PosedClip, at: np.ndarray, t: int, base: int) -> None:
    """Place SMPL joint j at point `at` (file axes) in frame t and carry it with the clip's joint
    `frame_joint` through the other frames (a point fixed in that joint's frame, as a bone would
    be): the SMPL bones to and from it keep their length whenever its neighbours move rigidly
    with that joint. `base` is the SMPL joint whose position is the frame's origin."""
    rot = clip.world_rotations[:, frame_joint]
    local = rot[t].T @ (at - out[t, base])
    out[:, j] = out[:, base] + np.einsum("tij,j->ti", rot, local)


# The SMPL chain through the trunk: a joint missing between two found ones is placed evenly
# between them (spine3 halfway between spine2 and the neck, as the Bandai-Namco skeleton needs).
_TRUNK = ("pelvis", "spine1", "spine2", "spine3", "neck", "head")
FOOT_LENGTH_RATIO = float(np.linalg.norm(DEFAULT_REST_OFFSETS[10]) / (np.linalg.norm(DEFAULT_REST_OFFSETS[4])
                                                                     + np.linalg.norm(DEFAULT_REST_OFFSETS[7])))
ANKLE_HEIGHT_RATIO = 0.08 / 0.79  # SMPL's ankle above the floor over its leg (hip to ankle)


def _infer_missing(out: np.ndarray, index: dict[str, int], clip: PosedClip, up: np.ndarray) -> None:
    """Make up, in place, the SMPL joints that `index` (SMPL joint -> clip joint) lacks, each
    carried rigidly by a found joint's frame (_attach): trunk joints between found ones evenly
    spaced (a head beyond the neck along the spine), collars halfway between spine3 and the
    upper arm, hands along the forearm's rest direction carried by the wrist (HAND_LENGTH_RATIO),
    toes ahead of the ankle in the foot's direction at rest (its End Site or child, else the
    body's forward), down to the floor (the clip's lowest point over all frames) but no
    further than SMPL's foot proportion allows. `up` is the file's up axis as a vector."""
    J = {n: k for k, n in enumerate(JOINT_NAMES)}
    found = [n for n in _TRUNK if n in index]
    for a, b in zip(found, found[1:]):
        ia, ib = _TRUNK.index(a), _TRUNK.index(b)
        for k in range(ia + 1, ib):
            f = (k - ia) / (ib - ia)
            at = out[0, J[a]] + f * (out[0, J[b]] - out[0, J[a]])
            _attach(out, J[_TRUNK[k]], index[a], clip, at, 0, J[a])
    top = found[-1]
    for k in range(_TRUNK.index(top) + 1, len(_TRUNK)):  # only the head can be missing above the last found
        below = found[-2] if len(found) > 1 else "pelvis"
        at = out[0, J[top]] + 0.5 * (out[0, J[top]] - out[0, J[below]])
        _attach(out, J[_TRUNK[k]], index[top], clip, at, 0, J[top])
    for side in _SIDES:
        collar, shoulder = J[f"{side}_collar"], J[f"{side}_shoulder"]
        if f"{side}_collar" not in index:
            at = 0.5 * (out[0, J["spine3"]] + out[0, shoulder])
            holder = "spine3" if "spine3" in index else found[0]
            _attach(out, collar, index[holder], clip, at, 0, J["spine3"])
        if f"{side}_hand" not in index:
            wrist_i = index[f"{side}_wrist"]
            wrist, elbow = out[:, J[f"{side}_wrist"]], out[:, J[f"{side}_elbow"]]
            # Carry the forearm's rest direction through the wrist's own rotation: keeps wrist flex.
            forearm_rest = _unit(clip.rest_bones[wrist_i])
            direction = np.einsum("tij,j->ti", clip.world_rotations[:, wrist_i], forearm_rest)
            length = HAND_LENGTH_RATIO * np.linalg.norm(wrist[0] - elbow[0])
            out[:, J[f"{side}_hand"]] = wrist + length * direction
    if "left_foot" in index and "right_foot" in index:
        return
    heights = clip.world_positions @ up
    floor = float(heights.min())
    leg = float(np.mean([chain_length(out[:1], c) for c in LEG_CHAINS]))
    lowest_ankle = float(min((out[:, J[f"{s}_ankle"]] @ up).min() for s in _SIDES))
    if lowest_ankle - floor < 0.02 * leg:  # nothing below the ankles: the floor is an ankle's height lower
        floor = lowest_ankle - ANKLE_HEIGHT_RATIO * leg
    foot_length = FOOT_LENGTH_RATIO * leg
    children = _children(clip)
    for side in _SIDES:
        if f"{side}_foot" in index:
            continue
        ankle, ankle_i = J[f"{side}_ankle"], index[f"{side}_ankle"]
        t = int(np.argmin(out[:, ankle] @ up))  # the foot's rest: when its ankle is lowest
        a = out[t, ankle]
        direction = None
        for c in children.get(ankle_i, []):
            d = clip.world_positions[t, c] - a
            flat = d - (d @ up) * up
            if np.linalg.norm(flat) > 0.5 * np.linalg.norm(d) > 0:
                direction = _unit(flat)
                break
        if direction is None:
            across = out[t, J["left_hip"]] - out[t, J["right_hip"]]
            direction = _unit(np.cross(across, up))
        drop = float(np.clip(a @ up - floor, 0.0, 0.9 * foot_length))
        at = a + np.sqrt(foot_length**2 - drop**2) * direction - drop * up
        _attach(out, J[f"{side}_foot"], ankle_i, clip, at, t, ankle)


def _children(clip: PosedClip) -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for i, p in enumerate(clip.parents or ()):
        if p >= 0:
            kids.setdefault(p, []).append(i)
    return kids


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
    parents: each joint's parent index (-1 for a root), when known: lets a skeleton that no
    known naming covers be mapped by its tree (detect_joint_map).
    unit: metres per unit where the format fixes the unit (glTF's metres), None where it does
    not (BVH): the scale unless the bone lengths say otherwise by more than a factor of 2
    (guess_scale).
    """

    path: str
    names: tuple[str, ...]
    world_positions: np.ndarray
    world_rotations: np.ndarray
    rest_bones: np.ndarray
    fps: float
    root_placed: bool = True
    parents: tuple[int, ...] | None = None
    unit: float | None = None

    @property
    def num_frames(self) -> int:
        return int(self.world_positions.shape[0])


class Posable(Protocol):
    """A clip in a file format's own form (a BVH file's BvhClip) that becomes a PosedClip."""

    def to_posed_clip(self) -> PosedClip: ...


def to_smpl24_joints(clip: PosedClip | Posable, joint_map: dict[str, str] | None = None, scale: float | None = None,
                     up: str = "auto", keep_first_frame: bool = False) -> np.ndarray:
    """(T, 24, 3) SMPL joint positions in Y-up metres, canonical facing at frame 0 (see retarget_joints)."""
    return retarget_joints(clip, joint_map, scale, up, keep_first_frame)[0]


def retarget_joints(
    clip: PosedClip | Posable, joint_map: dict[str, str] | None = None, scale: float | None = None, up: str = "auto",
    keep_first_frame: bool = False,
) -> tuple[np.ndarray, dict]:
    """(T, 24, 3) SMPL joint positions in Y-up metres, canonical facing at frame 0, and what was
    decided on the way ({"joint_map": ..., "scale": metres per unit, "up": file axis,
    "dropped_first_frame": bool, "lifted_to_floor_m": how far a clip whose root has no position
    channels was raised to stand on its lowest point, "inferred": the SMPL joints the clip lacks,
    made up from their neighbours (_infer_missing)}).

    joint_map: {SMPL joint: clip joint}, default: the known skeleton whose names the clip has.
    scale: metres per file unit, default guessed from the bone lengths (guess_scale).
    up: the file's up axis (y, -y, z, -z, x, -x), "auto" to detect it from the pose.
    keep_first_frame: keep frame 0 even when it is a reference T-pose (dropped by default).
    """
    if not isinstance(clip, PosedClip):
        clip = clip.to_posed_clip()
    names, pos = list(clip.names), clip.world_positions
    units: tuple[float, ...] = () if clip.unit is None else (clip.unit,)
    if joint_map is None:
        joint_map = _most_rigid_map(clip, detect_joint_map(names, clip.path, clip.parents, clip.world_positions))
        if joint_map is SMPL_MAP and not units:  # PoseGen's own BVH (or an SMPL tool's): what --units writes
            units = (KNOWN_UNITS["m"], KNOWN_UNITS["cm"])
    joint_map = dict(joint_map)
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
        elif smpl in REQUIRED_CLIP_JOINTS:
            raise RetargetError(f"{clip.path}: joint {src or '(unmapped)'!r} for SMPL {smpl} not in the file")
    if "neck" not in index and "head" not in index:
        raise RetargetError(f"{clip.path}: the joint map names neither a neck nor a head joint")
    out = np.zeros((clip.num_frames, len(JOINT_NAMES), 3))
    for smpl, i in index.items():
        out[:, JOINT_NAMES.index(smpl)] = pos[:, i]
    _fill_coincident(out, index)
    mapped = set(index)
    file_up = detect_up(out) if up == "auto" else up
    _infer_missing(out, index, clip, _TO_Y_UP[file_up][1])
    inferred = [n for n in JOINT_NAMES if n not in mapped]
    dropped = not keep_first_frame and _starts_with_reference_pose(out)
    if dropped:
        out = out[1:]
        if up == "auto":
            file_up = detect_up(out)
    out = out @ _TO_Y_UP[file_up].T
    if scale is None:
        scale = guess_scale(out, units)
    out = canonical_facing(out * scale)
    lifted = 0.0
    if not clip.root_placed:
        # A root without position channels (Poser-style files) has no floor: stand the clip on
        # its lowest point.
        lifted = -float(out[..., 1].min())
        out[..., 1] += lifted
    named = {smpl: names[index[smpl]] for smpl in JOINT_NAMES if smpl in mapped and smpl in index}
    return out, {"joint_map": named, "inferred": inferred, "scale": float(scale), "up": file_up, "dropped_first_frame": bool(dropped),
                 "lifted_to_floor_m": lifted}


def to_smpl24(
    clip: PosedClip | Posable, joint_map: dict[str, str] | None = None, scale: float | None = None, up: str = "auto",
    keep_first_frame: bool = False, **labels
) -> Motion:
    """A BVH or posed clip as a 24-joint SMPL Motion (Y-up metres, faces +Z at frame 0); the options as
    in retarget_joints, whose decisions go into the Motion's metadata ("retarget")."""
    if not isinstance(clip, PosedClip):
        clip = clip.to_posed_clip()
    joints, decided = retarget_joints(clip, joint_map, scale, up, keep_first_frame)
    metadata = dict(labels.pop("metadata", {}))
    metadata.setdefault("source", clip.path)
    metadata["retarget"] = decided
    return Motion.from_joints(joints, fps=clip.fps, metadata=metadata, **labels)
