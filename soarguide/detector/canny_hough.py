"""The paper's cumuliform cloud detector: Canny edges, Hough lines and circles.

One pass per frame (paper section 4, Figure 1):

1. validate, resize to 1024 px wide keeping aspect (Eq. 1), pad a crop;
2. colour Canny on the analysed rows only (excluded rows need no edges);
3. HoughLinesP and HoughCircles on the edge image (as the original code);
4. the cloud-pixel colour test on one sample pixel per primitive;
5. fractional attribution of accepted primitives to the grid cells;
6. per-quadrant Kalman smoothing of line and circle counts (video only);
7. the threshold: a quadrant is cumuliform when lines + circles > 7.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from soarguide.detector.colour import is_cloud_bgr, sample_bgr, sample_points
from soarguide.detector.frames import normalise_frame
from soarguide.detector.grid import Grid
from soarguide.detector.smoothing import CountSmoother
from soarguide.settings import DetectorSettings
from soarguide.detector.horizon import Horizon, ground_band, prepare_sky


@dataclass
class Primitives:
    """Primitives found in one frame, in frame pixel coordinates.

    lines: (N, 4) float32 x1, y1, x2, y2; circles: (M, 3) float32 x, y, r;
    the *_cloud arrays say which passed the colour test.
    """

    lines: np.ndarray
    circles: np.ndarray
    lines_cloud: np.ndarray
    circles_cloud: np.ndarray


@dataclass
class FrameResult:
    """Per-quadrant outcome for one frame; arrays are (rows, cols), row 0 at the top."""

    width: int
    height: int
    grid: Grid
    raw_lines: np.ndarray
    raw_circles: np.ndarray
    lines: np.ndarray
    circles: np.ndarray
    score: np.ndarray
    cumuliform: np.ndarray
    excluded: np.ndarray
    primitives: Primitives
    image: np.ndarray = field(repr=False)
    elapsed_ms: float = 0.0
    # What the sky map accumulates, in primitives (the paper's unit, so that
    # ranking.min_evidence means the same for every detector); None: score.
    evidence: np.ndarray | None = None
    score_kind: str = "primitives"   # what ``score`` counts: 'primitives' or 'probability'
    counts_used: bool = True         # False when no Canny + Hough ran (a colour-only classifier)
    clouds: tuple | None = None      # the clouds with their pixel geometry (cloud_geometry.attach_clouds)

    def __post_init__(self) -> None:
        if self.evidence is None:
            self.evidence = self.score

    def quadrants(self) -> list[dict[str, Any]]:
        out = []
        for row in range(self.grid.rows):
            for col in range(self.grid.cols):
                out.append({
                    "row": row, "col": col,
                    "lines": round(float(self.lines[row, col]), 4),
                    "circles": round(float(self.circles[row, col]), 4),
                    "score": round(float(self.score[row, col]), 4),
                    "cumuliform": bool(self.cumuliform[row, col]),
                    "excluded": bool(self.excluded[row, col]),
                })
        return out

    def to_json(self, source: str) -> dict[str, Any]:
        return {"source": source, "width": self.width, "height": self.height, "quadrants": self.quadrants()}


def _as_array(result: Any, width: int) -> np.ndarray:
    """OpenCV returns None, (N, 1, k) (4.x) or (N, k) (5.x): always give (N, k) float32."""
    if result is None:
        return np.zeros((0, width), dtype=np.float32)
    return np.asarray(result, dtype=np.float32).reshape(-1, width)


def prepare_frame(image: object, settings: DetectorSettings) -> tuple[np.ndarray, Grid, int]:
    """Validated, resized BGR frame, the grid over its (padded) extent, and its analysed height in px."""
    g = settings.grid
    bgr, padded_h = normalise_frame(image, settings.frame, g.rows, g.cols, g.excluded_bottom_rows)
    grid = Grid(bgr.shape[1], padded_h, g.rows, g.cols, g.excluded_bottom_rows)
    return bgr, grid, min(grid.analysed_height, bgr.shape[0])


def find_primitives(bgr: np.ndarray, analysed_height: int, settings: DetectorSettings,
                    sky: np.ndarray | None = None) -> Primitives:
    """Canny + Hough on the analysed rows of ``bgr`` (H, W, 3 uint8), with the colour test; edges on the
    ground and along the horizon (``sky``: the analysed rows' sky mask, see horizon.py) are not taken."""
    roi = bgr[:analysed_height]
    c = settings.canny
    pre = settings.preprocess
    edge_input = roi
    if pre.clahe_clip > 0:
        # Contrast-normalise lightness only; the colour test still sees the original pixels.
        lab = cv2.cvtColor(roi, cv2.COLOR_BGR2LAB)
        clahe = cv2.createCLAHE(clipLimit=pre.clahe_clip, tileGridSize=(pre.clahe_tiles, max(1, pre.clahe_tiles * roi.shape[0] // roi.shape[1])))
        lab[..., 0] = clahe.apply(lab[..., 0])
        edge_input = cv2.cvtColor(lab, cv2.COLOR_LAB2BGR)
    lower, upper = canny_thresholds(edge_input, c.lower, c.upper, c.adaptive_percentile)
    edges = cv2.Canny(edge_input, lower, upper, apertureSize=c.aperture, L2gradient=c.l2_gradient)
    if sky is not None:
        edges[ground_band(sky)] = 0
    lines = np.zeros((0, 4), dtype=np.float32)
    circles = np.zeros((0, 3), dtype=np.float32)
    if settings.lines.enabled:
        ls = settings.lines
        lines = _as_array(cv2.HoughLinesP(edges, ls.rho, math.radians(ls.theta_deg), ls.threshold,
                                          minLineLength=ls.min_line_length, maxLineGap=ls.max_line_gap), 4)
    if settings.circles.enabled:
        cs = settings.circles
        circles = _as_array(cv2.HoughCircles(edges, cv2.HOUGH_GRADIENT, cs.dp, cs.min_dist, param1=cs.param1,
                                             param2=cs.param2, minRadius=cs.min_radius,
                                             maxRadius=cs.max_radius), 3)
    col = settings.colour
    if col.enabled:
        min_channel = effective_min_channel(roi, col.min_channel, pre.colour_mode)
        line_pts, circle_pts = sample_points(lines, circles, col.sample)
        lines_cloud = is_cloud_bgr(sample_bgr(roi, line_pts, col.sample), min_channel, col.min_red_blue_ratio)
        circles_cloud = is_cloud_bgr(sample_bgr(roi, circle_pts, col.sample), min_channel, col.min_red_blue_ratio)
    else:
        lines_cloud = np.ones(len(lines), dtype=bool)
        circles_cloud = np.ones(len(circles), dtype=bool)
    return Primitives(lines, circles, lines_cloud, circles_cloud)


def canny_thresholds(bgr: np.ndarray, lower: float, upper: float, percentile: float) -> tuple[float, float]:
    """Canny's (lower, upper): fixed, or with ``percentile`` > 0 scaled to the frame's own contrast.

    The gradient is the L1 Sobel magnitude of gray on every second pixel
    (what Canny thresholds, up to the colour maximum), so a low-contrast
    evening sky gets proportionally lower thresholds than a crisp noon one.
    """
    if percentile <= 0 or upper <= 0:
        return lower, upper
    gray = cv2.cvtColor(np.ascontiguousarray(bgr[::2, ::2]), cv2.COLOR_BGR2GRAY)
    grad = np.abs(cv2.Sobel(gray, cv2.CV_32F, 1, 0)) + np.abs(cv2.Sobel(gray, cv2.CV_32F, 0, 1))
    new_upper = max(float(np.percentile(grad, percentile)), 1.0)
    return lower / upper * new_upper, new_upper


def effective_min_channel(roi: np.ndarray, min_channel: float, mode: str) -> float:
    """The colour test's channel floor: fixed (the paper) or scaled by the frame's median gray."""
    if mode != "frame":
        return min_channel
    small = roi[::8, ::8]
    median = float(np.median(cv2.cvtColor(np.ascontiguousarray(small), cv2.COLOR_BGR2GRAY)))
    return min_channel * median / 128.0


class CannyHoughDetector:
    """Stateful per-sequence detector; ``detect`` is one pass over one frame.

    Smoothing state persists across calls (video).  Call ``reset()`` at the
    start of a new sequence; pass ``smoothing=False`` for still images.
    """

    name = "canny_hough"
    fallback_reason: str | None = None   # set when a configured tile classifier could not be used

    def __init__(self, settings: DetectorSettings, smoothing: bool | None = None) -> None:
        self.settings = settings
        self.smoothing = settings.smoothing.enabled if smoothing is None else smoothing
        g = settings.grid
        self._analysed = g.rows - g.excluded_bottom_rows
        self._smoother = CountSmoother(2 * self._analysed * g.cols, settings.smoothing)

    def reset(self) -> None:
        self._smoother.reset()

    def detect(self, image: np.ndarray, horizon: Horizon | None = None) -> FrameResult:
        """Detect cumuliform quadrants in ``image`` (BGR uint8, any size; see frames.py); with the camera's
        ``horizon`` at capture time, only the sky is analysed (horizon.py)."""
        t0 = time.perf_counter()
        s = self.settings
        g = s.grid
        bgr, grid, analysed_h = prepare_frame(image, s)
        painted, sky, ground_tiles = prepare_sky(bgr, grid, analysed_h, horizon)
        prims = find_primitives(painted, analysed_h, s, sky)
        excluded = grid.excluded_mask() | ground_tiles
        raw_lines = grid.attribute_lines(prims.lines[prims.lines_cloud])
        raw_circles = grid.attribute_circles(prims.circles[prims.circles_cloud])
        raw_lines[excluded] = 0.0
        raw_circles[excluded] = 0.0
        lines, circles = raw_lines, raw_circles
        if self.smoothing:
            n = self._analysed * g.cols
            z = np.concatenate([raw_lines[:self._analysed].ravel(), raw_circles[:self._analysed].ravel()])
            # A count cannot be negative; the constant-velocity model can
            # overshoot below zero after a sudden drop, so clamp the output.
            smoothed = np.maximum(self._smoother.update(z), 0.0)
            lines = np.zeros_like(raw_lines)
            circles = np.zeros_like(raw_circles)
            lines[:self._analysed] = smoothed[:n].reshape(self._analysed, g.cols)
            circles[:self._analysed] = smoothed[n:].reshape(self._analysed, g.cols)
        d = s.decision
        score = d.line_weight * lines + d.circle_weight * circles
        cumuliform = (score > d.threshold) & ~excluded
        return FrameResult(width=grid.width, height=grid.height, grid=grid, raw_lines=raw_lines,
                           raw_circles=raw_circles, lines=lines, circles=circles, score=score,
                           cumuliform=cumuliform, excluded=excluded, primitives=prims, image=bgr,
                           elapsed_ms=(time.perf_counter() - t0) * 1000.0)
