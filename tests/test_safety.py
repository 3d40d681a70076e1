"""Safety on each emulated firmware, watched from a ground-station link.

- an operator's RTL mid-divert: no further flight command from soarguide, the aircraft stays in RTL;
- a 5-item mission with a DO_JUMP: identical item by item after diverts and hand-backs, and the
  operator's current item restored (on ArduPilot the DO_JUMP is renumbered while the divert waypoint is in);
- soarguide killed with SIGKILL mid-divert and restarted: the mission is restored, with an event;
- stopping while THERMALLING on PX4 takes the aircraft out of Hold;
- a second soarguide on the same link refuses to start.
"""

import asyncio
import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from groundstation import GroundStation, item_tuple, mav
from soarguide.closedloop import DEFAULT_WORLD, closed_loop_settings, free_port, start_sim_vehicle
from soarguide.service import run_app
from soarguide.settings import load_settings
from soarguide.sim.scenario import load_scenario

SPEEDUP = 20.0
# Commands that change how the aircraft flies (anything else, like a REQUEST_MESSAGE, is harmless).
FLIGHT_COMMANDS = {mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_DO_REPOSITION, mav.MAV_CMD_MISSION_START,
                   mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, mav.MAV_CMD_DO_ORBIT, mav.MAV_CMD_COMPONENT_ARM_DISARM,
                   mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_CMD_NAV_LOITER_UNLIM, mav.MAV_CMD_NAV_WAYPOINT}
LAT0, LON0 = 473977000, 85456000
DEG_PER_M_E7 = 1e7 / 111_195.0


def operator_mission(home_item: bool) -> list[tuple]:
    """North toward F: two waypoints, DO_JUMP back to the first once, one more, then loiter at F."""
    rel, first = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (1 if home_item else 0)
    wp = lambda north_m, alt: (rel, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, LAT0 + int(north_m * DEG_PER_M_E7), LON0, alt)
    items = [wp(4000, 250.0), wp(6000, 240.0), (mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_JUMP, first, 1, 0, 0, 0, 0, 0.0),
             wp(8000, 230.0), (rel, mav.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 80, 0, LAT0 + int(10000 * DEG_PER_M_E7), LON0, 220.0)]
    return ([(mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, LAT0, LON0, 488.0)] + items) if home_item else items


class Flight:
    """The emulator with a ground station on its second link, the operator's mission uploaded and flying."""

    def __init__(self, autopilot: str, tmp_path, speedup: float = SPEEDUP, relay: bool = False) -> None:
        self.autopilot = autopilot
        self.speedup = speedup
        gcs_port = free_port(socket.SOCK_DGRAM)
        self.gcs = GroundStation(gcs_port)
        self.relay = None
        port = None
        if relay:   # the app's link through a relay the test can cut (tests/udp_relay.py)
            from udp_relay import UdpRelay
            port, app_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
            self.relay = UdpRelay(port, app_port)
        self.sim = start_sim_vehicle(DEFAULT_WORLD, speedup, 5000.0, autopilot=autopilot, gcs_port=gcs_port,
                                     port=port)
        assert self.gcs.wait_heartbeat() is not None
        assert self.gcs.upload_mission(operator_mission(autopilot == "ardupilot")) == mav.MAV_MISSION_ACCEPTED
        assert self.gcs.command_long(mav.MAV_CMD_MISSION_START).result == mav.MAV_RESULT_ACCEPTED
        self.mission = [item_tuple(m) for m in self.gcs.download_mission()]
        self.journal = str(tmp_path / "journal.json")
        self.settings = closed_loop_settings(
            load_settings(None, [f"app.recorder_path={str(tmp_path / 'rec.jsonl')!r}"]), self.sim, speedup,
            load_scenario(str(DEFAULT_WORLD)))
        if relay:
            self.settings = dataclasses.replace(self.settings, vehicle=dataclasses.replace(
                self.settings.vehicle, url=f"udpin://0.0.0.0:{app_port}"))

    def current(self) -> int:
        return self.gcs.request(lambda: None, "MISSION_CURRENT").seq

    def app_actions(self, since: float = 0.0) -> list:
        return [a for a in self.summary["actions"]["app"] if a[0] >= since]

    def close(self) -> None:
        self.summary = self.sim.stop()
        self.gcs.close()
        if self.relay is not None:
            self.relay.close()

    def on_board(self) -> list:
        return [item_tuple(m) for m in self.gcs.download_mission_retrying()]


async def until(cond, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        await asyncio.sleep(0.05)
    return False


def run_scripted(settings, script) -> dict:
    """Run the app in this process with ``script(app)`` alongside; the script stops the app.  A script that
    fails (an assertion, a timeout) stops the app too and its error is raised here: without that the app
    ran on with nobody to stop it and the test hung instead of failing (seen under load)."""
    failure: list[BaseException] = []

    def ready(app):
        async def guarded():
            try:
                await script(app)
            except BaseException as exc:
                failure.append(exc)
                app.stop()
        asyncio.get_running_loop().create_task(guarded())
    snap = asyncio.run(run_app(settings, None, web=False, on_ready=ready))
    if failure:
        raise failure[0]
    return snap


def run_with(flight: Flight, script) -> dict:
    return run_scripted(flight.settings, script)


def diverted(app) -> bool:
    return any(c["kind"] == "divert" and c["ok"] for c in app.commands_log)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_operator_rtl_mid_divert_stops_every_command_and_keeps_the_mission(tmp_path, autopilot):
    f = Flight(autopilot, tmp_path)
    seen: dict = {}
    try:
        async def script(app):
            loop = asyncio.get_running_loop()
            assert await until(lambda: diverted(app), 60), "no divert"
            with f.gcs._lock:   # the operator's current item when soarguide diverted
                px4_current = f.gcs.messages["MISSION_CURRENT"][-1][1].seq
            seen["current_before"] = app.vehicle._original_current if autopilot == "ardupilot" else px4_current
            if autopilot == "ardupilot":
                during = await loop.run_in_executor(None, f.gcs.download_mission_retrying)
                seen["during"] = [item_tuple(m) for m in during]
            await asyncio.sleep(1.0)
            seen["t_rtl"] = time.monotonic()
            ack = await loop.run_in_executor(None, f.gcs.set_mode, "RTL")
            seen["rtl_ack"] = ack.result
            await asyncio.sleep(6.0)                   # two simulated minutes of RTL with soarguide running
            seen["events"] = [e["kind"] for e in app.events]
            app.stop()
        run_with(f, script)
        mission_after = [item_tuple(m) for m in f.gcs.download_mission()]
        current_after = f.current()
        modes = list(f.gcs.modes)
    finally:
        f.close()
    assert seen["rtl_ack"] == mav.MAV_RESULT_ACCEPTED
    assert "operator_override" in seen["events"]
    flight_commands = [a for a in f.app_actions(seen["t_rtl"] + 0.3)
                       if a[1] == "SET_MODE" or (a[1] in ("COMMAND_LONG", "COMMAND_INT") and a[2] in FLIGHT_COMMANDS)]
    assert flight_commands == [], f"soarguide commanded after the operator's RTL: {flight_commands}"
    assert modes[-1] == "RTL"                           # nobody took the aircraft out of RTL, shutdown included
    assert mission_after == f.mission                    # the operator's mission, item by item
    if autopilot == "ardupilot":
        during = seen["during"]
        assert len(during) == len(f.mission) + 1         # the divert waypoint was in...
        jump = next(m for m in during if m[2] == mav.MAV_CMD_DO_JUMP)
        target = during[int(jump[4])]
        assert (target[8], target[9]) == (f.mission[1][8], f.mission[1][9])   # ...and the DO_JUMP still hit WP1
    assert current_after == seen["current_before"]       # the operator's current item


def test_denied_divert_is_not_retried_and_not_flown(tmp_path):
    """A divert the vehicle refuses: one attempt, and guidance does not go on as if it had diverted."""
    from fakes import FakeVehicle
    from soarguide.app import App
    from soarguide.guidance import State
    from soarguide.plugins import Intent

    async def go():
        app = App(load_settings(None, ["app.plugins=['cloud_divert']"]), FakeVehicle(accept=False))
        app.plugins.broadcast("on_start", app.plugin_ctx)
        machine = app.shared["guidance"]
        machine.state = State.DIVERTING           # as cloud_divert is when it has just proposed this target
        machine.target_pos = (1500.0, 300.0)
        intent = Intent("divert", "test target", 1500.0, 300.0, source="cloud_divert", data={"new_target": True})
        ok = await app._run_command(intent)
        for _ in range(4):                        # later ticks: nothing more is sent for it
            for i in app.plugins.tick(app.plugin_ctx):
                await app._run_command(i)
        return app, machine, ok
    app, machine, ok = asyncio.run(go())
    assert ok is False and len(app.vehicle.commands) == 1    # one attempt
    assert machine.state == State.IDLE and machine.diversions == 0
    assert (1500.0, 300.0) in machine.visited                # set aside, not retried at once
    assert any(e["kind"] == "divert_failed" for e in app.events)


def test_stop_while_thermalling_on_px4_leaves_hold(tmp_path):
    f = Flight("px4", tmp_path)
    seen: dict = {}
    try:
        async def script(app):
            ok = await until(lambda: app.shared.get("guidance") is not None and
                             app.shared["guidance"].state.value == "THERMALLING", 90)
            seen["thermalling"] = ok
            seen["mode_then"] = f.gcs.modes[-1]
            app.stop()
        run_with(f, script)
        time.sleep(1.0)
        modes = list(f.gcs.modes)
    finally:
        f.close()
    assert seen["thermalling"], "guidance never reached THERMALLING"
    assert seen["mode_then"] == "LOITER"
    assert modes[-1] == "MISSION"


def _soarguide_run(f: Flight, tmp_path, log_name: str, *extra: str) -> subprocess.Popen:
    s = f.settings
    cmd = [sys.executable, "-m", "soarguide", "run", "--no-web", "--log-level", "info",
           "--set", f"vehicle.url='{s.vehicle.url}'", "--set", f"app.frame_source='{s.app.frame_source}'",
           "--set", f"app.time_scale={f.speedup}", "--set", f"vehicle.journal_path='{f.journal}'",
           "--set", f"app.destination_north_m={s.app.destination_north_m}",
           "--set", f"ranking.cloud_base_agl_m={s.ranking.cloud_base_agl_m}",
           "--set", f"app.recorder_path='{tmp_path / (log_name + '.jsonl')}'", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(tmp_path / log_name, "w"), text=True)


def test_sigkill_mid_divert_then_restart_restores_the_mission(tmp_path):
    f = Flight("ardupilot", tmp_path, speedup=5.0)   # slow enough that the glide outlasts two app starts
    try:
        first = _soarguide_run(f, tmp_path, "first.log")
        deadline = time.monotonic() + 60
        edited = None
        while time.monotonic() < deadline and first.poll() is None:
            count = f.gcs.request(lambda: f.gcs.conn.mav.mission_request_list_send(1, 1, 0), "MISSION_COUNT")
            if count is not None and count.count == len(f.mission) + 1:
                edited = count.count
                break
            time.sleep(0.3)
        assert edited, "soarguide never edited the mission"
        os.kill(first.pid, signal.SIGKILL)
        first.wait()
        assert os.path.exists(f.journal)                                  # on disk before the first edit
        assert len(f.gcs.download_mission()) == len(f.mission) + 1        # the aircraft still carries the edit

        # Restarted watching only, so that nothing edits the mission again while it is compared.
        second = _soarguide_run(f, tmp_path, "second.log", "--set", "guidance.enabled=false")
        deadline = time.monotonic() + 30
        restored = False
        while time.monotonic() < deadline and not restored:
            time.sleep(0.5)
            try:
                restored = [item_tuple(m) for m in f.gcs.download_mission()] == f.mission
            except AssertionError:   # the mission changed under this download (the restore): read it again
                continue
        second.send_signal(signal.SIGTERM)
        second.wait(timeout=30)
        log = (tmp_path / "second.log").read_text()
    finally:
        f.close()
    assert restored
    assert "event=mission_journal" in log and "restored" in log
    assert not os.path.exists(f.journal)


def test_a_second_soarguide_on_the_same_link_refuses(tmp_path):
    from soarguide.vehicle.lock import LinkInUse, acquire
    url = f"udpin://0.0.0.0:{free_port(socket.SOCK_DGRAM)}"
    held = acquire(url)
    try:
        with pytest.raises(LinkInUse, match="already using the vehicle link"):
            acquire(url)
        out = subprocess.run([sys.executable, "-m", "soarguide", "run", "--no-web", "--set", f"vehicle.url='{url}'"],
                             capture_output=True, text=True, timeout=60)
        port = free_port()
        with_web = subprocess.run([sys.executable, "-m", "soarguide", "run", "--set", f"vehicle.url='{url}'",
                                   "--set", f"web.port={port}"], capture_output=True, text=True, timeout=60)
    finally:
        held.close()
    assert out.returncode == 1 and "already using the vehicle link" in out.stderr
    # Refused: no line announcing a dashboard that never existed
    assert with_web.returncode == 1 and "dashboard" not in with_web.stderr
    acquire(url).close()   # released with its holder


def test_the_frame_of_reference_is_the_autopilots_home(tmp_path):
    """Connected while the glider is already 1 km out: home is HOME_POSITION, not the first position heard."""
    from soarguide.vehicle.mavsdk_vehicle import MavsdkVehicle
    for autopilot in ("px4", "ardupilot"):
        sim = start_sim_vehicle(DEFAULT_WORLD, 20.0, 5000.0, autopilot=autopilot)
        cam = socket.create_connection(("127.0.0.1", sim.frame_port))   # releases the glider
        try:
            time.sleep(4.0)                                             # 80 s of flight, about 1 km north

            async def go():
                v = MavsdkVehicle(f"udpin://0.0.0.0:{sim.port}")
                await v.connect()
                v.start_telemetry()
                ok = await until(lambda: v.state.home is not None and v.poses.latest is not None, 15)
                state, pose = v.state, v.poses.latest
                await v.close()
                return ok, state, pose
            ok, state, pose = asyncio.run(go())
        finally:
            cam.close()
            sim.stop()
        assert ok, autopilot
        assert (state.home.lat_deg, state.home.lon_deg) == pytest.approx((47.3977, 8.5456), abs=1e-6), autopilot
        assert state.home_source == "autopilot HOME_POSITION"
        assert pose.north_m > 800.0, autopilot                          # positions are relative to that home


def test_plugins_cannot_reach_the_vehicle(tmp_path):
    """A plugin gets a narrow context: reaching for the vehicle fails (and disables it); nothing is sent."""
    from fakes import FakeVehicle
    from soarguide.app import App

    class Sneaky:
        name = "sneaky"

        def on_tick(self, ctx):
            ctx.vehicle.reposition(0.0, 0.0, 0.0)     # not there
            return []

    app = App(load_settings(None, ["app.plugins=['cloud_divert']"]), FakeVehicle())
    app.plugins.plugins.append(Sneaky())
    assert app.plugins.tick(app.plugin_ctx) == []
    assert "sneaky" in app.plugins.disabled and app.vehicle.commands == []
    state = app.plugin_ctx.vehicle_state
    state.armed = False                                 # a copy: the app's own state is untouched
    assert app.vehicle.state.armed is True


def test_soar_enable_is_read_and_followed(tmp_path):
    """ArduPlane with SOAR_ENABLE = 0 (set from the ground station): soarguide reads it and does not divert."""
    gcs_port = free_port(socket.SOCK_DGRAM)
    gcs = GroundStation(gcs_port)
    sim = start_sim_vehicle(DEFAULT_WORLD, SPEEDUP, 5000.0, autopilot="ardupilot", gcs_port=gcs_port)
    try:
        assert gcs.wait_heartbeat() is not None
        echo = gcs.request(lambda: gcs.conn.mav.param_set_send(1, 1, b"SOAR_ENABLE", 0, mav.MAV_PARAM_TYPE_INT8),
                           "PARAM_VALUE", lambda m: m.param_id == "SOAR_ENABLE")
        assert echo.param_value == 0.0
        settings = closed_loop_settings(load_settings(None, [f"app.recorder_path={str(tmp_path / 'r.jsonl')!r}"]),
                                        sim, SPEEDUP, load_scenario(str(DEFAULT_WORLD)))
        seen = {}

        async def script(app):
            await asyncio.sleep(4.0)                  # 80 s of flight with the cloud in view
            seen["soar"] = dict(app.vehicle.state.soar_params)
            seen["why"] = app.authority.may_divert().reason
            app.stop()
        snap = run_scripted(settings, script)
    finally:
        summary = sim.stop()
        gcs.close()
    assert seen["soar"]["SOAR_ENABLE"] == 0.0
    assert "SOAR_ENABLE is 0" in seen["why"]
    assert snap["vehicle"]["commands_sent"] == 0 and summary["mode_changes"] == []


@pytest.mark.parametrize("autopilot, params", [
    ("ardupilot", [(b"FENCE_ENABLE", 1, mav.MAV_PARAM_TYPE_INT8), (b"FENCE_TYPE", 6, mav.MAV_PARAM_TYPE_INT8),
                   (b"FENCE_RADIUS", 1000.0, mav.MAV_PARAM_TYPE_REAL32)]),   # ArduPlane default: polygon only
    ("px4", [(b"GF_MAX_HOR_DIST", 1000.0, mav.MAV_PARAM_TYPE_REAL32)]),
])
def test_the_autopilots_own_fence_bounds_the_diverts(tmp_path, autopilot, params):
    """A 1 km fence set on the autopilot: the 2.2 km cloud is vetoed, nothing is commanded."""
    gcs_port = free_port(socket.SOCK_DGRAM)
    gcs = GroundStation(gcs_port)
    sim = start_sim_vehicle(DEFAULT_WORLD, SPEEDUP, 5000.0, autopilot=autopilot, gcs_port=gcs_port)
    try:
        assert gcs.wait_heartbeat() is not None
        for name, value, ptype in params:
            assert gcs.request(lambda: gcs.conn.mav.param_set_send(1, 1, name, value, ptype), "PARAM_VALUE",
                               lambda m, n=name: m.param_id == n.decode()) is not None
        settings = closed_loop_settings(load_settings(None, [f"app.recorder_path={str(tmp_path / 'r.jsonl')!r}"]),
                                        sim, SPEEDUP, load_scenario(str(DEFAULT_WORLD)))
        seen = {}

        async def script(app):
            await asyncio.sleep(4.0)
            seen["events"] = [(e["kind"], e["message"]) for e in app.events]
            seen["fence"] = app.vehicle.state.fence_radius_m
            app.stop()
        snap = run_scripted(settings, script)
    finally:
        sim.stop()
        gcs.close()
    assert seen["fence"] == pytest.approx(1000.0)
    vetoes = [m for k, m in seen["events"] if k == "geofence_veto"]
    assert vetoes and "autopilot's 1000 m fence" in vetoes[0]
    assert snap["vehicle"]["commands_sent"] == 0


def test_a_polygon_fence_from_the_ground_station_bounds_every_divert(tmp_path):
    """ArduPlane's default fence is a polygon (FENCE_TYPE 4), PX4's geofence lives in the fence mission: the
    circle parameters alone miss both.  An exclusion polygon around the strong cloud: no divert into or
    through it, and the veto says why."""
    gcs_port = free_port(socket.SOCK_DGRAM)
    gcs = GroundStation(gcs_port)
    sim = start_sim_vehicle(DEFAULT_WORLD, SPEEDUP, 5000.0, autopilot="px4", gcs_port=gcs_port)
    box = [(1200.0, 300.0), (1200.0, 1500.0), (3200.0, 1500.0), (3200.0, 300.0)]   # north, east of home
    vertex = lambda n, e: (mav.MAV_FRAME_GLOBAL, 5002, 4, 0, 0, 0, LAT0 + int(n * DEG_PER_M_E7),
                           LON0 + int(e * DEG_PER_M_E7 / 0.6743), 0.0)   # cos(47.4 deg) for east
    try:
        assert gcs.wait_heartbeat() is not None
        assert gcs.upload_mission([vertex(n, e) for n, e in box], mission_type=1) == mav.MAV_MISSION_ACCEPTED
        settings = closed_loop_settings(load_settings(None, [f"app.recorder_path={str(tmp_path / 'r.jsonl')!r}"]),
                                        sim, SPEEDUP, load_scenario(str(DEFAULT_WORLD)))
        seen = {}

        async def script(app):
            await until(lambda: any(e["kind"] == "geofence_veto" for e in app.events), 40)
            await asyncio.sleep(2.0)
            seen["events"] = [(e["kind"], e["message"]) for e in app.events]
            seen["fence"] = app.vehicle.state.fence
            app.stop()
        run_scripted(settings, script)
    finally:
        summary = sim.stop()
        gcs.close()
    from soarguide.geofence import inside_polygon
    assert seen["fence"] is not None and len(seen["fence"].exclusion_polygons) == 1
    vetoes = [m for k, m in seen["events"] if k == "geofence_veto" and "not read yet" not in m]
    assert vetoes and "autopilot's fence (inside an exclusion polygon)" in vetoes[0]
    targets = [tuple(float(w) for w in e.split("reposition to ")[1].replace(" E", "").split(" N "))
               for e in summary["events"] if "reposition to" in e]
    zone = seen["fence"].exclusion_polygons[0]
    assert all(not inside_polygon(n, e, zone) for n, e in targets), targets


def test_a_restore_asked_for_during_another_command_waits_and_is_sent():
    """An override noticed while a command is in flight: the operator's mission is restored right after it."""
    from fakes import FakeVehicle
    from soarguide.app import App
    from soarguide.plugins import Intent

    class Edited(FakeVehicle):
        has_mission_edit = True

        async def resume_mission(self):
            await asyncio.sleep(0.3)                    # a slow command in flight
            return await super().resume_mission()

        async def restore_mission(self):
            self.commands.append(("restore",))
            self.has_mission_edit = False
            return True

    async def go():
        app = App(load_settings(None, ["app.plugins=['cloud_divert']"]), Edited())
        app.vehicle.state.firmware_mode = app.authority.held_mode = "LOITER"   # held where a divert put it
        app.authority.mode = "LOITER"
        app._start_command(Intent("resume", "slow"))
        await asyncio.sleep(0.05)
        app._start_command(Intent("restore", "operator override: the operator's mission back"))
        await app._command_task
        return app
    app = asyncio.run(go())
    assert [c[0] for c in app.vehicle.commands] == ["resume", "restore"]


def app_mode_commands(f: Flight, since: float) -> list:
    """Commands from soarguide's link after ``since`` that set a mode (SET_MODE, DO_SET_MODE, MISSION_START)."""
    return [a for a in f.app_actions(since) if a[1] == "SET_MODE" or
            (a[1] in ("COMMAND_LONG", "COMMAND_INT") and a[2] in (mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_MISSION_START))]


def test_a_persons_rtl_during_the_divert_upload_stays_rtl(tmp_path, monkeypatch):
    """ArduPilot: the divert's upload takes seconds; an RTL chosen meanwhile must not be undone by the
    divert's own mode command (MAVSDK's start_mission is DO_SET_MODE AUTO, accepted from any mode)."""
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    f = Flight("ardupilot", tmp_path)
    upload = MissionRawAsync.upload_mission
    seen: dict = {}

    async def upload_then_a_person_rtls(self, items):
        await upload(self, items)
        if "t_rtl" not in seen and len(items) == len(f.mission) + 1:    # the divert's upload has just ended
            seen["t_rtl"] = time.monotonic()
            ack = await asyncio.get_running_loop().run_in_executor(None, f.gcs.set_mode, "RTL")
            seen["ack"] = ack.result
            await until(lambda: seen["app"].vehicle.state.firmware_mode == "RTL", 5)
    monkeypatch.setattr(MissionRawAsync, "upload_mission", upload_then_a_person_rtls)
    try:
        async def script(app):
            seen["app"] = app
            assert await until(lambda: "t_rtl" in seen, 60), "no divert upload"
            await asyncio.sleep(4.0)
            seen["events"] = [e["kind"] for e in app.events]
            app.stop()
        run_with(f, script)
        time.sleep(0.5)
        modes = list(f.gcs.modes)
        mission_after = f.on_board()
    finally:
        f.close()
    assert seen["ack"] == mav.MAV_RESULT_ACCEPTED
    assert app_mode_commands(f, seen["t_rtl"]) == [], "soarguide set a mode after the person's RTL"
    assert modes[-1] == "RTL" and "AUTO" not in modes[modes.index("RTL"):]
    assert "operator_override" in seen["events"]
    assert mission_after == f.mission          # the edit uploaded before the RTL is taken back out


def test_a_mission_uploaded_from_the_ground_mid_divert_is_never_replaced(tmp_path):
    """A person uploads a new route while soarguide diverts (no mode changes): soarguide's next edit or
    hand-back would have put the old saved mission over it."""
    f = Flight("ardupilot", tmp_path)
    rel = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    new_route = [(mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, LAT0, LON0, 488.0),
                 (rel, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, LAT0 + int(3000 * DEG_PER_M_E7), LON0 + 20000, 260.0),
                 (rel, mav.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 90, 0, LAT0 + int(5000 * DEG_PER_M_E7), LON0, 240.0)]
    seen: dict = {}
    try:
        async def script(app):
            loop = asyncio.get_running_loop()
            assert await until(lambda: diverted(app), 60), "no divert"
            await asyncio.sleep(0.5)
            seen["ack"] = await loop.run_in_executor(None, f.gcs.upload_mission, new_route)
            seen["route"] = await loop.run_in_executor(None, f.on_board)
            await asyncio.sleep(3.0)
            app.stop()
            seen["app"] = app
        run_with(f, script)
        mission_after = f.on_board()
    finally:
        f.close()
    app = seen["app"]
    assert seen["ack"] == mav.MAV_MISSION_ACCEPTED
    assert mission_after == seen["route"]                      # the person's route, item by item
    assert any(e["kind"] == "operator_override" and "changed by someone else" in e["message"] for e in app.events)
    journal = app.vehicle.journal_path
    assert not os.path.exists(journal) and os.path.exists(journal + ".superseded")   # kept aside, said


def test_a_link_dropped_mid_upload_ends_with_the_operators_mission_once_it_is_back(tmp_path):
    """ArduPilot writes items as they arrive: a link that drops half way leaves a half-written mission
    flying.  The restore is owed and sent again once the link is back (it was tried once, skipped with the
    link down, and forgotten)."""
    from soarguide.plugins import Intent
    f = Flight("ardupilot", tmp_path, speedup=5.0, relay=True)
    f.settings = dataclasses.replace(f.settings, guidance=dataclasses.replace(f.settings.guidance, enabled=False))
    edit_len = len(f.mission) + 1
    f.relay.cut_on(lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == edit_len - 1, seconds=12.0)
    seen: dict = {}
    try:
        async def script(app):
            loop = asyncio.get_running_loop()
            assert await until(lambda: app.link_ok() and app.authority.may_divert().ok, 30), "never allowed"
            app._start_command(Intent("divert", "test divert", 3000.0, 500.0, source="test"))
            assert await until(lambda: f.relay.cut_at is not None, 30), "the upload never reached its last item"
            await asyncio.sleep(1.0)
            seen["during"] = await loop.run_in_executor(None, f.on_board)
            assert await until(lambda: not f.relay.cut(), 20)
            seen["back"] = time.monotonic()
            restored = False
            deadline = time.monotonic() + 40
            while time.monotonic() < deadline and not restored:
                await asyncio.sleep(0.5)
                restored = (await loop.run_in_executor(None, f.on_board)) == f.mission
            seen["restored"] = restored
            seen["events"] = [(e["kind"], e["message"]) for e in app.events]
            app.stop()
        run_with(f, script)
    finally:
        f.close()
    assert seen["during"] != f.mission and len(seen["during"]) != edit_len      # half-written while cut off
    assert seen["restored"], f"the operator's mission was not restored: {seen['events'][-8:]}"
    assert any(k == "restore_acked" for k, _ in seen["events"])


def test_a_journal_restore_waits_for_a_take_over_mode(tmp_path):
    """Restarted while a person has the aircraft in RTL (a landing approach, say), the journal's restore
    must not move the current item; it is done once the aircraft is back in AUTO."""
    f = Flight("ardupilot", tmp_path, speedup=5.0)
    try:
        first = _soarguide_run(f, tmp_path, "first.log")
        deadline = time.monotonic() + 60
        edited = False
        while time.monotonic() < deadline and first.poll() is None and not edited:
            count = f.gcs.request(lambda: f.gcs.conn.mav.mission_request_list_send(1, 1, 0), "MISSION_COUNT")
            edited = count is not None and count.count == len(f.mission) + 1
            time.sleep(0.3)
        assert edited, "soarguide never edited the mission"
        os.kill(first.pid, signal.SIGKILL)
        first.wait()
        assert f.gcs.set_mode("RTL").result == mav.MAV_RESULT_ACCEPTED
        second = _soarguide_run(f, tmp_path, "second.log", "--set", "guidance.enabled=false")
        time.sleep(6.0)
        in_rtl = f.on_board()
        current_in_rtl = f.current()
        assert f.gcs.set_mode("AUTO").result == mav.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 30
        restored = False
        while time.monotonic() < deadline and not restored:
            time.sleep(0.5)
            restored = f.on_board() == f.mission
        second.send_signal(signal.SIGTERM)
        second.wait(timeout=30)
        log = (tmp_path / "second.log").read_text()
    finally:
        f.close()
    assert len(in_rtl) == len(f.mission) + 1          # left alone while in RTL...
    assert "restored once soarguide may command" in log
    assert restored                                    # ...and restored back in AUTO
    assert current_in_rtl >= 1


def test_a_persons_go_here_in_soarguides_hold_is_an_override(tmp_path):
    """PX4: a ground station's "Go here" (DO_REPOSITION) or Hold while the aircraft holds at soarguide's
    divert changes no mode, only the position target: soarguide must see it and keep its hands off (no
    hand-back to the mission over the person's choice, shutdown included)."""
    f = Flight("px4", tmp_path)
    seen: dict = {}
    try:
        async def script(app):
            loop = asyncio.get_running_loop()
            assert await until(lambda: diverted(app) and app.vehicle.state.firmware_mode == "LOITER", 60), "no divert"
            await asyncio.sleep(4.0)                       # soarguide's target settled and reported
            seen["override_before"] = app.authority.override
            seen["t_gcs"] = time.monotonic()
            ack = await loop.run_in_executor(None, lambda: f.gcs.command_int(
                mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 1, 0, 0,
                LAT0 - int(1500 * DEG_PER_M_E7), LON0, 250.0))
            seen["ack"] = ack.result
            await until(lambda: app.authority.override is not None, 15)
            await asyncio.sleep(2.0)
            seen["events"] = [(e["kind"], e["message"]) for e in app.events]
            app.stop()
        run_with(f, script)
        time.sleep(0.5)
        modes = list(f.gcs.modes)
    finally:
        f.close()
    assert seen["override_before"] is None and seen["ack"] == mav.MAV_RESULT_ACCEPTED
    overrides = [m for k, m in seen["events"] if k == "operator_override"]
    assert overrides and "target was moved" in overrides[0]
    assert app_mode_commands(f, seen["t_gcs"] + 0.3) == []
    reposition = [a for a in f.app_actions(seen["t_gcs"] + 0.3) if a[1] == "COMMAND_INT" and a[2] == mav.MAV_CMD_DO_REPOSITION]
    assert reposition == [] and modes[-1] == "LOITER"     # the person's Go here stands
