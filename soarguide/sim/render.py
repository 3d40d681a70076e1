"""Synthetic sky images: puffy cumulus, clear sky, thin veils, horizon.

Used by the tests, the bundled sample images and the simulated camera.  The
renderer only paints pixels; the detector has to find the clouds in them
like in any real frame (no shortcut from the world model to the detector).

A cumulus is a cluster of overlapping "cauliflower" bumps: sunlit white tops
with crisp outlines, a flatter, darker grey base, and small-scale texture.
A veil is a wide, soft, low-contrast band (cirrostratus-like) that should not
trigger the detector.  All colours are BGR.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class CloudSprite:
    """One cloud in image coordinates (px).  ``kind`` is 'cumulus' or 'veil'."""

    x: float
    y: float
    size: float
    kind: str = "cumulus"
    brightness: float = 1.0  # 1 = fully sunlit; lower for shaded or backlit clouds


def sky_background(width: int, height: int, horizon_frac: float = 0.75) -> np.ndarray:
    """(height, width, 3) uint8 BGR: deep blue zenith to pale horizon, ground below ``horizon_frac``."""
    y = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None]
    top = np.array([200, 120, 60], dtype=np.float32)      # deep blue (B, G, R)
    low = np.array([235, 200, 170], dtype=np.float32)     # pale haze near the horizon
    t = np.clip(y / max(horizon_frac, 1e-3), 0, 1) ** 1.5
    sky = top[None, None, :] * (1 - t[..., None]) + low[None, None, :] * t[..., None]
    img = np.repeat(sky, width, axis=1)
    h0 = int(round(horizon_frac * height))
    if h0 < height:
        ground = np.array([40, 85, 70], dtype=np.float32)  # green-brown fields
        rows = np.linspace(0.8, 1.0, height - h0, dtype=np.float32)[:, None, None]
        img[h0:] = ground[None, None, :] * rows
    return np.clip(img, 0, 255).astype(np.uint8)


def _draw_cumulus(img: np.ndarray, c: CloudSprite, rng: np.random.Generator) -> None:
    h, w = img.shape[:2]
    # Work inside the cloud's bounding box only: a frame may hold many clouds.
    x0, x1 = int(max(0, c.x - 1.6 * c.size)), int(min(w, c.x + 1.6 * c.size))
    y0, y1 = int(max(0, c.y - 1.0 * c.size)), int(min(h, c.y + 0.5 * c.size))
    if x1 <= x0 or y1 <= y0:
        return
    roi = img[y0:y1, x0:x1]
    rh, rw = roi.shape[:2]
    mask = np.zeros((rh, rw), dtype=np.uint8)
    n_bumps = int(np.clip(c.size / 6, 6, 40))
    base_y = c.y + 0.35 * c.size - y0
    for _ in range(n_bumps):
        bx = c.x + rng.normal(0, 0.45 * c.size) - x0
        by = c.y + rng.uniform(-0.5, 0.25) * c.size - y0
        r = max(3.0, rng.uniform(0.18, 0.38) * c.size)
        cv2.circle(mask, (int(bx), int(by)), int(r), 255, -1, cv2.LINE_AA)
    # A flat base: cut everything below the condensation level.
    mask[int(max(0, base_y)):, :] = 0
    ys = np.arange(y0, y1, dtype=np.float32)[:, None]
    shade = np.clip((ys - (c.y - 0.6 * c.size)) / (1.0 * c.size + 1e-6), 0, 1)  # 0 at top, 1 at base
    texture = rng.normal(0, 1, (rh // 4 + 1, rw // 4 + 1)).astype(np.float32)
    texture = cv2.resize(texture, (rw, rh), interpolation=cv2.INTER_LINEAR)[:rh, :rw]
    sunlit = np.array([250, 250, 252], dtype=np.float32) * c.brightness
    base = np.array([150, 150, 160], dtype=np.float32) * c.brightness
    colour = sunlit[None, None, :] * (1 - shade[..., None]) + base[None, None, :] * shade[..., None]
    colour = colour + 14.0 * texture[..., None]
    alpha = (mask.astype(np.float32) / 255.0)[..., None]
    roi[:] = np.clip(roi * (1 - alpha) + colour * alpha, 0, 255).astype(np.uint8)


def _draw_veil(img: np.ndarray, c: CloudSprite) -> None:
    h, w = img.shape[:2]
    layer = np.zeros((h, w), dtype=np.float32)
    cv2.ellipse(layer, (int(c.x), int(c.y)), (int(2.5 * c.size), int(0.35 * c.size)), 0, 0, 360, 1.0, -1)
    k = int(c.size) | 1
    layer = cv2.GaussianBlur(layer, (k, k), c.size / 3)
    white = np.array([235, 230, 228], dtype=np.float32)
    alpha = 0.35 * c.brightness * layer[..., None]
    img[:] = np.clip(img * (1 - alpha) + white * alpha, 0, 255).astype(np.uint8)


def render_sky(width: int, height: int, clouds: list[CloudSprite], seed: int = 0,
               horizon_frac: float = 0.75, noise: float = 2.0) -> np.ndarray:
    """Render a (height, width, 3) uint8 BGR sky with ``clouds`` over a gradient and ground."""
    rng = np.random.default_rng(seed)
    img = sky_background(width, height, horizon_frac)
    for c in sorted(clouds, key=lambda s: s.kind != "veil"):  # veils behind cumulus
        if c.kind == "veil":
            _draw_veil(img, c)
        elif c.kind == "cumulus":
            _draw_cumulus(img, c, rng)
        else:
            raise ValueError(f"unknown cloud kind {c.kind!r}")
    if noise > 0:
        img = np.clip(img.astype(np.float32) + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img


def sample_scenes(width: int = 1024, height: int = 576) -> dict[str, np.ndarray]:
    """The bundled sample images: cumulus, clear sky and a thin veil."""
    s = width / 1024
    return {
        "cumulus": render_sky(width, height, [
            CloudSprite(230 * s, 120 * s, 110 * s), CloudSprite(700 * s, 250 * s, 90 * s),
        ], seed=1),
        "clear": render_sky(width, height, [], seed=2),
        "veil": render_sky(width, height, [CloudSprite(500 * s, 160 * s, 120 * s, kind="veil"),
                                          CloudSprite(300 * s, 300 * s, 90 * s, kind="veil")], seed=3),
    }
