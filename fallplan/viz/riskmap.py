"""A heat map of a room's baseline fall score, with the room outline, furniture and doors."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon

from fallplan.fallrisk import FallRiskModel
from fallplan.io import atomic_path

BASELINE_COLOR_RANGE = (0.4, 1.5)


def plot_risk_map(model: FallRiskModel, path: str | Path, title: str | None = None) -> None:
    """Save the baseline fall-score map of ``model`` as a PNG (atomically)."""
    room = model.room
    grid = model.grid
    layers = model.grid_layers()
    baseline = np.ma.masked_where((layers.baseline == 0) | layers.occupied, layers.baseline)
    figure, axes = plt.subplots(figsize=(6.4, 6.4))
    half = 0.5 * grid.resolution
    extent = (grid.xs[0] - half, grid.xs[-1] + half, grid.ys[0] - half, grid.ys[-1] + half)
    image = axes.imshow(
        baseline.T,
        origin="lower",
        extent=extent,
        cmap="RdYlGn_r",
        vmin=BASELINE_COLOR_RANGE[0],
        vmax=BASELINE_COLOR_RANGE[1],
        interpolation="nearest",
    )
    for area in room.areas:
        axes.add_patch(Polygon(area.polygon, closed=True, fill=False, edgecolor="black", linewidth=1.5))
    for item in room.furniture:
        axes.add_patch(Polygon(item.polygon, closed=True, facecolor="0.55", edgecolor="0.2", alpha=0.85))
    for wall in room.walls:
        axes.add_patch(Polygon(wall.polygon, closed=True, facecolor="0.15", edgecolor="0.15"))
    for door in room.doors:
        axes.add_patch(
            Polygon(door.polygon, closed=True, fill=False, edgecolor="tab:blue", linestyle="--", linewidth=1.2)
        )
    lower, upper = room.bounds
    margin = 0.3
    axes.set_xlim(lower[0] - margin, upper[0] + margin)
    axes.set_ylim(lower[1] - margin, upper[1] + margin)
    axes.set_aspect("equal")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_title(title or f"{room.name}: baseline fall score ({grid.resolution:g} m grid)")
    figure.colorbar(image, ax=axes, shrink=0.8, label="baseline fall score B")
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=120, bbox_inches="tight", format="png")
    plt.close(figure)
