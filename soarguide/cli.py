"""The ``soarguide`` command line.

Every sub-command takes ``--config FILE`` and repeated ``--set KEY=VALUE``
overrides; configuration errors print one line naming the key and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import Sequence

from soarguide.settings import ConfigError, load_settings   # light: the standard library only

# name -> (module under soarguide.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "the closed-loop demo: simulated glider, camera, app and dashboard in one command"),
    "run": ("run", "the service on the companion computer, against a real or SITL autopilot"),
    "fly-sim": ("fly_sim", "closed loop against the simulated glider, with the unguided baseline"),
    "sim-vehicle": ("sim_vehicle", "the simulated glider autopilot (MAVLink over UDP, camera frames over TCP)"),
    "sim-camera": ("sim_camera", "the simulated camera following a real or SITL vehicle's telemetry (for run)"),
    "replay": ("replay", "read a flight recording back"),
    "detect": ("detect", "detect cumuliform quadrants in images, folders and videos"),
    "calibrate": ("calibrate", "tune the detector's parameters, cross-validated by video"),
    "train": ("train", "fit the learned tile classifier, validated leave-one-video-out"),
    "simulate": ("simulate", "the paper's flight simulation (Table 10) and a Monte Carlo over random skies"),
    "eval": ("eval", "score the detector against a labelled data set (the paper's Tables 6 to 8)"),
    "label": ("label", "label tiles of a new camera's frames in the browser (writes labels.csv)"),
}

EXIT_CONFIG = 2


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("soarguide")
    except PackageNotFoundError:   # run from a checkout that is not installed
        return "unknown (not installed)"


def _chosen_command(argv: Sequence[str]) -> str | None:
    """The sub-command named in ``argv`` (the first word that is not an option), if any."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; a command's own arguments (and so its module and what it imports: OpenCV, MAVSDK, SciPy)
    are added only for the command named in ``argv`` (all of them when ``argv`` is None), so that
    ``soarguide --help`` and ``--version`` start in a fraction of a second."""
    parser = argparse.ArgumentParser(prog="soarguide", description="Cloud-guided thermal search for gliders and UAVs.")
    parser.add_argument("--version", action="version", version=f"soarguide {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    chosen = None if argv is None else _chosen_command(argv)
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--config", metavar="FILE", help="TOML configuration file (partial files are fine)")
        p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override one setting, e.g. --set detector.canny.lower=120 (repeatable)")
        p.add_argument("--log-level", default="warning", choices=["debug", "info", "warning", "error"])
        if argv is None or name == chosen:
            importlib.import_module(f"soarguide.commands.{module_name}").add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s level=%(levelname)s logger=%(name)s %(message)s")
    try:
        settings = load_settings(args.config, args.overrides)
    except ConfigError as exc:
        print(f"soarguide: configuration error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    module = importlib.import_module(f"soarguide.commands.{COMMANDS[args.command][0]}")
    try:
        return int(module.run(args, settings) or 0)
    except ConfigError as exc:
        print(f"soarguide: configuration error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:   # a command without a shutdown of its own (eval, simulate, train, ...)
        print(f"soarguide: {args.command} interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
