"""Evaluation reports: Markdown tables like the paper's Tables 6 and 7, CSV, plots."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from soarguide.evaluation.evaluate import TileTable, threshold_sweep
from soarguide.evaluation.metrics import Confusion, format_rate
from soarguide.plotting import finish, pyplot


def confusion_table(rows: dict[str, Confusion], title: str = "Subset") -> str:
    out = [f"| {title} | TP | TN | FP | FN |", "|---|---:|---:|---:|---:|"]
    out += [f"| {name} | {c.tp} | {c.tn} | {c.fp} | {c.fn} |" for name, c in rows.items()]
    return "\n".join(out)


def metrics_table(rows: dict[str, Confusion], title: str = "Subset") -> str:
    out = [f"| {title} | TPR | TNR | PPV | NPV | ACC | BA | F1 | BA 95% CI |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, c in rows.items():
        ci = c.intervals()["ba"]
        ci_text = "n/a" if ci is None else f"{ci[0]:.3f}-{ci[1]:.3f}"
        out.append(f"| {name} | " + " | ".join(format_rate(getattr(c, k)) for k in
                                              ("tpr", "tnr", "ppv", "npv", "acc", "ba", "f1")) + f" | {ci_text} |")
    return "\n".join(out)


def write_tiles_csv(path: Path, table: TileTable, threshold: float) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "video", "row", "col", "label", "votes", "lines", "circles", "score", "predicted"])
        for i in range(len(table.label)):
            w.writerow([table.frame[i], table.video[i], table.row[i], table.col[i], int(table.label[i]),
                        table.votes[i], f"{table.lines[i]:.4f}", f"{table.circles[i]:.4f}",
                        f"{table.score[i]:.4f}", int(table.score[i] > threshold)])


def write_plots(out_dir: Path, table: TileTable, threshold: float) -> list[Path]:
    plt = pyplot()
    probability = table.probability is not None
    top = 1.0 if probability else max(30.0, float(np.percentile(table.score, 99)) if len(table.score) else 30.0)
    sweep = threshold_sweep(table, np.linspace(0, top, 301))
    paths = []
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for key, colour in (("tpr", "tab:green"), ("tnr", "tab:red"), ("ba", "tab:blue")):
        ax.plot(sweep["threshold"], sweep[key], label=key.upper(), color=colour)
    ax.axvline(threshold, color="gray", linestyle="--", label=f"threshold {threshold:g}")
    best = int(np.argmax(sweep["ba"]))
    ax.plot(sweep["threshold"][best], sweep["ba"][best], "o", color="tab:blue")
    ax.set_ylim(0, 1.02)
    paths.append(finish(fig, ax, out_dir / "threshold.png",
                        "decision threshold (" + ("P(cumuliform)" if probability else "lines + circles") + ")",
                        "rate", f"Rates against the threshold (best BA {sweep['ba'][best]:.3f} at "
                        f"{sweep['threshold'][best]:.{2 if probability else 1}f})", "lower right"))

    fig, ax = plt.subplots(figsize=(4.8, 4.8))
    ax.plot(sweep["fpr"], sweep["tpr"], color="tab:blue")
    ax.plot([0, 1], [0, 1], color="gray", linestyle=":")
    i = int(np.argmin(np.abs(sweep["threshold"] - threshold)))
    ax.plot(sweep["fpr"][i], sweep["tpr"][i], "o", color="tab:red", label=f"threshold {threshold:g}")
    order = np.argsort(sweep["fpr"])
    auc = float(np.trapezoid(sweep["tpr"][order], sweep["fpr"][order])) if hasattr(np, "trapezoid") else 0.0
    paths.append(finish(fig, ax, out_dir / "roc.png", "false positive rate (1 - TNR)", "true positive rate",
                        f"ROC (area {auc:.3f} over the swept range)", "lower right"))
    return paths


def markdown_report(summary: dict[str, Any], overall: Confusion, subsets: dict[str, Confusion],
                    conditions: dict[str, Confusion], plots: list[Path]) -> str:
    all_rows = {"all": overall, **subsets}
    parts = [
        f"# Evaluation of `{summary['dataset']}`",
        "",
        f"Detector: `{summary['method']}`, decision threshold {summary['threshold']:g}, "
        f"smoothing {'on' if summary['smooth'] else 'off'}.  {summary['frames']} labelled frames, "
        f"{overall.total} tiles ({overall.tp + overall.fn} labelled cumuliform).",
        "",
        "## Confusion matrix (like the paper's Table 6)",
        "",
        confusion_table(all_rows),
        "",
        "## Metrics (like the paper's Table 7)",
        "",
        metrics_table(all_rows),
        "",
        "## By condition (frame mean brightness; sun or glare in view)",
        "",
        metrics_table(conditions, "Condition"),
        "",
        "## Plots",
        "",
    ]
    if summary.get("protocol"):
        parts[3:3] = ["", f"Protocol: {summary['protocol']}."]
    parts += [f"![{p.stem}]({p.name})" for p in plots]
    return "\n".join(parts) + "\n"
