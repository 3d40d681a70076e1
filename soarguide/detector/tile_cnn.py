"""A small convolutional network on tile pixels, run in numpy (no deep-learning runtime on the aircraft).

Input.  The grid's analysed region of the prepared frame (``canny_hough.prepare_frame``) is reduced to
``TILE_W`` x ``TILE_H`` pixels per tile (INTER_AREA) and normalised per frame in the log domain:
``x = log1p(pixel)``, minus the frame's mean of each channel, divided by the frame's standard deviation
over all channels (at least ``MIN_LOG_STD``).  A change of white balance or exposure multiplies each channel
by a constant, which the log turns into an offset and the mean removes; a gamma curve scales the log,
which the division removes.  So those camera differences cancel by construction (up to clipping), and
what is left to learn is the shape and texture of cloud against sky.  Shapes: the network takes
(T, TILE_H, TILE_W, 3) float32, channels last, one row per tile, and gives (T,) logits.

Network: three 3 x 3 convolutions (padding 1) with ReLU, 2 x 2 max pooling after the first two, then
global mean and max pooling of the last feature maps, concatenated (with the optional hand features) into
a tile descriptor.  A *context* model (file version 2) also gives every tile the mean descriptor of the
frame's tiles, so a tile is judged beside the sky around it (a bright tile under a uniform overcast is
not a bright tile against blue sky); the tiles passed to ``logits`` together must then be one frame's.
An optional hidden layer (ReLU) precedes the one linear output.  The weights live in the model file as
plain arrays (``TileCnn.from_doc``), with a self-check: the logits the training framework gave for a
fixed random input, which this numpy forward pass must reproduce.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from soarguide.detector.canny_hough import FrameResult, prepare_frame
from soarguide.detector.grid import Grid
from soarguide.detector.tile_classifier import probability_result
from soarguide.detector.tile_features import FEATURE_NAMES, tile_features
from soarguide.detector.tile_model import ModelError
from soarguide.detector.horizon import Horizon, prepare_sky

TILE_H, TILE_W = 24, 40          # network input per tile, pixels (the drone tiles' 16:9, reduced 6x)
MIN_LOG_STD = 0.1                # floor of the per-frame log-domain spread (a uniform overcast frame)
CNN_FORMAT = "soarguide-tile-cnn"
CNN_VERSION = 2                  # 2 adds frame context and a hidden layer; 1 files still load
CNN_VERSIONS = (1, 2)
SELF_CHECK_SHAPE = (2, TILE_H, TILE_W, 3)


def frame_tiles(roi_bgr: np.ndarray, grid: Grid) -> np.ndarray:
    """Normalised network input for every analysed tile, row by row.

    roi_bgr: (H, W, 3) uint8, the analysed rows of the prepared frame.  Returns
    (analysed_rows * cols, TILE_H, TILE_W, 3) float32.
    """
    if roi_bgr.ndim != 3 or roi_bgr.shape[2] != 3 or roi_bgr.dtype != np.uint8:
        raise ValueError(f"roi_bgr: expected (H, W, 3) uint8, got {roi_bgr.shape} {roi_bgr.dtype}")
    rows, cols = grid.analysed_rows, grid.cols
    small = cv2.resize(roi_bgr, (cols * TILE_W, rows * TILE_H), interpolation=cv2.INTER_AREA)
    x = np.log1p(small.astype(np.float32))
    x -= x.reshape(-1, 3).mean(axis=0)
    x /= max(float(x.std()), MIN_LOG_STD)
    return x.reshape(rows, TILE_H, cols, TILE_W, 3).transpose(0, 2, 1, 3, 4).reshape(-1, TILE_H, TILE_W, 3)


def conv3x3_relu(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, H, W, C) -> (N, H, W, O): 3 x 3 convolution, zero padding 1, then ReLU.

    w: (C * 9, O), rows ordered (channel, ky, kx) as a (O, C, 3, 3) kernel flattened; b: (O,).
    """
    n, h, wd, c = x.shape
    padded = np.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
    windows = np.lib.stride_tricks.sliding_window_view(padded, (3, 3), axis=(1, 2))   # (N, H, W, C, 3, 3)
    out = windows.reshape(n * h * wd, c * 9) @ w + b
    return np.maximum(out, 0.0, out=out).reshape(n, h, wd, -1)


def max_pool2(x: np.ndarray) -> np.ndarray:
    n, h, w, c = x.shape
    return x[:, :h // 2 * 2, :w // 2 * 2].reshape(n, h // 2, 2, w // 2, 2, c).max(axis=(2, 4))


@dataclass
class TileCnn:
    convs: list[tuple[np.ndarray, np.ndarray]]   # [(w (C*9, O), b (O,))] x 3
    fc_w: np.ndarray                              # (2 * O_last + len(features),)
    fc_b: float
    threshold: float = 0.5
    trained_on: dict[str, Any] = field(default_factory=dict)
    cross_validation: dict[str, Any] = field(default_factory=dict)
    # Optional hand features (tile_features.FEATURE_NAMES) fed to the output layer beside the pooled maps,
    # log1p-transformed and standardised with these (F,) constants.
    features: list[str] = field(default_factory=list)
    feature_mean: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    feature_scale: np.ndarray = field(default_factory=lambda: np.ones(0, np.float32))
    # Frame context: every tile's descriptor is followed by the mean descriptor of the frame's tiles.
    context: bool = False
    hidden: tuple[np.ndarray, np.ndarray] | None = None    # (w (D, K), b (K,)) before fc_w, or None

    def standardise(self, features: np.ndarray) -> np.ndarray:
        """(T, len(FEATURE_NAMES)) raw tile features -> (T, F) network inputs."""
        cols = [FEATURE_NAMES.index(n) for n in self.features]
        return ((np.log1p(np.maximum(features[:, cols], 0.0)) - self.feature_mean) / self.feature_scale).astype(np.float32)

    def logits(self, tiles: np.ndarray, features: np.ndarray | None = None) -> np.ndarray:
        """(T, TILE_H, TILE_W, 3) float32 (and (T, F) standardised features when the model has them)
        -> (T,) logits.  For a context model the T tiles are one frame's."""
        x = tiles.astype(np.float32, copy=False)
        for k, (w, b) in enumerate(self.convs):
            x = conv3x3_relu(x, w, b)
            if k < len(self.convs) - 1:
                x = max_pool2(x)
        parts = [x.mean(axis=(1, 2)), x.max(axis=(1, 2))]
        if self.features:
            parts.append(np.zeros((len(x), len(self.features)), np.float32) if features is None else features)
        h = np.concatenate(parts, axis=1)
        if self.context:
            h = np.concatenate([h, np.broadcast_to(h.mean(axis=0), h.shape)], axis=1)
        if self.hidden is not None:
            h = np.maximum(h @ self.hidden[0] + self.hidden[1], 0.0)
        return h @ self.fc_w + self.fc_b

    def probability(self, tiles: np.ndarray, features: np.ndarray | None = None) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-np.clip(self.logits(tiles, features), -40, 40)))

    # ------------------------------------------------------------ file
    def to_doc(self, self_check: list[float]) -> dict[str, Any]:
        return {"format": CNN_FORMAT, "version": CNN_VERSION, "model": "cnn", "tile": [TILE_H, TILE_W],
                "convs": [{"w": w.tolist(), "b": b.tolist()} for w, b in self.convs],
                "fc_w": self.fc_w.tolist(), "fc_b": self.fc_b, "threshold": self.threshold,
                "features": self.features, "feature_mean": self.feature_mean.tolist(),
                "feature_scale": self.feature_scale.tolist(), "context": self.context,
                "hidden": None if self.hidden is None else {"w": self.hidden[0].tolist(), "b": self.hidden[1].tolist()},
                "self_check": {"seed": 0, "shape": list(SELF_CHECK_SHAPE), "logits": self_check},
                "trained_on": self.trained_on, "cross_validation": self.cross_validation}

    @classmethod
    def from_doc(cls, doc: dict[str, Any], source: str = "model") -> "TileCnn":
        if doc.get("format") != CNN_FORMAT or doc.get("version") not in CNN_VERSIONS:
            raise ModelError(f"{source}: not a {CNN_FORMAT} file of version {' or '.join(map(str, CNN_VERSIONS))}")
        if doc.get("tile") != [TILE_H, TILE_W]:
            raise ModelError(f"{source}: made for {doc.get('tile')} tiles, this code uses {[TILE_H, TILE_W]}")
        try:
            convs = [(np.asarray(c["w"], np.float32), np.asarray(c["b"], np.float32)) for c in doc["convs"]]
            model = cls(convs, np.asarray(doc["fc_w"], np.float32), float(doc["fc_b"]),
                        float(doc.get("threshold", 0.5)), dict(doc.get("trained_on", {})),
                        dict(doc.get("cross_validation", {})), list(doc.get("features", [])),
                        np.asarray(doc.get("feature_mean", []), np.float32),
                        np.asarray(doc.get("feature_scale", []), np.float32), bool(doc.get("context", False)))
            hidden = doc.get("hidden")
            if hidden is not None:
                model.hidden = (np.asarray(hidden["w"], np.float32), np.asarray(hidden["b"], np.float32))
            unknown = [n for n in model.features if n not in FEATURE_NAMES]
            if unknown or len(model.feature_mean) != len(model.features) != len(model.feature_scale):
                raise ValueError(f"features {unknown or 'and their constants'} do not fit this code")
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{source}: malformed network: {exc}") from None
        check = doc.get("self_check", {})
        expected = np.asarray(check.get("logits", []), np.float32)
        probe = self_check_input()
        try:
            got = model.logits(probe, self_check_features(len(model.features)))
        except ValueError as exc:
            raise ModelError(f"{source}: layer shapes do not fit: {exc}") from None
        if expected.shape != got.shape or not np.allclose(got, expected, atol=1e-3, rtol=1e-3):
            raise ModelError(f"{source}: the numpy forward pass does not reproduce the training framework's "
                             f"self-check logits ({got[:2]} vs {expected[:2]})")
        return model


def self_check_input() -> np.ndarray:
    """The fixed random input whose logits a model file records."""
    return np.random.default_rng(0).normal(size=SELF_CHECK_SHAPE).astype(np.float32)


def self_check_features(n: int) -> np.ndarray | None:
    """The fixed standardised hand features of the self-check (None for a model without them)."""
    return np.random.default_rng(1).normal(size=(SELF_CHECK_SHAPE[0], n)).astype(np.float32) if n else None


class TileCnnDetector:
    """``detect(image) -> FrameResult`` with the network's P(cumuliform) per tile as ``score``."""

    name = "tile_cnn"

    def __init__(self, settings, model: TileCnn, source: str = "model") -> None:
        self.settings = settings
        self.model = model
        self.source = source
        override = settings.classifier.probability_threshold
        self.threshold = override if override > 0 else model.threshold
        self.smoothing = False

    def reset(self) -> None:
        """Nothing carries over between frames."""

    def detect(self, image: np.ndarray, horizon: Horizon | None = None) -> FrameResult:
        t0 = time.perf_counter()
        bgr, grid, analysed_h = prepare_frame(image, self.settings)
        painted, _, ground_tiles = prepare_sky(bgr, grid, analysed_h, horizon)
        rows = grid.analysed_rows
        excluded = grid.excluded_mask() | ground_tiles
        score = np.zeros(excluded.shape)
        features = None
        if self.model.features:
            zeros = np.zeros((rows, grid.cols))
            raw = tile_features(painted[:analysed_h], grid, zeros, zeros, 4).reshape(rows * grid.cols, -1)
            features = self.model.standardise(raw)
        score[:rows] = self.model.probability(frame_tiles(painted[:analysed_h], grid), features).reshape(rows, grid.cols)
        return probability_result(bgr, grid, score, excluded, self.threshold, t0)
