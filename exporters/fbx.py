"""FBX through Blender: Blender's own FBX exporter and importer do the file format; this module
holds the rest, without bpy: finding a Blender, running it on blender_addon/fbx_job.py (the
add-on's fbx_io does the Blender part), and turning the armatures Blender read back into
Motions (Y-up metres: Blender's Z-up world is converted here, at the edge).

Inside Blender (the add-on, the batch script, the bpy module with the add-on loaded) the
running Blender is used (set_host); elsewhere a `blender` found on PATH, or the one named by
the POSEGEN_BLENDER environment variable.

Reading: an armature whose bones carry PoseGen's 24 joint names (SMPL's or Mixamo's, each
with its SMPL parent) reads as it stands, every joint at its bone's head in the world
(posegen_core.motion.character.character_to_motion); any other humanoid is retargeted as a BVH
skeleton is (retarget.to_smpl24 on its bones' world transforms: upright, metres, facing +Z,
missing joints inferred).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from posegen_core.errors import PoseGenError
from posegen_core.geometry.skeleton import JOINT_NAMES, PARENTS
from posegen_core.motion.character import Skeleton, character_to_motion
from posegen_core.motion.motion import Motion
from posegen_core.motion.retarget import PosedClip, RetargetOptions

BLENDER_ENV = "POSEGEN_BLENDER"
BLENDER_TIMEOUT_S = 600
# Blender's Z-up world -> PoseGen's Y-up: (x, y, z) -> (x, z, -y).
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_JOB = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "blender_addon", "fbx_job.py")


class FbxError(PoseGenError):
    """An FBX file that cannot be read or written, or no Blender to do it."""


class BlenderNotFound(FbxError):
    """No Blender to read or write FBX with."""


_HOST: dict[str, Callable[..., Any]] = {}


def set_host(read: Callable[[str], list[dict]], write: Callable[[Sequence[Motion], str, str], str]) -> None:
    """Inside Blender: read(path) -> armature dumps and write(motions, path, naming) -> path
    through the running Blender (blender_addon.fbx_io)."""
    _HOST.update(read=read, write=write)


def find_blender() -> str:
    """The Blender to run: $POSEGEN_BLENDER, else `blender` on PATH; BlenderNotFound (one line
    naming how to get one) when there is none."""
    named = os.environ.get(BLENDER_ENV)
    if named:
        found = shutil.which(named)
        if found is None:
            raise BlenderNotFound(f"{BLENDER_ENV}={named!r} is not an executable Blender; point it at the blender "
                                  "program (or unset it to use the blender on PATH)")
        return found
    found = shutil.which("blender")
    if found is None:
        raise BlenderNotFound("FBX is read and written through Blender, and no `blender` is on PATH: install it "
                              f"(apt-get install blender, or from blender.org) or set {BLENDER_ENV}=/path/to/blender")
    return found


def check_available() -> None:
    """BlenderNotFound unless FBX can be read and written here (inside Blender, or a Blender found)."""
    if "write" not in _HOST:
        find_blender()


def bone_names(naming: str) -> list[str]:
    """The 24 bone names of a naming (smpl, mixamo), in JOINT_NAMES order."""
    from .bvh.writer import joint_names

    return joint_names(naming)


def check_target(path: str) -> str:
    """The absolute path of an FBX to write, after checking its folder takes it (nothing is
    written when it does not)."""
    path = os.path.abspath(os.path.expanduser(path))
    folder = os.path.dirname(path)
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"output folder does not exist: {folder}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(f"output folder is not writable: {folder}")
    if os.path.isdir(path):
        raise FbxError(f"{path} is a folder; cannot write a file there")
    return path


def _run_blender(args: list[str], what: str) -> None:
    blender = find_blender()
    if not os.path.isfile(_JOB):
        raise FbxError(f"{what}: needs PoseGen's Blender script {_JOB}, which this install lacks (use a checkout)")
    command = [blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", _JOB, "--", *args]
    try:
        r = subprocess.run(command, capture_output=True, text=True, timeout=BLENDER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise FbxError(f"{what}: Blender ({blender}) did not finish in {BLENDER_TIMEOUT_S} s") from None
    except OSError as e:
        raise BlenderNotFound(f"{what}: cannot run Blender {blender} ({e.strerror})") from None
    if r.returncode != 0:
        said = [line for line in (r.stderr + r.stdout).splitlines() if line.startswith("posegen fbx: error: ")]
        reason = said[-1][len("posegen fbx: error: "):] if said else \
            ((r.stderr.strip().splitlines() or ["no message"])[-1] + f" (exit status {r.returncode})")
        raise FbxError(f"{what}: {reason}")


def write_fbx(motions: Sequence[Motion], path: str, naming: str = "smpl") -> str:
    """Write motions to one FBX (one armature each, named after its action, a root bone where
    a motion has root motion, keyed from frame 1 at the first motion's rate) through Blender's
    exporter; nothing is written on any failure. Returns the path."""
    bone_names(naming)  # an unknown naming fails before Blender starts
    if not motions:
        raise FbxError(f"{path}: no motions to write")
    path = check_target(path)
    if "write" in _HOST:
        return _HOST["write"](motions, path, naming)
    with tempfile.TemporaryDirectory(prefix="posegen-fbx-") as tmp:
        for i, m in enumerate(motions):
            m.save_npz(os.path.join(tmp, f"motion_{i:03d}.npz"))
        _run_blender(["write", tmp, path, naming], f"writing {path}")
    if not os.path.isfile(path):
        raise FbxError(f"writing {path}: Blender finished without writing it")
    return path


def read_fbx(path: str, options: RetargetOptions | None = None) -> list[Motion]:
    """The motions of an FBX file, one per armature with an animation, at the file's rate
    (Blender's importer; see the module's note on skeletons)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such file: {path}")
    if "read" in _HOST:
        dumps = _HOST["read"](os.path.abspath(path))
    else:
        with tempfile.TemporaryDirectory(prefix="posegen-fbx-") as tmp:
            out = os.path.join(tmp, "dump.npz")
            _run_blender(["read", os.path.abspath(path), out], f"reading {path}")
            dumps = load_dumps(out)
    return motions_from_dumps(dumps, path, options)


def save_dumps(dumps: Sequence[dict], path: str) -> None:
    """Armature dumps (blender_addon.fbx_io.dump_armature) into one .npz."""
    arrays = {f"{k}/{key}": np.asarray(value) for k, d in enumerate(dumps) for key, value in d.items()}
    np.savez(path, count=len(dumps), **arrays)


def load_dumps(path: str) -> list[dict]:
    with np.load(path, allow_pickle=False) as data:
        out: list[dict] = [{} for _ in range(int(data["count"]))]
        for key in data.files:
            if "/" in key:
                k, name = key.split("/", 1)
                value = data[key]
                out[int(k)][name] = value.item() if value.ndim == 0 else value
    for d in out:
        d["names"] = [str(n) for n in d["names"]]
    return out


def _ours(names: Sequence[str], parents: np.ndarray) -> dict[str, str] | None:
    """{SMPL joint: bone} when the bones carry PoseGen's 24 names (SMPL's or Mixamo's), each
    bone the child of its SMPL parent's; None otherwise."""
    from .bvh.writer import NAMINGS

    index = {n: i for i, n in enumerate(names)}
    for naming in NAMINGS:
        wanted = bone_names(naming)
        if all(n in index for n in wanted) and all(
                parents[index[wanted[j]]] == index[wanted[PARENTS[j]]] for j in range(1, len(JOINT_NAMES))):
            return dict(zip(JOINT_NAMES, wanted))
    return None


def _to_world(matrix_world: np.ndarray) -> np.ndarray:
    """(4, 4) an armature's space -> PoseGen's world: its placement in Blender's world, then Y-up."""
    to_y_up = np.eye(4)
    to_y_up[:3, :3] = Z_UP_TO_Y_UP
    return to_y_up @ np.asarray(matrix_world, np.float64)


def motion_from_dump(dump: dict, path: str, options: RetargetOptions | None = None) -> Motion:
    """One armature's animation (a dump) as a Motion: Y-up metres, the file's rate."""
    names, parents = list(dump["names"]), np.asarray(dump["parents"], np.int64)
    posed, fps = np.asarray(dump["posed"], np.float64), float(dump["fps"])
    if posed.ndim != 4 or posed.shape[0] == 0:
        raise FbxError(f"{path}: armature {dump['name']!r} has no animated frames")
    if not (np.isfinite(fps) and fps > 0):
        raise FbxError(f"{path}: the frame rate {fps!r} is not a positive number")
    to_world = _to_world(dump["matrix_world"])
    meta = {"source": path, "animation": str(dump["action"]), "armature": str(dump["name"]),
            "frame_range": [int(dump["frame_start"]), int(dump["frame_end"])]}
    bone_map = _ours(names, parents) if options in (None, RetargetOptions()) else None
    if bone_map is not None:
        skeleton = Skeleton(names=tuple(names), parents=parents, heads=np.asarray(dump["heads"], np.float64),
                            tails=np.asarray(dump["tails"], np.float64), rest=np.asarray(dump["rest"], np.float64))
        return character_to_motion(skeleton, bone_map, posed, to_world, fps, metadata=meta)
    world = to_world @ posed  # (T, B, 4, 4) in PoseGen's axes, the file's units as Blender scaled them
    rotations = world[..., :3, :3] / np.linalg.norm(world[..., :3, :3], axis=-2, keepdims=True)
    rest = np.asarray(dump["rest"], np.float64)  # armature space: the same turn to the world for all
    heads = np.asarray(dump["heads"], np.float64)
    from_parent = np.array([heads[j] - (heads[p] if p >= 0 else 0.0) for j, p in enumerate(parents)])
    rest_bones = np.einsum("jba,jb->ja", rest, from_parent) * np.cbrt(abs(np.linalg.det(to_world[:3, :3])))
    clip = PosedClip(path, tuple(names), world[..., :3, 3], rotations, rest_bones, fps,
                     parents=tuple(int(p) for p in parents))
    return (options or RetargetOptions()).apply(clip, metadata=meta)


def motions_from_dumps(dumps: Sequence[dict], path: str, options: RetargetOptions | None = None) -> list[Motion]:
    if not dumps:
        raise FbxError(f"{path}: holds no armature (PoseGen reads an FBX's skeleton animation)")
    animated = [d for d in dumps if np.asarray(d["posed"]).shape[0] > 0]
    if not animated:
        raise FbxError(f"{path}: no armature in it has an animation")
    return [motion_from_dump(d, path, options) for d in animated]
