"""Injected faults: camera, detector, vehicle link, commands, telemetry, configuration, disk."""

import asyncio
import json
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from soarguide.app import App
from soarguide.framelink import LinkFrame, encode_frame
from soarguide.pose import Pose, PoseHistory
from soarguide.settings import load_settings
from soarguide.sim.render import sample_scenes
from soarguide.vehicle.mavsdk_vehicle import MavsdkVehicle
from fakes import FakeVehicle
from conftest import REPO


def make_app(tmp_path, *overrides):
    s = load_settings(None, ["app.plugins=['cloud_divert']", *overrides])
    return App(s, FakeVehicle())


async def _frame_server(port_holder, script):
    """A frame-link server that runs ``script(writer)`` for each connection."""
    async def handle(reader, writer):
        try:
            await script(writer)
        finally:
            writer.close()
    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port_holder.append(server.sockets[0].getsockname()[1])
    return server


def test_camera_stops_sends_garbage_changes_resolution_and_comes_back(tmp_path):
    cumulus = sample_scenes()["cumulus"]
    small = cv2.resize(cumulus, (640, 360))
    connections = []

    async def script(writer):
        connections.append(time.monotonic())
        n = len(connections)
        if n == 1:  # three good frames, then the camera stops
            for i in range(3):
                writer.write(encode_frame(cumulus, {"t": time.monotonic(), "seq": i}))
                await writer.drain()
                await asyncio.sleep(0.05)
        elif n == 2:  # garbage
            writer.write(b"\x00\x00\x00\x05{bad}" + b"\x00" * 10)
            await writer.drain()
        else:  # back, at another resolution
            for i in range(3):
                writer.write(encode_frame(small, {"t": time.monotonic(), "seq": 100 + i}))
                await writer.drain()
                await asyncio.sleep(0.05)
            await asyncio.sleep(5)

    async def go():
        port = []
        server = await _frame_server(port, script)
        app = make_app(tmp_path, f"app.frame_source='tcp://127.0.0.1:{port[0]}'")
        tasks = [asyncio.create_task(app.read_frames()), asyncio.create_task(app.detect_frames())]
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and app.frames_processed < 6:
            await asyncio.sleep(0.05)
        app.stop()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        server.close()
        return app

    app = asyncio.run(go())
    assert app.frames_processed >= 4  # frames from before and after the outage
    kinds = [e["kind"] for e in app.events]
    assert kinds.count("camera_connected") >= 2 and "camera_lost" in kinds
    # Back-off between reconnects: the third connection came after at least two waits.
    assert len(connections) >= 3 and connections[2] - connections[0] >= 1.0


def detect_through_app(app, images, gap_s=0.3):
    """Feed images through the app's real slot -> executor -> sky map path; wait for the last."""
    async def go():
        task = asyncio.create_task(app.detect_frames())
        for i, img in enumerate(images):
            app.slot.put(LinkFrame(time.monotonic(), i, img, {}))
            await asyncio.sleep(gap_s)
        for _ in range(100):
            if app.frames_processed + app.detector_errors >= len(images):
                break
            await asyncio.sleep(0.05)
        app.stop()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
    asyncio.run(go())
    return app


def test_a_bad_frame_is_dropped_and_counted_and_the_next_one_is_processed(tmp_path):
    app = detect_through_app(make_app(tmp_path), [np.zeros((100, 100, 2), np.uint8), sample_scenes()["cumulus"]])
    assert app.detector_errors == 1 and app.frames_processed == 1
    assert any(e["kind"] == "frame_rejected" for e in app.events)


def test_frames_without_a_trusted_pose_stay_out_of_the_sky_map(tmp_path):
    app = make_app(tmp_path)
    app.vehicle.poses = PoseHistory()  # no pose at all
    detect_through_app(app, [sample_scenes()["cumulus"]])
    assert app.frames_processed == 1 and app.sky.frames_dropped_no_pose == 1 and app.sky.evidence.sum() == 0


def test_no_command_is_sent_while_the_link_is_down(tmp_path):
    from soarguide.plugins import Intent

    async def go():
        app = make_app(tmp_path)
        app.vehicle.state.last_update = time.monotonic() - 60  # telemetry a minute old
        ok = await app.execute(Intent("divert", "test", 1000.0, 0.0))
        app.vehicle.state.last_update = time.monotonic()       # the link is back
        ok2 = await app.execute(Intent("divert", "test", 1000.0, 0.0))
        return app, ok, ok2
    app, ok, ok2 = asyncio.run(go())
    assert ok is False and ok2 is True
    assert len(app.vehicle.commands) == 1
    assert any(e["kind"] == "command_skipped" for e in app.events)


def test_a_refused_command_is_not_retried_and_a_busy_one_a_bounded_number_of_times():
    from mavsdk.plugins.action import ActionError, ActionResult
    v = MavsdkVehicle("udpin://0.0.0.0:1", command_retries=3)
    calls = []

    def failing(result):
        async def call():
            calls.append(result)
            raise ActionError(result, "goto_location")
        return call

    assert asyncio.run(v._command("DO_REPOSITION", failing(ActionResult.COMMAND_DENIED))) is False
    assert len(calls) == 1 and v.commands_sent == 1 and v.commands_failed == 1   # DENIED: final, no retry
    assert v.last_outcome == "refused: COMMAND_DENIED"
    calls.clear()
    assert asyncio.run(v._command("DO_REPOSITION", failing(ActionResult.UNSUPPORTED))) is False
    assert len(calls) == 1
    calls.clear()
    assert asyncio.run(v._command("DO_REPOSITION", failing(ActionResult.BUSY))) is False
    assert len(calls) == 3 and v.commands_failed == 3 and v.last_outcome == "gave up after 3 attempts"


def test_a_timed_out_call_is_not_stacked_under_the_next(monkeypatch):
    import soarguide.vehicle.mavsdk_vehicle as mv
    import soarguide.vehicle.commands as commands
    monkeypatch.setattr(commands, "COMMAND_TIMEOUT_S", 0.2)
    v = MavsdkVehicle("udpin://0.0.0.0:1", command_retries=3)
    running = []

    async def slow():
        running.append(1)
        await asyncio.sleep(0.6)
        running.pop()

    async def quick():
        assert not running, "a command started while the previous one was still running"
        return None

    async def go():
        first = await v._command("MISSION_REAIM", slow)
        blocked = await v._command("MISSION_START", quick)     # the slow call is still going: nothing sent
        await asyncio.sleep(0.6)
        after = await v._command("MISSION_START", quick)       # it finished: this one goes
        return first, blocked, after
    assert asyncio.run(go()) == (False, False, True)


def test_telemetry_glitches_are_rejected_and_counted():
    h = PoseHistory(max_speed_mps=100.0)
    assert h.add(Pose(0.0, 10.0, north_m=0.0))
    assert not h.add(Pose(1.0, float("nan")))                 # NaN heading
    assert not h.add(Pose(2.0, 10.0, north_m=5000.0))         # a 5 km jump in 2 s
    assert not h.add(Pose(-1.0, 10.0))                        # time going backwards
    assert h.add(Pose(2.0, 12.0, north_m=30.0))
    assert h.rejected == 3 and len(h) == 2


@pytest.mark.parametrize("text, key", [
    ("[vehicle]\nurl = 5\n", "vehicle.url: expected a string"),
    ("[web]\nport = 70000\n", "web.port: 70000 is above the maximum"),
    ("[app]\nplugins = 'cloud_divert'\n", "app.plugins: expected a list"),
    ("[guidance]\nenabled = 'yes'\n", "guidance.enabled: expected true or false"),
])
def test_invalid_configuration_exits_2_naming_the_key(tmp_path, text, key):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "soarguide", "run", "--config", str(cfg)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and key in proc.stderr and "Traceback" not in proc.stderr


RECORDER_CHILD = r"""
import sys, time
sys.path.insert(0, {plugins!r})
from flight_recorder import FlightRecorder
class Ctx:
    shared = {{}}
    class settings:
        class app:
            recorder_path = {path!r}
            recordings_dir = ""
    def settings_dict(self): return {{}}
    def event(self, kind, message): pass
    def flight_time(self): return time.monotonic() - T0
    class vehicle_state:
        @staticmethod
        def to_dict(): return {{"alt_rel_m": 300.0}}
    class sky:
        @staticmethod
        def snapshot(): return {{}}
T0 = time.monotonic()
r = FlightRecorder(); ctx = Ctx(); r.on_start(ctx)
print("started", flush=True)
while True:
    r.on_tick(ctx); time.sleep(0.02)
"""


def test_sigkill_mid_flight_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "rec.jsonl"
    code = RECORDER_CHILD.format(plugins=str(REPO / "plugins"), path=str(path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "started"
    time.sleep(3.0)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    from soarguide.commands.replay import read_recording
    records, problems = read_recording(str(path))
    assert len(problems) <= 1  # at most a last line cut short
    times = [r["t"] for r in records if "t" in r]
    assert times and max(times) >= 3.0 - 1.0 - 0.3  # killed at ~3 s of flight


def test_a_full_disk_stops_the_recording_not_the_app(tmp_path, caplog):
    import importlib.util
    spec = importlib.util.spec_from_file_location("fr", REPO / "plugins" / "flight_recorder.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rec = mod.FlightRecorder()

    class Full:
        name = "full.jsonl"

        def write(self, _):
            raise OSError(28, "No space left on device")

    rec._fh = Full()
    rec._write({"type": "x"})
    rec._write({"type": "y"})
    assert rec.failed and rec.records == 0
    assert "recorder_stopped" in caplog.text


def test_sigterm_mid_divert_hands_back_and_exits_0_with_a_summary(tmp_path):
    """The demo, stopped by SIGTERM while diverting, hands the vehicle back to its mission and exits 0."""
    import urllib.request
    from soarguide.closedloop import free_port
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "soarguide", "demo", "--speedup", "20", "--set",
                             f"web.port={port}", "--set", f"app.recorder_path='{tmp_path / 'r.jsonl'}'"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=tmp_path)
    line = proc.stdout.readline()
    assert "dashboard at" in line
    deadline, state = time.monotonic() + 30, None
    while time.monotonic() < deadline and state != "DIVERTING":
        time.sleep(0.2)
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=2) as r:
                state = json.loads(r.read())["guidance"]["state"]
        except OSError:
            continue
    assert state == "DIVERTING", "the demo never diverted"
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["commands_sent"] >= 2 and summary["commands_acked"] == summary["commands_sent"]
    assert summary["mode_changes"][-1][1] == "MISSION"    # the vehicle flies its mission again
    assert (tmp_path / "r.jsonl").read_text().rstrip().endswith('}')
    assert os.path.getsize(tmp_path / "r.jsonl") > 0


def test_an_unusable_classifier_model_falls_back_and_says_so(tmp_path):
    bad = tmp_path / "model.json"
    bad.write_text('{"format": "soarguide-tile-classifier", "version": 0}')
    app = make_app(tmp_path, f"detector.classifier.model={bad}")
    assert app.detector.name == "canny_hough"
    events = [e for e in app.events if e["kind"] == "detector_fallback"]
    assert len(events) == 1 and str(bad) in events[0]["message"] and "version 0" in events[0]["message"]
    state = app.snapshot()["detector"]
    assert state["method"] == "canny_hough" and str(bad) in state["fallback_reason"]
    detect_through_app(app, [sample_scenes()["cumulus"]])   # and it still sees clouds
    assert app.frames_processed == 1 and app.last_quadrants


def test_demo_with_its_port_taken_says_which_setting_to_change(tmp_path):
    import socket as _socket
    from soarguide.closedloop import free_port
    port = free_port()
    with _socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        out = subprocess.run([sys.executable, "-m", "soarguide", "demo", "--set", f"web.port={port}"],
                             capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 2
    assert out.stdout == "" and "--set web.port" in out.stderr and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("source", ["9", "/nonexistent/camera.mp4"])
def test_a_missing_camera_is_one_soarguide_line(tmp_path, capfd, source):
    """No camera at index 9 / no such file: one camera_unavailable event, retried quietly, no OpenCV noise."""
    async def go():
        app = make_app(tmp_path, f"app.frame_source='{source}'")
        task = asyncio.create_task(app.read_frames())
        await asyncio.sleep(2.0)          # the first try and at least two retries (0.5 s, 1 s back-off)
        app.stop()
        await asyncio.gather(task, return_exceptions=True)
        return app

    app = asyncio.run(go())
    unavailable = [e for e in app.events if e["kind"] == "camera_unavailable"]
    assert len(unavailable) == 1 and source in unavailable[0]["message"]
    assert not app.frame_source_ok
    err = capfd.readouterr().err
    assert "WARN:" not in err and "ERROR:" not in err and "global " not in err, err


def test_an_overview_orbit_on_ardupilot_is_handed_back_to_auto(tmp_path):
    """The orbit puts ArduPilot in GUIDED; resuming must fly the mission again, not only restore it."""
    from fakes import FakeArduPilot
    from soarguide.plugins import Intent
    s = load_settings(None, ["app.plugins=['cloud_divert']"])
    vehicle = FakeArduPilot()
    app = App(s, vehicle)

    async def go():
        assert await app.execute(Intent("orbit", "360 deg overview", 100.0, 0.0))
        assert vehicle.state.firmware_mode == "GUIDED"
        assert await app.execute(Intent("resume", "overview done"))
    asyncio.run(go())
    kinds = [c[0] for c in vehicle.commands]
    assert kinds == ["reposition", "restore", "resume"]
    assert vehicle.state.firmware_mode == "AUTO"
    assert app.authority.override is None          # its own change, not taken for an operator's


def test_a_search_divert_on_ardupilot_carries_its_radius(tmp_path):
    from fakes import FakeArduPilot
    from soarguide.plugins import Intent
    vehicle = FakeArduPilot()
    app = App(load_settings(None, ["app.plugins=['cloud_divert']"]), vehicle)
    asyncio.run(app.execute(Intent("divert", "search", 500.0, 0.0, data={"search_radius_m": 150.0})))
    assert vehicle.commands[0][0] == "reaim" and vehicle.commands[0][-1] == 150.0


def test_a_bad_model_is_said_once_even_when_a_command_builds_two_detectors(tmp_path, samples_dir):
    """detect builds a detector for stills and one for videos: the fallback warning was printed twice."""
    import subprocess
    bad = tmp_path / "model.json"
    bad.write_text("not a model")
    out = subprocess.run([sys.executable, "-m", "soarguide", "detect", str(samples_dir / "clear.jpg"), "--set",
                          f"detector.classifier.model='{bad}'"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stderr.count("detector_fallback") == 1


def test_after_the_flight_is_over_the_camera_closing_is_not_an_outage(tmp_path):
    """fly-sim said 'engine-off flight over ... the run stops', then 'camera_lost ... reconnecting'."""
    async def go():
        async def close_at_once(writer):
            return
        port_holder: list = []
        server = await _frame_server(port_holder, close_at_once)
        app = make_app(tmp_path, f"app.frame_source='tcp://127.0.0.1:{port_holder[0]}'")
        app.frame_source_ok = True
        app.event("flight_over", "engine-off flight over after 400 s; the run stops")
        task = asyncio.create_task(app.read_frames())
        await asyncio.sleep(1.5)
        app.stop()
        await asyncio.wait_for(task, 15)
        server.close()
        return [e["kind"] for e in app.events]
    kinds = asyncio.run(go())
    assert "camera_lost" not in kinds and "camera_unavailable" not in kinds
