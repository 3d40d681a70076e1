"""Adapting a shipped model to a new camera with a few labelled frames: a new probability threshold.

The lightest adaptation there is: the network or regression stays as trained, only the probability above
which a tile counts as cumuliform moves.  Whether that helps is measured the way it will be used, on
videos the threshold was not chosen on: for each video of the new labels, the threshold that maximises
balanced accuracy on the *other* videos is applied to it (``leave_one_video_out``), against the model's
own threshold on the same tiles.  The threshold written into the adapted model is then chosen on all of
them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CANDIDATES = np.round(np.arange(0.05, 0.951, 0.01), 2)


def balanced_accuracy(prob: np.ndarray, label: np.ndarray, threshold: float) -> float:
    pos, neg = label == 1, label == 0
    rates = []
    if pos.any():
        rates.append(float((prob[pos] > threshold).mean()))
    if neg.any():
        rates.append(float((prob[neg] <= threshold).mean()))
    return float(np.mean(rates)) if rates else float("nan")


def best_threshold(prob: np.ndarray, label: np.ndarray) -> float:
    """The candidate threshold with the highest BA (the one nearest 0.5 among ties)."""
    scores = np.array([balanced_accuracy(prob, label, t) for t in CANDIDATES])
    best = np.flatnonzero(scores >= scores.max() - 1e-12)
    return float(CANDIDATES[best[np.argmin(np.abs(CANDIDATES[best] - 0.5))]])


@dataclass
class Adaptation:
    threshold: float                  # chosen on every labelled video
    shipped_threshold: float
    videos: dict[str, dict[str, float]]   # per video: threshold chosen on the others, BA with it and shipped
    pooled_ba_adapted: float              # each video scored with the threshold chosen on the others
    pooled_ba_shipped: float

    def to_dict(self) -> dict:
        return {"protocol": "leave-one-video-out: each video scored with the threshold chosen on the others",
                "threshold": self.threshold, "shipped_threshold": self.shipped_threshold,
                "pooled_ba_adapted": round(self.pooled_ba_adapted, 4),
                "pooled_ba_shipped": round(self.pooled_ba_shipped, 4), "videos": self.videos,
                "better": self.pooled_ba_adapted > self.pooled_ba_shipped}


def leave_one_video_out(prob: np.ndarray, label: np.ndarray, video: np.ndarray,
                        shipped_threshold: float) -> Adaptation:
    """(T,) probabilities, 0/1 labels and video names of the labelled tiles."""
    names = sorted(set(video.tolist()))
    if len(names) < 2:
        raise ValueError("re-thresholding is judged on videos it was not chosen on: label at least two videos")
    held_out = np.zeros(len(prob), bool)
    adapted_decision = np.zeros(len(prob), bool)
    per_video = {}
    for name in names:
        test = video == name
        t = best_threshold(prob[~test], label[~test])
        adapted_decision[test] = prob[test] > t
        held_out |= test
        per_video[name] = {"threshold_from_others": t,
                           "ba_adapted": round(balanced_accuracy(prob[test], label[test], t), 4),
                           "ba_shipped": round(balanced_accuracy(prob[test], label[test], shipped_threshold), 4)}
    pos, neg = label == 1, label == 0
    adapted = float(np.mean([adapted_decision[pos].mean(), (~adapted_decision[neg]).mean()]))
    return Adaptation(best_threshold(prob, label), shipped_threshold, per_video, adapted,
                      balanced_accuracy(prob, label, shipped_threshold))
