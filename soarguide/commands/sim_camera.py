"""``soarguide sim-camera``: the simulated forward camera following a real (SITL) MAVLink vehicle."""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import socket
import sys

from soarguide.settings import Settings

EXIT_BAD_INPUT = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mavlink", default="udpin:0.0.0.0:14560",
                        help="the vehicle's telemetry, a link of its own (pymavlink form): ArduPilot SITL "
                             "`--out udp:127.0.0.1:14560`, PX4 SITL `mavlink start -u 14561 -o 14560 -t 127.0.0.1`")
    parser.add_argument("--world", default=None, help="world file (scenario TOML) whose clouds are placed around "
                                                      "the vehicle's home (default: the demo's world)")
    parser.add_argument("--frame-port", type=int, default=14640, help="TCP port of the camera frame link on 127.0.0.1 "
                                                                    "(the app's app.frame_source=tcp://127.0.0.1:PORT)")
    parser.add_argument("--frame-hz", type=float, default=4.0, help="frames per wall second")


def run(args: argparse.Namespace, settings: Settings) -> int:
    from soarguide.closedloop import DEFAULT_WORLD
    from soarguide.settings import ConfigError
    from soarguide.sim.scenario import load_scenario
    from soarguide.sim.world import world_from_scenario
    from soarguide.sim.follow_camera import FollowCamera

    try:
        world = world_from_scenario(load_scenario(args.world or str(DEFAULT_WORLD)))
    except ConfigError as exc:
        print(f"soarguide: world error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not 0.1 <= args.frame_hz <= 30:
        print("soarguide: --frame-hz must be between 0.1 and 30", file=sys.stderr)
        return EXIT_BAD_INPUT
    with socket.socket() as probe:
        try:
            probe.bind(("127.0.0.1", args.frame_port))
        except OSError as exc:
            print(f"soarguide: --frame-port {args.frame_port} cannot be used ({exc.strerror}); choose another",
                  file=sys.stderr)
            return EXIT_BAD_INPUT
    try:
        camera = FollowCamera(world, args.mavlink, args.frame_port, args.frame_hz)
    except Exception as exc:   # pymavlink: a URL it cannot open (address in use, bad form)
        print(f"soarguide: --mavlink {args.mavlink!r} cannot be opened: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await camera.run(stop, on_ready=lambda: print(json.dumps(
            {"event": "ready", "mavlink": args.mavlink, "frames": f"127.0.0.1:{args.frame_port}"}), flush=True))
    asyncio.run(main())
    print(json.dumps({"event": "summary", "frames": camera.frames,
                      "home": None if camera.home is None else [camera.home.lat_deg, camera.home.lon_deg]}), flush=True)
    return 0
