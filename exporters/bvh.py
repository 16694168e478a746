"""Motion -> BVH, in the form every importer agrees on: root OFFSET 0 with 6 channels, three
rotation channels on every other joint, OFFSETs from the Motion's rest skeleton."""
from __future__ import annotations

import numpy as np

from posegen_core import rotations as rot
from posegen_core._io import atomic_write
from posegen_core.errors import PoseGenError
from posegen_core.motion import Motion
from posegen_core.retarget import MIXAMO_MAP
from posegen_core.skeleton import CHILDREN, JOINT_NAMES, NUM_JOINTS

UNITS = {"m": 1.0, "cm": 100.0}
NAMINGS = ("smpl", "mixamo")


def joint_names(naming: str) -> list[str]:
    """The 24 joint names in `naming` ('smpl' or 'mixamo')."""
    if naming == "smpl":
        return list(JOINT_NAMES)
    if naming == "mixamo":
        return ["mixamorig:" + MIXAMO_MAP[n] for n in JOINT_NAMES]
    raise PoseGenError(f"unknown joint naming {naming!r}; valid: {', '.join(NAMINGS)}")


def _hierarchy(names: list[str], offsets: np.ndarray, order: str) -> tuple[list[str], list[int]]:
    """HIERARCHY lines, and the joints in file order (depth first), which MOTION rows follow."""
    rot_channels = " ".join(f"{axis}rotation" for axis in order)
    lines = ["HIERARCHY"]
    file_order: list[int] = []

    def joint(j: int, depth: int) -> None:
        file_order.append(j)
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {names[j]}")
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

    joint(0, 0)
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
    lines, file_order = _hierarchy(names, motion.rest_offsets * scale, order)
    local = rot.quat_wxyz_to_matrix(motion.local_quat_wxyz[:, file_order])
    angles = np.rad2deg(rot.matrix_to_euler(local, order))  # (T, 24, 3) in file order
    data = np.concatenate([motion.root_translation * scale, angles.reshape(motion.num_frames, 3 * NUM_JOINTS)], axis=1)
    row = " ".join(["%.6f"] * data.shape[1])
    # repr-exact frame time: a fixed 8 decimals would write 1e-300 s (or any rate over 2e8 fps) as 0
    lines += ["MOTION", f"Frames: {motion.num_frames}", f"Frame Time: {1.0 / motion.fps!r}"]
    lines += [row % tuple(r) for r in data.tolist()]
    return "\n".join(lines) + "\n"


def write_bvh(motion: Motion, path: str, order: str = "ZXY", units: str = "m", naming: str = "smpl") -> str:
    """Write a Motion as BVH atomically; returns the path."""
    text = motion_to_bvh_text(motion, order, units, naming)
    with atomic_write(path) as f:
        f.write(text.encode())
    return path
