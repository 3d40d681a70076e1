"""The evidence a detector gives cumuliform and other tiles, as measured by ``soarguide eval``.

The flight simulation's detector draws each tile's evidence from these
distributions (``soarguide.experiments.detector_model``), so a better
detector moves the Monte Carlo through its real, measured numbers rather
than through a guessed hit rate.  Evidence is in the sky map's unit,
primitive-equivalents: the paper's method gives lines + circles directly;
a learned detector's probability p maps to ``p / threshold * 7`` (its
threshold lands on the paper's count threshold, as in the live detector).

A distribution is stored as ``QUANTILES`` evenly spaced quantiles of each
class (inverse-CDF sampling needs nothing else), with its provenance: data
set, method, protocol and whether the scores are held out.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from soarguide.detector.tile_classifier import EVIDENCE_AT_THRESHOLD

QUANTILES = 101
FORMAT = "soarguide-score-distribution/1"


def tile_evidence(score: np.ndarray, threshold: float, learned: bool) -> np.ndarray:
    """Tile scores in primitive-equivalents (what the sky map receives)."""
    score = np.asarray(score, dtype=np.float64)
    return score / threshold * EVIDENCE_AT_THRESHOLD if learned else score


def frame_to_frame_correlation(evidence: np.ndarray, label: np.ndarray, keys: list[tuple[Any, ...]],
                               index: np.ndarray) -> float:
    """Rank correlation of a tile's evidence with the same tile's in the next frame of its video, both of one class.

    ``keys`` are (video, row, col) per tile, ``index`` the frame's position in its video.  Ranks are taken
    within each class, so the figure says how persistent a detector's errors and hits are, not how
    well it separates the classes.  NaN when fewer than 10 pairs exist.
    """
    order = np.empty(len(evidence))
    for cls in (True, False):
        m = label == cls
        ranks = np.argsort(np.argsort(evidence[m], kind="stable"), kind="stable")
        order[m] = (ranks + 0.5) / max(1, m.sum())
    at = {(k, int(i)): n for n, (k, i) in enumerate(zip(keys, index))}
    a, b = [], []
    for (k, i), n in at.items():
        m = at.get((k, i + 1))
        if m is not None and label[n] == label[m]:
            a.append(order[n])
            b.append(order[m])
    if len(a) < 10:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def distribution(evidence: np.ndarray, label: np.ndarray, *, dataset: str, method: str, protocol: str,
                 held_out: bool, threshold_evidence: float, frame_to_frame: float = float("nan")) -> dict[str, Any]:
    """The stored form: quantiles per class, counts and provenance."""
    label = np.asarray(label, dtype=bool)
    if label.all() or not label.any():
        raise ValueError("score distribution needs cumuliform and other tiles")
    q = np.linspace(0.0, 1.0, QUANTILES)

    def part(x: np.ndarray) -> dict[str, Any]:
        return {"tiles": int(len(x)), "quantiles": [round(float(v), 4) for v in np.quantile(x, q)],
                "above_threshold": round(float(np.mean(x > threshold_evidence)), 4)}

    return {"format": FORMAT, "dataset": dataset, "method": method, "protocol": protocol, "held_out": held_out,
            "unit": "primitive-equivalents", "threshold_evidence": threshold_evidence,
            "frame_to_frame_rank_correlation": None if np.isnan(frame_to_frame) else round(frame_to_frame, 3),
            "cumuliform": part(evidence[label]), "other": part(evidence[~label])}


def write(path: str | Path, dist: dict[str, Any]) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(dist, indent=1) + "\n")


def load(path: str | Path) -> dict[str, Any]:
    """A stored distribution; ValueError naming the problem when it is not one."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable score distribution ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ValueError(f"{path}: not a score distribution (format {FORMAT!r} expected)")
    for key in ("cumuliform", "other"):
        qs = d.get(key, {}).get("quantiles") if isinstance(d.get(key), dict) else None
        if not isinstance(qs, list) or len(qs) < 2 or any(not isinstance(v, (int, float)) for v in qs) \
                or any(b < a for a, b in zip(qs, qs[1:])):
            raise ValueError(f"{path}: {key}.quantiles must be an ascending list of numbers")
    return d
