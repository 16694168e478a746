"""OpenBLAS kernel choice from the CPU flags (posegen_core/sampler/_blas.py)."""
import os
import subprocess
import sys

from posegen_core.sampler import _blas


def test_kernel_follows_the_flags(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Processor\nflags\t\t: sse sse2 avx avx2 fma\n")
    flags = _blas.cpu_flags(str(cpuinfo))
    assert {"avx2", "fma"} <= flags and _blas.openblas_kernel_for(flags) == "Haswell"
    assert _blas.openblas_kernel_for(flags | {"avx512f", "avx512cd", "avx512bw", "avx512dq", "avx512vl"}) == "SkylakeX"
    assert _blas.openblas_kernel_for({"sse2", "avx"}) is None
    assert _blas.cpu_flags(str(tmp_path / "absent")) == set()


def test_importing_posegen_core_picks_the_kernel_openblas_loads_and_keeps_a_users_choice():
    """OPENBLAS_VERBOSE=2 makes OpenBLAS print the kernel it loaded ("Core: ...")."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    env["OPENBLAS_VERBOSE"] = "2"

    def loaded(extra: dict) -> str:
        r = subprocess.run([sys.executable, "-c", "import posegen_core"], env=dict(env, **extra),
                           capture_output=True, text=True, check=True)
        return r.stdout + r.stderr

    expected = _blas.openblas_kernel_for(_blas.cpu_flags())
    if expected:
        assert f"Core: {expected}" in loaded({})
    assert "Core: Prescott" in loaded({"OPENBLAS_CORETYPE": "Prescott"})
