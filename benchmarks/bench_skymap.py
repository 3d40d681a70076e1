"""Time one sky-map update from a frame's tiles (bins and cloud tracks) plus a full re-ranking.

    python benchmarks/bench_skymap.py [--frames N] [--tracks 50]

The tracker starts with ``--tracks`` confirmed clouds all round (bases 1.2 km,
2 to 5 km away) and keeps them (misses never kill one here, so the count
stays what is timed); each frame's random tile evidence adds sightings that
join, start or miss tracks as in flight.  The ranking is the configured one
(``ranking.source = "tracks"``).

Prints: update_p50_us=... rank_p50_us=... total_p50_us=... total_p99_us=... tracks_mean=... frames=...
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from soarguide.camera import CameraModel
from soarguide.cloud_tracks import CloudSighting, CloudTracker
from soarguide.pose import Pose
from soarguide.ranking import AircraftState, Ranker
from soarguide.search_plan import SearchPlan
from soarguide.settings import Settings
from soarguide.skymap import Observation, SkyMap


def seeded_tracker(settings: Settings, n: int, rng: np.random.Generator) -> CloudTracker:
    """A tracker holding ``n`` confirmed tracks (each seen twice from the origin at 400 m)."""
    tracks = dataclasses.replace(settings.tracks, max_misses=10 ** 6, max_tracks=max(n + 20, 60))
    tracker = CloudTracker(tracks, settings.ranking.cloud_base_agl_m)
    for k in range(n):
        bearing = k * 360.0 / n
        dist = rng.uniform(2000.0, 5000.0)
        elev = float(np.degrees(np.arctan2(800.0, dist)))
        for t in (0.0, 1.0):
            tracker.update([CloudSighting(t, bearing, 3.0, elev, 2.0, 10.0, 14.0, (0.0, 0.0, 400.0))], t, None)
    return tracker


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=3000)
    p.add_argument("--tracks", type=int, default=50)
    args = p.parse_args()
    s = Settings()
    rng = np.random.default_rng(0)
    sky = SkyMap(s.skymap, CameraModel(s.camera), seeded_tracker(s, args.tracks, rng))
    ranker = Ranker(s.ranking, search=SearchPlan(s.guidance.search_step_m, s.guidance.search_sigmas,
                                                s.guidance.search_max_radius_m))
    analysed = np.array([[True] * 4] * 3 + [[False] * 4])
    upd, rnk, counts = [], [], []
    for i in range(args.frames):
        t = 2.0 + i * 0.1
        score = rng.gamma(1.0, 4.0, (4, 4))
        pose = Pose(t, (i * 3.0) % 360, pitch_deg=rng.normal(2, 1), roll_deg=rng.normal(25, 3), alt_m=400.0)
        t0 = time.perf_counter()
        sky.add_with_pose(Observation(t, score, analysed), pose)
        t1 = time.perf_counter()
        ranker.update(sky, AircraftState(alt_m=400.0, heading_deg=pose.heading_deg))
        t2 = time.perf_counter()
        upd.append((t1 - t0) * 1e6)
        rnk.append((t2 - t1) * 1e6)
        counts.append(len(sky.tracks.tracks))
    upd_a, rnk_a = np.array(upd[100:]), np.array(rnk[100:])
    tot = upd_a + rnk_a
    print(f"update_p50_us={np.percentile(upd_a, 50):.0f} rank_p50_us={np.percentile(rnk_a, 50):.0f} "
          f"total_p50_us={np.percentile(tot, 50):.0f} total_p99_us={np.percentile(tot, 99):.0f} "
          f"tracks_mean={np.mean(counts[100:]):.1f} frames={len(tot)}")


if __name__ == "__main__":
    main()
