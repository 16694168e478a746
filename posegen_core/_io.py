"""Atomic file writing: a temporary file beside the target, renamed into place."""
from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Iterator, BinaryIO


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
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(path), dir=folder)
    except PermissionError:
        raise PermissionError(f"output folder is not writable: {folder}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
