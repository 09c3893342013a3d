"""Experiment figures: fall-score distributions per start (paper Fig. 4) and mean / CVaR bars (Fig. 5)."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fallplan.io import atomic_path


def _save(figure, path: Path) -> None:
    with atomic_path(path, suffix=".png") as temporary:
        figure.savefig(temporary, dpi=120, format="png")
    plt.close(figure)


def experiment_figures(out: str | Path) -> list[Path]:
    """PNG figures of an experiment folder (``points.csv``, ``summary.csv``) into ``out/figures``."""
    out = Path(out)
    with open(out / "points.csv") as handle:
        points = list(csv.DictReader(handle))
    with open(out / "summary.csv") as handle:
        summary = list(csv.DictReader(handle))
    starts = list(dict.fromkeys(r["start"] for r in summary))
    methods = list(dict.fromkeys(r["method"] for r in summary))
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    written = []
    scores = np.array([float(p["score"]) for p in points])
    bins = np.linspace(np.floor(scores.min()), np.ceil(scores.max()), 30)
    for start in starts:
        figure, axes = plt.subplots(figsize=(6.4, 4.0))
        for method in methods:
            z = [float(p["score"]) for p in points if p["start"] == start and p["method"] == method]
            axes.hist(z, bins=bins, density=True, histtype="step", linewidth=1.6, label=method)
        axes.set(
            xlabel="fall score along the executed path",
            ylabel="density",
            title=f"Fall-score distribution, start {start}",
        )
        axes.legend()
        figure.tight_layout()
        written.append(figures / f"distribution_{start.replace(' ', '_')}.png")
        _save(figure, written[-1])
    figure, axes = plt.subplots(1, 2, figsize=(10, 4.0))
    width = 0.8 / len(methods)
    for panel, (column, label) in zip(axes, (("mean", "mean fall score"), ("cvar_30", "CVaR (worst 30 %)"))):
        for m, method in enumerate(methods):
            rows = [next(r for r in summary if r["start"] == s and r["method"] == method) for s in starts]
            value = np.array([float(r[column]) for r in rows])
            low_key, high_key = ("mean_low", "mean_high") if column == "mean" else ("cvar_low", "cvar_high")
            error = np.array([[v - float(r[low_key]), float(r[high_key]) - v] for v, r in zip(value, rows)]).T
            panel.bar(np.arange(len(starts)) + m * width, value, width, yerr=error, capsize=2, label=method)
        panel.set_xticks(np.arange(len(starts)) + 0.4 - width / 2, starts)
        panel.set(ylabel=label)
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    written.append(figures / "mean_and_cvar.png")
    _save(figure, written[-1])
    return written
