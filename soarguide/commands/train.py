"""``soarguide train DATASET --out MODEL``: fit the tile classifier, validated leave-one-video-out."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from soarguide.detector.tile_features import FEATURE_NAMES
from soarguide.detector.tile_model import ModelError
from soarguide.evaluation.datasets import DatasetError, LabelGrid, load_tile_dataset
from soarguide.evaluation.metrics import Confusion
from soarguide.evaluation.report import metrics_table
from soarguide.evaluation.train import (C_GRID, COLOUR_FEATURES, TrainingUnavailable, collect, cross_validate,
                                        train)
from soarguide.commands import bad_input
from soarguide.settings import Settings
from soarguide.sources import read_image


BACKBONE_FILE = "efficientnet-lite0-block10.onnx"
PRETRAINED_COPIES = 2     # augmented copies of every frame and photo for the pretrained head


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", metavar="DATASET", help="tile-labelled folder (frames/ + labels.csv)")
    parser.add_argument("--out", required=True, metavar="MODEL.json", help="where to write the model")
    parser.add_argument("--c", type=float, default=None,
                        help="inverse L2 regularisation strength of the logistic regression (default: chosen by "
                             "leave-one-video-out among " + ", ".join(f"{c:g}" for c in C_GRID) + ", nested "
                             "inside every fold of the validation)")
    parser.add_argument("--with-counts", action="store_true",
                        help="also use the paper's line and circle counts (the detector then runs Canny + Hough on "
                             "every frame, about five times the cost; the default model has no counts)")
    parser.add_argument("--workers", type=int, default=0, help="processes (default: all cores)")
    parser.add_argument("--json", action="store_true", help="print the cross-validation summary as JSON")
    parser.add_argument("--model", choices=("logistic", "cnn", "pretrained"), default="logistic",
                        help="'logistic' (the tile classifier on hand features), 'cnn' (the tile CNN on pixels, "
                             "needs PyTorch from the cnn extra) or 'pretrained' (the logistic head over the shipped "
                             "EfficientNet-Lite0 features; scikit-learn only)")
    parser.add_argument("--ccsn", metavar="DIR", default=None,
                        help="with --model cnn or pretrained: CCSN-layout class folders trained on as a second "
                             "camera domain")
    parser.add_argument("--cv-folds", type=int, default=4,
                        help="with --model cnn: grouped folds of the selection cross-validation (0: skip it)")
    parser.add_argument("--seed", type=int, default=0, help="with --model cnn: random seed")
    parser.add_argument("--score-distributions", metavar="FILE", default=None,
                        help="with --model pretrained: write the evidence its held-out folds gave each class of "
                             "drone tile (the selection videos, leave-one-video-out), for the flight simulation's "
                             "detector model (config/perception/)")
    parser.add_argument("--rethreshold", action="store_true",
                        help="adapt the configured model (tile classifier or tile CNN) to DATASET, e.g. labels of a "
                             "new camera from `soarguide label`: only its probability threshold moves; says whether "
                             "that beats the shipped threshold on videos it was not chosen on")


def run_rethreshold(args: argparse.Namespace, settings: Settings) -> int:
    import datetime as dt

    from soarguide.detector import (TileClassifierDetector, TileCnnDetector, create_detector,
                                    resolve_model_path)
    from soarguide.evaluation.rethreshold import leave_one_video_out
    g = settings.detector.grid
    det = create_detector(settings.detector, smoothing=False)
    if not isinstance(det, (TileClassifierDetector, TileCnnDetector)):
        print("soarguide: --rethreshold adapts a learned model: set detector.method to tile_classifier or "
              f"tile_cnn (now {settings.detector.method}{', which fell back' if hasattr(det, 'fallback_reason') else ''})",
              file=sys.stderr)
        return 2
    try:
        ds = load_tile_dataset(args.dataset, LabelGrid(g.rows, g.cols, g.excluded_bottom_rows))
    except DatasetError as exc:
        print(f"soarguide: dataset error: {exc}", file=sys.stderr)
        return 2
    prob, label, video = [], [], []
    for f in tqdm(ds.frames, unit="frame", desc="scoring", file=sys.stderr, leave=False):
        score = det.detect(read_image(f.path)).score[:f.labels.shape[0]]   # labels cover the analysed rows
        keep = f.labels >= 0
        prob.extend(score[keep].tolist())
        label.extend(f.labels[keep].tolist())
        video.extend([f.video] * int(keep.sum()))
    try:
        result = leave_one_video_out(np.array(prob), np.array(label), np.array(video), det.threshold)
    except ValueError as exc:
        print(f"soarguide: {exc}", file=sys.stderr)
        return 2
    source = Path(det.source)
    doc = json.loads(source.read_text())
    doc["threshold"] = result.threshold
    # eval then calls a score on these videos a fit (the threshold was chosen on them).
    doc.setdefault("trained_on", {})["threshold_chosen_on_videos"] = ds.videos
    doc["adapted"] = {"from": str(resolve_model_path(str(source))), "dataset": args.dataset,
                      "labelled_videos": ds.videos, "tiles": len(prob), **result.to_dict(),
                      "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}
    out = Path(args.out)
    try:
        out.write_text(json.dumps(doc) + "\n")
    except OSError as exc:
        print(f"soarguide: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    summary = {"model": str(out), **result.to_dict()}
    if args.json:
        print(json.dumps(summary))
    else:
        verdict = "better" if result.pooled_ba_adapted > result.pooled_ba_shipped else "not better"
        print(f"threshold {result.shipped_threshold:g} -> {result.threshold:g}; on videos it was not chosen on, BA "
              f"{result.pooled_ba_shipped:.3f} shipped vs {result.pooled_ba_adapted:.3f} adapted: {verdict}")
        for name, v in result.videos.items():
            print(f"  {name}: threshold from the others {v['threshold_from_others']:g}, BA {v['ba_shipped']:.3f} "
                  f"-> {v['ba_adapted']:.3f}")
        print(f"written {out}")
    return 0


def run_cnn(args: argparse.Namespace, settings: Settings) -> int:
    """The tile CNN: grouped cross-validation (selection figure), then the shipped network trained on all
    but the frozen set and scored on it once (soarguide.evaluation.cnn_train)."""
    from soarguide.evaluation import cnn_train
    g = settings.detector.grid
    try:
        ds = load_tile_dataset(args.dataset, LabelGrid(g.rows, g.cols, g.excluded_bottom_rows))
        ccsn = Path(args.ccsn) if args.ccsn else None
        if ccsn is not None and not ccsn.is_dir():
            raise DatasetError(f"{ccsn}: not a folder")
        cnn_train._torch()
        total = len(ds.frames) + (sum(1 for d in ccsn.iterdir() if d.is_dir() for _ in d.iterdir()) if ccsn else 0)
        with tqdm(total=total, unit="image", desc="tiles", file=sys.stderr, dynamic_ncols=True, leave=False) as bar:
            samples = cnn_train.build_samples(ds, ccsn, settings.detector, seed=args.seed, progress=bar.update)
        say = lambda m: print(f"soarguide: {m}", file=sys.stderr, flush=True)  # noqa: E731
        cv = cnn_train.cross_validate(samples, args.cv_folds, args.seed, say) if args.cv_folds > 1 else {}
        net, frozen = cnn_train.train_and_score_frozen(samples, args.seed, say)
    except (DatasetError, TrainingUnavailable) as exc:
        return bad_input(exc)
    model, check = cnn_train.export(net)
    model.trained_on = cnn_train.provenance(samples, args.dataset, args.ccsn)
    model.cross_validation = {"selection": cv, "frozen": frozen}
    out = Path(args.out)
    try:
        out.write_text(json.dumps(model.to_doc(check)) + "\n")
    except OSError as exc:
        print(f"soarguide: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    summary = {"model": str(out), "selection": cv, "frozen": frozen}
    print(json.dumps(summary) if args.json else json.dumps(summary, indent=1))
    return 0


def run_pretrained(args: argparse.Namespace, settings: Settings) -> int:
    """The pretrained-feature head: selection figures on grouped folds of the non-frozen data, then the shipped
    head fitted on all of it and scored once on the frozen set (soarguide.evaluation.backbone_train).  The
    backbone file is written beside the head."""
    import hashlib
    import shutil

    from soarguide.detector import resolve_model_path
    from soarguide.detector.backbone import Backbone
    from soarguide.evaluation import backbone_train as bt
    g = settings.detector.grid
    out = Path(args.out)
    backbone_path = resolve_model_path(settings.detector.classifier.pretrained_model).parent / BACKBONE_FILE
    try:
        ds = load_tile_dataset(args.dataset, LabelGrid(g.rows, g.cols, g.excluded_bottom_rows))
        ccsn = Path(args.ccsn) if args.ccsn else None
        if ccsn is not None and not ccsn.is_dir():
            raise DatasetError(f"{ccsn}: not a folder")
        backbone = Backbone(backbone_path)
        total = len(ds.frames) + (sum(1 for d in ccsn.iterdir() if d.is_dir() for _ in d.iterdir()) if ccsn else 0)
        with tqdm(total=total, unit="image", desc="features", file=sys.stderr, dynamic_ncols=True, leave=False) as bar:
            units = bt.build_units(backbone, ds, ccsn, settings.detector, copies=PRETRAINED_COPIES, seed=args.seed,
                                   progress=bar.update)
        say = lambda m: print(f"soarguide: fold {m} done", file=sys.stderr, flush=True)  # noqa: E731
        recipe = bt.SHIPPED_RECIPE
        held_out = bt.selection_probabilities(units, recipe, say) if args.cv_folds > 1 else None
        selection = bt.held_out_figures(*held_out) if held_out is not None else {}
        params, frozen = bt.frozen_figures(units, recipe)
    except (DatasetError, TrainingUnavailable, ModelError) as exc:
        return bad_input(exc)
    if args.score_distributions and held_out is not None:
        from soarguide.evaluation import score_distribution as sd
        try:
            sd.write(args.score_distributions, bt.drone_score_distribution(*held_out, params.threshold, g.cols,
                                                                          str(args.dataset)))
        except (OSError, ValueError) as exc:
            print(f"soarguide: cannot write {args.score_distributions}: {exc}", file=sys.stderr)
            return 2
        print(f"soarguide: score distributions written to {args.score_distributions}", file=sys.stderr)
    digest = hashlib.sha256(backbone_path.read_bytes()).hexdigest()
    head = bt.make_head(params, recipe, backbone_path, digest,
                        bt.provenance(units, args.dataset, args.ccsn, PRETRAINED_COPIES, backbone_path),
                        {"selection": selection, "frozen": frozen})
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        if (out.parent / BACKBONE_FILE).resolve() != backbone_path.resolve():
            shutil.copyfile(backbone_path, out.parent / BACKBONE_FILE)
        out.write_text(json.dumps(head.to_doc(bt.self_check_scores(head, backbone)), default=float) + "\n")
    except OSError as exc:
        print(f"soarguide: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    summary = {"model": str(out), "selection": selection, "frozen": frozen}
    print(json.dumps(summary, default=float) if args.json else json.dumps(summary, indent=1, default=float))
    return 0


def print_cv(cv_summary: dict, pooled: Confusion, videos: dict[str, Confusion]) -> None:
    print("Leave-one-video-out (the classifier trained on the other videos only)")
    print(metrics_table({"pooled": pooled, **videos}, "Video"))
    worst = cv_summary["worst_video"]
    print(f"\nworst video: {worst['video']} BA {worst['ba']}")


def run(args: argparse.Namespace, settings: Settings) -> int:
    if args.score_distributions and (args.model != "pretrained" or args.rethreshold or args.cv_folds <= 1):
        # The other models' held-out scores come from `soarguide eval DATASET --cv video --score-distributions`.
        print("soarguide: --score-distributions goes with --model pretrained and its folds (--cv-folds above 1); "
              "for the tile classifier use `soarguide eval DATASET --cv video --score-distributions FILE`",
              file=sys.stderr)
        return 2
    if args.rethreshold:
        return run_rethreshold(args, settings)
    if args.model == "cnn":
        return run_cnn(args, settings)
    if args.model == "pretrained":
        return run_pretrained(args, settings)
    if args.c is not None and not args.c > 0:
        print("soarguide: --c must be positive", file=sys.stderr)
        return 2
    g = settings.detector.grid
    out = Path(args.out)
    try:
        ds = load_tile_dataset(args.dataset, LabelGrid(g.rows, g.cols, g.excluded_bottom_rows))
        if len(ds.videos) < 2:
            raise DatasetError(f"{args.dataset}: leave-one-video-out needs at least two videos")
        with tqdm(total=len(ds.frames), unit="frame", desc="features", file=sys.stderr,
                  dynamic_ncols=True, leave=False) as bar:
            table = collect(ds, settings.detector, workers=args.workers or None, progress=bar.update)
        features = FEATURE_NAMES if args.with_counts else COLOUR_FEATURES
        cv = cross_validate(table, args.c, features=features)
        model = train(ds, table, settings.detector, args.dataset, args.c, cv=cv, features=features)
    except (DatasetError, TrainingUnavailable) as exc:
        return bad_input(exc)
    try:
        model.save(out)
    except OSError as exc:
        print(f"soarguide: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    summary = {**cv.summary(), "model": str(out), "tiles": int(len(table.label)), "frames": len(ds.frames)}
    if args.json:
        print(json.dumps(summary))
    else:
        print_cv(summary, cv.pooled, cv.videos)
        print(f"written {out} (fly it with --set detector.classifier.model={out}; a file in config/models/ "
              "can be named without folder and .json)")
    return 0
