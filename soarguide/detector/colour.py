"""The cloud-pixel colour test (paper section 4, after Long et al.).

A primitive counts only when a pixel sampled from it looks like cloud: all
of R, G and B above ``min_channel`` (rejects dark sky and ground) and R/B
above ``min_red_blue_ratio`` (clear sky is strongly blue, cloud is grey to
white).  Images are OpenCV BGR: channel 0 is blue, channel 2 is red.

Which pixel to sample the paper leaves open ("a pixel within the coordinates
of the detected primitive").  Three choices are offered; see
``docs/detector.md`` for the measurement that picked the default:

- ``centre``: the midpoint of a line, the centre of a circle;
- ``first_point``: the first end of a line (what the original code did) and
  the centre of a circle;
- ``patch``: the per-channel median of a 5 x 5 patch around the centre, which
  is robust to a sample landing exactly on the dark side of an edge.
"""

from __future__ import annotations

import numpy as np

PATCH_RADIUS_PX = 2


def sample_points(lines: np.ndarray, circles: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) and (M, 2) float pixel positions (x, y) to test for lines and circles."""
    lines = np.asarray(lines, dtype=np.float64).reshape(-1, 4)
    circles = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
    if mode == "first_point":
        line_pts = lines[:, 0:2]
    else:
        line_pts = 0.5 * (lines[:, 0:2] + lines[:, 2:4])
    return line_pts, circles[:, 0:2]


def sample_bgr(image: np.ndarray, points: np.ndarray, mode: str) -> np.ndarray:
    """(N, 3) uint8 BGR values at ``points`` (x, y), clipped into the image."""
    h, w = image.shape[:2]
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    xs = np.clip(np.floor(pts[:, 0]).astype(np.int64), 0, w - 1)
    ys = np.clip(np.floor(pts[:, 1]).astype(np.int64), 0, h - 1)
    if mode != "patch" or len(xs) == 0:
        return image[ys, xs]
    offsets = np.arange(-PATCH_RADIUS_PX, PATCH_RADIUS_PX + 1)
    px = np.clip(xs[:, None, None] + offsets[None, None, :], 0, w - 1)
    py = np.clip(ys[:, None, None] + offsets[None, :, None], 0, h - 1)
    patch = image[py, px].reshape(len(xs), -1, 3)
    return np.median(patch, axis=1).astype(np.uint8)


def is_cloud_bgr(bgr: np.ndarray, min_channel: float, min_red_blue_ratio: float) -> np.ndarray:
    """Bool per pixel: R, G, B > min_channel and R/B > min_red_blue_ratio.

    bgr: (..., 3) array in OpenCV channel order.  The ratio is tested as
    R > ratio * B, which equals R/B > ratio here because B > min_channel >= 0
    is required anyway (no division by zero).
    """
    px = np.asarray(bgr, dtype=np.float32)
    b, g, r = px[..., 0], px[..., 1], px[..., 2]
    return (r > min_channel) & (g > min_channel) & (b > min_channel) & (r > min_red_blue_ratio * b)
