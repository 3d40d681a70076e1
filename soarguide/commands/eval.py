"""``soarguide eval DATASET``: the paper's metrics for a labelled data set."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from soarguide.detector import FrameError, PretrainedDetector, TileClassifierDetector, TileCnnDetector, create_detector
from soarguide.evaluation.datasets import (DatasetError, LabelGrid, is_tile_dataset, load_class_dataset,
                                           load_tile_dataset)
from soarguide.evaluation.evaluate import build_table, condition_masks, confusion_at, subset_masks
from soarguide.evaluation.features import extract_many
from soarguide.evaluation.report import markdown_report, metrics_table, write_plots, write_tiles_csv
from soarguide.commands import bad_input
from soarguide.settings import Settings
from soarguide.sources import read_image


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", metavar="DATASET", help="tile-labelled folder (frames/ + labels.csv) or class folders")
    parser.add_argument("--subsets", default="video",
                        help="'video' (default), 'none', or 1-based frame ranges like 1-1420,1000-2500")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", metavar="DIR", help="write report.md, tiles.csv and plots here")
    parser.add_argument("--smooth", action="store_true", help="Kalman-smooth across the frames of each video")
    parser.add_argument("--workers", type=int, default=0, help="processes (default: all cores)")
    parser.add_argument("--cv", choices=("video",), default=None,
                        help="leave-one-video-out: whatever the configured detector tunes or learns (the paper's "
                             "colour test and threshold; the tile classifier's model) is fitted on the other videos "
                             "only, then each video is scored (the figure that counts in flight)")
    parser.add_argument("--cumuliform", metavar="A,B", default=None,
                        help="class folders: the cumuliform classes (default: the data set's classes.json, "
                             "else CCSN's Cu,Cb)")
    parser.add_argument("--not-cumuliform", metavar="A,B", default=None,
                        help="class folders: the non-cumuliform classes (default: CCSN's Ci,Cs,As,Ns,St,Ct, or "
                             "every other class when --cumuliform is given); the rest are reported, not scored")
    parser.add_argument("--rule-share", type=float, default=0.25,
                        help="class folders: a photo is called cumuliform when at least this share of its "
                             "analysed quadrants is flagged (fixed in advance, not tuned)")
    parser.add_argument("--score-distributions", metavar="FILE", default=None,
                        help="write the evidence the detector gave cumuliform and other tiles (quantiles, with "
                             "provenance) for the flight simulation's detector model (tile data sets)")
    parser.add_argument("--no-robustness", action="store_true",
                        help="skip the camera-robustness check (the share of tile decisions that flip when each "
                             "frame is re-rendered as another camera would see it)")
    parser.add_argument("--cv-budget", type=int, default=1,
                        help="with --cv and the paper's method: Canny/Hough settings searched per fold "
                             "(1: only the configured ones)")


def _progress(total: int, label: str) -> tqdm:
    return tqdm(total=total, unit="frame", desc=label, file=sys.stderr, dynamic_ncols=True, leave=False)


def run_class_folders(args: argparse.Namespace, settings: Settings) -> int:
    """Photo-level figures on class folders (soarguide.evaluation.photos), with the paper's Table 8 counts
    (photos with at least one quadrant flagged, per class)."""
    from soarguide.evaluation.photos import (PhotoScore, class_roles, near_duplicates_to_skip, report,
                                             write_photo_plots)
    ds = load_class_dataset(args.dataset)
    det = create_detector(settings.detector, smoothing=False)
    skip = near_duplicates_to_skip(ds.root)
    table8: dict[str, dict[str, int]] = {}
    photos: list[PhotoScore] = []
    duplicates = 0
    total = sum(len(v) for v in ds.classes.values())
    with _progress(total, "photos") as bar:
        for name, paths in ds.classes.items():
            counts = table8[name] = {"cumuliform": 0, "non_cumuliform": 0, "skipped": 0}
            for p in paths:
                bar.update(1)
                if p in skip:
                    duplicates += 1
                    continue
                img = read_image(p)
                try:
                    r = det.detect(img) if img is not None else None
                except FrameError:
                    r = None
                if r is None:
                    counts["skipped"] += 1
                    continue
                analysed = ~r.excluded
                flagged = r.cumuliform & analysed
                counts["cumuliform" if flagged.any() else "non_cumuliform"] += 1
                photos.append(PhotoScore(p, name, float(flagged.sum() / max(1, analysed.sum())),
                                         float(r.score[analysed].max()) if analysed.any() else 0.0))
    split = lambda text: None if text is None else [c.strip() for c in text.split(",") if c.strip()]  # noqa: E731
    cum, not_cum = class_roles(ds.root, split(args.cumuliform), split(args.not_cumuliform), list(ds.classes))
    rep = report(photos, cum, not_cum, args.rule_share, duplicates)
    doc = rep.to_dict()
    trained = getattr(getattr(det, "model", None), "trained_on", {}).get("ccsn_dataset")
    fitted = bool(trained) and Path(trained).resolve() == Path(ds.root).resolve()
    doc["held_out"] = not fitted
    if fitted:
        # Trained on this folder, except its frozen groups: those alone give a held-out figure.  Each model
        # names its split (the pretrained detector's is its own, declared for issue #25).
        from soarguide.evaluation import backbone_split, cnn_train
        frozen_group = backbone_split.frozen_ccsn_group if det.name == "pretrained" else cnn_train.frozen_group
        groups = cnn_train.ccsn_groups(ds.root, [p.path for p in photos])
        frozen = report([p for p in photos if frozen_group(groups[p.path])], cum, not_cum, args.rule_share)
        doc["frozen"] = {k: frozen.to_dict()[k] for k in ("auc", "tpr", "tnr", "ba")}
        print(f"soarguide: note: the model ({det.source}) was trained on this folder's photos except a frozen "
              f"fifth of the groups, so the figures over all photos are a fit; on the frozen groups alone: AUC "
              f"{doc['frozen']['auc']}, rule BA {doc['frozen']['ba']}", file=sys.stderr)
    for name, c in doc["classes"].items():
        c.update(table8[name])
    for name in table8.keys() - doc["classes"].keys():      # a class whose every photo was skipped
        doc["classes"][name] = {"role": "-", "photos": 0, **table8[name]}
    doc["method"] = det.name
    if args.json:
        print(json.dumps(doc))
    else:
        print("| class | role | photos | any quadrant flagged | mean share flagged | rule says cumuliform | skipped |")
        print("|---|---|---:|---:|---:|---:|---:|")
        for name, c in doc["classes"].items():
            print(f"| {name} | {c['role']} | {c['photos']} | {c['cumuliform']} | {c.get('mean_share_flagged', '-')} "
                  f"| {c.get('photos_flagged_by_rule', '-')} | {c['skipped']} |")
        fmt = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
        print(f"\ncumuliform {', '.join(cum) or '-'} against {', '.join(not_cum) or '-'} "
              f"({duplicates} near-duplicates scored once): AUC {fmt(rep.auc_share)} (share of quadrants flagged), "
              f"{fmt(rep.auc_max_score)} (highest tile score); rule share >= {rep.rule_share:g}: "
              f"TPR {fmt(rep.tpr)} TNR {fmt(rep.tnr)} BA {fmt(rep.ba)}")
    if args.out:
        for path in write_photo_plots(Path(args.out), rep):
            print(f"soarguide: plot written to {path}", file=sys.stderr)
    return 0


def run_cv(args: argparse.Namespace, settings: Settings, ds) -> int:
    from soarguide.evaluation.calibrate import calibrate
    with _progress(args.cv_budget * len(ds.frames), "cv") as bar:
        result = calibrate(ds, settings.detector, args.cv_budget, 0, 0, args.workers or None, bar.update)
    per_video = {name: {**c.to_dict(), "tuned_on_others": result.fold_choice[name]}
                 for name, c in result.fold_confusion_best.items()}
    pooled = result.cv_best.to_dict()
    untuned = result.cv_default.to_dict()
    if args.json:
        print(json.dumps({"protocol": "leave-one-video-out", "pooled": pooled, "videos": per_video,
                          "configured_untuned": untuned}))
    else:
        print("Leave-one-video-out (colour test and threshold tuned on the other videos)")
        print(metrics_table({"pooled": result.cv_best, **result.fold_confusion_best}, "Video"))
        print(f"\nconfigured settings without tuning, same tiles: BA {untuned['ba']}")
    return 0


def classifier_recipe(settings: Settings) -> tuple[Any, list[str], float | None, int]:
    """(count settings, features, C or None for "chosen per fold", downsample) of the configured model:
    what --cv retrains per fold."""
    from soarguide.detector import ModelError, resolve_model_path
    from soarguide.detector.tile_classifier import with_counts_settings
    from soarguide.detector.tile_model import load_model
    from soarguide.evaluation.train import COLOUR_FEATURES, DEFAULT_C
    path = resolve_model_path(settings.detector.classifier.model)
    try:
        model = load_model(path)
        counts = with_counts_settings(settings.detector, model.counts_settings, str(path))
    except ModelError as exc:
        print(f"soarguide: warning: {exc}; cross-validating the default recipe ('soarguide train')",
              file=sys.stderr)
        return settings.detector, list(COLOUR_FEATURES), None, 4
    fixed = model.trained_on.get("regularisation") == "fixed"
    c = float(model.trained_on.get("regularisation_c", DEFAULT_C)) if fixed else None
    return counts, model.features, c, model.downsample


def run_classifier_cv(args: argparse.Namespace, settings: Settings, ds) -> int:
    """Leave-one-video-out of the configured model's recipe (its features, C and count settings,
    retrained per fold); reports and plots use the held-out probabilities."""
    from soarguide.commands.train import print_cv
    from soarguide.evaluation.train import collect, cross_validate
    counts, features, c, downsample = classifier_recipe(settings)
    with _progress(len(ds.frames), "cv") as bar:
        table = collect(ds, counts, downsample, workers=args.workers or None, progress=bar.update)
    cv = cross_validate(table, c, features=features)
    table.probability = table.score = cv.probability
    threshold = 0.5
    conditions = {name: confusion_at(table, threshold, mask=m) for name, m in condition_masks(table).items() if m.any()}
    if args.json:
        print(json.dumps({**cv.summary(), "conditions": {k: v.to_dict() for k, v in conditions.items()}}))
    else:
        print_cv(cv.summary(), cv.pooled, cv.videos)
        print("\nHeld out, by condition\n" + metrics_table(conditions, "Condition"))
    save_distributions(args, table, threshold, "tile_classifier", True,
                       "leave-one-video-out (each video scored by a model trained on the others)", True)
    if args.out:
        summary = {"dataset": args.dataset, "method": "tile_classifier", "protocol": "leave-one-video-out "
                   "(each video scored by a model trained on the others)", "threshold": threshold,
                   "smooth": False, "frames": len(ds.frames)}
        write_report(Path(args.out), table, threshold, summary, cv.pooled, cv.videos, conditions)
    return 0


def save_distributions(args: argparse.Namespace, table, threshold: float, method: str, learned: bool,
                       protocol: str, held_out: bool) -> None:
    """--score-distributions: the measured evidence per class, for the simulation's detector model."""
    if not args.score_distributions:
        return
    from soarguide.evaluation import score_distribution as sd
    evidence = sd.tile_evidence(table.score if learned else table.weighted_score(
        args.line_weight, args.circle_weight), threshold, learned)
    keys = list(zip(table.video.tolist(), table.row.tolist(), table.col.tolist()))
    corr = sd.frame_to_frame_correlation(evidence, table.label, keys, table.index)
    dist = sd.distribution(evidence, table.label, dataset=str(args.dataset), method=method, protocol=protocol,
                           held_out=held_out, threshold_evidence=float(sd.tile_evidence(threshold, threshold, learned)),
                           frame_to_frame=corr)
    sd.write(args.score_distributions, dist)
    print(f"soarguide: score distributions written to {args.score_distributions}", file=sys.stderr)


def write_report(out: Path, table, threshold: float, summary: dict, overall, subsets: dict, conditions: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_tiles_csv(out / "tiles.csv", table, threshold)
    plots = write_plots(out, table, threshold)
    (out / "report.md").write_text(markdown_report(summary, overall, subsets, conditions, plots))
    print(f"soarguide: report written to {out / 'report.md'}", file=sys.stderr)


def classifier_table(args: argparse.Namespace, det: TileClassifierDetector, ds):
    """The labelled tiles scored by the configured model (on the data it was trained on, a fit figure,
    not a held-out one: use --cv video for that)."""
    from soarguide.evaluation.train import collect
    with _progress(len(ds.frames), "eval") as bar:
        table = collect(ds, det.counts_settings, det.model.downsample, args.workers or None, bar.update)
    table.probability = det.model.probability(table.features)
    table.score = table.probability
    return table


def cnn_table(args: argparse.Namespace, det, ds):
    """The labelled tiles (counts and conditions as for the classifier) scored by a detector that is not the
    tile classifier (the tile CNN, the pretrained-feature detector)."""
    from soarguide.evaluation.train import collect
    with _progress(len(ds.frames), "eval") as bar:
        table = collect(ds, det.settings, 4, args.workers or None, bar.update)
    scores = {}
    for f in ds.frames:
        scores[f.name] = det.detect(read_image(f.path)).score
    table.probability = np.array([scores[str(fr)][r, c] for fr, r, c in zip(table.frame, table.row, table.col)])
    table.score = table.probability
    return table


def robustness_of(det, ds, progress=None) -> dict:
    """Share of tile decisions that flip under camera-like transforms of the data set's frames."""
    from soarguide.evaluation.robustness import flip_shares
    # One frame in memory at a time (a data set's frames can be hundreds of megabytes).
    images = (img for img in (read_image(f.path) for f in ds.frames) if img is not None)
    return flip_shares(det.detect, images, progress=progress).to_dict()


def training_overlap(det, ds) -> list[str]:
    """The data set's videos that the model's provenance says it was trained on (then a score is a fit)."""
    trained = set(det.model.trained_on.get("videos", [])) | set(det.model.trained_on.get("threshold_chosen_on_videos", []))
    return sorted(set(ds.videos) & trained)


def run(args: argparse.Namespace, settings: Settings) -> int:
    from soarguide.evaluation.train import TrainingUnavailable
    if args.cv and args.cv_budget != 1 and settings.detector.method == "tile_classifier":
        print("soarguide: --cv-budget searches the paper's Canny/Hough settings: use it with --config "
              "config/paper.toml (the tile classifier is retrained per fold instead)", file=sys.stderr)
        return 2
    try:
        if not Path(args.dataset).is_dir():
            raise DatasetError(f"{args.dataset}: not a folder")
        if not is_tile_dataset(args.dataset):
            if args.score_distributions:
                raise DatasetError("--score-distributions needs a tile-labelled data set (frames/ + labels.csv)")
            return run_class_folders(args, settings)
        g = settings.detector.grid
        ds = load_tile_dataset(args.dataset, LabelGrid(g.rows, g.cols, g.excluded_bottom_rows))
        classifier = settings.detector.method in ("tile_classifier", "tile_cnn", "pretrained")
        if args.cv and settings.detector.method in ("tile_cnn", "pretrained"):
            raise DatasetError(f"--cv video retrains the logistic tile classifier; the {settings.detector.method} "
                               "detector's held-out figures (grouped folds and a frozen set) come from `soarguide "
                               f"train --model {'cnn' if settings.detector.method == 'tile_cnn' else 'pretrained'}` "
                               "and are stored in its model file")
        if args.cv:
            if len(ds.videos) < 2:
                raise DatasetError(f"{args.dataset}: --cv video needs at least two videos")
            return run_classifier_cv(args, settings, ds) if classifier else run_cv(args, settings, ds)
        det = create_detector(settings.detector, smoothing=False) if classifier else None
        if isinstance(det, TileClassifierDetector):
            table = classifier_table(args, det, ds)
            threshold, line_weight, circle_weight = det.threshold, 1.0, 1.0
        elif isinstance(det, (TileCnnDetector, PretrainedDetector)):
            table = cnn_table(args, det, ds)
            threshold, line_weight, circle_weight = det.threshold, 1.0, 1.0
        else:
            if det is not None:
                print(f"soarguide: warning: {det.fallback_reason}; evaluating the paper's method instead",
                      file=sys.stderr)
            with _progress(len(ds.frames), "eval") as bar:
                features = extract_many([f.path for f in ds.frames], settings.detector, args.workers or None,
                                        bar.update)
            table = build_table(ds, features, settings.detector, smooth=args.smooth)
            d = settings.detector.decision
            threshold, line_weight, circle_weight = d.threshold, d.line_weight, d.circle_weight
        args.line_weight, args.circle_weight = line_weight, circle_weight
        masks = subset_masks(table, args.subsets)
    except (DatasetError, TrainingUnavailable) as exc:
        return bad_input(exc)
    learned = isinstance(det, (TileClassifierDetector, TileCnnDetector, PretrainedDetector))
    method = det.name if learned else "canny_hough"
    fitted = training_overlap(det, ds) if learned else []
    if fitted:
        print(f"soarguide: note: the model ({det.source}) was trained on {len(fitted)} of this data set's "
              f"{len(ds.videos)} videos, so these figures are a fit, not a held-out score; "
              f"`soarguide eval {args.dataset} --cv video` scores each video with a model that never saw it",
              file=sys.stderr)
    conf = lambda mask=None: confusion_at(table, threshold, line_weight, circle_weight, mask)  # noqa: E731
    overall = conf()
    # A model trained on some videos of these data but frozen out of others (the tile CNN): those alone
    # give a held-out figure.
    frozen_videos = sorted(set(ds.videos) & set(det.model.trained_on.get("frozen_videos", []))) if fitted else []
    frozen = conf(np.isin(table.video, frozen_videos)) if frozen_videos else None
    if frozen is not None:
        print(f"soarguide: note: on the videos it was frozen out of ({', '.join(frozen_videos)}) alone: BA "
              f"{frozen.to_dict()['ba']}", file=sys.stderr)
    subsets = {name: conf(m) for name, m in masks.items()}
    conditions = {name: conf(m) for name, m in condition_masks(table).items() if m.any()}
    save_distributions(args, table, threshold, method, learned,
                       "the model as shipped" if not fitted else "fit: trained on " + ", ".join(fitted), not fitted)
    robust = None
    if not args.no_robustness:
        with _progress(len(ds.frames), "robustness") as bar:
            robust = robustness_of(det if learned else create_detector(settings.detector, smoothing=False), ds,
                                   bar.update)
    if args.json:
        print(json.dumps({"method": method, "held_out": not fitted, "trained_on_videos_scored": fitted,
                          "frozen": None if frozen is None else {"videos": frozen_videos, **frozen.to_dict()},
                          "robustness": robust,
                          "overall": overall.to_dict(), "subsets": {k: v.to_dict() for k, v in subsets.items()},
                          "conditions": {k: v.to_dict() for k, v in conditions.items()},
                          "frames": len(ds.frames), "tiles": overall.total}))
    else:
        print(metrics_table({"all": overall, **subsets}))
        if robust is not None:
            worst = robust["worst"]
            print(f"\ncamera robustness: {100 * robust['flip_share']:.1f} % of {robust['tiles']} tile decisions flip "
                  f"under camera-like transforms on average (worst: {worst['transform']}, "
                  f"{100 * worst['flip_share']:.1f} %)")
    if args.out:
        summary = {"dataset": args.dataset, "method": method, "threshold": threshold,
                   "smooth": args.smooth, "frames": len(ds.frames),
                   "protocol": ("fit: the model was trained on videos " + ", ".join(fitted) + " of these data; "
                                "use --cv video for held-out figures") if fitted else "the model as shipped"}
        write_report(Path(args.out), table, threshold, summary, overall, subsets, conditions)
    return 0
