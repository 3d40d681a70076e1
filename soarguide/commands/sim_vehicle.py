"""``soarguide sim-vehicle``: the simulated glider autopilot (MAVLink + camera frames)."""

from __future__ import annotations

import argparse
import sys

from soarguide.closedloop import DEFAULT_WORLD
from soarguide.settings import ConfigError, Settings
from soarguide.simulation.scenario import load_scenario
from soarguide.simvehicle.server import SimVehicleConfig, main_sim_vehicle


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default=str(DEFAULT_WORLD), help="world file (scenario TOML format)")
    parser.add_argument("--speedup", type=float, default=10.0, help="simulated seconds per wall second")
    parser.add_argument("--port", type=int, default=14540, help="UDP port the MAVLink stream is sent to on 127.0.0.1")
    parser.add_argument("--frame-port", type=int, default=14640, help="TCP port of the camera frame link on 127.0.0.1")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                        help="px4: no SOAR_* params, soaring stand-in in all modes; ardupilot: SOAR_* params, "
                             "ArduSoar only in AUTO (MISSION)")
    parser.add_argument("--max-sim-s", type=float, default=1e9, help="stop after this many simulated seconds")


def run(args: argparse.Namespace, settings: Settings) -> int:
    try:
        world = load_scenario(args.world)
    except ConfigError as exc:
        print(f"soarguide: world error: {exc}", file=sys.stderr)
        return 2
    if not 0.1 <= args.speedup <= 200:
        print("soarguide: --speedup must be between 0.1 and 200", file=sys.stderr)
        return 2
    return main_sim_vehicle(world, SimVehicleConfig(port=args.port, frame_port=args.frame_port,
                                                    speedup=args.speedup, max_sim_s=args.max_sim_s,
                                                    profile=args.autopilot))
