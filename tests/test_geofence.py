"""The autopilot's fence zones as soarguide reads them (soarguide/geofence.py) and how they bound a divert."""

from types import SimpleNamespace as NS

from soarguide.geo import GeoOrigin
from soarguide.geofence import Fence, fence_from_items, inside_polygon, path_problem
from soarguide.plugins import Intent, load_plugins
from soarguide.pose import Pose

HOME = GeoOrigin(47.3977, 8.5456, 488.0)


def item(command, p1, north_m, east_m):
    lat, lon = HOME.to_global(north_m, east_m)
    return NS(command=command, param1=p1, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)))


def square(command, n0, e0, size):
    return [item(command, 4, n, e) for n, e in ((n0, e0), (n0, e0 + size), (n0 + size, e0 + size), (n0 + size, e0))]


def test_polygons_and_circles_from_the_fence_mission():
    items = (square(5001, -5000, -5000, 10000) + square(5002, 1000, -200, 400)
             + [item(5004, 150.0, 0.0, 3000.0), item(5000, 0, 0, 0)] + square(5002, 0, 0, 100)[:2])   # cut short
    f = fence_from_items(items, HOME.to_local)
    assert len(f.inclusion_polygons) == 1 and len(f.exclusion_polygons) == 1 and len(f.exclusion_circles) == 1
    assert f.why_not(0.0, 0.0) is None
    assert "exclusion polygon" in f.why_not(1200.0, 0.0)
    assert "exclusion circle" in f.why_not(0.0, 3100.0)
    assert "outside the inclusion" in f.why_not(6000.0, 0.0)
    assert inside_polygon(1.0, 1.0, [(0, 0), (0, 2), (2, 2), (2, 0)]) and not inside_polygon(3, 1, [(0, 0), (0, 2), (2, 2), (2, 0)])


def test_the_whole_divert_is_checked_not_only_its_target():
    f = Fence(exclusion_polygons=[[(1000.0, -200.0), (1000.0, 200.0), (1400.0, 200.0), (1400.0, -200.0)]])
    assert path_problem(f, (0.0, 0.0), (800.0, 0.0)) is None
    assert "path crosses" in path_problem(f, (0.0, 0.0), (2000.0, 0.0))       # target beyond, path through
    assert "search circle" in path_problem(f, (0.0, 0.0), (850.0, 0.0), search_radius_m=200.0)


def test_the_guard_vetoes_a_divert_through_an_exclusion_zone():
    guard = next(p for p in load_plugins(["geofence_guard"]))
    events = []
    zone = Fence(exclusion_circles=[(1200.0, 0.0, 150.0)])
    ctx = NS(settings=NS(app=NS(geofence_radius_m=20000.0), guidance=NS(search_radius_m=150.0)),
             vehicle_state=NS(fence_radius_m=None, fence=zone), latest_pose=lambda: Pose(0.0, 0.0),
             event=lambda k, m: events.append((k, m)))
    assert guard.filter_intent(ctx, Intent("divert", "cloud", 2000.0, 0.0)) is None
    assert events and "path crosses" in events[-1][1]
    assert guard.filter_intent(ctx, Intent("divert", "cloud", 0.0, 2000.0)) is not None
    assert guard.filter_intent(ctx, Intent("resume", "home")) is not None   # a hand-back is never blocked
