"""Leave-one-video-out figures of tile-classifier variants (docs/evaluation.md).

    python benchmarks/classifier_variants.py [DATASET]

Prints one line per variant: feature subset, label weighting,
regularisation C (``nested``: chosen inside every fold, what ``soarguide
train`` does), pooled BA and the worst held-out video.  Needs scikit-learn and
the labelled data set (default ../shared/datasets/drone-sky).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from soarguide.detector.tile_features import FEATURE_NAMES
from soarguide.evaluation.calibrate import grouped_folds
from soarguide.evaluation.datasets import LabelGrid, load_tile_dataset
from soarguide.evaluation.metrics import Confusion
from soarguide.evaluation.train import COLOUR_FEATURES, agreement_weights, collect, cross_validate, fit, predict
from soarguide.settings import DetectorSettings

DEFAULT = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "drone-sky"


def held_out(features: np.ndarray, label: np.ndarray, video: np.ndarray, weight: np.ndarray | None,
             c: float, names: list[str]) -> tuple[float, float, str]:
    prob = np.zeros(len(label))
    per: dict[str, float] = {}
    for name, test in grouped_folds(video):
        cols = [FEATURE_NAMES.index(n) for n in names]
        params = fit(features[~test][:, cols], label[~test], c, None if weight is None else weight[~test])
        prob[test] = predict(params, features[test], names)
        ba = Confusion.from_arrays(label[test], prob[test] > 0.5).ba
        if ba is not None:
            per[name] = ba
    worst = min(per, key=per.get)
    return Confusion.from_arrays(label, prob > 0.5).ba, per[worst], worst


def main() -> int:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT
    if not (root / "labels.csv").exists():
        print(f"{root}: no labelled data set here", file=sys.stderr)
        return 2
    ds = load_tile_dataset(root, LabelGrid(4, 4, 1))
    table = collect(ds, DetectorSettings())
    all_features = list(FEATURE_NAMES)
    no_counts = list(COLOUR_FEATURES)
    weights = {"agreement": agreement_weights(table.votes), "unweighted": None}
    no_subtiles = [n for n in COLOUR_FEATURES if not n.startswith("subtile_")]
    for subset_name, cols in (("all", all_features), ("without_counts", no_counts),
                              ("without_counts_or_subtiles", no_subtiles)):
        for weighting, w in weights.items():
            for c in (0.01, 0.02, 0.03, 0.05, 0.1, 0.3):
                ba, worst, video = held_out(table.features, table.label, table.video, w, c, cols)
                print(f"features={subset_name} weighting={weighting} C={c:g} ba={ba:.3f} "
                      f"worst_ba={worst:.2f} worst_video={video}")
        cv = cross_validate(table, None, features=cols)   # C chosen inside every fold (what `train` does)
        worst = min((c.ba, v) for v, c in cv.videos.items() if c.ba is not None)
        print(f"features={subset_name} weighting=agreement C=nested ba={cv.pooled.ba:.3f} "
              f"worst_ba={worst[0]:.2f} worst_video={worst[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
