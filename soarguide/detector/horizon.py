"""The true horizon in the image, from the camera's pose at capture time.

The grid's level-flight rule ("the bottom row is ground") holds only wings level: in a banked turn the
ground tilts into the lower tiles on the low wing's side, and its edge reads as a cloud's edge to every
detector.  With the aircraft's pitch and roll (telemetry, through the camera model), each pixel's elevation
is known; pixels less than ``margin_deg`` above the horizon (the attitude's error) are ground to the
detectors: painted out before analysis (``paint_ground``), their edges dropped (the paper's method), and a
tile with less than ``MIN_SKY_SHARE`` of its area in the sky is not analysed at all.  Where no attitude is
known (files, ``detect`` without ``--roll``/``--pitch``) the level-flight rule alone applies.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from soarguide.camera import CameraModel

MIN_SKY_SHARE = 0.5       # a tile with less sky than this is excluded ("mostly below the horizon")
COARSE_PX = 16            # elevations are computed every 16 px and interpolated (the field is smooth)


@dataclass(frozen=True)
class Horizon:
    """The camera and its attitude at one frame's capture: ``sky_mask`` for any frame size."""

    camera: CameraModel
    pitch_deg: float
    roll_deg: float
    margin_deg: float = 2.0

    def elevation(self, width: int, height: int) -> np.ndarray:
        """(height, width) elevation in degrees of each pixel of a frame of that size (the camera's image
        scaled to it)."""
        nu, nv = width // COARSE_PX + 2, height // COARSE_PX + 2
        u = np.linspace(0, self.camera.width, nu)
        v = np.linspace(0, self.camera.height, nv)
        uu, vv = np.meshgrid(u, v)
        _, elev = self.camera.ray_angles(uu, vv, self.pitch_deg, self.roll_deg)
        return cv2.resize(elev.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)

    def sky_mask(self, width: int, height: int) -> np.ndarray:
        """(height, width) bool: True where the pixel is more than ``margin_deg`` above the true horizon."""
        return self.elevation(width, height) > self.margin_deg


def frame_sky(horizon: Horizon | None, width: int, padded_height: int, analysed_height: int) -> np.ndarray | None:
    """The sky mask of a frame's analysed rows ((analysed_height, width) bool), None without a pose.  The
    grid's padded height is the camera's whole image (a 1024 x 432 crop is the top of a 1024 x 576 frame)."""
    if horizon is None:
        return None
    return horizon.sky_mask(width, padded_height)[:analysed_height]


def paint_ground(bgr: np.ndarray, sky: np.ndarray | None) -> np.ndarray:
    """``bgr`` with every non-sky pixel painted the mean colour of the sky pixels (a copy; ``bgr`` itself
    when all is sky or no mask is given): no ground texture and no horizon edge is left to analyse."""
    if sky is None or sky.all():
        return bgr
    sky_u8 = sky.astype(np.uint8)
    # OpenCV's masked mean and copy: about ten times faster than numpy's boolean indexing on a full frame.
    fill = cv2.mean(bgr, mask=sky_u8)[:3] if sky.any() else (127.0, 127.0, 127.0)
    out = bgr.copy()
    cv2.copyTo(np.full_like(bgr, np.round(fill).astype(np.uint8)), 1 - sky_u8, out)
    return out


def ground_band(sky: np.ndarray, px: int = 3) -> np.ndarray:
    """(H, W) bool: the ground and a ``px`` wide band above it, where edges are not taken (the painted
    boundary and the horizon's own blur)."""
    kernel = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    return cv2.dilate((~sky).astype(np.uint8), kernel) > 0


def tile_sky_share(sky: np.ndarray | None, rows: int, cols: int, padded_rows: int) -> np.ndarray:
    """(padded_rows, cols) share of sky in each tile of the grid (1 without a mask; rows past the analysed
    part are 0).  ``sky`` covers the analysed ``rows`` rows of the grid."""
    share = np.zeros((padded_rows, cols))
    if sky is None:
        share[:rows] = 1.0
        return share
    h, w = sky.shape
    ys = np.linspace(0, h, rows + 1).round().astype(int)
    xs = np.linspace(0, w, cols + 1).round().astype(int)
    for r in range(rows):
        for c in range(cols):
            share[r, c] = sky[ys[r]:ys[r + 1], xs[c]:xs[c + 1]].mean()
    return share


def prepare_sky(bgr: np.ndarray, grid, analysed_height: int, horizon: Horizon | None,
                paint: bool = True) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """For a detector: (the frame with its ground painted out (``paint``; else the frame as it is), the
    analysed rows' sky mask or None, (rows, cols) bool tiles to exclude as mostly ground, besides the grid's
    own excluded rows)."""
    sky = frame_sky(horizon, grid.width, grid.height, analysed_height)
    ground_tiles = np.zeros((grid.rows, grid.cols), bool)
    if sky is None:
        return bgr, None, ground_tiles
    painted = bgr
    if paint:
        painted = bgr.copy()
        painted[:analysed_height] = paint_ground(bgr[:analysed_height], sky)
    share = tile_sky_share(sky, grid.analysed_rows, grid.cols, grid.rows)
    ground_tiles[:grid.analysed_rows] = share[:grid.analysed_rows] < MIN_SKY_SHARE
    return painted, sky, ground_tiles
