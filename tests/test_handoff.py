"""Hand-off scores of a real prediction on room2, and the objective on them."""

import numpy as np
import pytest

from fallplan.fallrisk import STANDING, WALKING, FallRiskModel
from fallplan.planning.handoff import aided_continuations, handoff_scores, walk_ends
from fallplan.planning.handoff_rule import line_of_sight_for
from fallplan.planning.objective import (
    HandoffScores,
    ObjectiveConfig,
    evaluate_candidates,
    no_intervention_cost,
)
from fallplan.prediction import IntentEstimator, TrajectorySampler
from fallplan.prediction.free_space import FreeSpace
from fallplan.prediction.sampler import step_kinematics


@pytest.fixture(scope="module")
def setup(bed_r_fields, room2):
    _, fields, goal_xy = bed_r_fields
    estimator = IntentEstimator(room2.goals_of("Bed_R"))
    start = room2.place("Bed_R").start.pose.xy
    free_space = FreeSpace(room2)
    sampler = TrajectorySampler(fields["unaided"], goal_xy, samples_per_goal=10, horizon=12, free_space=free_space)
    prediction = sampler.sample(start, estimator.as_dict(), seed=0)
    model = FallRiskModel(room2)
    scores = handoff_scores(prediction, model, fields["aided"], goal_xy, dt=0.5, seed=0, free_space=free_space)
    return prediction, scores, model, free_space


def test_continuations_obey_the_room(setup, bed_r_fields):
    prediction, _, _, free_space = setup
    _, fields, goal_xy = bed_r_fields
    positions, standing = aided_continuations(
        prediction, fields["aided"], goal_xy, np.random.default_rng(1), free_space=free_space
    )
    S, H1 = prediction.positions.shape[:2]
    assert positions.shape == (S * H1, H1, 2)
    np.testing.assert_array_equal(positions[:, 0], prediction.positions.reshape(-1, 2))
    assert free_space.violations(positions) == (0, 0)
    assert standing[:, -1].mean() > 0.2  # the walker-aided patient reaches the goal and stands


def test_shapes_and_the_hand_off_step(setup):
    prediction, scores, model, _ = setup
    S, H1 = prediction.positions.shape[:2]
    assert scores.unaided.shape == (S, H1) and scores.aided.shape == (S, H1, H1)
    k, i = 3, 4
    expected = model.score_points(
        prediction.positions[k, i][None], aided=True, activity=0 if prediction.activities[k, i] == 0 else 3
    )
    assert scores.aided[k, i, i] == pytest.approx(expected[0])
    assert np.all(np.isfinite(scores.aided)) and np.all(np.isfinite(scores.unaided))


def test_a_reachable_walker_lowers_the_objective(setup, room2):
    prediction, scores, _, _ = setup
    config = ObjectiveConfig(metric="mean_cvar")
    baseline = no_intervention_cost(scores, config)
    on_path = prediction.positions[:, 2].mean(axis=0)
    candidates = np.array([[*on_path, 1.0], [9.0, 9.0, 1.0]])
    values = evaluate_candidates(scores, candidates, config, sight=line_of_sight_for(room2))
    assert values[0] < baseline
    assert values[1] == pytest.approx(baseline)


@pytest.fixture(scope="module")
def robot(room2):
    from fallplan.robot import RobotReach
    from fallplan.room import RoomGeometry

    return RobotReach(room2, room2.robot_starts[0].robot), RoomGeometry(room2)


def test_planners(setup, robot):
    from fallplan.planning.planners import (
        CEMPlanner,
        DeterministicPlanner,
        NoIntervention,
    )

    prediction, scores, _, _ = setup
    reach, geometry = robot
    assert NoIntervention().plan(scores, reach, geometry) is None
    for metric in ("expected", "cvar", "mean_cvar"):
        plan = CEMPlanner(metric).plan(scores, reach, geometry, seed=1)
        assert plan is not None and plan.evaluations <= 2000
        assert plan.cost <= plan.no_intervention_cost + 1e-9
        assert reach.feasible(plan.xyt[None])[0] and geometry.in_free_space(plan.xyt[None, :2])[0]
        again = CEMPlanner(metric).plan(scores, reach, geometry, seed=1)
        np.testing.assert_array_equal(plan.xyt, again.xyt)
    baseline = DeterministicPlanner().plan(scores, reach, geometry)
    assert baseline is not None and baseline.t in prediction.times
    assert baseline.cost <= baseline.no_intervention_cost + 1e-9


def test_aided_scores_are_the_continuations_scored_point_by_point(setup, bed_r_fields):
    """The hand-off scores score each continuation's points as its path has them: the turn rate of
    :func:`step_kinematics`, standing from arrival (the same draws, seed for seed)."""
    prediction, _, model, free_space = setup
    _, fields, goal_xy = bed_r_fields
    S, H1 = prediction.positions.shape[:2]
    for rule in (None, free_space):
        scores = handoff_scores(prediction, model, fields["aided"], goal_xy, dt=0.5, seed=3, free_space=rule)
        positions, standing = aided_continuations(
            prediction, fields["aided"], goal_xy, np.random.default_rng(3), free_space=rule
        )
        _, _, turn_rate = step_kinematics(positions, 0.5, heading=None)
        along = model.score_points(
            positions.reshape(-1, 2),
            aided=True,
            activity=np.where(standing, STANDING, WALKING).ravel(),
            turn_rate=turn_rate.ravel(),
        ).reshape(S, H1, H1)
        ends = walk_ends(prediction, goal_xy, 0.2)
        for i in range(H1):
            walking = ends >= i  # a hand-off after the walk's end is scored as none (the next test)
            np.testing.assert_array_equal(scores.aided[walking, i, i:], along[walking, i, : H1 - i])
            np.testing.assert_array_equal(scores.aided[~walking, i, i:], scores.unaided[~walking, i:])
            np.testing.assert_array_equal(scores.aided[:, i, :i], 0.0)


def test_a_walker_that_comes_after_the_walk_has_ended_changes_nothing(bed_r_fields, room2):
    """Samples that have reached the door and stand there to the horizon cannot gain from a walker placed later."""
    _, fields, goal_xy = bed_r_fields
    free_space = FreeSpace(room2)
    sampler = TrajectorySampler(fields["unaided"], goal_xy, samples_per_goal=10, horizon=16, free_space=free_space)
    door = np.asarray(goal_xy["Main Door"], dtype=float)
    start = door + [-0.1, 0.6]
    assert free_space.violations(start[None, None]) == (0, 0)
    prediction = sampler.sample(start, {"Main Door": 1.0, "Toilet": 0.0}, seed=0)
    model = FallRiskModel(room2)
    scores = handoff_scores(prediction, model, fields["aided"], goal_xy, dt=0.5, seed=0, free_space=free_space)
    H1 = scores.unaided.shape[1]
    ends = walk_ends(prediction, goal_xy, 0.2)
    ended = np.flatnonzero((prediction.weights > 0) & (ends < H1 - 2))
    assert len(ended) >= 5  # most door samples have arrived well before the horizon
    for k in ended:
        for i in range(ends[k] + 1, H1):
            np.testing.assert_array_equal(scores.aided[k, i, i:], scores.unaided[k, i:])
    weights = np.zeros_like(prediction.weights)
    weights[ended] = 1.0
    arrived = HandoffScores(scores.positions, scores.times, weights, scores.unaided, scores.aided)
    config = ObjectiveConfig(metric="mean_cvar")
    late = int(ends[ended].max()) + 1
    at_the_door = np.array([[*door, prediction.times[late]]])
    value = evaluate_candidates(arrived, at_the_door, config, sight=line_of_sight_for(room2))[0]
    assert value == pytest.approx(no_intervention_cost(arrived, config))
