"""The guidance state machine and the plugin host."""

import math

import numpy as np
import pytest

from soarguide.camera import CameraModel
from soarguide.guidance import GuidanceMachine, Inputs, State
from soarguide.plugins import Intent, PluginError, PluginHost, load_plugins
from soarguide.pose import Pose
from soarguide.settings import CameraSettings, GuidanceSettings, RankingSettings, SkyMapSettings
from soarguide.skymap import Observation, SkyMap

ANALYSED = np.array([[True] * 4] * 3 + [[False] * 4])


def sky_with_cloud(score=25.0, row=0, col=2):
    sky = SkyMap(SkyMapSettings(), CameraModel(CameraSettings()))
    s = np.zeros((4, 4))
    s[row, col] = score
    sky.add_with_pose(Observation(0.0, s, ANALYSED), Pose(0.0, 0.0, alt_m=400.0))
    return sky


def machine(sky, **kw):
    return GuidanceMachine(GuidanceSettings(**kw), RankingSettings(cloud_base_agl_m=1000.0), sky)


def inputs(t, climb=-0.37, **kw):
    base = dict(t=t, north_m=0.0, east_m=0.0, alt_m=400.0, heading_deg=0.0, climb_mps=climb,
                detection_age_s=0.1, enabled=True)
    base.update(kw)
    return Inputs(**base)


def test_idle_diverts_to_a_reachable_cloud_then_thermals_then_resumes():
    m = machine(sky_with_cloud(), thermal_confirm_s=4.0, thermal_exit_s=10.0)
    out = m.tick(inputs(0.0))
    assert m.state == State.DIVERTING and out[0].kind == "divert"
    assert out[0].north_m > 0 and out[0].east_m > 0  # ahead and to the right
    m.tick(inputs(1.0, climb=0.8))
    assert m.state == State.DIVERTING  # not yet confirmed
    m.tick(inputs(6.0, climb=0.8))
    assert m.state == State.THERMALLING
    m.tick(inputs(15.0, climb=0.8, alt_m=480.0))                        # the thermal used: 80 m gained
    m.tick(inputs(20.0, climb=-0.3, alt_m=478.0))
    out = m.tick(inputs(31.0, climb=-0.3, alt_m=475.0))
    assert m.state == State.RESUMING and out[0].kind == "resume"
    m.tick(inputs(32.0))
    assert m.state == State.IDLE
    assert [t.to_state for t in m.transitions] == ["DIVERTING", "THERMALLING", "RESUMING", "IDLE"]
    assert all(t.reason for t in m.transitions)


def test_no_commands_without_a_link_and_paused_guidance_resumes():
    m = machine(sky_with_cloud())
    assert m.tick(inputs(0.0, link_ok=False)) == [] and m.state == State.IDLE
    m.tick(inputs(1.0))
    out = m.tick(inputs(2.0, enabled=False))
    assert m.state == State.RESUMING and out[0].kind == "resume" and "paused" in out[0].reason


def test_a_diversion_ended_by_the_authority_says_why_not_just_paused():
    from soarguide.guidance import hold_reason
    from soarguide.vehicle.authority import CommandAuthority

    authority = CommandAuthority({"ardupilot": ("AUTO",)}, 30.0)
    authority.update(0.0, "ardupilot", "AUTO", True, True, 0.0)
    assert authority.may_divert().ok
    authority.update(1.0, "ardupilot", "THERMAL", True, True, 1.0)        # ArduSoar's own switch: no override
    may = authority.may_divert()
    assert authority.override is None and not may.ok and "ArduSoar is thermalling" in may.reason
    hold = hold_reason(True, may.ok, may.reason)
    assert hold_reason(False, True, "in AUTO") == "guidance paused" and hold_reason(True, True, "in AUTO") == ""
    m = machine(sky_with_cloud())
    m.tick(inputs(0.0))
    out = m.tick(inputs(1.0, enabled=False, hold_reason=hold))
    assert m.state == State.RESUMING and out[0].reason == "guidance held: " + may.reason


def test_stale_detections_end_a_diversion():
    m = machine(sky_with_cloud(), max_data_age_s=5.0)
    m.tick(inputs(0.0))
    out = m.tick(inputs(1.0, detection_age_s=30.0))
    assert out and out[0].kind == "resume" and "stale" in out[0].reason


def test_no_lift_at_the_estimate_searches_on_circles_then_marks_the_cloud_visited():
    m = machine(sky_with_cloud(), search_time_s=60.0)
    m.tick(inputs(0.0))
    near = m.target_pos
    out = m.tick(inputs(100.0, north_m=near[0], east_m=near[1]))
    # The quadrant's lower edge allows a farther cloud: search on along the same bearing, with a circle.
    assert out[0].kind == "divert" and "searching on" in out[0].reason
    assert out[0].data["search_radius_m"] == m.settings.search_radius_m
    tn, te = m.target_pos
    assert math.hypot(tn, te) > math.hypot(*near) + 200
    assert m.tick(inputs(200.0, north_m=tn, east_m=te)) == []            # circling there: no give-up yet
    assert m.state == State.DIVERTING and "searching around" in m.transitions[-1].reason
    assert m.tick(inputs(250.0, north_m=tn + 150.0, east_m=te)) == []    # still within the search time
    out = m.tick(inputs(261.0, north_m=tn, east_m=te))
    assert out[0].kind == "resume" and "visited" in out[0].reason
    m.tick(inputs(262.0, north_m=tn, east_m=te))
    assert m.tick(inputs(263.0, north_m=tn, east_m=te)) == []  # the visited cloud is not chosen again


def test_weak_lift_on_the_search_circle_does_not_end_the_search():
    m = machine(sky_with_cloud(), search_time_s=100.0, thermal_confirm_s=2.0, thermal_exit_s=5.0)
    m.tick(inputs(0.0))
    near = m.target_pos
    m.tick(inputs(100.0, north_m=near[0], east_m=near[1]))
    tn, te = m.target_pos
    m.tick(inputs(110.0, north_m=tn, east_m=te))                         # the search begins
    m.tick(inputs(111.0, north_m=tn, east_m=te, climb=0.4))
    m.tick(inputs(114.0, north_m=tn, east_m=te, climb=0.4))
    assert m.state == State.THERMALLING
    m.tick(inputs(115.0, north_m=tn, east_m=te))
    out = m.tick(inputs(121.0, north_m=tn, east_m=te))
    assert out == [] and m.state == State.DIVERTING                       # back to the circle, nothing sent


def test_a_thermals_edge_crossed_on_the_way_does_not_end_the_diversion():
    # The closed-loop flake: lift met on the way to the cloud, too weak for ArduSoar, made the app give the cloud
    # up (visited) and hand the mission back before it ever reached it.
    m = machine(sky_with_cloud(), thermal_confirm_s=2.0, thermal_exit_s=5.0, thermal_min_gain_m=50.0,
                divert_timeout_s=100.0)
    m.tick(inputs(0.0))
    aim = m.target_pos
    m.tick(inputs(10.0, climb=0.4, alt_m=400.0))
    m.tick(inputs(13.0, climb=0.4, alt_m=401.0))
    assert m.state == State.THERMALLING
    m.tick(inputs(14.0, climb=-0.5, alt_m=412.0))                         # 11 m above the entry, then sink
    out = m.tick(inputs(20.0, climb=-0.5, alt_m=409.0))
    assert out == [] and m.state == State.DIVERTING and "weak lift passed (+11 m)" in m.transitions[-1].reason
    assert m.target_pos == aim and m.visited == []                         # the cloud is still the target
    # The diversion's timeout counts from when it began, not from the interruption.
    out = m.tick(inputs(101.0))
    assert m.state == State.RESUMING and "timed out" in out[0].reason


def test_weak_lift_near_the_cloud_moves_the_search_there_and_the_search_ends_by_time():
    m = machine(sky_with_cloud(), search_time_s=60.0, thermal_confirm_s=2.0, thermal_exit_s=5.0)
    m.tick(inputs(0.0))
    cn, ce = m._cloud_pos
    bump = (cn - 250.0, ce + 100.0)                                        # short of the estimate, to one side
    m.tick(inputs(50.0, north_m=bump[0] - 20, east_m=bump[1], climb=0.3))
    m.tick(inputs(52.0, north_m=bump[0] - 10, east_m=bump[1], climb=0.3))
    assert m.state == State.THERMALLING
    m.tick(inputs(53.0, north_m=bump[0], east_m=bump[1], climb=0.6))      # where the climb was best
    m.tick(inputs(54.0, north_m=bump[0] + 20, east_m=bump[1], climb=-0.4))
    out = m.tick(inputs(60.0, north_m=bump[0] + 80, east_m=bump[1], climb=-0.4))
    assert m.state == State.DIVERTING and [i.kind for i in out] == ["divert"]
    assert (out[0].north_m, out[0].east_m) == bump and out[0].data["search_radius_m"] == m.settings.search_radius_m
    m.tick(inputs(70.0, north_m=bump[0], east_m=bump[1]))                  # the search there begins
    assert "searching around" in m.transitions[-1].reason
    # ArduPlane flies on to the operator's next item when its loiter is done: the search still ends, by time.
    assert m.tick(inputs(100.0, north_m=bump[0] + 900, east_m=bump[1])) == []
    out = m.tick(inputs(131.0, north_m=bump[0] + 1200, east_m=bump[1]))
    assert m.state == State.RESUMING and "visited" in out[0].reason


def test_with_a_wind_estimate_the_aim_lies_upwind_of_the_cloud():
    calm = machine(sky_with_cloud())
    calm.tick(inputs(0.0))
    windy = machine(sky_with_cloud(), thermal_rise_mps=2.0)
    windy.tick(inputs(0.0, wind_ne_mps=(0.0, 3.0)))                       # blowing toward the east
    (cn, ce), (wn, we) = calm.target_pos, windy.target_pos
    rise_s = (1000.0 - 400.0) / 2.0
    assert wn == pytest.approx(cn) and we == pytest.approx(ce - 3.0 * rise_s)
    assert windy._cloud_pos == pytest.approx(calm.target_pos)


def test_floor_and_unreachable_clouds_are_respected():
    low = machine(sky_with_cloud(row=2))  # near the horizon: far away
    assert low.tick(inputs(0.0, alt_m=150.0)) == []
    assert all(not c.reachable for c in low.candidates)


def test_scan_request_orbits_until_coverage():
    m = machine(sky_with_cloud(score=0.0), scan_timeout_s=30.0)
    out = m.tick(inputs(0.0, scan_requested=True))
    assert m.state == State.SCANNING and out[0].kind == "orbit"
    assert m.tick(inputs(5.0)) == [] and m.state == State.SCANNING     # part of the circle seen: orbit on
    m.sky.coverage = lambda: 0.95                                         # the overview has seen 95 %
    out = m.tick(inputs(10.0))
    assert m.state == State.RESUMING and "95% of 360 deg seen" in m.transitions[-1].reason   # before the timeout
    t = machine(sky_with_cloud(score=0.0), scan_timeout_s=30.0)
    t.tick(inputs(0.0, scan_requested=True))
    out = t.tick(inputs(40.0))
    assert t.state == State.RESUMING and "overview" in out[0].reason      # and the timeout ends one too


def test_a_scan_asked_for_while_busy_waits_and_is_flown_then_said_done():
    """The dashboard's scan was dropped unless guidance happened to be IDLE (in the demo almost never)."""
    m = machine(sky_with_cloud(), scan_timeout_s=30.0)
    assert m.tick(inputs(0.0))[0].kind == "divert"                       # busy: diverting
    assert m.tick(inputs(1.0, scan_requested=True)) == [] and m.state == State.DIVERTING
    assert m.snapshot()["scan"] == {"state": "pending", "note": "waits for the diversion to end"}
    m.tick(inputs(2.0, enabled=False, hold_reason="guidance paused", paused=True))   # a pause hands back...
    m.tick(inputs(3.0, enabled=False, hold_reason="guidance paused", paused=True))   # ...IDLE, and then:
    out = m.tick(inputs(4.0, enabled=False, hold_reason="guidance paused", paused=True))
    assert out[0].kind == "orbit" and m.state == State.SCANNING and m.scan == "running"            # the asked-for scan, pause or not
    m.sky.coverage = lambda: 0.95
    m.tick(inputs(10.0))
    assert m.scan == "done" and "95%" in m.scan_note
    held = machine(sky_with_cloud(score=0.0))
    held.tick(inputs(0.0, scan_requested=True, enabled=False, hold_reason="guidance held: operator override"))
    assert held.state == State.IDLE and held.scan == "pending" and "operator override" in held.scan_note


class Boom:
    name = "boom"

    def on_tick(self, ctx):
        raise RuntimeError("plugin bug")


class Divert:
    name = "divert"

    def on_tick(self, ctx):
        return [Intent("divert", "test", 50_000.0, 0.0)]


def test_a_raising_plugin_is_disabled_and_the_others_go_on():
    events = []
    host = PluginHost([Boom(), Divert()], on_event=lambda k, m: events.append(k))
    intents = host.tick(None)
    assert [i.kind for i in intents] == ["divert"] and intents[0].source == "divert"
    assert "boom" in host.disabled and events == ["plugin_disabled"]
    assert len(host.tick(None)) == 1


def test_shipped_plugins_load_by_name_and_the_geofence_vetoes():
    plugins = load_plugins(["cloud_divert", "geofence_guard", "flight_recorder"])
    assert [p.name for p in plugins] == ["cloud_divert", "geofence_guard", "flight_recorder"]
    with pytest.raises(PluginError, match="no plugin named 'nope'"):
        load_plugins(["nope"])

    class Ctx:
        class settings:
            class app:
                geofence_radius_m = 20000.0

        class vehicle_state:
            fence_radius_m = None      # the autopilot has no fence of its own
        seen = []

        def event(self, kind, msg):
            self.seen.append(kind)

    ctx = Ctx()
    guard = plugins[1]
    assert guard.filter_intent(ctx, Intent("divert", "far", 50_000.0, 0.0)) is None
    assert guard.filter_intent(ctx, Intent("resume", "home")) is not None
    assert guard.filter_intent(ctx, Intent("divert", "near", 1000.0, 500.0)) is not None
    assert ctx.seen == ["geofence_veto"]
    assert guard.vetoed == 1
    ctx.vehicle_state.fence_radius_m = 800.0     # the autopilot's own, smaller fence wins
    assert guard.filter_intent(ctx, Intent("divert", "near", 1000.0, 500.0)) is None
    assert guard.vetoed == 2


def test_replay_keeps_everything_before_a_cut_off_last_line(tmp_path, capsys):
    from soarguide.cli import main
    rec = tmp_path / "rec.jsonl"
    rec.write_text('{"type": "start"}\n{"type": "vehicle", "t": 1.0, "alt_rel_m": 250.0}\n'
                   '{"type": "guidance", "t": 1.0, "state": "IDLE"}\n{"type": "vehic')
    assert main(["replay", str(rec)]) == 0
    out = capsys.readouterr()
    assert "3 records" in out.out and "guidance: IDLE" in out.out
    assert "rec.jsonl:4: not a complete JSON record" in out.err


def test_replay_of_a_file_that_is_not_a_recording_is_one_error(tmp_path, capsys):
    from soarguide.cli import main
    from conftest import REPO
    assert main(["replay", str(REPO / "README.md")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a soarguide flight recording" in err[0]


class LoiterCtx:
    def __init__(self):
        from fakes import FakeVehicle
        self.vehicle = FakeVehicle()
        self.vehicle_state = self.vehicle.state
        self.t = 0.0
        self.north = 0.0

    def latest_pose(self):
        return Pose(self.t, 0.0, alt_m=self.vehicle_state.alt_rel_m, north_m=self.north)

    def flight_time(self):
        return self.t

    def lift_mps(self):
        return self.vehicle_state.climb_mps

    def link_ok(self):
        return True

    guidance_enabled = True

    def may_divert(self):
        from soarguide.vehicle.authority import Permission
        return Permission(True, "in MISSION")


def test_thermal_loiter_circles_recentres_and_leaves_at_the_limit():
    loiter = load_plugins(["thermal_loiter"])[0]
    ctx = LoiterCtx()
    s = ctx.vehicle_state
    s.climb_mps = 0.8
    kinds = []
    for step in range(0, 200):
        ctx.t = step * 1.0
        ctx.north = 30.0 * math.sin(step / 5.0)
        s.climb_mps = 0.8 + 0.4 * math.sin(step / 5.0)   # stronger on one side
        s.alt_rel_m = 300.0 + 4.0 * step
        kinds += [(i.kind, ctx.t, i.north_m) for i in loiter.on_tick(ctx)]
        if kinds and kinds[-1][0] == "resume":
            break
    assert kinds[0][0] == "orbit" and kinds[0][1] == 5.0
    recentres = [k for k in kinds if k[0] == "orbit"][1:]
    assert recentres and all(k[2] > 0 for k in recentres)   # toward the strong side (north > 0)
    assert kinds[-1][0] == "resume" and s.alt_rel_m >= 1000.0


def test_plugins_are_not_loaded_from_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "evil.py").write_text("raise SystemExit('ran code from the working directory')\n"
                                                   "PLUGIN = object\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(PluginError, match="no plugin named 'evil'"):
        load_plugins(["evil"])
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "hello.py").write_text("class Hello:\n    name = 'hello'\nPLUGIN = Hello\n")
    assert [p.name for p in load_plugins(["hello"], [str(tmp_path / "mine")])] == ["hello"]   # when named


def test_each_session_records_to_its_own_file_and_replay_reads_the_newest(tmp_path, capsys, monkeypatch):
    import time as _time
    from fakes import FakeVehicle
    from soarguide.app import App
    from soarguide.cli import main
    from soarguide.settings import load_settings
    folder = tmp_path / "recs"
    paths = []
    for n in range(2):
        app = App(load_settings(None, ["app.plugins=['flight_recorder']", f"app.recordings_dir='{folder}'"]),
                  FakeVehicle())
        app.plugins.broadcast("on_start", app.plugin_ctx)
        app.plugins.tick(app.plugin_ctx)
        app.plugins.broadcast("on_stop", app.plugin_ctx)
        paths.append(app.plugins.plugins[0].path)
        _time.sleep(0.05)
    assert paths[0] != paths[1] and all(p.parent == folder and p.name.startswith("flight-") for p in paths)
    assert all(p.read_text().count('"type": "start"') == 1 for p in paths)      # one session per file
    assert main(["replay", "--set", f"app.recordings_dir='{folder}'"]) == 0
    err = capsys.readouterr().err
    assert f"reading session {paths[1].stem} from {paths[1]}" in err
    assert main(["replay", str(tmp_path / "empty")]) == 2
    legacy = tmp_path / "old.jsonl"             # an old file that several sessions appended to
    legacy.write_text('{"type": "start"}\n{"type": "vehicle", "t": 1}\n{"type": "start"}\n{"type": "vehicle", "t": 2}\n')
    assert main(["replay", str(legacy)]) == 0
    out = capsys.readouterr()
    assert "2 records" in out.out and "the last of 2 sessions" in out.err


def test_pausing_while_thermalling_after_a_divert_hands_the_mission_back_at_once():
    """Pause means the operator's plan now: on PX4 the aircraft would circle soarguide's Hold until the lift
    ended (issue: 180 simulated seconds in LOITER with 'diverting paused' on the dashboard)."""
    m = machine(sky_with_cloud(), thermal_confirm_s=4.0, thermal_exit_s=10.0)
    m.tick(inputs(0.0))
    m.tick(inputs(1.0, climb=0.8))
    m.tick(inputs(6.0, climb=0.8))
    assert m.state == State.THERMALLING
    out = m.tick(inputs(7.0, climb=0.9, enabled=False, hold_reason="guidance paused", paused=True))
    assert m.state == State.RESUMING and [i.kind for i in out] == ["resume"]
    # Held by the firmware's own soaring (not paused by a person): the climb goes on, nothing is sent.
    m2 = machine(sky_with_cloud(), thermal_confirm_s=4.0, thermal_exit_s=10.0)
    m2.tick(inputs(0.0))
    m2.tick(inputs(1.0, climb=0.8))
    m2.tick(inputs(6.0, climb=0.8))
    out = m2.tick(inputs(7.0, climb=0.9, enabled=False, hold_reason="guidance held: ArduSoar is thermalling"))
    assert m2.state == State.THERMALLING and out == []


def test_the_motors_climb_is_not_lift():
    """Climb with the throttle open, and for MOTOR_SETTLE_S after it closes, is no thermal (a real ArduPlane
    went DIVERTING -> THERMALLING on 'climbing 0.43 m/s' just after take-off)."""
    from soarguide.lift import MOTOR_SETTLE_S, LiftEstimate
    lift = LiftEstimate()
    assert lift.update(0.0, 1.5, 0.0) == 1.5                 # gliding: climb is lift
    assert lift.update(1.0, 2.0, 80.0) == 0.0                # motor on
    assert lift.update(2.0, 1.0, 0.0) == 0.0                 # motor just stopped: the pull-up
    assert lift.update(2.0 + MOTOR_SETTLE_S - 0.5, 0.6, 0.0) == 0.0
    assert lift.update(2.0 + MOTOR_SETTLE_S, 0.6, 0.0) == 0.6
    assert LiftEstimate().update(0.0, 0.7, math.nan) == 0.7  # no throttle reported: no motor running

    from fakes import FakeVehicle
    from soarguide.app import App
    from soarguide.settings import load_settings
    import asyncio

    async def go():
        app = App(load_settings(None, ["app.plugins=['cloud_divert']"]), FakeVehicle())
        app.plugins.broadcast("on_start", app.plugin_ctx)
        s = app.vehicle.state
        s.climb_mps, s.throttle_pct = 1.2, 100.0                   # climbing under power near a target
        machine_ = app.shared["guidance"]
        machine_.state, machine_.target_pos = State.DIVERTING, (1500.0, 300.0)
        for k in range(20):
            app.lift.update(float(k), s.climb_mps, s.throttle_pct)
            machine_.tick(Inputs(t=float(k), north_m=0, east_m=0, alt_m=300, heading_deg=0,
                                 climb_mps=app.plugin_ctx.lift_mps(), detection_age_s=0.1, enabled=True))
        return machine_.state
    assert asyncio.run(go()) == State.DIVERTING


def test_a_recording_keeps_each_transition_with_its_reason_and_replay_says_why(tmp_path, capsys):
    from fakes import FakeVehicle
    from soarguide.app import App
    from soarguide.cli import main
    from soarguide.settings import load_settings
    rec = tmp_path / "rec.jsonl"
    app = App(load_settings(None, ["app.plugins=['flight_recorder']", f"app.recorder_path='{rec}'"]), FakeVehicle())
    app.plugins.broadcast("on_start", app.plugin_ctx)
    m = machine(sky_with_cloud())
    app.shared["guidance"] = m
    m.tick(inputs(0.0))                                            # IDLE -> DIVERTING
    app.plugins.tick(app.plugin_ctx)
    m.tick(inputs(1.0, enabled=False, hold_reason="guidance paused"))   # -> RESUMING: guidance paused
    app.plugins.tick(app.plugin_ctx)
    app.plugins.broadcast("on_stop", app.plugin_ctx)
    assert main(["replay", str(rec)]) == 0
    out = capsys.readouterr().out
    assert "IDLE -> DIVERTING: best reachable cloud" in out and "DIVERTING -> RESUMING: guidance paused" in out
    assert rec.read_text().count('"type": "transition"') == 2     # each once
