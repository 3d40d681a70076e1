"""``soarguide demo``: the simulated glider, its camera, the app and the dashboard in one command."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import secrets
import sys

from soarguide.closedloop import DEFAULT_WORLD, check_run_arguments, fly_sim
from soarguide.commands import port_problem, stopped
from soarguide.settings import ConfigError, Settings
from soarguide.vehicle.mavsdk_vehicle import VehicleError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default=str(DEFAULT_WORLD), help="world file (scenario TOML format)")
    parser.add_argument("--duration", type=float, default=None, metavar="N",
                        help="stop after N simulated seconds and print the closed-loop summary JSON")
    parser.add_argument("--speedup", type=float, default=10.0, help="simulated seconds per wall second")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                        help="the emulated autopilot: PX4 fixed-wing or ArduPlane with ArduSoar")


def run(args: argparse.Namespace, settings: Settings) -> int:
    problem = check_run_arguments(args.world, args.duration, args.speedup) or \
        port_problem(settings.web.host, settings.web.port, "--set web.port=N")
    if problem and problem.startswith("cannot listen"):
        problem = f"the dashboard {problem}"
    if problem:
        print(f"soarguide: {problem}", file=sys.stderr)
        return 2
    # The demo's controls work from its own link: a token made for this run travels in the URL's fragment
    # (the browser never sends it to a server log); a configured token is used as it is and not printed.
    configured = settings.web.token or os.environ.get("SOARGUIDE_TOKEN", "")
    token = configured or secrets.token_urlsafe(12)
    settings = dataclasses.replace(settings, web=dataclasses.replace(settings.web, token=token))
    url = f"http://{settings.web.host}:{settings.web.port}/" + ("" if configured else f"#token={token}")

    def ready(app) -> None:
        print(f"soarguide demo: dashboard at {url} (Ctrl-C to stop)"
              + ("" if configured else "; the link carries a control token made for this demo"), flush=True)

    try:
        result = fly_sim(settings, args.world, args.duration if args.duration else 1e9, args.speedup, web=True,
                         on_ready=ready, autopilot=args.autopilot)
    except (VehicleError, RuntimeError, ConfigError, OSError) as exc:
        print(f"soarguide: demo failed: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(result), flush=True)
    return stopped(result)
