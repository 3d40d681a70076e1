"""The guidance state machine: when to divert, when to hand the vehicle back.

States and what moves between them (every transition is logged with its
reason):

- IDLE: the vehicle flies its own mission.  -> DIVERTING when the ranking
  offers a reachable target within ``max_diversion_m`` and guidance is on;
  -> SCANNING when an overview is requested.
- SCANNING: orbit where we are until ``scan_coverage`` of the 360 deg has
  been seen (the paper's situation (c)) or ``scan_timeout_s``; then IDLE.
  An overview asked for in another state is kept (``scan`` = pending) and
  flown as soon as the machine is IDLE and may command.
- DIVERTING: flying to the chosen cloud (upwind of it when a wind estimate
  is given: the lift leans), then on to the farthest its base can be, and
  circling there once (``search_radius_m`` for ``search_time_s``).  ->
  THERMALLING on a climb of at least ``min_climb_mps`` for
  ``thermal_confirm_s``; -> RESUMING when the search ends without lift
  (after ``search_time_s``, wherever the aircraft then is; the cloud is
  then remembered as visited), the detections go stale, the
  altitude floor is reached,
  guidance is paused, or ``divert_timeout_s`` passes.  A new target that is
  clearly better (the ranker's hysteresis) re-sends the divert.
  A tracked target (a cloud track, ``ranking.source = "tracks"``) has no far
  point: it is re-aimed on the way when its estimate moves
  ``reaim_shift_m``, and at the aim its search flies circles
  ``search_step_m`` apart out to ``search_sigmas`` of its error ellipse
  (``search_rings``), each timed from when the aircraft is on it; after the
  last the cloud is visited.  With ``learn_leg_m`` set, a reachable track
  not yet placed well enough is first given a baseline: a leg across its
  bearing (DIVERTING with no cloud), then the divert as soon as a cloud is
  placed, or the hand-back when the leg is flown.
- THERMALLING: the autopilot's soaring controller (ArduSoar) or the
  thermal_loiter plugin centres the lift.  -> RESUMING after
  ``thermal_exit_s`` without climb; -> DIVERTING instead when the lift was
  met during a diversion that is not over (on the way, or on the search
  circle within the search time) and lifted the aircraft less than
  ``thermal_min_gain_m``: a thermal's edge crossed on the way, which the
  autopilot's soaring controller did not take, is no reason to give up the
  cloud.  Weak lift met near the cloud moves the search circle to where
  the climb was best, once per diversion.  ``divert_timeout_s`` counts
  from the start of the diversion, across such interruptions.
  When another plugin's orbit is carried out (thermal_loiter circling the
  lift on an autopilot without a soaring controller) that plugin holds
  the vehicle: THERMALLING, and the machine sends nothing until it hands
  the mission back; its hand-back (or any other plugin's command) ends what
  the machine was doing: -> IDLE (``other_command``).
  Pausing guidance while THERMALLING after a divert hands the mission back
  at once (pause means the operator's plan now).
- RESUMING: the mission is handed back; -> IDLE when that was sent.

Times are flight seconds (wall seconds times ``app.time_scale``), so the
same settings hold in real flight and in an accelerated simulation.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from soarguide.plugins import Intent
from soarguide.ranking import AircraftState, Candidate, Ranker
from soarguide.search_plan import SearchPlan, plan_rings, ring_path_m
from soarguide.settings import GuidanceSettings, RankingSettings
from soarguide.skymap import SkyMap

log = logging.getLogger("soarguide.guidance")

VISITED_RADIUS_M = 600.0


class State(str, Enum):
    IDLE = "IDLE"
    SCANNING = "SCANNING"
    DIVERTING = "DIVERTING"
    THERMALLING = "THERMALLING"
    RESUMING = "RESUMING"


@dataclass
class Inputs:
    """What the state machine needs from the app on each tick."""

    t: float                     # flight time, s
    north_m: float
    east_m: float
    alt_m: float                 # above the ground (home)
    heading_deg: float
    climb_mps: float
    detection_age_s: float       # wall seconds since the last detection (inf if none)
    enabled: bool
    hold_reason: str = ""        # why ``enabled`` is False (see ``hold_reason``), said when a diversion ends
    paused: bool = False         # a person paused diverting: the operator's plan now, in every state
    scan_requested: bool = False
    link_ok: bool = True
    destination: tuple[float, float] | None = None   # (north, east)
    wind_ne_mps: tuple[float, float] | None = None     # the autopilot's wind estimate (blowing toward), if any
    ground_speed_mps: float = 12.0   # for the time a divert takes (a drifting cloud's lead, a search circle's time)


def hold_reason(guidance_enabled: bool, may_divert_ok: bool, may_divert_reason: str) -> str:
    """Why guidance may not divert now, in words for the operator; empty when it may."""
    if not guidance_enabled:
        return "guidance paused"
    return "" if may_divert_ok else f"guidance held: {may_divert_reason}"


@dataclass
class Transition:
    t: float
    from_state: str
    to_state: str
    reason: str


@dataclass
class GuidanceMachine:
    settings: GuidanceSettings
    ranking: RankingSettings
    sky: SkyMap
    state: State = State.IDLE
    ranker: Ranker = field(init=False)
    search_plan: SearchPlan = field(init=False)   # the circles a tracked target's search flies (ranking plans them)
    target: Candidate | None = None
    target_pos: tuple[float, float] | None = None
    candidates: list[Candidate] = field(default_factory=list)
    visited: list[tuple[float, float]] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    diversions: int = 0
    thermals: int = 0
    transition_count: int = 0    # all transitions ever (the list keeps the recent ones)
    _since: float = 0.0
    _divert_since: float = 0.0    # when the current diversion began (the timeout counts across weak lift)
    _thermal_alt: tuple[float, float] = (0.0, 0.0)   # altitude entering THERMALLING, and the highest since, m
    _best_lift: tuple[float, float, float] = (0.0, 0.0, 0.0)   # best climb while THERMALLING: m/s, north, east
    _recentred: bool = False      # the search circle has moved to weak lift once in this diversion
    _far_point: tuple[float, float] | None = None   # where the target could still be, if not at the aim point
    _climb_since: float | None = None
    _sink_since: float | None = None
    _search_since: float | None = None    # when the search circle around the far estimate began
    _cloud_pos: tuple[float, float] | None = None   # the target cloud's own position (the aim may lie upwind)
    _rings: list[float] = field(default_factory=list)   # a tracked target's search circles, m (empty: the grid's)
    _ring: int = 0                # the circle flown now
    visited_tracks: set[int] = field(default_factory=set)
    learned_tracks: set[int] = field(default_factory=set)   # tracks a learning leg was flown for (once each)
    _learning: bool = False       # the divert flies a learning leg, not to a cloud
    held_by: str | None = None    # another plugin whose orbit the vehicle flies: it hands back, not this machine
    _last: Inputs | None = None   # the latest tick's inputs (where the aircraft was when another plugin acted)
    scan: str = "none"            # the dashboard's overview: none, pending, running, done, failed
    scan_note: str = ""           # what it waits for, or how it ended

    def __post_init__(self) -> None:
        g = self.settings
        self.search_plan = SearchPlan(g.search_step_m, g.search_sigmas, g.search_max_radius_m, g.divert_timeout_s)
        self.ranker = Ranker(self.ranking, search=self.search_plan)

    # ----------------------------------------------------------- helpers
    def _go(self, to: State, t: float, reason: str) -> None:
        self._record(Transition(t, self.state.value, to.value, reason))
        log.info("event=guidance_transition from=%s to=%s reason=%r", self.state.value, to.value, reason)
        self.state = to
        self._since = t

    def _record(self, tr: Transition) -> None:
        self.transitions.append(tr)
        self.transition_count += 1
        if len(self.transitions) > 500:
            del self.transitions[:100]

    def _position_of(self, c: Candidate, n: float, e: float) -> tuple[float, float]:
        if c.north_m is not None and c.east_m is not None:
            return c.north_m, c.east_m          # a track's estimate
        b = math.radians(c.bearing_deg)
        return n + c.distance_m * math.cos(b), e + c.distance_m * math.sin(b)

    def _exclude(self, n: float, e: float):
        def exclude(c: Candidate) -> bool:
            cn, ce = self._position_of(c, n, e)
            return (c.distance_m > self.settings.max_diversion_m or c.track_id in self.visited_tracks or
                    any(math.hypot(cn - vn, ce - ve) < VISITED_RADIUS_M for vn, ve in self.visited))
        return exclude

    def _update_climb(self, x: Inputs) -> None:
        if x.climb_mps >= self.settings.min_climb_mps:
            self._climb_since = x.t if self._climb_since is None else self._climb_since
            self._sink_since = None
        else:
            self._climb_since = None
            self._sink_since = x.t if self._sink_since is None else self._sink_since

    def climbing(self, t: float) -> bool:
        return self._climb_since is not None and t - self._climb_since >= self.settings.thermal_confirm_s

    # -------------------------------------------------------------- tick
    def tick(self, x: Inputs) -> list[Intent]:
        self._update_climb(x)
        self._last = x
        dest_bearing = None
        if x.destination is not None:
            dest_bearing = math.degrees(math.atan2(x.destination[1] - x.east_m, x.destination[0] - x.north_m)) % 360
        aircraft = AircraftState(x.alt_m, x.heading_deg, dest_bearing, x.north_m, x.east_m, x.wind_ne_mps)
        best, self.candidates = self.ranker.update(self.sky, aircraft, self._exclude(x.north_m, x.east_m))
        s = self.settings
        out: list[Intent] = []
        fresh = x.detection_age_s <= s.max_data_age_s

        if not x.link_ok:
            # Never command without a link; the autopilot's own failsafe rules.
            return out

        if x.scan_requested and self.state != State.SCANNING:
            # Asked for from the dashboard: carried out as soon as guidance is IDLE and may command, never
            # dropped because it came at a busy moment.
            self.scan, self.scan_note = "pending", self._scan_wait_reason()
        if self.state == State.IDLE:
            held = x.hold_reason.startswith("guidance held")
            if self.climbing(x.t):
                self._enter_thermalling(x, "on the mission")
            elif self.scan == "pending" and not held:
                self.scan, self.scan_note = "running", "orbiting where the aircraft is"
                self._go(State.SCANNING, x.t, "360 deg overview requested")
                out.append(Intent("orbit", "360 deg overview", x.north_m, x.east_m))
            elif self.scan == "pending":
                self.scan_note = f"waits: {x.hold_reason}"
            elif x.enabled and fresh and best is not None and x.alt_m > self.ranking.alt_min_m:
                self._divert(best, x, out, "best reachable cloud")
            elif x.enabled and fresh and x.alt_m > self.ranking.alt_min_m and s.learn_leg_m > 0:
                learn = self._learnable()
                if learn is not None:
                    self._fly_to_learn(learn, x, out)
        elif self.state == State.SCANNING:
            cov = self.sky.coverage()
            if cov >= s.scan_coverage or x.t - self._since > s.scan_timeout_s:
                self.scan, self.scan_note = "done", f"{cov:.0%} of 360 deg seen at t={x.t:.0f} s"
                self._go(State.RESUMING, x.t, f"overview done ({cov:.0%} of 360 deg seen)")
                out.append(Intent("resume", "overview done"))
        elif self.state == State.DIVERTING:
            assert self.target_pos is not None
            dist = math.hypot(self.target_pos[0] - x.north_m, self.target_pos[1] - x.east_m)
            searching = s.search_radius_m > 0 and s.search_time_s > 0
            reason = None
            if self.climbing(x.t):
                self._enter_thermalling(x, "near the target")
            elif not x.enabled:
                reason = x.hold_reason or "guidance paused"
            elif not fresh:
                reason = f"detections stale ({x.detection_age_s:.1f} s old)"
            elif x.alt_m <= self.ranking.alt_min_m:
                reason = "at the altitude floor"
            elif self._timed_out(x.t):
                reason = "diversion timed out"
            elif self._learning:
                if best is not None:
                    self._learning = False
                    self._divert(best, x, out, "a cloud placed during the learning leg")
                elif dist < s.arrival_radius_m or x.t - self._divert_since > \
                        1.5 * s.learn_leg_m / max(x.ground_speed_mps, 3.0):
                    reason = "learning leg flown; no cloud placed well enough to divert to"
            elif self._rings:
                reason = self._fly_rings(x, dist, out)
                if reason is None and best is not None and self._ring == 0 and self._search_since is None:
                    self._maybe_retarget(best, x, out)      # on the way: a better estimate, or a better cloud
            elif searching and self._search_over(x.t):
                # Over by time wherever the aircraft is: ArduPlane flies on to the operator's next item when its
                # NAV_LOITER_TURNS is done, so "near the circle" may never be seen again.
                self.visited.append(self._cloud_pos or self.target_pos)
                reason = f"searched {s.search_time_s:.0f} s around the estimate without lift (remembered as visited)"
            elif dist < s.arrival_radius_m and self._far_point is not None and \
                    math.dist(self._far_point, self.target_pos) > s.arrival_radius_m:
                # The distance came from a quadrant's centre elevation; the cloud may
                # be as far as the quadrant's lower edge implies.  Search on to there.
                self.target_pos, self._far_point = self._far_point, None
                data = {"search_radius_m": s.search_radius_m} if s.search_radius_m > 0 else {}
                out.append(Intent("divert", "no lift at the estimated distance: searching on under the cloud",
                                  *self.target_pos, data=data))
                self._record(Transition(x.t, "DIVERTING", "DIVERTING", "searching on to the far estimate"))
            elif self._at_far_end(s) and dist < s.arrival_radius_m + (s.search_radius_m if searching else 0.0):
                if searching and self._search_since is None:
                    # At the far end without lift: circle there once (a thermal's core is narrower than what
                    # one quadrant can place), then give up on this cloud.
                    self._search_since = x.t
                    self._record(Transition(x.t, "DIVERTING", "DIVERTING", "searching around the far estimate"))
                elif not searching:
                    self.visited.append(self._cloud_pos or self.target_pos)
                    reason = "reached the target without lift (remembered as visited)"
            elif best is not None:
                # Committed: a forward camera loses a cloud as it comes overhead, so
                # its fading evidence is no reason to turn away.  Only a clearly
                # better cloud (than the target was when chosen) wins.
                self._maybe_retarget(best, x, out)
            if reason is not None:
                self._go(State.RESUMING, x.t, reason)
                out.append(Intent("resume", reason))
        elif self.state == State.THERMALLING:
            self._thermal_alt = (self._thermal_alt[0], max(self._thermal_alt[1], x.alt_m))
            if x.climb_mps > self._best_lift[0]:
                self._best_lift = (x.climb_mps, x.north_m, x.east_m)
            gained_m = self._thermal_alt[1] - self._thermal_alt[0]
            lift_ended = self._sink_since is not None and x.t - self._sink_since >= s.thermal_exit_s
            if self.held_by is not None:
                pass    # another plugin circles this lift and decides when it is over (other_command)
            elif x.paused and self.target_pos is not None:
                # Pause means the operator's plan now, in lift too: on PX4 the aircraft circles soarguide's
                # Hold, on ArduPilot it carries soarguide's waypoint (ArduSoar's own THERMAL goes on).
                self._go(State.RESUMING, x.t, "guidance paused while thermalling: the mission handed back")
                out.append(Intent("resume", "guidance paused"))
            elif lift_ended and gained_m < s.thermal_min_gain_m and self._diversion_unfinished(x.t):
                self._weak_lift_passed(x, gained_m, out)
            elif lift_ended:
                self._thermal_used(x.north_m, x.east_m)
                self._go(State.RESUMING, x.t, "lift ended")
                out.append(Intent("resume", "lift ended"))
        elif self.state == State.RESUMING:
            self._drop_target()
            self._go(State.IDLE, x.t, "mission handed back")
        return out

    def _enter_thermalling(self, x: Inputs, where: str) -> None:
        self.thermals += 1
        self._thermal_alt = (x.alt_m, x.alt_m)
        self._best_lift = (x.climb_mps, x.north_m, x.east_m)
        self._go(State.THERMALLING, x.t, f"climbing {x.climb_mps:.2f} m/s {where}")

    def _drop_target(self) -> None:
        """No cloud is chased any more (the next diversion sets all of these afresh)."""
        self.target, self.target_pos, self._far_point, self._cloud_pos = None, None, None, None
        self._search_since = None
        self._rings, self._ring = [], 0
        self._learning = False
        self.ranker.target = None

    def _thermal_used(self, north_m: float, east_m: float) -> None:
        """Lift that lifted us, or ended a diversion: its cloud and this place are not chased again."""
        if self.target_pos is not None:
            self._visit()
        self.visited.append((north_m, east_m))

    def other_command(self, t: float, intent: Intent) -> None:
        """Another plugin's command was carried out: the vehicle flies that plugin's plan now, not this one's.

        One owner at a time.  An orbit (thermal_loiter circling lift) is a thermal this machine does not
        centre: THERMALLING, held by that plugin, nothing sent until it hands the mission back.  A hand-back
        or a divert by anyone else ends what the machine was doing (IDLE, nothing sent): lift that gained
        ``thermal_min_gain_m`` is remembered as used; weaker lift on an unfinished diversion leaves the cloud
        to be chosen again, now with a divert that is really sent.
        """
        who = intent.source or "another plugin"
        x = self._last
        if intent.kind == "orbit":
            if self.state != State.THERMALLING and x is not None:
                self._enter_thermalling(x, f"({who} circles here: {intent.reason})")
            self.held_by = who
            return
        if intent.kind not in ("resume", "divert"):
            return
        if self.state == State.THERMALLING:
            gained_m = self._thermal_alt[1] - self._thermal_alt[0]
            if x is not None and (gained_m >= self.settings.thermal_min_gain_m or not self._diversion_unfinished(t)):
                self._thermal_used(x.north_m, x.east_m)
        self.held_by = None
        if self.state != State.IDLE:
            verb = "handed the mission back" if intent.kind == "resume" else "took the vehicle"
            self._go(State.IDLE, t, f"{who} {verb} ({intent.reason})")
        self._drop_target()

    def _weak_lift_passed(self, x: Inputs, gained_m: float, out: list[Intent]) -> None:
        """Lift too weak for the soaring controller, then sink, during a diversion that is not over.

        Met near the cloud, it is the best sign of where the thermal is (a quadrant places a cloud to within
        about one column's width, some hundreds of metres at 2 km): the search circle moves to where the climb
        was best, once per diversion, as a pilot turns toward the side that lifted.  Met on the way, or a
        second time, the vehicle still flies the divert or its circle: nothing is sent.
        """
        s = self.settings
        _, bn, be = self._best_lift
        cloud = self._cloud_pos or self.target_pos
        near_cloud = cloud is not None and math.dist((bn, be), cloud) < VISITED_RADIUS_M
        moves = self.target_pos is not None and math.dist((bn, be), self.target_pos) > s.search_radius_m / 2
        if s.search_radius_m > 0 and s.search_time_s > 0 and near_cloud and moves and not self._recentred:
            self._recentred = True
            self.target_pos, self._far_point, self._search_since = (bn, be), None, None
            radius = s.search_radius_m
            if self._rings:
                # The best sign of the core there is: two circles round it, the first inside a trigger's reach.
                self._rings, self._ring = [s.search_step_m / 2.0, 1.5 * s.search_step_m], 0
                radius = self._rings[0]
            why = f"weak lift passed ({gained_m:+.0f} m) near the cloud: searching around where it was best"
            self._go(State.DIVERTING, x.t, why)
            out.append(Intent("divert", why, bn, be, data={"search_radius_m": radius}))
            return
        where = "searching on around the far estimate" if self._search_since is not None else "flying on to the target"
        self._go(State.DIVERTING, x.t, f"weak lift passed ({gained_m:+.0f} m): {where}")

    def _diversion_unfinished(self, t: float) -> bool:
        """A target is set, the diversion has not timed out, and its search circle (if begun) is not over."""
        return self.target_pos is not None and not self._timed_out(t) and not self._search_over(t)

    def _timed_out(self, t: float) -> bool:
        return t - self._divert_since > self.settings.divert_timeout_s

    def _search_over(self, t: float) -> bool:
        """The search circle has begun and its ``search_time_s`` has passed (a tracked target: its last circle
        has begun and been flown round)."""
        if self._rings:
            return (self._ring == len(self._rings) - 1 and self._search_since is not None and
                    t - self._search_since >= self._ring_time(self._rings[self._ring]))
        return self._search_since is not None and t - self._search_since >= self.settings.search_time_s

    def _ring_time(self, radius_m: float) -> float:
        speed = self._last.ground_speed_mps if self._last is not None else 12.0
        return ring_path_m(radius_m) / max(speed, 3.0)

    def search_rings(self, c: Candidate) -> list[float]:
        """The search around a tracked cloud: the circles its ranking planned (those the height left on arrival
        pays for, ``soarguide.search_plan``), else circles ``search_step_m`` apart out to ``search_sigmas`` of
        its error ellipse's major axis; at least one, at most ``search_max_radius_m``."""
        if c.search_rings_m:
            return list(c.search_rings_m)
        return plan_rings(c.sigma_major_m, self.search_plan) or [self.settings.search_step_m / 2.0]

    def _fly_rings(self, x: Inputs, dist: float, out: list[Intent]) -> str | None:
        """A tracked target's search: each circle timed from when the aircraft is on it, then the next; after
        the last, the cloud is remembered as visited (the reason to hand back), else None."""
        r = self._rings[self._ring]
        if self._search_since is None:
            if dist <= r + self.settings.search_step_m:
                self._search_since = x.t
                self._record(Transition(x.t, "DIVERTING", "DIVERTING",
                                        f"searching: circle {self._ring + 1} of {len(self._rings)}, radius {r:.0f} m"))
            return None
        if x.t - self._search_since < self._ring_time(r):
            return None
        if self._ring + 1 < len(self._rings):
            self._ring += 1
            self._search_since = None
            r = self._rings[self._ring]
            assert self.target_pos is not None
            out.append(Intent("divert", f"no lift yet: search circle {self._ring + 1} of {len(self._rings)}, "
                              f"radius {r:.0f} m", *self.target_pos, data={"search_radius_m": r}))
            return None
        self._visit()
        return (f"searched {len(self._rings)} circle(s) out to {self._rings[-1]:.0f} m around the estimate "
                f"without lift (remembered as visited)")

    def _visit(self) -> None:
        """The target cloud was searched without lift: not chased again."""
        assert self.target_pos is not None
        self.visited.append(self._cloud_pos or self.target_pos)
        if self.target is not None and self.target.track_id is not None:
            self.visited_tracks.add(self.target.track_id)

    def _at_far_end(self, s: GuidanceSettings) -> bool:
        """The aim is the farthest the sighting allows (no far estimate left to search on to)."""
        return self._far_point is None or (self.target_pos is not None and
                                           math.dist(self._far_point, self.target_pos) <= s.arrival_radius_m)

    def abandon(self, t: float, reason: str) -> None:
        """Hands off at once (an operator override): back to IDLE, no intent, nothing handed back."""
        if self.state != State.IDLE:
            self._go(State.IDLE, t, reason)
        self.held_by = None
        self._drop_target()

    def command_result(self, t: float, intent: Intent, ok: bool) -> None:
        """A command's outcome decides what the machine believes: a divert the autopilot did not take is
        not flown (the target is set aside like a visited one, so it is not retried at once)."""
        if intent.kind == "orbit" and self.state == State.SCANNING and not ok:
            self.scan, self.scan_note = "failed", "the vehicle did not take the overview orbit"
            self._go(State.IDLE, t, "overview orbit not accepted by the vehicle")
            return
        if intent.kind != "divert":
            return
        if ok:
            if intent.data.get("new_target"):
                self.diversions += 1
            return
        # Either way to IDLE, where the next tick may choose again; if it does not while an earlier divert of
        # ours still flies, the app hands the vehicle back (VehicleControl: an owner that wants nothing).
        if self.state == State.DIVERTING and intent.data.get("superseded"):
            # Another plugin's intent went first (thermal_loiter's orbit): not the cloud's fault, so it is
            # not set aside.  What the vehicle flies now is learnt from that intent (other_command).
            self._go(State.IDLE, t, "divert not sent: another plugin's intent went first")
            self._drop_target()
        elif self.state == State.DIVERTING:
            pos = (intent.north_m, intent.east_m)
            self.visited.append(pos)
            self._go(State.IDLE, t, "divert not accepted by the vehicle: target set aside")
            self._drop_target()

    def _maybe_retarget(self, best: Candidate, x: Inputs, out: list[Intent]) -> None:
        """Switch clouds only for a clearly better one; refine the aim point on the same cloud."""
        assert self.target_pos is not None
        here = (x.north_m, x.east_m)
        best_pos = self._position_of(best, *here)
        if self.target is not None and best.track_id is not None and best.track_id == self.target.track_id:
            self._refine_track_aim(best, best_pos, x, out)
            return
        ref = self._cloud_pos or self.target_pos          # compare clouds with clouds, not with an upwind aim
        if math.dist(best_pos, ref) >= VISITED_RADIUS_M:
            committed = self.target.score if self.target is not None else 0.0
            if best.score > committed * (1.0 + self.ranking.hysteresis_margin):
                self._divert(best, x, out, "a clearly better cloud")
            return
        nearer = best.distance_m < math.dist(here, ref) - self.settings.arrival_radius_m
        if nearer and self._far_point is not None and math.dist(best_pos, ref) > self.settings.arrival_radius_m:
            # Same cloud, seen nearer than we thought.  Estimates that push it
            # farther away are not taken: a cloud coming overhead leaves the top
            # of the frame and its last quadrant underestimates its elevation.
            score = max(best.score, self.target.score if self.target else 0.0)
            self._cloud_pos = best_pos
            best_pos = self._upwind(best_pos, x)
            self.target, self.target_pos = best, best_pos
            self.target.score = score
            out.append(Intent("divert", f"refined aim: {best.reason}", *best_pos,
                              data={"bearing_deg": round(best.bearing_deg, 1), "distance_m": round(best.distance_m)}))

    def _learnable(self) -> Candidate | None:
        """The best track that would be a target but for its position's error (reachable by its chances, not
        yet placed), if no learning leg was flown for it yet."""
        for c in self.candidates:
            if (c.track_id is not None and not c.placed and c.track_id not in self.learned_tracks and
                    c.reach_probability >= self.ranking.min_reach_probability and
                    c.track_id not in self.visited_tracks):
                return c
        return None

    def _fly_to_learn(self, c: Candidate, x: Inputs, out: list[Intent]) -> None:
        """A leg across the cloud's bearing (the baseline triangulation needs), toward the destination's side."""
        s = self.settings
        assert c.track_id is not None
        self.learned_tracks.add(c.track_id)
        sign = 1.0
        if x.destination is not None:
            dest = math.degrees(math.atan2(x.destination[1] - x.east_m, x.destination[0] - x.north_m))
            right = math.radians(c.bearing_deg + s.learn_offset_deg)
            left = math.radians(c.bearing_deg - s.learn_offset_deg)
            d = math.radians(dest)
            sign = 1.0 if math.cos(right - d) >= math.cos(left - d) else -1.0
        h = math.radians(c.bearing_deg + sign * s.learn_offset_deg)
        leg = (x.north_m + s.learn_leg_m * math.cos(h), x.east_m + s.learn_leg_m * math.sin(h))
        self._drop_target()
        self._learning = True
        self.target_pos = leg
        self._divert_since = x.t
        why = (f"flying to learn: track {c.track_id} is placed only to +-{c.sigma_major_m:.0f} m; a "
               f"{s.learn_leg_m:.0f} m leg {s.learn_offset_deg:.0f} deg off its bearing to triangulate it")
        self._go(State.DIVERTING, x.t, why)
        out.append(Intent("divert", why, *leg, data={"learning_leg": True}))

    def _refine_track_aim(self, best: Candidate, cloud_pos: tuple[float, float], x: Inputs, out: list[Intent]) -> None:
        """The target's track moved (a new sighting, or its drift): re-aim once it is ``reaim_shift_m`` off,
        before the search has begun (a search flies round the point it began at)."""
        assert self.target_pos is not None
        aim = self._upwind(cloud_pos, x, best)
        if self._ring > 0 or self._search_since is not None or math.dist(aim, self.target_pos) < self.settings.reaim_shift_m:
            return
        score = max(best.score, self.target.score if self.target else 0.0)
        self.target, self._cloud_pos, self.target_pos = best, cloud_pos, aim
        self.target.score = score
        self._rings = self.search_rings(best)
        out.append(Intent("divert", f"refined aim: {best.reason}", *aim,
                          data={"bearing_deg": round(best.bearing_deg, 1), "distance_m": round(best.distance_m),
                                "search_radius_m": self._rings[0]}))

    def _lean(self) -> str:
        return self.sky.tracks.settings.lean if self.sky.tracks is not None else "plume"

    def _upwind(self, pos: tuple[float, float], x: Inputs, c: Candidate | None = None) -> tuple[float, float]:
        """Where the lift is at the aircraft's height under a cloud at ``pos`` (``tracks.lean``).

        'plume': upwind of it, by the wind times the rise time from here to cloud base (a thermal leans
        downwind with height; FAA Glider Flying Handbook: the lower and the windier, the further upwind).
        'drift': under the cloud, where the cloud will be when the aircraft gets there (the thermal drifts
        with it).  Unchanged without a wind estimate."""
        if x.wind_ne_mps is None:
            return pos
        if self._lean() == "drift":
            t_arr = math.hypot(pos[0] - x.north_m, pos[1] - x.east_m) / max(x.ground_speed_mps, 3.0)
            return pos[0] + x.wind_ne_mps[0] * t_arr, pos[1] + x.wind_ne_mps[1] * t_arr
        if self.settings.thermal_rise_mps <= 0:
            return pos
        base = c.base_agl_m if c is not None and c.base_agl_m is not None else self.ranking.cloud_base_agl_m
        rise_s = max(0.0, base - x.alt_m) / self.settings.thermal_rise_mps
        return pos[0] - x.wind_ne_mps[0] * rise_s, pos[1] - x.wind_ne_mps[1] * rise_s

    def _divert(self, best: Candidate, x: Inputs, out: list[Intent], why: str) -> None:
        self._search_since = None
        self.target = best
        self._cloud_pos = self._position_of(best, x.north_m, x.east_m)
        self.target_pos = self._upwind(self._cloud_pos, x, best)
        b = math.radians(best.bearing_deg)
        # The far point lies one arrival radius beyond the farthest the base can be, so that "arrived"
        # there means the whole span the sighting allows has been flown.
        far = min(best.distance_far_m + self.settings.arrival_radius_m, self.settings.max_diversion_m)
        self._far_point = self._upwind((x.north_m + far * math.cos(b), x.east_m + far * math.sin(b)), x)
        self._recentred = False
        self._rings, self._ring = (self.search_rings(best), 0) if best.track_id is not None else ([], 0)
        if self._rings:
            self._far_point = None        # the ellipse's search covers the range error
        if self.state != State.DIVERTING:
            self._divert_since = x.t
            self._go(State.DIVERTING, x.t, f"{why}: {best.reason}")
        else:
            self._record(Transition(x.t, "DIVERTING", "DIVERTING", f"{why}: {best.reason}"))
        data: dict[str, Any] = {"bearing_deg": round(best.bearing_deg, 1), "distance_m": round(best.distance_m),
                                "new_target": True}
        if self._rings:
            data["search_radius_m"] = self._rings[0]
        out.append(Intent("divert", f"{why}: {best.reason}", *self.target_pos, data=data))

    def wants_vehicle(self) -> bool:
        """Whether anything of this machine's should be flying (IDLE wants nothing; THERMALLING after a
        divert still flies our reposition on PX4, and RESUMING is about to hand back itself)."""
        return self.state != State.IDLE

    def _scan_wait_reason(self) -> str:
        return {State.DIVERTING: "waits for the diversion to end", State.THERMALLING: "waits for the climb to end",
                State.RESUMING: "waits for the hand-back"}.get(self.state, "starts at the next tick")

    def snapshot(self) -> dict[str, Any]:
        return {
            "state": self.state.value,
            "scan": {"state": self.scan, "note": self.scan_note},
            "target": None if self.target is None else {**self.target.to_dict(),
                                                        "north_m": round(self.target_pos[0], 1) if self.target_pos else None,
                                                        "east_m": round(self.target_pos[1], 1) if self.target_pos else None},
            "candidates": [c.to_dict() for c in self.candidates],
            "transitions": [t.__dict__ for t in self.transitions[-20:]],
            "diversions": self.diversions,
            "thermals": self.thermals,
            "held_by": self.held_by,
            "visited": [[round(a, 1), round(b, 1)] for a, b in self.visited[-20:]],
        }
