"""PoseGen core: skeleton, rotations, the Lie pose representation, Motion, BVH in, and the
numpy generator. Depends on numpy only, so it runs inside Blender's Python."""
from ._blas import choose_openblas_kernel

choose_openblas_kernel()  # before the first numpy import below: OpenBLAS reads it on load

from . import bvh, lie, retarget, rotations, skeleton  # noqa: E402
from .generator import Generator  # noqa: E402
from .motion import Motion, MotionError  # noqa: E402

__all__ = ["Generator", "Motion", "MotionError", "bvh", "lie", "retarget", "rotations", "skeleton"]
