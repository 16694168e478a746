"""H.264 video of guide frames through PyAV (which ships its own FFmpeg and libx264)."""
from __future__ import annotations

from collections.abc import Iterable
from fractions import Fraction

import numpy as np

from posegen_core.errors import PoseGenError


class VideoError(PoseGenError):
    """The video cannot be written (PyAV missing, odd frame size)."""


def check_video_size(width: int, height: int) -> None:
    """H.264 in yuv420p (what players and video models read) halves the colour resolution,
    so both sides must be even."""
    if width % 2 or height % 2:
        raise VideoError(f"an H.264 guide video needs even image sides, got {width}x{height}")


def write_mp4(frames: Iterable[np.ndarray], path: str, fps: float, crf: int = 18) -> str:
    """Encode (H, W, 3) uint8 RGB frames as H.264 (yuv420p, constant quality `crf`) into
    path (an .mp4). Returns path."""
    try:
        import av
    except ImportError:
        raise VideoError("guide videos need PyAV: pip install av (or leave the video out)") from None
    rate = Fraction(fps).limit_denominator(1001)
    with av.open(path, "w", format="mp4") as container:
        stream = None
        for frame in frames:
            if stream is None:
                height, width = frame.shape[:2]
                check_video_size(width, height)
                stream = container.add_stream("libx264", rate=rate)
                stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
                stream.options = {"crf": str(crf), "preset": "veryfast"}
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
        if stream is None:
            raise VideoError(f"{path}: no frames to encode")
        for packet in stream.encode():
            container.mux(packet)
    return path
