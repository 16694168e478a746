"""Finding the SMPL joints of an unknown humanoid skeleton from its tree and its joint names.

For skeletons that no known naming scheme (retarget.KNOWN_MAPS) covers in full: a Biovision-style
file without toes or hand ends (Hips, Chest, LeftCollar, LeftShoulder, LeftElbow, LeftWrist,
LeftHip, LeftKnee, LeftAnkle), one with a single spine joint, one named in a mix of schemes.
Each joint's side (left/right) and role (thigh, shin, ankle, toe, collar, upper arm, forearm,
wrist, neck, head) are read from the words of its name; the tree then settles what names leave
open: the pelvis is where the legs meet, spine3 is where the arms and the neck branch off, the
spine joints are those between, the knee is the nearest shin-named joint above the ankle, ...

Where the names give a side but no role along a limb (Cesium Man's leg_joint_R_1, _2, _3, _5 and
Skeleton_arm_joint_R, _R__2_, _R__3_), the side's joints named "leg" (or "arm") form a chain
down the limb: with the joints' rest positions, the two longest bones in a row are the thigh and
shin (upper arm and forearm), the joint after them the toe (the hand end); without, the chain's
first three joints. A neck without a head-named joint ends in the head: its End Site (Poser) or
the last joint of the chain above it.

What cannot be found (toes, hand ends, collars, spine segments, a neck) is left out of the map;
the retargeting infers it from the neighbours (retarget._infer_missing).
"""
from __future__ import annotations

import itertools
import re
from collections.abc import Sequence

import numpy as np

_PREFIXES = ("mixamorig_", "mixamorig", "bip01 ", "bip01_", "bip001 ", "def-", "org-", "cc_base_", "jnt_", "skeleton_")
_WORDS = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")

# Role -> how the name (its side word removed, the rest lower case and run together) begins.
_ROLES: dict[str, tuple[str, ...]] = {
    "toe": ("toe", "ball"),
    "ankle": ("foot", "ankle"),
    "knee": ("lowleg", "lowerleg", "leglower", "shin", "knee", "calf", "crus", "tibia", "leg"),
    "thigh": ("upleg", "upperleg", "legupper", "thigh", "femur", "hip"),
    "wrist": ("hand", "wrist"),
    "forearm": ("forearm", "lowarm", "lowerarm", "armlower", "elbow"),
    "upperarm": ("uparm", "upperarm", "armupper", "arm", "shldr", "shoulder", "humerus"),
    "collar": ("collar", "clavicle", "scapula", "shoulder"),
    "neck": ("neck",),
    "head": ("head",),
}
_HAND_ENDS = ("handend", "handmiddle1", "middle1", "fingerbase", "handmid1", "mid1")
_NOT_HEAD = ("headtop", "headend", "headnub")


def words(name: str) -> list[str]:
    """'mixamorig:LeftUpLeg' -> ['left', 'up', 'leg']; 'thigh.L' -> ['thigh', 'l']; 'LHipJoint' ->
    ['l', 'hip', 'joint'] (namespace and tool prefix dropped)."""
    base = name.rsplit(":", 1)[-1].strip()
    low = base.lower()
    for prefix in _PREFIXES:
        if low.startswith(prefix) and len(low) > len(prefix):
            base = base[len(prefix):]
            break
    return [w.lower() for w in _WORDS.findall(base)]


def _starts_role(rest: str) -> bool:
    return any(rest.startswith(p) for ps in _ROLES.values() for p in ps)


def side_and_rest(name: str) -> tuple[str | None, str]:
    """The side a name gives ('left', 'right' or None) and the rest of it run together:
    'LeftUpLeg' -> ('left', 'upleg'), 'thigh.L' -> ('left', 'thigh'), 'rhand' -> ('right', 'hand')."""
    ws = words(name)
    side = None
    rest: list[str] = []
    for w in ws:
        if side is None and w in ("left", "l", "lft"):
            side = "left"
        elif side is None and w in ("right", "r", "rt", "rgt"):
            side = "right"
        elif side is None and w.startswith(("left", "right")) and len(w) > 5:
            side = "left" if w.startswith("left") else "right"
            rest.append(w[4:] if side == "left" else w[5:])
        elif side is None and len(w) > 2 and w[0] in "lr" and _starts_role(w[1:]) and not _starts_role(w):
            side = "left" if w[0] == "l" else "right"
            rest.append(w[1:])
        else:
            rest.append(w)
    return side, "".join(rest)


def _roles(rest: str) -> set[str]:
    out = {role for role, starts in _ROLES.items() if rest.startswith(starts)}
    if "upperarm" in out and rest.startswith(("forearm",)):
        out.discard("upperarm")
    if "head" in out and rest.startswith(_NOT_HEAD):
        out.discard("head")
    if rest.startswith(("leg",)) and rest not in ("leg", "leglower", "legl") and not rest[3:].isdigit():
        out.discard("knee")  # 'legupper' is a thigh
    return out


def structural_map(names: Sequence[str], parents: Sequence[int],
                   positions: np.ndarray | None = None) -> tuple[dict[str, str], str | None]:
    """{SMPL joint: name} for the joints of a humanoid tree that can be found, and None; or ({},
    a sentence naming what could not be found). `parents[i]` is the index of joint i's parent
    (-1 for a root); names may include "JOINT End Site" leaves. With the joints' positions
    (T, J, 3), a spine of more joints than SMPL's three maps the two lower SMPL joints to the
    file joints whose distances (pelvis, spine1, spine2, spine3) change least over the clip
    (given more than one frame), and a limb named only by its side and "leg" or "arm" is split
    by its bone lengths at the first frame (see the module's doc)."""
    n = len(names)
    children: list[list[int]] = [[] for _ in range(n)]
    for i, p in enumerate(parents):
        if p >= 0:
            children[p].append(i)
    depth = [0] * n
    for i in range(n):
        j, d = i, 0
        while parents[j] >= 0 and d <= n:
            j, d = parents[j], d + 1
        depth[i] = d
    info = [side_and_rest(nm) for nm in names]
    roles = [_roles(rest) if not nm.endswith(" End Site") else set() for nm, (_, rest) in zip(names, info)]

    def ancestors(i: int) -> list[int]:
        out = []
        while parents[i] >= 0:
            i = parents[i]
            out.append(i)
        return out

    def first(role: str, side: str | None, under: int | None = None) -> int | None:
        found = [i for i in range(n) if role in roles[i] and info[i][0] == side
                 and (under is None or under in ancestors(i))]
        exact = [i for i in found if info[i][1] in _ROLES[role]]
        pool = exact or found
        return min(pool, key=lambda i: (depth[i], i)) if pool else None

    def nearest_above(i: int, role: str) -> int | None:
        return next((a for a in ancestors(i) if role in roles[a]), None)

    def limb(side: str, word: str) -> list[int] | None:
        """The side's joints named `word` ('leg', 'arm') with no role along a limb, as (first,
        second, third, the joint after them or -1) down the chain they make; None if they make
        no chain of three."""
        chain = sorted((i for i in range(n) if info[i][0] == side and word in words(names[i])
                        and not names[i].endswith(" End Site") and not roles[i] - {"upperarm", "collar"}),
                       key=lambda i: depth[i])
        if len(chain) < 3 or any(parents[b] != a for a, b in zip(chain, chain[1:])):
            return None
        k = 0
        if positions is not None:
            bones = np.linalg.norm(positions[0, chain[1:]] - positions[0, chain[:-1]], axis=-1)
            k = int(np.argmax(bones[:-1] + bones[1:]))
        return [*chain[k:k + 3], chain[k + 3] if k + 3 < len(chain) else -1]

    out: dict[int, str] = {}
    missing = []
    for side in ("left", "right"):
        ankle, wrist = first("ankle", side), first("wrist", side)
        leg = limb(side, "leg") if ankle is None else None
        arm = limb(side, "arm") if wrist is None else None
        if leg is not None:
            ankle = leg[2]
        if arm is not None:
            wrist = arm[2]
        if ankle is None:
            missing.append(f"{side} foot or ankle")
        if wrist is None:
            missing.append(f"{side} hand or wrist")
        if ankle is None or wrist is None:
            continue
        if leg is not None:
            thigh, knee = leg[0], leg[1]
        else:
            knee = _or_parent(nearest_above(ankle, "knee"), ankle, parents)
            thigh = _or_parent(nearest_above(knee, "thigh"), knee, parents) if knee >= 0 else -1
        if arm is not None:
            upper, forearm = arm[0], arm[1]
        else:
            forearm = _or_parent(nearest_above(wrist, "forearm"), wrist, parents)
            upper = _or_parent(nearest_above(forearm, "upperarm"), forearm, parents) if forearm >= 0 else -1
        if thigh < 0 or upper < 0:
            missing.append(f"{side} thigh and upper arm")
            continue
        out.update({thigh: f"{side}_hip", knee: f"{side}_knee", ankle: f"{side}_ankle",
                    upper: f"{side}_shoulder", forearm: f"{side}_elbow", wrist: f"{side}_wrist"})
        toe = next((c for c in _descendants(ankle, children) if "toe" in roles[c]), None)
        if toe is None and leg is not None and leg[3] >= 0:
            toe = leg[3]
        if toe is not None:
            out[toe] = f"{side}_foot"
        hand = next((c for c in children[wrist] if info[c][1].startswith(_HAND_ENDS)), None)
        if hand is None and arm is not None and arm[3] >= 0:
            hand = arm[3]
        if hand is None:
            hand = next((c for c in children[wrist] if names[c].endswith(" End Site")), None)
        if hand is not None:
            out[hand] = f"{side}_hand"
    if missing:
        return {}, "cannot find the " + ", ".join(missing)
    by_smpl = {v: k for k, v in out.items()}
    pelvis = _common_ancestor(by_smpl["left_hip"], by_smpl["right_hip"], parents)
    chest = _common_ancestor(by_smpl["left_shoulder"], by_smpl["right_shoulder"], parents)
    if pelvis is None or chest is None or pelvis not in ancestors(chest):
        return {}, "cannot find a spine between the legs and the arms (the arms do not branch off above the legs)"
    out[pelvis] = "pelvis"
    for side in ("left", "right"):  # the joint between spine3 and the upper arm is the collar
        path = _path_down(chest, by_smpl[f"{side}_shoulder"], parents)
        if len(path) >= 2:
            out[path[0]] = f"{side}_collar"
    head = first("head", None, under=chest)
    if head is None:  # Poser-style: the neck's End Site is the head's top; else the chain above the neck ends in it
        neck = first("neck", None, under=chest)
        end = next((c for c in children[neck] if names[c].endswith(" End Site")), None) if neck is not None else None
        if end is None and neck is not None and len(children[neck]) == 1:
            end = children[neck][0]
            while len(children[end]) == 1:
                end = children[end][0]
            end = end if not children[end] else None
        if end is None:
            return {}, "cannot find the neck or head"
        head = end
    out[head] = "head"
    between = _path_down(chest, head, parents)[:-1]
    if between:
        out[between[-1]] = "neck"
    spine = _path_down(pelvis, chest, parents)  # ends with the chest
    slots = {1: ("spine3",), 2: ("spine1", "spine3")}.get(len(spine), ("spine1", "spine2", "spine3"))
    picks = spine if len(spine) <= 2 else [spine[0], spine[-2], spine[-1]]
    if len(spine) > 3 and positions is not None and len(positions) > 1:
        def wobble(pair: tuple[int, int]) -> float:
            chain = [pelvis, *pair, spine[-1]]
            d = np.linalg.norm(positions[:, chain[1:]] - positions[:, chain[:-1]], axis=-1)
            return float(np.ptp(d, axis=0).max())
        picks = [*min(itertools.combinations(spine[:-1], 2), key=wobble), spine[-1]]
    out.update(dict(zip(picks, slots)))
    return {smpl: names[i] for i, smpl in out.items()}, None


def _or_parent(found: int | None, below: int, parents: Sequence[int]) -> int:
    """The joint a name found, else the parent of `below` (-1 for none)."""
    return parents[below] if found is None else found


def _descendants(i: int, children: list[list[int]]) -> list[int]:
    out, todo = [], list(children[i])
    while todo:
        c = todo.pop(0)
        out.append(c)
        todo.extend(children[c])
    return out


def _common_ancestor(a: int, b: int, parents: Sequence[int]) -> int | None:
    above_a = []
    while a >= 0:
        above_a.append(a)
        a = parents[a]
    while b >= 0:
        if b in above_a:
            return b
        b = parents[b]
    return None


def _path_down(top: int, bottom: int, parents: Sequence[int]) -> list[int]:
    """The joints from below `top` down to `bottom` (inclusive), top first."""
    path = []
    while bottom >= 0 and bottom != top:
        path.append(bottom)
        bottom = parents[bottom]
    return path[::-1]
