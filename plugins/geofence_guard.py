"""geofence_guard: vetoes diverts and orbits outside the fence.

The fence is a circle around the autopilot's home: the autopilot's own
circular fence when it has one enabled (ArduPilot FENCE_ENABLE with the
circle bit of FENCE_TYPE and FENCE_RADIUS; PX4 GF_MAX_HOR_DIST > 0), else
``app.geofence_radius_m``; when both exist the smaller wins.  Resume
intents always pass: handing the vehicle back to its mission is never
blocked.  Polygon fences (fence mission items) are not read yet.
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
            self.vetoed += 1
            ctx.event("geofence_veto", f"{intent.kind} to {intent.north_m:.0f} N {intent.east_m:.0f} E is outside "
                                       f"the {source} {radius:.0f} m fence")
            return None
        return intent


PLUGIN = GeofenceGuard
