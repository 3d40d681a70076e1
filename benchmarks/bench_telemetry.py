"""The telemetry rates soarguide actually receives from the autopilot emulator.

    python benchmarks/bench_telemetry.py [--autopilot px4|ardupilot] [--speedup K] [--seconds S]

Connects ``MavsdkVehicle`` to ``soarguide sim-vehicle`` as the app does (it asks for position and attitude
at 10 Hz, VFR_HUD at 4 Hz), releases the glider, and counts what arrives over S wall seconds.  Prints:

    autopilot=... speedup=... pose_hz=... position_hz=... per_flight_s_pose_hz=...

pose_hz counts poses appended (one per position, heading or attitude sample); position_hz counts
GLOBAL_POSITION_INT-derived samples; both per wall second.  per_flight_s_pose_hz divides by flight seconds
(wall seconds times the speed-up), the rate that matters for placing frames in flight.
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import sys
import time

from soarguide.closedloop import DEFAULT_WORLD, start_sim_vehicle
from soarguide.vehicle.mavsdk_vehicle import MavsdkVehicle, silence_mavsdk_logs


async def measure(port: int, seconds: float) -> tuple[int, int]:
    v = MavsdkVehicle(f"udpin://0.0.0.0:{port}")
    await v.connect()
    v.start_telemetry()
    await asyncio.sleep(3.0)           # rates requested, streams settled
    poses0, pos0 = v.poses.added, v.state.position_samples
    await asyncio.sleep(seconds)
    out = v.poses.added - poses0, v.state.position_samples - pos0
    await v.close()
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args()
    silence_mavsdk_logs()
    sim = start_sim_vehicle(DEFAULT_WORLD, args.speedup, 1e6, autopilot=args.autopilot)
    cam = socket.create_connection(("127.0.0.1", sim.frame_port))     # releases the glider
    try:
        poses, positions = asyncio.run(measure(sim.port, args.seconds))
    finally:
        cam.close()
        sim.stop()
    print(f"autopilot={args.autopilot} speedup={args.speedup:g} pose_hz={poses / args.seconds:.1f} "
          f"position_hz={positions / args.seconds:.1f} "
          f"per_flight_s_pose_hz={poses / args.seconds / args.speedup:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
