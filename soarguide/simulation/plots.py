"""Figures for the simulation: plan view (like the paper's Figure 6),
altitude against time, and flight-time distributions per strategy."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from soarguide.simulation.flight import FlightResult
from soarguide.simulation.world import World

COLOURS = {"direct": "tab:red", "heading-only": "tab:orange", "ranked": "tab:green", "scan-first": "tab:blue"}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_flights(out_dir: Path, world: World, flights: list[FlightResult], title: str) -> list[Path]:
    plt = _plt()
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
    ax.set_xlabel("east of S, m")
    ax.set_ylabel("north of S, m")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(out_dir / "plan.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    for f in flights:
        tr = np.array(f.trajectory)
        if len(tr):
            ax.plot(tr[:, 0], tr[:, 3], color=COLOURS.get(f.strategy, "k"), label=f.strategy)
    ax.set_xlabel("time, s")
    ax.set_ylabel("altitude, m")
    ax.set_title(f"Altitude against time: {title}")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(out_dir / "altitude.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def plot_distribution(out_dir: Path, times: dict[str, np.ndarray]) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    top = max(float(np.percentile(v, 99)) for v in times.values() if len(v)) if times else 1.0
    bins = np.linspace(0, max(top, 300.0), 40)
    for name, v in times.items():
        ax.hist(v, bins=bins, histtype="step", linewidth=1.6, color=COLOURS.get(name, "k"), label=name)
    ax.set_yscale("log")
    ax.set_xlabel("flight time, s")
    ax.set_ylabel("flights")
    ax.set_title("Flight time per strategy (Monte Carlo)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / "flight_times.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
