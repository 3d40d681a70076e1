"""Wall seconds from starting ``soarguide sim-vehicle`` to its "ready" line, N times: the figure behind
``closedloop.SIM_READY_TIMEOUT_S``.  Run it idle and with a CPU hog beside it (``yes > /dev/null &``).

    python benchmarks/bench_startup_sim.py [N]
"""

from __future__ import annotations

import statistics
import sys
import time

from soarguide.closedloop import DEFAULT_WORLD, start_sim_vehicle


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        sim = start_sim_vehicle(DEFAULT_WORLD, 10.0, 60.0)
        times.append(time.perf_counter() - t0)
        sim.stop()
    print(f"sim_vehicle_ready_s median={statistics.median(times):.2f} max={max(times):.2f} runs={n}")


if __name__ == "__main__":
    main()
