import os

import pytest

from posegen_core import paths

SHARED = paths.shared_dir()
SAMPLE = os.path.join(SHARED, "data", "bandai-namco", "sample")


def require_shared(*parts: str) -> str:
    """Path under ../shared; skip if absent, or fail when POSEGEN_REQUIRE_SHARED=1 (CI)."""
    path = os.path.join(SHARED, *parts)
    if not os.path.exists(path):
        if os.environ.get("POSEGEN_REQUIRE_SHARED") == "1":
            pytest.fail(f"{path} is missing and POSEGEN_REQUIRE_SHARED=1")
        pytest.skip(f"{path} not available (../shared absent)")
    return path


@pytest.fixture
def sample_dir() -> str:
    return require_shared("data", "bandai-namco", "sample")


@pytest.fixture
def sample_files(sample_dir) -> list[str]:
    return sorted(os.path.join(sample_dir, f) for f in os.listdir(sample_dir) if f.endswith(".bvh"))
