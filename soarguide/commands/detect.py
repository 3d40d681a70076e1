"""``soarguide detect PATH...``: run the detector over images, folders and videos."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
from tqdm import tqdm

from soarguide.detector import FrameError, create_detector
from soarguide.detector.overlay import draw_overlay
from soarguide.settings import Settings
from soarguide.sources import iter_sequences


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH", help="image files, folders or video files")
    parser.add_argument("--json", action="store_true", help="print one JSON object per frame")
    parser.add_argument("--out", metavar="DIR", help="write overlay images (like the paper's Figure 2) here")


def _overlay_name(source: str) -> str:
    path, _, index = source.partition("#")
    stem = Path(path).stem
    return f"{stem}_{int(index):06d}.jpg" if index else f"{stem}.jpg"


def run(args: argparse.Namespace, settings: Settings) -> int:
    errors: list[str] = []

    def on_error(message: str) -> None:
        errors.append(message)
        tqdm.write(f"soarguide: {message}", file=sys.stderr)

    out_dir = Path(args.out) if args.out else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    stills = create_detector(settings.detector, smoothing=False)
    video = create_detector(settings.detector)
    sequences = list(iter_sequences(args.paths, on_error))
    total = sum(s.length or 0 for s in sequences)
    frames_done = 0
    with tqdm(total=total or None, unit="frame", file=sys.stderr, disable=total < 2 or None,
              dynamic_ncols=True) as bar:
        for seq in sequences:
            detector = video if seq.is_video else stills
            detector.reset()
            for source, image in seq.frames():
                try:
                    result = detector.detect(image)
                except FrameError as exc:
                    on_error(f"{source}: {exc}, skipped")
                    continue
                frames_done += 1
                bar.update(1)
                if args.json:
                    print(json.dumps(result.to_json(source)), flush=True)
                else:
                    flagged = [f"r{q['row']}c{q['col']}" for q in result.quadrants() if q["cumuliform"]]
                    tqdm.write(f"{source}: {len(flagged)} cumuliform quadrant(s) {' '.join(flagged)}".rstrip())
                if out_dir:
                    cv2.imwrite(str(out_dir / _overlay_name(source)), draw_overlay(result))
    if frames_done == 0:
        print("soarguide: no frame could be processed", file=sys.stderr)
        return 1
    return 0
