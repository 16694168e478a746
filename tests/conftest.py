import os

import pytest
from posegen.train import paths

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


@pytest.fixture
def dataset2_sample_dir(sample_dir, tmp_path) -> str:
    """A folder of the sample's dataset-2 clips (two per action), which open_dataset reads."""
    folder = tmp_path / "bandai2-sample"
    folder.mkdir()
    for f in os.listdir(sample_dir):
        if f.startswith("dataset-2_"):
            os.symlink(os.path.join(sample_dir, f), folder / f)
    return str(folder)


@pytest.fixture
def retargeted_clips(monkeypatch) -> list:
    """The PosedClips that retarget.to_smpl24 is given while the test runs (what a reader made of
    the file before retargeting), in call order."""
    from posegen_core.motion import retarget

    clips: list = []
    to_smpl24 = retarget.to_smpl24

    def recording(clip, *args, **kwargs):
        clips.append(clip)
        return to_smpl24(clip, *args, **kwargs)

    monkeypatch.setattr(retarget, "to_smpl24", recording)
    return clips
