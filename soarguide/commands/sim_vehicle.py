"""``soarguide sim-vehicle``: the simulated glider autopilot (MAVLink + camera frames)."""

from __future__ import annotations

import argparse
import sys

from soarguide.closedloop import DEFAULT_WORLD
from soarguide.commands import port_problem
from soarguide.settings import ConfigError, Settings
from soarguide.sim.scenario import load_scenario
from soarguide.sim.server import SimVehicleConfig, main_sim_vehicle


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default=str(DEFAULT_WORLD), help="world file (scenario TOML format)")
    parser.add_argument("--speedup", type=float, default=10.0, help="simulated seconds per wall second")
    parser.add_argument("--port", type=int, default=14540, help="UDP port the MAVLink stream is sent to on 127.0.0.1")
    parser.add_argument("--frame-port", type=int, default=14640, help="TCP port of the camera frame link on 127.0.0.1")
    parser.add_argument("--gcs-port", type=int, default=None,
                        help="also send a MAVLink stream to 127.0.0.1:PORT for a ground station (like SITL --out)")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                        help="px4: PX4 fixed-wing (no soaring controller); ardupilot: ArduPlane with ArduSoar "
                             "(SOAR_* parameters, THERMAL mode from AUTO, FBWB and CRUISE)")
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
    ports = [p for p in (args.port, args.frame_port, args.gcs_port) if p is not None]
    if any(not 1 <= p <= 65535 for p in ports):
        print("soarguide: ports must be between 1 and 65535", file=sys.stderr)
        return 2
    if args.gcs_port is not None and args.gcs_port == args.port:
        print("soarguide: --gcs-port must differ from --port", file=sys.stderr)
        return 2
    problem = port_problem("127.0.0.1", args.frame_port, "--frame-port N")
    if problem:
        print(f"soarguide: the camera frame link {problem}", file=sys.stderr)
        return 2
    return main_sim_vehicle(world, SimVehicleConfig(port=args.port, frame_port=args.frame_port, gcs_port=args.gcs_port,
                                                    speedup=args.speedup, max_sim_s=args.max_sim_s,
                                                    profile=args.autopilot))
