"""Training data: clips -> canonical 60-frame windows of Lie features, cached on disk.

Each window is resampled to the model's fps, turned so the body faces +Z at its first frame
with the pelvis above the origin, and stored with its joint positions (the MSE target) and
its clip's bone lengths. The cache also holds the label vocabularies, per-dimension
normalisation statistics of the training split, and the mean rest skeleton.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
import zlib

import numpy as np

from posegen_core.geometry import lie
from posegen_core.geometry.features import FEATURE_DIM, lie_to_features
from posegen_core.motion import retarget

from . import datasets, paths

CACHE_VERSION = 4


# Features whose standard deviation over the training frames is below this are constant
# for the model: the swing-only Lie vectors never set some twists (hips, spine1, collars).
ACTIVE_STD_MIN = 1e-2


def active_features(features: np.ndarray) -> np.ndarray:
    """(..., 72) training features -> (72,) bool: the features that vary in the data."""
    return features.reshape(-1, FEATURE_DIM).std(axis=0) >= ACTIVE_STD_MIN


@dataclasses.dataclass
class WindowSet:
    """Windows of one dataset, with what training and export need."""

    features: np.ndarray      # (N, T, 72) float32
    joints: np.ndarray        # (N, T, 24, 3) float32
    bone_lengths: np.ndarray  # (N, 24) float32
    action: np.ndarray        # (N,) int64 index into actions
    style: np.ndarray         # (N,) int64 index into styles, -1 where unlabelled
    clip: np.ndarray          # (N,) int64 index into clip_names
    is_test: np.ndarray       # (N,) bool
    actions: list[str]
    styles: list[str]
    clip_names: list[str]
    feature_mean: np.ndarray  # (72,)
    feature_std: np.ndarray   # (72,)
    rest_offsets: np.ndarray  # (24, 3) mean rest skeleton of the training clips
    fps: float
    source: str

    def subset(self, split: str) -> np.ndarray:
        """Window indices of 'train', 'test' or 'all'."""
        if split == "all":
            return np.arange(len(self.action))
        return np.nonzero(self.is_test == (split == "test"))[0]

    def save(self, path: str) -> None:
        from posegen_core._io import atomic_write

        arrays = {k: v for k, v in dataclasses.asdict(self).items() if isinstance(v, np.ndarray)}
        meta = {k: v for k, v in dataclasses.asdict(self).items() if not isinstance(v, np.ndarray)}
        with atomic_write(path) as f:
            np.savez(f, meta=json.dumps(meta), **arrays)

    def restricted(self, min_clips: int, log=print) -> WindowSet:
        """Only the windows of actions with at least `min_clips` training clips (an action of
        one or two takes can only be replayed, not varied); the actions left out are named."""
        train = ~self.is_test
        clips = [len(np.unique(self.clip[train & (self.action == a)])) for a in range(len(self.actions))]
        kept = [a for a, n in enumerate(clips) if n >= min_clips]
        dropped = [f"{self.actions[a]} ({clips[a]})" for a in range(len(self.actions)) if a not in kept]
        if dropped and log:
            log(f"left out, fewer than {min_clips} training clips: {', '.join(dropped)}")
        if not kept:
            raise datasets.DatasetError(f"{self.source}: no action has {min_clips} training clips")
        remap = np.full(len(self.actions), -1)
        remap[kept] = np.arange(len(kept))
        keep = np.isin(self.action, kept)
        styles_used = sorted(set(self.style[keep & (self.style >= 0)].tolist()))
        style_remap = np.full(len(self.styles) + 1, -1)
        style_remap[styles_used] = np.arange(len(styles_used))
        return dataclasses.replace(
            self, features=self.features[keep], joints=self.joints[keep], bone_lengths=self.bone_lengths[keep],
            action=remap[self.action[keep]], style=style_remap[self.style[keep]], clip=self.clip[keep],
            is_test=self.is_test[keep], actions=[self.actions[a] for a in kept],
            styles=[self.styles[s] for s in styles_used])

    @classmethod
    def load(cls, path: str) -> WindowSet:
        with np.load(path, allow_pickle=False) as d:
            meta = json.loads(str(d["meta"]))
            arrays = {k: d[k] for k in d.files if k != "meta"}
        return cls(**arrays, **meta)


def clip_windows(clip: datasets.Clip, fps: float, length: int, stride: int):
    """Canonical windows of one clip: yields (features (T, 72), joints (T, 24, 3))."""
    joints = datasets.resample(clip.joints, clip.fps, fps)
    starts = range(0, max(joints.shape[0] - length, 0) + 1, stride)
    for s in starts:
        window = retarget.canonical_facing(datasets.crop_or_pad(joints, length, s))
        root, lie_params = lie.joints_to_lie(window)
        yield lie_to_features(root, lie_params), window


# An action with at least this many clips keeps one held out even where the hash split holds
# none out (dataset-1's walk-left and walk-right: 15 takes each).
MIN_CLIPS_FOR_HELD_OUT = 5


def held_out_clips(names: list[str], actions: list[int]) -> np.ndarray:
    """(clips,) bool: the clips held out for testing, a fixed 10% by name (datasets.split_of),
    plus, for an action the hash left without one, its clip of the lowest hash."""
    is_test = np.array([datasets.split_of(n) == "test" for n in names], dtype=bool)
    action = np.asarray(actions)
    for a in np.unique(action):
        mine = np.flatnonzero(action == a)
        if len(mine) >= MIN_CLIPS_FOR_HELD_OUT and not is_test[mine].any():
            is_test[min(mine, key=lambda i: zlib.crc32(names[i].encode()) % 1000)] = True
    return is_test


def build(clips, source: str, fps: float = 20.0, length: int = 60, stride: int = 5, log=print) -> WindowSet:
    """Window every clip (an iterable of datasets.Clip)."""
    feats, jts, lens, acts, stys, clip_ids, names, rests = [], [], [], [], [], [], [], []
    action_names: dict[str, int] = {}
    style_names: dict[str, int] = {}
    t0 = time.time()
    clip_actions: list[int] = []
    for ci, clip in enumerate(clips):
        a = action_names.setdefault(clip.action, len(action_names))
        s = -1 if clip.style is None else style_names.setdefault(clip.style, len(style_names))
        rest = lie.rest_offsets_from_joints(clip.joints[:: max(1, clip.num_frames // 20)])
        rests.append(rest)
        bone_lengths = np.linalg.norm(rest, axis=-1)
        names.append(clip.name)
        clip_actions.append(a)
        for f, j in clip_windows(clip, fps, length, stride):
            feats.append(f.astype(np.float32))
            jts.append(j.astype(np.float32))
            lens.append(bone_lengths.astype(np.float32))
            acts.append(a)
            stys.append(s)
            clip_ids.append(ci)
        if log and (ci + 1) % 250 == 0:
            log(f"  {ci + 1} clips, {len(feats)} windows, {time.time() - t0:.0f} s")
    if not feats:
        raise datasets.DatasetError(f"{source}: no clips")
    clip_is_test = held_out_clips(names, clip_actions)
    if log:
        counts = np.bincount(clip_actions, minlength=len(action_names))
        log(f"read {len(names)} clips from {source}: " + ", ".join(f"{a} {counts[i]}" for a, i in sorted(action_names.items()))
            + f"; {int(clip_is_test.sum())} held out")
    rests = [r for r, t in zip(rests, clip_is_test) if not t]
    features = np.stack(feats)
    is_test_a = clip_is_test[np.array(clip_ids)]
    train = features[~is_test_a] if (~is_test_a).any() else features
    # Sort the vocabularies so indices do not depend on file order.
    action_list, style_list = sorted(action_names), sorted(style_names)
    remap_a = np.array([action_list.index(n) for n in action_names])
    remap_s = np.array([style_list.index(n) for n in style_names] + [-1])
    std = train.reshape(-1, FEATURE_DIM).std(axis=0)
    return WindowSet(
        features=features,
        joints=np.stack(jts),
        bone_lengths=np.stack(lens),
        action=remap_a[np.array(acts)],
        style=remap_s[np.array(stys)],
        clip=np.array(clip_ids),
        is_test=is_test_a,
        actions=action_list,
        styles=style_list,
        clip_names=names,
        feature_mean=train.reshape(-1, FEATURE_DIM).mean(axis=0),
        feature_std=np.maximum(std, 1e-3),
        rest_offsets=np.mean(rests or [rest], axis=0),
        fps=fps,
        source=source,
    )


def load_or_build(spec: str, fps: float = 20.0, length: int = 60, stride: int = 5, log=print,
                  min_clips: int = 1) -> WindowSet:
    """The cached WindowSet of a dataset spec (see posegen.train.datasets.open_dataset), with
    only the actions that have at least `min_clips` training clips (see WindowSet.restricted)."""
    windows = _load_or_build_all(spec, fps, length, stride, log)
    return windows.restricted(min_clips, log) if min_clips > 1 else windows


def _load_or_build_all(spec: str, fps: float, length: int, stride: int, log) -> WindowSet:
    key = hashlib.sha1(json.dumps([CACHE_VERSION, os.path.abspath(spec) if os.path.exists(spec) else spec,
                                   fps, length, stride]).encode()).hexdigest()[:12]
    path = os.path.join(paths.cache_dir(), "features", f"{os.path.basename(spec.rstrip('/'))}-{key}.npz")
    if os.path.exists(path):
        return WindowSet.load(path)
    if spec in ("bandai2", "bandai1"):
        paths.unpack_bandai_namco(int(spec[-1]))
    if spec == "bandai":
        for part in datasets.BANDAI_NAMCO_PARTS:
            paths.unpack_bandai_namco(part)
    if log:
        log(f"preprocessing {spec} into {path} (once)")
    windows = build(datasets.open_dataset(spec), spec, fps, length, stride, log)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    windows.save(path)
    return windows
