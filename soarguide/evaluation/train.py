"""Training and leave-one-video-out validation of the tile classifier.

``collect`` reduces each labelled frame once to the paper's colour-tested
counts and the tile features (``detector/tile_features.py``), with the very
functions the running detector uses, so what is trained is what flies.
``cross_validate`` fits the whole procedure on all videos but one and
scores the one left out, for every video: the figure that counts, because
the aircraft always flies under a sky it was not trained on.  ``train``
fits on everything and writes that figure into the model file.

scikit-learn is needed here only (``pip install 'soarguide[train]'``);
the aircraft runs the model with numpy.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from soarguide.detector.canny_hough import prepare_frame
from soarguide.detector.tile_classifier import counts_settings_of
from soarguide.detector.tile_features import FEATURE_NAMES, tile_features
from soarguide.detector.tile_model import TileModel, transform
from soarguide.evaluation.calibrate import grouped_folds
from soarguide.evaluation.datasets import DatasetError, TileDataset
from soarguide.evaluation.evaluate import TileTable, build_table
from soarguide.evaluation.features import FrameFeatures, extract_features
from soarguide.evaluation.metrics import Confusion
from soarguide.parallel import parallel_map
from soarguide.settings import DetectorSettings
from soarguide.sources import read_image

COLOUR_FEATURES: tuple[str, ...] = tuple(n for n in FEATURE_NAMES if n not in ("lines", "circles"))
DEFAULT_C = 0.03   # inverse L2 strength when not chosen by the data; 0.02 to 0.05 measured alike (docs/evaluation.md)
C_GRID: tuple[float, ...] = (0.01, 0.02, 0.03, 0.05, 0.1, 0.3)   # what select_c chooses among
SPLIT_VOTE_WEIGHT = 1.0 / 3.0   # weight of a tile the labellers split on; unanimous tiles weigh 1


class TrainingUnavailable(RuntimeError):
    """scikit-learn is not installed."""


def _sklearn() -> tuple[Any, Any]:
    try:
        from sklearn.linear_model import LogisticRegression
        from sklearn.preprocessing import StandardScaler
    except ImportError:
        raise TrainingUnavailable("training needs scikit-learn: pip install 'soarguide[train]'") from None
    return LogisticRegression, StandardScaler


def frame_tile_arrays(path: Path, settings: DetectorSettings, downsample: int) -> tuple[FrameFeatures, np.ndarray]:
    """One frame's cached primitive features and its (rows, cols, F) tile features (empty on error)."""
    image = read_image(path)
    feat = extract_features(path, settings, image)
    g = settings.grid
    empty = np.zeros((g.rows, g.cols, len(FEATURE_NAMES)))
    if feat.error:
        return feat, empty
    bgr, grid, analysed_h = prepare_frame(image, settings)
    lines, circles = feat.counts(settings.colour)
    rows = grid.analysed_rows
    out = empty.copy()
    out[:rows] = tile_features(bgr[:analysed_h], grid, lines[:rows], circles[:rows], downsample)
    return feat, out


def _frame_job(args: tuple[Path, DetectorSettings, int]) -> tuple[FrameFeatures, np.ndarray]:
    return frame_tile_arrays(*args)


def collect(ds: TileDataset, settings: DetectorSettings, downsample: int = 4, workers: int | None = None,
            progress: Callable[[int], None] | None = None) -> TileTable:
    """The labelled tiles with counts and ``features`` (T, F), frames in a process pool."""
    jobs = [(f.path, settings, downsample) for f in ds.frames]
    results = parallel_map(_frame_job, jobs, workers, progress)
    return build_table(ds, [r[0] for r in results], settings, tile_arrays=[r[1] for r in results])


def agreement_weights(votes: np.ndarray, labellers: int | None = None) -> np.ndarray:
    """(T,) sample weights: 1 where every labeller agreed (or votes are unknown, -1), else SPLIT_VOTE_WEIGHT.

    ``labellers`` defaults to the largest vote count in ``votes`` (3 in the
    shared data).

    The labels are softest on exactly the dark and backlit skies that are
    hardest; letting split tiles pull the boundary a third as hard as
    unanimous ones raised the worst held-out video from 0.69-0.77 to
    0.76-0.80 at unchanged pooled BA (docs/evaluation.md).
    """
    votes = np.asarray(votes)
    if labellers is None:
        labellers = int(votes.max()) if votes.size else 0
    unanimous = (votes <= 0) | (votes >= labellers)
    return np.where(unanimous, 1.0, SPLIT_VOTE_WEIGHT)


def fit(features: np.ndarray, label: np.ndarray, c: float = DEFAULT_C,
        sample_weight: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(mean, scale, weights, bias) of a class-balanced L2 logistic regression on transformed features.

    Class-balanced, because the score that counts is balanced accuracy and
    the labelled skies hold about three cumuliform tiles for every other.
    """
    if len(np.unique(label)) < 2:
        raise DatasetError("training needs both cumuliform and non-cumuliform tiles")
    LogisticRegression, StandardScaler = _sklearn()
    z = transform(features)
    scaler = StandardScaler().fit(z)
    scale = np.where(scaler.scale_ > 0, scaler.scale_, 1.0)
    model = LogisticRegression(C=c, class_weight="balanced", max_iter=5000)
    model.fit((z - scaler.mean_) / scale, label.astype(int), sample_weight=sample_weight)
    return scaler.mean_.copy(), scale, model.coef_[0].copy(), float(model.intercept_[0])


def columns_of(names: Sequence[str]) -> np.ndarray:
    """Indices of ``names`` among FEATURE_NAMES; unknown names are a ValueError naming them."""
    unknown = [n for n in names if n not in FEATURE_NAMES]
    if unknown:
        raise ValueError(f"unknown tile features: {', '.join(unknown)}")
    return np.array(sorted(FEATURE_NAMES.index(n) for n in names), dtype=int)


def predict(params: tuple[np.ndarray, np.ndarray, np.ndarray, float], features: np.ndarray,
            names: Sequence[str] = FEATURE_NAMES) -> np.ndarray:
    """P(cumuliform) of (T, len(FEATURE_NAMES)) ``features`` under a model fitted on the ``names`` columns."""
    mean, scale, weights, bias = params
    ordered = [FEATURE_NAMES[i] for i in columns_of(names)]
    return TileModel(ordered, mean, scale, weights, bias).probability(features)


@dataclass
class CrossValidation:
    pooled: Confusion
    videos: dict[str, Confusion]
    probability: np.ndarray     # (T,) each tile's held-out P(cumuliform)
    fold_c: dict[str, float]    # the regularisation each fold used (chosen on its training videos when nested)

    def summary(self) -> dict[str, Any]:
        worst = min(((c.ba, v) for v, c in self.videos.items() if c.ba is not None), default=(None, None))
        return {"protocol": "leave-one-video-out", "pooled": self.pooled.to_dict(),
                "worst_video": {"video": worst[1], "ba": None if worst[0] is None else round(worst[0], 4)},
                "videos": {v: c.to_dict() for v, c in self.videos.items()},
                "regularisation_c": self.fold_c}


def _held_out(features: np.ndarray, label: np.ndarray, video: np.ndarray, weight: np.ndarray,
              c: float | None, names: Sequence[str], n_folds: int = 0
              ) -> tuple[np.ndarray, list[tuple[str, np.ndarray]], dict[str, float]]:
    """Held-out probabilities of every tile, the folds, and each fold's C (None: chosen inside the fold)."""
    cols = columns_of(names)
    prob = np.zeros(len(label))
    folds = grouped_folds(video, n_folds)
    fold_c: dict[str, float] = {}
    for name, test in folds:
        train_ = ~test
        fold_c[name] = c if c is not None else select_c(features[train_], label[train_], video[train_],
                                                          weight[train_], names)
        params = fit(features[train_][:, cols], label[train_], fold_c[name], weight[train_])
        prob[test] = predict(params, features[test], names)
    return prob, folds, fold_c


def select_c(features: np.ndarray, label: np.ndarray, video: np.ndarray, weight: np.ndarray,
             names: Sequence[str] = FEATURE_NAMES, grid: Sequence[float] = C_GRID) -> float:
    """The C of ``grid`` with the best leave-one-video-out BA on these videos (ties: nearest DEFAULT_C).

    Used inside each outer fold, so the held-out video never takes part in
    choosing its own model's regularisation.  Falls back to DEFAULT_C when
    the videos are too few to split (fewer than 3, or a split lacks a class).
    """
    if len(set(video.tolist())) < 3:
        return DEFAULT_C
    scores: dict[float, float] = {}
    for c in grid:
        try:
            prob, _, _ = _held_out(features, label, video, weight, c, names)
        except DatasetError:
            return DEFAULT_C
        ba = Confusion.from_arrays(label, prob > 0.5).ba
        if ba is not None:
            scores[c] = ba
    if not scores:
        return DEFAULT_C
    return max(scores, key=lambda c: (round(scores[c], 6), -abs(math.log(c / DEFAULT_C))))


def cross_validate(table: TileTable, c: float | None = None, threshold: float = 0.5, n_folds: int = 0,
                   features: Sequence[str] = FEATURE_NAMES) -> CrossValidation:
    """Fit on all videos but one, score that one, for every video (or ``n_folds`` video-grouped folds).

    ``c``: the logistic regression's inverse regularisation; None (the
    default) chooses it inside each fold by leave-one-video-out on that
    fold's training videos (nested, so the figure is held out all the way).
    ``features``: the model's inputs (a subset of FEATURE_NAMES).
    """
    if table.features is None:
        raise ValueError("cross_validate: the table has no features (use collect)")
    if len(set(table.video.tolist())) < 2:
        raise DatasetError("leave-one-video-out needs at least two videos")
    weight = agreement_weights(table.votes)
    prob, folds, fold_c = _held_out(table.features, table.label, table.video, weight, c, features, n_folds)
    videos = {name: Confusion.from_arrays(table.label[test], prob[test] > threshold) for name, test in folds}
    return CrossValidation(Confusion.from_arrays(table.label, prob > threshold), videos, prob, fold_c)


def _file_digest(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except OSError:
        return None


def train(ds: TileDataset, table: TileTable, settings: DetectorSettings, dataset: str, c: float | None = None,
          downsample: int = 4, cv: CrossValidation | None = None,
          features: Sequence[str] = FEATURE_NAMES) -> TileModel:
    """The model fitted on every labelled tile, with its provenance and held-out figures.

    ``c`` None: chosen by leave-one-video-out over C_GRID on all videos
    (and, for the held-out figures, inside every fold).
    """
    cv = cv or cross_validate(table, c, features=features)
    cols = columns_of(features)
    weight = agreement_weights(table.votes)
    chosen = c if c is not None else select_c(table.features, table.label, table.video, weight, features)
    mean, scale, weights, bias = fit(table.features[:, cols], table.label, chosen, weight)
    videos = sorted(set(table.video.tolist()))
    return TileModel(
        features=[FEATURE_NAMES[i] for i in cols], mean=mean, scale=scale, weights=weights, bias=bias, threshold=0.5,
        downsample=downsample, counts_settings=counts_settings_of(settings),
        trained_on={"dataset": dataset, "frames": len(ds.frames), "tiles": int(len(table.label)),
                    "cumuliform_tiles": int(table.label.sum()), "videos": videos,
                    "labels_sha256_16": _file_digest(Path(ds.root) / "labels.csv"),
                    "regularisation_c": chosen,
                    "regularisation": "fixed" if c is not None else
                    f"chosen by leave-one-video-out among {list(C_GRID)}",
                    "split_vote_weight": round(SPLIT_VOTE_WEIGHT, 4),
                    "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")},
        cross_validation=cv.summary())
