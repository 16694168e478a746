"""Atomic file writing: a temporary file beside the target, renamed into place.

Temporary names start with a dot and end in `.partial` (`.walk_000.bvh.k3j2.partial`), so
that nothing that lists a folder for outputs (or for data) mistakes one for a finished file,
even one left behind by a SIGKILL; every reader of folders here skips dot-files.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from typing import BinaryIO

PARTIAL = ".partial"


def is_hidden(name: str) -> bool:
    """Dot-files: temporary outputs, editor and system files; readers of folders skip them."""
    return os.path.basename(name).startswith(".")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """Open a temporary file next to `path` for binary writing; rename it on success.

    On any error the temporary file is removed and `path` is untouched. A missing or
    unwritable folder raises OSError naming the folder.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"output folder does not exist: {folder}")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=PARTIAL, dir=folder)
    except PermissionError:
        raise PermissionError(f"output folder is not writable: {folder}") from None
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; give the usual mode
        with os.fdopen(fd, "wb") as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_folder(path: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary folder next to `path` to fill; on success it replaces `path` (an old
    folder there is removed), on error it is removed and `path` is untouched."""
    path = os.path.abspath(os.fspath(path))
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise FileNotFoundError(f"output folder does not exist: {parent}")
    try:  # one stat: another writer may be swapping the folder out and in right now
        is_file = not stat.S_ISDIR(os.stat(path).st_mode)
    except FileNotFoundError:
        is_file = False
    if is_file:
        raise FileExistsError(f"not a folder: {path}")
    try:
        tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(path)}.", suffix=PARTIAL, dir=parent)
    except PermissionError:
        raise PermissionError(f"output folder is not writable: {parent}") from None
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        yield tmp
        with _locked(parent):  # two writers of one folder swap in turn, never into each other
            if os.path.isdir(path):
                old = tempfile.mkdtemp(prefix=f".{os.path.basename(path)}.", suffix=".old" + PARTIAL, dir=parent)
                os.replace(path, os.path.join(old, "x"))
                os.replace(tmp, path)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def _locked(folder: str) -> Iterator[None]:
    """An exclusive advisory lock on a folder for a few renames (flock on the folder itself, so
    no lock file is left; where flock does not exist, as on Windows, no lock)."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)
