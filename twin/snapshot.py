"""PNG snapshots with PyBullet's tiny (software) renderer: no display, no OpenGL."""
from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from .bullet import p


def write_png(path, rgb: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` uint8 array as an 8-bit RGB PNG (standard library only)."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    Path(path).write_bytes(png)


def render_png(cid, path, width, height, target, distance, yaw, pitch) -> str:
    view = p.computeViewMatrixFromYawPitchRoll(list(target), distance, yaw, pitch, 0, 2, physicsClientId=cid)
    proj = p.computeProjectionMatrixFOV(50, width / height, 0.05, 5.0, physicsClientId=cid)
    img = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid)
    rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))
    write_png(path, rgba[:, :, :3])
    return str(path)
