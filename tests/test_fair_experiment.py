"""Issue #26's fair flight experiment: the operator's envelope, a motor glider, the cloud oracle, the weather
drawn from the day alone, and the physics choices that decide the answer (each both ways)."""

import math

import numpy as np
import pytest

from soarguide.experiments.day import Day, load_day, random_day
from soarguide.experiments.guided_flight import fly_day
from soarguide.experiments.montecarlo import detector_distribution, run_monte_carlo, summarise
from soarguide.settings import ConfigError, load_settings
from soarguide.sim.air import Atmosphere, Columns
from soarguide.sim.airframe import POLARS
from soarguide.sim.glider import Demand, GliderPhysics, GliderState
from soarguide.sim.world import World


def _sky(day: Day) -> dict:
    a = day.atmosphere
    c = a.columns
    return {"zi": a.zi_m, "wstar": a.wstar_mps, "wind": (a.wind_n_mps, a.wind_e_mps),
            **{k: getattr(c, k) for k in c.__dataclass_fields__}}


def test_the_same_seed_gives_the_same_sky_for_every_envelope():
    """The sky (density, columns, clouds) is the day's alone: a high envelope, a motor or another camera
    mounting draws exactly the same columns from the same seed."""
    base = load_day("cumulus-day")
    others = [load_day("cumulus-day", ["envelope.release_m=1200", "envelope.alt_min_m=800",
                                       "envelope.alt_max_m=1400"]),
              load_day("cumulus-day", ["envelope.motor=true", "envelope.camera_pitch_deg=30"])]
    a = _sky(random_day(base, np.random.default_rng(7)))
    for sc in others:
        b = _sky(random_day(sc, np.random.default_rng(7)))
        assert a.keys() == b.keys()
        for k in a:
            assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k


def test_envelopes_are_scenario_fields_and_checked():
    high = load_day("cumulus-high")
    assert high.band == (1200.0, 800.0, 1400.0)
    assert load_day("cumulus-day").band == (250.0, 50.0, 350.0)       # ArduSoar's defaults (the preset)
    motor = load_day("motor-glider")
    assert motor.envelope.motor and motor.finish_north_m > motor.airframe.cruise_speed_mps * motor.max_flight_s
    with pytest.raises(ConfigError, match="SOAR_ALT_MIN < release"):
        load_day("cumulus-day", ["envelope.alt_min_m=300"])


def _column(north: float, east: float, *, cloudy: bool, wgain: float = 1.3, wind=(0.0, 0.0),
            lean: str = "plume") -> Columns:
    return Columns(np.array([north]), np.array([east]), np.array([-600.0]), np.array([4000.0]), np.array([0.9]),
                   np.array([0.05 if cloudy else np.inf]), np.array([wgain]), np.array([1.0]), np.array([800.0]))


def _day(cols: list[Columns], zi: float = 1500.0, wind=(0.0, 0.0), lean: str = "plume") -> Day:
    joined = Columns(*(np.concatenate([getattr(c, k) for c in cols]) for k in Columns.__dataclass_fields__))
    return Day(Atmosphere(zi, 2.5, wind[0], wind[1], joined, lean=lean), zi, 1.0, 0.0, 0.0)


def test_the_cloud_oracle_knows_only_the_clouded_columns():
    """A strong blue column beside the track and nothing else: the all-columns oracle flies to it, the cloud
    oracle (the camera's ceiling) cannot know of it; give the column a cloud and the cloud oracle takes it."""
    sc = load_day("cumulus-day", ["max_flight_s=900"])
    st = load_settings(None, [])
    dist = detector_distribution(sc, st)
    blue = _day([_column(700.0, 600.0, cloudy=False)])
    assert fly_day(sc, st, blue, "oracle", dist, 1).thermals >= 1
    assert fly_day(sc, st, blue, "cloud-oracle", dist, 1).thermals == 0
    clouded = _day([_column(700.0, 600.0, cloudy=True)])
    assert fly_day(sc, st, clouded, "cloud-oracle", dist, 1).thermals >= 1


def test_the_lean_is_a_choice_between_a_fixed_plume_and_a_drifting_thermal():
    """plume (ArduPilot SITL): the core leans downwind with height from a fixed trigger, so the lift at 300 m is
    far upwind of the cloud; drift: the column drifts with the wind and its lift is under its cloud."""
    for lean, offset_far in (("plume", True), ("drift", False)):
        a = _day([_column(0.0, 0.0, cloudy=True)], wind=(0.0, 4.0), lean=lean).atmosphere
        t = 300.0
        cn, ce, *_ = a.clouds(t)
        lift_n, lift_e, _ = a.lifting_cores(t, 300.0, (float(cn[0]), float(ce[0])), 20000.0)
        gap = math.hypot(float(cn[0] - lift_n[0]), float(ce[0] - lift_e[0]))
        assert (gap > 500.0) == offset_far, (lean, gap)
        if lean == "drift":
            assert float(ce[0]) == pytest.approx(4.0 * (t + 600.0))   # carried by the wind since its birth


def test_clouds_can_sit_on_the_strongest_columns():
    rand = random_day(load_day("cumulus-day"), np.random.default_rng(3)).atmosphere.columns
    strong = random_day(load_day("cumulus-day", ["columns.cloud_placement=strength"]),
                        np.random.default_rng(3)).atmosphere.columns
    for c in (rand, strong):
        assert np.isfinite(c.cloud_on_share).mean() == pytest.approx(np.isfinite(rand.cloud_on_share).mean(), abs=0.02)
    clouded = np.isfinite(strong.cloud_on_share)
    assert strong.wgain[clouded].min() >= strong.wgain[~clouded].max()
    r_clouded = np.isfinite(rand.cloud_on_share)
    assert abs(rand.wgain[r_clouded].mean() - rand.wgain[~r_clouded].mean()) < 0.02   # independent of strength


def test_the_camera_pitches_with_the_body_not_the_flight_path():
    """The body's pitch is the glide path plus the wing's angle of attack (the polar's lift at that speed)."""
    polar = POLARS["radian-pro-rss2018"]
    s = GliderState(alt_m=500.0, speed_mps=9.0, heading_deg=0.0)
    phys = GliderPhysics(World((0.0, 10000.0), 1000.0), 0.0, 0.0, s, polar=polar)
    phys.step(1.0, Demand(heading_deg=0.0))
    path = math.degrees(math.atan2(-polar.sink_mps(9.0), 9.0))
    assert s.pitch_deg == pytest.approx(path + polar.angle_of_attack_deg(9.0), abs=0.05)
    assert 4.0 < polar.angle_of_attack_deg(9.0) < 7.0 and s.pitch_deg > path + 4.0   # about level, not -5.8 deg


def test_a_motor_glider_reports_its_motor_time():
    sc = load_day("motor-glider", ["max_flight_s=900"])
    st = load_settings(None, [])
    results = run_monte_carlo(sc, st, 2, 1, ("direct", "cloud-oracle"), workers=1)
    assert all(r.flight_time_s == 900.0 for r in results)            # the motor keeps it up: time is no figure
    summary = summarise(results, ("direct", "cloud-oracle"))
    assert summary["direct"]["motor_s_per_hour"] > 0
    assert {"thermals_per_hour", "thermal_climb_m_per_hour", "cloud_oracle_motor_saving_captured"} \
        <= set(summary["cloud-oracle"])


@pytest.mark.parametrize("lean", ["plume", "drift"])
def test_the_spatial_index_finds_exactly_the_columns_a_full_scan_finds(lean):
    """The flight model's nearby-column set comes from a spatial index (a speed-up): it must be the set the
    test over every column gives, or flight times would change."""
    from soarguide.sim import air
    sc = load_day("cumulus-day", [f"air.lean={lean}", "air.wind_min_mps=4"])
    atm = random_day(sc, np.random.default_rng(11)).atmosphere
    c = atm.columns
    rng = np.random.default_rng(0)
    for _ in range(40):
        n, e, t = rng.uniform(-3000, 13000), rng.uniform(-6000, 6000), rng.uniform(0, 3600)
        r = float(rng.choice([air.NEARBY_RADIUS_M, 3000.0]))
        atm._nearby_key.clear()
        got = atm._nearby(n, e, t, r)
        live = (c.born_s <= t + air.NEARBY_REFRESH_S) & (c.lift_end_s >= t)
        wind = math.hypot(atm.wind_n_mps, atm.wind_e_mps)
        if lean == "drift":
            pn, pe = atm.core_at(0.0, t)
            reach = r + air.NEARBY_MOVE_M + wind * air.NEARBY_REFRESH_S
        else:
            pn, pe = c.trigger_n, c.trigger_e
            reach = r + air.NEARBY_MOVE_M + wind * atm.zi_m / atm._rise
        want = np.nonzero(live & (np.hypot(pn - n, pe - e) < reach))[0]
        assert np.array_equal(got, want)


def test_each_divert_is_measured_against_where_the_lift_was():
    """The Monte Carlo records, per divert, the aim point's distance to its target's core at the aircraft's
    height and the closest pass (issue #27's measure); an aim on the core itself measures 0."""
    from soarguide.experiments.guided_flight import DivertTrace
    atm = _day([_column(2000.0, 0.0, cloudy=True)], wind=(0.0, 3.0)).atmosphere
    trace = DivertTrace(atm)
    cn, ce, _ = atm.lifting_cores(100.0, 600.0, (2000.0, 0.0), 5000.0)
    trace.divert(100.0, 600.0, float(cn[0]), float(ce[0]) + 250.0)      # 250 m off the core
    assert trace.aim_errors == [250.0]
    trace.step(110.0, float(cn[0]) + 30.0, float(ce[0]), 600.0)           # flew by 30 m from it
    trace.close()
    assert trace.passes == [30.0]
    blue = DivertTrace(_day([_column(2000.0, 0.0, cloudy=False)]).atmosphere)
    blue.divert(100.0, 600.0, 2000.0, 0.0)
    assert blue.no_lift == 1 and blue.aim_errors == []


def test_an_oracle_aims_where_a_drifting_core_will_be_on_arrival():
    """Under the drift lean a core moves with the wind while the aircraft flies to a ground-fixed point: the
    oracles lead it (aiming at its current place, a 1.2x ceiling instead of 1.45x on 30 cumulus days)."""
    from soarguide.experiments.guided_flight import Oracle, build_core
    sc = load_day("cumulus-day")
    day = _day([_column(1500.0, 500.0 - 4.0 * 600.0, cloudy=True)], wind=(0.0, 4.0), lean="drift")   # at 500 m east now
    polar = sc.airframe.polar_params()
    core = build_core(sc, day, polar)
    pick = Oracle(sc, day, polar, 0.7).choose(core)
    assert pick is not None
    now_n, now_e = day.atmosphere.core_of(0, core.s.alt_m, core.t)
    assert pick[1] == pytest.approx(now_n, abs=1.0) and pick[2] > now_e + 200.0    # downwind of where it is now


@pytest.mark.parametrize("lean", ["plume", "drift"])
def test_a_strategy_ranking_from_the_bins_flies_the_same_without_its_tracks(lean, monkeypatch):
    """The Monte Carlo does not feed the cloud tracker for a strategy that ranks from the sky map's bins (a
    speed-up): its flights must be exactly those it flies with the tracker fed, diverts included."""
    from soarguide.skymap import SkyMap
    sc = load_day("cumulus-day", [f"air.lean={lean}"])
    st = load_settings(None, [])
    dist = detector_distribution(sc, st)
    days = [random_day(sc, np.random.default_rng([3, k])) for k in range(3)]

    def flights():
        return [fly_day(sc, st, d, s, dist, k).to_dict() for k, d in enumerate(days)
                for s in ("heading-only", "ranked-grid")]

    unfed = flights()
    real = SkyMap.add_with_pose

    def fed(self, obs, pose):
        self.feed_tracks = True
        real(self, obs, pose)

    monkeypatch.setattr(SkyMap, "add_with_pose", fed)
    assert flights() == unfed
    assert sum(f["diversions"] for f in unfed) > 0


def test_a_flight_finds_the_air_as_it_is_whatever_flew_that_day_before_it():
    """Every strategy flies the same day's ``Atmosphere`` in turn, from the same start: the nearby-column cache
    of a flight that ended near the start, late in the day, must not stand for the next flight's early air."""
    live_then_dead = _column(100.0, 0.0, cloudy=True)          # lifts from before t = 0 to t = 3000
    shared = _day([live_then_dead]).atmosphere
    fresh = _day([live_then_dead]).atmosphere
    assert shared.vertical_wind_mps(100.0, 0.0, 500.0, 3500.0) <= 0.0     # the earlier flight's late air
    lift = fresh.vertical_wind_mps(100.0, 0.0, 500.0, 0.0)
    assert lift > 1.0
    assert shared.vertical_wind_mps(100.0, 0.0, 500.0, 0.0) == lift
    assert shared.nearest_core(100.0, 0.0, 500.0, 0.0) == fresh.nearest_core(100.0, 0.0, 500.0, 0.0)
