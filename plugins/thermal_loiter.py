"""thermal_loiter: soarguide's own thermalling, for autopilots without a soaring controller.

PX4 has no ArduSoar.  This plugin watches the measured climb; when it
exceeds ``MIN_CLIMB_MPS`` for ``CONFIRM_S`` flight seconds it orbits there
(an "orbit" intent: DO_REPOSITION with a loiter), re-centres every
``RECENTRE_S`` on the position where the climb was best during the last
circle (the classic "move toward the strong side" rule), and hands the
vehicle back when the altitude limit is reached or the climb is gone for
``EXIT_S``.

It circles only where soarguide may command and guidance is on: paused from
the dashboard it hands the mission back at once; held (an operator
override, ArduSoar thermalling, not in the air) it lets go without a
command, as the guidance machine does.  Another plugin's command carried
out (a divert, a hand-back) ends the loiter too; an entry orbit that was not
carried out leaves it not loitering; and an orbit carried out after the
loiter had ended is handed back by the app (``wants_vehicle``).  So it never
believes it circles when the vehicle flies something else, and never leaves
the vehicle circling for nobody.  Not in the default plugin list: enable it with
``--set "app.plugins=['cloud_divert','thermal_loiter','geofence_guard','flight_recorder']"``
on autopilots without a soaring controller.  Its settings live here.
"""

from __future__ import annotations

import math


class ThermalLoiter:
    name = "thermal_loiter"
    MIN_CLIMB_MPS = 0.3
    CONFIRM_S = 5.0
    RECENTRE_S = 30.0
    EXIT_S = 20.0
    DEFAULT_ALT_LIMIT_M = 1000.0

    def __init__(self) -> None:
        self.loitering = False
        self._flown = False                  # an orbit of this loiter has been carried out
        self._climb_since: float | None = None
        self._weak_since: float | None = None
        self._best: tuple[float, float, float] | None = None   # climb, north, east
        self._last_recentre = -math.inf

    def on_tick(self, ctx):
        v = ctx.vehicle_state
        pose = ctx.latest_pose()
        if pose is None or not math.isfinite(v.climb_mps) or not ctx.link_ok():
            return []
        if not ctx.guidance_enabled:
            if self.loitering and self._flown:
                self._leave()
                return [_intent("resume", "guidance paused")]
            self._leave()
            return []
        if not ctx.may_divert().ok:
            self._leave()       # a person, or the firmware's own soaring, has the aircraft: hands off
            return []
        t, climb = ctx.flight_time(), ctx.lift_mps()   # not the motor's climb (soarguide.lift)
        limit = v.soar_params.get("SOAR_ALT_MAX", self.DEFAULT_ALT_LIMIT_M)
        out = []
        if not self.loitering:
            if climb >= self.MIN_CLIMB_MPS:
                self._climb_since = t if self._climb_since is None else self._climb_since
                if t - self._climb_since >= self.CONFIRM_S and v.alt_rel_m < limit:
                    self.loitering, self._best, self._last_recentre = True, (climb, pose.north_m, pose.east_m), t
                    self._weak_since = None
                    out.append(_intent("orbit", f"climbing {climb:.2f} m/s: circling here", pose.north_m, pose.east_m))
            else:
                self._climb_since = None
            return out
        if self._best is None or climb > self._best[0]:
            self._best = (climb, pose.north_m, pose.east_m)
        if v.alt_rel_m >= limit:
            self._leave()
            return [_intent("resume", f"altitude limit {limit:.0f} m reached")]
        if climb < self.MIN_CLIMB_MPS:
            self._weak_since = t if self._weak_since is None else self._weak_since
            if t - self._weak_since >= self.EXIT_S:
                self._leave()
                return [_intent("resume", "lift gone")]
        else:
            self._weak_since = None
        if t - self._last_recentre >= self.RECENTRE_S and self._best is not None:
            self._last_recentre = t
            _, n, e = self._best
            self._best = None
            out.append(_intent("orbit", "re-centring on the best climb", n, e))
        return out

    def wants_vehicle(self, ctx) -> bool:
        """An orbit of ours carried out after the loiter had ended (paused while it was in flight) is not
        wanted: the app hands it back (soarguide.vehicle.control)."""
        return self.loitering

    def on_command_result(self, ctx, intent, ok: bool) -> None:
        if not self.loitering:
            return
        if intent.source == self.name:
            if intent.kind == "orbit" and ok:
                self._flown = True
            elif intent.kind == "orbit" and not self._flown:
                self._leave()   # the entry orbit was not flown: nothing circles (a failed re-centre keeps the last)
        elif ok:
            self._leave()
            ctx.event("thermal_loiter", f"loiter over: {intent.source or 'another plugin'} sent "
                                        f"{intent.kind} ({intent.reason})")

    def _leave(self) -> None:
        self.loitering, self._flown, self._climb_since, self._weak_since, self._best = False, False, None, None, None


def _intent(kind: str, reason: str, north: float = 0.0, east: float = 0.0):
    from soarguide.plugins import Intent
    return Intent(kind, reason, north, east)


PLUGIN = ThermalLoiter
