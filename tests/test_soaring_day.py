"""The soaring-day Monte Carlo: Allen's air, the polar, the simulated detector, one policy, and the runner."""

import json
import math

import numpy as np
import pytest

from soarguide.cli import main
from soarguide.evaluation import score_distribution as sd
from soarguide.guidance import GuidanceMachine
from soarguide.settings import ConfigError, load_settings
from soarguide.sim.airframe import POLARS
from soarguide.sim.air import Atmosphere, Columns, environment_sink_mps, mean_radius_m, updraft_mps
from soarguide.experiments.day import Day, cloud_share, column_density_per_km2, load_day, random_day
from soarguide.experiments.detector_model import SimulatedDetector
from soarguide.experiments.guided_flight import fly_day
from soarguide.experiments.montecarlo import detector_distribution, run_monte_carlo, summarise

SHORT = ["max_flight_s=900"]


def test_allen_check_case_is_reproduced():
    """Allen 2006 Sec. VI: w* 2.56 m/s, zi 1401 m, z 280 m -> r2 79.4 m; centre w 2.74/2.43/1.67/0.65 m/s at
    z/zi 0.2/0.4/0.6/0.8; N = 5 per km^2 gives an environment sink of about -0.128 m/s."""
    assert float(mean_radius_m(280.0, 1401.0)) == pytest.approx(79.4, abs=0.05)
    centre = [float(updraft_mps(0.0, f * 1401.0, 1401.0, 2.56)) for f in (0.2, 0.4, 0.6, 0.8)]
    assert centre == pytest.approx([2.74, 2.43, 1.67, 0.65], abs=0.01)
    assert environment_sink_mps(280.0, 1401.0, 2.56, 5.0) == pytest.approx(-0.128, abs=0.002)
    # The point and array forms are the same equations.
    rng = np.random.default_rng(0)
    r, z = rng.uniform(0.0, 400.0, 2000), rng.uniform(1.0, 2200.0, 2000)
    wg, rg, env = rng.uniform(0.0, 1.5, 2000), rng.uniform(0.5, 1.5, 2000), -rng.uniform(0.0, 0.2)
    array_form = updraft_mps(r, z, 1500.0, 2.3, wg, rg, env)
    point_form = [updraft_mps(float(a), float(b), 1500.0, 2.3, float(c), float(d), env)
                  for a, b, c, d in zip(r, z, wg, rg)]
    assert np.allclose(array_form, point_form, rtol=0.0, atol=1e-12)


def test_the_polar_is_ardusoars_sink_formula():
    """The reference sheet's figures, from AP_Soaring's Variometer::calculate_aircraft_sinkrate."""
    d = POLARS["ardusoar-default"]
    assert [round(d.sink_mps(v), 2) for v in (8, 10, 12, 15)] == [0.64, 1.13, 1.89, 3.61]
    assert [round(d.sink_mps(10, b), 2) for b in (30, 45)] == [1.16, 1.22]
    sitl = POLARS["sitl-soaring"]
    assert [round(sitl.sink_mps(10, b), 2) for b in (0, 30, 45)] == [1.02, 1.13, 1.37]
    assert d.sink_mps(2.0) == pytest.approx(d.sink_mps(d.min_speed_mps))   # the CLmax floor


def one_column(north, east, *, wgain=1.3, zi=1500.0, wstar=2.5, wind=(0.0, 0.0), cloudy=True, born=-600.0,
               life=4000.0):
    cols = Columns(np.array([north]), np.array([east]), np.array([born]), np.array([life]), np.array([0.9]),
                   np.array([0.05 if cloudy else np.inf]), np.array([wgain]), np.array([1.0]), np.array([800.0]))
    return Atmosphere(zi, wstar, wind[0], wind[1], cols)


def test_columns_lean_downwind_and_lift_only_while_alive():
    a = one_column(0.0, 0.0, wind=(0.0, 3.0), born=0.0, life=1000.0)
    (n0, e0), (n1, e1) = [(float(v[0]) for v in a.core_at(z)) for z in (0.0, 1000.0)]
    assert n1 == pytest.approx(n0) and e1 - e0 == pytest.approx(3.0 * 1000.0 / (2.5 * 1.3))   # wind x z / rise
    assert a.vertical_wind_mps(0.0, 0.0, 200.0, -10.0) == pytest.approx(0.0)        # not born yet
    assert a.vertical_wind_mps(0.0, 0.0 + 3.0 * 200 / 3.25, 200.0, 300.0) > 1.5      # alive, at its core
    assert a.vertical_wind_mps(0.0, 3.0 * 200 / 3.25, 200.0, 950.0) == pytest.approx(0.0)   # lift over (0.9 x life)
    # The passive cloud drifts with the wind once the lift has stopped.
    n_live, e_live, *_ = a.clouds(800.0)
    n_dead, e_dead, _, active, _ = a.clouds(980.0)
    assert not active[0] and e_dead[0] - e_live[0] == pytest.approx(3.0 * (980.0 - 900.0))


def test_random_days_are_reproducible_and_follow_the_regime():
    sc = load_day("cumulus-day")
    a, b = (random_day(sc, np.random.default_rng(5)) for _ in range(2))
    assert np.array_equal(a.atmosphere.columns.trigger_n, b.atmosphere.columns.trigger_n)
    assert sc.air.cloud_base_min_m <= a.atmosphere.zi_m <= sc.air.cloud_base_max_m
    blue = random_day(load_day("blue-thermals"), np.random.default_rng(5))
    assert len(blue.atmosphere.clouds(0.0)[0]) == 0 and len(blue.atmosphere.columns) > 0
    # The cloud cover a random day shows is near the regime's (the share of columns with a cloud follows it).
    c = sc.columns
    density = column_density_per_km2(c, a.atmosphere.zi_m, 150.0)
    assert 0.0 < cloud_share(c, density) < 1.0
    _, _, size, _, _ = a.atmosphere.clouds(0.0)
    area_km2 = (10.0 + 2 * sc.margin_m / 1000.0) * (2 * sc.margin_m / 1000.0)
    cover = float(np.sum(np.pi * (size / 2000.0) ** 2)) / area_km2
    assert 0.5 * c.cumulus_cover < cover < 1.5 * c.cumulus_cover


def degenerate_distribution(pos=20.0, neg=0.0):
    return {"format": sd.FORMAT, "cumuliform": {"quantiles": [pos, pos]}, "other": {"quantiles": [neg, neg]},
            "frame_to_frame_rank_correlation": 0.8}


def test_the_simulated_camera_sees_what_its_pitch_allows():
    """A cloud base at 30 deg elevation is in the top row of a camera pitched 12 deg up, and in a lower row of
    one pitched 30 deg up."""
    a = one_column(1500.0, 0.0, zi=250.0 + 1500.0 * math.tan(math.radians(30.0)), born=-3000.0, life=3500.0)
    assert a.clouds(0.0)[2][0] > 0.9 * 800.0          # grown to nearly its full size
    rows = {}
    for pitch in (12.0, 30.0):
        st = load_settings(None, [f"camera.mount_pitch_deg={pitch}"])
        det = SimulatedDetector(st, degenerate_distribution(), np.random.default_rng(0), 1)
        ev, truth = det.frame(a, 0.0, 0.0, 0.0, 250.0, 0.0, 0.0, 0.0)
        assert set(np.unique(ev[det.analysed])) <= {0.0, 20.0}
        assert np.array_equal(ev > 0, truth & det.analysed)
        rows[pitch] = sorted({int(r) for r in np.nonzero(truth)[0]})
    assert rows[12.0] == [0]
    assert max(rows[30.0]) >= 2 and 1 in rows[30.0]     # the frame moved up: the cloud fills lower rows
    # Behind the camera: nothing.
    st = load_settings(None, [])
    det = SimulatedDetector(st, degenerate_distribution(), np.random.default_rng(0), 1)
    assert not det.frame(a, 0.0, 0.0, 0.0, 250.0, 180.0, 0.0, 0.0)[1].any()


def test_simulated_scores_follow_the_measured_distribution():
    """With a fresh look per frame, the share of tiles above the threshold is the measured one."""
    dist = detector_distribution(load_day("cumulus-day"), load_settings(None, []))
    det = SimulatedDetector(load_settings(None, []), dist, np.random.default_rng(1), 1)
    det.rho = 0.0
    draws = det._draw(det.q_neg, np.zeros(20000))
    assert np.mean(draws > dist["threshold_evidence"]) == pytest.approx(dist["other"]["above_threshold"], abs=0.01)
    draws = det._draw(det.q_pos, np.zeros(20000))
    assert np.mean(draws > dist["threshold_evidence"]) == pytest.approx(dist["cumuliform"]["above_threshold"],
                                                                         abs=0.01)


def constructed_day(atmosphere):
    return Day(atmosphere, forecast_cloud_base_m=atmosphere.zi_m, sink_factor=1.0, wind_from_deg=0.0, wind_mps=0.0)


def test_ardusoar_alone_takes_a_thermal_on_its_track_and_the_oracle_one_beside_it():
    sc = load_day("cumulus-day", SHORT)
    st = load_settings(None, [])
    dist = detector_distribution(sc, st)
    on_track = constructed_day(one_column(800.0, 0.0))
    assert fly_day(sc, st, on_track, "direct", dist, 1).thermals >= 1
    beside = constructed_day(one_column(700.0, 600.0))
    direct = fly_day(sc, st, beside, "direct", dist, 1)
    oracle = fly_day(sc, st, beside, "oracle", dist, 1)
    assert direct.thermals == 0 and oracle.thermals >= 1
    assert oracle.flight_time_s > direct.flight_time_s + 100
    assert oracle.max_alt_m > 300.0


def test_the_monte_carlo_flies_the_apps_own_guidance(monkeypatch):
    """One policy: the ranked flight calls GuidanceMachine.tick, and switching guidance off in the settings
    makes it fly exactly like direct."""
    sc = load_day("cumulus-day", SHORT)
    dist = detector_distribution(sc, load_settings(None, []))
    day = constructed_day(one_column(985.0, 174.0, zi=900.0))      # 1 km ahead, 10 deg right, base 33 deg up
    calls = []
    real = GuidanceMachine.tick
    monkeypatch.setattr(GuidanceMachine, "tick", lambda self, x: calls.append(x.t) or real(self, x))
    # The scenario names the camera's mounting (its envelope), not the configured [camera].
    sc30 = load_day("cumulus-day", [*SHORT, "envelope.camera_pitch_deg=30"])
    on = fly_day(sc30, load_settings(None, []), day, "ranked", dist, 3)
    assert len(calls) > 10
    off = fly_day(sc30, load_settings(None, ["guidance.enabled=false"]), day, "ranked", dist, 3)
    direct = fly_day(sc, load_settings(None, []), day, "direct", dist, 3)
    assert off.flight_time_s == direct.flight_time_s and off.diversions == 0
    assert on.diversions >= 1


def test_monte_carlo_is_reproducible_whatever_the_workers():
    sc = load_day("cumulus-day", SHORT)
    st = load_settings(None, [])
    strategies = ("direct", "ranked", "oracle")
    a = summarise(run_monte_carlo(sc, st, 8, 7, strategies, workers=1), strategies)
    b = summarise(run_monte_carlo(sc, st, 8, 7, strategies, workers=2), strategies)
    c = summarise(run_monte_carlo(sc, st, 8, 8, strategies, workers=1), strategies)
    assert a == b and a != c
    assert a["direct"]["mean_gain_over_direct_s"] == 0.0
    assert a["oracle"]["oracle_gain_captured"] in (1.0, None)


def test_monte_carlo_json_keeps_its_shape(capsys):
    assert main(["simulate", "--monte-carlo", "3", "--seed", "2", "--scenario", "sparse-cumulus", "--json",
                 "--workers", "1", "--scenario-set", "max_flight_s=600"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["flights"] == 3 and out["seed"] == 2 and out["scenario"] == "sparse-cumulus"
    assert set(out["strategies"]) == {"direct", "heading-only", "ranked-grid", "ranked", "scan-first", "cloud-oracle", "oracle"}
    keys = {"median_flight_time_s", "mean_flight_time_s", "p10_flight_time_s", "p90_flight_time_s",
            "thermal_share", "reached_finish_share", "mean_gain_over_direct_s", "oracle_gain_captured",
            "cloud_oracle_gain_captured", "motor_s_per_hour", "thermals_per_hour", "thermal_climb_m_per_hour",
            "saw_lifting_cloud_share"}
    for row in out["strategies"].values():
        assert keys <= set(row)


def test_monte_carlo_writes_its_plots(tmp_path, capsys):
    assert main(["simulate", "--monte-carlo", "2", "--strategies", "ranked", "--workers", "1", "--out", str(tmp_path),
                 "--scenario-set", "max_flight_s=400"]) == 0
    for name in ("flight_times.png", "flight_times_by_strategy.png"):
        assert (tmp_path / name).stat().st_size > 5000
    assert "| ranked |" in (tmp_path / "monte_carlo.md").read_text()


@pytest.mark.parametrize("text, message", [
    ("flights = 0\n", "flights must be a whole number"),
    ("bogus = 1\n", "unknown key bogus"),
    ("[grid]\nrelease = ['high']\n", "'high' is not one of"),
    ("[grid]\ncolour = [1]\n", "grid.colour: unknown"),
    ("strategies = ['fly']\n", "strategies must be a list"),
    ("[grid]\nlean = ['tilted']\n", "'tilted' is not one of"),
    ("[grid]\ncamera_hfov_deg = [200]\n", "not a field of view"),
])
def test_bad_sweep_files_are_one_line_and_exit_2(tmp_path, capsys, text, message):
    p = tmp_path / "sweep.toml"
    p.write_text(text)
    assert main(["simulate", "--sweep", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_a_sweep_runs_every_cell(tmp_path, capsys):
    p = tmp_path / "sweep.toml"
    p.write_text("flights = 2\nseed = 4\nstrategies = ['ranked']\n[grid]\ncamera_pitch_deg = [12.0, 30.0]\n"
                 "release = ['ardusoar', 'paper']\nlean = ['drift']\n")
    assert main(["simulate", "--sweep", str(p), "--workers", "1", "--json", "--out", str(tmp_path),
                 "--scenario-set", "max_flight_s=400"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    cells = {(r["camera_pitch_deg"], r["release"]) for r in rows}
    assert cells == {(12.0, "ardusoar"), (12.0, "paper"), (30.0, "ardusoar"), (30.0, "paper")}
    assert {r["strategy"] for r in rows} == {"direct", "ranked"}
    assert {r["lean"] for r in rows} == {"drift"} and {r["camera_hfov_deg"] for r in rows} == {60.0}
    assert (tmp_path / "sweep.csv").read_text().count("\n") == len(rows) + 1


def test_flights_run_on_a_dask_cluster_with_the_same_results():
    distributed = pytest.importorskip("distributed")
    sc = load_day("cumulus-day", SHORT)
    st = load_settings(None, [])
    strategies = ("direct", "ranked")
    local = summarise(run_monte_carlo(sc, st, 4, 11, strategies, workers=1), strategies)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = summarise(run_monte_carlo(sc, st, 4, 11, strategies, scheduler=cluster.scheduler_address),
                           strategies)
    assert remote == local


def test_an_unreachable_scheduler_is_one_line(capsys):
    pytest.importorskip("distributed")
    assert main(["simulate", "--monte-carlo", "2", "--scheduler", "tcp://127.0.0.1:9", "--scenario-set",
                 "max_flight_s=300"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot reach the Dask scheduler" in err[0]


def test_a_missing_score_distribution_names_the_fix():
    sc = load_day("cumulus-day", ["detector=nope"])
    with pytest.raises(ConfigError, match="soarguide eval DATASET --score-distributions"):
        detector_distribution(sc, load_settings(None, []))


def test_eval_writes_a_score_distribution_the_simulation_loads(tmp_path, capsys):
    from synthetic_dataset import make_tile_dataset
    root = make_tile_dataset(tmp_path / "ds", videos=2, frames_per_video=3)
    out = tmp_path / "dist.json"
    assert main(["eval", str(root), "--no-robustness", "--score-distributions", str(out)]) == 0
    d = sd.load(out)
    assert d["cumuliform"]["tiles"] > 0 and d["other"]["tiles"] > 0 and d["method"] == "tile_classifier"
    assert len(d["cumuliform"]["quantiles"]) == sd.QUANTILES
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": sd.FORMAT, "cumuliform": {"quantiles": [3, 1]}, "other": {}}))
    with pytest.raises(ValueError, match="ascending"):
        sd.load(bad)


def two_columns(bearings_deg, distance_m=2000.0, size_m=250.0, alt_m=250.0, base_elevation_deg=19.0):
    """Two grown clouds at one distance and the given bearings from north, seen from (0, 0, alt_m)."""
    b = np.radians(np.array(bearings_deg, dtype=np.float64))
    zi = alt_m + (distance_m + size_m / 2.0) * math.tan(math.radians(base_elevation_deg))
    cols = Columns(distance_m * np.cos(b), distance_m * np.sin(b), np.full(2, -3000.0), np.full(2, 3500.0),
                   np.full(2, 0.9), np.full(2, 0.05), np.full(2, 1.3), np.ones(2), np.full(2, size_m))
    return Atmosphere(zi, 2.5, 0.0, 0.0, cols)


def test_the_simulated_detector_measures_clouds_apart_as_the_pixels_would():
    """Two cumulus with clear sky between them are two measured clouds, each at its own bearing; two that
    touch in the image are one, between them, as the pixels of one blob would place it."""
    st = load_settings(None, [])
    det = SimulatedDetector(st, degenerate_distribution(), np.random.default_rng(0), 2)
    cam = det.camera
    a = two_columns([-10.0, 10.0])
    det.frame(a, 0.0, 0.0, 0.0, 250.0, 0.0, 0.0, 0.0)
    apart = sorted(det.last_clouds, key=lambda c: c.u_px)
    truth_u, _, _ = cam.project(np.array([-10.0, 10.0]), np.array([20.0, 20.0]), 0.0, 0.0)
    assert len(apart) == 2 and all(c.from_pixels and c.base_v_px is not None for c in apart)
    for c, u in zip(apart, truth_u):
        assert abs(c.u_px - u) < 4.0 * c.u_sigma_px
    det.frame(two_columns([-4.0, 4.0]), 0.0, 0.0, 0.0, 250.0, 0.0, 0.0, 0.0)
    (one,) = det.last_clouds
    assert abs(one.u_px - cam.width / 2.0) < 4.0 * one.u_sigma_px
