"""``soarguide simulate --sweep FILE``: a grid of Monte Carlo runs, one table.

A sweep file (TOML)::

    flights = 200            # per cell
    seed = 1
    strategies = ["direct", "ranked", "oracle"]

    [grid]                   # every combination is one cell; each key is optional
    scenario = ["cumulus-day", "sparse-cumulus"]
    camera_pitch_deg = [12.0, 25.0]          # camera.mount_pitch_deg
    detector = ["tile_classifier", "canny_hough"]   # a score distribution in config/perception
    release = ["ardusoar", "paper"]          # the release band

Every cell uses the same seed, so cells differ only by what the grid
changes (paired across cells too).
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import Any, Callable

from soarguide.resources import resolve_user_path
from soarguide.settings import ConfigError, Settings, read_toml
from soarguide.experiments.day import RELEASE_BANDS, STRATEGIES, load_day
from soarguide.experiments.montecarlo import run_monte_carlo, summarise

GRID_KEYS = ("scenario", "camera_pitch_deg", "camera_hfov_deg", "detector", "release", "lean", "cloud_placement")
# The scenario field each grid key sets (the scenario itself is chosen by name).
CELL_FIELDS = {"release": "release", "detector": "detector", "camera_pitch_deg": "envelope.camera_pitch_deg",
               "camera_hfov_deg": "envelope.camera_hfov_deg", "lean": "air.lean",
               "cloud_placement": "columns.cloud_placement"}


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    flights: int
    seed: int
    strategies: tuple[str, ...]
    grid: dict[str, list[Any]]

    def cells(self) -> list[dict[str, Any]]:
        keys = [k for k in GRID_KEYS if k in self.grid]
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.grid[k] for k in keys))]


def load_sweep(path: str | Path) -> SweepSpec:
    """A sweep file by path (as typed, else the shipped file of that name: ``config/sweeps/mounting.toml``
    works from any folder and from a wheel)."""
    path = resolve_user_path(path)
    raw = read_toml(path)
    name = Path(path).name
    unknown = set(raw) - {"flights", "seed", "strategies", "grid"}
    if unknown:
        raise ConfigError(f"{name}: unknown key {sorted(unknown)[0]} (known: flights, seed, strategies, grid)")
    flights = raw.get("flights", 100)
    if not isinstance(flights, int) or isinstance(flights, bool) or flights < 1:
        raise ConfigError(f"{name}: flights must be a whole number of at least 1")
    seed = raw.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ConfigError(f"{name}: seed must be a whole number")
    strategies = raw.get("strategies", list(STRATEGIES))
    if not isinstance(strategies, list) or not strategies or any(s not in STRATEGIES for s in strategies):
        raise ConfigError(f"{name}: strategies must be a list of {', '.join(STRATEGIES)}")
    grid = raw.get("grid", {})
    if not isinstance(grid, dict):
        raise ConfigError(f"{name}: [grid] must be a table")
    for key, values in grid.items():
        if key not in GRID_KEYS:
            raise ConfigError(f"{name}: grid.{key}: unknown (known: {', '.join(GRID_KEYS)})")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{name}: grid.{key} must be a non-empty list")
    for r in grid.get("release", []):
        if r not in RELEASE_BANDS:
            raise ConfigError(f"{name}: grid.release: {r!r} is not one of {', '.join(RELEASE_BANDS)}")
    for p in grid.get("camera_pitch_deg", []):
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not -30 <= p <= 90:
            raise ConfigError(f"{name}: grid.camera_pitch_deg: {p!r} is not an angle in [-30, 90]")
    for p in grid.get("camera_hfov_deg", []):
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 10 <= p <= 170:
            raise ConfigError(f"{name}: grid.camera_hfov_deg: {p!r} is not a field of view in [10, 170]")
    for key, allowed in (("lean", ("plume", "drift")), ("cloud_placement", ("random", "strength"))):
        for v in grid.get(key, []):
            if v not in allowed:
                raise ConfigError(f"{name}: grid.{key}: {v!r} is not one of {', '.join(allowed)}")
    if "direct" not in strategies:
        strategies = ["direct", *strategies]   # gains are over direct
    return SweepSpec(flights, seed, tuple(strategies), {k: list(v) for k, v in grid.items()})


def run_sweep(spec: SweepSpec, settings: Settings, default_scenario: str, workers: int | None = None,
              scheduler: str | None = None, progress: Callable[[int], None] | None = None,
              scenario_overrides: list[str] | tuple[str, ...] = ()) -> list[dict[str, Any]]:
    """One row per cell and strategy, with the cell's parameters and the strategy's summary."""
    rows: list[dict[str, Any]] = []
    for cell in spec.cells():
        overrides = list(scenario_overrides) + [f"{CELL_FIELDS[k]}={v}" for k, v in cell.items() if k in CELL_FIELDS]
        sc = load_day(cell.get("scenario", default_scenario), overrides)
        st = settings
        results = run_monte_carlo(sc, st, spec.flights, spec.seed, spec.strategies, workers, progress, scheduler)
        full = {"scenario": sc.name, "camera_pitch_deg": sc.envelope.camera_pitch_deg,
                "camera_hfov_deg": sc.envelope.camera_hfov_deg, "detector": sc.detector or st.detector.method,
                "release": sc.release, "lean": sc.air.lean, "cloud_placement": sc.columns.cloud_placement}
        for strategy, summary in summarise(results, spec.strategies).items():
            rows.append({**full, "strategy": strategy, **summary})
    return rows


def sweep_table(rows: list[dict[str, Any]]) -> str:
    head = ("| scenario | pitch deg | FOV deg | detector | release | lean | clouds | strategy | median s | mean s | "
            ">= 1 thermal | saw a reachable lifting cloud | median / direct | cloud-oracle gain captured | oracle gain captured |")
    lines = [head, "|---|---:|---:|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    pct = lambda v: "-" if v is None else f"{100 * v:.0f} %"  # noqa: E731
    for r in rows:
        ratio = r.get("median_ratio_to_direct")
        lines.append(f"| {r['scenario']} | {r['camera_pitch_deg']:.0f} | {r['camera_hfov_deg']:.0f} | {r['detector']} | "
                     f"{r['release']} | {r['lean']} | {r['cloud_placement']} | "
                     f"{r['strategy']} | {r['median_flight_time_s']:.0f} | {r['mean_flight_time_s']:.0f} | "
                     f"{100 * r['thermal_share']:.1f} % | {100 * r.get('saw_lifting_cloud_share', 0.0):.0f} % | "
                     f"{'-' if ratio is None else f'{ratio:.2f}'} | "
                     f"{pct(r.get('cloud_oracle_gain_captured'))} | {pct(r.get('oracle_gain_captured'))} |")
    return "\n".join(lines)
