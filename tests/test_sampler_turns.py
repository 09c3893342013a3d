"""Headings and turn rates of predicted samples: the generator's heading rule on the sampled path."""

import numpy as np

from fallplan.fallrisk import STANDING, WALKING
from fallplan.patient.activities import MIN_STEP_M, motion_headings, step_headings, walking_points
from fallplan.prediction import CachedField, TrajectorySampler
from fallplan.prediction.motion_model import _step_changes
from fallplan.prediction.sampler import ActivityTimeline, _course_steps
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


class _Corner:
    """A step model of one goal: 0.25 m steps along x up to x = 2 m, then along y (a right angle); no
    noise to speak of."""

    goals_ = ("G",)

    def predict_step(self, goal, xy):
        step = np.where(xy[:, :1] < 2.0, [0.25, 0.0], [0.0, 0.25])
        return step, np.full((len(xy), 2), 1e-4)


class _TurnBack:
    """A step model of one goal behind the patient: 0.25 m steps along x up to x = 2 m, there a step back
    (166 degrees from the way it came), and back along -x once off the line y = 0."""

    goals_ = ("G",)

    def predict_step(self, goal, xy):
        x, y = xy[:, :1], xy[:, 1:]
        step = np.where(y > 0.03, [-0.25, 0.0], np.where(x < 2.0, [0.25, 0.0], [-0.25, 0.06]))
        return step, np.full((len(xy), 2), 1e-4)


def _turns_between_steps(positions):
    """Angles (S, H-1) between consecutive steps, and whether both are longer than MIN_STEP_M."""
    steps = np.diff(positions, axis=1)
    direction = np.arctan2(steps[..., 1], steps[..., 0])
    long_enough = np.linalg.norm(steps, axis=2) > MIN_STEP_M
    return np.abs(wrap_angle(np.diff(direction, axis=1))), long_enough[:, 1:] & long_enough[:, :-1]


def test_a_sample_walks_round_a_right_angle_at_the_generators_turn_limit():
    """The generator's walks never turn more than max_turn_rate * dt between two steps longer than
    MIN_STEP_M (its turn-rate constraint); a sample's steps obey the same limit: where its field turns a
    right angle it walks round the corner at the limit (the nearest step the limit allows), and no
    walking point turns faster than max_turn_rate. Before, the sample turned the corner in one step
    (pi / 2 between two 0.25 m steps), its heading at 1.85 rad/s."""
    field = CachedField(_Corner(), (-1.0, -1.0), (5.0, 5.0), 0.01)
    max_turn_rate, dt = 1.2, 0.5
    timeline = ActivityTimeline(2.0, 2.0, 0.8, {"G": 0.0}, frozenset(), max_turn_rate)
    sampler = TrajectorySampler(field, {"G": np.array([2.3, 4.5])}, 5, 16, activities=timeline)
    prediction = sampler.sample(np.array([1.0, 0.0]), {"G": 1.0}, seed=0, previous_xy=np.array([0.75, 0.0]))
    turns, between_steps = _turns_between_steps(prediction.positions)
    assert between_steps.sum() > 50 and np.all(turns[between_steps] <= max_turn_rate * dt + 1e-9)
    walking = prediction.activities == WALKING
    assert np.all(np.abs(prediction.turn_rates[walking]) <= max_turn_rate + 1e-9)
    assert np.all(prediction.activities[:, 1:12] == WALKING)  # it walks round without stopping
    assert np.all(prediction.positions[:, -1, 1] > 1.5)  # and on up the y leg
    assert np.allclose(wrap_angle(prediction.headings[:, 12] - np.pi / 2), 0.0, atol=0.02)


def test_a_sample_that_turns_back_stops_and_turns_on_the_spot():
    """A step that turns back further than the limit can bend (more than a right angle beyond it) is a
    stop: the sample stands where it is and turns on the spot at the generator's turn_in_place_rate for
    as long as the turn takes (turn_samples, as at the start and the goal), the rest of the walk that much
    later, and walks back from there: the standing points are the generator's (walking_points), the turn
    on the spot its turn_while_standing, and no walking point turns faster than max_turn_rate. Before, the
    sample walked straight back, its heading turning 2.8 rad in one walking step (5.6 rad/s)."""
    field = CachedField(_TurnBack(), (-1.0, -1.0), (5.0, 3.0), 0.01)
    rate, max_turn_rate = 0.8, 1.2
    timeline = ActivityTimeline(2.0, 2.0, rate, {"G": 0.0}, frozenset(), max_turn_rate)
    sampler = TrajectorySampler(field, {"G": np.array([-0.5, 0.06])}, 3, 20, activities=timeline)
    prediction = sampler.sample(np.array([1.0, 0.0]), {"G": 1.0}, seed=0, previous_xy=np.array([0.75, 0.0]))
    for positions, activities, rates, headings in zip(
        prediction.positions, prediction.activities, prediction.turn_rates, prediction.headings
    ):
        standing = np.flatnonzero(activities == STANDING)
        turn = np.ceil(abs(wrap_angle(np.pi - np.arctan2(0.06, 0.25))) / (rate * 0.5) - 1e-9)
        assert len(standing) == turn and np.all(np.diff(standing) == 1)  # one run, as long as the turn
        assert np.all(np.linalg.norm(positions[standing] - positions[standing[0] - 1], axis=1) < 1e-12)
        assert np.allclose(np.abs(rates[standing[:-1]]), rate)  # on the spot, at the rate
        assert 0 < abs(rates[standing[-1]]) <= rate + 1e-9  # the rest of the turn
        walking = activities == WALKING
        assert walking[standing[-1] + 1 :].all() and positions[-1, 0] < 1.0  # then it walks back
        assert np.all(np.abs(rates[walking]) <= max_turn_rate + 1e-9)
        assert abs(wrap_angle(headings[-1] - np.pi)) < 0.01


class _BrakingOnALine:
    """A motion model of one goal at (3, 0): steps along x, 0.25 m up to 1.3 m from the goal, then shorter
    by the distance to 0.08 m at 0.3 m (the patient brakes on one line into the goal), with 0.04 m of
    independent noise per axis; its held-out walks changed their steps by 0.03 m along and 0.02 m
    across their travel (``step_changes_``)."""

    goals_ = ("G",)
    step_correlation_ = 0.0
    step_correlations_ = np.zeros(2)
    variance_distances_ = np.array([0.5, 2.0])
    step_changes_ = np.array([[0.03, 0.02], [0.03, 0.02]])

    def predict_step(self, goal, xy):
        length = np.clip(0.08 + 0.17 * (3.0 - xy[:, :1] - 0.3), 0.08, 0.25)
        return np.hstack([length, np.zeros_like(length)]), np.full((len(xy), 2), 0.04)


def test_slow_steps_on_one_line_keep_the_heading_however_noisy_each_step():
    """A walk is one smooth path whose step changes little from one step to the next (the walks' own
    changes, ``step_changes_``), and a sampled step is such a steered step plus the field's noise: where
    the noise is large against those changes, the slow steps of a braking approach face the line they
    walk on, and few of their points turn faster than 0.2 rad/s (with the three-step smoothing of the
    sampled path, about half of them did: 0.04 m of noise turns a 0.1 m step by 0.4 rad)."""
    field = CachedField(_BrakingOnALine(), (-1.0, -2.0), (4.0, 2.0), 0.05)
    assert field.step_changes is not None
    timeline = ActivityTimeline(2.0, 2.0, 0.8, {"G": 0.0}, frozenset())
    sampler = TrajectorySampler(field, {"G": np.array([3.0, 0.0])}, 200, 16, activities=timeline)
    prediction = sampler.sample(np.array([1.2, 0.0]), {"G": 1.0}, seed=0, previous_xy=np.array([0.95, 0.0]))
    steps = np.linalg.norm(np.diff(prediction.positions, axis=1), axis=2)
    slow = (prediction.activities[:, 1:] == WALKING) & (steps < 0.15) & (prediction.positions[:, 1:, 0] > 1.8)
    assert slow.sum() > 500
    assert np.mean(np.abs(prediction.turn_rates[:, 1:][slow]) > 0.2) < 0.3
    assert np.median(np.abs(wrap_angle(prediction.headings[:, 1:][slow]))) < 0.15


def test_the_course_is_each_step_where_the_walks_change_their_steps_by_more_than_the_noise():
    """The course estimate follows steps whose noise is small against the walks' changes of step (a
    corner walked at speed is turned where it is walked) and is one line through steps whose noise is
    large against them."""
    rng = np.random.default_rng(3)
    angles = np.concatenate([np.zeros(6), np.linspace(0.3, np.pi / 2, 5), np.full(6, np.pi / 2)])
    corner = 0.25 * np.stack([np.cos(angles), np.sin(angles)], axis=-1)[None]
    shape = corner.shape[:2]
    followed = _course_steps(
        corner, None, corner, np.full(corner.shape, 1e-8), np.full(shape, 0.1), np.full(shape, 0.1)
    )
    np.testing.assert_allclose(followed, corner, atol=1e-3)
    line = np.tile([0.1, 0.0], (50, 12, 1)) + rng.normal(0.0, 0.04, (50, 12, 2))
    mean = np.tile([0.1, 0.0], (50, 12, 1))
    course = _course_steps(
        line, None, mean, np.full(line.shape, 0.04**2), np.full((50, 12), 0.01), np.full((50, 12), 0.01)
    )
    turns = np.abs(np.diff(np.arctan2(course[..., 1], course[..., 0]), axis=1))
    raw = np.abs(wrap_angle(np.diff(np.arctan2(line[..., 1], line[..., 0]), axis=1)))
    assert np.median(turns) < 0.1 * np.median(raw)


def test_the_walks_changes_of_step_are_measured_along_and_across_their_travel():
    """A walk of 0.2 m steps that turns 0.3 rad at each step changes its step by 0.2 (cos 0.3 - 1) m along
    its travel and 0.2 sin 0.3 m across it; a pause (a walking point that is not where the step before
    ends) breaks the pair around it."""
    angles = 0.3 * np.arange(8)
    steps = 0.2 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)[:-1]])
    xy[5:] += [0.5, 0.0]  # the walk stood between its points 4 and 5 and went on elsewhere
    changes = _step_changes(xy, steps, np.arange(8.0))
    np.testing.assert_array_equal(changes[:, 0], [1, 2, 3, 4, 6, 7])
    np.testing.assert_allclose(changes[:, 1], 0.2 * (np.cos(0.3) - 1))
    np.testing.assert_allclose(changes[:, 2], 0.2 * np.sin(0.3))
