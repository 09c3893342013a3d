"""The fall-score model against the authors' grid, the per-cell loop, and the motion factors."""

import sys
from pathlib import Path

import numpy as np
import pytest

from fallplan.fallrisk import (
    SIT_TO_STAND,
    STAND_TO_SIT,
    STANDING,
    WALKING,
    FallRiskModel,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from loop_fallrisk import baseline_grid_loop

LAYER_FILES = {
    "baseline": "room2_baseline_scores_50x50.csv",
    "support": "room2_scores_support.csv",
    "floor": "room2_scores_floor.csv",
    "door": "room2_scores_door.csv",
    "light": "room2_scores_light.csv",
}


@pytest.fixture(scope="module")
def model2(room2):
    return FallRiskModel(room2, resolution=0.2)


@pytest.mark.parametrize("layer", sorted(LAYER_FILES))
def test_reproduces_the_authors_layers(model2, reference_dir, layer):
    expected = np.loadtxt(reference_dir / LAYER_FILES[layer], delimiter=",")
    actual = getattr(model2.grid_layers(), layer)
    assert actual.shape == expected.shape == (50, 50)
    # The authors' files carry six decimals: equal on every cell once rounded the same way.
    assert np.max(np.abs(np.round(actual, 6) - expected)) <= 1e-9
    assert np.max(np.abs(actual - expected)) <= 5e-7 + 1e-12


def test_external_support_points_as_the_authors(model2):
    assert len(model2.support_points) == 154
    assert set(np.unique(model2.support_levels)) <= {f.support for f in model2.room.furniture}


@pytest.mark.parametrize("room_name, resolution", [("room2", 0.1), ("room_outboard", 0.2), ("room_outboard", 0.15)])
def test_vectorised_equals_per_cell_loop(request, room_name, resolution):
    room = request.getfixturevalue(room_name)
    fast = FallRiskModel(room, resolution).baseline_grid()
    slow = np.array(baseline_grid_loop(room, resolution))
    assert fast.shape == slow.shape
    assert np.max(np.abs(fast - slow)) <= 1e-12
    assert (fast > 0).sum() > 100


def test_arbitrary_points_agree_with_the_grid(model2):
    points = model2.grid.points()
    np.testing.assert_array_equal(model2.baseline(points).reshape(model2.grid.shape), model2.baseline_grid())


def test_baseline_regions(model2, room2):
    bed = next(f for f in room2.furniture if f.name == "bed")
    on_bed, off_floor, in_room = bed.polygon.mean(axis=0), [1.0, 1.0], [5.5, 4.2]
    values = model2.baseline(np.array([on_bed, off_floor, in_room]))
    assert values[0] == pytest.approx(0.1)
    assert values[1] == 0.0
    assert 0.4 < values[2] < 1.5


def test_outboard_room_has_its_own_map(room_outboard):
    model = FallRiskModel(room_outboard, resolution=0.1)
    grid = model.baseline_grid()
    assert model.grid.shape == (40, 54)  # the default extent is the room's bounding box
    bathroom = model.baseline(np.array([[1.2, 4.3]]))[0]
    main_room = model.baseline(np.array([[2.0, 0.8]]))[0]
    assert bathroom > 0 and main_room > 0
    assert (grid == 0.1).sum() > 0


class TestMotionFactors:
    def test_walker_factor(self, model2):
        point = np.array([[5.5, 4.2]])
        b = model2.baseline(point)[0]
        unaided = model2.score_points(point, aided=False, activity=STANDING, raw=True)[0]
        aided = model2.score_points(point, aided=True, activity=STANDING, raw=True)[0]
        assert unaided == pytest.approx(b)
        assert aided == pytest.approx(0.8 * b)

    def test_low_scores_become_one(self, model2):
        assert model2.score_product(0.1, activity=STANDING) == 1.0
        assert model2.score_product(0.0, activity=STANDING) == 1.0
        assert model2.score_product(0.35, aided=True, activity=STANDING) == 1.0  # 0.28 <= 0.3

    def test_activity_factors(self, model2):
        factors = [model2.score_product(1.0, activity=a) for a in (WALKING, SIT_TO_STAND, STAND_TO_SIT, STANDING)]
        np.testing.assert_allclose(factors, [1.2, 1.05, 1.1, 1.0])

    def test_turning_factor_uses_turn_rate(self, model2):
        rates = np.array([0.0, 0.1, 0.3, -0.3, 0.5, -2.0])
        product = model2.score_product(np.ones(6), activity=STANDING, turn_rate=rates)
        np.testing.assert_allclose(product, [1.0, 1.0, 1.2, 1.2, 1.4, 1.4])

    def test_scaled_score(self, model2):
        point = np.array([[5.5, 4.2]])
        raw = model2.score_points(point, activity=WALKING, turn_rate=0.3, raw=True)
        np.testing.assert_allclose(model2.score_points(point, activity=WALKING, turn_rate=0.3), 10 * raw - 5)

    def test_vectorised_over_a_trajectory(self, model2):
        xy = np.column_stack([np.linspace(5.5, 4.8, 8), np.linspace(4.2, 2.9, 8)])
        activity = np.array([SIT_TO_STAND] + [WALKING] * 6 + [STAND_TO_SIT])
        aided = np.array([False] * 4 + [True] * 4)
        scores = model2.score_points(xy, aided=aided, activity=activity, turn_rate=np.zeros(8))
        assert scores.shape == (8,)
        expected = [model2.score_points(xy[k : k + 1], aided=aided[k], activity=activity[k])[0] for k in range(8)]
        np.testing.assert_allclose(scores, expected)


def test_resolution_must_be_positive(room2):
    with pytest.raises(ValueError, match="resolution"):
        FallRiskModel(room2, resolution=0.0)
