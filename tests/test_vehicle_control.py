"""One owner of the vehicle at a time, and a hand-back that is never dropped (soarguide.vehicle.control).

The app keeps the books (which plugin's command the vehicle flies, whether a
hand-back is still owed); the plugins learn what another one did from
``on_command_result``.  These tests drive the real App, plugin host,
guidance machine and thermal_loiter against a fake PX4 that records what it
is sent, on a flight clock the test moves.
"""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from fakes import FakeVehicle
from soarguide.app import App
from soarguide.guidance import State
from soarguide.plugins import Intent
from soarguide.pose import Pose
from soarguide.settings import load_settings
from soarguide.skymap import Observation
from soarguide.vehicle.control import APP_SOURCE, VehicleControl

ANALYSED = np.array([[True] * 4] * 3 + [[False] * 4])


# ------------------------------------------------------------------ the books alone
def test_the_owner_is_whoever_was_carried_out_last_and_a_hand_back_ends_it():
    c = VehicleControl()
    c.carried_out(0.0, Intent("divert", "cloud", source="cloud_divert"), True)
    assert c.owner == "cloud_divert"
    c.carried_out(1.0, Intent("orbit", "lift", source="thermal_loiter"), True)
    assert c.owner == "thermal_loiter"
    c.carried_out(2.0, Intent("orbit", "re-centre", source="thermal_loiter"), False)   # the last orbit still flies
    assert c.owner == "thermal_loiter"
    c.carried_out(3.0, Intent("resume", "lift gone", source="thermal_loiter"), True)
    assert c.owner is None and c.owed is None and c.due(100.0, {}) is None


def test_a_refused_hand_back_is_owed_and_retried_at_doubling_intervals_until_taken():
    c = VehicleControl()
    c.carried_out(0.0, Intent("divert", "cloud", source="cloud_divert"), True)
    resume = Intent("resume", "lift ended", source="cloud_divert")
    c.carried_out(10.0, resume, False)
    assert c.owed is resume and c.due(14.9, {}) is None
    sent = []
    for step in range(0, 4000):                       # 400 flight seconds at 0.1 s, the vehicle refusing
        t = 10.0 + step / 10.0
        owed = c.due(t, {})
        if owed is not None:
            sent.append(round(t - 10.0, 1))
            c.carried_out(t, owed, False)
    gaps = [b - a for a, b in zip([0.0] + sent, sent)]
    assert gaps[:5] == [5.0, 10.0, 20.0, 40.0, 60.0] and max(gaps) == 60.0
    c.carried_out(500.0, resume, True)
    assert c.owed is None and c.owner is None and c.due(1000.0, {}) is None


def test_a_new_divert_or_a_person_taking_over_ends_what_is_owed():
    c = VehicleControl()
    c.carried_out(0.0, Intent("resume", "x", source="cloud_divert"), False)
    c.carried_out(1.0, Intent("divert", "new cloud", source="cloud_divert"), True)
    assert c.owed is None and c.owner == "cloud_divert"
    c.carried_out(2.0, Intent("resume", "x", source="cloud_divert"), False)
    c.person_took_over()
    assert c.owed is None and c.owner is None and c.due(1000.0, {}) is None


def test_an_owner_that_was_disabled_is_handed_back_for_by_the_app():
    c = VehicleControl()
    c.carried_out(0.0, Intent("orbit", "lift", source="thermal_loiter"), True)
    assert c.due(1.0, {"other": "on_tick: boom"}) is None
    owed = c.due(1.0, {"thermal_loiter": "on_tick: ZeroDivisionError()"})
    assert owed is not None and owed.kind == "resume" and owed.source == APP_SOURCE
    assert "thermal_loiter was disabled" in owed.reason


def test_an_owner_that_wants_nothing_for_the_grace_is_handed_back_for():
    c = VehicleControl()
    c.carried_out(0.0, Intent("divert", "cloud", source="cloud_divert"), True)
    assert c.due(1.0, {}, owner_wants=False) is None and c.due(2.9, {}, owner_wants=False) is None
    assert c.due(3.0, {}, owner_wants=True) is None          # it chose again: the grace starts over
    assert c.due(4.0, {}, owner_wants=False) is None and c.due(5.9, {}, owner_wants=False) is None
    owed = c.due(6.0, {}, owner_wants=False)
    assert owed is not None and owed.kind == "resume" and owed.source == APP_SOURCE


# ------------------------------------------------------------------ the app and its plugins
class Flight:
    """A fake PX4 in MISSION, the app with the given plugins, a cloud ahead, and a flight clock."""

    def __init__(self, plugins, accept=True, extra=()):
        self.vehicle = FakeVehicle(accept)
        # One frame's tiles place the cloud: the sky map's bins rank it (a cloud track needs sightings from
        # several frames; these tests are about who holds the vehicle, not about placing clouds).
        self.app = App(load_settings(None, [f"app.plugins={list(plugins)!r}", "ranking.cloud_base_agl_m=1000.0",
                                            "ranking.source='grid'", *extra]), self.vehicle)
        self.t = 0.0
        self.sent_at: list[float] = []   # the aircraft's north (m) when each command was sent
        self.app.flight_time = lambda: self.t
        scores = np.zeros((4, 4))
        scores[0, 2] = 25.0
        self.app.sky.add_with_pose(Observation(time.monotonic(), scores, ANALYSED), Pose(time.monotonic(), 0.0,
                                                                                          alt_m=400.0))
        self.app.plugins.broadcast("on_start", self.app.plugin_ctx)

    @property
    def machine(self):
        return self.app.shared["guidance"]

    @property
    def loiter(self):
        return next(p for p in self.app.plugins.plugins if p.name == "thermal_loiter")

    async def step(self, climb, alt=400.0, dt=1.0, mode=None, north=0.0, send=True):
        """One flight second: telemetry, the authority, one guidance tick, its commands, any owed hand-back."""
        self.t += dt
        s = self.vehicle.state
        now = time.monotonic()
        s.climb_mps, s.alt_rel_m, s.last_update = climb, alt, now
        if mode is not None:
            s.firmware_mode = s.flight_mode = mode
        self.vehicle.poses.add(Pose(now, 0.0, alt_m=alt, north_m=north))
        self.north = north
        self.app._last_detection_wall = now
        self.app.refresh()
        chosen = self.app.plugins.tick(self.app.plugin_ctx)
        if not send:
            return chosen
        for intent in chosen:
            self.app._start_command(intent)
            await self.app._command_task
        self.app.hand_back_if_owed()
        if self.app._command_task is not None:
            await self.app._command_task
        self.sent_at += [north] * (len(self.vehicle.commands) - len(self.sent_at))

    def sent(self):
        return [c[0] for c in self.vehicle.commands]

    def orbits_north(self):
        """North (m) of every reposition sent, and of the aircraft when it was sent."""
        return [(self.vehicle.state.home.to_local(c[1], c[2])[0], at) for c, at in zip(self.vehicle.commands,
                                                                                       self.sent_at)
                if c[0] == "reposition"]


def test_thermal_loiter_holds_the_vehicle_until_it_hands_back_and_guidance_waits_for_it():
    """PX4 with thermal_loiter: a diversion meets lift, the loiter circles it, guidance sends nothing of its
    own while the loiter holds the vehicle (its own 'lift ended' after 12 s of sink would cut the loiter's
    20 s), and learns of the loiter's hand-back instead of believing a divert still flies."""
    async def go():
        f = Flight(["cloud_divert", "thermal_loiter"])
        await f.step(-0.4)
        assert f.machine.state == State.DIVERTING and f.sent() == ["reposition"]
        assert f.app.control.owner == "cloud_divert"
        alt = 400.0
        for _ in range(40):                                   # 40 s of 1 m/s: 40 m, less than a used thermal
            alt += 1.0
            await f.step(1.0, alt)
        assert f.loiter.loitering and f.app.control.owner == "thermal_loiter"
        assert f.machine.state == State.THERMALLING and f.machine.held_by == "thermal_loiter"
        states = []
        for _ in range(30):                                   # the lift is gone
            alt -= 0.5
            await f.step(-0.5, alt)
            states.append((f.machine.state, f.sent()[-1]))
        # Nothing of guidance's own while held: the loiter's orbit(s), then its one hand-back.
        assert f.sent()[0] == "reposition" and f.sent().count("resume") == 1
        resumed_at = [i for i, (_, last) in enumerate(states) if last == "resume"][0]
        assert all(st == State.THERMALLING for st, _ in states[:resumed_at])
        assert f.vehicle.commands[-1][0] in ("resume", "reposition")
        # After the hand-back guidance is not DIVERTING on a divert nobody sent: it went IDLE, and the weak
        # lift (40 m) left the cloud to be chosen again, with a divert really sent.
        tr = [t.reason for t in f.machine.transitions]
        assert any("thermal_loiter handed the mission back (lift gone)" in r for r in tr)
        if f.machine.state == State.DIVERTING:
            assert f.sent()[-1] == "reposition" and f.app.control.owner == "cloud_divert"
        else:
            assert f.machine.state == State.IDLE and f.app.control.owner is None
    asyncio.run(go())


def test_an_override_mid_loiter_lets_go_and_never_circles_where_the_aircraft_no_longer_is():
    """Before, the loiter kept believing it circled through an operator's RTL, and when the override
    cleared its next re-centre sent the aircraft back to the old thermal, kilometres away."""
    async def go():
        f = Flight(["thermal_loiter"])
        for _ in range(8):
            await f.step(1.0)
        assert f.loiter.loitering and f.sent() == ["reposition"]
        await f.step(1.0, mode="RTL")                          # a person's RTL
        assert not f.loiter.loitering and f.app.control.owner is None
        north = 0.0
        for _ in range(80):                                    # flown away, then back in MISSION; lift here too
            north += 20.0
            await f.step(0.5, mode="MISSION", north=north)
        assert f.app.authority.override is None and len(f.sent()) >= 2
        target, aircraft = f.orbits_north()[1]                  # the first orbit after the override
        assert aircraft > 600.0 and abs(target - aircraft) < 1.0   # a new loiter where the lift is, not was
    asyncio.run(go())


def test_pausing_guidance_mid_loiter_hands_the_mission_back():
    async def go():
        f = Flight(["thermal_loiter"])
        for _ in range(8):
            await f.step(1.0)
        assert f.loiter.loitering
        f.app.guidance_enabled = False
        await f.step(1.0)
        assert f.sent() == ["reposition", "resume"] and not f.loiter.loitering
        for _ in range(10):
            await f.step(1.0)                                  # no new loiter while paused
        assert f.sent() == ["reposition", "resume"] and f.app.control.owner is None
    asyncio.run(go())


def test_a_hand_back_the_vehicle_did_not_take_is_sent_again_until_it_is():
    async def go():
        f = Flight(["cloud_divert"], extra=["guidance.enabled=true"])
        await f.step(-0.4)
        assert f.sent() == ["reposition"]
        f.vehicle.accept = False
        f.app.guidance_enabled = False                         # paused: guidance hands back, the vehicle refuses
        await f.step(-0.4)
        assert f.sent() == ["reposition", "resume"] and f.app.control.owed is not None
        for _ in range(4):
            await f.step(-0.4)
        assert f.sent().count("resume") == 1                   # not before 5 flight s
        await f.step(-0.4)
        assert f.sent().count("resume") == 2
        assert any(e["kind"] == "handback_retry" for e in f.app.events)
        f.vehicle.accept = True
        for _ in range(10):
            await f.step(-0.4)
        assert f.sent().count("resume") == 3 and f.app.control.owed is None and f.app.control.owner is None
        for _ in range(100):
            await f.step(-0.4)
        assert f.sent().count("resume") == 3
    asyncio.run(go())


def test_a_hand_back_asked_for_while_a_divert_is_in_flight_waits_and_is_sent():
    """Before, a resume arriving while another command was in flight was dropped as 'busy', and the
    vehicle went on flying soarguide's divert with guidance back in IDLE."""
    class Slow(FakeVehicle):
        async def reposition(self, lat, lon, alt):
            await asyncio.sleep(0.3)
            return await super().reposition(lat, lon, alt)

    async def go():
        app = App(load_settings(None, ["app.plugins=['cloud_divert']"]), Slow())
        app._start_command(Intent("divert", "cloud", 500.0, 0.0, source="cloud_divert"))
        await asyncio.sleep(0.05)
        app._start_command(Intent("resume", "paused", source="cloud_divert"))
        await app._command_task
        return app
    app = asyncio.run(go())
    assert [c[0] for c in app.vehicle.commands] == ["reposition", "resume"]
    assert app.control.owner is None and app.control.owed is None


def test_a_plugin_that_dies_holding_the_vehicle_is_handed_back_by_the_app():
    async def go():
        f = Flight(["thermal_loiter", "cloud_divert"])
        for _ in range(8):
            await f.step(1.0)
        assert f.app.control.owner == "thermal_loiter" and f.sent()[-1] == "reposition"
        assert f.machine.held_by == "thermal_loiter"

        def broken(ctx):
            raise ZeroDivisionError("a bug")
        f.loiter.on_tick = broken
        await f.step(1.0)
        assert "thermal_loiter" in f.app.plugins.disabled
        assert f.sent()[-1] == "resume" and f.app.control.owner is None
        assert f.app.commands_log[-1]["source"] == APP_SOURCE
        assert f.machine.state == State.IDLE and f.machine.held_by is None   # guidance learnt it too
    asyncio.run(go())


def test_the_loiter_never_believes_it_circles_when_the_vehicle_flies_something_else():
    async def go():
        f = Flight(["thermal_loiter"])
        for _ in range(8):
            await f.step(1.0)
        loiter, ctx = f.loiter, f.app.plugin_ctx
        assert loiter.loitering
        loiter.on_command_result(ctx, Intent("orbit", "re-centring", source="thermal_loiter"), False)
        assert loiter.loitering                    # a failed re-centre: the last orbit still flies
        loiter.on_command_result(ctx, Intent("divert", "a cloud", source="cloud_divert"), True)
        assert not loiter.loitering
        assert any(e["kind"] == "thermal_loiter" and "cloud_divert sent divert" in e["message"] for e in f.app.events)
        fresh = type(loiter)()                     # an entry orbit that was not carried out
        for _ in range(6):
            f.t += 1.0
            fresh.on_tick(ctx)
        assert fresh.loitering
        fresh.on_command_result(ctx, Intent("orbit", "circling here", source="thermal_loiter"), False)
        assert not fresh.loitering
    asyncio.run(go())


def test_a_divert_that_gave_way_to_another_plugin_does_not_set_the_cloud_aside():
    async def go():
        f = Flight(["cloud_divert"])
        first = await f.step(-0.4, send=False)          # the first divert, not sent: another intent went first
        m = f.machine
        assert m.state == State.DIVERTING and first[0].kind == "divert"
        first[0].data["superseded"] = True
        m.command_result(f.t, first[0], False)
        assert m.state == State.IDLE and m.visited == [] and "went first" in m.transitions[-1].reason
        await f.step(-0.4)
        assert m.state == State.DIVERTING and f.sent() == ["reposition"]   # chosen again, and sent this time
    asyncio.run(go())


def test_a_re_aim_not_carried_out_hands_the_mission_back_instead_of_leaving_the_old_aim_flying():
    """Before, a refused re-aim sent guidance to IDLE for good while PX4 went on holding at the earlier aim:
    nobody wanted the vehicle, and nobody handed it back."""
    async def go():
        f = Flight(["cloud_divert"])
        await f.step(-0.4)
        m = f.machine
        assert m.state == State.DIVERTING and f.sent() == ["reposition"] and f.app.control.owner == "cloud_divert"
        m.command_result(f.t, Intent("divert", "refined aim", *m.target_pos, source="cloud_divert"), False)
        assert m.state == State.IDLE                           # the cloud set aside: nothing left to chase
        await f.step(-0.4)
        await f.step(-0.4)
        assert f.sent() == ["reposition"]                      # a grace of 2 s to choose again
        await f.step(-0.4)
        assert f.sent() == ["reposition", "resume"] and f.app.control.owner is None
        assert f.app.commands_log[-1]["source"] == APP_SOURCE
        assert "cloud_divert no longer wants what the vehicle flies" in f.app.commands_log[-1]["reason"]
    asyncio.run(go())


def test_an_orbit_carried_out_after_the_loiter_ended_is_handed_back():
    """Paused while the loiter's first orbit was still in flight: the vehicle took it, the loiter had let go."""
    async def go():
        f = Flight(["thermal_loiter"])
        for _ in range(5):
            await f.step(1.0)
        (orbit,) = await f.step(1.0, send=False)
        assert orbit.kind == "orbit" and f.loiter.loitering
        f.app.guidance_enabled = False
        await f.step(1.0)                                      # paused before the orbit's result came back
        assert not f.loiter.loitering and f.sent() == []
        await f.app._carry_out(orbit)                          # ... and then the vehicle took it
        assert f.sent() == ["reposition"] and f.app.control.owner == "thermal_loiter"
        for _ in range(3):
            await f.step(1.0)
        assert f.sent() == ["reposition", "resume"] and f.app.control.owner is None
    asyncio.run(go())


def test_an_edit_left_by_a_command_given_up_is_taken_back_out_until_it_is_gone():
    """A re-aim that timed out may still land (MAVSDK's upload goes on underneath): the edit it leaves is
    the operator's mission changed.  The app restores it, and while it is on board and nobody holds the
    vehicle keeps restoring (at doubling intervals), not once."""
    from fakes import FakeArduPilot
    from soarguide.plugins import Intent

    class LateEdit(FakeArduPilot):
        def __init__(self):
            super().__init__()
            self.has_mission_edit = False
            self.restores_refused = 2

        async def reaim_mission(self, lat, lon, alt, search_radius_m=None, may_fly=None):
            self.commands.append(("reaim",))
            self.has_mission_edit = True          # it landed after all...
            self.last_outcome = "timed out after 30 s"
            return False                          # ...but was given up

        async def restore_mission(self):
            self.commands.append(("restore",))
            if self.restores_refused:
                self.restores_refused -= 1
                self.last_outcome = "timed out after 30 s"
                return False
            self.has_mission_edit = False
            return True

    async def go():
        vehicle = LateEdit()
        app = App(load_settings(None, ["app.plugins=[]"]), vehicle)
        t = [0.0]
        app.flight_time = lambda: t[0]
        app.update_authority()
        await app._run_command(Intent("divert", "test", 1000.0, 0.0, source="test"))
        for _ in range(60):                       # a minute of flight, one tick a second
            t[0] += 1.0
            vehicle.state.last_update = time.monotonic()
            app.hand_back_if_owed()
            if app._command_task is not None:
                await app._command_task
        return vehicle, app
    vehicle, app = asyncio.run(go())
    kinds = [c[0] for c in vehicle.commands]
    assert kinds[0] == "reaim" and kinds.count("restore") == 3 and not vehicle.has_mission_edit
    assert app.snapshot()["control"]["restore_owed"] is None
