"""Headings and turn rates of predicted samples: the generator's heading rule on the sampled path."""

import numpy as np

from fallplan.fallrisk import STANDING, WALKING
from fallplan.patient.activities import MIN_STEP_M, motion_headings, step_headings, walking_points
from fallplan.prediction import CachedField, TrajectorySampler
from fallplan.prediction.sampler import ActivityTimeline
from fallplan.trajectory import wrap_angle


class _DriftingSteps:
    """A motion model of one goal far to the right: every step (0.25, 0) m with 0.04 m spread per axis,
    its deviations persistent (rho 0.9): each sample drifts off the mean's line at its own angle."""

    goals_ = ("G",)
    step_correlation_ = 0.9

    def predict_step(self, goal, xy):
        return np.tile([0.25, 0.0], (len(xy), 1)), np.full((len(xy), 2), 0.04)


def test_samples_face_where_they_walk_and_do_not_turn_with_the_noise_of_a_step():
    """The walks face their next step (the generator's rule); so do the samples, along their own
    sampled path: a sample drifting off the mean step's line faces where it goes over its next two
    steps, within a quarter of the spread of those directions, and a single step's noise does not turn it (far fewer of
    its points turn faster than 0.2 rad/s than the directions of its raw steps do)."""
    field = CachedField(_DriftingSteps(), (-1.0, -3.0), (8.0, 3.0), 0.1)
    timeline = ActivityTimeline(2.0, 2.0, 0.8, {"G": 0.0}, frozenset())
    sampler = TrajectorySampler(field, {"G": np.array([7.5, 0.0])}, 200, 16, activities=timeline)
    prediction = sampler.sample(np.array([0.0, 0.0]), {"G": 1.0}, seed=0, previous_xy=np.array([-0.25, 0.0]))
    walking = (prediction.activities == WALKING)[:, 1:-2]
    assert walking.mean() > 0.9
    ahead = prediction.positions[:, 3:] - prediction.positions[:, 1:-2]  # where each point goes over two steps
    course = np.arctan2(ahead[..., 1], ahead[..., 0])
    facing = np.abs(wrap_angle(prediction.headings[:, 1:-2] - course))[walking]
    assert np.median(facing) < 0.25 * np.std(course[walking])
    step = np.diff(prediction.positions, axis=1)
    direction = np.arctan2(step[..., 1], step[..., 0])  # of the step each point takes next
    noisy = np.abs(wrap_angle(np.diff(direction, axis=1)))[:, :-1] / 0.5
    rates = np.abs(prediction.turn_rates[:, 1:-2])
    assert np.mean(rates[walking] > 0.2) < 0.5 * np.mean(noisy[walking] > 0.2)


def test_the_heading_rule_of_many_paths_is_the_walks_rule():
    """step_headings on (S, n, 2) steps gives each row what the generator's motion_headings gives its
    waypoints: a step of MIN_STEP_M or less keeps the heading."""
    rng = np.random.default_rng(1)
    paths = np.cumsum(rng.normal(0.0, 0.06, size=(30, 12, 2)), axis=1)
    initial = rng.uniform(-np.pi, np.pi, 30)
    many = step_headings(np.diff(paths, axis=1), initial)
    for row in range(30):
        np.testing.assert_array_equal(many[row], motion_headings(paths[row], initial[row])[:-1])
    assert np.mean(np.diff(many, axis=1) == 0) > 0.1  # short steps did keep the heading


class _CreepAtACorner:
    """A step model of one goal: 0.25 m steps along x up to x = 2 m, 0.03 m steps (shorter than
    MIN_STEP_M: the patient creeps) to x = 2.12 m, then 0.25 m steps along y, as the generator's walks
    creep into a corner their turn limit does not let them walk round; no noise to speak of."""

    goals_ = ("G",)

    def predict_step(self, goal, xy):
        x, y = xy[:, :1], xy[:, 1:]
        step = np.where(x < 2.0, [0.25, 0.0], np.where(x < 2.12, [0.03, 0.0], [0.0, 0.25]))
        return np.where(y > 0.05, [0.0, 0.25], step), np.full((len(xy), 2), 1e-4)


def test_a_sample_that_creeps_stands_and_turns_on_the_spot_as_the_walks_do():
    """The generator's rules on the sample's own steps: the points whose steps before and after are
    both shorter than MIN_STEP_M stand (walking_points), and they turn on the spot towards the next
    walking heading at the generator's turn_in_place_rate (turn_while_standing), so that the corner
    is not turned by a walking point at 3 rad/s (the old sampler walked those points, kept the
    heading through them, then turned 1.2 rad in one step)."""
    field = CachedField(_CreepAtACorner(), (-1.0, -1.0), (4.0, 4.0), 0.01)
    rate = 0.8
    timeline = ActivityTimeline(2.0, 2.0, rate, {"G": 0.0}, frozenset())
    sampler = TrajectorySampler(field, {"G": np.array([2.12, 3.0])}, 3, 20, activities=timeline)
    prediction = sampler.sample(np.array([1.0, 0.0]), {"G": 1.0}, seed=0, previous_xy=np.array([0.75, 0.0]))
    positions, activities = prediction.positions[0], prediction.activities[0]
    creeping = ~walking_points(positions)
    creeping[0] = False
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert creeping.sum() >= 2 and np.all(steps[creeping[1:]] < MIN_STEP_M)
    assert np.all(activities[creeping] == STANDING)
    assert np.all(activities[1:][~creeping[1:]] == WALKING)
    turning = np.abs(prediction.turn_rates[0])
    assert np.allclose(turning[creeping], rate)  # on the spot, at the generator's rate
    assert np.all(turning[activities == WALKING] < 1.2)  # the generator's max_turn_rate
    assert abs(wrap_angle(prediction.headings[0, -1] - np.pi / 2)) < 0.01
