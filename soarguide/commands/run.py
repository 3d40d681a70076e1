"""``soarguide run``: the service against a real or SITL autopilot."""

from __future__ import annotations

import argparse
import asyncio
import sys

from soarguide.closedloop import run_app
from soarguide.plugins import PluginError
from soarguide.settings import Settings
from soarguide.vehicle.mavsdk_vehicle import VehicleError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-web", action="store_true", help="do not serve the dashboard")


def run(args: argparse.Namespace, settings: Settings) -> int:
    dashboard = "no dashboard" if args.no_web else f"dashboard http://{settings.web.host}:{settings.web.port}/"
    print(f"soarguide: vehicle {settings.vehicle.url}, camera {settings.app.frame_source}, {dashboard}",
          file=sys.stderr, flush=True)
    try:
        asyncio.run(run_app(settings, None, web=not args.no_web))
    except (VehicleError, PluginError, OSError) as exc:
        print(f"soarguide: {exc}", file=sys.stderr)
        return 1
    return 0
