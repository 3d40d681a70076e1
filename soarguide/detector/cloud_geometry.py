"""Where each detected cloud is in the image, finer than its tiles: its middle column and its base's row.

The detectors judge tiles (a 4 x 4 grid: 15 deg by 9 deg at the default
camera); a tile says "a cloud in here", not where.  Ranging from a tile
row's elevation is off by up to half a row (several hundred metres at 2 km),
and bearings to a tile's centre triangulate worse than ranging (issue #27's
table).  So, for each cloud the tiles make (``clouds_in_tiles``), its pixels
say where it is:

- the **cloud pixels**: the paper's colour test (section 4: R, G, B above
  ``min_channel`` and R/B above ``min_red_blue_ratio``, Long et al.) over
  the cloud's tiles;
- the **separate clouds** among them (``cloud_parts``): one tile is 15 deg
  wide and often holds two or three cumulus; pieces apart by at least
  ``SEPARATING_GAP_PX`` of clear sky are different clouds, each measured
  on its own (a near cloud beside a far one would otherwise be one cloud
  at a blended bearing, and the nearer one never tracked); pieces closer
  than that, or than ``GAP_SHARE`` of the narrower one's width, are one
  cloud's towers;
- its **columns**: image columns in which at least ``COLUMN_SHARE`` of the
  cloud's rows are cloud pixels; its middle ``u`` is the cloud-pixel-weighted
  mean column, its width their extent;
- its **base**: the lowest image row, over those columns, in which at least
  ``ROW_SHARE`` of them are cloud pixels; when that is its tiles' lower
  edge, the search goes on down into the sky tile below (too little of the
  cloud there for the detector to flag it); not seen (None) when the tile
  below is not usable sky, since the base may then lie lower.

When the colour test finds too few cloud pixels (a grey or backlit cloud the
learned detector still flags), the tiles' own geometry is reported, with the
tile's errors: ``from_pixels`` False.  Pixel errors (``u_sigma_px``,
``base_sigma_px``) are the half-pixel quantisation plus the spread of the
measurement the geometry check measured on rendered skies where the truth is
known (``soarguide.evaluation.geometry_errors``, docs/evaluation.md).

Coordinates are the detector grid's frame (``grid.width`` x ``grid.height``
px, row 0 at the top), whatever size the image was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from soarguide.detector.colour import is_cloud_bgr

COLUMN_SHARE = 0.15     # a column belongs to the cloud when this share of its rows (within its tiles) is cloud
ROW_SHARE = 0.3         # the base is the lowest row in which this share of the cloud's columns is cloud
GEOMETRY_RED_BLUE = 0.85  # R/B above this for a cloud pixel here: stricter than the detector's 0.6, which
                         # passes the pale haze near the horizon (R/B about 0.72), and the base must be cloud
MIN_CLOUD_PIXELS = 50   # fewer cloud pixels than this over a cloud's tiles: its tiles' geometry is reported
SEPARATING_GAP_PX = 8   # clear sky at least this wide (grid px: 0.5 deg at the default camera) between pieces
GAP_SHARE = 1.0         # ... and at least this share of the narrower piece's width makes them two clouds
# Pixel errors (1024 x 576 px frame).  u: measured, the robust spread against rendered truth (12.7 px over 354
# clouds, ``python -m soarguide.evaluation.geometry_errors --frames 300``, with clouds apart in the image
# measured apart; 22 px when a tile group was one cloud).  The base: measured 0.7 px on
# rendered skies, whose bases are drawn ruler-flat; a real base is ragged and shaded, so 8 px (0.5 deg) is
# assumed instead, an assumption stated in docs/evaluation.md and run both ways in the Monte Carlo.
PIXEL_SIGMA_U = 12.7
PIXEL_SIGMA_BASE = 8.0


@dataclass(frozen=True)
class PixelCloud:
    """One cloud in one frame, in the detector grid's pixels."""

    u_px: float                 # middle column
    u_sigma_px: float
    base_v_px: float | None     # the base's row; None: not seen (it may lie lower)
    base_sigma_px: float
    width_px: float
    evidence: float             # its tiles' evidence, summed
    from_pixels: bool           # False: the tiles' geometry (too few cloud-coloured pixels)
    tiles: tuple[tuple[int, int], ...]


def clouds_in_tiles(cloud: np.ndarray, usable: np.ndarray) -> list[list[tuple[int, int]]]:
    """The clouds a frame's cumuliform tiles make, each a list of (row, col); (rows, cols) bool arrays.

    Per column, each run of cumuliform rows is one cloud's part; its lowest row is where its base is (or
    below, when the tile under it is not usable sky).  Runs in neighbouring columns join only when their
    bases agree: cloud bases lie at one height, so the base's row is the cloud's range, and a near cloud above
    a far one (a run ending higher) is another cloud, not its top.
    """
    rows, cols = cloud.shape
    runs: list[tuple[int, int, int, bool]] = []        # (col, top, bottom, base seen)
    for c in range(cols):
        r = 0
        while r < rows:
            if cloud[r, c]:
                top = r
                while r + 1 < rows and cloud[r + 1, c]:
                    r += 1
                runs.append((c, top, r, r + 1 < rows and bool(usable[r + 1, c])))
            r += 1
    roots = joined_roots(len(runs), ((i, j) for i, (ci, ti, bi, si) in enumerate(runs)
                                     for j, (cj, tj, bj, sj) in enumerate(runs)
                                     if cj == ci + 1 and bi == bj and si == sj and tj <= bi and ti <= bj))
    groups: dict[int, list[tuple[int, int]]] = {}
    for root, (c, top, bottom, _) in zip(roots, runs):
        groups.setdefault(root, []).extend((r, c) for r in range(top, bottom + 1))
    return list(groups.values())


def tile_geometry(tiles: list[tuple[int, int]], usable: np.ndarray, evidence: np.ndarray, cw: float, ch: float,
                   rows: int) -> PixelCloud:
    rr = np.array([t[0] for t in tiles])
    cc = np.array([t[1] for t in tiles])
    w = np.maximum(evidence[rr, cc], 1e-9)
    n_cols = len(set(cc.tolist()))
    base_row = int(rr.max())
    seen = all(r + 1 < rows and usable[r + 1, c] for r, c in tiles if r == base_row)
    return PixelCloud(float(np.average((cc + 0.5) * cw, weights=w)), cw / math.sqrt(12.0 if n_cols == 1 else 24.0),
                      (base_row + 0.5) * ch if seen else None, ch / math.sqrt(12.0),
                      max((n_cols - 1) * cw, cw / 2.0), float(evidence[rr, cc].sum()), False, tuple(tiles))


def measure_tile_clouds(evidence: np.ndarray, usable: np.ndarray, grid_width: float, grid_height: float,
                        threshold: float) -> list[PixelCloud]:
    """Every cloud of one frame with its tiles' geometry only (no image: the Monte Carlo's grid-only
    detector, a replay without frames)."""
    cloud = usable & (evidence >= threshold)
    rows, cols = evidence.shape
    return [tile_geometry(tiles, usable, evidence, grid_width / cols, grid_height / rows, rows)
            for tiles in clouds_in_tiles(cloud, usable)]


def measure_clouds(bgr: np.ndarray, evidence: np.ndarray, usable: np.ndarray, grid_width: int, grid_height: int,
                   threshold: float, min_channel: float, min_red_blue_ratio: float) -> list[PixelCloud]:
    """Every cloud of one frame with its pixel geometry.

    ``bgr``: the frame (any size with the grid's aspect; a frame shorter than the grid is its top part);
    ``evidence``, ``usable``: (rows, cols) per tile (usable: analysed sky).  Tiles with evidence at or above
    ``threshold`` are cloud.
    """
    rows, cols = evidence.shape
    cloud = usable & (evidence >= threshold)
    if not cloud.any():
        return []
    scale = bgr.shape[1] / grid_width                     # image px per grid px
    cw, ch = grid_width / cols, grid_height / rows
    out = []
    for tiles in clouds_in_tiles(cloud, usable):
        r0, r1 = min(t[0] for t in tiles), max(t[0] for t in tiles) + 1
        c0, c1 = min(t[1] for t in tiles), max(t[1] for t in tiles) + 1
        y0, y1 = int(round(r0 * ch * scale)), min(int(round(r1 * ch * scale)), bgr.shape[0])
        x0, x1 = int(round(c0 * cw * scale)), min(int(round(c1 * cw * scale)), bgr.shape[1])
        if y1 <= y0 or x1 <= x0:
            continue
        mask = is_cloud_bgr(bgr[y0:y1, x0:x1], min_channel, min_red_blue_ratio)
        # Only the cloud's own tiles: a neighbouring tile in the box that is not cloud is not searched.
        inside = np.zeros(mask.shape, bool)
        tile_boxes = []
        for r, c in tiles:
            ya, yb = int(round(r * ch * scale)) - y0, int(round((r + 1) * ch * scale)) - y0
            xa, xb = int(round(c * cw * scale)) - x0, int(round((c + 1) * cw * scale)) - x0
            inside[max(ya, 0):yb, max(xa, 0):xb] = True
            tile_boxes.append(((r, c), max(ya, 0), yb, max(xa, 0), xb))
        mask &= inside
        min_pixels = MIN_CLOUD_PIXELS * scale * scale
        parts = cloud_parts(mask, SEPARATING_GAP_PX * scale, min_pixels) if int(mask.sum()) >= min_pixels else []
        measured = []
        below_sky = all(r + 1 < rows and usable[r + 1, c] for r, c in tiles if r == r1 - 1)
        for part in parts:
            own = tuple(rc for rc, ya, yb, xa, xb in tile_boxes if part[ya:yb, xa:xb].any()) or tuple(tiles)
            c = _part_geometry(part, inside, bgr, (x0, x1, y0, y1), scale, ch, r1, below_sky, min_channel,
                               min_red_blue_ratio, evidence, own)
            if c is not None:
                measured.append(c)
        out.extend(measured if measured else [tile_geometry(tiles, usable, evidence, cw, ch, rows)])
    return out


def cloud_parts(mask: np.ndarray, gap_px: float, min_pixels: float) -> list[np.ndarray]:
    """The separate clouds of one tile group's cloud-pixel mask (H, W bool), each a mask of the same shape.

    Connected cloud pixels are one piece; two pieces are one cloud when the clear gap between their boxes is
    under ``separating_gap`` across (``gap_px``, or ``GAP_SHARE`` of the narrower piece's width: a cumulus's
    own towers stand apart by a fraction of its size, separate cumulus by more) and under ``gap_px`` down.  Clouds
    with fewer than ``min_pixels`` pixels are dropped (haze, specks).  Two clouds that touch in the image (one
    behind the other) stay one: the pixels cannot tell them apart."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return [mask] if n == 2 and int(stats[1, cv2.CC_STAT_AREA]) >= min_pixels else []
    boxes = [(float(st[0]), float(st[0] + st[2]), float(st[1]), float(st[1] + st[3])) for st in stats[1:n]]
    roots = np.array(join_near_boxes(boxes, gap_px))
    area = np.bincount(roots, weights=stats[1:n, cv2.CC_STAT_AREA], minlength=n)
    keep = [int(r) for r in np.unique(roots) if area[r] >= min_pixels]
    cloud_of = np.concatenate([[-1], roots])[labels]       # each pixel's cloud (a root index), -1 for sky
    return [cloud_of == r for r in keep]


def join_near_boxes(boxes: list[tuple[float, float, float, float]], gap_px: float) -> list[int]:
    """Each box's cloud (a root index) when boxes (x0, x1, y0, y1, px) closer than ``separating_gap`` join,
    transitively.  Shared by the measurement and the Monte Carlo's simulated detector."""

    def near(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
        across = separating_gap(gap_px, a[1] - a[0], b[1] - b[0])
        # Down the image only the plain gap: a cloud stands on its base in one piece, and a piece above a
        # gap is a nearer cloud (or a far one's top below a near one's base).
        return max(a[0], b[0]) - min(a[1], b[1]) < across and max(a[2], b[2]) - min(a[3], b[3]) < gap_px

    return joined_roots(len(boxes), ((i, j) for i in range(len(boxes)) for j in range(i + 1, len(boxes))
                                     if near(boxes[i], boxes[j])))


def joined_roots(n: int, pairs) -> list[int]:
    """Union-find: each of n items' group (a root index), items of each (i, j) pair in one group."""
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in pairs:
        parent[find(j)] = find(i)
    return [find(i) for i in range(n)]


def separating_gap(gap_px: float, width_a: float, width_b: float) -> float:
    """The clear gap (px) at least which two pieces of cloud are two clouds."""
    return max(gap_px, GAP_SHARE * min(width_a, width_b))


def _part_geometry(part: np.ndarray, inside: np.ndarray, bgr: np.ndarray, box: tuple[int, int, int, int],
                   scale: float, ch: float, r1: int, below_sky: bool, min_channel: float, min_red_blue_ratio: float,
                   evidence: np.ndarray, tiles: tuple[tuple[int, int], ...]) -> PixelCloud | None:
    """One cloud's middle column, width and base from its pixels (``part``, in its tile group's box), or None
    when no column holds enough of it."""
    x0, x1, y0, y1 = box
    rows_with = np.nonzero(part.any(axis=1))[0]
    ya, yb = int(rows_with[0]), int(rows_with[-1]) + 1
    # The share of each column's rows, over the rows this cloud spans (not its whole group's: a small far cloud
    # under a tall group is still a cloud).
    col_share = part.sum(axis=0) / np.maximum(inside[ya:yb].sum(axis=0), 1)
    columns = np.nonzero(col_share >= COLUMN_SHARE)[0]
    if len(columns) == 0:
        return None
    weight = part[:, columns].sum(axis=0).astype(np.float64)
    u = (x0 + float(np.average(columns + 0.5, weights=weight))) / scale
    width = (columns[-1] - columns[0] + 1) / scale
    row_share = part[:, columns].mean(axis=1)
    base_rows = np.nonzero(row_share >= ROW_SHARE)[0]
    base_v: float | None = None
    if len(base_rows):
        base_y = int(base_rows[-1])
        at_bottom = base_y >= part.shape[0] - 1 - max(1, int(0.02 * part.shape[0]))
        # Touching its tiles' bottom edge, over a tile that is not sky: the base may lie lower.
        if not at_bottom:
            base_v = (y0 + base_y + 1.0) / scale
        elif below_sky:
            # The cloud goes on into the sky tile below, too little of it for the detector to flag that
            # tile: its base is there, where its rows stop being cloud (else a base cut at the tile edge
            # would read too high, and the cloud too near).
            y2 = min(int(round((r1 + 1) * ch * scale)), bgr.shape[0])
            below = is_cloud_bgr(bgr[y1:y2, x0:x1], min_channel, min_red_blue_ratio)[:, columns]
            cont = below.mean(axis=1) >= ROW_SHARE if below.size else np.zeros(0, bool)
            run = int(np.argmin(cont)) if (~cont).any() else len(cont)
            base_v = (y1 + run) / scale
    rr = np.array([t[0] for t in tiles])
    cc = np.array([t[1] for t in tiles])
    return PixelCloud(u, math.hypot(0.5, PIXEL_SIGMA_U), base_v, math.hypot(0.5, PIXEL_SIGMA_BASE), width,
                      float(evidence[rr, cc].sum()), True, tuple(tiles))


def attach_clouds(result, threshold: float, min_channel: float) -> None:
    """Measure ``result``'s clouds on its own frame (a detector's FrameResult: its image, evidence and
    excluded tiles) and keep them on it (``result.clouds``, in its grid's pixels)."""
    image = getattr(result, "image", None)
    usable = ~np.asarray(result.excluded, bool)
    evidence = np.asarray(result.evidence, dtype=np.float64)
    if image is None or getattr(image, "size", 0) == 0:
        clouds = measure_tile_clouds(evidence, usable, result.grid.width, result.grid.height, threshold)
    else:
        clouds = measure_clouds(image, evidence, usable, result.grid.width, result.grid.height, threshold,
                                min_channel, GEOMETRY_RED_BLUE)
    result.clouds = tuple(clouds)
