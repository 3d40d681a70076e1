"""The detector overlay, drawn like the paper's Figure 2.

Grid lines; accepted lines in red and circles in light blue; two numbers in
the top-left corner of every analysed quadrant (lines above, circles below),
green/yellow when the quadrant is cumuliform and red/pink when not; excluded
rows shaded.  For the tile classifier the probability (``p 0.83``) follows;
a colour-only classifier runs no Canny + Hough, so it shows only that.
Colours are BGR.
"""

from __future__ import annotations

import cv2
import numpy as np

from soarguide.detector.canny_hough import FrameResult

RED = (0, 0, 255)
LIGHT_BLUE = (255, 255, 0)
GREEN = (0, 255, 0)
YELLOW = (0, 255, 255)
PINK = (203, 102, 255)
GRID = (150, 50, 50)


def draw_overlay(result: FrameResult) -> np.ndarray:
    """A new (height, width, 3) uint8 BGR image: the frame (padded) with the overlay."""
    grid = result.grid
    canvas = np.zeros((grid.height, grid.width, 3), dtype=np.uint8)
    canvas[:result.image.shape[0]] = result.image
    top_excluded = int(round(grid.analysed_rows * grid.cell_height))
    if top_excluded < grid.height:
        canvas[top_excluded:] = (canvas[top_excluded:] * 0.35).astype(np.uint8)
    prims = result.primitives
    for x1, y1, x2, y2 in prims.lines[prims.lines_cloud].astype(int):
        cv2.line(canvas, (x1, y1), (x2, y2), RED, 1, cv2.LINE_AA)
    for x, y, r in prims.circles[prims.circles_cloud]:
        cv2.circle(canvas, (int(round(x)), int(round(y))), int(round(r)), LIGHT_BLUE, 1, cv2.LINE_AA)
    for c in range(1, grid.cols):
        x = int(round(c * grid.cell_width))
        cv2.line(canvas, (x, 0), (x, grid.height - 1), GRID, 1)
    for r in range(1, grid.rows):
        y = int(round(r * grid.cell_height))
        cv2.line(canvas, (0, y), (grid.width - 1, y), GRID, 1)
    scale = max(0.4, grid.cell_height / 300.0)
    for r in range(grid.analysed_rows):
        for c in range(grid.cols):
            x = int(c * grid.cell_width) + 4
            y = int(r * grid.cell_height)
            yes = bool(result.cumuliform[r, c])
            texts = []
            if result.counts_used:
                texts += [(f"{result.lines[r, c]:.2f}", GREEN if yes else RED),
                          (f"{result.circles[r, c]:.2f}", YELLOW if yes else PINK)]
            if result.score_kind == "probability":
                texts.append((f"p {result.score[r, c]:.2f}", GREEN if yes else RED))
            for k, (text, colour) in enumerate(texts, start=1):
                cv2.putText(canvas, text, (x, y + int(18 * k * scale / 0.4)),
                            cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return canvas
