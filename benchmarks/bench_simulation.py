"""The soaring-day Monte Carlo's cost: flights per second per strategy, and guidance per decision.

    python benchmarks/bench_simulation.py [--scenario cumulus-day] [--days 20] [--seed 1] [--set KEY=VALUE]

One process, one core (BLAS threads set to 1).  Prints one line per strategy:

    strategy=... flights=... wall_s=... cpu_s=... ms_per_flight=... mean_flight_s=... ms_per_flight_minute=...

(``cpu_s`` is this process's CPU time over the same flights: on a shared machine it leaves out the time
other work took the core; ``ms_per_flight`` is wall time per flight)

and one line for the app's guidance code path during ranked flights, per decision: one frame's detections
placed in the sky map (SkyMap.add_with_pose) plus one GuidanceMachine tick with its ranking, each timed
around exactly that call (the simulated detector's drawing is not part of it):

    decision_p50_ms=... decision_p99_ms=... place_p50_ms=... tick_p50_ms=... decisions=...

and the projection of a 1000-day run of every strategy on this machine's cores:

    projected_1000_days_s=... projected_1000_days_from_cpu_s=... cores=...
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from soarguide.guidance import GuidanceMachine  # noqa: E402
from soarguide.settings import load_settings  # noqa: E402
from soarguide.experiments.day import STRATEGIES, load_day, random_day  # noqa: E402
from soarguide.skymap import SkyMap  # noqa: E402
from soarguide.experiments.guided_flight import fly_day  # noqa: E402
from soarguide.experiments.montecarlo import detector_distribution  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="cumulus-day")
    p.add_argument("--days", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    a = p.parse_args()
    sc = load_day(a.scenario)
    st = load_settings(None, a.overrides)
    dist = detector_distribution(sc, st)
    days = [random_day(sc, np.random.default_rng([a.seed, k])) for k in range(a.days)]
    per_flight: dict[str, float] = {}
    cpu_per_flight: dict[str, float] = {}
    for strategy in STRATEGIES:
        t0, c0 = time.perf_counter(), time.process_time()
        flown = [fly_day(sc, st, d, strategy, dist, k) for k, d in enumerate(days)]
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        cpu_per_flight[strategy] = cpu / len(days)
        mean_s = float(np.mean([f.flight_time_s for f in flown]))
        per_flight[strategy] = wall / len(days)
        print(f"strategy={strategy} flights={len(days)} wall_s={wall:.2f} cpu_s={cpu:.2f} "
              f"ms_per_flight={1000 * wall / len(days):.1f} "
              f"mean_flight_s={mean_s:.0f} ms_per_flight_minute={1000 * wall / len(days) / (mean_s / 60):.1f}")

    # The guidance code path, timed around the calls themselves during ranked flights.
    place_ms: list[float] = []
    tick_ms: list[float] = []
    real_place, real_tick = SkyMap.add_with_pose, GuidanceMachine.tick

    def place(self, *args, **kw):
        t = time.perf_counter()
        real_place(self, *args, **kw)
        place_ms.append(1000 * (time.perf_counter() - t))

    def tick(self, x):
        t = time.perf_counter()
        out = real_tick(self, x)
        tick_ms.append(1000 * (time.perf_counter() - t))
        return out

    SkyMap.add_with_pose, GuidanceMachine.tick = place, tick   # type: ignore[method-assign]
    try:
        for k, d in enumerate(days):
            fly_day(sc, st, d, "ranked", dist, k)
    finally:
        SkyMap.add_with_pose, GuidanceMachine.tick = real_place, real_tick   # type: ignore[method-assign]
    n = min(len(place_ms), len(tick_ms))
    decision = np.array(place_ms[:n]) + np.array(tick_ms[:n])
    print(f"decision_p50_ms={np.percentile(decision, 50):.3f} decision_p99_ms={np.percentile(decision, 99):.3f} "
          f"place_p50_ms={np.percentile(place_ms, 50):.3f} tick_p50_ms={np.percentile(tick_ms, 50):.3f} decisions={n}")
    cores = os.cpu_count() or 1
    print(f"projected_1000_days_s={1000 * sum(per_flight.values()) / cores:.0f} "
          f"projected_1000_days_from_cpu_s={1000 * sum(cpu_per_flight.values()) / cores:.0f} cores={cores}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
