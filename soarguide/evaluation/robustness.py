"""How much the detector's decisions depend on the camera: tile decisions that flip under camera-like
transforms of the same frame.

A different camera sees the same sky with another white balance, exposure, tone curve, contrast,
saturation, sharpness, sensor noise and compression.  Each transform in ``CAMERA_TRANSFORMS`` applies one
such change, of a size cameras differ by, to a (H, W, 3) uint8 BGR frame.  ``flip_shares`` runs the
detector on the original and on each transformed frame and counts, over the analysed quadrants, the
decisions (cumuliform or not) that differ.  No labels are needed, so the check runs on any frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

import cv2
import numpy as np

Transform = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def _lut(fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    return np.clip(fn(np.arange(256, dtype=np.float64)), 0, 255).astype(np.uint8)


def channel_gains(b: float, g: float, r: float) -> Transform:
    """White balance: per-channel gains (B, G, R), clipped to 0..255."""
    luts = [_lut(lambda x, k=k: x * k) for k in (b, g, r)]
    return lambda img, _rng: cv2.merge([cv2.LUT(c, lut) for c, lut in zip(cv2.split(img), luts)])


def exposure(gain: float) -> Transform:
    lut = _lut(lambda x: x * gain)
    return lambda img, _rng: cv2.LUT(img, lut)


def gamma(g: float) -> Transform:
    """Tone curve: out = 255 (in / 255) ** g."""
    lut = _lut(lambda x: 255.0 * (x / 255.0) ** g)
    return lambda img, _rng: cv2.LUT(img, lut)


def contrast(k: float) -> Transform:
    """Contrast about the frame's mean grey level."""
    def apply(img: np.ndarray, _rng: np.random.Generator) -> np.ndarray:
        m = float(img.mean())
        return np.clip((img.astype(np.float32) - m) * k + m, 0, 255).astype(np.uint8)
    return apply


def saturation(k: float) -> Transform:
    def apply(img: np.ndarray, _rng: np.random.Generator) -> np.ndarray:
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        hsv[..., 1] = np.clip(hsv[..., 1].astype(np.float32) * k, 0, 255).astype(np.uint8)
        return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    return apply


def blur(sigma_px: float) -> Transform:
    return lambda img, _rng: cv2.GaussianBlur(img, (0, 0), sigma_px)


def noise(sigma: float) -> Transform:
    """Sensor noise: Gaussian, ``sigma`` grey levels, independent per pixel and channel."""
    return lambda img, rng: np.clip(img + rng.normal(0, sigma, img.shape), 0, 255).astype(np.uint8)


def jpeg(quality: int) -> Transform:
    def apply(img: np.ndarray, _rng: np.random.Generator) -> np.ndarray:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
        return cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else img
    return apply


# Sizes: white balance of about +-700 K around daylight, one stop of exposure either way at most
# (0.7x / 1.4x), common tone curves, and the softness, noise and compression of small cameras.
CAMERA_TRANSFORMS: dict[str, Transform] = {
    "warm white balance": channel_gains(0.85, 1.0, 1.12),
    "cool white balance": channel_gains(1.15, 1.0, 0.88),
    "under-exposed (0.7x)": exposure(0.7),
    "over-exposed (1.4x)": exposure(1.4),
    "gamma 0.8": gamma(0.8),
    "gamma 1.25": gamma(1.25),
    "contrast 0.75": contrast(0.75),
    "saturation 0.6": saturation(0.6),
    "saturation 1.4": saturation(1.4),
    "blur 1.5 px": blur(1.5),
    "noise 6": noise(6.0),
    "JPEG quality 40": jpeg(40),
}


@dataclass
class Robustness:
    per_transform: dict[str, float]   # share of analysed tile decisions that flipped, 0..1
    tiles: int                        # analysed tiles per transform

    @property
    def overall(self) -> float:
        return float(np.mean(list(self.per_transform.values()))) if self.per_transform else 0.0

    @property
    def worst(self) -> tuple[str, float]:
        name = max(self.per_transform, key=self.per_transform.get)
        return name, self.per_transform[name]

    def to_dict(self) -> dict:
        name, share = self.worst
        return {"flip_share": round(self.overall, 4), "worst": {"transform": name, "flip_share": round(share, 4)},
                "per_transform": {k: round(v, 4) for k, v in self.per_transform.items()}, "tiles": self.tiles}


def flip_shares(detect: Callable[[np.ndarray], object], images: Iterable[np.ndarray],
                transforms: dict[str, Transform] | None = None, seed: int = 0,
                progress: Callable[[int], None] | None = None) -> Robustness:
    """Share of analysed tile decisions that differ between each frame and its transformed copy.

    ``detect`` maps a (H, W, 3) uint8 BGR frame to a result with boolean ``cumuliform`` and ``excluded``
    arrays (rows, cols), as the detectors' ``detect`` does.
    """
    transforms = CAMERA_TRANSFORMS if transforms is None else transforms
    rng = np.random.default_rng(seed)
    flips = {name: 0 for name in transforms}
    tiles = 0
    for img in images:
        base = detect(img)
        analysed = ~np.asarray(base.excluded)
        decided = np.asarray(base.cumuliform)
        tiles += int(analysed.sum())
        for name, transform in transforms.items():
            other = np.asarray(detect(transform(img, rng)).cumuliform)
            flips[name] += int(((other != decided) & analysed).sum())
        if progress:
            progress(1)
    return Robustness({k: v / max(1, tiles) for k, v in flips.items()}, tiles)
