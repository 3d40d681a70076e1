"""``soarguide label FRAMES_DIR``: label a new camera's frames tile by tile in the browser.

Serves ``web/label.html`` on ``web.host``:``web.port`` with the configured grid over each frame, the
configured detector's guess pre-filled, and every click written to ``--out`` (default ``labels.csv``
beside the frames folder, the shared drone-sky format), so ``soarguide eval`` and ``soarguide train``
read it directly.  A second run on the same folder resumes.
"""

from __future__ import annotations

import argparse
import asyncio
import ipaddress
import signal
import socket
import sys
from pathlib import Path

import numpy as np
from aiohttp import web

from soarguide.detector import FrameError, create_detector
from soarguide.detector.canny_hough import prepare_frame
from soarguide.labeling import LabelError, LabelSession
from soarguide.settings import Settings
from soarguide.sources import read_image


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("frames", metavar="FRAMES_DIR", help="folder of frames (jpg, png, ...)")
    parser.add_argument("--out", metavar="FILE", default=None,
                        help="labels file to write and resume (default: labels.csv beside FRAMES_DIR)")
    parser.add_argument("--no-guess", action="store_true", help="start every frame blank instead of the "
                                                                "detector's guess")


def run(args: argparse.Namespace, settings: Settings) -> int:
    g = settings.detector.grid
    rows = g.rows - g.excluded_bottom_rows
    detector = None if args.no_guess else create_detector(settings.detector, smoothing=False)

    def guess(path: Path) -> np.ndarray:
        image = read_image(path)
        try:
            result = detector.detect(image) if image is not None else None
        except FrameError:
            result = None
        return np.zeros((rows, g.cols), np.int8) if result is None else result.cumuliform[:rows].astype(np.int8)

    def coverage(path: Path) -> float:
        image = read_image(path)
        if image is None:
            return 1.0
        try:
            bgr, grid, analysed_h = prepare_frame(image, settings.detector)
        except FrameError:
            return 1.0
        return min(1.0, analysed_h / bgr.shape[0])

    try:
        session = LabelSession.open(args.frames, args.out, rows, g.cols, None if args.no_guess else guess, coverage)
    except LabelError as exc:
        print(f"soarguide: {exc}", file=sys.stderr)
        return 2
    w = settings.web
    if not _is_loopback(w.host):
        # The page writes files and has no login: it stays on this machine (reach it by an SSH tunnel).
        print(f"soarguide: label serves only on a loopback address (web.host is {w.host}); use an SSH tunnel "
              "(ssh -L 8080:127.0.0.1:8080 ...) to label from another machine", file=sys.stderr)
        return 2
    with socket.socket() as probe:
        try:
            probe.bind((w.host, w.port))
        except OSError:
            print(f"soarguide: port {w.port} on {w.host} is taken (choose another with --set web.port=P)",
                  file=sys.stderr)
            return 1
    resumed = f", resuming {session.tile_count()} labelled tiles" if session.labels else ""
    print(f"soarguide: labelling {len(session.frames)} frames of {session.frames_dir} into {session.out}{resumed}; "
          f"open http://{w.host}:{w.port}/ (Ctrl-C to stop)", file=sys.stderr, flush=True)
    asyncio.run(_serve(session, w.host, w.port))
    print(f"soarguide: {session.tile_count()} tiles of {len(session.labels)} frames in {session.out}", file=sys.stderr)
    return 0


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:          # a name: what it resolves to
        try:
            return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
        except OSError:
            return False


async def _serve(session: LabelSession, host: str, port: int) -> None:
    from soarguide.label_server import create_label_app
    runner = web.AppRunner(create_label_app(session), access_log=None)
    await runner.setup()
    await web.TCPSite(runner, host, port).start()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):
            pass
    try:
        await stop.wait()
    finally:
        await runner.cleanup()
