"""The emulator's flight logic without MAVLink: ArduSoar's rules, mission end, thermals, the floor, the camera."""

import dataclasses
import math

import numpy as np
import pytest

from soarguide.closedloop import DEFAULT_WORLD
from soarguide.sim.scenario import load_scenario
from soarguide.sim.camera import SimCamera
from soarguide.sim.server import build_core

THERMAL_N, THERMAL_E = 2050.0, 820.0   # the strong thermal of the default world


def core(profile: str, **glider):
    sc = load_scenario(str(DEFAULT_WORLD))
    if glider:
        sc = dataclasses.replace(sc, glider=dataclasses.replace(sc.glider, **glider))
    return build_core(sc, profile)


def fly(c, seconds: float, dt: float = 0.1, until=None):
    end = c.t + seconds
    while c.t < end and not c.flight_over:
        c.step(dt)
        if until is not None and until(c):
            return True
    return False


def put_over_thermal(c, offset_m: float = 0.0):
    c.s.north_m, c.s.east_m = THERMAL_N - 400.0 + offset_m, THERMAL_E
    c.s.heading_deg = 0.0
    c.heading_hold = 0.0


@pytest.mark.parametrize("mode", ["AUTO", "FBWB", "CRUISE"])
def test_ardusoar_enters_thermal_from_its_three_modes(mode):
    c = core("ardupilot")
    assert c.set_mode(mode, "test")
    put_over_thermal(c)
    if mode == "AUTO":   # a mission leg straight through the thermal
        c.mission.items[0] = dataclasses.replace(c.mission.items[0], x=int(round(c.home.to_global(5000, THERMAL_E)[0] * 1e7)),
                                                 y=int(round(c.home.to_global(5000, THERMAL_E)[1] * 1e7)))
    c.cruise_since = -100.0
    assert fly(c, 120, until=lambda c: c.mode == "THERMAL")
    assert ("Soaring: Thermal detected, entering THERMAL") in c.log.events[-2]
    alt0 = c.s.alt_m
    fly(c, 120)
    assert c.mode == "THERMAL" and c.s.alt_m > alt0 + 80           # centred and climbing
    dist = math.hypot(c.s.north_m - THERMAL_N, c.s.east_m - THERMAL_E)
    assert dist < 120


@pytest.mark.parametrize("profile,mode", [("ardupilot", "GUIDED"), ("ardupilot", "LOITER"), ("ardupilot", "RTL"),
                                          ("ardupilot", "MANUAL"), ("px4", "MISSION"), ("px4", "POSCTL")])
def test_no_automatic_thermalling_elsewhere(profile, mode):
    c = core(profile)
    c.set_mode(mode, "test")
    put_over_thermal(c)
    if mode in ("GUIDED", "LOITER"):
        c.reposition(THERMAL_N, THERMAL_E, None, None)
    c.cruise_since = -100.0
    fly(c, 200)
    assert c.log.thermals_entered == 0 and "THERMAL" not in [m for _, m, _ in c.log.mode_changes]


def test_soaring_disabled_by_soar_enable():
    c = core("ardupilot")
    c.params.set("SOAR_ENABLE", 0)
    put_over_thermal(c)
    c.set_mode("CRUISE", "test")
    fly(c, 120)
    assert c.log.thermals_entered == 0


def test_thermal_exits_at_soar_alt_max_back_to_the_previous_mode():
    c = core("ardupilot")
    c.params.set("SOAR_ALT_MAX", 320.0)
    c.set_mode("CRUISE", "test")
    put_over_thermal(c)
    c.cruise_since = -100.0
    assert fly(c, 120, until=lambda c: c.mode == "THERMAL")
    assert fly(c, 400, until=lambda c: c.mode != "THERMAL")
    assert c.mode == "CRUISE" and any("Too high, restoring CRUISE" in e for e in c.log.events)
    assert 315 < c.s.alt_m < 335


def test_a_thermal_entered_above_its_top_is_not_a_teleport():
    c = core("px4")
    th = c.physics.world.thermals[0]
    c.s.alt_m = th.top_m + 200.0
    c.set_mode("LOITER", "test")
    c.reposition(THERMAL_N, THERMAL_E, None, None)
    c.s.north_m, c.s.east_m = THERMAL_N, THERMAL_E + 80
    alts = []
    for _ in range(600):
        c.step(0.1)
        alts.append(c.s.alt_m)
    steps = np.diff(alts)
    assert steps.max() <= 0.0 and steps.min() > -0.1       # no jump: only the glider's own sink (< 1 m/s)
    assert alts[-1] > th.top_m + 200.0 - 60.0


def test_px4_loiter_in_lift_climbs_without_a_soaring_controller():
    c = core("px4")
    c.set_mode("LOITER", "test")
    c.reposition(THERMAL_N, THERMAL_E, None, None)
    c.s.north_m, c.s.east_m = THERMAL_N - 100, THERMAL_E
    alt0 = c.s.alt_m
    fly(c, 200)
    assert c.s.alt_m > alt0 + 100 and c.mode == "LOITER" and c.log.thermals_entered == 0


def test_mission_end_per_firmware():
    for profile, mode, text in (("ardupilot", "RTL", "Mission complete, changing mode to RTL"),
                                ("px4", "MISSION", "Mission finished, loitering")):
        c = core(profile, start_alt_m=5000.0, alt_max_m=6000.0)
        fly(c, 1200, until=lambda c: c.mission_finished)
        assert c.mode == mode and any(text in e for e in c.log.events), profile


def test_reaching_the_floor_ends_the_flight_with_a_statustext():
    c = core("ardupilot")
    c.set_mode("CRUISE", "test")
    c.s.heading_deg = c.heading_hold = 180.0       # away from every thermal
    fly(c, 2000)
    assert c.flight_over and not c.in_air and c.s.alt_m <= 100.5
    assert any("engine-off flight over" in text for _, text in c.statustexts)
    t_over, alt_over = c.t, c.s.alt_m
    fly(c, 50)
    assert c.s.alt_m == alt_over and c.flight_over_t <= t_over


def test_motor_below_soar_alt_min_climbs_to_the_cutoff():
    c = core("ardupilot", motor=True)
    c.set_mode("CRUISE", "test")
    c.s.heading_deg = c.heading_hold = 180.0
    lowest = c.s.alt_m
    for _ in range(15000):
        c.step(0.1)
        lowest = min(lowest, c.s.alt_m)
    assert not c.flight_over and c.log.motor_runs >= 1 and c.log.motor_s > 0
    assert 95 < lowest < 100.5                          # caught at SOAR_ALT_MIN (100 m), not below
    assert any("throttle suppressed above 250 m" in e for e in c.log.events)   # and climbed to the cutoff


def test_camera_horizon_follows_roll_and_hides_nothing_below_it():
    sc = load_scenario(str(DEFAULT_WORLD))
    c = build_core(sc, "px4")
    cam = SimCamera(c.physics.world)
    level = cam.horizon_rows(0.0, 0.0)
    banked = cam.horizon_rows(0.0, 30.0)
    assert abs(level[0] - level[-1]) < 1.0
    assert banked[0] - banked[-1] > 100.0 or banked[-1] - banked[0] > 100.0     # tilted
    # Looking at the strong thermal's cloud from far away, banked: below the horizon is ground only.
    img = cam.render(-6000.0, THERMAL_E, 250.0, 0.0, pitch_deg=0.0, roll_deg=35.0, frame_seed=1)
    rows = cam.horizon_rows(0.0, 35.0)
    below = np.arange(img.shape[0])[:, None] >= np.ceil(rows)[None, :] + 1
    ground = img[below].reshape(-1, 3).astype(int)
    assert ground.size and (ground.max(axis=0) - ground.min(axis=0)).max() == 0
    above = img[~below].reshape(-1, 3).astype(int)
    assert (above.max(axis=0) - above.min(axis=0)).max() > 50                    # sky with a cloud


@pytest.mark.parametrize("mode", ["AUTO", "RTL", "LOITER", "GUIDED", "CIRCLE", "FBWB", "CRUISE"])
def test_the_motor_follows_ardusoars_altitude_rule_in_every_auto_throttle_mode(mode):
    """AP_Soaring::suppress_throttle runs whatever the mode: after "Mission complete -> RTL" a running motor
    stopped at the cutoff and a stopped one started below SOAR_ALT_MIN (it ran only in AUTO, FBWB, CRUISE:
    2679 s of motor and a 1094 m peak against a 250 m cutoff in a 10 km-finish run)."""
    c = core("ardupilot", motor=True)
    assert c.set_mode(mode, "test") and c.mode == mode
    c.motor_on, c.s.alt_m = True, 260.0                       # above the cutoff with the motor running
    c.step(0.1)
    assert not c.motor_on
    c.s.alt_m = 90.0                                          # below SOAR_ALT_MIN (100 m) with it stopped
    c.step(0.1)
    assert c.motor_on and c.log.motor_runs >= 1


@pytest.mark.parametrize("mode", ["MANUAL", "FBWA"])
def test_in_the_pilots_throttle_modes_the_motor_is_left_alone(mode):
    c = core("ardupilot", motor=True)
    assert c.set_mode(mode, "test") and c.mode == mode
    c.motor_on, c.s.alt_m = True, 260.0
    c.step(0.1)
    assert c.motor_on


def _divert_then_operator_waypoint(c):
    """The operator's waypoint with a one-turn NAV_LOITER_TURNS put before it near the aircraft, as soarguide's
    re-aim inserts one, flown until the turn is done and the waypoint is the current item."""
    from soarguide.sim.emulator.mission import NAV_LOITER_TURNS
    m = c.mission
    home, wp = m.listing()[0], m.item(1)
    lat, lon = c.home.to_global(c.s.north_m + 300.0, c.s.east_m)
    divert = dataclasses.replace(wp, seq=1, command=NAV_LOITER_TURNS, param1=1.0, param3=60.0,
                                 x=int(round(lat * 1e7)), y=int(round(lon * 1e7)))
    m.replace_all([home, divert, dataclasses.replace(wp, seq=2)])
    assert m.set_current(1)
    assert fly(c, 300, until=lambda c: m.current == 2)
    return home, wp


def test_ardupilot_flies_its_loaded_item_while_a_hand_back_upload_rewrites_the_mission():
    """AP_Mission flies a copy of the running navigation command (_nav_cmd): MISSION_COUNT's truncate only
    lowers the count, items written in the transfer change storage, and only MISSION_SET_CURRENT restarts the
    command from storage.  The emulator once moved the index onto the finished divert at the truncate,
    counted its old turns as done and went to RTL ("Mission complete"): half the ArduPilot closed-loop runs
    with cloud tracks ended so, for a flaw real ArduPlane does not have."""
    c = core("ardupilot")
    m = c.mission
    home, wp = _divert_then_operator_waypoint(c)
    flying = m.active_item()
    m.truncate(2)                          # the hand-back: home and the operator's waypoint
    fly(c, 2.0)
    assert m.current == 2 and m.active_item() == flying and m.count() == 2   # index past the end, still flown
    m.write_item(0, home)
    m.write_item(1, dataclasses.replace(wp, seq=1))
    fly(c, 2.0)
    m.upload_complete()
    fly(c, 2.0)
    assert m.current == 2 and c.mode == "AUTO"
    assert m.set_current(1)
    fly(c, 10.0)
    assert c.mode == "AUTO" and m.current == 1 and (m.active_item().x, m.active_item().y) == (wp.x, wp.y)
    assert not any("Mission complete" in e for e in c.log.events)


def test_ardupilot_finishing_the_loaded_item_past_a_truncated_end_completes_the_mission():
    """The other side of the same rule, as strict as the firmware: when the running command completes while
    the count says the mission ends before it, advance_current_nav_cmd finds nothing and ArduPlane goes RTL."""
    c = core("ardupilot")
    m = c.mission
    _divert_then_operator_waypoint(c)
    m.truncate(2)
    c.s.north_m, c.s.east_m = c.home.to_local(m.active_item().x / 1e7, m.active_item().y / 1e7)   # at the waypoint
    fly(c, 2.0)
    assert c.mode == "RTL" and any("Mission complete" in e for e in c.log.events)


def test_ardupilot_replacing_the_running_item_takes_effect_when_auto_is_entered_again():
    """replace_cmd: "replacing the current active command will have no effect until the command is
    restarted"; entering AUTO (AP_Mission::resume) reloads it from storage."""
    c = core("ardupilot")
    m = c.mission
    fly(c, 2.0)
    before = c.target_point()
    lat, lon = c.home.to_global(0.0, 5000.0)
    m.write_item(1, dataclasses.replace(m.item(1), x=int(round(lat * 1e7)), y=int(round(lon * 1e7))))
    fly(c, 2.0)
    assert c.target_point() == before
    assert c.set_mode("FBWB", "test") and c.set_mode("AUTO", "test")
    fly(c, 0.5)
    assert c.target_point() == pytest.approx((0.0, 5000.0), abs=1.0)
