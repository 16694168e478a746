"""`Motion`: the one data type that flows from the generator to exporters and Blender."""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from ..errors import PoseGenError
from ..geometry import kinematics
from ..geometry import lie as lie_mod
from ..geometry.skeleton import JOINT_NAMES, NUM_JOINTS

# Motions converted per array pass in many_from_lie: bigger chunks mean fewer numpy calls, whose
# Python (holding the GIL) is what keeps the conversion's threads from running side by side;
# 256 x 60 frames is ~30 MB of temporaries.
MAX_CHUNK = 256


def drawn_style_metadata(drawn: bool, style: str | None) -> dict:
    """The metadata that marks a Motion's style as drawn for "any style" (Generator.any_styles)."""
    return {"style_drawn": True} if drawn and style is not None else {}


class MotionError(PoseGenError):
    """A Motion was built from arrays of the wrong shape or with bad values."""


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """A 24-joint SMPL motion in Y-up metres.

    fps: frames per second (> 0).
    joints: (T, 24, 3) world joint positions.
    root_translation: (T, 3) pelvis position.
    local_quat_wxyz: (T, 24, 4) unit quaternions, parent-relative rotations of the rig with
        `rest_offsets`; rig forward kinematics gives `joints`.
    rest_offsets: (24, 3) parent-relative rest offsets (rest rotations are the identity).
    action, style: labels, or None.
    metadata: free-form JSON-able facts (source file, model, seed, ...).
    """

    fps: float
    joints: np.ndarray
    root_translation: np.ndarray
    local_quat_wxyz: np.ndarray
    rest_offsets: np.ndarray
    action: str | None = None
    style: str | None = None
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        def arr(name: str, shape: tuple[int | None, ...]) -> np.ndarray:
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
                want = "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"
                raise MotionError(f"Motion.{name} must have shape {want}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                bad = np.argwhere(~np.isfinite(a))[0]
                raise MotionError(f"Motion.{name} has a non-finite value at index {tuple(int(i) for i in bad)}")
            a = a.copy()
            a.setflags(write=False)
            object.__setattr__(self, name, a)
            return a

        if not (np.isfinite(self.fps) and self.fps > 0):
            raise MotionError(f"Motion.fps must be a positive number, got {self.fps!r}")
        joints = arr("joints", (None, NUM_JOINTS, 3))
        frames = joints.shape[0]
        if frames < 1:
            raise MotionError("Motion has zero frames")
        root = arr("root_translation", (frames, 3))
        quats = arr("local_quat_wxyz", (frames, NUM_JOINTS, 4))
        arr("rest_offsets", (NUM_JOINTS, 3))
        norms = np.linalg.norm(quats, axis=-1)
        if np.max(np.abs(norms - 1.0)) > 1e-6:
            t, j = np.unravel_index(np.argmax(np.abs(norms - 1.0)), norms.shape)
            raise MotionError(
                f"Motion.local_quat_wxyz is not unit length at frame {t}, joint {JOINT_NAMES[j]} (norm {norms[t, j]:.6f})"
            )
        if np.max(np.abs(root - joints[:, 0])) > 1e-6:
            raise MotionError("Motion.root_translation must equal the pelvis joint positions")
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "metadata", dict(self.metadata))

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    @property
    def bone_lengths(self) -> np.ndarray:
        """(24,) rest bone lengths in metres (pelvis: 0)."""
        return np.linalg.norm(self.rest_offsets, axis=-1)

    @classmethod
    def from_joints(cls, joints: np.ndarray, fps: float, rest_offsets: np.ndarray | None = None, **labels: Any) -> Motion:
        """Build from (T, 24, 3) joint positions; rotations by rig inverse kinematics.

        Without `rest_offsets` the rest pose is fitted to the clip (its own bone lengths). The
        Motion's joints are what its rotations produce (rig FK), as for every Motion: input
        whose bones change length from frame to frame (non-rigid captures, hand-made joints)
        cannot be reproduced exactly, and how far the fit lands from the input is recorded in
        metadata["fit_error_m"] (the largest joint distance, metres).
        """
        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
            raise MotionError(f"joints must have shape (T, {NUM_JOINTS}, 3), got {joints.shape}")
        if joints.shape[0] < 1:
            raise MotionError("Motion has zero frames")
        if not np.all(np.isfinite(joints)):
            raise MotionError("joints contain non-finite values")
        rest = lie_mod.rest_offsets_from_joints(joints) if rest_offsets is None else np.asarray(rest_offsets, dtype=np.float64)
        quats, fitted = lie_mod.fit_rig(joints, rest)
        metadata = {**labels.pop("metadata", {}), "fit_error_m": float(np.linalg.norm(fitted - joints, axis=-1).max())}
        return cls(fps=fps, joints=fitted, root_translation=fitted[:, 0], local_quat_wxyz=quats, rest_offsets=rest,
                   metadata=metadata, **labels)

    @classmethod
    def from_rotations(
        cls, root_translation: np.ndarray, local_quat_wxyz: np.ndarray, rest_offsets: np.ndarray, fps: float, **labels: Any
    ) -> Motion:
        """Build from (T, 3) root translation and (T, 24, 4) rig rotations; joints by rig FK."""
        q = np.asarray(local_quat_wxyz, dtype=np.float64)
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        joints = kinematics.rig_to_joints(root_translation, q, rest_offsets)
        return cls(fps=fps, joints=joints, root_translation=joints[:, 0], local_quat_wxyz=q, rest_offsets=rest_offsets, **labels)

    @classmethod
    def from_lie(
        cls, root_translation: np.ndarray, lie: np.ndarray, rest_offsets: np.ndarray, fps: float, **labels: Any
    ) -> Motion:
        """Build from Action2Motion's (T, 3) root and (T, 24, 3) Lie parameters.

        Chain FK with the rest bone lengths, then the rig rotations; the joints are the rig's
        FK so that rotations and joints agree exactly.
        """
        return cls.many_from_lie(np.asarray(root_translation)[None], np.asarray(lie)[None], rest_offsets, fps, [labels])[0]

    @classmethod
    def many_from_lie(
        cls, root_translation: np.ndarray, lie: np.ndarray, rest_offsets: np.ndarray, fps: float,
        labels: Sequence[dict[str, Any]], chunk: int | None = None, dtype: type[np.floating] = np.float64,
    ) -> list[Motion]:
        """from_lie for a batch: root_translation (B, T, 3), lie (B, T, 24, 3), one dict of
        labels per motion; dtype: the kinematics' float type (lie.lie_to_rig; the Motions hold
        float64 either way). The kinematics run on `chunk` motions at a time (lie.lie_to_rig:
        element-wise operations on rows of all their frames; default: the batch split evenly
        over the cores, at most MAX_CHUNK motions, so memory stays bounded), the chunks in
        threads, one per core (numpy's array work runs outside the GIL: 1.6x on two cores for
        chunks of 250), and each chunk's Motions share its arrays (_sharing)."""
        root_translation, lie = np.asarray(root_translation), np.asarray(lie)
        if not (root_translation.shape[0] == lie.shape[0] == len(labels)):
            raise MotionError(f"many_from_lie: {root_translation.shape[0]} roots, {lie.shape[0]} Lie sequences and "
                              f"{len(labels)} label dicts; they must be one per motion")
        rest = np.asarray(rest_offsets, dtype=np.float64)
        cores = os.cpu_count() or 1
        size = max(1, min(MAX_CHUNK, -(-len(labels) // cores))) if chunk is None else chunk

        def convert(start: int) -> list[Motion]:
            part = slice(start, start + size)
            joints, quats = lie_mod.lie_to_rig(root_translation[part], lie[part], rest, dtype)
            return cls._sharing(fps, joints, quats, rest, labels[part])

        starts = range(0, len(labels), size)
        workers = min(cores, len(starts))
        if workers < 2:
            return [m for start in starts for m in convert(start)]
        with ThreadPoolExecutor(workers) as pool:
            return [m for part in pool.map(convert, starts) for m in part]

    @classmethod
    def _sharing(cls, fps: float, joints: np.ndarray, local_quat_wxyz: np.ndarray, rest_offsets: np.ndarray,
                 labels: Sequence[dict[str, Any]]) -> list[Motion]:
        """Motions that are views of one batch's arrays, joints (B, T, 24, 3) and local_quat_wxyz
        (B, T, 24, 4) from rig FK (lie.lie_to_rig, whose quaternions are unit by construction),
        made read-only: the checks and copies __post_init__ makes per motion (a quarter of the
        conversion's time), made once for the batch. A batch that fails them is built motion by
        motion, so that the error names its motion's frame and joint as always."""
        quats = np.asarray(local_quat_wxyz, dtype=np.float64)  # unit by construction: only finiteness is checked
        fields = {f.name for f in dataclasses.fields(cls)}
        if not (np.all(np.isfinite(quats)) and np.all(np.isfinite(joints)) and np.isfinite(fps) and fps > 0
                and all(set(label) <= fields for label in labels)):
            return [cls(fps=fps, joints=joints[i], root_translation=joints[i, :, 0], local_quat_wxyz=quats[i],
                        rest_offsets=rest_offsets, **labels[i]) for i in range(len(labels))]
        root = joints[:, :, 0].copy()
        rest = np.array(rest_offsets, dtype=np.float64)
        for a in (joints, root, quats, rest):
            a.setflags(write=False)  # views of a read-only array cannot be made writeable
        motions = []
        for i, label in enumerate(labels):
            m = object.__new__(cls)
            for name, value in (("fps", float(fps)), ("joints", joints[i]), ("root_translation", root[i]),
                                ("local_quat_wxyz", quats[i]), ("rest_offsets", rest),
                                ("action", label.get("action")), ("style", label.get("style")),
                                ("metadata", dict(label.get("metadata", {})))):
                object.__setattr__(m, name, value)
            motions.append(m)
        return motions

    def resampled(self, fps: float) -> Motion:
        """The motion at another frame rate over the same duration (the last frame at or
        before the end): root translation interpolated linearly, rotations by slerp."""
        from ..geometry import rotations as rot

        if not (np.isfinite(fps) and fps > 0):
            raise MotionError(f"cannot resample to {fps!r} fps; give a positive frame rate")
        if abs(fps - self.fps) < 1e-9 * fps:
            return self
        times = np.arange(int(np.floor(self.duration * fps + 1e-6)) + 1) / fps
        position = times * self.fps
        i0 = np.minimum(np.floor(position).astype(np.int64), self.num_frames - 1)
        i1 = np.minimum(i0 + 1, self.num_frames - 1)
        w = position - i0
        root = (1 - w)[:, None] * self.root_translation[i0] + w[:, None] * self.root_translation[i1]
        quats = rot.quat_wxyz_slerp(self.local_quat_wxyz[i0], self.local_quat_wxyz[i1], np.repeat(w[:, None], NUM_JOINTS, 1))
        return Motion.from_rotations(root, quats, self.rest_offsets, fps, action=self.action, style=self.style,
                                     metadata={**self.metadata, "resampled_from_fps": self.fps})

    def save_npz(self, path: str) -> None:
        """Write the motion to an .npz file (atomically)."""
        import json

        from .._io import atomic_write

        with atomic_write(path) as f:
            np.savez(
                f,
                fps=self.fps,
                joints=self.joints,
                root_translation=self.root_translation,
                local_quat_wxyz=self.local_quat_wxyz,
                rest_offsets=self.rest_offsets,
                joint_names=np.array(JOINT_NAMES),
                labels=json.dumps({"action": self.action, "style": self.style, "metadata": self.metadata}),
            )

    @classmethod
    def load_npz(cls, path: str) -> Motion:
        """Read a motion written by save_npz; errors name the file."""
        import json
        import zipfile

        try:
            with np.load(path, allow_pickle=False) as data:
                labels = json.loads(str(data["labels"]))
                if not isinstance(labels, dict) or not all(
                        isinstance(labels.get(k), (str, type(None))) for k in ("action", "style")):
                    raise MotionError("its labels are not {action, style, metadata}")
                return cls(
                    fps=float(data["fps"]),
                    joints=data["joints"],
                    root_translation=data["root_translation"],
                    local_quat_wxyz=data["local_quat_wxyz"],
                    rest_offsets=data["rest_offsets"],
                    action=labels.get("action"),
                    style=labels.get("style"),
                    metadata=labels.get("metadata", {}),
                )
        except MotionError as e:
            raise MotionError(f"{path}: {e}") from None
        except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as e:
            raise MotionError(f"{path}: not a PoseGen motion file ({e})") from None
