"""Cached fields are saved with the models at training and read back instead of rebuilt."""

import shutil

import numpy as np
import pytest

from fallplan.errors import FallplanError
from fallplan.patient.dataset import load_dataset
from fallplan.prediction import CachedField
from fallplan.prediction.training import _model_sha256, load_fields, load_models, train_models


def assert_same_field(a, b):
    assert a.goals == b.goals and a.shape == b.shape and a.resolution == b.resolution
    np.testing.assert_array_equal(a.lower, b.lower)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.variance, b.variance)


def test_training_saves_the_fields_and_loading_reads_them(tmp_path, room2, bed_r_fields):
    models_dir, built, goal_xy = bed_r_fields
    dataset = load_dataset(models_dir.parent / "data")
    train_models(dataset, goal_xy, tmp_path / "models", bounds=room2.bounds)
    assert (tmp_path / "models" / "field_unaided.npz").is_file()
    _, models = load_models(tmp_path / "models")
    loaded = load_fields(tmp_path / "models", models, *room2.bounds)
    for mode in ("unaided", "aided"):
        assert_same_field(loaded[mode], built[mode])  # training is seeded: the same models


def test_folders_without_fields_and_stale_fields_are_rebuilt(tmp_path, room2, bed_r_fields):
    models_dir, built, _ = bed_r_fields
    folder = tmp_path / "models"
    shutil.copytree(models_dir, folder)
    _, models = load_models(folder)
    assert_same_field(load_fields(folder, models, *room2.bounds)["aided"], built["aided"])
    # A field saved from another model (here: the unaided one under the aided name) is not used.
    built["unaided"].save(folder / "field_aided.npz", source_sha256="not the aided model")
    assert_same_field(load_fields(folder, models, *room2.bounds)["aided"], built["aided"])
    # Nor one of this model on another grid.
    coarse = CachedField(models["aided"], *room2.bounds, 0.2)
    assert not coarse.covers(*room2.bounds, 0.05)
    coarse.save(folder / "field_aided.npz", source_sha256=_model_sha256(folder, "aided"))
    assert load_fields(folder, models, *room2.bounds, resolution=0.2)["aided"].shape == coarse.shape
    assert_same_field(load_fields(folder, models, *room2.bounds)["aided"], built["aided"])


def test_a_broken_field_file_is_an_error(tmp_path):
    (tmp_path / "field.npz").write_bytes(b"not an npz")
    with pytest.raises(FallplanError, match=r"field\.npz"):
        CachedField.load(tmp_path / "field.npz")


def test_the_density_of_a_position_is_saved_with_the_field(tmp_path, bed_r_fields):
    """A field keeps its density's parameters through save and load; one saved without the finished
    components' slope (models from before it) reads back None, which the evaluation takes as the
    finished samples' spread plus their floor."""
    _, built, _ = bed_r_fields
    built["unaided"].save(tmp_path / "field.npz")
    field, _ = CachedField.load(tmp_path / "field.npz")  # a copy: the fixture's field stays as it is
    assert field.position_floor_finished_slope is None  # bed_r_fields is trained without the room
    density = {"position_floor": 2e-4, "position_scale": 0.9, "position_dof": 5.5}
    density |= {"position_floor_finished": 4e-4, "position_floor_finished_slope": 5e-3}
    density |= {"position_scale_exponent": 0.5}
    assert field.position_scale_exponent == 0.0  # one scale everywhere until it is learned
    for name, value in density.items():
        setattr(field, name, value)
    field.save(tmp_path / "learned.npz")
    loaded, _ = CachedField.load(tmp_path / "learned.npz")
    assert {name: getattr(loaded, name) for name in density} == density
    assert_same_field(loaded, built["unaided"])
