"""The quadrant grid and fractional attribution of primitives to its cells.

The paper (section 4, Figure 2) counts a primitive that spans several
quadrants in each of them by the share of its length (a line) or of its
circumference (a circle) that lies inside, so quadrant counts are fractional.
Both attributions here are exact (no sampling) and vectorised over all
primitives at once: every primitive is cut at the grid lines it crosses,
each piece is assigned to the cell holding its midpoint, and the pieces'
shares are summed per cell (or per primitive and cell) with ``np.bincount``.  There is no Python loop over
primitives or cells.

Coordinates are continuous pixel coordinates: pixel column ``i`` belongs to
the cell ``floor(i / cell_width)``.  Parts of a primitive outside the frame
count nowhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class Grid:
    """A ``rows`` x ``cols`` grid over a ``width`` x ``height`` px frame.

    Rows count from the top; the bottom ``excluded_bottom_rows`` rows (horizon
    and ground) are not analysed.
    """

    width: int
    height: int
    rows: int
    cols: int
    excluded_bottom_rows: int = 0

    @property
    def cell_width(self) -> float:
        return self.width / self.cols

    @property
    def cell_height(self) -> float:
        return self.height / self.rows

    @property
    def analysed_rows(self) -> int:
        return self.rows - self.excluded_bottom_rows

    @property
    def analysed_height(self) -> int:
        """Pixel rows that hold analysed cells (the rest need no edges)."""
        return int(round(self.analysed_rows * self.cell_height))

    def excluded_mask(self) -> np.ndarray:
        """(rows, cols) bool, True for cells in the excluded bottom rows."""
        mask = np.zeros((self.rows, self.cols), dtype=bool)
        if self.excluded_bottom_rows:
            mask[self.analysed_rows:, :] = True
        return mask

    def _x_breaks(self) -> np.ndarray:
        return np.arange(self.cols + 1, dtype=np.float64) * self.cell_width

    def _y_breaks(self) -> np.ndarray:
        return np.arange(self.rows + 1, dtype=np.float64) * self.cell_height

    def _cells(self, px: np.ndarray, py: np.ndarray, share: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(cell index, inside mask) of piece midpoints; pieces outside the frame are masked out."""
        col = np.floor(px / self.cell_width).astype(np.int64)
        row = np.floor(py / self.cell_height).astype(np.int64)
        inside = (col >= 0) & (col < self.cols) & (row >= 0) & (row < self.rows) & (share > 0)
        return row * self.cols + col, inside

    def _sum(self, pieces: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> np.ndarray:
        """(rows, cols): all pieces' shares summed per cell (np.bincount: no Python loop, no add.at)."""
        if pieces is None:
            return np.zeros((self.rows, self.cols))
        px, py, share = pieces
        cell, inside = self._cells(px, py, share)
        counts = np.bincount(cell[inside], weights=share[inside], minlength=self.rows * self.cols)
        return counts.reshape(self.rows, self.cols)

    def _per_primitive(self, pieces: tuple[np.ndarray, np.ndarray, np.ndarray] | None, n: int) -> np.ndarray:
        """(n, rows * cols): each primitive's pieces summed per cell (row i = primitive i)."""
        cells = self.rows * self.cols
        if pieces is None:
            return np.zeros((0, cells))
        px, py, share = pieces
        cell, inside = self._cells(px, py, share)
        owner = np.broadcast_to(np.arange(n)[:, None], px.shape)
        flat = owner[inside] * cells + cell[inside]
        return np.bincount(flat, weights=share[inside], minlength=n * cells).reshape(n, cells)

    def attribute_lines(self, segments: np.ndarray) -> np.ndarray:
        """Share of each segment's length per cell, summed over segments.

        segments: (N, 4) float array of x1, y1, x2, y2 in px.
        Returns (rows, cols) float64; a segment wholly inside the frame adds 1.
        """
        return self._sum(self._line_pieces(segments))

    def attribute_circles(self, circles: np.ndarray) -> np.ndarray:
        """Share of each circle's circumference per cell, summed over circles.

        circles: (N, 3) float array of centre x, centre y and radius in px.
        Returns (rows, cols) float64; a circle wholly inside the frame adds 1.
        """
        return self._sum(self._circle_pieces(circles))

    def line_shares(self, segments: np.ndarray) -> np.ndarray:
        """(N, rows * cols): the share of each segment's length in each cell."""
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        return self._per_primitive(self._line_pieces(seg), seg.shape[0])

    def circle_shares(self, circles: np.ndarray) -> np.ndarray:
        """(N, rows * cols): the share of each circle's circumference in each cell."""
        circ = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
        return self._per_primitive(self._circle_pieces(circ), circ.shape[0])

    def _line_pieces(self, segments: np.ndarray):
        """Segments cut at every grid line: (midpoint x, midpoint y, share of length), each (N, k)."""
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        if seg.shape[0] == 0:
            return None
        x1, y1, x2, y2 = (seg[:, i:i + 1] for i in range(4))
        dx, dy = x2 - x1, y2 - y1
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            tx = (self._x_breaks()[None, :] - x1) / dx
            ty = (self._y_breaks()[None, :] - y1) / dy
        cuts = np.concatenate([np.zeros_like(x1), tx, ty, np.ones_like(x1)], axis=1)
        # Cuts outside the open segment (and NaN/inf from axis-parallel lines)
        # collapse onto t = 1, giving zero-length pieces that add nothing.
        cuts[~((cuts > 0) & (cuts < 1))] = 1.0
        cuts[:, 0] = 0.0
        cuts.sort(axis=1)
        share = np.diff(cuts, axis=1)
        mid = 0.5 * (cuts[:, :-1] + cuts[:, 1:])
        return x1 + mid * dx, y1 + mid * dy, share

    def _circle_pieces(self, circles: np.ndarray):
        """Circles cut where they cross grid lines: (arc midpoint x, y, share of circumference)."""
        circ = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
        if circ.shape[0] == 0:
            return None
        cx, cy, r = (circ[:, i:i + 1] for i in range(3))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # Circle point at angle a: (cx + r cos a, cy + r sin a).
            cos_a = (self._x_breaks()[None, :] - cx) / r
            sin_a = (self._y_breaks()[None, :] - cy) / r
            ax = np.arccos(np.where(np.abs(cos_a) <= 1, cos_a, np.nan))
            ay = np.arcsin(np.where(np.abs(sin_a) <= 1, sin_a, np.nan))
        angles = np.concatenate([np.zeros_like(cx), ax, TWO_PI - ax, ay, np.pi - ay, np.full_like(cx, TWO_PI)], axis=1)
        angles = np.mod(angles, TWO_PI)
        angles[~np.isfinite(angles)] = TWO_PI
        angles[:, -1] = TWO_PI
        angles.sort(axis=1)
        share = np.diff(angles, axis=1) / TWO_PI
        mid = 0.5 * (angles[:, :-1] + angles[:, 1:])
        return cx + r * np.cos(mid), cy + r * np.sin(mid), share
