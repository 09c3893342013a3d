"""Shared fixtures. Stray model downloads fail at once; figures render off screen.

Drake 1.51.1 cannot construct any ``Parser`` under ``DRAKE_ALLOW_NETWORK=meshcat`` (its default
package map registers the remote ``drake_models`` package and refuses), so the package map is
allowed too; :func:`fallplan.room.scene.configure_parser` drops ``drake_models``, and
``test_scene.py`` checks that a ``package://drake_models`` URL fails at once.
"""

import os

os.environ["DRAKE_ALLOW_NETWORK"] = "meshcat:package_map"
os.environ.setdefault("MPLBACKEND", "Agg")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from fallplan import room_path  # noqa: E402
from fallplan.room import load_room  # noqa: E402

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
