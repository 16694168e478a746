"""PoseGen core, numpy only, so it runs inside Blender's Python:

    geometry/  the SMPL skeleton, rotations, forward kinematics (kinematics.py, the one place),
               the Lie pose representation and the model's features
    motion/    Motion (a clip on the rig), foot lock, retargeting other skeletons, characters'
               armatures, directing (paths, loops, given poses, root motion)
    sampler/   the numpy generator, its network layers, the BLAS kernel choice
    models/    the bundled model
"""
from .sampler._blas import choose_openblas_kernel

choose_openblas_kernel()  # before the first numpy import below: OpenBLAS reads it on load

from .motion.motion import Motion, MotionError  # noqa: E402
from .sampler.generator import Generator  # noqa: E402

__all__ = ["Generator", "Motion", "MotionError"]
