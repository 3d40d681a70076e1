"""The app's detector path (thread vs process executor) and the dashboard's cost.

    python benchmarks/bench_app.py [--frames N]

Feeds frames through the app's real FrameSlot -> executor -> sky map path
as fast as the detector takes them, for each executor, then measures
/api/state latency and the CPU share of a 5 Hz WebSocket client.  Prints:

    executor=thread fps=... | executor=process fps=... | standalone_fps=... |
    api_state_p50_ms=... api_state_p99_ms=... ws_5hz_cpu_pct=...
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import resource
import time
from pathlib import Path

import aiohttp
import cv2
import numpy as np

from soarguide.app import App
from soarguide.detector import create_detector
from soarguide.framelink import LinkFrame
from soarguide.geo import GeoOrigin
from soarguide.pose import Pose, PoseHistory
from soarguide.settings import load_settings
from soarguide.synthetic import CloudSprite, render_sky
from soarguide.vehicle.mavsdk_vehicle import VehicleState

SHARED = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "drone-sky" / "frames"


class StubVehicle:
    url = "stub://"

    def __init__(self) -> None:
        self.state = VehicleState(connected=True, alt_rel_m=300, alt_amsl_m=800, heading_deg=0, climb_mps=-0.4,
                                  home=GeoOrigin(47, 8, 500), last_update=time.monotonic(), lat_deg=47, lon_deg=8)
        self.poses = PoseHistory()
        self.commands_sent = self.commands_acked = 0

    async def read_soaring_params(self):
        return {}


def frames(n: int) -> list[np.ndarray]:
    if SHARED.is_dir():
        paths = sorted(SHARED.iterdir())[:: max(1, len(list(SHARED.iterdir())) // n)][:n]
        out = []
        for p in paths:
            img = cv2.imread(str(p))
            out.append(np.vstack([img, np.zeros((576 - img.shape[0], 1024, 3), np.uint8)]))
        return out
    rng = np.random.default_rng(0)
    return [render_sky(1024, 576, [CloudSprite(rng.uniform(100, 900), rng.uniform(50, 350), 90)], seed=i)
            for i in range(n)]


async def detector_fps(executor: str, imgs: list[np.ndarray]) -> float:
    s = load_settings(None, [f"app.executor={executor!r}", "app.plugins=[]"])
    app = App(s, StubVehicle())
    task = asyncio.create_task(app.detect_frames())
    t0 = time.monotonic()
    for i, img in enumerate(imgs):
        app.vehicle.poses.add(Pose(time.monotonic(), (i * 5.0) % 360, alt_m=300))
        app.slot.put(LinkFrame(time.monotonic(), i, img, {}))
        while app.frames_processed + app.slot.dropped < i + 1:
            await asyncio.sleep(0.0005)  # a real camera does not spin either
    fps = len(imgs) / (time.monotonic() - t0)
    app.stop()
    task.cancel()
    app.executor.shutdown(wait=False)
    return fps


async def dashboard_costs(port: int) -> tuple[float, float, float]:
    from soarguide.web import start_web
    s = load_settings(None, ["app.plugins=['cloud_divert']", f"web.port={port}", "web.push_hz=5"])
    app = App(s, StubVehicle())
    app.plugins.broadcast("on_start", app)
    runner = await start_web(app)
    lat = []
    async with aiohttp.ClientSession() as session:
        for _ in range(200):
            t0 = time.perf_counter()
            async with session.get(f"http://127.0.0.1:{port}/api/state") as r:
                await r.read()
            lat.append((time.perf_counter() - t0) * 1000)
        ws = await session.ws_connect(f"http://127.0.0.1:{port}/ws")
        r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        n = 0
        while time.monotonic() - w0 < 10.0:
            msg = await ws.receive()
            json.loads(msg.data)
            n += 1
        r1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        await ws.close()
    await runner.cleanup()
    cpu = (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime) / (w1 - w0) * 100
    return float(np.percentile(lat, 50)), float(np.percentile(lat, 99)), cpu


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=150)
    args = p.parse_args()
    cv2.setNumThreads(1)
    imgs = frames(args.frames)
    det = create_detector(load_settings().detector)
    t0 = time.monotonic()
    for img in imgs:
        det.detect(img)
    standalone = len(imgs) / (time.monotonic() - t0)
    thread = asyncio.run(detector_fps("thread", imgs))
    process = asyncio.run(detector_fps("process", imgs))
    p50, p99, cpu = asyncio.run(dashboard_costs(18000 + os.getpid() % 1000))
    print(f"executor=thread fps={thread:.1f} | executor=process fps={process:.1f} | standalone_fps={standalone:.1f} | "
          f"api_state_p50_ms={p50:.2f} api_state_p99_ms={p99:.2f} ws_5hz_cpu_pct={cpu:.1f}")


if __name__ == "__main__":
    main()
