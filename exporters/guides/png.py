"""PNG files from uint8 arrays with the standard library alone (zlib), so that pose guides
can be written where Pillow is absent (Blender's Python)."""
from __future__ import annotations

import struct
import zlib

import numpy as np


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bytes(image: np.ndarray, level: int = 1) -> bytes:
    """(H, W) grey or (H, W, 3) RGB uint8 -> the bytes of an 8-bit PNG (no row filters:
    guide images are mostly flat colour, which zlib packs well as it is)."""
    image = np.ascontiguousarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise ValueError(f"png_bytes needs (H, W) or (H, W, 3) uint8, got {image.shape} {image.dtype}")
    height, width = image.shape[:2]
    colour_type = 2 if image.ndim == 3 else 0
    rows = np.zeros((height, 1 + image[0].size), np.uint8)  # filter byte 0 (none) before each row
    rows[:, 1:] = image.reshape(height, -1)
    header = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(rows.tobytes(), level))
            + _chunk(b"IEND", b""))


def write_png(path: str, image: np.ndarray, level: int = 1) -> None:
    """Write `image` (see png_bytes) to `path`."""
    with open(path, "wb") as f:
        f.write(png_bytes(image, level))
