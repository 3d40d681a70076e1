"""``soarguide simulate``: the paper's Table 10 flights, and the soaring-day Monte Carlo.

- ``--scenario paper-a`` (paper-b, paper-c, paper-direct): one flight of
  the paper's idealised section 6.2 model, checked against its Table 10;
- ``--monte-carlo N [--scenario cumulus-day]``: N random days of a sky
  regime, every strategy on each, flown by the firmware model with the
  app's own guidance (``soarguide.experiments.guided_flight``);
- ``--sweep FILE``: a grid of such runs in one table;
- ``--scheduler ADDRESS``: the flights run on a Dask cluster.

Exit codes: 0 done, 2 bad input (scenario, sweep file, scheduler), each
with one line naming the problem.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from soarguide.settings import ConfigError, Settings
from soarguide.experiments.day import STRATEGIES as DAY_STRATEGIES
from soarguide.experiments.day import is_day_scenario, load_day
from soarguide.experiments.flight import fly
from soarguide.experiments.montecarlo import markdown_table, run_monte_carlo, summarise
from soarguide.sim.scenario import STRATEGIES, load_scenario
from soarguide.sim.world import world_from_scenario

DEFAULT_DAY = "cumulus-day"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=None,
                        help="a sky regime for the Monte Carlo (blue-thermals, sparse-cumulus, cumulus-day, "
                             "dense-cumulus, overdeveloped) or a paper Table 10 flight (paper-direct, paper-a, "
                             "paper-b, paper-c), or a TOML path")
    parser.add_argument("--strategy", choices=STRATEGIES, help="paper flights: override the scenario's strategy")
    parser.add_argument("--strategies", default=None, metavar="A,B",
                        help=f"Monte Carlo: the strategies to fly (default all: {', '.join(DAY_STRATEGIES)})")
    parser.add_argument("--monte-carlo", type=int, default=0, metavar="N", help="fly N random days per strategy")
    parser.add_argument("--sweep", metavar="FILE", help="a grid of Monte Carlo runs (TOML, see "
                        "soarguide.experiments.sweep)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="run the flights on this Dask distributed scheduler "
                        "(e.g. tcp://10.0.0.5:8786); default: the local process pool")
    parser.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    parser.add_argument("--scenario-set", dest="scenario_overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario field, e.g. --scenario-set air.wind_max_mps=8")
    parser.add_argument("--workers", type=int, default=0, help="local processes (default: all cores)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--track", action="store_true", help="paper flights: include the trajectory in the JSON")
    parser.add_argument("--out", metavar="DIR", help="write plots and tables here")


def _fail(message: str) -> int:
    print(f"soarguide: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace, settings: Settings) -> int:
    out = Path(args.out) if args.out else None
    try:
        if args.sweep:
            return run_sweep_command(args, settings, out)
        name = args.scenario or DEFAULT_DAY
        if args.monte_carlo < 0:
            return _fail("--monte-carlo must be at least 1")
        if is_day_scenario(name):
            return run_days(args, settings, name, out)
        if args.monte_carlo:
            return _fail(f"scenario {name!r} is a paper Table 10 flight, not a sky regime: the Monte Carlo flies "
                         "soaring-day scenarios (blue-thermals, sparse-cumulus, cumulus-day, dense-cumulus, "
                         "overdeveloped)")
        sc = load_scenario(name, args.scenario_overrides)
    except ConfigError as exc:
        return _fail(f"scenario error: {exc}")
    if out:
        out.mkdir(parents=True, exist_ok=True)
    return run_paper_flight(args, sc, out)


def _strategies(args: argparse.Namespace) -> tuple[str, ...]:
    if not args.strategies:
        return DAY_STRATEGIES
    chosen = tuple(s.strip() for s in args.strategies.split(",") if s.strip())
    bad = [s for s in chosen if s not in DAY_STRATEGIES]
    if bad or not chosen:
        raise ConfigError(f"--strategies: {', '.join(bad) or 'none given'} (known: {', '.join(DAY_STRATEGIES)})")
    return chosen if "direct" in chosen else ("direct", *chosen)   # gains are over direct


def run_days(args: argparse.Namespace, settings: Settings, name: str, out: Path | None) -> int:
    sc = load_day(name, args.scenario_overrides)
    strategies = _strategies(args)
    flights = args.monte_carlo or 1
    with tqdm(total=flights, unit="day", desc="monte carlo", file=sys.stderr, leave=False, dynamic_ncols=True, disable=not sys.stderr.isatty()) as bar:
        results = run_monte_carlo(sc, settings, flights, args.seed, strategies, args.workers or None, bar.update,
                                  args.scheduler)
    summary = summarise(results, strategies)
    release, floor, ceiling = sc.band
    e = sc.envelope
    title = (f"Monte Carlo: {flights} random days of {sc.name}, seed {args.seed}; detector "
             f"{sc.detector or settings.detector.method}, camera pitch {e.camera_pitch_deg:.0f} deg, FOV "
             f"{e.camera_hfov_deg:.0f} deg, release {release:.0f} m, floor {floor:.0f} m, max {ceiling:.0f} m"
             f"{', motor' if e.motor else ''}, {sc.firmware}; lean {sc.air.lean}, clouds "
             f"{sc.columns.cloud_placement}")
    table = markdown_table(summary, title)
    if args.json:
        print(json.dumps({"strategies": summary, "flights": flights, "seed": args.seed, "scenario": sc.name,
                          "detector": sc.detector or settings.detector.method, "release": sc.release,
                          "envelope": {"release_m": release, "alt_min_m": floor, "alt_max_m": ceiling,
                                       "motor": e.motor, "motor_climb_mps": e.motor_climb_mps},
                          "camera_pitch_deg": e.camera_pitch_deg, "camera_hfov_deg": e.camera_hfov_deg,
                          "physics": {"lean": sc.air.lean, "cloud_placement": sc.columns.cloud_placement},
                          "firmware": sc.firmware}))
    else:
        print(table)
    if out:
        from soarguide.experiments.plots import plot_distribution, plot_strategy_boxes
        out.mkdir(parents=True, exist_ok=True)
        (out / "monte_carlo.md").write_text(table + "\n")
        (out / "flights.json").write_text(json.dumps([r.to_dict() for r in results]) + "\n")
        times = {s: np.array([r.flight_time_s for r in results if r.strategy == s]) for s in summary}
        plot_distribution(out, times)
        plot_strategy_boxes(out, times, title)
    return 0


def run_sweep_command(args: argparse.Namespace, settings: Settings, out: Path | None) -> int:
    from soarguide.experiments.sweep import load_sweep, run_sweep, sweep_table
    spec = load_sweep(args.sweep)
    total = spec.flights * len(spec.cells())
    with tqdm(total=total, unit="day", desc="sweep", file=sys.stderr, leave=False, dynamic_ncols=True, disable=not sys.stderr.isatty()) as bar:
        rows = run_sweep(spec, settings, args.scenario or DEFAULT_DAY, args.workers or None, args.scheduler,
                         bar.update, args.scenario_overrides)
    table = sweep_table(rows)
    if args.json:
        print(json.dumps({"rows": rows, "flights": spec.flights, "seed": spec.seed}))
    else:
        print(table)
    if out:
        import csv
        out.mkdir(parents=True, exist_ok=True)
        (out / "sweep.md").write_text(table + "\n")
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with open(out / "sweep.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, keys)
            w.writeheader()
            w.writerows(rows)
    return 0


def run_paper_flight(args: argparse.Namespace, sc, out: Path | None) -> int:
    result = fly(sc, args.strategy)
    payload = {"scenario": sc.name, **result.to_dict(with_track=args.track)}
    if args.json:
        print(json.dumps(payload))
    else:
        print(f"{sc.name} ({result.strategy}): {result.total_flight_time_s:.1f} s, "
              f"{'reached F' if result.reached_finish else f'{result.distance_to_finish_m:.0f} m short of F'}"
              + (f"; gliding on: {result.glide_on_flight_time_s:.0f} s" if result.reached_finish else ""))
        print("| segment | start alt m | climb m/s | duration s | distance m | end alt m |\n|---|---:|---:|---:|---:|---:|")
        for s in result.segments:
            print(f"| {s.name} | {s.start_alt_m:.0f} | {s.climb_rate_mps:.3f} | {s.duration_s:.2f} | "
                  f"{s.distance_m:.0f} | {s.end_alt_m:.0f} |")
    if out:
        from soarguide.experiments.plots import plot_flights
        world = world_from_scenario(sc)
        plot_flights(out, world, [fly(sc, s, world) for s in dict.fromkeys([result.strategy, "direct"])], sc.name)
    return 0
