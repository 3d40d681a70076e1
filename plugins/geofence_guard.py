"""geofence_guard: vetoes diverts and orbits outside the fence.

The fence is a circle of ``app.geofence_radius_m`` around the local origin
(where the app first heard the vehicle).  Resume intents always pass: handing
the vehicle back to its mission is never blocked.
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
        radius = ctx.settings.app.geofence_radius_m
        if math.hypot(intent.north_m, intent.east_m) > radius:
            self.vetoed += 1
            ctx.event("geofence_veto", f"{intent.kind} to {intent.north_m:.0f} N {intent.east_m:.0f} E is outside "
                                       f"the {radius:.0f} m fence")
            return None
        return intent


PLUGIN = GeofenceGuard
