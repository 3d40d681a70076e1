"""Offline frame sources for the command line: image files, folders, videos.

Each input path becomes one or more ``Sequence``s: a still image is a
sequence of one frame (smoothing off), a video file is one sequence whose
frames are read lazily through cv2.VideoCapture (smoothing runs across it),
and a folder yields its images and videos in name order.  A file that cannot
be read is reported by name through ``on_error`` and skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".h264"}


@dataclass
class Sequence:
    source: str
    is_video: bool
    frames: Callable[[], Iterator[tuple[str, np.ndarray]]]
    length: int | None = None


def read_image(path: Path) -> np.ndarray | None:
    """cv2.imread that also handles non-ASCII paths; None when unreadable."""
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError:
        return None
    if data.size == 0:
        return None
    return cv2.imdecode(data, cv2.IMREAD_UNCHANGED)


def _image_sequence(path: Path, on_error: Callable[[str], None]) -> Sequence:
    def frames() -> Iterator[tuple[str, np.ndarray]]:
        img = read_image(path)
        if img is None:
            on_error(f"{path}: cannot be read as an image, skipped")
            return
        if img.dtype == np.uint16:  # 16-bit PNG/TIFF: keep the top 8 bits
            img = (img >> 8).astype(np.uint8)
        yield str(path), img
    return Sequence(str(path), False, frames, 1)


def _video_sequence(path: Path, on_error: Callable[[str], None]) -> Sequence:
    cap = cv2.VideoCapture(str(path))
    length = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    cap.release()

    def frames() -> Iterator[tuple[str, np.ndarray]]:
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            on_error(f"{path}: cannot be opened as a video, skipped")
            return
        try:
            index = 0
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                yield f"{path}#{index}", frame
                index += 1
            if index == 0:
                on_error(f"{path}: no frames could be decoded, skipped")
        finally:
            cap.release()
    return Sequence(str(path), True, frames, length or None)


def iter_sequences(paths: list[str], on_error: Callable[[str], None]) -> Iterator[Sequence]:
    for text in paths:
        path = Path(text)
        if path.is_dir():
            children = sorted(p for p in path.iterdir() if p.is_file())
            media = [p for p in children if p.suffix.lower() in IMAGE_SUFFIXES | VIDEO_SUFFIXES]
            if not media:
                on_error(f"{path}: folder holds no images or videos")
            for child in media:
                yield from iter_sequences([str(child)], on_error)
        elif not path.exists():
            on_error(f"{path}: no such file or folder, skipped")
        elif path.suffix.lower() in VIDEO_SUFFIXES:
            yield _video_sequence(path, on_error)
        else:
            yield _image_sequence(path, on_error)
