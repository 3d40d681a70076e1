"""The learned tile classifier: the paper's counts plus cloud-sky boundary features.

One pass per frame: the paper's Canny + Hough pass (with the settings the
model was trained on) gives colour-tested line and circle counts per tile
(skipped for a colour-only model, such as the default one);
``tile_features`` adds the cheap colour features; the model's logistic
regression turns them into P(cumuliform) per tile, which is the ``score``,
and a tile is cumuliform above the model's probability threshold.  For
the sky map the probability is rescaled to primitive-equivalents
(``evidence``): the model's threshold maps to the paper's 7, so
``ranking.min_evidence`` keeps its meaning.

Each frame is judged on its own (the model was trained on single frames);
temporal fusion happens in the sky map, whose blend and half-life already
smooth sightings over time.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from soarguide.detector.canny_hough import FrameResult, Primitives, find_primitives, prepare_frame
from soarguide.detector.tile_features import tile_features
from soarguide.detector.tile_model import ModelError, TileModel
from soarguide.settings import ConfigError, DetectorSettings, build
from soarguide.detector.horizon import Horizon, prepare_sky

# Sky-map evidence of a tile exactly at the probability threshold, in
# primitives: the paper's count threshold (Table 2-4 method, "> 7"), which is
# also ranking.min_evidence's default, so the ranking keeps one unit whichever
# detector runs (and whatever detector.decision.threshold the paper's method
# is given).
EVIDENCE_AT_THRESHOLD = 7.0

NO_PRIMITIVES = Primitives(np.zeros((0, 4), np.float32), np.zeros((0, 3), np.float32),
                           np.zeros(0, bool), np.zeros(0, bool))



def probability_result(bgr: np.ndarray, grid, score: np.ndarray, excluded: np.ndarray, threshold: float,
                       t0: float) -> FrameResult:
    """The FrameResult of a detector whose ``score`` is P(cumuliform) per tile ((rows, cols)) and that runs no
    Canny + Hough (the tile CNN, the pretrained-feature detector): excluded tiles score 0, evidence scales so
    the threshold means ``EVIDENCE_AT_THRESHOLD`` primitives."""
    score = np.where(excluded, 0.0, score)
    zeros = np.zeros_like(score)
    return FrameResult(width=grid.width, height=grid.height, grid=grid, raw_lines=zeros, raw_circles=zeros,
                       lines=zeros, circles=zeros, score=score, cumuliform=(score > threshold) & ~excluded,
                       excluded=excluded, primitives=NO_PRIMITIVES, image=bgr,
                       elapsed_ms=(time.perf_counter() - t0) * 1000.0,
                       evidence=score / threshold * EVIDENCE_AT_THRESHOLD, score_kind="probability",
                       counts_used=False)


# Sections of DetectorSettings that shape the count features; the model
# stores them so a config edit cannot silently change what it was trained on.
COUNT_SECTIONS = ("preprocess", "canny", "circles", "lines", "colour")


def counts_settings_of(settings: DetectorSettings) -> dict[str, Any]:
    """The count-shaping sections of ``settings`` as plain data, for the model file."""
    return {name: dataclasses.asdict(getattr(settings, name)) for name in COUNT_SECTIONS}


def with_counts_settings(settings: DetectorSettings, counts: dict[str, Any], source: str) -> DetectorSettings:
    """``settings`` with the model's count-shaping sections put back."""
    unknown = set(counts) - set(COUNT_SECTIONS)
    if unknown:
        raise ModelError(f"{source}: unknown counts_settings sections {sorted(unknown)}")
    try:
        sections = {name: build(type(getattr(settings, name)), counts[name], f"counts_settings.{name}.")
                    for name in counts}
        return dataclasses.replace(settings, **sections)
    except ConfigError as exc:
        raise ModelError(f"{source}: {exc}") from None


class TileClassifierDetector:
    """Per-frame learned detector; same interface as ``CannyHoughDetector``."""

    name = "tile_classifier"

    def __init__(self, settings: DetectorSettings, model: TileModel, source: str = "model") -> None:
        self.settings = settings
        self.model = model
        self.source = source      # the model file, for messages
        self.counts_settings = with_counts_settings(settings, model.counts_settings, source)
        override = settings.classifier.probability_threshold
        self.threshold = override if override > 0 else model.threshold
        self.smoothing = False   # see the module docstring

    def reset(self) -> None:
        """Nothing carries over between frames."""

    def detect(self, image: np.ndarray, horizon: Horizon | None = None) -> FrameResult:
        """Detect cumuliform quadrants in ``image`` (BGR uint8, any size; see frames.py); with the camera's
        ``horizon`` at capture time, only the sky is analysed (horizon.py)."""
        t0 = time.perf_counter()
        s = self.counts_settings
        bgr, grid, analysed_h = prepare_frame(image, s)
        painted, sky, ground_tiles = prepare_sky(bgr, grid, analysed_h, horizon)
        # A colour-only model needs no Canny + Hough: about five times faster.
        prims = find_primitives(painted, analysed_h, s, sky) if self.model.uses_counts else NO_PRIMITIVES
        excluded = grid.excluded_mask() | ground_tiles
        lines = grid.attribute_lines(prims.lines[prims.lines_cloud])
        circles = grid.attribute_circles(prims.circles[prims.circles_cloud])
        lines[excluded] = 0.0
        circles[excluded] = 0.0
        rows = grid.analysed_rows
        feats = tile_features(painted[:analysed_h], grid, lines[:rows], circles[:rows], self.model.downsample)
        score = np.zeros_like(lines)
        score[:rows] = self.model.probability(feats)
        score[excluded] = 0.0
        cumuliform = (score > self.threshold) & ~excluded
        evidence = score / self.threshold * EVIDENCE_AT_THRESHOLD
        return FrameResult(width=grid.width, height=grid.height, grid=grid, raw_lines=lines,
                           raw_circles=circles, lines=lines, circles=circles, score=score,
                           cumuliform=cumuliform, excluded=excluded, primitives=prims, image=bgr,
                           elapsed_ms=(time.perf_counter() - t0) * 1000.0, evidence=evidence,
                           score_kind="probability", counts_used=self.model.uses_counts)
