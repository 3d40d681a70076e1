"""Flight physics of the simulated glider autopilot.

The model of the flight simulation (paper section 6.2: constant speed and
sink, thermals with a climb rate up to their top), flown in continuous time
with turns, so it can stand in for an autopilot over MAVLink:

- MISSION: fly toward the mission destination F;
- HOLD (after DO_REPOSITION): fly to the reposition point and orbit it;
- MISSION with an uploaded mission: fly its waypoints in order, then F;
- an ArduSoar-like soaring controller notices a thermal when the aircraft
  passes within its core radius, circles in it up to its top (or
  SOAR_ALT_MAX), then carries on.  Profile ``ardupilot``: only in MISSION
  (AUTO), as real ArduSoar (GUIDED turns it off, which is why soarguide
  re-aims the mission there).  Profile ``px4``: in every mode (real PX4 has
  no soaring controller; the simulator stands in for one so that the PX4-style
  reposition divert can be tested end to end).

Engine-off flight ends at SOAR_ALT_MIN: the glider is then "landed" for the
purpose of flight time (a real one would start its motor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from soarguide.angles import angle_diff
from soarguide.simulation.scenario import Scenario
from soarguide.simulation.world import World

TURN_RATE_DPS = 12.0            # standard-rate-ish turn of a sailplane
THERMAL_CIRCLE_S = 25.0         # one circle in a thermal
THERMAL_CIRCLE_RADIUS_M = 55.0
ORBIT_RADIUS_M = 120.0


@dataclass
class GliderState:
    t: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 185.0          # above the ground at home
    heading_deg: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = -1.5       # glide attitude
    climb_mps: float = 0.0
    speed_mps: float = 13.6
    mode: str = "MISSION"
    target: tuple[float, float] | None = None
    thermal: int | None = None
    thermal_angle: float = 0.0
    landed: bool = False
    landed_t: float | None = None
    thermals_entered: int = 0
    max_alt_m: float = 0.0
    motor_on: bool = False
    motor_s: float = 0.0
    motor_runs: int = 0
    events: list[str] = field(default_factory=list)
    mission: list[tuple[float, float]] = field(default_factory=list)
    mission_index: int = 0
    items_completed: int = 0


class GliderSim:
    def __init__(self, scenario: Scenario, world: World, profile: str = "px4") -> None:
        if profile not in ("px4", "ardupilot"):
            raise ValueError(f"unknown autopilot profile {profile!r}")
        self.profile = profile
        self.sc = scenario
        self.world = world
        g = scenario.glider
        fx, fy = world.finish
        self.state = GliderState(alt_m=g.start_alt_m, speed_mps=g.speed_mps,
                                 heading_deg=math.degrees(math.atan2(fx, fy)) % 360.0, max_alt_m=g.start_alt_m)

    # ------------------------------------------------------------ commands
    def reposition(self, north_m: float, east_m: float) -> None:
        self.state.mode = "HOLD"
        self.state.target = (north_m, east_m)
        self.state.events.append(f"t={self.state.t:.0f} reposition to {north_m:.0f} N {east_m:.0f} E")

    def set_mission(self, points: list[tuple[float, float]], current: int = 0) -> None:
        self.state.mission = list(points)
        self.state.mission_index = max(0, min(current, len(points)))
        self.state.events.append(f"t={self.state.t:.0f} mission of {len(points)} waypoint(s), current {current}")

    def set_mission_current(self, index: int) -> None:
        self.state.mission_index = max(0, min(index, len(self.state.mission)))

    def soaring_active(self) -> bool:
        return self.profile == "px4" or self.state.mode == "MISSION"

    def set_mode(self, mode: str) -> None:
        if mode == "MISSION":
            self.state.target = None
        self.state.mode = mode
        self.state.events.append(f"t={self.state.t:.0f} mode {mode}")

    # ------------------------------------------------------------- physics
    def _desired_heading(self) -> float | None:
        s = self.state
        if s.mode == "HOLD" and s.target is not None:
            tn, te = s.target
        elif s.mode == "MISSION" and s.mission_index < len(s.mission):
            tn, te = s.mission[s.mission_index]
            if math.hypot(tn - s.north_m, te - s.east_m) < ORBIT_RADIUS_M:
                s.mission_index += 1
                s.items_completed += 1
                s.events.append(f"t={s.t:.0f} reached mission item {s.mission_index - 1}")
                return self._desired_heading()
        else:
            te, tn = self.world.finish
        dn, de = tn - s.north_m, te - s.east_m
        d = math.hypot(dn, de)
        if d < ORBIT_RADIUS_M:
            return None  # arrived: orbit
        return math.degrees(math.atan2(de, dn)) % 360.0

    def step(self, dt: float) -> None:
        s = self.state
        g = self.sc.glider
        if s.landed:
            s.t += dt
            return
        s.t += dt
        if s.thermal is not None:
            th = self.world.thermals[s.thermal]
            rate = 360.0 / THERMAL_CIRCLE_S
            s.thermal_angle = (s.thermal_angle + rate * dt) % 360.0
            a = math.radians(s.thermal_angle)
            s.north_m = th.y + THERMAL_CIRCLE_RADIUS_M * math.cos(a)
            s.east_m = th.x + THERMAL_CIRCLE_RADIUS_M * math.sin(a)
            s.heading_deg = (s.thermal_angle + 90.0) % 360.0
            s.roll_deg, s.pitch_deg = 28.0, 1.0
            top = min(th.top_m, g.alt_max_m)
            s.climb_mps = th.climb_mps
            s.alt_m = min(top, s.alt_m + th.climb_mps * dt)
            s.max_alt_m = max(s.max_alt_m, s.alt_m)
            if s.alt_m >= top - 1e-6:
                th.used = True
                s.thermal = None
                s.events.append(f"t={s.t:.0f} left thermal at {s.alt_m:.0f} m")
            return
        want = self._desired_heading()
        if want is None:
            turn = TURN_RATE_DPS  # orbit the point
        else:
            turn = max(-TURN_RATE_DPS, min(TURN_RATE_DPS, angle_diff(want, s.heading_deg) / max(dt, 1e-3)))
        s.heading_deg = (s.heading_deg + turn * dt) % 360.0
        s.roll_deg = max(-35.0, min(35.0, turn * 2.0))
        s.pitch_deg = -1.5
        h = math.radians(s.heading_deg)
        s.north_m += s.speed_mps * math.cos(h) * dt
        s.east_m += s.speed_mps * math.sin(h) * dt
        if s.motor_on:
            # ArduSoar stage 2: motor climb to SOAR_ALT_CUTOFF, then glide again.
            s.climb_mps = g.motor_climb_mps
            s.alt_m += g.motor_climb_mps * dt
            s.motor_s += dt
            if s.alt_m >= g.start_alt_m:
                s.motor_on = False
                s.events.append(f"t={s.t:.0f} motor off at {s.alt_m:.0f} m")
            return
        s.climb_mps = -g.sink_mps
        s.alt_m -= g.sink_mps * dt
        if s.alt_m <= g.alt_min_m and g.motor:
            s.motor_on = True
            s.motor_runs += 1
            s.events.append(f"t={s.t:.0f} SOAR_ALT_MIN: motor on")
            return
        if s.alt_m <= g.alt_min_m:
            s.alt_m = g.alt_min_m
            s.landed, s.landed_t = True, s.t
            s.climb_mps = 0.0
            s.events.append(f"t={s.t:.0f} reached SOAR_ALT_MIN: engine-off flight over")
            return
        for i, th in enumerate(self.world.thermals):
            if self.soaring_active() and not th.used and math.hypot(th.y - s.north_m, th.x - s.east_m) <= th.radius_m:
                s.thermal = i
                s.thermals_entered += 1
                s.thermal_angle = math.degrees(math.atan2(s.east_m - th.x, s.north_m - th.y)) % 360.0
                s.events.append(f"t={s.t:.0f} entered thermal {i} at {s.alt_m:.0f} m")
                break
        s.max_alt_m = max(s.max_alt_m, s.alt_m)

    @property
    def flight_time_s(self) -> float:
        s = self.state
        return s.landed_t if s.landed_t is not None else s.t
