"""Frame validation and normalisation before detection.

Input is an image as OpenCV reads it: (H, W, 3) uint8 BGR.  Grayscale
(H, W) or (H, W, 1) and BGRA (H, W, 4) are converted to BGR.  The frame is
resized to a fixed width keeping its aspect ratio (paper Eq. 1) because the
Hough parameters are in pixels, then optionally padded at the bottom so that
a crop of the upper part of a frame (like the shared 1024 x 432 tiles of
1024 x 576 frames) lands on the same grid as the full frame would.
"""

from __future__ import annotations

import cv2
import numpy as np

from soarguide.settings import FrameSettings

MIN_CELL_PX = 8


class FrameError(ValueError):
    """The input cannot be analysed: empty, wrong dtype or shape, or too small."""


def to_bgr(image: object) -> np.ndarray:
    """Validate ``image`` and return it as a contiguous (H, W, 3) uint8 BGR array."""
    if not isinstance(image, np.ndarray):
        raise FrameError(f"expected a numpy image array, got {type(image).__name__}")
    if image.size == 0:
        raise FrameError(f"empty image (shape {image.shape})")
    if image.dtype != np.uint8:
        raise FrameError(f"expected dtype uint8 (8-bit image), got {image.dtype}")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        return cv2.cvtColor(image.reshape(image.shape[0], image.shape[1]), cv2.COLOR_GRAY2BGR)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if image.ndim == 3 and image.shape[2] == 3:
        return np.ascontiguousarray(image)
    raise FrameError(f"expected a (H, W), (H, W, 3) or (H, W, 4) image, got shape {image.shape}")


def normalise_frame(image: object, settings: FrameSettings, rows: int, cols: int,
                    excluded_bottom_rows: int = 0) -> tuple[np.ndarray, int]:
    """Return (frame, padded_height).

    ``frame`` is the resized BGR image (padding not included, so no copy is
    made for it); ``padded_height`` is the height of the frame the grid
    refers to (>= frame height).
    """
    bgr = to_bgr(image)
    h, w = bgr.shape[:2]
    if w / cols < MIN_CELL_PX or h / rows < MIN_CELL_PX / 2:
        raise FrameError(f"image too small for a {rows} x {cols} grid: {w} x {h} px "
                         f"(each cell needs at least {MIN_CELL_PX} px of the original image)")
    if w != settings.width:
        new_h = max(1, int(round(h * settings.width / w)))
        interp = cv2.INTER_AREA if settings.width < w else cv2.INTER_LINEAR
        bgr = cv2.resize(bgr, (settings.width, new_h), interpolation=interp)
        h, w = bgr.shape[:2]
    padded_h = h
    if settings.pad_to_aspect > 0 and w / h > settings.pad_to_aspect * 1.001:
        padded_h = int(round(w / settings.pad_to_aspect))
    analysed_h = (rows - excluded_bottom_rows) * padded_h / rows
    if padded_h > h and h + 1 < analysed_h:
        raise FrameError(
            f"image {w} x {h} px (after resizing) is too short to be the upper part of a "
            f"{w} x {padded_h} frame: it does not cover the {rows - excluded_bottom_rows} analysed rows "
            f"(set detector.frame.pad_to_aspect = 0 to analyse it as a whole frame)")
    if padded_h / rows < MIN_CELL_PX or w / cols < MIN_CELL_PX:
        raise FrameError(
            f"image too small for a {rows} x {cols} grid: {w} x {padded_h} px after resizing "
            f"leaves cells under {MIN_CELL_PX} px")
    return bgr, padded_h
