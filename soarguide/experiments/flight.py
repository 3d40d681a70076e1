"""The paper's Table 10 flights (section 6.2): its idealised model and policies, kept as a check.

This module reproduces the paper's own simulation so the code can be
checked against its published figures (``tests/test_simulation.py``).  It
is not how soarguide's benefit is estimated: the Monte Carlo
(``soarguide.experiments.guided_flight``) flies the firmware model with the
app's own ``GuidanceMachine``; nothing here is used by it.

The model is the paper's (section 6.2): constant speed and sink while
gliding, a constant climb rate while circling in a thermal up to its top (or
SOAR_ALT_MAX), flight over at SOAR_ALT_MIN.  It is event-driven, not
time-stepped: a glide leg runs straight until the next guidance decision,
the ground, F, or the first thermal whose core the path passes within
``radius_m`` of (ArduSoar notices the climb and centres it), so the figures
are exact and a flight costs a few milliseconds.

Guidance strategies see the world only through ``Perception`` into the live
app's ``SkyMap`` and choose with the live app's ranking code:

- ``direct``: straight to F, thermals only by chance;
- ``heading-only`` (the paper's idea): toward the strongest cloud seen,
  ignoring distance (reproduces situation (b): it lands short);
- ``ranked``: soarguide's ``Ranker``: reachable targets only, elevation and
  distance aware, biased toward F; straight to F when nothing is reachable;
- ``scan-first``: a 360 deg rotation on the spot first, then ``ranked``.

While circling in a thermal every strategy sees all around (the paper: the
loiter builds the whole sky view for free).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from soarguide.angles import angle_diff
from soarguide.camera import CameraModel
from soarguide.ranking import AircraftState, Candidate, Ranker, rank
from soarguide.settings import CameraSettings
from soarguide.experiments.perception import Perception
from soarguide.sim.scenario import Scenario
from soarguide.sim.world import World, world_from_scenario
from soarguide.skymap import SkyMap

VISITED_RADIUS_M = 600.0      # a candidate this close to a used or visited spot is ignored
ARRIVAL_RADIUS_M = 250.0      # under the target cloud: if no lift here, mark it visited
FINISH_RADIUS_M = 30.0        # F counts as reached within this


@dataclass
class Segment:
    name: str
    start_alt_m: float
    climb_rate_mps: float
    duration_s: float
    distance_m: float
    end_alt_m: float

    def to_dict(self) -> dict[str, Any]:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in dataclasses.asdict(self).items()}


@dataclass
class FlightResult:
    strategy: str
    segments: list[Segment]
    total_flight_time_s: float
    distance_to_finish_m: float
    reached_finish: bool
    distance_flown_m: float
    thermals_entered: int
    glide_on_flight_time_s: float
    glide_on_extra_distance_m: float
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, east, north, alt
    decisions: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self, with_track: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {
            "strategy": self.strategy,
            "total_flight_time_s": round(self.total_flight_time_s, 2),
            "distance_to_finish_m": round(self.distance_to_finish_m, 1),
            "reached_finish": self.reached_finish,
            "distance_flown_m": round(self.distance_flown_m, 1),
            "thermals_entered": self.thermals_entered,
            "glide_on_flight_time_s": round(self.glide_on_flight_time_s, 2),
            "glide_on_extra_distance_m": round(self.glide_on_extra_distance_m, 1),
            "segments": [s.to_dict() for s in self.segments],
        }
        if with_track:
            out["trajectory"] = [[round(v, 1) for v in p] for p in self.trajectory]
            out["decisions"] = self.decisions
        return out


class PaperPolicy:
    """The paper's section 6.2 policies (direct, heading-only, ranked, scan-first) for its Table 10 flights:
    a heading from what the idealised camera has put into the sky map, re-chosen every decision."""

    def __init__(self, strategy: str, sc: Scenario) -> None:
        self.strategy = strategy
        self.sc = sc
        ranking = dataclasses.replace(sc.ranking, alt_min_m=sc.glider.alt_min_m,
                                      cloud_base_agl_m=sc.cloud_base_agl_m)
        self.ranking = ranking
        self.ranker = Ranker(ranking)
        self.sky = SkyMap(sc.skymap, CameraModel(CameraSettings(hfov_deg=min(sc.glider.camera_hfov_deg, 170.0))))
        self.visited: list[tuple[float, float]] = []

    def _excluder(self, x: float, y: float):
        def exclude(c: Candidate) -> bool:
            b = math.radians(c.bearing_deg)
            cx, cy = x + c.distance_m * math.sin(b), y + c.distance_m * math.cos(b)
            return any(math.hypot(cx - vx, cy - vy) < VISITED_RADIUS_M for vx, vy in self.visited)
        return exclude

    def choose(self, world: World, x: float, y: float, alt: float, heading: float) -> tuple[float, str, Candidate | None]:
        fx, fy = world.finish
        to_finish = math.degrees(math.atan2(fx - x, fy - y)) % 360.0
        if self.strategy == "direct":
            return to_finish, "straight to F", None
        state = AircraftState(alt_m=alt, heading_deg=heading, destination_bearing_deg=to_finish, north_m=y, east_m=x)
        exclude = self._excluder(x, y)
        if self.strategy == "heading-only":
            cands = rank(self.sky, state, self.ranking, exclude=exclude)
            target = max(cands, key=lambda c: c.evidence) if cands else None
        else:
            target, _ = self.ranker.update(self.sky, state, exclude)
        if target is None:
            return to_finish, "no target: toward F", None
        if (target.distance_known and target.distance_m < ARRIVAL_RADIUS_M
                and abs(angle_diff(target.bearing_deg, heading)) > 90.0):
            # Flew under the cloud (it is now behind) without finding lift: remember it.
            b = math.radians(target.bearing_deg)
            self.visited.append((x + target.distance_m * math.sin(b), y + target.distance_m * math.cos(b)))
            self.ranker.target = None
            return self.choose(world, x, y, alt, heading)
        return target.bearing_deg, target.reason, target


def _closest_approach(x: float, y: float, dx: float, dy: float, px: float, py: float) -> tuple[float, float]:
    """(along-track distance, cross-track distance) of point p from the ray (x, y) + s (dx, dy)."""
    ox, oy = px - x, py - y
    along = ox * dx + oy * dy
    return along, abs(ox * dy - oy * dx)


def fly(sc: Scenario, strategy: str | None = None, world: World | None = None,
        rng: np.random.Generator | None = None, record_track: bool = True) -> FlightResult:
    """Simulate one flight.  Without ``rng`` it is deterministic (mean values)."""
    strategy = strategy or sc.strategy
    world = world or world_from_scenario(sc)
    for th in world.thermals:
        th.used = False
    g = sc.glider
    if rng is None:
        speed, sink = g.speed_mps, g.sink_mps
    else:
        speed = float(np.clip(rng.normal(g.speed_mps, g.speed_sd_mps), 0.4 * g.speed_mps, 2.0 * g.speed_mps))
        sink = float(max(1e-3, rng.normal(g.sink_mps, g.sink_sd_mps)))
    perception = Perception(sc, rng)
    guidance = PaperPolicy(strategy, sc)
    t, x, y, alt = 0.0, 0.0, 0.0, g.start_alt_m
    fx, fy = world.finish
    heading = math.degrees(math.atan2(fx, fy)) % 360.0
    segments: list[Segment] = []
    track = [(t, x, y, alt)]
    decisions: list[dict[str, Any]] = []
    flown, entered = 0.0, 0
    reached = False
    origin = "S"

    if strategy == "scan-first" and g.rotation_s > 0:
        end = max(g.alt_min_m, alt - sink * g.rotation_s)
        segments.append(Segment("Rotation in S", alt, -sink, g.rotation_s, 0.0, end))
        t, alt = t + g.rotation_s, end
        perception.observe(guidance.sky, world, t, x, y, alt, heading, full_circle=True)
        track.append((t, x, y, alt))
    else:
        perception.observe(guidance.sky, world, t, x, y, alt, heading)

    glide_start_alt, glide_t, glide_d, intent = alt, 0.0, 0.0, "F"
    while t < sc.max_flight_s and alt > g.alt_min_m + 1e-9:
        heading, reason, target = guidance.choose(world, x, y, alt, heading)
        intent = "thermal" if target is not None else "F"
        decisions.append({"t": round(t, 1), "heading_deg": round(heading, 1), "reason": reason})
        dx, dy = math.sin(math.radians(heading)), math.cos(math.radians(heading))
        t_ground = (alt - g.alt_min_m) / sink
        leg_t = min(sc.decision_interval_s, t_ground)
        leg = speed * leg_t
        # The first event along the leg: a thermal core, or F.
        event, event_s = None, leg
        for i, th in enumerate(world.thermals):
            if th.used:
                continue
            along, cross = _closest_approach(x, y, dx, dy, th.x, th.y)
            if cross <= th.radius_m and -th.radius_m < along <= event_s:
                s_hit = max(0.0, along)
                if s_hit <= event_s:
                    event, event_s = ("thermal", i), s_hit
        along, cross = _closest_approach(x, y, dx, dy, fx, fy)
        if cross <= FINISH_RADIUS_M and 0 <= along <= event_s:
            event, event_s = ("finish", None), along
        dt = event_s / speed
        t, x, y, alt = t + dt, x + dx * event_s, y + dy * event_s, alt - sink * dt
        if event is None and leg_t == t_ground:
            alt = g.alt_min_m  # landed exactly at the floor (no rounding residue)
        glide_t, glide_d, flown = glide_t + dt, glide_d + event_s, flown + event_s
        track.append((t, x, y, alt))
        if event is not None and event[0] == "thermal":
            segments.append(Segment(f"From {origin} to thermal", glide_start_alt, -sink, glide_t, glide_d, alt))
            th = world.thermals[event[1]]
            th.used = True
            entered += 1
            top = min(th.top_m, g.alt_max_m)
            if alt < top and th.climb_mps > 0:
                dur = (top - alt) / th.climb_mps
                segments.append(Segment("Thermal", alt, th.climb_mps, dur, 0.0, top))
                t, alt = t + dur, top
                track.append((t, x, y, alt))
            guidance.visited.append((th.x, th.y))
            guidance.ranker.target = None
            perception.observe(guidance.sky, world, t, x, y, alt, heading, full_circle=True)
            origin = "thermal"
            glide_start_alt, glide_t, glide_d = alt, 0.0, 0.0
            continue
        if event is not None and event[0] == "finish":
            reached = True
            segments.append(Segment(f"From {origin} to F", glide_start_alt, -sink, glide_t, glide_d, alt))
            glide_t = 0.0
            if sc.stop_at_finish:
                break
            origin = "F"
            glide_start_alt, glide_d = alt, 0.0
            continue
        if alt <= g.alt_min_m + 1e-9:
            break
        perception.observe(guidance.sky, world, t, x, y, alt, heading)
    if glide_t > 0 or not segments:
        name = f"From {origin} to {intent}" if origin != "F" else "Beyond F"
        segments.append(Segment(name, glide_start_alt, -sink, glide_t, glide_d, alt))
    extra_t = (alt - g.alt_min_m) / sink if reached and sc.stop_at_finish else 0.0
    return FlightResult(
        strategy=strategy, segments=segments, total_flight_time_s=t,
        distance_to_finish_m=0.0 if reached else world.distance_to_finish(x, y),
        reached_finish=reached, distance_flown_m=flown, thermals_entered=entered,
        glide_on_flight_time_s=t + extra_t, glide_on_extra_distance_m=extra_t * speed,
        trajectory=track if record_track else [], decisions=decisions if record_track else [])
