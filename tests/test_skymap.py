"""The 360 deg sky map, pose matching and reachable-target ranking."""

import numpy as np
import pytest

from soarguide.camera import CameraModel
from soarguide.pose import Pose, PoseHistory
from soarguide.ranking import AircraftState, Ranker, estimate_distance, glide_range_m, rank
from soarguide.settings import CameraSettings, RankingSettings, Settings, SkyMapSettings
from soarguide.skymap import Observation, SkyMap

ANALYSED = np.array([[True] * 4] * 3 + [[False] * 4])


def make_map(**kw):
    return SkyMap(SkyMapSettings(**kw), CameraModel(CameraSettings()))


def obs(t, scores=None):
    s = np.zeros((4, 4)) if scores is None else np.asarray(scores, float)
    return Observation(t, s, ANALYSED)


def test_map_fills_as_the_aircraft_turns_a_full_circle():
    sky = make_map()
    hist = PoseHistory()
    for i in range(37):
        hist.add(Pose(t=i * 1.0, heading_deg=(i * 10.0) % 360))
    for i in range(36):
        assert sky.add(obs(i + 0.5), hist)
        if i == 5:
            assert 0.1 < sky.coverage() < 0.5
    assert sky.coverage() == pytest.approx(1.0)


def test_frames_without_a_pose_are_dropped_and_counted():
    sky = make_map()
    hist = PoseHistory()
    hist.add(Pose(0.0, 0.0))
    hist.add(Pose(10.0, 90.0))  # a 10 s gap: no trusted pose inside
    assert not sky.add(obs(5.0), hist)
    assert not sky.add(obs(100.0), hist)
    assert sky.frames_dropped_no_pose == 2 and sky.frames_used == 0


def test_pose_history_rejects_bad_samples_and_interpolates_across_north():
    hist = PoseHistory()
    assert hist.add(Pose(0.0, 350.0))
    assert not hist.add(Pose(float("nan"), 10.0))
    assert not hist.add(Pose(1.0, float("nan")))
    assert hist.add(Pose(1.0, 10.0))
    assert not hist.add(Pose(0.5, 0.0))  # time going backwards
    assert hist.rejected == 3
    assert hist.at(0.5).heading_deg == pytest.approx(0.0, abs=1e-9)


def test_evidence_lands_at_the_right_bearing_and_sums_back():
    sky = make_map()
    s = np.zeros((4, 4))
    s[0, 3] = 12.0  # top-right quadrant: 15..30 deg right of the nose
    sky.add_with_pose(obs(0.0, s), Pose(0.0, heading_deg=90.0))
    row = sky.evidence.sum(axis=0)
    centres = sky.bin_centres()
    assert row.sum() == pytest.approx(12.0)
    on = centres[row > 1e-9]
    # 15..30 deg at the horizon; a little wider up in the pitched-up top row.
    assert on.min() > 104 and on.max() < 125


def test_spans_across_north_are_split_exactly():
    sky = make_map()
    s = np.zeros((4, 4))
    s[0, 1] = 8.0  # -15..0 deg relative
    sky.add_with_pose(obs(0.0, s), Pose(0.0, heading_deg=5.0))  # -> 350..5 deg
    row = sky.evidence.sum(axis=0)
    assert row.sum() == pytest.approx(8.0)
    assert row[0] > 0 and row[-1] > 0


def test_decay_halves_evidence_after_one_half_life():
    sky = make_map(half_life_s=60.0)
    s = np.zeros((4, 4))
    s[0, 0] = 10.0
    sky.add_with_pose(obs(0.0, s), Pose(0.0, 0.0))
    before = sky.evidence.sum()
    sky.advance(60.0)
    assert sky.evidence.sum() == pytest.approx(before / 2)


def test_new_sightings_replace_old_evidence_in_view():
    sky = make_map()
    s = np.zeros((4, 4))
    s[1, 1] = 10.0
    sky.add_with_pose(obs(0.0, s), Pose(0.0, 0.0))
    sky.add_with_pose(obs(0.1), Pose(0.1, 0.0))  # same view, cloud gone
    assert sky.evidence.sum() == pytest.approx(0.0, abs=1e-9)


def test_snapshot_is_json_serialisable():
    import json
    sky = make_map()
    sky.add_with_pose(obs(0.0, np.full((4, 4), 3.0)), Pose(0.0, 0.0))
    snap = json.loads(json.dumps(sky.snapshot()))
    assert len(snap["evidence"]) == sky.n_el and len(snap["evidence"][0]) == 72


def test_distance_from_elevation_and_fallback():
    s = RankingSettings(cloud_base_agl_m=1100.0)
    d, known = estimate_distance(45.0, 100.0, s)
    assert known and d == pytest.approx(1000.0)
    d, known = estimate_distance(1.0, 100.0, s)
    assert not known and d == s.fallback_distance_m
    assert not estimate_distance(30.0, 1200.0, s)[1]


def test_glide_range_uses_the_papers_glide_ratio():
    s = RankingSettings(safety_margin=1.0)
    assert glide_range_m(185.0, s) == pytest.approx(85 * 13.6 / 0.367)
    assert glide_range_m(90.0, s) == 0.0


def _sky_with(clouds):
    """clouds: list of (heading of the aircraft, row, col, score)."""
    sky = make_map()
    for i, (heading, row, col, score) in enumerate(clouds):
        s = np.zeros((4, 4))
        s[row, col] = score
        sky.add_with_pose(obs(float(i), s), Pose(float(i), heading))
    return sky


def test_an_unreachable_strong_cloud_loses_to_a_reachable_weaker_one():
    # Strong cloud low on the horizon (row 2, far), weaker one high (row 0, near).
    sky = _sky_with([(0.0, 2, 1, 40.0), (180.0, 0, 1, 12.0)])
    s = RankingSettings(cloud_base_agl_m=1000.0)
    cands = rank(sky, AircraftState(alt_m=300.0), s)
    strong = max(cands, key=lambda c: c.evidence)
    assert not strong.reachable and strong.reason.startswith("not reachable") and "0% chance" in strong.reason
    best = cands[0]
    assert best.reachable and 170 <= best.bearing_deg <= 180
    # The words say what the numbers are, whichever detector made the evidence (the floor is its unit).
    assert f"({best.evidence / s.min_evidence:.1f}x the floor)" in best.reason
    assert "primitive" not in best.reason
    assert best.evidence < strong.evidence


def test_hysteresis_holds_against_noise_and_switches_on_a_clear_winner():
    rng = np.random.default_rng(0)
    s = RankingSettings(cloud_base_agl_m=1000.0, hysteresis_margin=0.3)
    ranker = Ranker(s)
    target_bearings = []
    for i in range(40):
        a, b = 20 + rng.normal(0, 1.5), 20 + rng.normal(0, 1.5)
        sky = _sky_with([(0.0, 0, 1, a), (120.0, 0, 1, b)])
        best, _ = ranker.update(sky, AircraftState(alt_m=400.0))
        target_bearings.append(best.bearing_deg)
    assert ranker.switches == 1
    sky = _sky_with([(0.0, 0, 1, 20.0), (120.0, 0, 1, 60.0)])
    best, _ = ranker.update(sky, AircraftState(alt_m=400.0))
    assert 100 < best.bearing_deg < 120 and ranker.switches == 2


def test_destination_bias_prefers_clouds_on_the_way():
    sky = _sky_with([(0.0, 0, 1, 20.0), (180.0, 0, 1, 20.0)])
    s = RankingSettings(cloud_base_agl_m=1000.0)
    best = rank(sky, AircraftState(alt_m=400.0, destination_bearing_deg=180.0), s)[0]
    assert 160 < best.bearing_deg < 180


def test_snapshot_of_an_empty_map_warns_nothing():
    import warnings
    from soarguide.camera import CameraModel
    from soarguide.settings import CameraSettings, SkyMapSettings
    from soarguide.skymap import SkyMap
    sky = SkyMap(SkyMapSettings(), CameraModel(CameraSettings()))
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # a RuntimeWarning would fail here
        snap = sky.snapshot()
    assert snap["t"] is None and all(a == -1.0 for row in snap["age_s"] for a in row)


def test_a_frame_forgets_only_the_elevations_it_saw():
    """A cloud seen at 31-40 deg (nose up) is not wiped by a level frame whose top row ends at 30 deg."""
    sky = make_map()
    s = np.zeros((4, 4))
    s[0, 1] = 10.0
    sky.add_with_pose(obs(0.0, s), Pose(0.0, 0.0, pitch_deg=10.0))
    before = sky.evidence.sum()
    assert before == pytest.approx(10.0)
    assert sky.evidence[4].sum() > 0 and sky.evidence[3].sum() > 0   # split between 20-35 and 35-90
    sky.add_with_pose(obs(0.1), Pose(0.1, 0.0, pitch_deg=0.0))      # level: the top row spans 21-30 deg
    assert sky.evidence.sum() == pytest.approx(before, rel=2e-3)   # edge columns reach a little higher
    sky.add_with_pose(obs(0.2), Pose(0.2, 0.0, pitch_deg=10.0))     # the same view again, cloud gone
    assert sky.evidence.sum() == pytest.approx(0.0, abs=1e-9)


def test_a_quadrant_reaching_below_6_deg_fills_the_lowest_band():
    sky = make_map()
    s = np.zeros((4, 4))
    s[2, 1] = 10.0
    sky.add_with_pose(obs(0.0, s), Pose(0.0, 0.0))   # row 2 spans about 3-12 deg with the 12 deg mount
    assert sky.evidence[0].sum() > 0 and sky.evidence[1].sum() > 0
    assert sky.evidence.sum() == pytest.approx(10.0)
    assert np.isfinite(sky.last_seen[0]).any()


def test_a_cloud_seen_over_two_rows_is_placed_by_its_base():
    """The body in the row above must not pull the distance in: the lower row holds the base."""
    sky = make_map()
    s = np.zeros((4, 4))
    s[0, 1] = 12.0     # the cloud's body, 21-30 deg
    s[1, 1] = 10.0     # its base, 12-21 deg
    sky.add_with_pose(obs(0.0, s), Pose(0.0, 0.0, alt_m=250.0))
    st = RankingSettings(cloud_base_agl_m=1000.0)
    cands = rank(sky, AircraftState(alt_m=250.0), st)
    assert len(cands) == 1
    c = cands[0]
    assert c.elevation_deg < 20.0
    assert c.distance_m == pytest.approx(750.0 / np.tan(np.radians(c.elevation_deg)))


def test_reachability_is_the_chance_the_base_lies_within_the_glide_range():
    sky = make_map()
    s = np.zeros((4, 4))
    s[1, 1] = 10.0     # 12-21 deg: the base 1.95-3.5 km away for 750 m above the aircraft
    sky.add_with_pose(obs(0.0, s), Pose(0.0, 0.0, alt_m=250.0))
    probs = []
    for ratio in (10.0, 22.0, 40.0):   # glide ranges (250 - 100) x ratio x 0.8: 1.2, 2.6 and 4.8 km
        st = RankingSettings(cloud_base_agl_m=1000.0, glide_ratio=ratio, min_reach_probability=0.5)
        c = rank(sky, AircraftState(alt_m=250.0), st)[0]
        probs.append(c.reach_probability)
    assert probs[0] == 0.0 and 0.0 < probs[1] < 1.0 and probs[2] == 1.0
    st = RankingSettings(cloud_base_agl_m=1000.0, glide_ratio=22.0, min_reach_probability=1.0)
    assert not rank(sky, AircraftState(alt_m=250.0), st)[0].reachable


def test_half_life_and_coverage_window_are_flight_seconds_in_an_accelerated_simulation():
    # At 20x, 9 wall seconds are 180 flight seconds: the evidence halves, and a bin seen 7 wall s ago (140
    # flight s) is out of the 120 s coverage window.
    fast = SkyMap(SkyMapSettings(), CameraModel(CameraSettings()), time_scale=20.0)
    real = make_map()
    for sky in (fast, real):
        sky.add_with_pose(obs(0.0, np.full((4, 4), 10.0)), Pose(0.0, 0.0))
    before = fast.evidence.sum()
    for sky in (fast, real):
        sky.advance(9.0)
    assert fast.evidence.sum() == pytest.approx(before / 2.0)
    assert real.evidence.sum() == pytest.approx(before * 0.5 ** (9.0 / 180.0))
    assert fast.coverage(7.0) == 0.0 and real.coverage(7.0) > 0.0


def _cells_one_band_at_a_time(overlap, band_edges, q_low, q_high, q_height, score, width, n_az, bin_deg):
    """The sky map's placement as it was written first, one elevation band at a time (the reference)."""
    n_el = len(band_edges) - 1
    bins = np.arange(overlap.shape[1]) % n_az
    out = [np.zeros((n_el, n_az)) for _ in range(6)]
    az_cover, obs_ev, seen_lo, seen_hi, ev_lo, ev_hi = out
    for b in range(n_el):
        part_lo, part_hi = np.maximum(q_low, band_edges[b]), np.minimum(q_high, band_edges[b + 1])
        m = part_hi > part_lo
        if not m.any():
            continue
        ov = overlap[m]
        ev_share = (part_hi[m] - part_lo[m]) / q_height[m]
        cov = np.bincount(bins, weights=ov.sum(0), minlength=n_az) / bin_deg
        az_cover[b] = cov
        obs_ev[b] = np.bincount(bins, weights=(ov * (score[m] * ev_share / width[m])[:, None]).sum(0), minlength=n_az)
        qi, bi = np.nonzero(ov > 0)
        lo_u, hi_u = np.full(n_az, np.inf), np.full(n_az, -np.inf)
        np.minimum.at(lo_u, bins[bi], part_lo[m][qi])
        np.maximum.at(hi_u, bins[bi], part_hi[m][qi])
        seen_lo[b], seen_hi[b] = np.where(cov > 0, lo_u, 0.0), np.where(cov > 0, hi_u, 0.0)
        wq = ov * (score[m] * ev_share)[:, None]
        wsum = np.bincount(bins, weights=wq.sum(0), minlength=n_az)
        with np.errstate(invalid="ignore", divide="ignore"):
            for dst, part, seen in ((ev_lo, part_lo[m], seen_lo), (ev_hi, part_hi[m], seen_hi)):
                acc = np.bincount(bins, weights=(wq * part[:, None]).sum(0), minlength=n_az)
                dst[b] = np.where(wsum > 0, acc / wsum, seen[b])
    return tuple(out)


def test_all_bands_at_once_places_exactly_what_one_band_at_a_time_did():
    """The placement runs over every band in one pass (a speed-up for the companion computer and the Monte
    Carlo): bit for bit the numbers of the band-by-band loop, on frames at any attitude."""
    from soarguide.skymap import _frame_cells
    s = Settings()
    sky = SkyMap(s.skymap, CameraModel(s.camera))
    rng = np.random.default_rng(5)
    for _ in range(60):
        ang = sky._angles(4, 4, float(rng.uniform(-20, 40)), float(rng.uniform(-50, 50)))
        sel = rng.random(16) < 0.8
        heading = float(rng.uniform(0, 360))
        left, right = ang.left.ravel()[sel] + heading, ang.right.ravel()[sel] + heading
        lo, hi = np.minimum(left, right), np.maximum(left, right)
        q_low, q_high = ang.elevation_low.ravel()[sel], ang.elevation_high.ravel()[sel]
        score = np.where(rng.random(sel.sum()) < 0.3, 0.0, rng.gamma(1.0, 4.0, sel.sum()))
        edges = np.arange(-sky.n_az, 2 * sky.n_az + 1) * sky.bin_deg
        base = np.floor(lo.min() / 360.0) * 360.0
        overlap = np.clip(np.minimum((hi - base)[:, None], edges[None, 1:]) -
                          np.maximum((lo - base)[:, None], edges[None, :-1]), 0, None)
        args = (overlap, sky.band_edges, q_low, q_high, np.maximum(q_high - q_low, 1e-9), score,
                np.maximum(hi - lo, 1e-9), sky.n_az, sky.bin_deg)
        for got, want in zip(_frame_cells(*args), _cells_one_band_at_a_time(*args)):
            assert np.array_equal(got, want)
