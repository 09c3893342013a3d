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

import numpy as np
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
    ``position_floor_m2_``, ``position_dof_``, ``position_floor_finished_m2_``,
    ``position_floor_finished_slope_m2_`` and ``position_scale_exponent_``) is learned on them and on
    the cross-fitted folds of the rest of the training walks (:func:`cross_fitted_folds`;
    :func:`fallplan.prediction.evaluation.calibrate_position_density`, the room rule and the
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
            _calibrate_density(model, by_goal, dataset, room, goal_positions)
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


def _calibrate_density(model: MotionModel, by_goal: dict, dataset: Dataset, room, goal_positions: dict) -> None:
    """Learn the model's density of a position on its validation walks and on the cross-fitted folds
    of the rest of its training walks (:func:`cross_fitted_folds`)."""
    from fallplan.prediction.evaluation import calibrate_position_density
    from fallplan.prediction.free_space import FreeSpace
    from fallplan.prediction.sampler import ActivityTimeline

    generator = dataset.manifest.get("generator") or {}
    folds = [(CachedField(model, *room.bounds, FIELD_RESOLUTION_M), model.validation_walks_)]
    folds += [
        (CachedField(fold_model, *room.bounds, FIELD_RESOLUTION_M), walks)
        for fold_model, walks in cross_fitted_folds(model, by_goal, goal_positions)
    ]
    density = calibrate_position_density(
        folds,
        room.goal_sets,
        goal_positions,
        free_space=FreeSpace(room),
        activities=ActivityTimeline.from_generator(generator, room) if generator else None,
        goal_jitter=float(generator.get("jitter", 0.0)),
        seed=model.seed,
    )
    if density is not None:
        model.position_scale_, model.position_floor_m2_, model.position_dof_ = density[:3]
        model.position_floor_finished_m2_, model.position_floor_finished_slope_m2_ = density[3:5]
        model.position_scale_exponent_ = density[5]


def cross_fitted_folds(model: MotionModel, by_goal: dict, goal_positions: dict) -> list[tuple[MotionModel, dict]]:
    """(motion model, the walks it has not seen by goal) for each further fold of ``model``'s training walks.

    ``model`` (fitted on ``by_goal`` with a ``validation_fraction``) holds its validation walks out of
    its GPs; the rest of each goal's walks are split, in an order drawn from ``model.seed``, into
    ``round(1 / validation_fraction) - 1`` folds of about the same size. Each fold's model is fitted
    as ``model`` is (the same settings, its step noise calibrated on the fold it leaves out) on all of
    the goal's walks but that fold, so that every training walk is predicted once by a model that has
    not seen it: the density of a position has about 1 / ``validation_fraction`` times the held-out
    walks to learn from, where the validation split alone left its fit to a few dozen walks.
    """
    count = int(round(1 / model.validation_fraction)) - 1 if model.validation_fraction > 0 else 0
    rng = np.random.default_rng(np.random.SeedSequence(model.seed).spawn(2)[1])
    parts = {}
    for goal, walks in by_goal.items():
        held = {id(w) for w in model.validation_walks_.get(goal, [])}
        rest = [w for w in walks if id(w) not in held]
        parts[goal] = (
            [[rest[k] for k in part] for part in np.array_split(rng.permutation(len(rest)), count)] if held else []
        )
    folds = []
    for k in range(count):
        unseen = {goal: split[k] for goal, split in parts.items() if split and split[k]}
        if not unseen:
            continue
        training = {
            goal: [w for w in walks if all(w is not u for u in unseen.get(goal, []))] for goal, walks in by_goal.items()
        }
        fold_model = MotionModel(
            max_points=model.max_points, prior_mean=model.prior_mean, seed=model.seed, n_restarts=model.n_restarts
        ).fit(training, goal_positions)
        folds.append((fold_model.calibrate(unseen), unseen))
    return folds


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
