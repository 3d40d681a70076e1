"""Time one sky-map update from a frame's quadrants plus a full re-ranking.

    python benchmarks/bench_skymap.py [--frames N]

Prints: update_p50_us=... rank_p50_us=... total_p50_us=... total_p99_us=... frames=...
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from soarguide.camera import CameraModel
from soarguide.pose import Pose
from soarguide.ranking import AircraftState, Ranker
from soarguide.settings import Settings
from soarguide.skymap import Observation, SkyMap


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=3000)
    args = p.parse_args()
    s = Settings()
    sky = SkyMap(s.skymap, CameraModel(s.camera))
    ranker = Ranker(s.ranking)
    rng = np.random.default_rng(0)
    analysed = np.array([[True] * 4] * 3 + [[False] * 4])
    upd, rnk = [], []
    for i in range(args.frames):
        t = i * 0.1
        score = rng.gamma(1.0, 4.0, (4, 4))
        pose = Pose(t, (i * 3.0) % 360, pitch_deg=rng.normal(2, 1), roll_deg=rng.normal(25, 3))
        t0 = time.perf_counter()
        sky.add_with_pose(Observation(t, score, analysed), pose)
        t1 = time.perf_counter()
        ranker.update(sky, AircraftState(alt_m=400.0, heading_deg=pose.heading_deg))
        t2 = time.perf_counter()
        upd.append((t1 - t0) * 1e6)
        rnk.append((t2 - t1) * 1e6)
    upd_a, rnk_a = np.array(upd[100:]), np.array(rnk[100:])
    tot = upd_a + rnk_a
    print(f"update_p50_us={np.percentile(upd_a, 50):.0f} rank_p50_us={np.percentile(rnk_a, 50):.0f} "
          f"total_p50_us={np.percentile(tot, 50):.0f} total_p99_us={np.percentile(tot, 99):.0f} frames={len(tot)}")


if __name__ == "__main__":
    main()
