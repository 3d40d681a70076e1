"""Monte Carlo: how much longer does guidance keep a glider up on random skies?

Every flight draws one random sky and one set of the paper's speed/sink
spreads, then flies it once per strategy (paired comparison: all
strategies meet the same sky and the same aircraft).  Flights run in a
process pool across the machine's cores; results are reproducible for a
seed whatever the number of workers (each flight has its own seed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from soarguide.parallel import parallel_map
from soarguide.simulation.flight import fly
from soarguide.simulation.scenario import STRATEGIES, Scenario
from soarguide.simulation.world import random_world


@dataclass
class FlightOutcome:
    flight: int
    strategy: str
    flight_time_s: float
    reached_finish: bool
    distance_m: float
    thermals: int


def _run_flight(args: tuple[Scenario, int, int, tuple[str, ...]]) -> list[FlightOutcome]:
    sc, seed, index, strategies = args
    out = []
    world_seed, flight_seed = np.random.SeedSequence([seed, index]).spawn(2)
    world = random_world(sc, np.random.default_rng(world_seed))
    for strategy in strategies:
        r = fly(sc, strategy, world, np.random.default_rng(flight_seed), record_track=False)
        out.append(FlightOutcome(index, strategy, r.total_flight_time_s, r.reached_finish, r.distance_flown_m,
                                 r.thermals_entered))
    return out


def run_monte_carlo(sc: Scenario, flights: int, seed: int, strategies: tuple[str, ...] = STRATEGIES,
                    workers: int | None = None, progress: Callable[[int], None] | None = None) -> list[FlightOutcome]:
    jobs = [(sc, seed, i, strategies) for i in range(flights)]
    chunks = parallel_map(_run_flight, jobs, workers, progress, chunksize=8, min_jobs=16)
    return [outcome for chunk in chunks for outcome in chunk]


def summarise(results: list[FlightOutcome], strategies: tuple[str, ...] = STRATEGIES) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for s in strategies:
        rs = [r for r in results if r.strategy == s]
        if not rs:
            continue
        times = np.array([r.flight_time_s for r in rs])
        out[s] = {
            "mean_flight_time_s": round(float(times.mean()), 1),
            "median_flight_time_s": round(float(np.median(times)), 1),
            "p10_flight_time_s": round(float(np.percentile(times, 10)), 1),
            "p90_flight_time_s": round(float(np.percentile(times, 90)), 1),
            "reached_finish_share": round(float(np.mean([r.reached_finish for r in rs])), 3),
            "mean_distance_m": round(float(np.mean([r.distance_m for r in rs])), 1),
            "mean_thermals": round(float(np.mean([r.thermals for r in rs])), 2),
        }
    return out


def markdown_table(summary: dict[str, dict[str, Any]], flights: int, seed: int) -> str:
    lines = [f"Monte Carlo: {flights} random skies, seed {seed}", "",
             "| strategy | mean s | median s | p10 s | p90 s | reached F | mean distance m | thermals |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in summary.items():
        lines.append(f"| {name} | {s['mean_flight_time_s']:.0f} | {s['median_flight_time_s']:.0f} | "
                     f"{s['p10_flight_time_s']:.0f} | {s['p90_flight_time_s']:.0f} | "
                     f"{100 * s['reached_finish_share']:.1f} % | {s['mean_distance_m']:.0f} | {s['mean_thermals']:.2f} |")
    return "\n".join(lines)
