"""Cheap per-tile features for the learned tile classifier.

The paper's primitives miss what makes dark, backlit and evening cumulus
recognisable: where a cloud's edge meets blue sky.  These features measure
that boundary and the colour texture around it, per tile and on its most
telling sub-tile, on the frame reduced ``downsample`` times (about 1.4 ms
for a 1024 x 432 analysed region), plus the paper's own line and circle
counts for a model that wants them.

Colour is judged by the normalised blue-red ratio
``nbr = (B - R) / (B + R + 1)`` (Long et al. 2006, the same physics as the
paper's R/B test): clear sky scatters blue (nbr about 0.1 to 0.4), cloud
droplets scatter all colours alike (nbr near 0 or below).  A *boundary*
pixel is a sky pixel next to a cloud pixel; the sky and cloud thresholds are
kept ``gap`` apart so sensor noise on a uniform patch is not counted.

All functions are pure; arrays are (rows, cols, features) over the grid's
analysed rows, row 0 at the top.
"""

from __future__ import annotations

import cv2
import numpy as np

from soarguide.detector.grid import Grid

SUBTILES = 4   # sub-tiles per tile side for the subtile_max_* features

# (sky nbr threshold, gap to the cloud threshold): a ladder, because how blue
# a clear sky looks depends on the sun, the haze and the camera.
BOUNDARY_LEVELS: tuple[tuple[float, float], ...] = tuple(
    (sky, gap) for sky in (0.08, 0.10, 0.12, 0.15) for gap in (0.03, 0.05, 0.08))

FEATURE_NAMES: tuple[str, ...] = (
    *(f"boundary_pct_sky{sky:.2f}_gap{gap:.2f}" for sky, gap in BOUNDARY_LEVELS),
    "nbr_gradient",           # mean |grad nbr|: colour transitions of any sharpness
    "gray_gradient_rel",      # mean |grad gray| / frame mean gray: exposure-free texture
    "nbr_std",                # spread of colour within the tile
    "gray_std",               # [gray levels] brightness texture
    "frame_gray",             # [gray levels] mean of the analysed region: exposure context
    "elevation_frac",         # tile centre's height in the analysed region, 0 top .. 1 bottom
    # The same measures on the most telling of the tile's 4 x 4 sub-tiles:
    # a cloud edge in one corner of a tile is diluted in the tile's mean.
    *(f"subtile_max_boundary_pct_sky{sky:.2f}_gap{gap:.2f}" for sky, gap in BOUNDARY_LEVELS),
    "subtile_max_nbr_gradient",
    "subtile_max_gray_gradient_rel",
    "subtile_max_gray_std",
    "lines",                  # the paper's colour-tested line count
    "circles",                # the paper's colour-tested circle count
)


def tile_bounds(length_px: int, cells: int, cell_px: float) -> np.ndarray:
    """Start indices of ``cells`` cells of ``cell_px`` pixels in a run of ``length_px``, plus the end (cells + 1,)."""
    edges = np.rint(np.arange(cells + 1) * cell_px).astype(int)
    edges = np.clip(edges, 0, length_px)
    # Every cell keeps at least one pixel, even on a tiny frame.
    return np.minimum(np.maximum(edges, np.arange(cells + 1)), length_px)


def _indicators(ys: np.ndarray, xs: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, H) and (W, cols) 0/1 matrices: which tile row holds each pixel row, which tile column each column."""
    row_of = np.zeros((len(ys) - 1, h), np.float32)
    for r in range(len(ys) - 1):
        row_of[r, ys[r]:ys[r + 1]] = 1.0
    col_of = np.zeros((w, len(xs) - 1), np.float32)
    for c in range(len(xs) - 1):
        col_of[xs[c]:xs[c + 1], c] = 1.0
    return row_of, col_of


def _tile_means(maps: list[np.ndarray], row_of: np.ndarray, col_of: np.ndarray) -> np.ndarray:
    """(rows, cols, K) tile means of K (H, W) maps.

    Two indicator-matrix products per map (BLAS): exact for any tile bounds
    and much faster than Python loops or reduceat here.
    """
    area = np.maximum(row_of.sum(1)[:, None] * col_of.sum(0)[None, :], 1.0)
    sums = [row_of @ m.astype(np.float32, copy=False) @ col_of for m in maps]
    return np.stack(sums, axis=-1).astype(np.float64) / area[..., None]


def tile_features(roi_bgr: np.ndarray, grid: Grid, lines: np.ndarray, circles: np.ndarray,
                  downsample: int = 4) -> np.ndarray:
    """Features of every analysed tile.

    roi_bgr: (H, W, 3) uint8, the analysed rows of the prepared frame (H is
    the grid's analysed height, W its width).  lines, circles: (rows, cols)
    colour-tested primitive counts.  downsample: integer reduction (>= 1)
    before the colour features.  Returns (analysed_rows, cols,
    len(FEATURE_NAMES)) float64.
    """
    if roi_bgr.ndim != 3 or roi_bgr.shape[2] != 3 or roi_bgr.dtype != np.uint8:
        raise ValueError(f"roi_bgr: expected (H, W, 3) uint8, got {roi_bgr.shape} {roi_bgr.dtype}")
    if downsample < 1:
        raise ValueError(f"downsample: must be >= 1, got {downsample}")
    rows = grid.rows - grid.excluded_bottom_rows
    cols = grid.cols
    if lines.shape != (rows, cols) or circles.shape != (rows, cols):
        raise ValueError(f"lines, circles: expected ({rows}, {cols}), got {lines.shape} and {circles.shape}")
    h, w = roi_bgr.shape[:2]
    # At least one reduced pixel per sub-tile, even for a tiny configured frame.
    sw = max(cols * SUBTILES, round(w / downsample))
    sh = max(rows * SUBTILES, round(h / downsample))
    small = cv2.resize(roi_bgr, (sw, sh), interpolation=cv2.INTER_AREA)
    f = small.astype(np.float32)
    blue, red = f[..., 0], f[..., 2]
    nbr = (blue - red) / (blue + red + 1.0)
    gray = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY).astype(np.float32)
    nbr_grad = cv2.magnitude(cv2.Sobel(nbr, cv2.CV_32F, 1, 0), cv2.Sobel(nbr, cv2.CV_32F, 0, 1))
    gray_grad = cv2.magnitude(cv2.Sobel(gray, cv2.CV_32F, 1, 0), cv2.Sobel(gray, cv2.CV_32F, 0, 1))
    # A sky pixel borders cloud when the least blue pixel of its 3 x 3
    # neighbourhood is cloud: erosion of nbr is dilation of the cloud mask.
    nbr_min = cv2.erode(nbr, np.ones((3, 3), np.uint8))
    sky = {t: nbr > t for t in {lv[0] for lv in BOUNDARY_LEVELS}}
    boundaries = [sky[t] & (nbr_min < t - gap) for t, gap in BOUNDARY_LEVELS]
    frame_gray = float(gray.mean())

    ys = tile_bounds(sh, rows, grid.cell_height * sh / h)
    xs = tile_bounds(sw, cols, grid.cell_width * sw / w)
    row_of, col_of = _indicators(ys, xs, sh, sw)
    means = _tile_means(boundaries + [nbr_grad, gray_grad, nbr, nbr * nbr, gray, gray * gray], row_of, col_of)
    nb = len(BOUNDARY_LEVELS)
    grad_n, grad_g, m_n, m_nn, m_g, m_gg = (means[..., nb + k] for k in range(6))
    out = np.empty((rows, cols, len(FEATURE_NAMES)), dtype=np.float64)
    out[..., :nb] = 100.0 * means[..., :nb]
    out[..., nb] = grad_n
    out[..., nb + 1] = grad_g / (frame_gray + 1.0)
    out[..., nb + 2] = np.sqrt(np.maximum(m_nn - m_n * m_n, 0.0))
    out[..., nb + 3] = np.sqrt(np.maximum(m_gg - m_g * m_g, 0.0))
    out[..., nb + 4] = frame_gray
    out[..., nb + 5] = ((np.arange(rows) + 0.5) / rows)[:, None]
    # Sub-tile bounds share the tile bounds (same rounding), so every
    # sub-tile lies inside one tile.
    k = SUBTILES
    sub_ys = tile_bounds(sh, rows * k, grid.cell_height * sh / h / k)
    sub_xs = tile_bounds(sw, cols * k, grid.cell_width * sw / w / k)
    sub = _tile_means(boundaries + [nbr_grad, gray_grad, gray, gray * gray], *_indicators(sub_ys, sub_xs, sh, sw))
    sub = sub.reshape(rows, k, cols, k, -1)
    s_g, s_gg = sub[..., nb + 2], sub[..., nb + 3]
    sub_std = np.sqrt(np.maximum(s_gg - s_g * s_g, 0.0))
    first = nb + 6
    out[..., first:first + nb] = 100.0 * sub[..., :nb].max(axis=(1, 3))
    out[..., first + nb] = sub[..., nb].max(axis=(1, 3))
    out[..., first + nb + 1] = sub[..., nb + 1].max(axis=(1, 3)) / (frame_gray + 1.0)
    out[..., first + nb + 2] = sub_std.max(axis=(1, 3))
    out[..., -2] = lines
    out[..., -1] = circles
    return out
