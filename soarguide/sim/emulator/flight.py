"""The firmware's flight logic without MAVLink: modes, mission execution, ArduSoar, the floor.

``FlightCore.step(dt)`` runs one tick of what the autopilot would do and
drives ``GliderPhysics``.  Mode changes happen only through ``set_mode``
(called for DO_SET_MODE / SET_MODE / commands) or by the firmware's own logic,
each with a STATUSTEXT where the firmware sends one:

- mission end: ArduPlane switches to RTL ("Mission complete, changing mode
  to RTL", ArduPlane/commands_logic.cpp exit_mission_callback); PX4 stays in
  MISSION and loiters at the last item (navigator/mission.cpp, "Mission
  finished, loitering");
- ArduSoar (ArduPlane/soaring.cpp, mode_thermal.cpp,
  libraries/AP_Soaring/AP_Soaring.cpp): from AUTO, FBWB or CRUISE only, with
  SOAR_ENABLE set, throttle suppressed, after SOAR_MIN_CRSE_S of cruise and
  below SOAR_ALT_MAX, a filtered netto above the expected thermalling sink by
  SOAR_VSPEED switches to THERMAL ("Soaring: Thermal detected, entering
  THERMAL"); THERMAL exits to the previous mode above SOAR_ALT_MAX, below
  SOAR_ALT_MIN, or after SOAR_MIN_THML_S when the lift is weaker than
  SOAR_VSPEED.  Below SOAR_ALT_MIN the throttle is enabled (when the airframe
  has a motor) until SOAR_ALT_CUTOFF.  PX4 has no soaring controller.

Simplifications, stated: the thermal-centre estimate (ArduSoar's EKF) is a
first-order approach of the circle centre to the core (time constant
``CENTRING_TAU_S``); altitudes of waypoints are stored and reported but a
glider without motor cannot fly to them, so only their position is tracked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

from soarguide.sim.emulator.mission import (DO_JUMP, NAV_LAND, NAV_LOITER_TURNS, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF,
                                        MissionStore)
from soarguide.sim.emulator.params import ParamTable
from soarguide.sim.emulator import personality as P
from soarguide.geo import GeoOrigin
from soarguide.sim.glider import Demand, GliderPhysics, GliderState

CENTRING_TAU_S = 15.0
# ArduSoar's netto filter: filtered_reading = TE_FILT x reading + (1 - TE_FILT) x filtered_reading with
# TE_FILT 0.03 (libraries/AP_Soaring/Variometer.h), run at 50 Hz (ArduPlane/Plane.cpp SCHED_TASK
# update_soaring, 50): a first-order lag of 0.02 x 0.97 / 0.03 = 0.65 s.
VARIO_TAU_S = 0.65
SEV_INFO, SEV_NOTICE, SEV_WARNING, SEV_CRITICAL = (mav.MAV_SEVERITY_INFO, mav.MAV_SEVERITY_NOTICE,
                                                   mav.MAV_SEVERITY_WARNING, mav.MAV_SEVERITY_CRITICAL)


@dataclass
class Thermalling:
    centre: tuple[float, float]
    entered_t: float
    previous_mode: str


@dataclass
class FlightLog:
    thermals_entered: int = 0
    max_alt_m: float = 0.0
    motor_s: float = 0.0
    motor_runs: int = 0
    mode_changes: list[tuple[float, str, str]] = field(default_factory=list)   # (t, mode, reason)
    events: list[str] = field(default_factory=list)


# ArduPlane modes whose throttle the autopilot sets (Mode::does_auto_throttle): the soaring throttle rule acts in
# these; MANUAL, STABILIZE, ACRO, TRAINING and FBWA leave the throttle to the pilot's stick.
AUTO_THROTTLE_MODES = ("AUTO", "RTL", "LOITER", "GUIDED", "CIRCLE", "FBWB", "CRUISE", "THERMAL", "TAKEOFF")


class FlightCore:
    def __init__(self, pers: P.Personality, params: ParamTable, mission: MissionStore, home: GeoOrigin,
                 state: GliderState, physics: GliderPhysics, has_motor: bool, floor_m: float = 50.0) -> None:
        """``floor_m``: where the engine-off flight ends without ArduSoar's SOAR_ALT_MIN (PX4)."""
        self.pers = pers
        self.params = params
        self.mission = mission
        self.home = home
        self.s = state
        self.physics = physics
        self.has_motor = has_motor
        self.floor_m = floor_m
        self.t = 0.0
        self.mode = pers.start_mode
        self.armed = True
        self.in_air = True
        self.flight_over = False
        self.flight_over_t: float | None = None
        self.target: tuple[float, float] | None = None     # GUIDED / Hold / reposition point (north, east)
        self.target_radius_m: float | None = None
        self.target_alt_amsl_m: float | None = None
        self.loiter_centre: tuple[float, float] | None = None
        self.heading_hold: float | None = None
        self.thermal: Thermalling | None = None
        self.motor_on = False
        self.netto_filtered = 0.0
        self.cruise_since = 0.0
        self.mission_finished = False
        # The current item's progress since it started (_start_item): where its leg began (ArduPlane's
        # prev_WP_loc, for the finish line) and the angle a NAV_LOITER_TURNS has swept.
        self._leg_start: tuple[float, float] | None = None
        self._turns_swept = 0.0
        self._turns_last: float | None = None
        self.statustexts: list[tuple[int, str]] = []       # drained by the MAVLink side
        self.reached: list[int] = []                       # MISSION_ITEM_REACHED seqs, drained likewise
        self.log = FlightLog(max_alt_m=state.alt_m)

    # ------------------------------------------------------------------ helpers
    def text(self, severity: int, message: str) -> None:
        self.statustexts.append((severity, message[:50]))
        self.log.events.append(f"t={self.t:.0f} {message}")

    @property
    def mode_def(self) -> P.Mode:
        return self.pers.mode(self.mode)

    def soar_param(self, name: str, default: float) -> float:
        return self.params.get(name) if name in self.params else default

    def soaring_enabled(self) -> bool:
        return self.pers.soaring and self.soar_param("SOAR_ENABLE", 0) >= 1

    # -------------------------------------------------------------------- modes
    def set_mode(self, name: str, reason: str) -> bool:
        """Enter ``name``; False when this personality has no such mode or refuses it."""
        if name not in {m.name for m in self.pers.modes}:
            return False
        if name == "MISSION" and self.pers.name == "px4" and self.mission.count() == 0:
            # PX4 commander: Mission needs a valid mission (mode requirements); "not available" otherwise.
            self.text(SEV_CRITICAL, "Switching to Mission is currently not available")
            return False
        nav = self.pers.mode(name).nav
        previous = self.mode
        self.mode = name
        if nav in (P.NAV_LOITER_HERE,) or (nav == P.NAV_LOITER_TARGET and reason != "reposition"):
            self.loiter_centre = (self.s.north_m, self.s.east_m)
            if reason != "reposition":
                self.target = None
        if nav == P.NAV_HEADING:
            self.heading_hold = self.s.heading_deg
        if nav != P.NAV_THERMAL:
            self.thermal = None
        if nav == P.NAV_MISSION:
            self.mission_finished = False
            if previous != name:
                # ModeAuto::_enter -> AP_Mission::start_or_resume -> resume (MIS_RESTART 0): the current item
                # reloaded and restarted.  Asking for the mode already in changes nothing (Plane::set_mode).
                self.mission.resume()
        if previous != name:
            self.cruise_since = self.t if nav != P.NAV_THERMAL else self.cruise_since
            self.log.mode_changes.append((round(self.t, 1), name, reason))
            self.log.events.append(f"t={self.t:.0f} mode {name} ({reason})")
        return True

    def reposition(self, north_m: float, east_m: float, alt_amsl_m: float | None, radius_m: float | None) -> None:
        self.target = (north_m, east_m)
        self.target_alt_amsl_m = alt_amsl_m
        self.target_radius_m = radius_m if radius_m and radius_m > 0 else None
        self.log.events.append(f"t={self.t:.0f} reposition to {north_m:.0f} N {east_m:.0f} E")

    # ------------------------------------------------------------------ mission
    def _mission_nav(self) -> tuple[float, float] | None | str:
        """Target of the current mission item; runs DO_JUMPs; None at mission end."""
        m = self.mission
        for _ in range(m.count() + 2):   # bounded: a DO_JUMP loop cannot hang the tick
            item = m.active_item()
            if item is None:
                return None
            if item.command == DO_JUMP:
                target, repeat = int(item.param1), int(item.param2)
                done = m.jumps_done.get(m.current, 0)
                if repeat < 0 or done < repeat:      # -1 repeats for ever (AP_Mission / PX4 mission.cpp)
                    m.jumps_done[m.current] = done + 1
                    m.current = target
                else:
                    m.current += 1
                continue
            if not item.is_nav():
                m.current += 1   # DO_* commands: nothing to fly
                continue
            if m.needs_start():
                self._start_item()
                item = m.active_item()
                assert item is not None
            if item.command == NAV_RETURN_TO_LAUNCH:
                return "rtl"
            if item.command == NAV_TAKEOFF and self.in_air:
                self._reach(m.current)
                m.current += 1
                continue
            return self.home.to_local(item.x / 1e7, item.y / 1e7)
        return None

    def _start_item(self) -> None:
        """The current navigation item starts: loaded (ArduPlane's copy), its leg from here (set_next_WP's
        prev_WP_loc = current_loc) and its turns from zero (do_loiter_turns)."""
        self.mission.start_current()
        self._leg_start = (self.s.north_m, self.s.east_m)
        self._turns_swept, self._turns_last = 0.0, None

    def _reach(self, seq: int) -> None:
        self.reached.append(seq)
        if self.pers.name == "ardupilot":
            # ArduPlane/commands_logic.cpp verify_nav_wp: "Reached waypoint #%i dist %um"
            self.text(SEV_INFO, f"Reached waypoint #{seq} dist 0m")
        else:
            self.text(SEV_INFO, f"Reached item {seq}")

    def _mission_demand(self) -> Demand:
        nav = self._mission_nav()
        if nav == "rtl":
            return self._rtl_demand()
        if nav is None:
            if not self.mission_finished:
                self.mission_finished = True
                if self.pers.name == "ardupilot":
                    self.text(SEV_INFO, "Mission complete, changing mode to RTL")
                    self.set_mode("RTL", "mission end")
                    return self._rtl_demand()
                self.text(SEV_INFO, "Mission finished, loitering")
                self.loiter_centre = (self.s.north_m, self.s.east_m)
            return Demand(centre=self.loiter_centre, radius_m=self._loiter_radius())
        tn, te = nav  # type: ignore[misc]
        item = self.mission.active_item()
        if item is not None and item.command in (NAV_LOITER_UNLIM, NAV_LAND):
            return Demand(centre=(tn, te), radius_m=self._loiter_radius())
        if item is not None and item.command == NAV_LOITER_TURNS:
            return self._loiter_turns_demand(item, tn, te)
        dist = math.hypot(tn - self.s.north_m, te - self.s.east_m)
        if dist <= self._acceptance_m(item, tn, te) or self._passed(tn, te):
            self._reach(self.mission.current)
            self.mission.current += 1
            return self._mission_demand()
        return Demand(heading_deg=math.degrees(math.atan2(te - self.s.east_m, tn - self.s.north_m)) % 360.0)

    def _loiter_turns_demand(self, item, tn: float, te: float) -> Demand:
        """NAV_LOITER_TURNS (ArduPlane verify_loiter_turns): circle param3 m (WP_LOITER_RAD when 0) for param1
        turns, counting the angle swept once on the circle, then go on to the next item."""
        radius = abs(item.param3) or self._loiter_radius()
        dn, de = self.s.north_m - tn, self.s.east_m - te
        if math.hypot(dn, de) < radius + 30.0:
            bearing = math.degrees(math.atan2(de, dn))
            if self._turns_last is not None:
                self._turns_swept += abs((bearing - self._turns_last + 180.0) % 360.0 - 180.0)
            self._turns_last = bearing
        if self._turns_swept >= 360.0 * max(1.0, item.param1):
            self._reach(self.mission.current)
            self.mission.current += 1
            return self._mission_demand()
        return Demand(centre=(tn, te), radius_m=radius, ccw=item.param3 < 0)

    def _acceptance_m(self, item, tn: float, te: float) -> float:
        """When a waypoint counts as reached.

        ArduPlane (``commands_logic.cpp`` verify_nav_wp): the item's own acceptance radius when set
        (MAVLink param2, kept in the low byte of p1 by AP_Mission), else L1's turn_distance(WP_RADIUS,
        next turn angle): WP_RADIUS x angle / 90 below 90 deg, so a waypoint on a straight line is flown
        up to.  PX4: its acceptance radius.
        """
        if self.pers.name != "ardupilot":
            return self.pers.wp_radius_m
        acp = int(item.param2) & 0xFF if item is not None and item.param2 > 0 else 0
        if acp > 0:
            return float(acp)
        wp_radius = abs(self.soar_param("WP_RADIUS", self.pers.wp_radius_m))
        nxt = self._next_nav_position()
        if nxt is None:
            return wp_radius
        inbound = math.atan2(te - self.s.east_m, tn - self.s.north_m)
        outbound = math.atan2(nxt[1] - te, nxt[0] - tn)
        angle = abs(math.degrees((outbound - inbound + math.pi) % (2 * math.pi) - math.pi))
        return wp_radius * min(1.0, angle / 90.0)

    def _next_nav_position(self) -> tuple[float, float] | None:
        for seq in range(self.mission.current + 1, self.mission.count()):
            item = self.mission.item(seq)
            if item is not None and item.is_nav() and item.command not in (NAV_RETURN_TO_LAUNCH,):
                return self.home.to_local(item.x / 1e7, item.y / 1e7)
        return None

    def _passed(self, tn: float, te: float) -> bool:
        """ArduPlane's past_interval_finish_line: beyond the line through the waypoint square to the leg."""
        if self.pers.name != "ardupilot" or self._leg_start is None:
            return False
        ln, le = tn - self._leg_start[0], te - self._leg_start[1]
        if ln * ln + le * le < 1.0:
            return False
        return (self.s.north_m - tn) * ln + (self.s.east_m - te) * le > 0.0

    def _loiter_radius(self) -> float:
        name = "WP_LOITER_RAD" if self.pers.name == "ardupilot" else "NAV_LOITER_RAD"
        return abs(self.soar_param(name, self.pers.loiter_radius_m))

    def _rtl_demand(self) -> Demand:
        return Demand(centre=(0.0, 0.0), radius_m=self._loiter_radius())

    # ------------------------------------------------------------------ ArduSoar
    def _thermal_radius(self) -> float:
        bank = math.radians(self.soar_param("SOAR_THML_BANK", 30.0))
        return self.s.speed_mps ** 2 / (9.81 * math.tan(bank))

    def _expected_thermal_sink(self) -> float:
        return self.physics.sink_at_bank(self.soar_param("SOAR_THML_BANK", 30.0))

    def _soaring_tick(self, dt: float) -> None:
        if not self.soaring_enabled():
            return
        alt = self.s.alt_m
        alt_min, alt_max = self.soar_param("SOAR_ALT_MIN", 50.0), self.soar_param("SOAR_ALT_MAX", 350.0)
        cutoff = self.soar_param("SOAR_ALT_CUTOFF", 250.0)
        if self.mode in AUTO_THROTTLE_MODES:
            # AP_Soaring::suppress_throttle, called by Plane::update_soaring whenever soaring is active,
            # whatever the mode (the thermal entry below is what only AUTO, FBWB and CRUISE allow): throttle
            # enabled below SOAR_ALT_MIN, suppressed above the cutoff; it acts in the auto-throttle modes
            # (RTL after "Mission complete" included), the pilot's stick has it in the manual ones.
            if self.motor_on and alt >= cutoff:
                self.motor_on = False
                self.text(SEV_INFO, f"Soaring: throttle suppressed above {cutoff:.0f} m")
            elif not self.motor_on and alt < alt_min and self.has_motor:
                self.motor_on = True
                self.log.motor_runs += 1
                self.text(SEV_INFO, "Soaring: below SOAR_ALT_MIN, throttle enabled")
        if self.mode in ("AUTO", "FBWB", "CRUISE"):
            if (not self.motor_on and self.t - self.cruise_since >= self.soar_param("SOAR_MIN_CRSE_S", 10)
                    and alt < alt_max
                    and self.netto_filtered - self._expected_thermal_sink() > self.soar_param("SOAR_VSPEED", 0.7)):
                h = math.radians(self.s.heading_deg)
                ahead = self.soar_param("SOAR_DIST_AHEAD", 5.0)
                centre = (self.s.north_m + ahead * math.cos(h), self.s.east_m + ahead * math.sin(h))
                previous = self.mode
                self.text(SEV_INFO, "Soaring: Thermal detected, entering THERMAL")
                self.set_mode("THERMAL", "soaring: thermal detected")
                self.thermal = Thermalling(centre, self.t, previous)
                self.log.thermals_entered += 1
        elif self.mode == "THERMAL" and self.thermal is not None:
            th = self.thermal
            core = self.physics.nearest_core()
            if core is not None:
                k = min(1.0, dt / CENTRING_TAU_S)
                th.centre = (th.centre[0] + k * (core[0] - th.centre[0]), th.centre[1] + k * (core[1] - th.centre[1]))
            reason = None
            if alt > alt_max:
                reason = "Too high"
            elif alt < alt_min:
                reason = "Too low"
            elif (self.t - th.entered_t > self.soar_param("SOAR_MIN_THML_S", 20)
                  and self.netto_filtered - self._expected_thermal_sink() < self.soar_param("SOAR_VSPEED", 0.7)):
                reason = "Thermal weak"
            if reason:
                # mode_thermal.cpp restore_mode(): back to the mode it came from.
                self.text(SEV_INFO, f"Soaring: {reason}, restoring {th.previous_mode}")
                self.set_mode(th.previous_mode, f"soaring: {reason.lower()}")

    def target_point(self) -> tuple[float, float] | None:
        """Where the position controller is going (north, east), as POSITION_TARGET_GLOBAL_INT reports it."""
        nav = self.mode_def.nav
        if nav == P.NAV_LOITER_TARGET:
            return self.target or self.loiter_centre
        if nav == P.NAV_LOITER_HERE:
            return self.loiter_centre
        if nav == P.NAV_MISSION:
            item = self.mission.active_item()
            if item is not None and item.is_nav() and item.command != NAV_RETURN_TO_LAUNCH:
                return self.home.to_local(item.x / 1e7, item.y / 1e7)
        return None

    # ---------------------------------------------------------------------- tick
    def demand(self) -> Demand:
        nav = self.mode_def.nav
        if nav == P.NAV_MISSION:
            d = self._mission_demand()
        elif nav == P.NAV_LOITER_TARGET:
            centre = self.target or self.loiter_centre or (self.s.north_m, self.s.east_m)
            d = Demand(centre=centre, radius_m=self.target_radius_m or self._loiter_radius())
        elif nav == P.NAV_LOITER_HERE:
            d = Demand(centre=self.loiter_centre or (self.s.north_m, self.s.east_m), radius_m=self._loiter_radius())
        elif nav == P.NAV_RTL:
            d = self._rtl_demand()
        elif nav == P.NAV_THERMAL and self.thermal is not None:
            d = Demand(centre=self.thermal.centre, radius_m=self._thermal_radius(),
                       max_bank_deg=self.soar_param("SOAR_THML_BANK", 30.0) + 10.0)
        else:
            d = Demand(heading_deg=self.heading_hold if self.heading_hold is not None else self.s.heading_deg)
        d.motor = self.motor_on
        return d

    def step(self, dt: float) -> None:
        self.t += dt
        if self.flight_over:
            return
        self.physics.step(dt, self.demand())
        a = 1.0 - math.exp(-dt / VARIO_TAU_S)   # exact for any step (the MC steps 1 s, fly-sim 0.1 s)
        self.netto_filtered += a * (self.s.air_mps - self.netto_filtered)
        self._soaring_tick(dt)
        if self.motor_on:
            self.log.motor_s += dt
        self.log.max_alt_m = max(self.log.max_alt_m, self.s.alt_m)
        floor = self.soar_param("SOAR_ALT_MIN", 50.0) if self.pers.soaring else self.floor_m
        if self.s.alt_m <= floor and not self.motor_on and not (self.has_motor and self.pers.soaring):
            self.flight_over = True
            self.flight_over_t = self.t
            self.in_air = False
            self.s.climb_mps = self.s.air_mps = 0.0
            self.text(SEV_WARNING, f"SIM: engine-off flight over at {floor:.0f} m")

