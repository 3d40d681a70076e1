"""Figures for the simulation: plan view (like the paper's Figure 6),
altitude against time, and flight-time distributions per strategy."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from soarguide.plotting import finish, pyplot
from soarguide.experiments.flight import FlightResult
from soarguide.sim.world import World

COLOURS = {"direct": "tab:red", "heading-only": "tab:orange", "ranked": "tab:green", "ranked-grid": "tab:olive", "scan-first": "tab:blue",
           "oracle": "tab:purple"}


def plot_flights(out_dir: Path, world: World, flights: list[FlightResult], title: str) -> list[Path]:
    plt = pyplot()
    paths = []
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    for th in world.thermals:
        ax.add_patch(plt.Circle((th.x, th.y), th.radius_m, color="gold", alpha=0.5))
    for c in world.clouds:
        ax.plot(c.x, c.y, marker="o", markersize=9, color="lightgray" if c.thermal is None else "silver",
                markeredgecolor="gray")
    ax.plot(0, 0, "ks")
    ax.annotate("S", (0, 0), textcoords="offset points", xytext=(6, 6))
    ax.plot(*world.finish, "k^")
    ax.annotate("F", world.finish, textcoords="offset points", xytext=(6, 6))
    for f in flights:
        tr = np.array(f.trajectory)
        if len(tr):
            ax.plot(tr[:, 1], tr[:, 2], color=COLOURS.get(f.strategy, "k"), label=f"{f.strategy} ({f.total_flight_time_s:.0f} s)")
    ax.set_aspect("equal")
    paths.append(finish(fig, ax, out_dir / "plan.png", "east of S, m", "north of S, m", title))

    fig, ax = plt.subplots(figsize=(7, 4))
    for f in flights:
        tr = np.array(f.trajectory)
        if len(tr):
            ax.plot(tr[:, 0], tr[:, 3], color=COLOURS.get(f.strategy, "k"), label=f.strategy)
    paths.append(finish(fig, ax, out_dir / "altitude.png", "time, s", "altitude, m",
                        f"Altitude against time: {title}"))
    return paths


def plot_distribution(out_dir: Path, times: dict[str, np.ndarray]) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    top = max(float(np.percentile(v, 99)) for v in times.values() if len(v)) if times else 1.0
    bins = np.linspace(0, max(top, 300.0), 40)
    for name, v in times.items():
        ax.hist(v, bins=bins, histtype="step", linewidth=1.6, color=COLOURS.get(name, "k"), label=name)
    ax.set_yscale("log")
    return finish(fig, ax, out_dir / "flight_times.png", "flight time, s", "flights",
                  "Flight time per strategy (Monte Carlo)")


def plot_strategy_boxes(out_dir: Path, times: dict[str, np.ndarray], title: str) -> Path:
    """Flight-time distributions side by side: a box (quartiles, p10-p90 whiskers) and the points per strategy."""
    plt = pyplot()
    names = [n for n, v in times.items() if len(v)]
    fig, ax = plt.subplots(figsize=(max(5.0, 1.4 * len(names) + 2), 4.5))
    ax.boxplot([times[n] for n in names], whis=(10, 90), showfliers=False)
    rng = np.random.default_rng(0)
    for k, n in enumerate(names, start=1):
        v = times[n]
        ax.scatter(k + rng.uniform(-0.18, 0.18, len(v)), v, s=4, alpha=0.35, color=COLOURS.get(n, "k"))
    ax.set_xticks(range(1, len(names) + 1), names)
    return finish(fig, ax, out_dir / "flight_times_by_strategy.png", "strategy", "flight time, s",
                  title if len(title) < 80 else title[:77] + "...", legend=None)
