"""One pipeline for every front end: the command line, the Blender batch script and the
add-on's operators all turn their options (posegen.options) into motions here, in one order:

    read or generate (directed: path, length, loop, in place, given poses)
      -> foot lock -> resample to the front end's frame rate -> (the front end writes or keys)

No bpy and no argparse: the add-on carries this module.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from posegen_core.errors import PoseGenError
from posegen_core.motion import directing
from posegen_core.motion.motion import Motion

from .options import GENERATE, MAX_FRAMES, TIMELINE, defaults


class RequestError(PoseGenError):
    """An option value the pipeline cannot use (a missing path file, a bad frame count, ...)."""


def _check_count(name: str, value, minimum: int, maximum: int | None = None) -> int:
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= minimum
    if not ok or (maximum is not None and value > maximum):
        upper = f" and at most {maximum:,}" if maximum is not None else ""
        raise RequestError(f"{name} must be a whole number of at least {minimum}{upper}, got {value!r}")
    return int(value)


def json_file_to_data(path: str, what: str, error: type[PoseGenError]) -> Any:
    """The JSON a file holds; `error` naming it ("{what} {path}: ...") where it is missing or not JSON."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise error(f"{what} {path}: no such file") from None
    except (OSError, ValueError) as e:
        raise error(f"{what} {path}: not readable JSON ({e})") from None


def read_waypoints(path: str) -> np.ndarray:
    """(K, 2) waypoints of a path file: JSON [[x, z], ...] (or {"waypoints": [...]}) in metres
    on the ground, Y-up. RequestError / DirectionError naming the file otherwise."""
    data = json_file_to_data(path, "path file", RequestError)
    if isinstance(data, dict):
        data = data.get("waypoints")
    return directing.check_waypoints(data, source=f"path file {path}")


_FRAME_SUFFIX = re.compile(r"^(?P<file>.+?):(?P<frame>-?\d+)$")


def read_pose(spec: str, default_frame: int, retarget=None) -> Motion:
    """A one-frame Motion from 'FILE' or 'FILE:FRAME' (a BVH, glb, VRM animation or .npz that
    PoseGen reads, retargeted as usual; the frame of its first motion; negative from the end)."""
    from posegen.formats import read_motions

    m = _FRAME_SUFFIX.match(spec)
    path, frame = (m["file"], int(m["frame"])) if m and not os.path.exists(spec) else (spec, default_frame)
    if not os.path.isfile(path):
        raise RequestError(f"pose file {path}: no such file")
    motion = read_motions(path, retarget)[0]
    return directing.pose_of(motion, frame, source=f"pose file {path}")


def _pose(value, default_frame: int, retarget) -> Motion | None:
    """A pose option's value: None, 'FILE[:FRAME]', or a Motion (its first frame; a front end
    that has the pose at hand, as Blender's current pose)."""
    if value is None:
        return None
    if isinstance(value, Motion):
        return directing.pose_of(value, 0, source="the given pose")
    return read_pose(value, default_frame, retarget)


@dataclasses.dataclass(frozen=True)
class Request:
    """What to generate: the options of posegen.options by name (GENERATE, or TIMELINE with
    `segments`), plus the model folder (None: the bundled one). path may be a file or the
    waypoints themselves, from_pose / to_pose a file spec or a Motion."""

    values: dict[str, Any]
    model: str | None = None
    segments: tuple[tuple[str, int], ...] = ()

    @classmethod
    def make(cls, model: str | None = None, segments: Sequence[tuple[str, int]] = (), **values) -> Request:
        """A request with every option not given at its one default."""
        known = defaults(TIMELINE if segments else GENERATE)
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise RequestError(f"unknown option(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}")
        return cls({**known, **values}, model, tuple((str(a), int(f)) for a, f in segments))

    def __getattr__(self, name: str) -> Any:
        try:
            return self.values[name]
        except KeyError:
            raise AttributeError(name) from None

    def direction(self, retarget=None) -> directing.Direction:
        """The directed-motion controls, files read (path, poses); errors name the file or option."""
        v = self.values
        seconds = v.get("seconds")
        if seconds is not None and not (np.isfinite(seconds) and seconds > 0):
            raise RequestError(f"--seconds must be above 0, got {seconds!r}")
        path = v.get("path")
        if isinstance(path, str):
            path = read_waypoints(path)
        frames = None if self.segments or seconds is not None or path is not None else v.get("frames")
        return directing.Direction(
            frames=frames, seconds=seconds, path=path, speed=v.get("speed"), loop=bool(v.get("loop")),
            in_place=bool(v.get("in_place")), from_pose=_pose(v.get("from_pose"), -1, retarget),
            to_pose=_pose(v.get("to_pose"), 0, retarget))


_generators: dict[str | None, Any] = {}


def generator(model: str | None = None):
    """The Generator for a model folder (None: the bundled default), loaded once per process."""
    from posegen_core.sampler.generator import Generator

    if model not in _generators:
        _generators[model] = Generator.load(model)
    return _generators[model]


def generate(request: Request) -> list[Motion]:
    """The request's motions, directed, feet locked if asked (at the model's rate)."""
    v = request.values
    count = _check_count("count", v["count"], 1)
    _check_count("seed", v["seed"], 0)
    gen = generator(request.model)
    direction = request.direction()
    if request.segments:
        motions = [timeline(gen, request, direction)]
    else:
        if direction.frames is not None:
            _check_count("frames", direction.frames, 1, MAX_FRAMES)
        motions = directing.generate_directed(gen, v["action"], direction, n=count, seed=v["seed"], style=v["style"])
    if v.get("root_motion"):
        motions = [directing.with_root_motion(m) for m in motions]
    return foot_locked(motions, v["foot_lock"])


def timeline(gen, request: Request, direction: directing.Direction) -> Motion:
    """One motion through the request's segments [(action, frames), ...], directed as a whole:
    started from a given pose, laid on the path, ended in a given pose."""
    if direction.loop:
        raise RequestError("a timeline cannot loop (its first and last actions differ); leave out loop")
    if direction.speed is not None:
        raise RequestError("a timeline's length is its segments' frames: leave out speed (each action walks its own)")
    for action, frames in request.segments:
        _check_count(f"frames of {action}", frames, 1, MAX_FRAMES)
    first = directing.pose_features(direction.from_pose) if direction.from_pose is not None else None
    motion = gen.timeline(list(request.segments), seed=request.values["seed"], style=request.values["style"],
                          blend_frames=request.values.get("blend_frames", 10), first_pose=first)
    return directing.directed(motion, direction)


def foot_locked(motions: Sequence[Motion], lock: bool) -> list[Motion]:
    """The motions with planted feet pinned (footlock.foot_lock), or as they are."""
    if not lock:
        return list(motions)
    from posegen_core.motion.footlock import foot_lock

    return [foot_lock(m) for m in motions]


def at_rate(motions: Sequence[Motion], fps: float | None) -> list[Motion]:
    """The motions resampled to a front end's frame rate (None: as they are)."""
    return [m if fps is None else m.resampled(fps) for m in motions]


def read(path: str, retarget=None, foot_lock: bool = False) -> list[Motion]:
    """The motions of a file (posegen.formats.read_motions), feet pinned if asked: the
    pipeline's first step for convert, guides and Motion file on character."""
    from posegen.formats import read_motions

    return foot_locked(read_motions(path, retarget), foot_lock)


def convert(src: str, dst: str, bvh=None, body: bool = True, retarget=None, foot_lock: bool = False) -> list[str]:
    """A motion file into another format (posegen.formats.write_file by dst's extension):
    read, feet pinned if asked, written. bvh: posegen.formats.BvhOptions."""
    from posegen.formats import BvhOptions, check_extension, write_file

    if check_extension(dst) == ".fbx":  # before the input is read: a bad target costs nothing
        from posegen.exporters import fbx

        fbx.check_available()
    return write_file(read(src, retarget, foot_lock), dst, bvh or BvhOptions(), body)
