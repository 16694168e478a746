"""The one base of every error a user can cause: the CLI and the Blender add-on catch it and
show its message (which names the file, value or choice at fault), never a traceback."""
from __future__ import annotations


class PoseGenError(ValueError):
    """A user-facing error: bad input, a missing or corrupt file, an unknown choice."""
