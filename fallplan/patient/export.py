"""Export a dataset as text: ETH/UCY ``frame agent x y`` or one CSV row per sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fallplan.errors import ConfigError
from fallplan.fallrisk import ACTIVITY_NAMES
from fallplan.io import atomic_path
from fallplan.patient.dataset import Dataset

FORMATS = ("ethucy", "points")


def export_csv(dataset: Dataset, path: str | Path, fmt: str = "ethucy", split: str | None = None) -> int:
    """Write the dataset (or one split) as text; returns the number of rows written.

    ``ethucy``: tab-separated ``frame agent x y`` as read by trajectory-prediction tools (Social
    GAN, Trajectron++). Each trajectory is one agent; agents follow one another in time (the
    next agent's first frame comes after the previous agent's last), so that no tool mistakes
    independent trajectories for a crowd. ``points``: a CSV with a header and every field.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    indices = dataset.select(split=split)
    rows = 0
    with atomic_path(path) as temporary, open(temporary, "w") as handle:
        if fmt == "points":
            handle.write("trajectory,task,start,goal,aided,split,t,x,y,heading,speed,turn_rate,activity\n")
        frame = 0
        for agent, k in enumerate(indices):
            trajectory = dataset.trajectory(k)
            if fmt == "ethucy":
                for x, y in trajectory.xy:
                    handle.write(f"{frame}\t{agent}\t{x:.4f}\t{y:.4f}\n")
                    frame += 1
                frame += 1
            else:
                meta = trajectory.metadata
                prefix = (
                    f"{k},{meta['task']},{trajectory.start},{trajectory.goal},{int(trajectory.aided)},{meta['split']}"
                )
                handle.writelines(
                    f"{prefix},{trajectory.t[i]:.3f},{trajectory.xy[i, 0]:.4f},{trajectory.xy[i, 1]:.4f},"
                    f"{trajectory.heading[i]:.4f},{trajectory.speed[i]:.4f},{trajectory.turn_rate[i]:.4f},"
                    f"{ACTIVITY_NAMES[int(trajectory.activity[i])]}\n"
                    for i in range(len(trajectory))
                )
            rows += len(trajectory)
    return rows


def ethucy_agents(path: str | Path) -> dict[int, np.ndarray]:
    """Read an ``ethucy`` export back: agent -> (T, 2) positions."""
    data = np.loadtxt(path, delimiter="\t", ndmin=2)
    return {int(a): data[data[:, 1] == a][:, 2:4] for a in np.unique(data[:, 1])}
