"""Train the unaided and aided motion models of a dataset and keep them in a model folder.

``MODEL_DIR/models.yaml`` names the dataset, its room's SHA-256 and the settings;
``unaided.{npz,yaml}`` and ``aided.{npz,yaml}`` hold each mode's per-goal GPs.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from fallplan.errors import FallplanError
from fallplan.io import atomic_path
from fallplan.patient.dataset import Dataset
from fallplan.prediction.motion_model import MotionModel


def train_models(
    dataset: Dataset,
    goal_positions: dict,
    out: str | Path,
    max_points: int = 600,
    prior_mean: str = "zero",
    seed: int = 0,
    validation_fraction: float = 0.0,
) -> dict:
    """Fit and save one MotionModel per mode present in the dataset's training split.

    ``validation_fraction`` of each goal's walks calibrate the models (see :class:`MotionModel`).
    """
    out = Path(out)
    trained = {}
    for aided, name in ((False, "unaided"), (True, "aided")):
        indices = dataset.select(split="train", aided=aided)
        if not indices:
            continue
        goals = sorted({dataset.trajectory(k).goal for k in indices})
        by_goal = {g: dataset.trajectories(split="train", aided=aided, goal=g) for g in goals}
        model = MotionModel(
            max_points=max_points, prior_mean=prior_mean, seed=seed, validation_fraction=validation_fraction
        ).fit(by_goal, goal_positions)
        model.save(out, name)
        trained[name] = goals
    if not trained:
        raise FallplanError(f"{dataset.path}: the dataset has no training trajectories")
    description = {
        "dataset": str(dataset.path),
        "room_sha256": dataset.manifest.get("room_sha256"),
        "room_name": dataset.manifest.get("room_name"),
        "modes": trained,
        "max_points": max_points,
        "prior_mean": prior_mean,
        "seed": seed,
    }
    with atomic_path(out / "models.yaml") as temporary:
        temporary.write_text(yaml.safe_dump(description, sort_keys=False))
    return description


def load_models(directory: str | Path) -> tuple[dict, dict[str, MotionModel]]:
    """The description and the motion models (by mode name) of a model folder."""
    directory = Path(directory)
    path = directory / "models.yaml"
    if not path.is_file():
        raise FallplanError(f"{directory}: not a model folder (models.yaml is missing)")
    description = yaml.safe_load(path.read_text())
    return description, {name: MotionModel.load(directory, name) for name in description["modes"]}
