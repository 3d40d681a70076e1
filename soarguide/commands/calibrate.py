"""``soarguide calibrate DATASET --out FILE.toml``: tune the detector, cross-validated by video."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
from pathlib import Path

from tqdm import tqdm

from soarguide.evaluation.calibrate import calibrate, detector_toml
from soarguide.evaluation.datasets import DatasetError, LabelGrid, load_tile_dataset
from soarguide.settings import Settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", metavar="DATASET", help="tile-labelled folder (frames/ + labels.csv)")
    parser.add_argument("--out", required=True, metavar="FILE.toml", help="where to write the calibrated settings")
    parser.add_argument("--budget", type=int, default=20,
                        help="Canny/Hough settings to try (each costs one pass over the data; default 20)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the search")
    parser.add_argument("--folds", type=int, default=0, help="video-grouped folds (default: leave one video out)")
    parser.add_argument("--workers", type=int, default=0, help="processes (default: all cores)")
    parser.add_argument("--max-cost-ratio", type=float, default=0.0,
                        help="only consider Canny/Hough settings at most this many times as costly per frame as the "
                             "starting configuration (measured side by side; 0: no limit)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace, settings: Settings) -> int:
    if args.budget < 1:
        print("soarguide: --budget must be at least 1", file=sys.stderr)
        return 2
    g = settings.detector.grid
    try:
        ds = load_tile_dataset(args.dataset, LabelGrid(g.rows, g.cols, g.excluded_bottom_rows))
        if len(ds.videos) < 2:
            raise DatasetError(f"{args.dataset}: cross-validation by video needs at least two videos")
        with tqdm(total=args.budget * len(ds.frames), unit="frame", desc="calibrate", file=sys.stderr,
                  dynamic_ncols=True, leave=False) as bar:
            result = calibrate(ds, settings.detector, args.budget, args.seed, args.folds,
                               args.workers or None, bar.update, args.max_cost_ratio)
    except DatasetError as exc:
        print(f"soarguide: dataset error: {exc}", file=sys.stderr)
        return 2
    summary = result.summary()
    header = [
        "soarguide detector calibration",
        f"data: {args.dataset} ({len(ds.frames)} labelled frames, {ds.tile_count()} tiles, {len(ds.videos)} videos)",
        f"score: balanced accuracy, {'leave-one-video-out' if args.folds <= 0 else f'{args.folds} video-grouped folds'}",
        f"cross-validated BA: calibrated {summary['cv_ba_calibrated']}, starting configuration {summary['cv_ba_default']}",
        f"fit on all videos: BA {summary['fit_ba_all_videos']} (optimistic; judge by the cross-validated figure)",
        f"search: {args.budget} Canny/Hough settings x colour grid x thresholds, seed {args.seed}"
        + (f", cost at most {args.max_cost_ratio:g}x the start's ({summary['geometries_evaluated']} kept)"
           if args.max_cost_ratio > 0 else ""),
        f"written {_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')}",
    ]
    Path(args.out).write_text(detector_toml(result.best, header))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"cross-validated BA: starting configuration {summary['cv_ba_default']}, "
              f"calibrated {summary['cv_ba_calibrated']}")
        print(f"per-fold BA spread: starting {summary['fold_spread_default']}, "
              f"calibrated {summary['fold_spread_calibrated']}")
        print(f"written {args.out}")
    return 0
