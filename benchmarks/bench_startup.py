"""How long ``soarguide --help`` and ``soarguide --version`` take to start, wall clock, best and median of N.

    python benchmarks/bench_startup.py [N]

Prints one line per command: ``command=... best_s=... median_s=... runs=N``.  Run it with a CPU hog beside
it to see the busy-machine figure (the target: under 1 s).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    for argv in (["--help"], ["--version"], ["detect", "--help"]):
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "soarguide", *argv], capture_output=True, check=True)
            times.append(time.perf_counter() - t0)
        print(f"command={'_'.join(a.strip('-') for a in argv)} best_s={min(times):.3f} "
              f"median_s={statistics.median(times):.3f} runs={n}")


if __name__ == "__main__":
    main()
