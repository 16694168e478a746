"""The generation options, declared once: the `posegen generate` and `posegen timeline`
flags, the Blender batch script's flags and the add-on's operator and panel properties are
all made from these declarations (make_parser / add_arguments here, blender_addon.props
for Blender), with one default each.

No argparse at import and no bpy: the add-on carries this module.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import Any

from posegen.exporters.bvh.writer import NAMINGS
from posegen_core.sampler.generator import MAX_FRAMES

# Why foot lock is on by default: a generated walk's toes slide 0.33 m/s unlocked (0.08 locked),
# and every directed option (paths, speeds, poses) moves the body under its feet; a user who
# wants the raw samples turns it off (--no-foot-lock, the Foot lock box).
FOOT_LOCK_DEFAULT = True


@dataclasses.dataclass(frozen=True)
class Option:
    """One option. kind: "bool", "int", "float", "str" or "file" (a path, with an optional
    :FRAME for poses). default None (numbers, files): unset; the panel shows it as 0 or empty.
    label: the panel's name for it; minimum/maximum: the range of a number; choices: the
    values a "str" option takes (a menu in the panel)."""

    name: str
    kind: str
    default: Any
    help: str
    label: str
    minimum: float | None = None
    maximum: float | None = None
    metavar: str | None = None
    choices: tuple[str, ...] | None = None

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def blender_default(self) -> Any:
        """The default as a Blender property holds it (no None: 0 or "" stand for unset)."""
        if self.default is not None:
            return self.default
        return {"int": 0, "float": 0.0, "str": "", "file": ""}[self.kind]

    def from_blender(self, value: Any) -> Any:
        """A Blender property's value as the pipeline takes it (0 or "" back to None where unset)."""
        if self.default is None and value in (0, 0.0, ""):
            return None
        return value



SAMPLING = (
    Option("action", "str", "walk", "the action to generate (the model's actions are listed below)", "Action"),
    Option("style", "str", None, "the style (default: any style; a model with a take latent draws one of the action's "
           "styles per motion, in its training windows' shares, from a start pose one that suits it)", "Style"),
    Option("count", "int", 1, "how many motions", "Count", minimum=1, maximum=1000),
    Option("seed", "int", 0, "random seed", "Seed", minimum=0),
    Option("foot_lock", "bool", FOOT_LOCK_DEFAULT,
           "pin planted feet (contacts from toe height and speed, two-bone leg IK)", "Foot lock"),
)
LENGTH = (
    Option("frames", "int", 60, "length in frames at the model's rate (20 fps for the bundled model)", "Frames",
           minimum=1, maximum=MAX_FRAMES),
    Option("seconds", "float", None, "length in seconds (instead of --frames; up to 500)", "Seconds",
           minimum=0.0, maximum=500.0, metavar="S"),
)
DIRECTION = (
    Option("path", "file", None, "walk along waypoints: a JSON file of [[x, z], ...] in metres on the ground (Y-up); "
           "the length follows from the path at the action's own speed unless --seconds or --speed", "Path",
           metavar="PATH.json"),
    Option("speed", "float", None, "with --path: metres per second along it (default: the action's own speed)", "Speed",
           minimum=0.0, maximum=20.0, metavar="M_PER_S"),
    Option("loop", "bool", False, "a seamless cycle: the last frame flows into the first (length near whole cycles)", "Loop"),
    Option("in_place", "bool", False, "remove the root's travel over the ground (the pelvis keeps its sway)", "In place"),
    Option("root_motion", "bool", False, "a root bone on the floor under the pelvis carries the travel and the turns "
           "(Unity's and Unreal's root motion), in BVH, glTF and the Blender rig", "Root motion"),
    Option("from_pose", "file", None, "start in the pose of a motion file (BVH, glb, VRM animation, .npz), where it "
           "stands and facing where it faces; FILE:FRAME picks a frame (default: its last)", "From pose",
           metavar="FILE[:FRAME]"),
    Option("to_pose", "file", None, "end in the pose of a motion file, in its place and facing; FILE:FRAME picks a "
           "frame (default: its first)", "To pose", metavar="FILE[:FRAME]"),
)
GENERATE = SAMPLING + LENGTH + DIRECTION
# A timeline's segments carry their own lengths; the rest of the directed options apply to it whole.
TIMELINE = SAMPLING[1:] + (Option("blend_frames", "int", 10, "frames over which each action blends in from the pose "
                                  "the one before ends in", "Blend frames", minimum=0, maximum=120),) + DIRECTION
# How files name the joints: the command line's and the batch script's flag and the panel's
# export operators' menu.
EXPORT = (
    Option("naming", "str", "smpl", "joint (bone) names in BVH, glTF and FBX: SMPL's or Mixamo's", "Joint names",
           choices=NAMINGS),
)
_BY_NAME = {o.name: o for o in GENERATE + TIMELINE + EXPORT}


def option(name: str) -> Option:
    return _BY_NAME[name]


def defaults(options: Iterable[Option] = GENERATE) -> dict[str, Any]:
    return {o.name: o.default for o in options}


def add_arguments(parser, options: Sequence[Option], skip: Iterable[str] = ()) -> None:
    """argparse flags for the options (bool: --name and --no-name)."""
    import argparse

    skipped = set(skip)
    types = {"int": int, "float": float, "str": str, "file": str}
    for o in options:
        if o.name in skipped:
            continue
        default_note = "" if o.default in (None, False, True) else f" (default {o.default})"
        if o.kind == "bool":
            parser.add_argument(o.flag, action=argparse.BooleanOptionalAction, default=o.default,
                                help=o.help + (" (default: on)" if o.default else " (default: off)"))
        else:
            parser.add_argument(o.flag, type=types[o.kind], default=o.default, help=o.help + default_note,
                                metavar=o.metavar, choices=o.choices)


def values_of(namespace, options: Sequence[Option]) -> dict[str, Any]:
    """{name: value} of the options from parsed arguments (or any object with those attributes)."""
    return {o.name: getattr(namespace, o.name) for o in options if hasattr(namespace, o.name)}
