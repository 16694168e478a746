"""Dataset readers giving clips of (joints, action, style), and the shared clip operations.

Readers:
- Bandai-Namco motion datasets 1 and 2 (the .tar.xz archive, or a folder it was unpacked to);
- HumanAct12 as a folder of P..A....npy joint arrays (coarse label from the name) and as
  ACTOR's humanact12poses.pkl;
- any folder of BVH files, labels taken from the file name by a regular expression.
"""
from __future__ import annotations

import dataclasses
import itertools
import os
import re
import tarfile
import zlib
from collections.abc import Iterator

import numpy as np
from posegen.exporters.bvh import reader as bvh

from posegen_core._io import is_hidden
from posegen_core.errors import PoseGenError
from posegen_core.geometry.skeleton import NUM_JOINTS
from posegen_core.motion import retarget

HUMANACT12_ACTIONS = (
    "warm_up", "walk", "run", "jump", "drink", "lift_dumbbell", "sit", "eat",
    "turn_steering_wheel", "phone", "boxing", "throw",
)
# Contents and styles may hold hyphens (walk-back, not-confident); neither holds an underscore.
BANDAI_NAMCO_NAME = re.compile(r"dataset-(?P<set>[12])_(?P<action>[a-z-]+)_(?P<style>[a-z-]+)_(?P<take>\d+)\.bvh$")


class DatasetError(PoseGenError):
    """A dataset path that holds no usable clips, or a malformed dataset file."""


@dataclasses.dataclass(frozen=True, eq=False)
class Clip:
    """One sequence: joints (T, 24, 3) in Y-up metres, its fps and labels."""

    name: str
    joints: np.ndarray
    fps: float
    action: str
    style: str | None = None

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])


def split_of(name: str, test_fraction: float = 0.1) -> str:
    """'train' or 'test', fixed per clip name (a hash), so no clip is in both."""
    return "test" if (zlib.crc32(name.encode()) % 1000) < test_fraction * 1000 else "train"


# ---------------------------------------------------------------- Bandai-Namco

def _bandai_namco_clip(name: str, text: str) -> Clip:
    m = BANDAI_NAMCO_NAME.search(name)
    if m is None:
        raise DatasetError(f"{name}: not a Bandai-Namco clip name (dataset-N_content_style_take.bvh)")
    clip = bvh.parse(text, name)
    joints = retarget.to_smpl24_joints(clip, retarget.BANDAI_NAMCO_MAP, scale=0.01, up="y", keep_first_frame=True)
    return Clip(os.path.basename(name), joints, clip.fps, m["action"], m["style"])


def _is_bandai_namco_bvh(name: str, source: str) -> bool:
    """Whether `name` is one of the dataset's clips. A .bvh file whose name does not say its
    content and style is refused by name rather than skipped: a reader must not drop a clip."""
    if BANDAI_NAMCO_NAME.search(name):
        return True
    if name.lower().endswith(".bvh"):
        raise DatasetError(f"{source}: {name} is not named as a Bandai-Namco clip (dataset-N_content_style_take.bvh); "
                           "its labels cannot be read")
    return False


def iter_bandai_namco(path: str | os.PathLike) -> Iterator[Clip]:
    """Clips of a Bandai-Namco archive (.tar.xz) or of a folder holding its .bvh files."""
    path = os.fspath(path)
    if os.path.isfile(path) and (path.endswith(".tar.xz") or tarfile.is_tarfile(path)):
        found = False
        with tarfile.open(path, "r:*") as tar:
            for member in tar:
                if member.isfile() and _is_bandai_namco_bvh(member.name, path):
                    found = True
                    stream = tar.extractfile(member)
                    assert stream is not None  # a regular file member
                    data = stream.read().decode("utf-8", "replace")
                    yield _bandai_namco_clip(member.name, data)
        if not found:
            raise DatasetError(f"{path}: archive holds no dataset-N_*.bvh clips")
        return
    if not os.path.isdir(path):
        raise DatasetError(f"{path}: no such archive or folder")
    files = sorted(
        os.path.join(root, f) for root, _, names in os.walk(path) for f in names
        if not is_hidden(f) and _is_bandai_namco_bvh(os.path.join(root, f), path)
    )
    if not files:
        raise DatasetError(f"{path}: folder holds no Bandai-Namco clips (dataset-N_content_style_take.bvh)")
    for f in files:
        with open(f, encoding="utf-8", errors="replace") as fh:
            yield _bandai_namco_clip(f, fh.read())


# ---------------------------------------------------------------- HumanAct12

HUMANACT12_NAME = re.compile(r"P\d+G\d+R\d+F\d+T\d+A(?P<coarse>\d{2})\d{2}\.npy$")
HUMANACT12_FPS = 20.0  # HumanAct12's sequences are sampled at 20 fps


def humanact12_camera_to_y_up(joints: np.ndarray) -> np.ndarray:
    """HumanAct12's camera frame (y down, z away from the camera) -> PoseGen's upright Y-up
    frame: a half turn about X, (x, y, z) -> (x, -y, -z). Its own inverse, so it also takes
    upright joints back to what Action2Motion's classifier reads. (..., 3) -> (..., 3)."""
    return np.asarray(joints, dtype=np.float64) * np.array([1.0, -1.0, -1.0])


def iter_humanact12_npy(folder: str | os.PathLike) -> Iterator[Clip]:
    """HumanAct12's folder of P01G01R01F0069T0143A0102.npy files, (T, 24, 3) each, as upright
    Y-up clips (see humanact12_camera_to_y_up)."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise DatasetError(f"{folder}: no such folder")
    files = sorted(f for f in os.listdir(folder) if HUMANACT12_NAME.search(f) and not is_hidden(f))
    if not files:
        raise DatasetError(f"{folder}: no HumanAct12 files (P..G..R..F....T....A....npy)")
    for f in files:
        match = HUMANACT12_NAME.search(f)
        assert match is not None  # files were selected by this pattern
        coarse = int(match["coarse"])
        if not 1 <= coarse <= len(HUMANACT12_ACTIONS):
            raise DatasetError(f"{os.path.join(folder, f)}: coarse action {coarse:02d} outside 01..12")
        try:
            joints = np.load(os.path.join(folder, f), allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DatasetError(f"{os.path.join(folder, f)}: not a readable .npy array ({e})") from None
        if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
            raise DatasetError(f"{os.path.join(folder, f)}: expected (T, 24, 3) joints, got {joints.shape}")
        yield Clip(f, humanact12_camera_to_y_up(joints), HUMANACT12_FPS, HUMANACT12_ACTIONS[coarse - 1])


# What a pickle of numpy arrays in plain containers needs (numpy 1 and 2 module names);
# every other global, the way a pickle runs code, is refused.
_PICKLE_GLOBALS = {(m, n) for m in ("numpy.core.multiarray", "numpy._core.multiarray") for n in ("_reconstruct", "scalar")} | {
    ("numpy", "ndarray"), ("numpy", "dtype")}


def load_array_pickle(path: str) -> object:
    """Unpickle a file that may hold only numpy arrays, numbers, strings and plain containers
    (dict, list, tuple): nothing in it can run code. DatasetError otherwise."""
    import pickle

    class ArrayUnpickler(pickle.Unpickler):
        def find_class(self, module: str, name: str):
            if (module, name) not in _PICKLE_GLOBALS:
                raise pickle.UnpicklingError(f"it asks for {module}.{name}; only numpy arrays and plain containers are read")
            return super().find_class(module, name)

    try:
        with open(path, "rb") as f:
            return ArrayUnpickler(f).load()
    except (OSError, pickle.UnpicklingError, EOFError, ImportError, AttributeError, ValueError, TypeError) as e:
        raise DatasetError(f"{path}: cannot read the pickle ({e})") from None


def iter_humanact12_pkl(path: str | os.PathLike) -> Iterator[Clip]:
    """ACTOR's humanact12poses.pkl: 'joints3D' (T, 24, 3) arrays and 'y' labels 0..11, as
    upright Y-up clips (see humanact12_camera_to_y_up)."""
    path = os.fspath(path)
    data = load_array_pickle(path)
    if not isinstance(data, dict) or "joints3D" not in data or "y" not in data:
        raise DatasetError(f"{path}: expected a dict with keys 'joints3D' and 'y'")
    for i, (joints, label) in enumerate(zip(data["joints3D"], data["y"])):
        try:
            joints = np.asarray(joints, dtype=np.float64)
            label = int(label)
        except (TypeError, ValueError) as e:
            raise DatasetError(f"{path}: sequence {i}: not numeric joints and an integer label ({e})") from None
        if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
            raise DatasetError(f"{path}: sequence {i}: expected (T, 24, 3) joints, got {joints.shape}")
        if not 0 <= label < len(HUMANACT12_ACTIONS):
            raise DatasetError(f"{path}: sequence {i}: label {label} outside 0..{len(HUMANACT12_ACTIONS) - 1}")
        yield Clip(f"humanact12-{i:04d}", humanact12_camera_to_y_up(joints), HUMANACT12_FPS, HUMANACT12_ACTIONS[label])


# ---------------------------------------------------------------- any BVH folder

def iter_bvh_folder(folder: str | os.PathLike, pattern: str = r"(?P<action>[^_/]+)",
                    options: retarget.RetargetOptions | None = None) -> Iterator[Clip]:
    """Every .bvh under `folder`, retargeted (with `options`); labels from `pattern` (groups
    'action', optional 'style') searched in the file name without extension."""
    options = options or retarget.RetargetOptions()
    folder = os.fspath(folder)
    regex = re.compile(pattern)
    if "action" not in regex.groupindex:
        raise DatasetError(f"label pattern {pattern!r} needs a named group (?P<action>...)")
    files = sorted(os.path.join(r, f) for r, _, fs in os.walk(folder) for f in fs
                   if f.lower().endswith(".bvh") and not is_hidden(f))
    if not files:
        raise DatasetError(f"{folder}: no .bvh files")
    for f in files:
        stem = os.path.splitext(os.path.basename(f))[0]
        m = regex.search(stem)
        if m is None:
            raise DatasetError(f"{f}: file name does not match the label pattern {pattern!r}")
        clip = bvh.read(f)
        joints = retarget.to_smpl24_joints(clip, options.joint_map, options.scale, options.up, options.keep_first_frame)
        yield Clip(os.path.basename(f), joints, clip.fps, m["action"], m.groupdict().get("style"))


# ---------------------------------------------------------------- clip operations

def resample(joints: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """(T, 24, 3) at fps_in -> (T', 24, 3) at fps_out by linear interpolation in time."""
    if abs(fps_in - fps_out) < 1e-6 * fps_out:
        return np.asarray(joints, dtype=np.float64)
    frames = joints.shape[0]
    duration = (frames - 1) / fps_in
    t_out = np.arange(int(np.floor(duration * fps_out + 1e-6)) + 1) / fps_out
    pos = t_out * fps_in
    i0 = np.clip(np.floor(pos).astype(int), 0, frames - 1)
    i1 = np.clip(i0 + 1, 0, frames - 1)
    w = (pos - i0)[:, None, None]
    return (1 - w) * joints[i0] + w * joints[i1]


def crop_or_pad(joints: np.ndarray, length: int, start: int) -> np.ndarray:
    """A `length`-frame window from `start`; short clips padded by repeating the last pose."""
    window = joints[start:start + length]
    if window.shape[0] < length:
        pad = np.repeat(window[-1:], length - window.shape[0], axis=0)
        window = np.concatenate([window, pad], axis=0)
    return window


DATASETS = ("bandai", "bandai2", "bandai1", "humanact12", "bvh")
BANDAI_NAMCO_PARTS = (2, 1)  # "bandai": both datasets, one vocabulary (a content or style of the same name is one label)


def open_dataset(spec: str, shared: str | None = None, options: retarget.RetargetOptions | None = None) -> Iterator[Clip]:
    """Clips of a dataset named on the command line.

    spec: 'bandai' (datasets 2 and 1 together), 'bandai2' / 'bandai1' (from ../shared, or the
    POSEGEN_SHARED folder), or a path:
    a Bandai-Namco archive or folder, a HumanAct12 folder or .pkl, or a folder of BVH files
    (retargeted with `options`).
    """
    from .paths import bandai_namco_source

    if spec == "bandai":
        return itertools.chain(*(iter_bandai_namco(bandai_namco_source(n, shared)) for n in BANDAI_NAMCO_PARTS))
    if spec in ("bandai2", "bandai1"):
        return iter_bandai_namco(bandai_namco_source(int(spec[-1]), shared))
    if not os.path.exists(spec):
        raise DatasetError(f"unknown dataset {spec!r}: not one of {', '.join(DATASETS[:3])} and no such path")
    if spec.endswith(".pkl"):
        return iter_humanact12_pkl(spec)
    if os.path.isdir(spec):
        names = os.listdir(spec)
        if any(HUMANACT12_NAME.search(n) for n in names):
            return iter_humanact12_npy(spec)
        if any(BANDAI_NAMCO_NAME.search(n) for n in names) or os.path.isdir(os.path.join(spec, "data")):
            return iter_bandai_namco(spec)
        return iter_bvh_folder(spec, options=options)
    return iter_bandai_namco(spec)

