"""Where PoseGen finds shared material and keeps its caches."""
from __future__ import annotations

import os

from posegen_core.errors import PoseGenError

_REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class MissingDataError(PoseGenError):
    """Shared material (a dataset archive) is not where PoseGen looks for it."""


def shared_dir(shared: str | None = None) -> str:
    """The read-only shared folder: `shared`, $POSEGEN_SHARED, or ../shared beside the repo."""
    return shared or os.environ.get("POSEGEN_SHARED") or os.path.join(os.path.dirname(_REPO), "shared")


def models_dir() -> str:
    """The research models (ablation variants, the evaluation classifier): $POSEGEN_MODELS or
    the repository's models/ folder, wherever the command runs from."""
    return os.environ.get("POSEGEN_MODELS") or os.path.join(_REPO, "models")


def cache_dir() -> str:
    """An ignored folder for unpacked data and preprocessed features ($POSEGEN_CACHE)."""
    path = os.environ.get("POSEGEN_CACHE") or os.path.join(_REPO, ".cache")
    os.makedirs(path, exist_ok=True)
    return path


def bandai_namco_source(which: int, shared: str | None = None) -> str:
    """The unpacked Bandai-Namco dataset `which` in the cache if present, else the archive."""
    unpacked = os.path.join(cache_dir(), "data", f"Bandai-Namco-Research-Motiondataset-{which}", "data")
    if os.path.isdir(unpacked) and os.listdir(unpacked):
        return unpacked
    archive = os.path.join(shared_dir(shared), "data", "bandai-namco", f"bandai-namco-motiondataset-{which}.tar.xz")
    if not os.path.exists(archive):
        raise MissingDataError(f"Bandai-Namco dataset-{which} not found: no {unpacked} and no {archive}")
    return archive


def unpack_bandai_namco(which: int, shared: str | None = None) -> str:
    """Unpack the archive once into the cache (about 30 s and 510 MB for dataset-2)."""
    import tarfile

    target = os.path.join(cache_dir(), "data")
    folder = os.path.join(target, f"Bandai-Namco-Research-Motiondataset-{which}", "data")
    if os.path.isdir(folder) and os.listdir(folder):
        return folder
    archive = bandai_namco_source(which, shared)
    tmp = target + f".unpack-{os.getpid()}"
    with tarfile.open(archive, "r:*") as tar:
        tar.extractall(tmp, filter="data")
    os.makedirs(target, exist_ok=True)
    try:
        os.replace(os.path.join(tmp, f"Bandai-Namco-Research-Motiondataset-{which}"),
                   os.path.join(target, f"Bandai-Namco-Research-Motiondataset-{which}"))
    except OSError:
        # Another process (a parallel test worker) unpacked it first: keep theirs.
        if not (os.path.isdir(folder) and os.listdir(folder)):
            raise
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)
    return folder
