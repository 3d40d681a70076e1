"""Time the detector single-threaded over real or synthetic 1024 x 576 frames.

    python benchmarks/bench_detector.py [DIR] [--limit N] [--memory N]

Prints one line:
    method=... p50_ms=... p95_ms=... fps=... frames=... paper_p50_ms=... ratio_to_paper=...
    floor_p50_ms=... naive_p50_ms=... paper_speedup_vs_naive=...

- method, p50/p95/fps: the configured detector (the default, or --config),
  smoothing on as for video;
- paper_p50_ms: the paper's method with the paper's values, timed on the
  same frames interleaved with the configured one (this machine's speed
  moves by 40 % between runs, so only side-by-side figures compare), and
  ratio_to_paper (the budgets: 5 ms for the paper, 7 ms for an improved
  default, a ratio of 1.4);
- floor: only what the method cannot avoid (colour Canny on the analysed
  rows, HoughLinesP, HoughCircles);
- naive: a straightforward implementation of the paper's method that loops
  in Python over every primitive for every quadrant, with one filterpy
  filter object per count (the original code's structure);
  paper_speedup_vs_naive is naive_p50_ms / paper_p50_ms: the same method,
  both implementations.
- learned detectors: ``tile_classifier_p50_ms``, ``tile_cnn_p50_ms`` and ``pretrained_p50_ms``, each the
  detector alone (smoothing off), and ``pretrained_banked_p50_ms`` with a 30 deg bank's horizon given
  (the mask, painting out the ground and the sky-weighted pooling included);
All are timed on the same frames, interleaved frame by frame, on one core (onnxruntime is given one
thread, as in the service).
With ``--memory N`` it also runs N frames and adds rss_start_mb / rss_end_mb.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import time
from pathlib import Path

# One core, as the budget says: numpy's BLAS (the tile CNN's matrix products) would otherwise use them all.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from filterpy.common import Q_discrete_white_noise  # noqa: E402
from filterpy.kalman import KalmanFilter  # noqa: E402

from soarguide.camera import CameraModel  # noqa: E402
from soarguide.detector import create_detector  # noqa: E402
from soarguide.detector.horizon import Horizon  # noqa: E402
from soarguide.detector.colour import is_cloud_bgr  # noqa: E402
from soarguide.settings import DetectorSettings, load_settings  # noqa: E402
from soarguide.sim.render import CloudSprite, render_sky  # noqa: E402

DEFAULT_DIR = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "drone-sky" / "frames"


def load_frames(folder: Path | None, limit: int) -> list[np.ndarray]:
    frames: list[np.ndarray] = []
    if folder is not None and folder.is_dir():
        paths = sorted(folder.iterdir())
        for path in paths[:: max(1, len(paths) // limit)][:limit]:  # spread over all videos
            img = cv2.imread(str(path))
            if img is None:
                continue
            img = cv2.resize(img, (1024, int(round(img.shape[0] * 1024 / img.shape[1]))))
            if img.shape[0] < 576:
                img = np.vstack([img, np.zeros((576 - img.shape[0], 1024, 3), np.uint8)])
            frames.append(img[:576])
    if not frames:
        rng = np.random.default_rng(0)
        for i in range(min(limit, 40)):
            clouds = [CloudSprite(rng.uniform(50, 970), rng.uniform(40, 380), rng.uniform(40, 130))
                      for _ in range(rng.integers(0, 5))]
            frames.append(render_sky(1024, 576, clouds, seed=i))
    return frames


def time_per_frame(fn, frames: list[np.ndarray], repeats: int = 2) -> np.ndarray:
    times = []
    for _ in range(repeats):
        for f in frames:
            t0 = time.perf_counter()
            fn(f)
            times.append((time.perf_counter() - t0) * 1000.0)
    return np.array(times)


def floor_fn(s: DetectorSettings):
    def run(frame: np.ndarray) -> None:
        edges = cv2.Canny(frame[:432], s.canny.lower, s.canny.upper)
        cv2.HoughLinesP(edges, s.lines.rho, math.radians(s.lines.theta_deg), s.lines.threshold,
                        minLineLength=s.lines.min_line_length, maxLineGap=s.lines.max_line_gap)
        cv2.HoughCircles(edges, cv2.HOUGH_GRADIENT, s.circles.dp, s.circles.min_dist, param1=s.circles.param1,
                         param2=s.circles.param2, minRadius=s.circles.min_radius, maxRadius=s.circles.max_radius)
    return run


def _clip_fraction(x1, y1, x2, y2, left, top, right, bottom) -> float:
    """Liang-Barsky: share of a segment inside a rectangle, one segment at a time."""
    dx, dy = x2 - x1, y2 - y1
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, x1 - left), (dx, right - x1), (-dy, y1 - top), (dy, bottom - y1)):
        if p == 0:
            if q < 0:
                return 0.0
            continue
        t = q / p
        if p < 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
    return max(0.0, t1 - t0)


def naive_fn(s: DetectorSettings):
    filters = []
    for _ in range(24):
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.F = np.array([[1.0, 1.0], [0.0, 1.0]])
        kf.H = np.array([[1.0, 0.0]])
        kf.P *= 1000.0
        kf.R = 5
        kf.Q = Q_discrete_white_noise(2, 0.1, 0.1)
        kf.x = np.array([[2.0], [0.0]])
        filters.append(kf)
    angles = np.linspace(0, 2 * np.pi, 32, endpoint=False)

    def run(frame: np.ndarray) -> None:
        roi = frame[:432]
        edges = cv2.Canny(roi, s.canny.lower, s.canny.upper)
        lines = cv2.HoughLinesP(edges, s.lines.rho, math.radians(s.lines.theta_deg), s.lines.threshold,
                                minLineLength=s.lines.min_line_length, maxLineGap=s.lines.max_line_gap)
        circles = cv2.HoughCircles(edges, cv2.HOUGH_GRADIENT, s.circles.dp, s.circles.min_dist,
                                   param1=s.circles.param1, param2=s.circles.param2,
                                   minRadius=s.circles.min_radius, maxRadius=s.circles.max_radius)
        lines = [] if lines is None else lines.reshape(-1, 4).tolist()
        circles = [] if circles is None else circles.reshape(-1, 3).tolist()
        k = 0
        for row in range(3):
            for col in range(4):
                left, top = col * 256, row * 144
                n_lines = 0.0
                for x1, y1, x2, y2 in lines:
                    mx, my = int((x1 + x2) / 2), int((y1 + y2) / 2)
                    if is_cloud_bgr(roi[my, mx], 120, 0.6):
                        n_lines += _clip_fraction(x1, y1, x2, y2, left, top, left + 256, top + 144)
                n_circles = 0.0
                for cx, cy, r in circles:
                    if is_cloud_bgr(roi[min(int(cy), 431), min(int(cx), 1023)], 120, 0.6):
                        inside = 0
                        for a in angles:
                            px, py = cx + r * math.cos(a), cy + r * math.sin(a)
                            inside += left <= px < left + 256 and top <= py < top + 144
                        n_circles += inside / len(angles)
                for kf, z in ((filters[k], n_lines), (filters[k + 12], n_circles)):
                    kf.predict()
                    kf.update(z)
                k += 1
    return run


def time_interleaved(fns: list, frames: list[np.ndarray], repeats: int = 2) -> list[np.ndarray]:
    """Per-frame milliseconds of each function, alternating them frame by frame."""
    out: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for frame in frames:
            for k, fn in enumerate(fns):
                t0 = time.perf_counter()
                fn(frame)
                out[k].append((time.perf_counter() - t0) * 1000.0)
    return [np.asarray(x) for x in out]


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dir", nargs="?", type=Path, default=DEFAULT_DIR)
    parser.add_argument("--limit", type=int, default=200, help="frames to load")
    parser.add_argument("--memory", type=int, default=0, metavar="N", help="also run N frames and report RSS")
    parser.add_argument("--config", default=None, help="settings file (e.g. config/calibrated-drone-sky.toml)")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    settings = load_settings(args.config).detector
    paper_settings = DetectorSettings(method="canny_hough")
    frames = load_frames(args.dir, args.limit)
    detector = create_detector(settings, smoothing=True)
    paper = create_detector(paper_settings, smoothing=True)
    for f in frames[:5]:
        detector.detect(f)  # warm-up
        paper.detect(f)
    learned = {m: create_detector(DetectorSettings(method=m), smoothing=False)
               for m in ("tile_classifier", "tile_cnn", "pretrained")}
    camera = CameraModel(load_settings(args.config).camera)
    banked = Horizon(camera, 2.0, 30.0, 2.0)
    for f in frames[:5]:
        for d in learned.values():
            d.detect(f)
    full, paper_ms, floor, naive, *rest = time_interleaved(
        [detector.detect, paper.detect, floor_fn(paper_settings), naive_fn(paper_settings),
         *(d.detect for d in learned.values()), lambda f: learned["pretrained"].detect(f, banked)], frames)
    p50 = float(np.percentile(full, 50))
    paper_p50 = float(np.percentile(paper_ms, 50))
    line = (f"method={detector.name} p50_ms={p50:.2f} p95_ms={np.percentile(full, 95):.2f} "
            f"fps={1000.0 / full.mean():.1f} frames={len(full)} paper_p50_ms={paper_p50:.2f} "
            f"ratio_to_paper={p50 / paper_p50:.2f} floor_p50_ms={np.percentile(floor, 50):.2f} "
            f"naive_p50_ms={np.percentile(naive, 50):.2f} paper_speedup_vs_naive={np.percentile(naive, 50) / paper_p50:.2f}")
    for (name, d), ms in zip(learned.items(), rest):
        line += f" {name}_p50_ms={np.percentile(ms, 50):.2f}" if d.name == name else f" {name}_p50_ms=unavailable"
    line += f" pretrained_banked_p50_ms={np.percentile(rest[-1], 50):.2f}"
    if args.memory:
        start = rss_mb()
        for i in range(args.memory):
            detector.detect(frames[i % len(frames)])
        line += f" memory_frames={args.memory} rss_start_mb={start:.1f} rss_end_mb={rss_mb():.1f}"
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
