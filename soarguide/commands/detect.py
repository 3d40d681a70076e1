"""``soarguide detect PATH...``: run the detector over images, folders and videos."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
from tqdm import tqdm

from soarguide.camera import CameraModel
from soarguide.commands import EXIT_BAD_INPUT
from soarguide.detector import FrameError, create_detector
from soarguide.detector.horizon import Horizon
from soarguide.detector.overlay import draw_overlay
from soarguide.settings import Settings
from soarguide.sources import iter_sequences


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH", help="image files, folders or video files")
    parser.add_argument("--json", action="store_true", help="print one JSON object per frame")
    parser.add_argument("--out", metavar="DIR", help="write overlay images (like the paper's Figure 2) here")
    parser.add_argument("--roll", type=float, metavar="DEG",
                        help="the aircraft's roll when the frames were taken (positive right wing down): only the sky "
                             "above the true horizon is analysed, as in flight; without --roll and --pitch, the "
                             "level-flight rule (the grid's bottom row is ground) alone applies")
    parser.add_argument("--pitch", type=float, metavar="DEG", help="the aircraft's pitch, positive nose up (with "
                        "--roll; the camera's mount pitch comes from camera.mount_pitch_deg)")


def _overlay_name(source: str) -> str:
    path, _, index = source.partition("#")
    stem = Path(path).stem
    return f"{stem}_{int(index):06d}.jpg" if index else f"{stem}.jpg"


def frame_json(result, source: str, image, detector_name: str, settings: Settings) -> dict:
    """One frame's JSON line: the detector's result plus what the input was and how it was fitted to the grid.

    ``width``/``height`` are the frame the grid covers (resized to ``detector.frame.width``, then padded at
    the bottom to ``detector.frame.pad_to_aspect``); ``source_width``/``source_height`` are the input's own
    size.  A crop of a frame's upper part (the shared 1024 x 432 tiles of 1024 x 576 frames) is padded so
    its rows land where they would in the full frame; the padding is ground the camera never showed, and
    the grid's excluded bottom rows (``detector.grid.excluded_bottom_rows``, the paper's ground row) are
    reported as ``excluded``.
    """
    d = result.to_json(source)
    source_h, source_w = image.shape[:2]
    shown_h = result.image.shape[0]
    d = {"source": source, "detector": detector_name, "source_width": int(source_w), "source_height": int(source_h),
         **{k: v for k, v in d.items() if k != "source"}}
    if result.height > shown_h:
        d["padding"] = (f"{source_w} x {source_h} input resized to {result.width} x {shown_h} and padded at the "
                        f"bottom to {result.width} x {result.height} (detector.frame.pad_to_aspect = "
                        f"{settings.detector.frame.pad_to_aspect:g}) so its rows sit where a full frame's would; "
                        f"the padded rows are not analysed")
    return d


def run(args: argparse.Namespace, settings: Settings) -> int:
    errors: list[str] = []

    def on_error(message: str) -> None:
        errors.append(message)
        tqdm.write(f"soarguide: {message}", file=sys.stderr)

    horizon = None
    if args.roll is not None or args.pitch is not None:
        attitude = (args.roll or 0.0, args.pitch or 0.0)
        if not all(-90.0 <= a <= 90.0 for a in attitude):
            print(f"soarguide: --roll and --pitch must lie in -90..90 degrees, got {attitude[0]:g} and "
                  f"{attitude[1]:g}", file=sys.stderr)
            return EXIT_BAD_INPUT
        horizon = Horizon(CameraModel(settings.camera), attitude[1], attitude[0], settings.skymap.horizon_margin_deg)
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
                    result = detector.detect(image, horizon)
                except FrameError as exc:
                    on_error(f"{source}: {exc}, skipped")
                    continue
                frames_done += 1
                bar.update(1)
                if args.json:
                    print(json.dumps(frame_json(result, source, image, detector.name, settings)), flush=True)
                else:
                    flagged = [f"r{q['row']}c{q['col']}" for q in result.quadrants() if q["cumuliform"]]
                    tqdm.write(f"{source}: {len(flagged)} cumuliform quadrant(s) {' '.join(flagged)}".rstrip())
                if out_dir:
                    cv2.imwrite(str(out_dir / _overlay_name(source)), draw_overlay(result))
    # Bad input (a missing, truncated or non-image file) is exit 2 with one line per input, said as it was
    # met; every good input before and after it is still processed and printed.
    if errors:
        return EXIT_BAD_INPUT
    if frames_done == 0:
        print("soarguide: no frame could be processed", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0
