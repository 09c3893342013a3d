"""Train the unaided and aided motion models of a dataset and keep them in a model folder.

``MODEL_DIR/models.yaml`` names the dataset, its room's SHA-256 and the settings;
``unaided.{npz,yaml}`` and ``aided.{npz,yaml}`` hold each mode's per-goal GPs, and
``field_unaided.npz`` and ``field_aided.npz`` their cached fields over the room (when the room's
extent was given), so that planning starts without predicting the GPs over the grid. A folder
without them (trained before, or for another grid) still works: :func:`load_fields` builds them.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import yaml

from fallplan.errors import FallplanError
from fallplan.io import atomic_path, read_yaml, reading
from fallplan.patient.dataset import Dataset
from fallplan.prediction.field import CachedField
from fallplan.prediction.motion_model import MotionModel

#: The grid spacing (m) of the fields planning uses.
FIELD_RESOLUTION_M = 0.05


def train_models(
    dataset: Dataset,
    goal_positions: dict,
    out: str | Path,
    max_points: int = 600,
    prior_mean: str = "zero",
    seed: int = 0,
    validation_fraction: float = 0.0,
    bounds=None,
    room=None,
) -> dict:
    """Fit and save one MotionModel per mode present in the dataset's training split.

    ``validation_fraction`` of each goal's walks calibrate the models (see :class:`MotionModel`);
    with the ``room`` too, the unaided model's density of a position (``position_scale_``,
    ``position_floor_m2_``, ``position_dof_``, ``position_floor_finished_m2_`` and
    ``position_floor_finished_slope_m2_``) is learned on them
    (:func:`fallplan.prediction.evaluation.calibrate_position_density`, the room rule and the
    dataset's generator timeline). With ``bounds`` (the room's lower and upper corners), each
    model's :class:`CachedField` at ``FIELD_RESOLUTION_M`` is saved beside it.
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
        if room is not None and not aided and validation_fraction > 0:
            _calibrate_density(model, dataset, room, goal_positions)
        model.save(out, name)
        if bounds is not None:
            CachedField(model, *bounds, FIELD_RESOLUTION_M).save(_field_path(out, name), _model_sha256(out, name))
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


def _calibrate_density(model: MotionModel, dataset: Dataset, room, goal_positions: dict) -> None:
    from fallplan.prediction.evaluation import calibrate_position_density
    from fallplan.prediction.free_space import FreeSpace
    from fallplan.prediction.sampler import ActivityTimeline

    generator = dataset.manifest.get("generator") or {}
    density = calibrate_position_density(
        CachedField(model, *room.bounds, FIELD_RESOLUTION_M),
        model.validation_walks_,
        room.goal_sets,
        goal_positions,
        free_space=FreeSpace(room),
        activities=ActivityTimeline.from_generator(generator, room) if generator else None,
        goal_jitter=float(generator.get("jitter", 0.0)),
        seed=model.seed,
    )
    if density is not None:
        model.position_scale_, model.position_floor_m2_, model.position_dof_ = density[:3]
        model.position_floor_finished_m2_, model.position_floor_finished_slope_m2_ = density[3:]


def load_models(directory: str | Path) -> tuple[dict, dict[str, MotionModel]]:
    """The description and the motion models (by mode name) of a model folder."""
    directory = Path(directory)
    path = directory / "models.yaml"
    if not path.is_file():
        raise FallplanError(f"{directory}: not a model folder (models.yaml is missing)")
    description = read_yaml(path, "the model description")
    with reading(path, "the model description"):
        modes = list(description["modes"])
    return description, {name: MotionModel.load(directory, name) for name in modes}


def load_fields(directory: str | Path, models: dict[str, MotionModel], lower, upper, resolution=FIELD_RESOLUTION_M):
    """The :class:`CachedField` of each model (by mode name) of a model folder over ``lower``..``upper``.

    A field saved at training is used when it was computed from the model file now in the folder
    and on the same grid; otherwise (an older folder, another grid) it is built from the model.
    """
    directory = Path(directory)
    fields = {}
    for name, model in models.items():
        path = _field_path(directory, name)
        if path.is_file():
            field, source = CachedField.load(path)
            if source == _model_sha256(directory, name) and field.covers(lower, upper, resolution):
                fields[name] = field
                continue
        fields[name] = CachedField(model, lower, upper, resolution)
    return fields


def _field_path(directory: Path, name: str) -> Path:
    return Path(directory) / f"field_{name}.npz"


def _model_sha256(directory: Path, name: str) -> str:
    return hashlib.sha256((Path(directory) / f"{name}.npz").read_bytes()).hexdigest()
