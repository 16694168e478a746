"""Pick OpenBLAS's matrix kernel from the CPU's flags before numpy loads OpenBLAS.

OpenBLAS (numpy's BLAS) chooses its kernels by CPU model number. On CPUs it does not know,
as on many cloud VMs that report a generic "Intel Xeon Processor", it falls back to its
generic SSE3 ("Prescott") kernels: on the development machine sgemm ran 5-6x slower that
way, and the sampler is mostly small matrix products. OPENBLAS_CORETYPE overrides the
choice; it only takes effect if set before OpenBLAS is loaded, and a user's own setting
wins. Where numpy was imported first (Blender does so at start), this does nothing.
"""
from __future__ import annotations

import os

# OpenBLAS core names and the CPU flags their kernels use, best first.
_KERNELS = (
    ("SkylakeX", {"avx512f", "avx512cd", "avx512bw", "avx512dq", "avx512vl"}),
    ("Haswell", {"avx2", "fma"}),
)


def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> set[str]:
    """The feature flags the kernel reports for the first CPU (empty where unreadable: not Linux)."""
    try:
        with open(cpuinfo, encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def openblas_kernel_for(flags: set[str]) -> str | None:
    """The best OpenBLAS core type these CPU flags support (None: leave the choice to OpenBLAS)."""
    for name, needed in _KERNELS:
        if needed <= flags:
            return name
    return None


def choose_openblas_kernel() -> None:
    """Set OPENBLAS_CORETYPE from the CPU flags unless it is set already."""
    if "OPENBLAS_CORETYPE" in os.environ:
        return
    kernel = openblas_kernel_for(cpu_flags())
    if kernel:
        os.environ["OPENBLAS_CORETYPE"] = kernel
