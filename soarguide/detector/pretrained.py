"""The pretrained-feature detector: EfficientNet-Lite0 features pooled per tile, one logistic head.

Per frame: the analysed part (the grid's analysed rows), with the ground painted out where the camera's pose
puts it (``sky`` mask), goes once through the backbone (``backbone.py``); each tile's descriptor is its
sky-weighted average of the feature map; the head sees each tile's descriptor beside the mean descriptor of
the frame (*context*: the same bright tile means something else under overcast than against blue sky) and
gives P(cumuliform).  A tile with no sky is excluded.  Training: ``evaluation/backbone_train.py``.

The model file (``pretrained-lite0.json``) names its backbone file and its SHA-256, and carries a self-check:
the scores of a fixed synthetic frame that the training run computed, which the runtime here must reproduce,
or the file is refused (and the app falls back to the paper's method with the reason).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soarguide.detector.backbone import Backbone, input_tensor, sky_share_of_cells, tile_pool_weights
from soarguide.detector.canny_hough import FrameResult, prepare_frame
from soarguide.detector.grid import Grid
from soarguide.detector.horizon import Horizon, paint_ground, prepare_sky
from soarguide.detector.tile_features import FEATURE_NAMES, tile_features
from soarguide.detector.tile_classifier import probability_result
from soarguide.detector.tile_model import ModelError

FORMAT = "soarguide-pretrained-head"
VERSION = 1
PARTS = ("tile", "context", "relative", "zscore")     # what a head may see of a tile (see ``design``)
# The tile classifier's colour and boundary features (no Canny + Hough counts), which a head may take beside
# the backbone's descriptor (``hand_descriptors``).
HAND_FEATURES = tuple(n for n in FEATURE_NAMES if n not in ("lines", "circles"))
_HAND_INDEX = [FEATURE_NAMES.index(n) for n in HAND_FEATURES]


def hand_descriptors(analysed_bgr: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(rows * cols, len(HAND_FEATURES)) float32: the tile classifier's features of each tile of the analysed
    part, signed log1p (their scales span decades)."""
    h, w = analysed_bgr.shape[:2]
    grid = Grid(w, int(round(h * (rows + 1) / rows)), rows + 1, cols, 1)     # the analysed rows of a 1-row-more grid
    zeros = np.zeros((rows, cols))
    f = tile_features(analysed_bgr, grid, zeros, zeros, 4).reshape(rows * cols, -1)[:, _HAND_INDEX]
    return (np.sign(f) * np.log1p(np.abs(f))).astype(np.float32)


def descriptors(backbone: Backbone, analysed_bgr: np.ndarray, rows: int, cols: int,
                sky: np.ndarray | None = None, hand: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """((rows * cols, C) float32 tile descriptors, (rows * cols,) share of sky per tile) of the analysed part
    of a frame ((H, W, 3) uint8 BGR) and its sky mask ((H, W) bool, None: all sky); with ``hand`` the
    hand features of the frame with its ground painted out follow the backbone's channels."""
    painted = paint_ground(analysed_bgr, sky)
    tensor = input_tensor(painted)
    fmap = backbone.features(tensor)                                     # (C, Hf, Wf)
    cells = sky_share_of_cells(tensor.shape[2:], sky)
    weights = tile_pool_weights(rows, cols, cells)
    sky_share = tile_pool_weights(rows, cols, np.ones_like(cells)) @ cells.ravel()
    desc = (weights @ fmap.reshape(fmap.shape[0], -1).T).astype(np.float32)
    if hand:
        desc = np.concatenate([desc, hand_descriptors(painted, rows, cols)], axis=1)
    return desc, sky_share


def design(desc: np.ndarray, parts: tuple[str, ...], usable: np.ndarray | None = None) -> np.ndarray:
    """(T, C * len(parts)) head input from one frame's (T, C) descriptors: ``tile`` as is, ``context`` the mean
    of the frame's usable tiles, ``relative`` the tile minus that mean, ``zscore`` that divided by the spread
    over the frame's usable tiles (a frame-level normalisation, as a camera's exposure would need)."""
    usable = np.ones(len(desc), bool) if usable is None else usable
    ref = desc[usable] if usable.any() else desc
    mean = ref.mean(axis=0)
    out = {"tile": lambda: desc, "context": lambda: np.broadcast_to(mean, desc.shape), "relative": lambda: desc - mean,
           "zscore": lambda: (desc - mean) / (ref.std(axis=0) + 0.1)}
    return np.concatenate([out[p]() for p in parts], axis=1)


@dataclass
class PretrainedHead:
    parts: tuple[str, ...]
    mean: np.ndarray           # (D,) standardisation
    scale: np.ndarray          # (D,)
    w: np.ndarray              # (D,)
    b: float
    threshold: float
    backbone: str              # file name beside the model file
    backbone_sha256: str
    trained_on: dict[str, Any] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    hidden_w: np.ndarray | None = None     # (D, H) an optional ReLU hidden layer before the output
    hidden_b: np.ndarray | None = None     # (H,)
    hand: bool = False                     # the hand features follow the backbone's channels (HAND_FEATURES)

    def logits(self, x: np.ndarray) -> np.ndarray:
        h = (x - self.mean) / self.scale
        if self.hidden_w is not None:
            h = np.maximum(h @ self.hidden_w + self.hidden_b, 0.0)
        return h @ self.w + self.b

    def probability(self, x: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-np.clip(self.logits(x), -40, 40)))

    def to_doc(self, self_check: list[float]) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION, "parts": list(self.parts), "mean": self.mean.tolist(),
                "scale": self.scale.tolist(), "w": self.w.tolist(), "b": self.b, "threshold": self.threshold,
                "backbone": self.backbone, "backbone_sha256": self.backbone_sha256,
                "hidden": None if self.hidden_w is None else {"w": self.hidden_w.tolist(), "b": self.hidden_b.tolist()},
                "hand_features": list(HAND_FEATURES) if self.hand else [],
                "self_check": {"frame": "self_check_frame()", "probabilities": self_check},
                "trained_on": self.trained_on, "figures": self.figures}

    @classmethod
    def from_doc(cls, doc: dict[str, Any], source: str) -> "PretrainedHead":
        if doc.get("format") != FORMAT or doc.get("version") != VERSION:
            raise ModelError(f"{source}: not a {FORMAT} file of version {VERSION}")
        try:
            head = cls(tuple(doc["parts"]), np.asarray(doc["mean"], np.float32), np.asarray(doc["scale"], np.float32),
                       np.asarray(doc["w"], np.float32), float(doc["b"]), float(doc["threshold"]),
                       str(doc["backbone"]), str(doc["backbone_sha256"]), dict(doc.get("trained_on", {})),
                       dict(doc.get("figures", {})))
            hand = list(doc.get("hand_features", []))
            if hand and hand != list(HAND_FEATURES):
                raise ValueError(f"hand features {hand} are not this code's {list(HAND_FEATURES)}")
            head.hand = bool(hand)
            hidden = doc.get("hidden")
            if hidden is not None:
                head.hidden_w = np.asarray(hidden["w"], np.float32)
                head.hidden_b = np.asarray(hidden["b"], np.float32)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{source}: malformed head: {exc}") from None
        inputs = len(head.w) if head.hidden_w is None else head.hidden_w.shape[0]
        outputs = len(head.w) if head.hidden_w is None else head.hidden_w.shape[1]
        if any(p not in PARTS for p in head.parts) or not (len(head.mean) == len(head.scale) == inputs) \
                or outputs != len(head.w):
            raise ModelError(f"{source}: head parts or sizes do not fit this code")
        return head


def self_check_frame() -> np.ndarray:
    """A fixed synthetic 1024 x 576 frame (smooth colour noise) whose tile probabilities a model file records."""
    rng = np.random.default_rng(0)
    small = rng.integers(0, 256, (9, 16, 3)).astype(np.uint8)
    import cv2
    return cv2.resize(small, (1024, 576), interpolation=cv2.INTER_CUBIC)


@dataclass
class PretrainedModel:
    head: PretrainedHead
    backbone: Backbone

    @property
    def trained_on(self) -> dict[str, Any]:
        """The head's provenance (what it was fitted on, its frozen videos), as the other models give it."""
        return self.head.trained_on


def load_pretrained(path: Path, read_doc) -> PretrainedModel:
    """The head file and its backbone, checked: the backbone's digest, and the self-check probabilities
    reproduced by this runtime (within 0.01)."""
    doc = read_doc(path)
    head = PretrainedHead.from_doc(doc, str(path))
    backbone = Backbone(path.parent / head.backbone, head.backbone_sha256)
    model = PretrainedModel(head, backbone)
    expected = np.asarray(doc.get("self_check", {}).get("probabilities", []), np.float32)
    got = frame_probabilities(model, self_check_frame(), rows=3, cols=4)[0].ravel()
    if expected.shape != got.shape or not np.allclose(got, expected, atol=0.01):
        raise ModelError(f"{path}: {backbone.runtime} does not reproduce the training run's self-check scores "
                         f"({np.round(got[:3], 3).tolist()} vs {np.round(expected[:3], 3).tolist()})")
    return model


def frame_probabilities(model: PretrainedModel, frame: np.ndarray, rows: int, cols: int,
                        sky: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """((rows, cols) P(cumuliform), (rows, cols) sky share) of the analysed part of a frame (the top ``rows``
    grid rows are taken to be the whole of ``frame`` here)."""
    desc, share = descriptors(model.backbone, frame, rows, cols, sky, hand=model.head.hand)
    usable = share > 0
    p = model.head.probability(design(desc, model.head.parts, usable))
    return np.where(usable, p, 0.0).reshape(rows, cols), share.reshape(rows, cols)


class PretrainedDetector:
    """``detect(image, horizon=None) -> FrameResult`` with the head's P(cumuliform) per tile as ``score``."""

    name = "pretrained"

    def __init__(self, settings, model: PretrainedModel, source: str = "model") -> None:
        self.settings = settings
        self.model = model
        self.source = source
        override = settings.classifier.probability_threshold
        self.threshold = override if override > 0 else model.head.threshold
        self.smoothing = False

    def reset(self) -> None:
        """Nothing carries over between frames."""

    def detect(self, image: np.ndarray, horizon: Horizon | None = None) -> FrameResult:
        """P(cumuliform) per tile of ``image`` (BGR uint8, any size); with the camera's ``horizon`` at capture
        time, only the sky is analysed (horizon.py)."""
        t0 = time.perf_counter()
        bgr, grid, analysed_h = prepare_frame(image, self.settings)
        rows = grid.analysed_rows
        _, sky, ground_tiles = prepare_sky(bgr, grid, analysed_h, horizon, paint=False)   # descriptors paints
        excluded = grid.excluded_mask() | ground_tiles
        score = np.zeros(excluded.shape)
        p, _ = frame_probabilities(self.model, bgr[:analysed_h], rows, grid.cols, sky)
        score[:rows] = p
        return probability_result(bgr, grid, score, excluded, self.threshold, t0)
