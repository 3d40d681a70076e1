"""``soarguide run``: the service against a real or SITL autopilot."""

from __future__ import annotations

import argparse
import asyncio
import sys

from soarguide.commands import EXIT_BAD_INPUT, EXIT_FAILED, port_problem, stopped
from soarguide.settings import Settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-web", action="store_true", help="do not serve the dashboard")


def run(args: argparse.Namespace, settings: Settings) -> int:
    from soarguide.service import run_app
    from soarguide.plugins import PluginError
    from soarguide.vehicle.mavsdk_vehicle import VehicleError

    if not args.no_web:
        problem = port_problem(settings.web.host, settings.web.port, "--set web.port=N (or --no-web)")
        if problem:   # before connecting to the vehicle: nothing has been sent or started
            print(f"soarguide: the dashboard {problem}", file=sys.stderr)
            return EXIT_BAD_INPUT
    print(f"soarguide: vehicle {settings.vehicle.url}, camera {settings.app.frame_source}", file=sys.stderr,
          flush=True)

    def ready(app) -> None:   # said once the service runs, not for a dashboard that may never exist
        if not args.no_web:
            print(f"soarguide: dashboard http://{settings.web.host}:{settings.web.port}/", file=sys.stderr,
                  flush=True)
    try:
        snapshot = asyncio.run(run_app(settings, None, web=not args.no_web, on_ready=ready))
    except (VehicleError, PluginError, OSError) as exc:
        print(f"soarguide: {exc}", file=sys.stderr)
        return EXIT_FAILED
    return stopped(snapshot)
