"""Motion -> BVH, in the form every importer agrees on: root OFFSET 0 with 6 channels, three
rotation channels on every other joint, OFFSETs from the Motion's rest skeleton. A motion
with root motion (directing.with_root_motion) gets a root joint on the floor above the
pelvis, both with 6 channels."""
from __future__ import annotations

import numpy as np

from posegen_core._io import atomic_write
from posegen_core.errors import PoseGenError
from posegen_core.geometry import rotations as rot
from posegen_core.geometry.skeleton import CHILDREN, JOINT_NAMES, NUM_JOINTS
from posegen_core.motion.directing import ROOT_BONE, has_root_motion, pelvis_under_root, root_motion_track
from posegen_core.motion.motion import Motion
from posegen_core.motion.retarget import MIXAMO_MAP

UNITS = {"m": 1.0, "cm": 100.0}
NAMINGS = ("smpl", "mixamo")


def joint_names(naming: str) -> list[str]:
    """The 24 joint names in `naming` ('smpl' or 'mixamo')."""
    if naming == "smpl":
        return list(JOINT_NAMES)
    if naming == "mixamo":
        return ["mixamorig:" + MIXAMO_MAP[n] for n in JOINT_NAMES]
    raise PoseGenError(f"unknown joint naming {naming!r}; valid: {', '.join(NAMINGS)}")


def _hierarchy(names: list[str], offsets: np.ndarray, order: str, root_bone: bool = False) -> tuple[list[str], list[int]]:
    """HIERARCHY lines, and the joints in file order (depth first), which MOTION rows follow.
    root_bone: a root joint on the floor above the pelvis (6 channels each, the pelvis's
    position then relative to it)."""
    rot_channels = " ".join(f"{axis}rotation" for axis in order)
    lines = ["HIERARCHY"]
    file_order: list[int] = []
    if root_bone:
        lines += [f"ROOT {ROOT_BONE}", "{", "\tOFFSET 0.000000 0.000000 0.000000",
                  f"\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}"]

    def joint(j: int, depth: int) -> None:
        file_order.append(j)
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if j == 0 and not root_bone else 'JOINT'} {names[j]}")
        lines.append(f"{pad}{{")
        off = np.zeros(3) if j == 0 else offsets[j]
        lines.append(f"{pad}\tOFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if j == 0:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rot_channels}")
        if CHILDREN[j]:
            for c in CHILDREN[j]:
                joint(c, depth + 1)
        else:
            # End Site: half the leaf's own bone again, so importers draw a visible tip.
            tip = 0.5 * offsets[j]
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {tip[0]:.6f} {tip[1]:.6f} {tip[2]:.6f}", f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    joint(0, 1 if root_bone else 0)
    if root_bone:
        lines.append("}")
    return lines, file_order


def check_bvh_options(order: str, units: str, naming: str) -> str:
    """The upper-cased Euler order; PoseGenError naming the valid choices for any bad option."""
    order = rot.check_euler_order(order)
    if units not in UNITS:
        raise PoseGenError(f"unknown units {units!r}; valid: {', '.join(UNITS)}")
    joint_names(naming)
    return order


def motion_to_bvh_text(motion: Motion, order: str = "ZXY", units: str = "m", naming: str = "smpl") -> str:
    """The BVH file text of a Motion (Y-up; `units` 'm' or 'cm'; Euler `order` of the channels)."""
    order = check_bvh_options(order, units, naming)
    scale = UNITS[units]
    names = joint_names(naming)
    root_bone = has_root_motion(motion)
    lines, file_order = _hierarchy(names, motion.rest_offsets * scale, order, root_bone)
    quats = motion.local_quat_wxyz.copy()
    pelvis = motion.root_translation
    leading = []
    if root_bone:  # the root's position and turn, then the pelvis relative to it
        root_position, root_quat = root_motion_track(motion)
        pelvis, quats[:, 0] = pelvis_under_root(motion, root_position, root_quat)
        leading = [root_position * scale, np.rad2deg(rot.matrix_to_euler(rot.quat_wxyz_to_matrix(root_quat), order))]
    lines += _motion_header(motion.num_frames, motion.fps)
    lines += _frame_lines(pelvis, quats, file_order, order, scale, leading)
    return "\n".join(lines) + "\n"


def _motion_header(frames: int, fps: float) -> list[str]:
    # repr-exact frame time: a fixed 8 decimals would write 1e-300 s (or any rate over 2e8 fps) as 0
    return ["MOTION", f"Frames: {frames}", f"Frame Time: {1.0 / fps!r}"]


def _frame_lines(pelvis: np.ndarray, quats: np.ndarray, file_order: list[int], order: str, scale: float,
                 leading: list[np.ndarray] | None = None) -> list[str]:
    """The MOTION rows of frames: pelvis (T, 3) metres, rig rotations (T, 24, 4), after `leading` columns."""
    angles = np.rad2deg(rot.matrix_to_euler(rot.quat_wxyz_to_matrix(quats[:, file_order]), order))  # (T, 24, 3), file order
    rows = [*(leading or []), pelvis * scale, angles[:, 0], angles[:, 1:].reshape(len(pelvis), 3 * (NUM_JOINTS - 1))]
    data = np.concatenate(rows, axis=1)
    row = " ".join(["%.6f"] * data.shape[1])
    return [row % tuple(r) for r in data.tolist()]


def write_bvh_chunks(path: str, rest_offsets: np.ndarray, fps: float, frames: int, chunks, order: str = "ZXY",
                     units: str = "m", naming: str = "smpl") -> str:
    """write_bvh of a motion without root motion that comes in chunks of frames (posegen.streaming):
    `chunks` yields (root_translation (n, 3), local_quat_wxyz (n, 24, 4)) for `frames` frames in
    all; the text is written a chunk at a time into the temporary file renamed into place."""
    order = check_bvh_options(order, units, naming)
    scale = UNITS[units]
    lines, file_order = _hierarchy(joint_names(naming), rest_offsets * scale, order)
    written = 0
    with atomic_write(path) as f:
        f.write(("\n".join(lines + _motion_header(frames, fps)) + "\n").encode())
        for root, quats in chunks:
            f.write(("\n".join(_frame_lines(root, quats, file_order, order, scale)) + "\n").encode())
            written += len(root)
        if written != frames:
            raise PoseGenError(f"{path}: {written} frames came for the {frames} declared")
    return path


def write_bvh(motion: Motion, path: str, order: str = "ZXY", units: str = "m", naming: str = "smpl") -> str:
    """Write a Motion as BVH atomically; returns the path."""
    text = motion_to_bvh_text(motion, order, units, naming)
    with atomic_write(path) as f:
        f.write(text.encode())
    return path
