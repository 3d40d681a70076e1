"""Flight physics of the simulated glider: the air and the airframe, no autopilot logic.

- Air: each thermal of the world is an updraft with a Gaussian core
  (``w = w0 * exp(-(r/R)^2)``), where ``w0`` is the thermal's net climb rate
  while circling plus the glider's sink, so an aircraft circling near the
  core climbs at the thermal's stated rate.  The updraft tapers to zero over
  the top ``THERMAL_TAPER_M`` below the thermal's top: above the top there is
  no lift at all, so a glider that arrives high simply glides on through.
- Or, for the Monte Carlo, any ``Air`` (``soarguide.sim.air``:
  Allen's updrafts, lean, life cycles) with a uniform wind that carries the
  aircraft.
- Airframe: constant airspeed and a still-air sink rate that grows with bank
  as ``sink / cos(bank)^1.5`` (the load factor on a parabolic polar), or a
  speed polar in ArduSoar's form (``soarguide.sim.airframe``);
  bank-limited coordinated turns (turn rate ``g tan(bank) / V``) with a
  finite roll rate; an optional motor that climbs at a fixed rate.

The autopilot (``soarguide.sim.emulator.flight``) decides what to fly and hands
this module a ``Demand`` each step: a heading, or a circle to fly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from soarguide.angles import angle_diff
from soarguide.sim.airframe import Polar
from soarguide.sim.world import World

G = 9.81
ROLL_RATE_DPS = 30.0           # roll-in rate of a small sailplane
THERMAL_TAPER_M = 100.0
HEADING_GAIN = 0.8             # turn rate per degree of heading error (1/s)


@dataclass
class Demand:
    """What the autopilot wants this step: a heading, or a circle (centre, radius, direction)."""
    heading_deg: float | None = None
    centre: tuple[float, float] | None = None      # (north_m, east_m)
    radius_m: float = 60.0
    ccw: bool = False
    max_bank_deg: float = 45.0
    motor: bool = False


@dataclass
class GliderState:
    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 0.0             # above home
    heading_deg: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = -1.5
    speed_mps: float = 13.6
    climb_mps: float = 0.0
    air_mps: float = 0.0           # vertical speed of the air at the aircraft (netto)


def updraft(world: World, north_m: float, east_m: float, alt_m: float, sink_mps: float) -> float:
    """Vertical air speed (m/s, up positive) at a point."""
    w = 0.0
    for th in world.thermals:
        if alt_m >= th.top_m:
            continue
        r2 = (th.y - north_m) ** 2 + (th.x - east_m) ** 2
        if r2 > 9.0 * th.radius_m ** 2:
            continue
        taper = min(1.0, (th.top_m - alt_m) / THERMAL_TAPER_M)
        w += (th.climb_mps + sink_mps) * math.exp(-r2 / th.radius_m ** 2) * taper
    return w


class Air(Protocol):
    def vertical_wind_mps(self, north_m: float, east_m: float, z_m: float, t_s: float) -> float: ...

    def nearest_core(self, north_m: float, east_m: float, z_m: float, t_s: float) -> tuple[float, float] | None: ...


class GliderPhysics:
    def __init__(self, world: World, sink_mps: float, motor_climb_mps: float, state: GliderState,
                 air: Air | None = None, polar: Polar | None = None,
                 wind_ne_mps: tuple[float, float] = (0.0, 0.0)) -> None:
        self.world = world
        self.sink_mps = polar.sink_mps(state.speed_mps) if polar is not None else sink_mps
        self.motor_climb_mps = motor_climb_mps
        self.state = state
        self.air = air
        self.polar = polar
        self.wind_ne_mps = wind_ne_mps
        self.t = 0.0

    def sink_at_bank(self, bank_deg: float) -> float:
        """Still-air sink (m/s, down positive) at the current airspeed and a bank."""
        if self.polar is not None:
            return self.polar.sink_mps(self.state.speed_mps, bank_deg)
        return self.sink_mps / max(math.cos(math.radians(bank_deg)), 0.2) ** 1.5

    def nearest_core(self) -> tuple[float, float] | None:
        """Where the lift's centre is near the aircraft (what ArduSoar's estimator converges to), or None."""
        s = self.state
        if self.air is not None:
            return self.air.nearest_core(s.north_m, s.east_m, s.alt_m, self.t)
        best, best_d = None, math.inf
        for t in self.world.thermals:
            d = math.hypot(t.y - s.north_m, t.x - s.east_m)
            if d < 2.0 * t.radius_m and d < best_d:
                best, best_d = (t.y, t.x), d
        return best

    def _circle_heading(self, d: Demand) -> float:
        s = self.state
        cn, ce = d.centre  # type: ignore[misc]
        dn, de = s.north_m - cn, s.east_m - ce
        dist = math.hypot(dn, de)
        radial = math.degrees(math.atan2(de, dn))            # bearing from the centre to the aircraft
        if dist > 2.0 * d.radius_m:   # far out: head for the centre
            return math.degrees(math.atan2(-de, -dn)) % 360.0
        tangent = radial + (-90.0 if d.ccw else 90.0)
        # Close the radial error: turn inward (toward radial + 180) when outside, outward when inside.
        err = max(-1.0, min(1.0, (dist - d.radius_m) / max(d.radius_m, 1.0)))
        return (tangent + (-90.0 * err if d.ccw else 90.0 * err)) % 360.0

    def step(self, dt: float, d: Demand) -> None:
        s = self.state
        want = self._circle_heading(d) if d.centre is not None else d.heading_deg
        v = max(s.speed_mps, 1.0)
        max_rate = math.degrees(G * math.tan(math.radians(d.max_bank_deg)) / v)
        if want is None:
            rate = 0.0
        else:
            rate = max(-max_rate, min(max_rate, HEADING_GAIN * angle_diff(want, s.heading_deg)))
        if d.centre is not None and want is not None:
            # On the circle the aircraft holds the bank that flies it.
            hold = math.degrees(v / max(d.radius_m, 1.0)) * (-1.0 if d.ccw else 1.0)
            if abs(angle_diff(want, s.heading_deg)) < 20.0:
                rate = max(-max_rate, min(max_rate, hold + HEADING_GAIN * angle_diff(want, s.heading_deg)))
        want_roll = math.degrees(math.atan(math.radians(rate) * v / G))
        s.roll_deg += max(-ROLL_RATE_DPS * dt, min(ROLL_RATE_DPS * dt, want_roll - s.roll_deg))
        turn = math.degrees(G * math.tan(math.radians(s.roll_deg)) / v)
        s.heading_deg = (s.heading_deg + turn * dt) % 360.0
        h = math.radians(s.heading_deg)
        s.north_m += (v * math.cos(h) + self.wind_ne_mps[0]) * dt
        s.east_m += (v * math.sin(h) + self.wind_ne_mps[1]) * dt
        self.t += dt
        if self.air is not None:
            s.air_mps = self.air.vertical_wind_mps(s.north_m, s.east_m, s.alt_m, self.t)
        else:
            s.air_mps = updraft(self.world, s.north_m, s.east_m, s.alt_m, self.sink_mps)
        sink = self.sink_at_bank(s.roll_deg)
        s.climb_mps = s.air_mps - sink + (self.motor_climb_mps + sink if d.motor else 0.0)
        s.alt_m += s.climb_mps * dt
        # The body's pitch, which the camera shares: the flight path through the air plus the wing's angle of
        # attack (from the polar when there is one; without one, the flight path alone).
        path = math.degrees(math.atan2(s.climb_mps - s.air_mps, v)) if not d.motor else 6.0
        s.pitch_deg = path + (self.polar.angle_of_attack_deg(v, s.roll_deg) if self.polar is not None else 0.0)
