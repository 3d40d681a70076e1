"""The paper's flight simulation (Table 10), its strategies and scenario files (the Monte Carlo: test_soaring_day)."""

import json

import pytest

from soarguide.cli import main
from soarguide.settings import ConfigError, build
from soarguide.experiments.flight import fly
from soarguide.sim.scenario import Scenario, load_scenario

# (total flight time s, distance to F m) from Table 10.
TABLE_10 = {"paper-direct": (232, 6850), "paper-a": (1156, 250), "paper-b": (232, 7070), "paper-c": (1998, 0)}


def within_1pct(got, want, abs_floor=0.0):
    return abs(got - want) <= max(0.01 * abs(want), abs_floor)


@pytest.mark.parametrize("name", sorted(TABLE_10))
def test_table_10_is_reproduced_within_1_percent(name):
    r = fly(load_scenario(name))
    t, d = TABLE_10[name]
    assert within_1pct(r.total_flight_time_s, t)
    assert within_1pct(r.distance_to_finish_m, d, abs_floor=1.0)


def test_table_10_segments_of_situation_a():
    segs = fly(load_scenario("paper-a")).segments
    want = [(185, -0.367, 97.06, 1320, 149), (149, 0.293, 514.06, 0, 300), (300, -0.367, 544.93, 7411, 100)]
    assert len(segs) == 3
    for s, (a0, rate, dur, dist, a1) in zip(segs, want):
        assert within_1pct(s.start_alt_m, a0) and s.climb_rate_mps == pytest.approx(rate)
        assert within_1pct(s.duration_s, dur) and within_1pct(s.distance_m, dist, 1.0)
        assert within_1pct(s.end_alt_m, a1)


def test_table_10_situation_c_and_its_glide_on_figure():
    r = fly(load_scenario("paper-c"))
    assert r.reached_finish
    assert [s.name for s in r.segments][0] == "Rotation in S"
    assert within_1pct(r.segments[1].distance_m, 2500) and within_1pct(r.segments[2].end_alt_m, 800)
    assert within_1pct(r.segments[3].distance_m, 12100) and within_1pct(r.segments[3].end_alt_m, 473)
    assert within_1pct(r.glide_on_flight_time_s, 3015)
    assert within_1pct(r.glide_on_extra_distance_m, 13830)


def test_simulate_json_shape(capsys):
    assert main(["simulate", "--scenario", "paper-b", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"total_flight_time_s", "distance_to_finish_m", "segments"} <= set(out)
    assert set(out["segments"][0]) == {"name", "start_alt_m", "climb_rate_mps", "duration_s", "distance_m", "end_alt_m"}


def _constructed(strategy, thermals):
    return build(Scenario, {"name": "t", "strategy": strategy, "finish_east_m": 0.0, "finish_north_m": 10000.0,
                            "perception": "exact", "thermals": thermals})


def test_ranked_never_picks_an_unreachable_target():
    # A strong cloud dead ahead but 3200 m away (glide range with margin ~2500 m),
    # a weaker reachable one 1490 m away, 20 deg to the right.
    sc = _constructed("ranked", [{"east_m": 0.0, "north_m": 3200.0, "type": 2, "cloud_strength": 60.0},
                                 {"east_m": 500.0, "north_m": 1400.0, "type": 1, "cloud_strength": 15.0}])
    r = fly(sc)
    assert r.decisions[0]["heading_deg"] == pytest.approx(19.7, abs=0.5)  # the reachable one first
    assert r.thermals_entered >= 1  # ... and from its top the strong one becomes reachable
    assert all("beyond" not in d["reason"] for d in r.decisions)
    heading_only = fly(sc, "heading-only")
    assert heading_only.thermals_entered == 0  # the paper's idea chases the strong one and lands short
    assert r.total_flight_time_s > heading_only.total_flight_time_s


def test_scan_first_finds_a_thermal_behind():
    sc = _constructed("scan-first", [{"east_m": 0.0, "north_m": -1500.0, "type": 2}])
    assert fly(sc).thermals_entered == 1
    assert fly(sc, "ranked").thermals_entered == 0  # behind the camera: never seen


def test_the_paper_flights_are_not_a_monte_carlo(capsys):
    assert main(["simulate", "--scenario", "paper-c", "--monte-carlo", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a sky regime" in err[0] and "cumulus-day" in err[0]


@pytest.mark.parametrize("text, field", [
    ('strategy = "direct"\nfinish_east_m = 0\nfinish_north_m = 1\n', "name: missing required field"),
    ('name = "x"\nstrategy = "direct"\nfinish_north_m = 1\n', "finish_east_m: missing required field"),
    ('name = "x"\nstrategy = "direct"\nfinish_east_m = 0\nfinish_north_m = 1\n[glider]\nspeed_mps = -3\n',
     "glider.speed_mps: -3.0 is below the minimum"),
    ('name = "x"\nstrategy = "fly"\nfinish_east_m = 0\nfinish_north_m = 1\n', "strategy: 'fly' is not one of"),
    ('name = "x"\nstrategy = "direct"\nfinish_east_m = 0\nfinish_north_m = 1\n[[thermals]]\neast_m = 1\n',
     "thermals[0].north_m: missing required field"),
])
def test_bad_scenario_files_name_the_field(tmp_path, text, field):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_scenario(str(p))
    assert field in str(info.value)


def test_unknown_scenario_lists_the_known_ones(capsys):
    assert main(["simulate", "--scenario", "nope"]) == 2
    assert "paper-a" in capsys.readouterr().err


def test_simulate_writes_plan_and_altitude_plots(tmp_path, capsys):
    assert main(["simulate", "--scenario", "paper-a", "--out", str(tmp_path)]) == 0
    for name in ("plan.png", "altitude.png"):
        assert (tmp_path / name).stat().st_size > 5000
    assert "250 m short of F" in capsys.readouterr().out


def test_sim_glider_motor_climbs_from_the_floor_to_the_cutoff():
    """sim-vehicle's ArduPlane: below SOAR_ALT_MIN the motor runs to SOAR_ALT_CUTOFF (ArduSoar's stage 2);
    without a motor the engine-off flight ends at the floor after the paper's glide."""
    import dataclasses
    from soarguide.sim.server import build_core
    sc = load_scenario("paper-direct")
    sc = dataclasses.replace(sc, glider=dataclasses.replace(sc.glider, motor=True))
    core = build_core(sc, "ardupilot")
    while core.t < 400:
        core.step(0.1)
    assert not core.flight_over and core.log.motor_runs == 1
    assert core.log.motor_s == pytest.approx(85 / 2.0, abs=1.5)   # 100 m -> 185 m at 2 m/s
    off = dataclasses.replace(sc, glider=dataclasses.replace(sc.glider, motor=False))
    core2 = build_core(off, "ardupilot")
    while core2.t < 400:
        core2.step(0.1)
    assert core2.flight_over and core2.flight_over_t == pytest.approx(231.6, abs=0.5)


@pytest.mark.parametrize("command", ["fly-sim", "demo"])
@pytest.mark.parametrize("argv, message", [
    (["--duration", "-5"], "--duration must be a positive number"),
    (["--speedup", "0"], "--speedup must be between 0.1 and 200"),
    (["--world", "nope.toml"], "--world nope.toml: no such world file (worlds: "),
])
def test_closed_loop_commands_refuse_bad_arguments_up_front(capsys, command, argv, message):
    from soarguide.cli import main
    assert main([command, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_fly_sim_says_which_thermals_it_counts(capsys):
    """'thermals_entered: 0' after a PX4 flight that climbed read as 'no thermal': it counted ArduSoar's
    THERMAL entries only, which PX4 never makes.  Both counts now have their own name."""
    import json
    from soarguide.cli import main
    assert main(["fly-sim", "--duration", "60", "--speedup", "30", "--autopilot", "px4", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "thermals_entered" not in summary
    assert summary["ardusoar_thermals"] == 0 and isinstance(summary["guidance_thermals"], int)
