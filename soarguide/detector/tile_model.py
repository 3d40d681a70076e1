"""The learned tile classifier's model file: a small, versioned JSON document.

A model is a logistic regression over a subset of
``tile_features.FEATURE_NAMES``, in that order (each feature
``log1p(max(x, 0))``, then standardised).  A model without the ``lines``
and ``circles`` features lets the detector skip Canny + Hough altogether.  The file carries
everything needed to judge whether it fits the running code: its format
version, the exact feature list, the Canny/Hough settings its line and
circle counts came from, and the data it was trained on with the
leave-one-video-out figures of the procedure that made it.

Inference is a dot product in numpy; training (``soarguide train``) is the
only place that needs scikit-learn.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soarguide.detector.tile_features import FEATURE_NAMES

MODEL_FORMAT = "soarguide-tile-classifier"
MODEL_VERSION = 1


class ModelError(ValueError):
    """A model file is missing, unreadable or does not fit this code."""


def transform(features: np.ndarray) -> np.ndarray:
    """The fixed feature transform, (..., F) -> (..., F): fractions and counts are heavy-tailed."""
    return np.log1p(np.maximum(features, 0.0))


@dataclass
class TileModel:
    """Logistic regression on standardised, log1p-transformed tile features."""

    features: list[str]       # the model's inputs, a subset of FEATURE_NAMES in its order
    mean: np.ndarray          # (F,) of the transformed training features
    scale: np.ndarray         # (F,) their standard deviations (never 0)
    weights: np.ndarray       # (F,) on the standardised features
    bias: float
    threshold: float = 0.5    # probability above which a tile is cumuliform
    downsample: int = 4       # frame reduction the colour features were computed at
    counts_settings: dict[str, Any] = field(default_factory=dict)   # detector sections the counts came from
    trained_on: dict[str, Any] = field(default_factory=dict)
    cross_validation: dict[str, Any] = field(default_factory=dict)
    columns: np.ndarray = field(init=False, repr=False)   # indices of ``features`` among FEATURE_NAMES

    def __post_init__(self) -> None:
        # Indices of the model's features among FEATURE_NAMES, once (per-frame hot path).
        self.columns = np.array([FEATURE_NAMES.index(name) for name in self.features], dtype=int)

    @property
    def uses_counts(self) -> bool:
        """Whether the model needs the paper's line and circle counts (Canny + Hough)."""
        return "lines" in self.features or "circles" in self.features

    def probability(self, features: np.ndarray) -> np.ndarray:
        """P(cumuliform) for (..., len(FEATURE_NAMES)) raw features, same leading shape."""
        z = (transform(features[..., self.columns]) - self.mean) / self.scale
        logit = z @ self.weights + self.bias
        return 1.0 / (1.0 + np.exp(-np.clip(logit, -60.0, 60.0)))

    def to_json(self) -> dict[str, Any]:
        return {
            "format": MODEL_FORMAT, "version": MODEL_VERSION,
            "model": "logistic_regression", "transform": "log1p",
            "features": self.features,
            "mean": [float(x) for x in self.mean], "scale": [float(x) for x in self.scale],
            "weights": [float(x) for x in self.weights], "bias": float(self.bias),
            "threshold": float(self.threshold), "downsample": int(self.downsample),
            "counts_settings": self.counts_settings,
            "trained_on": self.trained_on, "cross_validation": self.cross_validation,
        }

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        tmp.replace(path)   # never leave a half-written model behind


def _vector(doc: dict[str, Any], key: str, n: int, path: Path) -> np.ndarray:
    value = doc.get(key)
    if not isinstance(value, list) or len(value) != n:
        raise ModelError(f"{path}: '{key}' must be a list of {n} numbers")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelError(f"{path}: '{key}' must be a list of {n} numbers") from None
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{path}: '{key}' holds a non-finite number")
    return arr


def read_model_doc(path: Path) -> dict[str, Any]:
    """A model file's JSON object (either kind of model); a ``ModelError`` naming the file otherwise."""
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ModelError(f"{path}: model file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"{path}: cannot be read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise ModelError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(doc, dict):
        raise ModelError(f"{path}: not a model (a JSON object expected)")
    return doc


def load_model(path: Path) -> TileModel:
    """Read and check a model file; every problem is a ``ModelError`` naming the file."""
    doc = read_model_doc(path)
    if doc.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path}: not a soarguide tile-classifier model (format {MODEL_FORMAT!r} expected)")
    if doc.get("version") != MODEL_VERSION:
        raise ModelError(f"{path}: model version {doc.get('version')!r}, this soarguide reads version {MODEL_VERSION}; "
                         "retrain with 'soarguide train'")
    if doc.get("model") != "logistic_regression" or doc.get("transform") != "log1p":
        raise ModelError(f"{path}: unsupported model {doc.get('model')!r} / transform {doc.get('transform')!r}")
    features = doc.get("features")
    if not isinstance(features, list) or not features:
        raise ModelError(f"{path}: 'features' must be a non-empty list of feature names")
    unknown = [f for f in features if f not in FEATURE_NAMES]
    if unknown or len(set(features)) != len(features) or \
            features != sorted(features, key=FEATURE_NAMES.index):
        raise ModelError(f"{path}: its feature list does not match this soarguide's features "
                         f"({', '.join(map(str, unknown[:3])) or 'order or repeats'}); retrain with 'soarguide train'")
    n = len(features)
    scale = _vector(doc, "scale", n, path)
    if np.any(scale <= 0):
        raise ModelError(f"{path}: 'scale' must be positive")
    bias, threshold = doc.get("bias"), doc.get("threshold", 0.5)
    if not isinstance(bias, (int, float)) or not math.isfinite(bias):
        raise ModelError(f"{path}: 'bias' must be a finite number")
    if not isinstance(threshold, (int, float)) or not 0.0 < threshold < 1.0:
        raise ModelError(f"{path}: 'threshold' must be a probability between 0 and 1")
    downsample = doc.get("downsample", 4)
    if not isinstance(downsample, int) or isinstance(downsample, bool) or not 1 <= downsample <= 16:
        raise ModelError(f"{path}: 'downsample' must be an integer from 1 to 16")
    counts_settings = doc.get("counts_settings", {})
    if not isinstance(counts_settings, dict):
        raise ModelError(f"{path}: 'counts_settings' must be a table")
    return TileModel(features=list(features), mean=_vector(doc, "mean", n, path), scale=scale,
                     weights=_vector(doc, "weights", n, path), bias=float(bias), threshold=float(threshold),
                     downsample=downsample,
                     counts_settings=counts_settings, trained_on=dict(doc.get("trained_on", {})),
                     cross_validation=dict(doc.get("cross_validation", {})))
