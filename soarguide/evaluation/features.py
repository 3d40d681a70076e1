"""Per-frame primitive features, cached so that cheap parameters sweep fast.

The expensive part of the detector is Canny + Hough.  For evaluation and
calibration each frame is reduced once (per edge/Hough setting) to:

- ``line_shares`` (N, cells) and ``circle_shares`` (M, cells): each
  primitive's fractional attribution to the grid cells;
- ``line_bgr`` (N, 3) and ``circle_bgr`` (M, 3): its colour-test sample.

Tile counts for any colour-test thresholds are then one matrix product:
``counts = shares.T @ accepted`` (exactly what the detector computes), and
any decision threshold is a comparison.  Workers run in a process pool.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from soarguide.detector.canny_hough import effective_min_channel, find_primitives, prepare_frame
from soarguide.detector.colour import is_cloud_bgr, sample_bgr, sample_points
from soarguide.detector.frames import FrameError
from soarguide.detector.grid import Grid
from soarguide.parallel import parallel_map
from soarguide.settings import ColourSettings, DetectorSettings
from soarguide.sources import read_image


GLARE_GRAY = 250   # [gray level] a pixel this bright is saturated: the sun or its glare


@dataclass
class FrameFeatures:
    name: str
    grid: Grid
    line_shares: np.ndarray
    line_bgr: np.ndarray
    circle_shares: np.ndarray
    circle_bgr: np.ndarray
    mean_brightness: float        # mean gray level of the analysed rows, 0..255
    image_size: tuple[int, int]   # (width, height) of the stored image
    glare_fraction: float = 0.0   # share of analysed pixels at gray >= 250 (sun, glare), 0..1
    error: str | None = None

    def counts(self, colour: ColourSettings) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) line and circle counts after the colour test."""
        shape = (self.grid.rows, self.grid.cols)
        if colour.enabled:
            ok_l = is_cloud_bgr(self.line_bgr, colour.min_channel, colour.min_red_blue_ratio)
            ok_c = is_cloud_bgr(self.circle_bgr, colour.min_channel, colour.min_red_blue_ratio)
        else:
            ok_l = np.ones(len(self.line_bgr), bool)
            ok_c = np.ones(len(self.circle_bgr), bool)
        lines = (self.line_shares.T @ ok_l.astype(np.float64)).reshape(shape)
        circles = (self.circle_shares.T @ ok_c.astype(np.float64)).reshape(shape)
        excluded = self.grid.excluded_mask()
        lines[excluded] = 0.0
        circles[excluded] = 0.0
        return lines, circles


def extract_features(path: Path, settings: DetectorSettings, image: np.ndarray | None = None) -> FrameFeatures:
    """One frame's cached features (or an ``error`` when it cannot be analysed); ``image``: already read."""
    g = settings.grid
    empty = np.zeros((0, g.rows * g.cols))
    if image is None:
        image = read_image(path)
    if image is None:
        return FrameFeatures(path.name, Grid(1, 1, g.rows, g.cols), empty, np.zeros((0, 3), np.uint8), empty,
                             np.zeros((0, 3), np.uint8), 0.0, (0, 0), error=f"{path}: cannot be read")
    try:
        bgr, grid, analysed_h = prepare_frame(image, settings)
    except FrameError as exc:
        return FrameFeatures(path.name, Grid(1, 1, g.rows, g.cols), empty, np.zeros((0, 3), np.uint8), empty,
                             np.zeros((0, 3), np.uint8), 0.0, (0, 0), error=f"{path}: {exc}")
    prims = find_primitives(bgr, analysed_h, settings)
    roi = bgr[:analysed_h]
    mode = settings.colour.sample
    line_pts, circle_pts = sample_points(prims.lines, prims.circles, mode)
    # In 'frame' colour mode the floor scales with the frame: store samples
    # rescaled so that the fixed-floor sweep in calibration stays exact.
    scale = effective_min_channel(roi, 128.0, settings.preprocess.colour_mode) / 128.0
    gray = cv2.cvtColor(roi, cv2.COLOR_BGR2GRAY)
    gray_mean = float(gray.mean())
    return FrameFeatures(
        name=path.name, grid=grid,
        line_shares=grid.line_shares(prims.lines).astype(np.float32),
        line_bgr=_rescale(sample_bgr(roi, line_pts, mode), scale),
        circle_shares=grid.circle_shares(prims.circles).astype(np.float32),
        circle_bgr=_rescale(sample_bgr(roi, circle_pts, mode), scale),
        mean_brightness=gray_mean,
        image_size=(image.shape[1], image.shape[0]),
        glare_fraction=float(np.count_nonzero(gray >= GLARE_GRAY)) / max(gray.size, 1))


def _rescale(bgr: np.ndarray, scale: float) -> np.ndarray:
    """Divide samples by the frame's floor scale: (px > s * t) == (px / s > t); ratios are unchanged."""
    if scale == 1.0 or len(bgr) == 0:
        return bgr
    return (bgr.astype(np.float32) / max(scale, 1e-6)).astype(np.float32)


def _extract(args: tuple[Path, DetectorSettings]) -> FrameFeatures:
    return extract_features(*args)


def extract_many(paths: Iterable[Path], settings: DetectorSettings, workers: int | None = None,
                 progress: Callable[[int], None] | None = None) -> list[FrameFeatures]:
    """Features for every path, in order, using a process pool across the machine's cores."""
    return parallel_map(_extract, [(p, settings) for p in paths], workers, progress)
