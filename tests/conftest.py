"""Shared fixtures. Stray model downloads fail at once; figures render off screen.

Drake 1.51.1 cannot construct any ``Parser`` under ``DRAKE_ALLOW_NETWORK=meshcat`` (its default
package map registers the remote ``drake_models`` package and refuses), so the package map is
allowed too; :func:`fallplan.room.scene.configure_parser` drops ``drake_models``, and
``test_scene.py`` checks that a ``package://drake_models`` URL fails at once.
"""

import os

os.environ["DRAKE_ALLOW_NETWORK"] = "meshcat:package_map"
os.environ.setdefault("MPLBACKEND", "Agg")

from pathlib import Path

import pytest

from fallplan import room_path
from fallplan.room import load_room

REFERENCE_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "room2"


@pytest.fixture(scope="session")
def room2():
    return load_room(room_path("room2"))


@pytest.fixture(scope="session")
def room_outboard():
    return load_room(room_path("outboard"))


@pytest.fixture(scope="session")
def reference_dir():
    if not (REFERENCE_DIR / "room2_baseline_scores_50x50.csv").is_file():
        pytest.skip(f"the authors' reference grid is not at {REFERENCE_DIR} (it ships in ../shared)")
    return REFERENCE_DIR


@pytest.fixture(scope="session")
def bed_r_fields(tmp_path_factory, room2):
    """Motion models trained on a small generated Bed_R dataset (Toilet and Main Door, unaided and aided).

    Returns the model folder, the cached fields by mode and the goal positions.
    """
    from fallplan.patient.dataset import load_dataset
    from fallplan.patient.generate import generate_dataset
    from fallplan.prediction import CachedField
    from fallplan.prediction.training import load_models, train_models

    work = tmp_path_factory.mktemp("bed_r")
    generate_dataset(
        room_path("room2"),
        work / "data",
        pairs="Bed_R:Toilet,Bed_R:Main Door",
        per_pair=6,
        mode="both",
        seed=2,
        workers=2,
        progress=False,
    )
    goal_xy = {p.name: p.goal.pose.xy for p in room2.places if p.goal is not None}
    train_models(load_dataset(work / "data"), goal_xy, work / "models")
    _, models = load_models(work / "models")
    lower, upper = room2.bounds
    fields = {mode: CachedField(model, lower, upper, 0.05) for mode, model in models.items()}
    return work / "models", fields, goal_xy
