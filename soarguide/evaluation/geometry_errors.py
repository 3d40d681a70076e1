"""How well a detected cloud's pixel geometry (its middle column, its base's row) matches the truth.

    python -m soarguide.evaluation.geometry_errors [--frames 300] [--config FILE] [--out FILE]

The real frames' labels are per tile, so a cloud's true extent inside a tile
is not known there; rendered skies (``soarguide.sim.render``, the demo's
camera) are frames where it is: each holds one to three cumulus at random
places and sizes over the sky part of the frame, drawn as the simulated
camera draws them (the sprite's ``x`` its middle, its flat base at
``y + 0.35 size``).  Each frame goes through the configured detector and
``cloud_geometry.measure_clouds`` exactly as in the app; each true cloud is
matched to the measured cloud whose tiles hold its middle (of several,
the one whose middle column is nearest).  Printed and
written (``--out``, the Monte Carlo's ``config/perception/geometry.json``):

- ``u_sigma_px``, ``base_sigma_px``: robust spreads (1.4826 x the median
  absolute error) of the middle column and of the base's row, over clouds
  measured from pixels with their base seen;
- ``u_bias_px``, ``base_bias_px``: median signed errors;
- ``from_pixels_share``: the share of matched clouds measured from pixels
  (the rest fell back to their tiles' geometry), ``base_seen_share``;
- ``separate_share``: the share of matched clouds measured as a cloud of
  their own (no other true cloud matched to the same measured cloud);
  ``spare_per_cloud``: measured clouds no true cloud was matched to (a
  cloud's towers measured apart, haze), per true cloud;
- ``tile_u_sigma_px``, ``tile_base_sigma_px``: the same spreads for the
  tiles' geometry alone, on the same clouds (what the finer geometry buys).

These are rendered frames, not real ones: the figure says how the method
measures a cloud drawn as the simulator draws it, an optimistic bound for a
real sky (docs/evaluation.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from soarguide.detector import create_detector
from soarguide.detector.cloud_geometry import attach_clouds, measure_tile_clouds
from soarguide.settings import ConfigError, Settings, load_settings
from soarguide.sim.render import CloudSprite, render_sky


def random_frame(rng: np.random.Generator, width: int, height: int, horizon_frac: float
                 ) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """A rendered sky and its clouds' (middle u, base v) in px."""
    n = int(rng.integers(1, 4))
    sprites, truth = [], []
    for _ in range(n):
        size = float(rng.uniform(25.0, 110.0))
        u = float(rng.uniform(0.08, 0.92) * width)
        base_v = float(rng.uniform(0.12, horizon_frac - 0.06) * height)
        sprites.append(CloudSprite(u, base_v - 0.35 * size, size, brightness=float(rng.uniform(0.8, 1.0))))
        truth.append((u, base_v))
    return render_sky(width, height, sprites, seed=int(rng.integers(1 << 30)), horizon_frac=horizon_frac), truth


def _robust_sigma(err: np.ndarray) -> float | None:
    return None if len(err) == 0 else float(1.4826 * np.median(np.abs(err - np.median(err))))


def measure(settings: Settings, frames: int, seed: int = 0) -> dict:
    det = create_detector(settings.detector)
    rng = np.random.default_rng(seed)
    width, height = settings.camera.width_px, settings.camera.height_px
    horizon = 1.0 - settings.detector.grid.excluded_bottom_rows / settings.detector.grid.rows
    threshold = settings.tracks.tile_evidence
    du, dv, tu, tv = [], [], [], []
    matched = from_px = seen = clouds = 0
    separate = spare = 0
    for _ in range(frames):
        img, truth = random_frame(rng, width, height, horizon)
        owners: list[int] = []
        r = det.detect(img)
        attach_clouds(r, threshold, settings.detector.colour.min_channel)
        usable = ~np.asarray(r.excluded, bool)
        tiles = measure_tile_clouds(np.asarray(r.evidence, float), usable, r.grid.width, r.grid.height, threshold)
        sx, sy = r.grid.width / width, r.grid.height / height
        cw, ch = r.grid.width / r.grid.cols, r.grid.height / r.grid.rows
        for u, v in truth:
            clouds += 1
            cell = (int(min(r.grid.rows - 1, (v - 1.0) * sy // ch)), int(min(r.grid.cols - 1, u * sx // cw)))
            m = [c for c in r.clouds if cell in c.tiles]
            if not m:
                continue
            # Several measured clouds may share the tile (clouds apart in the image are measured apart): the
            # one whose middle is nearest is this cloud's.
            c = min(m, key=lambda x: abs(x.u_px / sx - u))
            owners.append(id(c))
            t = next((x for x in tiles if cell in x.tiles), None)
            matched += 1
            from_px += c.from_pixels
            if c.base_v_px is not None:
                seen += 1
            if c.from_pixels and c.base_v_px is not None and t is not None and t.base_v_px is not None:
                du.append(c.u_px / sx - u)
                dv.append(c.base_v_px / sy - v)
                tu.append(t.u_px / sx - u)
                tv.append(t.base_v_px / sy - v)
        separate += sum(1 for o in owners if owners.count(o) == 1)
        spare += sum(1 for c in r.clouds if c.from_pixels and id(c) not in owners)
    du_a, dv_a, tu_a, tv_a = (np.array(x) for x in (du, dv, tu, tv))
    return {
        "what": "pixel geometry of detected clouds against rendered truth (soarguide.evaluation.geometry_errors)",
        "detector": settings.detector.method, "frames": frames, "seed": seed, "clouds": clouds,
        "matched_share": round(matched / max(clouds, 1), 3),
        "from_pixels_share": round(from_px / max(matched, 1), 3),
        "separate_share": round(separate / max(matched, 1), 3),
        "spare_per_cloud": round(spare / max(clouds, 1), 3), "base_seen_share": round(seen / max(matched, 1), 3),
        "compared": len(du),
        "u_sigma_px": _robust_sigma(du_a), "base_sigma_px": _robust_sigma(dv_a),
        "u_bias_px": None if not du else float(np.median(du_a)), "base_bias_px": None if not dv else float(np.median(dv_a)),
        "tile_u_sigma_px": _robust_sigma(tu_a), "tile_base_sigma_px": _robust_sigma(tv_a),
        "image_px": [width, height],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m soarguide.evaluation.geometry_errors", description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None)
    p.add_argument("--out", default=None, help="write the figures here as JSON")
    args = p.parse_args(argv)
    if args.frames < 1:
        print("geometry_errors: --frames must be at least 1", file=sys.stderr)
        return 2
    try:
        settings = load_settings(args.config, [])
    except ConfigError as exc:
        print(f"geometry_errors: {exc}", file=sys.stderr)
        return 2
    out = measure(settings, args.frames, args.seed)
    text = json.dumps({k: (round(v, 2) if isinstance(v, float) else v) for k, v in out.items()}, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
