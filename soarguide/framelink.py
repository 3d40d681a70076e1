"""A local socket that carries camera frames with their capture timestamps.

The simulated camera (inside ``soarguide sim-vehicle``) serves frames on
127.0.0.1; the app connects as a client.  Why a socket: it works across
processes without shared-memory lifetime issues, gives natural backpressure
and disconnect detection, and the same client code can read a real camera
bridge on the aircraft.  Each message:

    4-byte big-endian header length | JSON header | 4-byte JPEG length | JPEG

The header holds ``t`` (capture time, CLOCK_MONOTONIC seconds, shared by
all processes on the machine, so frames match telemetry received by the
app) and ``seq``.
"""

from __future__ import annotations

import asyncio
import json
import struct
from dataclasses import dataclass

import cv2
import numpy as np

MAX_HEADER = 64 * 1024
MAX_JPEG = 16 * 1024 * 1024


class FrameLinkError(ConnectionError):
    """The peer sent something that is not a valid frame message."""


@dataclass
class LinkFrame:
    t: float
    seq: int
    image: np.ndarray
    header: dict


def encode_frame(image: np.ndarray, header: dict, quality: int = 85) -> bytes:
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("frame could not be JPEG-encoded")
    h = json.dumps(header).encode()
    return struct.pack(">I", len(h)) + h + struct.pack(">I", len(jpeg)) + jpeg.tobytes()


async def read_frame(reader: asyncio.StreamReader) -> LinkFrame:
    """Read one frame; raises asyncio.IncompleteReadError at EOF, FrameLinkError on garbage."""
    (n,) = struct.unpack(">I", await reader.readexactly(4))
    if n > MAX_HEADER:
        raise FrameLinkError(f"frame header of {n} bytes is too long")
    try:
        header = json.loads(await reader.readexactly(n))
        t, seq = float(header["t"]), int(header.get("seq", 0))
    except (ValueError, KeyError, TypeError) as exc:
        raise FrameLinkError(f"bad frame header: {exc}") from None
    (m,) = struct.unpack(">I", await reader.readexactly(4))
    if m > MAX_JPEG:
        raise FrameLinkError(f"frame of {m} bytes is too large")
    data = np.frombuffer(await reader.readexactly(m), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if m else None
    if image is None:
        raise FrameLinkError("frame is not a decodable JPEG")
    return LinkFrame(t, seq, image, header)
