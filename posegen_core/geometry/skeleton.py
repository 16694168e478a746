"""The 24-joint SMPL skeleton: names, tree, Action2Motion's kinematic chains and raw offsets.

Coordinates are Y-up metres, the body faces +Z and its left side is +X at rest.
"""
from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)
NUM_JOINTS = len(JOINT_NAMES)

# SMPL tree: the arms hang from the collars, the collars and the neck from spine3.
PARENTS = np.array(
    [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21],
    dtype=np.int64,
)

# The child joint a joint's bone points at (a bone from joint to joint): the only child, or
# for the joints with several, the one along the spine. Leaves (head, feet, hands) have none.
BONE_CHILD: dict[int, int] = {0: 3, 9: 12} | {int(PARENTS[c]): c for c in range(1, len(JOINT_NAMES)) if PARENTS[c] not in (0, 9)}

# Action2Motion's kinematic chains: each starts from the identity rotation (the arm chains
# do not inherit the spine's rotation), so the Lie parameters hold swing only.
KINEMATIC_CHAINS: tuple[tuple[int, ...], ...] = (
    (0, 1, 4, 7, 10),
    (0, 2, 5, 8, 11),
    (0, 3, 6, 9, 12, 15),
    (9, 13, 16, 18, 20, 22),
    (9, 14, 17, 19, 21, 23),
)

# Action2Motion's unit rest directions of each joint's incoming bone (joint 0: none).
RAW_OFFSETS = np.array(
    [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0],
     [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0],
     [-1, 0, 0], [0, 0, 1]] + [[0, -1, 0]] * 8,
    dtype=np.float64,
)

# Rest pose of an adult body (about 1.75 m), parent-relative joint offsets in metres: a
# T-pose with arms along +-X. Used where no measured skeleton is at hand.
DEFAULT_REST_OFFSETS = np.array(
    [
        [0.0, 0.0, 0.0],        # pelvis
        [0.075, -0.085, 0.0],   # left_hip
        [-0.075, -0.085, 0.0],  # right_hip
        [0.0, 0.11, -0.02],     # spine1
        [0.0, -0.39, 0.0],      # left_knee
        [0.0, -0.39, 0.0],      # right_knee
        [0.0, 0.135, 0.0],      # spine2
        [0.0, -0.40, -0.03],    # left_ankle
        [0.0, -0.40, -0.03],    # right_ankle
        [0.0, 0.055, 0.0],      # spine3
        [0.0, -0.06, 0.13],     # left_foot
        [0.0, -0.06, 0.13],     # right_foot
        [0.0, 0.21, -0.02],     # neck
        [0.075, 0.12, 0.0],     # left_collar
        [-0.075, 0.12, 0.0],    # right_collar
        [0.0, 0.09, 0.05],      # head
        [0.12, 0.035, 0.0],     # left_shoulder
        [-0.12, 0.035, 0.0],    # right_shoulder
        [0.26, 0.0, 0.0],       # left_elbow
        [-0.26, 0.0, 0.0],      # right_elbow
        [0.25, 0.0, 0.0],       # left_wrist
        [-0.25, 0.0, 0.0],      # right_wrist
        [0.085, 0.0, 0.0],      # left_hand
        [-0.085, 0.0, 0.0],     # right_hand
    ],
    dtype=np.float64,
)


def children_of(joint: int) -> list[int]:
    """Direct children of `joint` in the SMPL tree."""
    return [int(c) for c in np.nonzero(PARENTS == joint)[0]]


CHILDREN: tuple[tuple[int, ...], ...] = tuple(tuple(children_of(j)) for j in range(NUM_JOINTS))

# Joints with several children, and the (left, right, up) children that fix their frame.
BRANCH_FRAMES: dict[int, tuple[int, int, int]] = {0: (1, 2, 3), 9: (13, 14, 12)}

# Graph edges (parent, child) of the tree, for the GCN and drawing.
EDGES: tuple[tuple[int, int], ...] = tuple((int(PARENTS[j]), j) for j in range(1, NUM_JOINTS))


def _depths() -> np.ndarray:
    depth = np.zeros(NUM_JOINTS, dtype=np.int64)
    for j in range(1, NUM_JOINTS):
        depth[j] = depth[PARENTS[j]] + 1
    return depth


# Joints grouped by depth in the tree (root first): a level's joints depend only on earlier
# levels, so tree passes can handle a whole level in one array operation.
LEVELS: tuple[np.ndarray, ...] = tuple(np.nonzero(_depths() == d)[0] for d in range(int(_depths().max()) + 1))
