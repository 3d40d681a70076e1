"""The autopilot's fence as geometry: inclusion and exclusion polygons and circles, in metres from home.

Pure functions over the fence mission (MAV_MISSION_TYPE_FENCE) as both
firmwares store it (ArduPilot ``AC_PolyFence_loader``, PX4 ``geofence.cpp``):

- MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) / _EXCLUSION (5002):
  consecutive items are one polygon's vertices, param1 the vertex count;
- MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION (5003) / _EXCLUSION (5004): x, y the
  centre, param1 the radius in metres;
- MAV_CMD_NAV_FENCE_RETURN_POINT (5000): not a boundary.

A point is allowed when it lies inside every inclusion zone's union (when
there is any: the firmwares treat several inclusion zones as a union) and
outside every exclusion zone.  soarguide binds itself to an uploaded fence
whether or not the firmware has it enabled: a boundary a person drew is not
crossed because its switch is off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

INCLUSION_VERTEX, EXCLUSION_VERTEX, INCLUSION_CIRCLE, EXCLUSION_CIRCLE = 5001, 5002, 5003, 5004
PATH_STEP_M = 25.0        # the straight path to a target is checked every this many metres
CIRCLE_POINTS = 16        # and a search circle at this many points


@dataclass(frozen=True)
class Fence:
    inclusion_polygons: list[list[tuple[float, float]]] = field(default_factory=list)   # [(north, east), ...]
    exclusion_polygons: list[list[tuple[float, float]]] = field(default_factory=list)
    inclusion_circles: list[tuple[float, float, float]] = field(default_factory=list)   # (north, east, radius)
    exclusion_circles: list[tuple[float, float, float]] = field(default_factory=list)

    def empty(self) -> bool:
        return not (self.inclusion_polygons or self.exclusion_polygons or self.inclusion_circles
                    or self.exclusion_circles)

    def why_not(self, north_m: float, east_m: float) -> str | None:
        """Why the point is outside the fence, or None when it is allowed."""
        for poly in self.exclusion_polygons:
            if inside_polygon(north_m, east_m, poly):
                return "inside an exclusion polygon"
        for n, e, r in self.exclusion_circles:
            if math.hypot(north_m - n, east_m - e) <= r:
                return "inside an exclusion circle"
        if self.inclusion_polygons or self.inclusion_circles:
            inside = any(inside_polygon(north_m, east_m, p) for p in self.inclusion_polygons) or any(
                math.hypot(north_m - n, east_m - e) <= r for n, e, r in self.inclusion_circles)
            if not inside:
                return "outside the inclusion zones"
        return None


def inside_polygon(north_m: float, east_m: float, poly: list[tuple[float, float]]) -> bool:
    """Even-odd rule (a ray toward +east), ``poly`` as (north, east) vertices in order."""
    inside = False
    for i in range(len(poly)):
        (n1, e1), (n2, e2) = poly[i], poly[(i + 1) % len(poly)]
        if (n1 > north_m) != (n2 > north_m):
            e_cross = e1 + (north_m - n1) * (e2 - e1) / (n2 - n1)
            if east_m < e_cross:
                inside = not inside
    return inside


def fence_from_items(items: list[Any], to_local: Callable[[float, float], tuple[float, float]]) -> Fence:
    """The fence of downloaded fence items (``command``, ``param1``, ``x``, ``y`` in degE7), placed with
    ``to_local(lat, lon) -> (north, east)``.  A polygon cut short (fewer vertices than its count) is dropped:
    half a boundary is no boundary soarguide can reason about (the firmware refuses it too)."""
    fence = Fence()
    i = 0
    while i < len(items):
        it = items[i]
        cmd = int(it.command)
        if cmd in (INCLUSION_VERTEX, EXCLUSION_VERTEX):
            count = max(int(it.param1), 0)
            vertices = [to_local(v.x / 1e7, v.y / 1e7) for v in items[i:i + count] if int(v.command) == cmd]
            if count >= 3 and len(vertices) == count:
                (fence.inclusion_polygons if cmd == INCLUSION_VERTEX else fence.exclusion_polygons).append(vertices)
            i += max(count, 1)
            continue
        if cmd in (INCLUSION_CIRCLE, EXCLUSION_CIRCLE):
            n, e = to_local(it.x / 1e7, it.y / 1e7)
            (fence.inclusion_circles if cmd == INCLUSION_CIRCLE else fence.exclusion_circles).append(
                (n, e, float(it.param1)))
        i += 1
    return fence


def path_problem(fence: Fence, start: tuple[float, float], target: tuple[float, float],
                 search_radius_m: float = 0.0) -> str | None:
    """Why flying straight from ``start`` to ``target`` (and circling ``search_radius_m`` there) would leave
    the fence, or None when the whole of it stays inside."""
    (n0, e0), (n1, e1) = start, target
    steps = max(1, int(math.ceil(math.hypot(n1 - n0, e1 - e0) / PATH_STEP_M)))
    for k in range(steps + 1):
        f = k / steps
        why = fence.why_not(n0 + f * (n1 - n0), e0 + f * (e1 - e0))
        if why:
            return f"its path crosses the autopilot's fence ({why}) {f * 100:.0f} % of the way"
    if search_radius_m > 0:
        for k in range(CIRCLE_POINTS):
            a = 2 * math.pi * k / CIRCLE_POINTS
            why = fence.why_not(n1 + search_radius_m * math.cos(a), e1 + search_radius_m * math.sin(a))
            if why:
                return f"its {search_radius_m:.0f} m search circle leaves the autopilot's fence ({why})"
    return None
