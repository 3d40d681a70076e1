"""Monte Carlo: how much longer does vision-guided soaring keep the aircraft up, on random days?

Every flight draws one day from the scenario (``day.random_day``) and flies
it once per strategy (a paired comparison: every strategy meets the same
sky, wind and airframe).  Flights run in the local process pool, or on an
existing Dask distributed cluster (``scheduler``); results are the same
for a seed either way, whatever the number of workers (each flight has its
own seed sequence).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from soarguide.evaluation import score_distribution
from soarguide.parallel import parallel_map
from soarguide.resources import resolve_user_path, shipped_path
from soarguide.settings import ConfigError, Settings
from soarguide.experiments.day import STRATEGIES, DayScenario, random_day
from soarguide.experiments.guided_flight import FlightOutcome, fly_day

PERCEPTION_DIR = shipped_path("config/perception")


def detector_distribution(sc: DayScenario, settings: Settings) -> dict[str, Any]:
    """The measured score distribution the simulated detector draws from (the scenario's, or the configured
    detector's); ConfigError naming what is missing."""
    name = sc.detector or settings.detector.method
    path = resolve_user_path(name)
    if not path.suffix:
        path = PERCEPTION_DIR / f"{name}.json"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in PERCEPTION_DIR.glob("*.json")))
        raise ConfigError(f"no measured score distribution for detector {name!r} (known: {known}); make one "
                          "with `soarguide eval DATASET --score-distributions FILE`")
    try:
        return score_distribution.load(path)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


@dataclass(frozen=True)
class FlightJob:
    scenario: DayScenario
    settings: Settings
    distribution: dict[str, Any]
    seed: int
    index: int
    strategies: tuple[str, ...]


def run_job(job: FlightJob) -> list[FlightOutcome]:
    """One day, every strategy (module level: pickled by name for the process pool and Dask)."""
    day_seed, flight_seed = np.random.SeedSequence([job.seed, job.index]).spawn(2)
    day = random_day(job.scenario, np.random.default_rng(day_seed))
    seed = int(flight_seed.generate_state(1)[0])
    return [fly_day(job.scenario, job.settings, day, s, job.distribution, seed, job.index) for s in job.strategies]


def run_monte_carlo(sc: DayScenario, settings: Settings, flights: int, seed: int,
                    strategies: tuple[str, ...] = STRATEGIES, workers: int | None = None,
                    progress: Callable[[int], None] | None = None, scheduler: str | None = None,
                    distribution: dict[str, Any] | None = None) -> list[FlightOutcome]:
    dist = distribution if distribution is not None else detector_distribution(sc, settings)
    jobs = [FlightJob(sc, settings, dist, seed, i, strategies) for i in range(flights)]
    if scheduler:
        from soarguide.experiments.cluster import dask_map
        chunks = dask_map(run_job, jobs, scheduler, progress)
    else:
        chunks = parallel_map(run_job, jobs, workers, progress, chunksize=4, min_jobs=8)
    return [o for chunk in chunks for o in chunk]


def summarise(results: list[FlightOutcome], strategies: tuple[str, ...] = STRATEGIES) -> dict[str, dict[str, Any]]:
    """Per strategy: flight-time statistics, shares, and gains over ``direct`` paired by flight."""
    by: dict[str, dict[int, FlightOutcome]] = {}
    for r in results:
        by.setdefault(r.strategy, {})[r.flight] = r
    direct = by.get("direct", {})

    def mean_gain(of: dict[int, FlightOutcome], value: Callable[[FlightOutcome], float]) -> float | None:
        common = sorted(set(direct) & set(of))
        return float(np.mean([value(of[i]) - value(direct[i]) for i in common])) if common else None

    def per_hour(r: FlightOutcome, v: float) -> float:
        return v / max(r.flight_time_s, 1.0) * 3600.0

    flight_time = lambda r: r.flight_time_s  # noqa: E731
    motor_saved = lambda r: -per_hour(r, r.motor_s)  # noqa: E731
    ceilings = {name: (mean_gain(by.get(name, {}), flight_time), mean_gain(by.get(name, {}), motor_saved))
                for name in ("oracle", "cloud-oracle")}
    out: dict[str, dict[str, Any]] = {}
    for s in strategies:
        rs = by.get(s)
        if not rs:
            continue
        flights = sorted(rs)
        t = np.array([rs[i].flight_time_s for i in flights])
        row: dict[str, Any] = {
            "median_flight_time_s": round(float(np.median(t)), 1),
            "mean_flight_time_s": round(float(t.mean()), 1),
            "p10_flight_time_s": round(float(np.percentile(t, 10)), 1),
            "p90_flight_time_s": round(float(np.percentile(t, 90)), 1),
            "thermal_share": round(float(np.mean([rs[i].thermals > 0 for i in flights])), 3),
            "reached_finish_share": round(float(np.mean([rs[i].reached_finish for i in flights])), 3),
            "mean_thermals": round(float(np.mean([rs[i].thermals for i in flights])), 2),
            "mean_diversions": round(float(np.mean([rs[i].diversions for i in flights])), 2),
            # For a motor glider (its flights last max_flight_s) these, not the flight time, are the result.
            "motor_s_per_hour": round(float(np.mean([per_hour(rs[i], rs[i].motor_s) for i in flights])), 1),
            "thermals_per_hour": round(float(np.mean([per_hour(rs[i], rs[i].thermals) for i in flights])), 2),
            "thermal_climb_m_per_hour": round(float(np.mean([per_hour(rs[i], rs[i].thermal_climb_m)
                                                             for i in flights])), 1),
            # Guided strategies: the share of flights whose camera had a lifting cloud within the glide's
            # still-air reach in its analysed tiles at least once (what a mounting can change; 0 for strategies
            # that fly no camera).
            "saw_lifting_cloud_share": round(float(np.mean([rs[i].lifting_cloud_frames > 0 for i in flights])), 3),
            **divert_figures([rs[i] for i in flights]),
            "flights": len(flights),
        }
        paired = [i for i in flights if i in direct]
        if paired:
            gain = np.array([rs[i].flight_time_s - direct[i].flight_time_s for i in paired])
            row["mean_gain_over_direct_s"] = round(float(gain.mean()), 1)
            dmed = float(np.median([direct[i].flight_time_s for i in paired]))
            row["median_ratio_to_direct"] = round(float(np.median(t)) / dmed, 3) if dmed > 0 else None
            saved = float(np.mean([motor_saved(rs[i]) - motor_saved(direct[i]) for i in paired]))
            row["motor_s_per_hour_saved_over_direct"] = round(saved, 1)
            for name, key in (("oracle", "oracle"), ("cloud-oracle", "cloud_oracle")):
                t_gain, m_gain = ceilings[name]
                row[f"{key}_gain_captured"] = (round(float(gain.mean()) / t_gain, 3)
                                               if t_gain is not None and t_gain > 1e-9 else None)
                row[f"{key}_motor_saving_captured"] = (round(saved / m_gain, 3)
                                                       if m_gain is not None and m_gain > 1e-9 else None)
        out[s] = row
    return out


def divert_figures(rs: list[FlightOutcome]) -> dict[str, Any]:
    """Where the diverts aimed against where the lift was (guidance.py's aim point against the core, at the
    aircraft's height, of the lifting cloud-topped column nearest it): issue #27's measure."""
    aims = np.array([a for r in rs for a in r.aim_errors_m], dtype=np.float64)
    passes = np.array([p for r in rs for p in r.closest_passes_m], dtype=np.float64)
    diverts = len(aims) + sum(r.diverts_to_no_lift for r in rs)
    out: dict[str, Any] = {"diverts": diverts}
    if len(aims):
        out.update(aim_to_core_median_m=round(float(np.median(aims)), 0),
                   aim_to_core_p90_m=round(float(np.percentile(aims, 90)), 0))
    finals = np.array([a for r in rs for a in r.final_aim_errors_m], dtype=np.float64)
    if len(finals):
        # Per target, its last aim (re-aims at the same cloud replace the first): what the aircraft flew to.
        out.update(targets=len(finals), final_aim_to_core_median_m=round(float(np.median(finals)), 0),
                   final_aim_to_core_p90_m=round(float(np.percentile(finals, 90)), 0))
    if diverts:
        out["diverts_toward_no_lift_share"] = round(sum(r.diverts_to_no_lift for r in rs) / diverts, 3)
    if len(passes):
        out.update(passed_within_40m_share=round(float((passes <= 40.0).mean()), 3),
                   passed_within_100m_share=round(float((passes <= 100.0).mean()), 3))
    return out


def markdown_table(summary: dict[str, dict[str, Any]], title: str) -> str:
    lines = [title, "",
             "| strategy | median s | mean s | p10 s | p90 s | >= 1 thermal | reached F | gain over direct s | "
             "median / direct | cloud-oracle gain captured | oracle gain captured | motor s/h | thermals/h | "
             "thermal climb m/h |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def pct(v: Any) -> str:
        return "-" if v is None else f"{100 * v:.1f} %"

    for name, s in summary.items():
        ratio = s.get("median_ratio_to_direct")
        lines.append(f"| {name} | {s['median_flight_time_s']:.0f} | {s['mean_flight_time_s']:.0f} | "
                     f"{s['p10_flight_time_s']:.0f} | {s['p90_flight_time_s']:.0f} | {pct(s['thermal_share'])} | "
                     f"{pct(s['reached_finish_share'])} | {s.get('mean_gain_over_direct_s', 0):.0f} | "
                     f"{'-' if ratio is None else f'{ratio:.2f}'} | {pct(s.get('cloud_oracle_gain_captured'))} | "
                     f"{pct(s.get('oracle_gain_captured'))} | {s['motor_s_per_hour']:.0f} | "
                     f"{s['thermals_per_hour']:.2f} | {s['thermal_climb_m_per_hour']:.0f} |")
    return "\n".join(lines)
