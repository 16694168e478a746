"""PoseGen core: skeleton, rotations, the Lie pose representation, Motion, BVH in, and the
numpy generator. Depends on numpy only, so it runs inside Blender's Python."""
from . import bvh, lie, retarget, rotations, skeleton
from .generator import Generator
from .motion import Motion, MotionError

__all__ = ["Generator", "Motion", "MotionError", "bvh", "lie", "retarget", "rotations", "skeleton"]
