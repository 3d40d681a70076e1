"""``soarguide fly-sim``: closed loop against the simulated glider, and the unguided baseline."""

from __future__ import annotations

import argparse
import json
import sys

from soarguide.closedloop import DEFAULT_WORLD, check_run_arguments, fly_sim
from soarguide.commands import stopped
from soarguide.settings import ConfigError, Settings
from soarguide.vehicle.mavsdk_vehicle import VehicleError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default=str(DEFAULT_WORLD), help="world file (scenario TOML format)")
    parser.add_argument("--duration", type=float, default=1800.0, metavar="SIM_SECONDS", help="simulated seconds to fly")
    parser.add_argument("--speedup", type=float, default=30.0, help="simulated seconds per wall second")
    parser.add_argument("--seed", type=int, default=1, help="seed of the rendered camera noise")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                        help="px4: DO_REPOSITION diverts; ardupilot: SOAR_* params, mission re-aim inside AUTO")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON (last line)")


def run(args: argparse.Namespace, settings: Settings) -> int:
    problem = check_run_arguments(args.world, args.duration, args.speedup)
    if problem:
        print(f"soarguide: {problem}", file=sys.stderr)
        return 2
    try:
        result = fly_sim(settings, args.world, args.duration, args.speedup, web=False, autopilot=args.autopilot)
    except (VehicleError, RuntimeError, ConfigError) as exc:
        print(f"soarguide: fly-sim failed: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return stopped(result)
