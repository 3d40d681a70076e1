"""Soak: a long closed-loop simulated flight with the dashboard connected.

    python benchmarks/soak.py [--sim-seconds 3600] [--speedup 30]

Runs sim-vehicle and the app (with the dashboard and a WebSocket client
reading every push) for the given simulated time, sampling the app
process's RSS, open file descriptors, asyncio tasks and detector latency
every 10 wall seconds.  Prints the samples and one summary line:

    rss_start_mb=... rss_end_mb=... rss_max_mb=... fds_start=... fds_end=... tasks_start=... tasks_end=...
    latency_p50_ms=... latency_p99_ms=... first_half_p50_ms=... second_half_p50_ms=... frames=... ws_messages=...

The world is the built-in one; the glider climbs in its thermal and may
reach SOAR_ALT_MIN before the hour is over (the app keeps running with the
landed vehicle, which is part of what a soak should see).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time

import aiohttp
import numpy as np

from soarguide.closedloop import DEFAULT_WORLD, closed_loop_settings, free_port, start_sim_vehicle
from soarguide.service import run_app
from soarguide.settings import load_settings
from soarguide.sim.scenario import load_scenario


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--sim-seconds", type=float, default=3600.0)
    p.add_argument("--speedup", type=float, default=30.0)
    args = p.parse_args()
    world = load_scenario(str(DEFAULT_WORLD))
    port = free_port()
    rec = os.path.join(tempfile.mkdtemp(), "soak.jsonl")
    base = load_settings(None, [f"web.port={port}", f"app.recorder_path={rec!r}"])
    sim = start_sim_vehicle(DEFAULT_WORLD, args.speedup, max_sim_s=args.sim_seconds + 10)
    settings = closed_loop_settings(base, sim, args.speedup, world)
    samples: list[dict] = []
    ws_count = [0]
    holder: dict = {}

    async def watch() -> None:
        await asyncio.sleep(3.0)
        async with aiohttp.ClientSession() as session:
            ws = await session.ws_connect(f"http://127.0.0.1:{port}/ws")

            async def reader() -> None:
                async for msg in ws:
                    json.loads(msg.data)
                    ws_count[0] += 1
            task = asyncio.create_task(reader())
            while "app" in holder and not holder["app"]._stop.is_set():
                app = holder["app"]
                lat = sorted(app.latencies_ms)
                samples.append({"wall": round(time.monotonic(), 1), "flight_s": round(app.flight_time()),
                                "rss_mb": round(rss_mb(), 1), "fds": fds(), "tasks": len(asyncio.all_tasks()),
                                "latency_p50_ms": round(lat[len(lat) // 2], 1) if lat else None,
                                "frames": app.frames_processed})
                print(json.dumps(samples[-1]), flush=True)
                await asyncio.sleep(10.0)
            task.cancel()
            await ws.close()

    async def go() -> None:
        def ready(app) -> None:
            holder["app"] = app
            asyncio.get_running_loop().create_task(watch())
        await run_app(settings, args.sim_seconds, web=True, on_ready=ready)

    all_latencies: list[float] = []
    try:
        asyncio.run(go())
        all_latencies = list(holder["app"].latencies_ms)
    finally:
        summary = sim.stop()
    if len(samples) < 2:
        print("soak: too short to measure", file=sys.stderr)
        return 1
    half = len(samples) // 2
    p50s = [s["latency_p50_ms"] for s in samples if s["latency_p50_ms"] is not None]
    lat = np.array(all_latencies) if all_latencies else np.array([np.nan])
    print(f"rss_start_mb={samples[1]['rss_mb']} rss_end_mb={samples[-1]['rss_mb']} "
          f"rss_max_mb={max(s['rss_mb'] for s in samples)} fds_start={samples[1]['fds']} fds_end={samples[-1]['fds']} "
          f"tasks_start={samples[1]['tasks']} tasks_end={samples[-1]['tasks']} "
          f"latency_p50_ms={np.nanpercentile(lat, 50):.1f} latency_p99_ms={np.nanpercentile(lat, 99):.1f} "
          f"first_half_p50_ms={np.median(p50s[:half]):.1f} second_half_p50_ms={np.median(p50s[half:]):.1f} "
          f"frames={samples[-1]['frames']} ws_messages={ws_count[0]} sim_flight_time_s={summary.get('flight_time_s')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
