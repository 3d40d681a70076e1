"""Automatic calibration with video-grouped cross-validation.

The paper picked its parameters by hand and suggests grid-based optimisation
as future work.  This searches them without fooling itself:

- **expensive** parameters (Canny thresholds, Hough settings) are sampled at
  random; each sample costs one Canny + Hough pass over the data set, cached
  as ``FrameFeatures``;
- **cheap** parameters (the colour test and the decision threshold) are
  swept exhaustively on the cached features: a colour setting is one matrix
  product per frame, a threshold one comparison;
- the score is balanced accuracy; folds are grouped by video (leave one video
  out by default), so frames of one video never sit on both sides.  For each
  fold the whole search is repeated on the training videos only and the
  chosen setting is scored on the held-out video; the pooled held-out
  confusion gives the cross-validated BA reported beside the defaults'.

The configuration written at the end is the one selected on all videos.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from soarguide.evaluation.datasets import TileDataset
from soarguide.evaluation.evaluate import TileTable, build_table
from soarguide.evaluation.features import FrameFeatures, extract_many
from soarguide.evaluation.metrics import Confusion
from soarguide.settings import DetectorSettings, render_toml

MIN_CHANNELS = (0.0, 40.0, 60.0, 80.0, 100.0, 120.0, 140.0)
RED_BLUE_RATIOS = (0.0, 0.5, 0.6, 0.7, 0.8, 0.9)
THRESHOLDS = np.round(np.concatenate([np.arange(0, 10, 0.25), np.arange(10, 40, 1.0), np.arange(40, 121, 5.0)]), 3)


def grouped_folds(groups: np.ndarray, n_folds: int = 0) -> list[tuple[str, np.ndarray]]:
    """Test masks of video-grouped folds: leave-one-group-out when n_folds is 0.

    With n_folds > 0, groups are dealt to folds largest first (balanced sizes).
    No group is ever split between folds.
    """
    names, counts = np.unique(groups, return_counts=True)
    if n_folds <= 0 or n_folds >= len(names):
        return [(str(n), groups == n) for n in names]
    loads = np.zeros(n_folds)
    members: list[list[str]] = [[] for _ in range(n_folds)]
    for i in np.argsort(-counts, kind="stable"):
        k = int(np.argmin(loads))
        members[k].append(str(names[i]))
        loads[k] += counts[i]
    return [("+".join(m), np.isin(groups, m)) for m in members]


def sample_geometry(rng: np.random.Generator, base: DetectorSettings) -> DetectorSettings:
    """A random Canny/Hough setting from the search space."""
    lower = float(rng.choice([30, 50, 70, 90, 110, 130, 150, 180, 220]))
    upper = float(round(lower * rng.choice([1.5, 2.0, 2.5, 3.0])))
    canny = dataclasses.replace(base.canny, lower=lower, upper=upper)
    circles = dataclasses.replace(base.circles, dp=float(rng.choice([3, 4, 5, 6, 7, 8])),
                                  param2=float(rng.choice([10, 15, 20, 25, 30])),
                                  min_dist=float(rng.choice([8, 12, 16, 24])))
    lines = dataclasses.replace(base.lines, threshold=int(rng.choice([5, 10, 15, 20])),
                                min_line_length=float(rng.choice([5, 10, 15, 20])),
                                max_line_gap=float(rng.choice([5, 10, 15, 20])))
    return dataclasses.replace(base, canny=canny, circles=circles, lines=lines)


def best_threshold(score: np.ndarray, label: np.ndarray) -> tuple[float, float]:
    """(threshold, BA) maximising balanced accuracy over the candidate thresholds."""
    pred = score[None, :] > THRESHOLDS[:, None]
    p = max(int(label.sum()), 1)
    n = max(int((~label).sum()), 1)
    tpr = (pred & label[None, :]).sum(1) / p
    tnr = (~pred & ~label[None, :]).sum(1) / n
    ba = (tpr + tnr) / 2
    i = int(np.argmax(ba))
    return float(THRESHOLDS[i]), float(ba[i])


@dataclass
class Candidate:
    settings: DetectorSettings   # geometry + colour; decision threshold chosen per fold
    score: np.ndarray            # (T,) lines + circles per labelled tile


@dataclass
class CalibrationResult:
    best: DetectorSettings
    cv_default: Confusion
    cv_best: Confusion
    fold_ba_default: dict[str, float | None]
    fold_ba_best: dict[str, float | None]
    fold_confusion_best: dict[str, Confusion]
    fold_choice: dict[str, dict[str, float]]
    train_ba_best: float
    evaluated: int

    def summary(self) -> dict[str, Any]:
        def spread(d: dict[str, float | None]) -> dict[str, float | None]:
            vals = [v for v in d.values() if v is not None]
            return {"min": round(min(vals), 4) if vals else None, "max": round(max(vals), 4) if vals else None}
        return {
            "cv_ba_default": None if self.cv_default.ba is None else round(self.cv_default.ba, 4),
            "cv_ba_calibrated": None if self.cv_best.ba is None else round(self.cv_best.ba, 4),
            "fold_ba_default": {k: None if v is None else round(v, 4) for k, v in self.fold_ba_default.items()},
            "fold_ba_calibrated": {k: None if v is None else round(v, 4) for k, v in self.fold_ba_best.items()},
            "fold_spread_default": spread(self.fold_ba_default),
            "fold_spread_calibrated": spread(self.fold_ba_best),
            "fit_ba_all_videos": round(self.train_ba_best, 4),
            "geometries_evaluated": self.evaluated,
        }


def candidates_for(ds: TileDataset, geometry: DetectorSettings, workers: int | None,
                   progress: Callable[[int], None] | None) -> tuple[list[Candidate], TileTable, list[FrameFeatures]]:
    """All colour-test variants of one geometry, from one cached feature pass (returned too)."""
    features = extract_many([f.path for f in ds.frames], geometry, workers, progress)
    out = []
    table = None
    for mc, ratio in itertools.product(MIN_CHANNELS, RED_BLUE_RATIOS):
        colour = dataclasses.replace(geometry.colour, min_channel=mc, min_red_blue_ratio=ratio)
        s = dataclasses.replace(geometry, colour=colour)
        table = build_table(ds, features, s)
        out.append(Candidate(s, table.weighted_score(s.decision.line_weight, s.decision.circle_weight)))
    assert table is not None
    return out, table, features


def _select(cands: list[Candidate], label: np.ndarray, train: np.ndarray) -> tuple[Candidate, float, float]:
    best: tuple[Candidate, float, float] | None = None
    for c in cands:
        thr, ba = best_threshold(c.score[train], label[train])
        if best is None or ba > best[2] + 1e-12:
            best = (c, thr, ba)
    assert best is not None
    return best


def frame_cost_ms(ds: TileDataset, geometry: DetectorSettings, frames: int = 12) -> float:
    """Median single-threaded Canny + Hough time of ``geometry`` on a few of the data set's frames."""
    import time

    import cv2

    from soarguide.detector.canny_hough import find_primitives, prepare_frame
    from soarguide.sources import read_image

    cv2.setNumThreads(1)
    times = []
    step = max(1, len(ds.frames) // frames)
    for f in ds.frames[::step][:frames]:
        img = read_image(f.path)
        if img is None:
            continue
        bgr, _, analysed = prepare_frame(img, geometry)
        t0 = time.perf_counter()
        find_primitives(bgr, analysed, geometry)
        times.append((time.perf_counter() - t0) * 1000.0)
    return float(np.median(times)) if times else 0.0


def calibrate(ds: TileDataset, start: DetectorSettings, budget: int = 20, seed: int = 0, n_folds: int = 0,
              workers: int | None = None, progress: Callable[[int], None] | None = None,
              max_cost_ratio: float = 0.0) -> CalibrationResult:
    """Search ``budget`` geometries (the first is ``start``) and cross-validate the search.

    ``max_cost_ratio`` > 0 drops geometries whose Canny + Hough time exceeds
    that multiple of the starting configuration's, measured side by side on
    the same frames (a ratio, so a busy machine does not move the bound).
    Calibration tunes the paper's method, so the result always selects it
    (``method = "canny_hough"``) whatever ``start`` names.
    """
    start = dataclasses.replace(start, method="canny_hough")
    rng = np.random.default_rng(seed)
    geometries = [start] + [sample_geometry(rng, start) for _ in range(max(0, budget - 1))]
    if max_cost_ratio > 0:
        base = frame_cost_ms(ds, start)
        geometries = [start] + [g for g in geometries[1:] if frame_cost_ms(ds, g) <= max_cost_ratio * base]
    cands: list[Candidate] = []
    table = None
    start_features: list[FrameFeatures] = []
    for geo in geometries:
        c, table, features = candidates_for(ds, geo, workers, progress)
        cands.extend(c)
        if geo is start:
            start_features = features
    assert table is not None
    label = table.label
    folds = grouped_folds(table.video, n_folds)
    # The start configuration as given (its own colour test and threshold): no tuning,
    # scored from the feature pass its geometry already had.
    start_table = build_table(ds, start_features, start)
    start_pred = start_table.weighted_score(start.decision.line_weight, start.decision.circle_weight) > start.decision.threshold
    cv_default, cv_best = Confusion(), Confusion()
    fold_default: dict[str, float | None] = {}
    fold_best: dict[str, float | None] = {}
    fold_conf: dict[str, Confusion] = {}
    fold_choice: dict[str, dict[str, float]] = {}
    for name, test in folds:
        train = ~test
        cd = Confusion.from_arrays(label[test], start_pred[test])
        cand, thr, _ = _select(cands, label, train)
        cb = Confusion.from_arrays(label[test], cand.score[test] > thr)
        cv_default, cv_best = cv_default + cd, cv_best + cb
        fold_default[name], fold_best[name] = cd.ba, cb.ba
        fold_conf[name] = cb
        fold_choice[name] = {"threshold": thr, "min_channel": cand.settings.colour.min_channel,
                             "min_red_blue_ratio": cand.settings.colour.min_red_blue_ratio,
                             "canny_lower": cand.settings.canny.lower, "canny_upper": cand.settings.canny.upper}
    cand, thr, ba = _select(cands, label, np.ones(len(label), bool))
    best = dataclasses.replace(cand.settings, decision=dataclasses.replace(cand.settings.decision, threshold=thr))
    return CalibrationResult(best, cv_default, cv_best, fold_default, fold_best, fold_conf, fold_choice, ba,
                             len(geometries))


def detector_toml(settings: DetectorSettings, header: list[str]) -> str:
    """The calibrated detector settings as a TOML file that ``--config`` accepts."""
    return "\n".join(f"# {h}" for h in header) + "\n\n" + render_toml(settings, "detector.").rstrip() + "\n"
