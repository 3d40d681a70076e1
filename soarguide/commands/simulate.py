"""``soarguide simulate``: the paper's flight simulation and the Monte Carlo comparison."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from soarguide.settings import ConfigError, Settings
from soarguide.simulation.flight import fly
from soarguide.simulation.montecarlo import markdown_table, run_monte_carlo, summarise
from soarguide.simulation.scenario import STRATEGIES, load_scenario
from soarguide.simulation.world import random_world, world_from_scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=None,
                        help="scenario name in config/scenarios (paper-direct, paper-a, paper-b, paper-c, "
                             "monte-carlo) or a TOML path")
    parser.add_argument("--strategy", choices=STRATEGIES, help="override the scenario's strategy")
    parser.add_argument("--monte-carlo", type=int, default=0, metavar="N", help="fly N random skies per strategy")
    parser.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    parser.add_argument("--scenario-set", dest="scenario_overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario field, e.g. --scenario-set true_positive_rate=0.9")
    parser.add_argument("--workers", type=int, default=0, help="processes for the Monte Carlo (default: all cores)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--track", action="store_true", help="include the trajectory in the JSON")
    parser.add_argument("--out", metavar="DIR", help="write plots (and the Monte Carlo table) here")


def run(args: argparse.Namespace, settings: Settings) -> int:
    name = args.scenario or ("monte-carlo" if args.monte_carlo else "paper-c")
    try:
        sc = load_scenario(name, args.scenario_overrides)
    except ConfigError as exc:
        print(f"soarguide: scenario error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    if args.monte_carlo:
        if args.monte_carlo < 1:
            print("soarguide: --monte-carlo must be at least 1", file=sys.stderr)
            return 2
        with tqdm(total=args.monte_carlo, unit="sky", desc="monte carlo", file=sys.stderr, leave=False,
                  dynamic_ncols=True) as bar:
            results = run_monte_carlo(sc, args.monte_carlo, args.seed, workers=args.workers or None,
                                      progress=bar.update)
        summary = summarise(results)
        table = markdown_table(summary, args.monte_carlo, args.seed)
        if args.json:
            print(json.dumps({"strategies": summary, "flights": args.monte_carlo, "seed": args.seed,
                              "scenario": sc.name}))
        else:
            print(table)
        if out:
            from soarguide.simulation.plots import plot_distribution, plot_flights
            (out / "monte_carlo.md").write_text(table + "\n")
            times = {s: np.array([r.flight_time_s for r in results if r.strategy == s]) for s in summary}
            plot_distribution(out, times)
            world = random_world(sc, np.random.default_rng(np.random.SeedSequence([args.seed, 0]).spawn(2)[0]))
            flights = [fly(sc, s, world) for s in STRATEGIES]
            plot_flights(out, world, flights, f"random sky 0 (seed {args.seed})")
        return 0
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
        from soarguide.simulation.plots import plot_flights
        world = world_from_scenario(sc)
        plot_flights(out, world, [fly(sc, s, world) for s in dict.fromkeys([result.strategy, "direct"])], sc.name)
    return 0
