"""The app's flight clock agrees with the simulator's speed-up by itself (SIM_SPEEDUP), or refuses to run."""

import asyncio
import subprocess
import sys
import time

import pytest

from soarguide.closedloop import DEFAULT_WORLD, start_sim_vehicle
from soarguide.service import agree_time_scale, run_app
from soarguide.settings import ConfigError, load_settings


def test_agreement_rules():
    default = load_settings(None, [])
    assert agree_time_scale(default, None) == (default, None)              # a real aircraft: configured value
    adopted, note = agree_time_scale(default, 10.0)
    assert adopted.app.time_scale == 10.0 and "SIM_SPEEDUP" in note
    same = load_settings(None, ["app.time_scale=10"])
    assert agree_time_scale(same, 10.0) == (same, None)
    with pytest.raises(ConfigError, match=r"app.time_scale=10"):
        agree_time_scale(load_settings(None, ["app.time_scale=5"]), 10.0)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_run_adopts_the_simulators_speedup(autopilot, tmp_path):
    """`run` against sim-vehicle --speedup 8 with no time_scale set: flight time runs 8x the wall clock."""
    sim = start_sim_vehicle(DEFAULT_WORLD, 8.0, 5000.0, autopilot=autopilot)
    try:
        settings = load_settings(None, [f"vehicle.url=udpin://0.0.0.0:{sim.port}",
                                        f"vehicle.journal_path={tmp_path / 'journal.json'}",
                                        f"app.recordings_dir={tmp_path}", "app.frame_source=tcp://127.0.0.1:1"])
        snap = asyncio.run(run_app(settings, 16.0, web=False))    # 16 flight seconds = 2 wall seconds at 8x
    finally:
        sim.stop()
    assert snap["time"]["time_scale"] == 8.0
    assert any(e["kind"] == "time_scale" for e in snap["events"])
    assert 14.0 <= snap["time"]["flight_s"] <= 30.0


def test_run_refuses_a_mismatched_time_scale(tmp_path):
    sim = start_sim_vehicle(DEFAULT_WORLD, 8.0, 5000.0)
    try:
        out = subprocess.run([sys.executable, "-m", "soarguide", "run", "--no-web",
                              "--set", f"vehicle.url=udpin://0.0.0.0:{sim.port}", "--set", "app.time_scale=3",
                              "--set", f"vehicle.journal_path={tmp_path / 'journal.json'}",
                              "--set", f"app.recordings_dir={tmp_path}"],
                             capture_output=True, text=True, timeout=60)
    finally:
        sim.stop()
    assert out.returncode == 2, out.stderr
    lines = [line for line in out.stderr.splitlines() if line.startswith("soarguide: configuration error")]
    assert len(lines) == 1 and "SIM_SPEEDUP" in lines[0] and "app.time_scale=8" in lines[0]
    assert "Traceback" not in out.stderr


def test_a_deprecated_tcp_url_is_one_line_not_a_stream_of_mavsdk_warnings(tmp_path):
    """tcp:// (nothing listening): one soarguide line about the scheme, MAVSDK's repeats held back, exit 1."""
    out = subprocess.run([sys.executable, "-m", "soarguide", "run", "--no-web",
                          "--set", "vehicle.url=tcp://127.0.0.1:9", "--set", "vehicle.connect_timeout_s=5",
                          "--set", f"vehicle.journal_path={tmp_path / 'journal.json'}",
                          "--set", f"app.recordings_dir={tmp_path}"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    lines = out.stderr.splitlines()
    assert sum("tcpout://127.0.0.1:9" in line and "deprecated" in line for line in lines) == 1
    mavsdk_lines = [line for line in lines if "logger=mavsdk" in line]
    assert len(mavsdk_lines) <= 3, mavsdk_lines             # each distinct text once, not twice a second
    assert lines[-1].startswith("soarguide: no autopilot heard on tcpout://127.0.0.1:9")


@pytest.mark.parametrize("time_scale, flight_s_per_tick", [(1.0, 0.5), (20.0, 0.5), (200.0, 4.0)])
def test_guidance_ticks_every_half_flight_second_up_to_its_wall_floor(time_scale, flight_s_per_tick):
    """At 40x a fixed 0.5 wall s between ticks was 20 flight s: the app could fly through a thermal's edge
    between two looks at the climb, and its first divert moved by 20 s with the machine's load."""
    from soarguide.app import App
    from fakes import FakeVehicle

    app = App(load_settings(None, ["app.plugins=['cloud_divert']", f"app.time_scale={time_scale}"]), FakeVehicle())
    ticks = []
    app.plugins.tick = lambda ctx: ticks.append(time.monotonic()) or []

    async def run_for(wall_s: float) -> None:
        task = asyncio.create_task(app.guide())
        await asyncio.sleep(wall_s)
        app.stop()
        await asyncio.gather(task, return_exceptions=True)

    asyncio.run(run_for(1.2))
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert gaps, "no guidance tick at all"
    median_gap_flight_s = sorted(gaps)[len(gaps) // 2] * time_scale
    assert flight_s_per_tick * 0.8 <= median_gap_flight_s <= flight_s_per_tick * 1.5
