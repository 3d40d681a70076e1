"""geofence_guard: vetoes diverts and orbits outside the fence.

The fence is a circle around the autopilot's home: the autopilot's own
circular fence when it has one enabled (ArduPilot FENCE_ENABLE with the
circle bit of FENCE_TYPE and FENCE_RADIUS; PX4 GF_MAX_HOR_DIST > 0), else
``app.geofence_radius_m``; when both exist the smaller wins.  Resume
intents always pass: handing the vehicle back to its mission is never
blocked.  The autopilot's fence zones (the fence mission: inclusion and
exclusion polygons and circles, ``soarguide/geofence.py``) bound the whole
of a divert: the straight path from the aircraft to the target and the
search circle there, not the target point only.  (Newer ArduPlane refuses a
DO_REPOSITION outside its fence; PX4 accepts one and holds where it is; a
mission waypoint outside is flown until the fence breach action: so the
check is soarguide's, before anything is sent.)
"""

from __future__ import annotations

import math


class GeofenceGuard:
    name = "geofence_guard"

    def __init__(self) -> None:
        self.vetoed = 0

    def filter_intent(self, ctx, intent):
        if intent.kind == "resume":
            return intent
        radius, source = ctx.settings.app.geofence_radius_m, "configured"
        autopilot = getattr(ctx.vehicle_state, "fence_radius_m", None)
        if autopilot is not None and autopilot < radius:
            radius, source = autopilot, "autopilot's"
        if math.hypot(intent.north_m, intent.east_m) > radius:
            return self._veto(ctx, intent, f"is outside the {source} {radius:.0f} m fence")
        if getattr(ctx.vehicle_state, "fence_read", True) is False:
            # When in doubt, nothing: a divert waits until the autopilot's fence zones are known.
            return self._veto(ctx, intent, "waits: the autopilot's fence is not read yet")
        zones = getattr(ctx.vehicle_state, "fence", None)
        if zones is not None:
            from soarguide.geofence import path_problem
            pose = ctx.latest_pose()
            start = (intent.north_m, intent.east_m) if pose is None else (pose.north_m, pose.east_m)
            radius_m = float(intent.data.get("search_radius_m") or 0.0) if intent.kind == "divert" else 0.0
            if intent.kind == "orbit":
                radius_m = float(getattr(ctx.settings.guidance, "search_radius_m", 0.0) or 0.0)
            problem = path_problem(zones, start, (intent.north_m, intent.east_m), radius_m)
            if problem:
                return self._veto(ctx, intent, f"is not flown: {problem}")
        return intent

    def _veto(self, ctx, intent, why: str):
        self.vetoed += 1
        ctx.event("geofence_veto", f"{intent.kind} to {intent.north_m:.0f} N {intent.east_m:.0f} E {why}")
        return None


PLUGIN = GeofenceGuard
