"""Cloud tracks (issue #27): pixel geometry, the filter, association, the ranking and guidance that use them."""

import math

import numpy as np
import pytest

from soarguide.camera import CameraModel
from soarguide.cloud_tracks import CloudSighting, CloudTracker
from soarguide.detector import create_detector
from soarguide.detector.cloud_geometry import attach_clouds, clouds_in_tiles, measure_clouds, measure_tile_clouds
from soarguide.guidance import GuidanceMachine, Inputs
from soarguide.pose import Pose
from soarguide.ranking import AircraftState, ground_speed_along, rank
from soarguide.search_plan import SearchPlan, plan_rings, ring_path_m
from soarguide.settings import (CameraSettings, GuidanceSettings, RankingSettings, Settings, SkyMapSettings,
                                TrackSettings)
from soarguide.sim.render import CloudSprite, render_sky
from soarguide.skymap import Observation, SkyMap

CAMERA = CameraModel(CameraSettings())
ANALYSED = np.array([[True] * 4] * 3 + [[False] * 4])


def look_at(camera, pose, cloud_n, cloud_e, base_agl, diameter=600.0):
    """(u, base v) px of a cloud's middle and its base's far edge, seen from ``pose``."""
    dn, de = cloud_n - pose.north_m, cloud_e - pose.east_m
    d = math.hypot(dn, de)
    rel = math.degrees(math.atan2(de, dn)) - pose.heading_deg
    el_far = math.degrees(math.atan2(base_agl - pose.alt_m, d + diameter / 2))
    u, v, _ = camera.project(np.array(rel), np.array(el_far), pose.pitch_deg, pose.roll_deg)
    return float(u), float(v), math.degrees(2 * math.atan(diameter / 2 / d))


# ---------------------------------------------------------------- tiles into clouds
def test_a_near_cloud_above_a_far_one_is_two_clouds_not_one():
    cloud = np.zeros((4, 4), bool)
    cloud[0, 1] = True              # near: high in the frame, its base in row 0
    cloud[1, 1] = False
    cloud[2, 1] = True              # far: low in the frame
    cloud[0, 2] = True              # beside the near one, the same base row: the same cloud
    groups = clouds_in_tiles(cloud, ANALYSED)
    assert sorted(sorted(g) for g in groups) == [[(0, 1), (0, 2)], [(2, 1)]]


def test_neighbouring_columns_with_different_bases_are_different_clouds():
    cloud = np.zeros((4, 4), bool)
    cloud[0:2, 0] = True            # base in row 1
    cloud[0, 1] = True              # base in row 0: nearer
    assert len(clouds_in_tiles(cloud, ANALYSED)) == 2


def test_a_base_on_the_last_usable_row_is_not_seen():
    ev = np.zeros((4, 4))
    ev[2, 1] = 20.0                 # the row under it is the excluded ground row
    (c,) = measure_tile_clouds(ev, ANALYSED, 1024, 576, 7.0)
    assert c.base_v_px is None and not c.from_pixels
    ev = np.zeros((4, 4))
    ev[1, 1] = 20.0
    (c,) = measure_tile_clouds(ev, ANALYSED, 1024, 576, 7.0)
    assert c.base_v_px == pytest.approx(1.5 * 144)


# ---------------------------------------------------------------- pixel geometry
def test_pixels_place_a_rendered_cloud_far_finer_than_its_tile():
    # One cumulus, its middle at u = 330 and its base at v = 250, inside tile (1, 1): 256-512 x 144-288 px.
    img = render_sky(1024, 576, [CloudSprite(330.0, 250.0 - 0.35 * 40.0, 40.0)], seed=3)
    ev = np.zeros((4, 4))
    ev[1, 1] = 20.0
    (c,) = measure_clouds(img, ev, ANALYSED, 1024, 576, 7.0, 120.0, 0.85)
    assert c.from_pixels
    assert abs(c.u_px - 330.0) < 15.0           # the tile's centre is at 384
    assert abs(c.base_v_px - 250.0) < 15.0      # the tile's middle is at 216
    (t,) = measure_tile_clouds(ev, ANALYSED, 1024, 576, 7.0)
    assert abs(t.u_px - 330.0) > 50.0 and abs(t.base_v_px - 250.0) > 30.0


def test_a_clear_sky_tile_flagged_by_mistake_keeps_its_tiles_geometry():
    img = render_sky(1024, 576, [], seed=1)
    ev = np.zeros((4, 4))
    ev[0, 2] = 20.0
    (c,) = measure_clouds(img, ev, ANALYSED, 1024, 576, 7.0, 120.0, 0.85)
    assert not c.from_pixels and c.u_px == pytest.approx(2.5 * 256)


def test_the_app_measures_clouds_on_the_detectors_own_frame():
    s = Settings()
    det = create_detector(s.detector)
    img = render_sky(1024, 576, [CloudSprite(520.0, 200.0, 80.0)], seed=5)
    r = det.detect(img)
    attach_clouds(r, s.tracks.tile_evidence, s.detector.colour.min_channel)
    assert r.clouds and any(c.from_pixels and abs(c.u_px - 520.0) < 30.0 for c in r.clouds)


# ---------------------------------------------------------------- the filter
def sighting_of(pose, n, e, base, t, sigma_b=1.0, sigma_e=0.5):
    u, v, width = look_at(CAMERA, pose, n, e, base)
    bearing, elev = CAMERA.ray_angles(np.array(u), np.array(v), pose.pitch_deg, pose.roll_deg)
    return CloudSighting(t, (float(bearing) + pose.heading_deg) % 360.0, sigma_b, float(elev), sigma_e, width, 20.0,
                         (pose.north_m, pose.east_m, pose.alt_m))


def test_one_sighting_places_a_cloud_from_its_base_and_the_configured_base_height():
    tracker = CloudTracker(TrackSettings(), 1500.0)
    pose = Pose(0.0, 0.0, 0.0, 0.0, 700.0, 0.0, 0.0)
    tracker.update([sighting_of(pose, 2000.0, 300.0, 1500.0, 0.0)], 0.0, None)
    (tr,) = tracker.tracks
    assert math.hypot(tr.north_m - 2000.0, tr.east_m - 300.0) < 150.0
    major, minor, _ = tr.ellipse()
    assert major > 2 * minor            # along the line of sight: the base height's error dominates


def test_sightings_from_a_moving_aircraft_triangulate_a_wrong_base_away():
    # The configured base is 200 m too low: ranging alone puts the cloud far too near; the baseline flown
    # across the bearing fixes the position and learns the base.
    rng = np.random.default_rng(0)
    tracker = CloudTracker(TrackSettings(), 1300.0)
    first = None
    for k in range(40):
        t = 12.0 * k
        pose = Pose(t, 0.0, 0.0, 0.0, 700.0, 0.0, 12.0 * t)          # flying east, cloud to the north
        s = sighting_of(pose, 2500.0, 2800.0, 1500.0, t)
        s = CloudSighting(s.t, s.bearing_deg + rng.normal(0, 1.0), 1.0, s.elevation_deg + rng.normal(0, 0.5), 0.5,
                          s.width_deg, s.evidence, s.viewpoint)
        tracker.update([s], t, None)
        if first is None:
            first = math.hypot(tracker.tracks[0].north_m - 2500.0, tracker.tracks[0].east_m - 2800.0)
    (tr,) = tracker.tracks
    err = math.hypot(tr.north_m - 2500.0, tr.east_m - 2800.0)
    assert first > 250.0 and err < 120.0 and err < first / 3
    assert abs(tr.base_agl_m - 1500.0) < 100.0
    assert tr.ellipse()[0] < 150.0


def test_a_sighting_far_from_every_track_starts_a_new_one_and_unseen_tracks_in_view_die():
    st = TrackSettings(max_misses=3)
    tracker = CloudTracker(st, 1500.0)
    pose = Pose(0.0, 0.0, 0.0, 0.0, 700.0, 0.0, 0.0)
    a, b = sighting_of(pose, 2000.0, 0.0, 1500.0, 0.0), sighting_of(pose, 2000.0, 900.0, 1500.0, 0.0)
    tracker.update([a, b], 0.0, None)
    tracker.update([a, b], 1.0, None)
    assert len(tracker.tracks) == 2 and all(tr.hits == 2 for tr in tracker.tracks)
    from soarguide.cloud_tracks import View
    view = View(350.0, 40.0, 0.0, 40.0)       # both in view, neither seen
    for k in range(3):
        tracker.update([], 2.0 + k, view, (0.0, 0.0, 700.0))
    assert tracker.tracks == [] and tracker.died == 2


def test_a_drifting_cloud_moves_with_the_wind_estimate():
    tracker = CloudTracker(TrackSettings(lean="drift"), 1500.0)
    tracker.wind_ne_mps = (0.0, 5.0)
    pose = Pose(0.0, 0.0, 0.0, 0.0, 700.0, 0.0, 0.0)
    tracker.update([sighting_of(pose, 2000.0, 0.0, 1500.0, 0.0)], 0.0, None)
    x, _ = tracker.predicted(tracker.tracks[0], 100.0)
    assert x[1] - tracker.tracks[0].east_m == pytest.approx(500.0)
    fixed = CloudTracker(TrackSettings(lean="plume"), 1500.0)
    fixed.wind_ne_mps = (0.0, 5.0)
    fixed.update([sighting_of(pose, 2000.0, 0.0, 1500.0, 0.0)], 0.0, None)
    assert fixed.predicted(fixed.tracks[0], 100.0)[0][1] == pytest.approx(fixed.tracks[0].east_m)


# ---------------------------------------------------------------- the sky map, ranking and guidance
def tracked_sky(n=2500.0, e=300.0, base=1500.0, frames=30):
    tracker = CloudTracker(TrackSettings(), base)
    sky = SkyMap(SkyMapSettings(), CAMERA, tracker)
    for k in range(frames):
        t = 2.0 * k
        pose = Pose(t, 0.0, 0.0, 0.0, 700.0, 25.0 * t, 0.0)
        u, v, width = look_at(CAMERA, pose, n, e, base)
        row, col = int(min(2, v // 144)), int(u // 256)
        ev = np.zeros((4, 4))
        ev[row, col] = 20.0
        from soarguide.detector.cloud_geometry import PixelCloud
        cloud = PixelCloud(u, 17.0, v, 8.0, width * 1024 / 60.0, 20.0, True, ((row, col),))
        sky.add_with_pose(Observation(t, ev, ANALYSED, (cloud,), (1024, 576)), pose)
    return sky


def test_the_sky_map_keeps_a_track_where_the_cloud_is():
    sky = tracked_sky()
    (tr,) = [t for t in sky.tracks.tracks if t.hits > 5]
    assert math.hypot(tr.north_m - 2500.0, tr.east_m - 300.0) < 80.0
    snap = sky.snapshot()
    assert snap["tracks"][0]["sigma_major_m"] > 0 and "major_axis_deg" in snap["tracks"][0]


def test_ranking_offers_the_track_at_its_position_with_its_chances():
    sky = tracked_sky()
    r = RankingSettings(cloud_base_agl_m=1500.0, source="tracks")
    (c,) = rank(sky, AircraftState(alt_m=700.0, north_m=750.0), r, search=SearchPlan())
    assert c.track_id is not None and c.reachable
    assert math.hypot(c.north_m - 2500.0, c.east_m - 300.0) < 80.0
    assert 0.9 < c.find_probability <= 1.0 and c.reach_probability > 0.9
    # A track not yet placed well enough is no target.
    (c,) = rank(sky, AircraftState(alt_m=700.0, north_m=750.0), RankingSettings(cloud_base_agl_m=1500.0, source="tracks",
                                                                                max_target_sigma_m=1.0))
    assert not c.reachable and "not yet placed" in c.reason


def test_where_a_cloud_is_decided_with_its_centres_error_about_the_visible_middle_not_the_filters_alone():
    # Thirty sightings make the filter sure of the visible middle to tens of metres; the cloud's centre (and
    # its lift) can still lie anywhere within its width of that middle, and no sighting tells it better.
    sky = tracked_sky()
    (tr,) = [t for t in sky.tracks.tracks if t.hits > 5]
    filter_minor = math.sqrt(np.linalg.eigvalsh(tr.position_cov())[0])
    centre = tr.size_m / math.sqrt(12.0)
    assert filter_minor < 0.5 * centre
    (c,) = rank(sky, AircraftState(alt_m=700.0, north_m=750.0), RankingSettings(cloud_base_agl_m=1500.0,
                                                                               source="tracks"), search=SearchPlan())
    assert c.sigma_minor_m >= centre and c.sigma_minor_m == pytest.approx(math.hypot(filter_minor, centre), rel=0.05)
    # Placed is the filter's own error (what more sightings sharpen): a 250 m limit still places it.
    assert c.placed and c.reachable
    assert sky.snapshot()["tracks"][0]["sigma_minor_m"] >= round(centre, 1) - 0.1


def test_reach_knows_the_wind_a_cloud_upwind_is_out_of_reach_where_the_same_cloud_downwind_is_not():
    # About 1800 m of track away at 700 m with the floor at 630 m: 70 m x 37 x 0.8 = 2075 m of still-air reach,
    # so the cloud is within it; a 6 m/s wind blowing from the cloud shrinks the reach over the ground to
    # (13.6 - 6) / 13.6 of that, 1160 m, and the same wind toward it stretches it.
    sky = tracked_sky()
    r = RankingSettings(cloud_base_agl_m=1500.0, source="tracks", alt_min_m=630.0)
    (still,) = rank(sky, AircraftState(alt_m=700.0, north_m=750.0), r)
    assert still.reachable and 1500.0 < still.distance_m < 2000.0
    (head,) = rank(sky, AircraftState(alt_m=700.0, north_m=750.0, wind_ne_mps=(-6.0, 0.0)), r)
    assert not head.reachable and head.reach_probability < 0.01 and "not reachable" in head.reason
    (tail,) = rank(sky, AircraftState(alt_m=700.0, north_m=750.0, wind_ne_mps=(6.0, 0.0)), r)
    assert tail.reachable and tail.reach_probability >= still.reach_probability
    # A crosswind as strong as the airspeed leaves no way to make along the bearing.
    assert ground_speed_along(90.0, 13.6, (14.0, 0.0)) == 0.0
    assert ground_speed_along(0.0, 13.6, (0.0, 8.0)) == pytest.approx(math.sqrt(13.6 ** 2 - 64.0))


def test_the_search_planned_is_what_the_height_left_on_arrival_pays_for():
    sky = tracked_sky()
    plan = SearchPlan(step_m=80.0, sigmas=2.0, max_radius_m=450.0)
    # A track known to a few tens of metres and plenty of height: the full search, as unbudgeted.
    high = AircraftState(alt_m=1000.0, north_m=750.0)
    r = RankingSettings(cloud_base_agl_m=1500.0, source="tracks", alt_min_m=100.0)
    (c,) = rank(sky, high, r, search=plan)
    assert list(c.search_rings_m) == plan_rings(c.sigma_major_m, plan) and c.reachable
    # Height for the glide there and part of the search: fewer circles, a smaller chance of finding it.
    wide = SearchPlan(step_m=20.0, sigmas=5.0, max_radius_m=450.0)
    (full,) = rank(sky, high, r, search=wide)
    dist_height = full.distance_m / (r.glide_ratio * r.safety_margin)
    some = sum(ring_path_m(x) for x in full.search_rings_m[:2]) / (r.glide_ratio * r.safety_margin)
    low = AircraftState(alt_m=r.alt_min_m + dist_height + some + 1.0, north_m=750.0)
    (part,) = rank(sky, low, RankingSettings(cloud_base_agl_m=1500.0, source="tracks", alt_min_m=100.0,
                                            min_reach_probability=0.0), search=wide)
    assert len(part.search_rings_m) == 2 < len(full.search_rings_m)
    assert part.find_probability < full.find_probability
    # No height for even the first circle: not reachable, and said so.
    bare = AircraftState(alt_m=r.alt_min_m + dist_height + 0.5, north_m=750.0)
    (none,) = rank(sky, bare, RankingSettings(cloud_base_agl_m=1500.0, source="tracks", alt_min_m=100.0,
                                             min_reach_probability=0.0), search=wide)
    assert not none.reachable and "no height left" in none.reason


def test_guidance_searches_circles_sized_to_the_tracks_error_then_gives_the_cloud_up():
    sky = tracked_sky()
    g = GuidanceSettings()
    m = GuidanceMachine(g, RankingSettings(cloud_base_agl_m=1500.0, source="tracks"), sky)
    x = Inputs(t=60.0, north_m=750.0, east_m=0.0, alt_m=700.0, heading_deg=0.0, climb_mps=-1.0,
               detection_age_s=0.0, enabled=True)
    out = m.tick(x)
    assert [i.kind for i in out] == ["divert"]
    target = m.target
    rings = m.search_rings(target)
    # The circles out to two sigma, as far as the diversion's time limit leaves time for after the approach.
    plan = SearchPlan(g.search_step_m, g.search_sigmas, g.search_max_radius_m)
    assert rings == list(target.search_rings_m) == plan_rings(target.sigma_major_m, plan)[:len(rings)]
    assert rings[0] == g.search_step_m / 2 and len(rings) >= 2
    approach_s = target.distance_m / RankingSettings().cruise_speed_mps
    flown_s = sum(ring_path_m(r) for r in rings) / RankingSettings().cruise_speed_mps
    assert approach_s + flown_s <= g.divert_timeout_s
    assert out[0].data["search_radius_m"] == rings[0]
    # At the aim: every circle flown in turn, each a re-aim with its radius, then the cloud is given up.
    n, e = m.target_pos
    t, radii = 61.0, [rings[0]]
    for _ in range(200):
        out = m.tick(Inputs(t=t, north_m=n, east_m=e, alt_m=650.0, heading_deg=0.0, climb_mps=-1.0,
                            detection_age_s=0.0, enabled=True, ground_speed_mps=12.0))
        radii += [i.data["search_radius_m"] for i in out if i.kind == "divert"]
        if any(i.kind == "resume" for i in out):
            break
        t += 5.0
    assert radii == rings
    assert target.track_id in m.visited_tracks
    assert "searched" in m.transitions[-1].reason


def test_a_coarse_sighting_starts_no_track_but_a_tiles_only_frame_does():
    tracker = CloudTracker(TrackSettings(), 1500.0)
    pose = Pose(0.0, 0.0, 0.0, 0.0, 700.0, 0.0, 0.0)
    s = sighting_of(pose, 2000.0, 0.0, 1500.0, 0.0)
    coarse = CloudSighting(s.t, s.bearing_deg, 4.0, s.elevation_deg, 2.5, s.width_deg, s.evidence, s.viewpoint, False)
    tracker.update([coarse], 0.0, None)
    assert tracker.tracks == []
    tracker.update([s], 1.0, None)
    assert len(tracker.tracks) == 1
    # Without any pixel geometry (the Monte Carlo's 'tiles' mode, a replay without frames) tiles start tracks.
    sky = SkyMap(SkyMapSettings(), CAMERA, CloudTracker(TrackSettings(), 1500.0))
    ev = np.zeros((4, 4))
    ev[1, 1] = 20.0
    sky.add_with_pose(Observation(0.0, ev, ANALYSED), pose)
    assert len(sky.tracks.tracks) == 1


def test_a_base_just_below_its_flagged_tile_is_found_in_the_sky_tile_under_it():
    # The cloud's base at v = 300 lies in row 2 (288-432), too little of it there for that tile to be flagged.
    img = render_sky(1024, 576, [CloudSprite(384.0, 300.0 - 0.35 * 90.0, 90.0)], seed=2)
    ev = np.zeros((4, 4))
    ev[1, 1] = 20.0
    (c,) = measure_clouds(img, ev, ANALYSED, 1024, 576, 7.0, 120.0, 0.85)
    assert c.base_v_px is not None and abs(c.base_v_px - 300.0) < 10.0


def test_fly_to_learn_flies_a_leg_across_the_bearing_once_per_track():
    sky = tracked_sky(frames=3)            # a young track, placed worse than a target needs
    ranking = RankingSettings(cloud_base_agl_m=1500.0, max_target_sigma_m=20.0, source="tracks")
    m = GuidanceMachine(GuidanceSettings(learn_leg_m=600.0), ranking, sky)
    x = Inputs(t=6.0, north_m=100.0, east_m=0.0, alt_m=700.0, heading_deg=0.0, climb_mps=-1.0,
               detection_age_s=0.0, enabled=True, destination=(10000.0, 0.0))
    out = m.tick(x)
    assert [i.kind for i in out] == ["divert"] and out[0].data.get("learning_leg")
    (c,) = [c for c in m.candidates if c.track_id is not None]
    leg_bearing = math.degrees(math.atan2(out[0].east_m, out[0].north_m - 100.0)) % 360.0
    off = (leg_bearing - c.bearing_deg + 180.0) % 360.0 - 180.0
    assert abs(abs(off) - 60.0) < 2.0
    assert math.hypot(out[0].north_m - 100.0, out[0].east_m) == pytest.approx(600.0)
    # The leg flown and the cloud still not placed: hand back, and no second leg for that track.
    far = Inputs(t=200.0, north_m=out[0].north_m, east_m=out[0].east_m, alt_m=690.0, heading_deg=0.0,
                 climb_mps=-1.0, detection_age_s=0.0, enabled=True, destination=(10000.0, 0.0))
    assert [i.kind for i in m.tick(far)] == ["resume"]
    m.tick(far)
    assert m.tick(far) == [] and m.state.value == "IDLE"
    # Off by default.
    m2 = GuidanceMachine(GuidanceSettings(), ranking, tracked_sky(frames=3))
    assert m2.tick(x) == []


def test_two_cumulus_apart_in_one_tile_are_measured_apart():
    # Two small cumulus side by side in tile (1, 1) (256-512 x 144-288 px), clear sky between them: the
    # pixels give each its own middle, where the tiles' geometry (and one cloud per tile) would blend them.
    img = render_sky(1024, 576, [CloudSprite(300.0, 230.0 - 0.35 * 20.0, 20.0),
                                 CloudSprite(460.0, 230.0 - 0.35 * 20.0, 20.0)], seed=4)
    ev = np.zeros((4, 4))
    ev[1, 1] = 20.0
    clouds = measure_clouds(img, ev, ANALYSED, 1024, 576, 7.0, 120.0, 0.85)
    assert len(clouds) == 2 and all(c.from_pixels for c in clouds)
    left, right = sorted(clouds, key=lambda c: c.u_px)
    assert abs(left.u_px - 300.0) < 15.0 and abs(right.u_px - 460.0) < 15.0
    assert all(abs(c.base_v_px - 230.0) < 15.0 for c in clouds)
