"""The app's detector path (thread vs process executor) and the dashboard's cost, under load.

    python benchmarks/bench_app.py [--frames N] [--offered-fps F]

Everything goes through the app's real FrameSlot -> executor -> sky map path.  Prints one line:

    standalone_fps=...                       the detector alone, frame after frame, no app
    | executor=thread serial_fps=...         one frame handed over, its result awaited, the next: the
                                             path's throughput with nothing queued
      offered_fps=F processed_fps=... dropped_pct=... latency_p50_ms=... latency_p99_ms=...
                                             frames put into the slot at F per second without waiting
                                             (a camera), so frames overwrite each other when the
                                             detector is busy; latency is capture to sky map
    | executor=process ... (the same)
    | loaded: api_state_p50_ms=... api_state_p99_ms=... cpu_pct_no_client=... cpu_pct_ws_5hz=...
                                             the dashboard while frames flow at F per second with the
                                             thread executor and a sky map filled all round; CPU is
                                             the whole process's share of one core over 10 s without,
                                             then with, a 5 Hz WebSocket client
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
from soarguide.sim.render import CloudSprite, render_sky
from soarguide.vehicle.mavsdk_vehicle import VehicleState

SHARED = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "drone-sky" / "frames"


class StubVehicle:
    url = "stub://"

    def __init__(self) -> None:
        self.state = VehicleState(connected=True, alt_rel_m=300, alt_amsl_m=800, heading_deg=0, climb_mps=-0.4,
                                  home=GeoOrigin(47, 8, 500), last_update=time.monotonic(), lat_deg=47, lon_deg=8,
                                  fence_read=True)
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


def _app(executor: str, extra: tuple[str, ...] = ()) -> App:
    return App(load_settings(None, [f"app.executor={executor!r}", "app.plugins=[]", *extra]), StubVehicle())


def _offer(app: App, img: np.ndarray, i: int) -> None:
    # The aircraft turns 5 degrees a frame, so the sky map fills all round.
    app.vehicle.poses.add(Pose(time.monotonic(), (i * 5.0) % 360, alt_m=300))
    app.slot.put(LinkFrame(time.monotonic(), i, img, {}))


async def serial_fps(executor: str, imgs: list[np.ndarray]) -> float:
    """Frames handed over one at a time, each result awaited before the next."""
    app = _app(executor)
    task = asyncio.create_task(app.detect_frames())
    t0 = time.monotonic()
    for i, img in enumerate(imgs):
        _offer(app, img, i)
        while app.frames_processed + app.slot.dropped < i + 1:
            await asyncio.sleep(0.0005)
    fps = len(imgs) / (time.monotonic() - t0)
    app.stop()
    task.cancel()
    app.executor.shutdown(wait=False)
    return fps


async def offered(app: App, imgs: list[np.ndarray], fps: float, seconds: float) -> int:
    """Put frames into the slot at ``fps`` for ``seconds`` without waiting for results; frames offered."""
    t0 = time.monotonic()
    i = 0
    while time.monotonic() - t0 < seconds:
        _offer(app, imgs[i % len(imgs)], i)
        i += 1
        await asyncio.sleep(max(0.0, t0 + i / fps - time.monotonic()))
    return i


async def camera_rate(executor: str, imgs: list[np.ndarray], fps: float) -> dict[str, float]:
    app = _app(executor)
    task = asyncio.create_task(app.detect_frames())
    n = await offered(app, imgs, fps, seconds=len(imgs) / fps)
    await asyncio.sleep(0.5)   # the last frame in flight
    lat = np.asarray(app.latencies_ms)
    out = {"processed_fps": app.frames_processed / (len(imgs) / fps), "dropped_pct": 100.0 * app.slot.dropped / n,
           "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99))}
    app.stop()
    task.cancel()
    app.executor.shutdown(wait=False)
    return out


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


async def dashboard_costs(port: int, imgs: list[np.ndarray], fps: float) -> dict[str, float]:
    from soarguide.web import start_web
    app = _app("thread", ("app.plugins=['cloud_divert']", f"web.port={port}", "web.push_hz=5"))
    app.plugins.broadcast("on_start", app)
    runner = await start_web(app)
    detect = asyncio.create_task(app.detect_frames())
    await offered(app, imgs, fps, seconds=3.0)      # fill the sky map all round before measuring
    feed = asyncio.create_task(offered(app, imgs, fps, seconds=1e9))
    lat = []
    async with aiohttp.ClientSession() as session:
        for _ in range(200):
            t0 = time.perf_counter()
            async with session.get(f"http://127.0.0.1:{port}/api/state") as r:
                await r.read()
            lat.append((time.perf_counter() - t0) * 1000)
        c0, w0 = _cpu_s(), time.monotonic()
        await asyncio.sleep(10.0)
        no_client = (_cpu_s() - c0) / (time.monotonic() - w0) * 100
        ws = await session.ws_connect(f"http://127.0.0.1:{port}/ws")
        c0, w0 = _cpu_s(), time.monotonic()
        while time.monotonic() - w0 < 10.0:
            msg = await ws.receive()
            json.loads(msg.data)
        with_ws = (_cpu_s() - c0) / (time.monotonic() - w0) * 100
        await ws.close()
    feed.cancel()
    app.stop()
    detect.cancel()
    await asyncio.gather(feed, detect, return_exceptions=True)
    await runner.cleanup()
    app.executor.shutdown(wait=False)
    return {"api_state_p50_ms": float(np.percentile(lat, 50)), "api_state_p99_ms": float(np.percentile(lat, 99)),
            "cpu_pct_no_client": no_client, "cpu_pct_ws_5hz": with_ws}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=150)
    p.add_argument("--offered-fps", type=float, default=30.0, help="the camera's rate for the loaded figures")
    args = p.parse_args()
    cv2.setNumThreads(1)
    imgs = frames(args.frames)
    det = create_detector(load_settings().detector)
    t0 = time.monotonic()
    for img in imgs:
        det.detect(img)
    parts = [f"standalone_fps={len(imgs) / (time.monotonic() - t0):.1f}"]
    for executor in ("thread", "process"):
        serial = asyncio.run(serial_fps(executor, imgs))
        cam = asyncio.run(camera_rate(executor, imgs, args.offered_fps))
        parts.append(f"executor={executor} serial_fps={serial:.1f} offered_fps={args.offered_fps:g} "
                     + " ".join(f"{k}={v:.1f}" for k, v in cam.items()))
    loaded = asyncio.run(dashboard_costs(18000 + os.getpid() % 1000, imgs, args.offered_fps))
    parts.append("loaded: " + " ".join(f"{k}={v:.2f}" for k, v in loaded.items()))
    print(" | ".join(parts))


if __name__ == "__main__":
    main()
