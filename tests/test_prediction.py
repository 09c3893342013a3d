"""Motion models, the cached field, intent estimation and trajectory sampling on generated data."""

import numpy as np
import pytest
import yaml

from fallplan import room_path
from fallplan.errors import ConfigError, FallplanError
from fallplan.patient.dataset import load_dataset
from fallplan.patient.generate import generate_dataset
from fallplan.prediction import (
    CachedField,
    IntentEstimator,
    MotionModel,
    TrajectorySampler,
)
from fallplan.prediction.free_space import FreeSpace
from fallplan.trajectory import wrap_angle

GOALS = ("Toilet", "Main Door")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("prediction") / "data"
    generate_dataset(
        room_path("room2"),
        out,
        pairs="Bed_R:Toilet,Bed_R:Main Door",
        per_pair=8,
        mode="unaided",
        seed=1,
        workers=2,
        progress=False,
    )
    return load_dataset(out)


@pytest.fixture(scope="module")
def goal_xy(room2):
    return {g: room2.place(g).goal.pose.xy for g in GOALS}


@pytest.fixture(scope="module", params=["zero", "goal_directed"])
def model(request, dataset, goal_xy):
    by_goal = {g: dataset.trajectories(split="train", goal=g) for g in GOALS}
    return MotionModel(prior_mean=request.param, seed=0).fit(by_goal, goal_xy)


@pytest.fixture(scope="module")
def field(model, room2):
    lower, upper = room2.bounds
    return CachedField(model, lower, upper, resolution=0.05)


def test_motion_model_predicts_steps_toward_the_goal(model, goal_xy, dataset):
    trajectory = dataset.trajectories(split="train", goal="Main Door")[0]
    walking = trajectory.xy[trajectory.activity == 0]
    steps = np.diff(walking, axis=0)
    moving = np.linalg.norm(steps, axis=1) > 0.05  # a pause (near a support) has no direction
    middle = slice(moving.sum() // 2 - 2, moving.sum() // 2 + 2)
    mean, std = model.predict_step("Main Door", walking[:-1][moving][middle])
    true_steps = steps[moving][middle]
    cosine = np.sum(mean * true_steps, axis=1) / (np.linalg.norm(mean, axis=1) * np.linalg.norm(true_steps, axis=1))
    assert cosine.mean() > 0.8, cosine  # a training trajectory: the model follows it
    assert np.all(std > 0)
    assert model.gps_["Toilet"][0].lengthscale_.min() >= 0.25 - 1e-9


def test_save_and_load(model, tmp_path):
    model.save(tmp_path, "unaided", extra={"room_sha256": "abc"})
    loaded = MotionModel.load(tmp_path, "unaided")
    xy = np.array([[5.0, 4.0], [4.6, 3.0]])
    for goal in GOALS:
        np.testing.assert_allclose(
            loaded.predict_step(goal, xy)[0], model.predict_step(goal, xy)[0], rtol=1e-9, atol=1e-12
        )
    assert not list(tmp_path.glob(".*"))


def test_cached_field_error(model, field, room2, dataset):
    rng = np.random.default_rng(0)
    lower, upper = room2.bounds
    points = rng.uniform(lower, upper, size=(10_000, 2))
    goal_index = rng.integers(0, len(GOALS), size=len(points))
    mean_error, variance_error = field.error_against(model, points, goal_index)
    steps = np.concatenate(
        [np.linalg.norm(np.diff(t.xy[t.activity == 0], axis=0), axis=1) for t in dataset.trajectories()]
    )
    median_step = np.median(steps[steps > 0.01])
    assert mean_error <= 0.01 * median_step
    assert variance_error <= 0.05
    # the error is real, not zero by construction: between grid nodes the field interpolates
    assert mean_error > 0


def test_intent_starts_at_the_priors_and_learns(field, dataset, room2):
    priors = room2.goals_of("Bed_R")
    estimator = IntentEstimator(priors)
    np.testing.assert_allclose(estimator.probabilities, [priors[g] for g in estimator.goals], rtol=1e-12)
    correct = 0
    tests = dataset.trajectories(split="test")
    for trajectory in tests:
        estimator.reset()
        walking = trajectory.xy[trajectory.activity == 0]
        for k in range(len(walking) // 2):
            estimator.update_from_field(field, walking[k], walking[k + 1])
        correct += estimator.goals[int(np.argmax(estimator.probabilities))] == trajectory.goal
    assert correct / len(tests) >= 0.75


def test_intent_is_stable_over_thousands_of_steps(field):
    estimator = IntentEstimator({"Toilet": 0.3, "Main Door": 0.7})
    for k in range(5000):
        p = estimator.update_from_field(field, [5.0, 3.0], [5.0 + 0.01 * (k % 3), 3.05])
        assert np.all(np.isfinite(p)) and abs(p.sum() - 1) < 1e-12
    far = estimator.update_from_field(field, [50.0, 50.0], [51.0, 51.0])  # far from any data
    assert np.all(np.isfinite(far))
    with pytest.raises(ConfigError, match="finite"):
        estimator.update([np.nan, 1.0], [1.0, 1.0], np.zeros((2, 2)), np.ones((2, 2)))


def test_forgetting_factor(field):
    stubborn = IntentEstimator({"Toilet": 0.5, "Main Door": 0.5}, forgetting=0.0)
    forgetful = IntentEstimator({"Toilet": 0.5, "Main Door": 0.5}, forgetting=0.5)
    for estimator in (stubborn, forgetful):
        for _ in range(3):
            estimator.update(
                np.zeros(2), np.array([0.3, 0.0]), np.array([[0.3, 0.0], [0.0, 0.3]]), np.full((2, 2), 0.01)
            )
    assert stubborn.probabilities[0] > forgetful.probabilities[0] > 0.5


def test_sampler(field, goal_xy, room2):
    sampler = TrajectorySampler(field, goal_xy, samples_per_goal=20, horizon=20, free_space=room2)
    prediction = sampler.sample(np.array([5.4, 4.3]), {"Toilet": 0.3, "Main Door": 0.7}, seed=4)
    assert prediction.positions.shape == (40, 21, 2)
    assert prediction.weights.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(prediction.weights[prediction.goal_index == field.goals.index("Main Door")], 0.7 / 20)
    np.testing.assert_allclose(np.diff(prediction.times), 0.5)
    again = sampler.sample(np.array([5.4, 4.3]), {"Toilet": 0.3, "Main Door": 0.7}, seed=4)
    np.testing.assert_array_equal(prediction.positions, again.positions)
    final = prediction.positions[:, -1]
    targets = np.array([goal_xy[prediction.goals[g]] for g in prediction.goal_index])
    assert np.median(np.linalg.norm(final - targets, axis=1)) < 0.6
    arrived = prediction.activities[:, -2] == 3  # arrived before the last step: it stands (its arriving step moves)
    assert arrived.any() and np.all(prediction.speeds[arrived, -1] == 0)
    assert sampler.free_space.violations(prediction.positions) == (0, 0)
    # The room rule may hold a sample that keeps proposing steps into an obstacle (near Bed_R: a
    # Main Door sample that strays round the end of the bathroom wall at x = 5.25); it is flagged,
    # every other long halt is a sample standing at its goal, and in this open part of the room such
    # samples are few. (Which samples they are depends on the training walks' details.)
    assert prediction.stuck.shape == (40,)
    held = _longest_halt(prediction.positions) >= sampler.free_space.stuck_steps
    at_goal = np.linalg.norm(final - targets, axis=1) < sampler.goal_radius
    assert np.all(held[prediction.stuck])
    assert np.all(prediction.stuck | ~held | at_goal)
    assert prediction.stuck.sum() <= 4, np.flatnonzero(prediction.stuck)


def _longest_halt(positions) -> np.ndarray:
    """Per sample path (S, T, 2), the longest run of consecutive zero-length steps."""
    halted = np.all(np.diff(positions, axis=1) == 0, axis=2)
    longest = np.zeros(len(positions), dtype=int)
    run = np.zeros(len(positions), dtype=int)
    for column in halted.T:
        run = np.where(column, run + 1, 0)
        longest = np.maximum(longest, run)
    return longest


def test_sampler_rejects_bad_input(field, goal_xy):
    sampler = TrajectorySampler(field, goal_xy)
    with pytest.raises(ConfigError, match="finite"):
        sampler.sample(np.array([np.nan, 1.0]), {"Toilet": 1.0})
    with pytest.raises(ConfigError, match="no motion model"):
        sampler.sample(np.array([5.0, 4.0]), {"Kitchen": 1.0})
    with pytest.raises(FallplanError):
        MotionModel().predict_step("Toilet", np.zeros((1, 2)))


def test_train_command(dataset, tmp_path, capsys):
    from fallplan.cli import main
    from fallplan.prediction.training import load_models

    out = tmp_path / "models"
    assert main(["train", str(dataset.path), "--out", str(out)]) == 0
    description, models = load_models(out)
    assert description["room_sha256"] == dataset.manifest["room_sha256"]
    assert set(models) == {"unaided"} and models["unaided"].goals_ == sorted(GOALS)
    capsys.readouterr()
    code = main(["train", str(dataset.path), "--room", str(room_path("outboard")), "--out", str(tmp_path / "other")])
    err = capsys.readouterr().err
    assert code == 2 and "not the room" in err and not (tmp_path / "other").exists()


def test_evaluate_prediction_command(dataset, tmp_path, capsys):
    from fallplan.cli import main
    from fallplan.prediction.evaluation import COLUMNS

    models = tmp_path / "models"
    assert main(["train", str(dataset.path), "--out", str(models)]) == 0
    out = tmp_path / "evaluation.csv"
    assert main(["evaluate-prediction", str(models), str(dataset.path), "--split", "test", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "intent_top1" in printed
    lines = out.read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS)
    rows = [dict(zip(COLUMNS, line.split(","))) for line in lines[1:]]
    assert [float(r["fraction"]) for r in rows] == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
    half = rows[4]
    assert int(half["trajectories"]) == len(dataset.select(split="test"))
    assert float(half["intent_top1"]) >= 0.75
    assert float(half["ade_best_of_k"]) <= float(half["ade_mean"]) + 1e-9


class StraightToGoal:
    """A step model that ignores the room: 0.35 m steps straight at the goal, ``noise`` (m) per axis."""

    def __init__(self, goal_xy, noise=0.12):
        self.goals_ = sorted(goal_xy)
        self.goal_xy = goal_xy
        self.noise = noise

    def predict_step(self, goal, xy):
        offset = self.goal_xy[goal] - xy
        distance = np.linalg.norm(offset, axis=1, keepdims=True)
        return offset / np.maximum(distance, 1e-9) * np.minimum(0.35, distance), np.full_like(xy, self.noise)


def room_futures(room, free_space, n_calls, seed=0):
    """n_calls x (goals x 20) sampled futures from random free starts, every goal equally likely."""
    goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
    field = CachedField(StraightToGoal(goal_xy), *room.bounds, 0.05)
    sampler = TrajectorySampler(field, goal_xy, samples_per_goal=20, horizon=20, free_space=free_space)
    rng = np.random.default_rng(seed)
    lower, upper = room.bounds
    starts = rng.uniform(lower, upper, size=(20 * n_calls, 2))
    starts = starts[FreeSpace(room).exact_clearance(starts) > 0.02][:n_calls]
    uniform = {g: 1.0 for g in goal_xy}
    return [sampler.sample(start, uniform, seed=k) for k, start in enumerate(starts)]


@pytest.mark.parametrize("room_name", ["room2", "outboard"])
def test_room_rule_keeps_10000_futures_in_free_space(room_name, room2, room_outboard):
    room = room2 if room_name == "room2" else room_outboard
    free_space = FreeSpace(room)
    goals = sum(p.goal is not None for p in room.places)
    predictions = room_futures(room, free_space, n_calls=int(np.ceil(10_000 / (20 * goals))))
    positions = np.concatenate([p.positions for p in predictions])
    assert len(positions) >= 10_000
    assert free_space.violations(positions) == (0, 0)
    # the same step model without the room walks through it: the check can fail
    unconstrained = np.concatenate([p.positions for p in room_futures(room, None, n_calls=20)])
    inside, crossing = free_space.violations(unconstrained)
    assert inside > 0.1 * len(unconstrained) and crossing >= inside
    # the rule still moves the samples (sliding and redraws), and reports the ones it holds
    moved = np.linalg.norm(positions[:, -1] - positions[:, 0], axis=1)
    assert np.median(moved) > 1.0
    stuck = np.concatenate([p.stuck for p in predictions])
    assert stuck.dtype == bool and stuck.mean() < 0.5


def test_stuck_samples_are_flagged(room2):
    goal_xy = {"Toilet": room2.place("Toilet").goal.pose.xy}
    field = CachedField(StraightToGoal(goal_xy), *room2.bounds, 0.05)
    # A sample that wants to go straight through the bathroom wall from just beside it
    sampler = TrajectorySampler(field, goal_xy, samples_per_goal=10, horizon=10, free_space=FreeSpace(room2, redraws=0))
    free = FreeSpace(room2)
    start = np.array([4.0, 4.1])  # main room, above the bathroom's top wall at y = 4.0
    assert free.exact_clearance(start[None])[0] > 0.05
    prediction = sampler.sample(start, {"Toilet": 1.0}, seed=0)
    assert free.violations(prediction.positions) == (0, 0)
    held = np.all(np.linalg.norm(np.diff(prediction.positions, axis=1), axis=2)[:, -4:] < 1e-12, axis=1)
    np.testing.assert_array_equal(prediction.stuck, held | prediction.stuck)
    assert prediction.stuck.any()


def test_predicted_activities_match_the_executed_timeline(bed_r_fields, room2):
    from fallplan.fallrisk import SIT_TO_STAND, STAND_TO_SIT, STANDING, WALKING
    from fallplan.patient import GeneratorConfig, PatientMotionGenerator
    from fallplan.prediction.sampler import ActivityTimeline, AtStart

    _, fields, goal_xy = bed_r_fields
    config = GeneratorConfig()
    timeline = ActivityTimeline.from_generator(config, room2)
    walk = PatientMotionGenerator(room2, config, check_with_scenegraph=False).generate("Bed_R", "Toilet", seed=7)
    start = room2.place("Bed_R").start
    sampler = TrajectorySampler(
        fields["unaided"], goal_xy, samples_per_goal=30, horizon=40, free_space=room2, activities=timeline
    )
    prediction = sampler.sample(walk.xy[0], {"Toilet": 1.0}, seed=0, at_start=AtStart(start.pose.heading, True))
    rising = np.sum(walk.activity == SIT_TO_STAND)
    assert rising == 5  # 2 s at 0.5 s, with its first sample
    assert np.all(prediction.activities[:, :rising] == SIT_TO_STAND)
    assert np.all(prediction.positions[:, :rising] == walk.xy[0])
    first_walking = np.argmax(walk.activity == WALKING)
    predicted_first = np.argmax(prediction.activities == WALKING, axis=1)
    # the turn on the spot towards the first step: as long as the generator's, give or take a step
    assert np.all(prediction.activities[:, rising : predicted_first.min()] == STANDING)
    assert np.median(np.abs(predicted_first - first_walking)) <= 1
    turning = prediction.turn_rates[:, rising : predicted_first.min()]
    assert np.all(np.abs(turning) <= config.turn_in_place_rate + 1e-9)
    # at the sitting goal: the turn to the goal's heading, then 2 s of stand-to-sit, as executed
    sitting = np.sum(walk.activity == STAND_TO_SIT)
    assert sitting == 4
    seated = prediction.activities[:, -1] != WALKING
    assert seated.mean() > 0.5
    for row in np.flatnonzero(seated):
        codes = prediction.activities[row]
        down = np.flatnonzero(codes == STAND_TO_SIT)
        if len(down) == 0:
            continue
        assert len(down) <= sitting and np.all(np.diff(down) == 1)
        assert prediction.headings[row, down[-1]] == pytest.approx(room2.place("Toilet").goal.pose.heading)
    complete = [r for r in np.flatnonzero(seated) if np.sum(prediction.activities[r] == STAND_TO_SIT) == sitting]
    assert complete  # some samples reach the toilet and sit down within the horizon
    # without the start state the same sampler walks at once
    plain = sampler.sample(walk.xy[0], {"Toilet": 1.0}, seed=0)
    assert not np.any(plain.activities == SIT_TO_STAND)


def test_evaluate_prediction_across_datasets(dataset, bed_r_fields, tmp_path, capsys):
    """Models trained on one dataset, evaluated on every walk of another one of the same room."""
    from fallplan.cli import main
    from fallplan.prediction.evaluation import COLUMNS

    models, _, _ = bed_r_fields
    out = tmp_path / "other.csv"
    assert main(["evaluate-prediction", str(models), str(dataset.path), "--split", "all", "--out", str(out)]) == 0
    capsys.readouterr()
    lines = out.read_text().splitlines()
    rows = [dict(zip(COLUMNS, line.split(","))) for line in lines[1:]]
    assert int(rows[0]["trajectories"]) == len(dataset.select(aided=False))
    for row in rows:
        for column in ("coverage50_next", "coverage90_next", "coverage50_2s", "coverage90_2s"):
            assert 0.0 <= float(row[column]) <= 1.0 and 0.0 <= float(row[column + "_cv"]) <= 1.0
            if column.startswith("coverage50"):
                assert float(row[column]) <= float(row[column.replace("50", "90")]) + 1e-9
        assert np.isfinite(float(row["nll_2s"])) and np.isfinite(float(row["nll_2s_cv"]))
        assert 0.0 <= float(row["arrived_2s"]) <= 1.0 and 0.0 <= float(row["arrived_2s_predicted"]) <= 1.0 + 1e-9
    # more walks have ended 2 s ahead of 90 % of their walk than of 10 %, and the samples say so too
    for column in ("arrived_2s", "arrived_2s_predicted"):
        assert float(rows[-1][column]) > float(rows[0][column]) + 0.3


def test_calibration_on_held_out_walks(dataset, goal_xy, tmp_path):
    from fallplan.prediction.motion_model import _ar1_correlation_for_sum_variance

    by_goal = {g: dataset.trajectories(split="train", goal=g) for g in GOALS}
    model = MotionModel(seed=0, validation_fraction=0.2).fit(by_goal, goal_xy)
    assert model.variance_scale_ > 0 and 0 <= model.step_correlation_ < 1
    assert (model.variance_scale_, model.step_correlation_) != (1.0, 0.0)
    model.save(tmp_path, "m")
    loaded = MotionModel.load(tmp_path, "m")
    assert (loaded.variance_scale_, loaded.step_correlation_) == (model.variance_scale_, model.step_correlation_)
    # the step spread is scaled by the distance from the goal, the same after a reload
    goal = GOALS[0]
    assert len(model.variance_scales_) == 4 and np.all(np.diff(model.variance_distances_) > 0)
    points = goal_xy[goal] + np.array([[0.1, 0.0], [3.0, 0.0]])
    _, raw = model._predict_uncalibrated(goal, points)
    _, std = model.predict_step(goal, points)
    expected = np.interp(
        np.linalg.norm(points - goal_xy[goal], axis=1), model.variance_distances_, model.variance_scales_
    )
    np.testing.assert_allclose(std / raw, np.sqrt(expected)[:, None] * np.ones((1, 2)))
    np.testing.assert_array_equal(loaded.predict_step(goal, points)[1], std)
    # a model saved before the distance groups: one scale everywhere
    description = yaml.safe_load((tmp_path / "m.yaml").read_text())
    del description["variance_distances"], description["variance_scales"], description["step_correlations"]
    del description["step_changes"]  # learned by the same distance groups, later
    del description["format"]  # a folder from before the format, whose missing keys get defaults
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(description))
    older = MotionModel.load(tmp_path, "m")
    np.testing.assert_allclose(older.predict_step(goal, points)[1], raw * np.sqrt(model.variance_scale_))
    np.testing.assert_allclose(older.step_correlations_, [model.step_correlation_])
    description["format"] = 2  # the same keys missing in a folder of this format: truncated, refused
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(description))
    with pytest.raises(FallplanError, match=r"m\.yaml.*variance_distances"):
        MotionModel.load(tmp_path, "m")
    field = CachedField(loaded, [4.0, 3.0], [5.0, 4.0], 0.1)
    assert field.step_correlation == model.step_correlation_
    # the persistence by distance from the goal, at the variance scales' distances, kept by a reload
    assert model.step_correlations_.shape == model.variance_distances_.shape
    assert np.all((model.step_correlations_ >= 0) & (model.step_correlations_ < 1))
    np.testing.assert_array_equal(loaded.step_correlations_, model.step_correlations_)
    np.testing.assert_array_equal(field.step_correlations, model.step_correlations_)
    np.testing.assert_array_equal(field.correlation_distances, model.variance_distances_)
    field.save(tmp_path / "field.npz")
    reread, _ = CachedField.load(tmp_path / "field.npz")
    np.testing.assert_array_equal(reread.step_correlations, model.step_correlations_)
    # the AR(1) rho whose 4-step sums have a given variance: 4 + 2 (3 rho + 2 rho^2 + rho^3)
    rho = 0.6
    assert _ar1_correlation_for_sum_variance(4 + 2 * (3 * rho + 2 * rho**2 + rho**3), 4) == pytest.approx(rho)
    assert _ar1_correlation_for_sum_variance(3.0, 4) == 0.0


def test_variance_scales_follow_the_residuals_by_distance_from_the_goal():
    """Residuals half as wide within a metre of the goal as beyond it: each of the four equal
    groups by distance gets its own mean square of z, at its median distance."""
    from fallplan.prediction.motion_model import _scales_by_distance

    rng = np.random.default_rng(0)
    distances = rng.uniform(0.0, 4.0, 8000)
    variance = np.where(distances < 1.0, 0.25, 1.0)
    squares = (rng.standard_normal((8000, 2)) * np.sqrt(variance)[:, None]) ** 2
    centres, scales = _scales_by_distance(distances, squares)
    np.testing.assert_allclose(centres, [0.5, 1.5, 2.5, 3.5], atol=0.1)
    np.testing.assert_allclose(scales, [0.25, 1.0, 1.0, 1.0], rtol=0.1)


def test_step_persistence_is_learned_per_distance_group():
    """Deviations that persist (rho 0.9) beyond 2 m from the goal and are independent within it: the
    4-step sums of the windows starting in each group give each group its own rho."""
    from fallplan.prediction.motion_model import _correlations_by_distance, _distance_group, _scales_by_distance

    rng = np.random.default_rng(0)
    sums, starts = [], []
    for distance, rho in ((1.0, 0.0), (3.0, 0.9)):
        for _ in range(400):
            z = np.empty(4)
            z[0] = rng.standard_normal()
            for k in range(1, 4):
                z[k] = rho * z[k - 1] + np.sqrt(1 - rho**2) * rng.standard_normal()
            sums.append(z.sum())
            starts.append(distance + rng.uniform(-0.5, 0.5))
    sums, starts = np.array(sums), np.array(starts)
    group = _distance_group(starts, starts, groups=2)
    centres, _ = _scales_by_distance(starts, np.ones((len(starts), 2)), groups=2)
    np.testing.assert_allclose(centres, [1.0, 3.0], atol=0.1)
    np.testing.assert_array_equal(group, (starts > 2.0).astype(int))
    rhos = _correlations_by_distance(sums, group, 2, 4, overall=0.5)
    assert rhos[0] < 0.15 and rhos[1] == pytest.approx(0.9, abs=0.05)
    # a group with too few windows keeps the overall rho
    assert _correlations_by_distance(sums[:10], group[:10], 2, 4, overall=0.5)[1] == 0.5


class _ConstantStepModel:
    """A motion model of one goal at the origin: every step (0.02, 0) m with 0.01 m spread per axis,
    rho 0 within 1 m of the goal and 0.9 from 2 m on."""

    goals_ = ("G",)
    variance_distances_ = np.array([1.0, 2.0])
    step_correlations_ = np.array([0.0, 0.9])
    step_correlation_ = 0.5

    def predict_step(self, goal, xy):
        return np.tile([0.02, 0.0], (len(xy), 1)), np.full((len(xy), 2), 0.01)


def test_sampled_deviations_decay_as_the_goal_nears():
    """The sampler takes rho at each sample's distance from its goal: its sideways deviations persist
    from step to step far from the goal and are independent near it, each step keeping its spread;
    a step_correlation given to the sampler is used everywhere instead."""
    field = CachedField(_ConstantStepModel(), [-1.0, -1.0], [6.0, 1.0], 0.1)
    sampler = TrajectorySampler(field, {"G": np.zeros(2)}, samples_per_goal=400, horizon=10)

    def sideways(start, chosen=sampler):
        positions = chosen.sample(np.array(start), {"G": 1.0}, seed=0).positions
        steps = np.diff(positions[:, :, 1], axis=1)
        return np.corrcoef(steps[:, 3], steps[:, 4])[0, 1], steps.std()

    near, near_spread = sideways([0.3, 0.0])  # 0.3-0.5 m from the goal
    far, far_spread = sideways([3.0, 0.0])  # 3.0-3.2 m
    assert abs(near) < 0.15 and far > 0.8
    np.testing.assert_allclose([near_spread, far_spread], 0.01, rtol=0.1)
    constant = TrajectorySampler(field, {"G": np.zeros(2)}, 400, 10, step_correlation=0.5)
    assert sideways([0.3, 0.0], constant)[0] == pytest.approx(0.5, abs=0.12)


def test_a_sample_at_its_arrival_point_has_finished():
    """walk_state at step 4 of four samples: one still walking, one whose last step ends at step 4 (its
    arrival point, a walking point of the timeline, where it then stands), one that pauses at step 4
    and walks on, one that has stood at its goal since step 2. The arrival point counts as finished,
    as the patient whose walk ends there counts as arrived."""
    from fallplan.fallrisk import STANDING, WALKING
    from fallplan.prediction.evaluation import WALK_STATES, walk_state
    from fallplan.prediction.sampler import Prediction

    W, S = WALKING, STANDING
    activities = np.array(
        [[W, W, W, W, W, W, W], [W, W, W, W, W, S, S], [W, W, W, S, S, W, W], [W, W, S, S, S, S, S]], dtype=np.int8
    )
    zeros = np.zeros((4, 7))
    prediction = Prediction(
        np.zeros((4, 7, 2)),
        0.5 * np.arange(7),
        np.full(4, 0.25),
        np.zeros(4, dtype=int),
        ("G",),
        zeros,
        zeros,
        zeros,
        activities,
    )
    states = [WALK_STATES[k] for k in walk_state(prediction, 4)]
    assert states == ["walking", "finished", "standing on the way", "finished"]


def test_samples_standing_at_their_goal_keep_a_density_of_their_own():
    """15 samples stand at the goal, 5 are still on their way: split by what they do, the density
    is higher at the goal and lower between them than one Gaussian over all 20."""
    from fallplan.prediction.evaluation import goal_mixture, mixture_log_pdf

    rng = np.random.default_rng(0)
    goal = np.array([1.0, 0.0])
    standing = goal + 0.02 * rng.standard_normal((15, 2))
    walking = np.column_stack([np.linspace(0.0, 0.5, 5), 0.05 * rng.standard_normal(5)])
    positions, goal_index, weights = np.vstack([standing, walking]), np.zeros(20, dtype=int), np.full(20, 0.05)
    state = np.where(np.arange(20) < 15, 2, 0)  # finished, walking
    split = goal_mixture(positions, goal_index, weights, 1e-4, 1.0, state=state)
    joint = goal_mixture(positions, goal_index, weights, 1e-4, 1.0)
    np.testing.assert_allclose(split[0], [0.25, 0.75])  # walking, then standing
    np.testing.assert_allclose(split[1][1], standing.mean(axis=0))
    at_goal, between = goal[None], np.array([[0.75, 0.0]])
    assert mixture_log_pdf(at_goal, split)[0] > mixture_log_pdf(at_goal, joint)[0]
    assert mixture_log_pdf(between, split)[0] < mixture_log_pdf(between, joint)[0]


def test_a_student_t_density_is_normalised_heavier_tailed_and_its_regions_hold_their_mass():
    """A mixture of Student t components: it integrates to 1, has more mass far out and a higher
    peak than the Gaussian of the same matrix, its 50 % and 90 % regions hold that share of its
    own draws, and an infinite dof is the Gaussian."""
    from fallplan.prediction.evaluation import mixture_log_pdf, mixture_region_levels

    means, covariances = np.array([[0.0, 0.0], [0.4, 0.0]]), np.array([0.01 * np.eye(2), 0.02 * np.eye(2)])
    gaussian, t = (np.array([0.7, 0.3]), means, covariances, np.inf), (np.array([0.7, 0.3]), means, covariances, 4.0)
    axis = np.linspace(-4.0, 4.4, 841)
    grid = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)
    cell = (axis[1] - axis[0]) ** 2
    assert np.exp(mixture_log_pdf(grid, t)).sum() * cell == pytest.approx(1.0, abs=0.01)
    far, peak = np.array([[1.5, 1.5]]), means[:1]
    assert mixture_log_pdf(far, t)[0] > mixture_log_pdf(far, gaussian)[0]
    assert mixture_log_pdf(peak, t)[0] > mixture_log_pdf(peak, gaussian)[0]
    np.testing.assert_allclose(mixture_log_pdf(grid[:50], gaussian), mixture_log_pdf(grid[:50], gaussian[:3]))
    rng = np.random.default_rng(0)
    component = rng.choice(2, size=20_000, p=t[0])
    draws = means[component] + np.sqrt(covariances[component, 0, 0])[:, None] * rng.standard_normal((20_000, 2))
    draws = means[component] + (draws - means[component]) / np.sqrt(rng.chisquare(4.0, 20_000) / 4.0)[:, None]
    levels = mixture_region_levels(t, rng)
    inside = mixture_log_pdf(draws, t)[:, None] >= levels[None]
    np.testing.assert_allclose(inside.mean(axis=0), [0.5, 0.9], atol=0.03)


def test_the_density_of_a_position_is_learned_on_held_out_walks(dataset, room2, tmp_path, bed_r_fields):
    """train_models with the room learns the predictive density (its scale and the scale's exponent, floors
    and degrees of freedom) on walks its GPs have not seen, and the field carries it; on unseen walks the
    learned scale is where the NLL of their positions 2 s ahead (a proper score) is lowest by a margin:
    the same density with the samples' spread 4 times narrower or 4 times wider is worse by more than
    0.03 (by 0.055-0.14 wider and 0.24-0.82 narrower over three trainings (seeds 0-2) times two draws
    of the samples). The unseen walks are the 4 of the test split and the 12 unaided walks of
    bed_r_fields' dataset (the same pairs, another seed). Against the samples' own spread with a fixed
    1e-4 m^2 the learned density won 5 of those 6 draws: on 16 walks that is the draw's, not a test."""
    from fallplan.prediction.evaluation import constant_velocity_noise, evaluate
    from fallplan.prediction.motion_model import POSITION_FLOOR_M2
    from fallplan.prediction.sampler import ActivityTimeline
    from fallplan.prediction.training import load_models, train_models

    goal_xy = {p.name: p.goal.pose.xy for p in room2.places if p.goal is not None}
    train_models(dataset, goal_xy, tmp_path, validation_fraction=0.5, bounds=room2.bounds, room=room2)
    _, models = load_models(tmp_path)
    model = models["unaided"]
    learned = (
        model.position_floor_m2_,
        model.position_scale_,
        model.position_dof_,
        model.position_floor_finished_m2_,
        model.position_floor_finished_slope_m2_,
        model.position_scale_exponent_,
    )
    assert learned[:2] != (POSITION_FLOOR_M2, 1.0) and 2 < learned[2] <= 1000
    field = CachedField(model, *room2.bounds, 0.05)
    names = ("position_floor", "position_scale", "position_dof", "position_floor_finished")
    names += ("position_floor_finished_slope", "position_scale_exponent")
    assert tuple(getattr(field, name) for name in names) == learned and learned[-2] > 0
    test = dataset.trajectories(split="test") + load_dataset(bed_r_fields[0].parent / "data").trajectories(aided=False)
    cv = constant_velocity_noise(dataset.trajectories(split="train"))
    # predicted as at training: the room rule and the generator's timeline (pauses, arrival)
    generator = dataset.manifest["generator"]
    timeline = ActivityTimeline.from_generator(generator, room2)
    settings = {"free_space": room2, "activities": timeline, "goal_jitter": float(generator["jitter"])}
    scores = {}
    for factor in (1.0, 0.25, 4.0):
        field.position_scale = learned[1] * factor
        rows = [r for r in evaluate(field, test, room2.goal_sets, goal_xy, cv, **settings) if r["fraction"] >= 0.3]
        scores[factor] = np.mean([r["nll_2s"] for r in rows])
    assert scores[1.0] < min(scores[0.25], scores[4.0]) - 0.03, scores


def test_every_training_walk_is_predicted_once_by_a_model_that_has_not_seen_it(dataset, goal_xy):
    """cross_fitted_folds splits the walks outside the validation split into folds; each fold's model learns
    from all of the goal's walks but that fold (so that the density of a position has every training walk
    to learn from, not the validation split alone), with the main model's settings and its own step noise."""
    from fallplan.prediction.motion_model import walking_transitions
    from fallplan.prediction.training import cross_fitted_folds

    by_goal = {g: dataset.trajectories(split="train", goal=g) for g in GOALS}
    model = MotionModel(seed=3, validation_fraction=0.25).fit(by_goal, goal_xy)
    folds = cross_fitted_folds(model, by_goal, goal_xy)
    assert len(folds) == 3  # round(1 / 0.25) - 1 beside the validation split
    for goal, walks in by_goal.items():
        held = [model.validation_walks_[goal]] + [unseen.get(goal, []) for _, unseen in folds]
        counts = [sum(w is v for part in held for v in part) for w in walks]
        assert counts == [1] * len(walks), goal  # each walk in exactly one of them
    for fold_model, unseen in folds:
        assert fold_model.prior_mean == model.prior_mean and fold_model.max_points == model.max_points
        assert fold_model.variance_scale_ != 1.0  # calibrated on the fold it leaves out
        for goal, walks in unseen.items():
            seen = fold_model.gps_[goal][0].X_train_
            for point in walking_transitions(walks)[0]:
                assert not np.any(np.all(seen == point, axis=1))


def test_the_spread_of_the_samples_scales_with_the_patients_distance_from_the_goal():
    """With a scale exponent, goal_mixture multiplies each goal's samples' covariance by spread_scale at the
    patient's distance from that goal, held at POSITION_SCALE_MIN_DISTANCE_M nearer than that; and the
    maximum likelihood finds an exponent that the cases have (walks spreading 1.5 times the samples' variance
    2 m from the goal and half of it 0.5 m from it: an exponent of log(3) / log(4))."""
    from fallplan.prediction.evaluation import (
        POSITION_SCALE_MIN_DISTANCE_M,
        fit_position_density,
        goal_mixture,
        spread_scale,
    )

    scales = spread_scale(np.array([0.1, 1.0, 2.0]), 0.8, 0.5)
    np.testing.assert_allclose(scales, 0.8 * np.sqrt([POSITION_SCALE_MIN_DISTANCE_M, 1.0, 2.0]))
    positions = np.array([[0.0, 0.0], [0.2, 0.0], [1.0, 1.0], [1.0, 1.4]])
    _, _, covariances = goal_mixture(positions, np.array([0, 0, 1, 1]), np.full(4, 0.25), 1e-4, scales[1:])
    np.testing.assert_allclose(np.diag(covariances[0]), [0.02 * scales[1] + 1e-4, 1e-4])
    np.testing.assert_allclose(np.diag(covariances[1]), [1e-4, 0.08 * scales[2] + 1e-4])
    rng = np.random.default_rng(4)
    cases = []
    for k in range(600):
        distance, spread = (2.0 if k % 2 else 0.5), rng.uniform(0.05, 0.2)
        positions = rng.normal(0.0, 1.0, (20, 2))
        positions = (positions - positions.mean(axis=0)) / positions.std(axis=0, ddof=1) * spread
        truth = rng.normal(0.0, spread * np.sqrt(1.5 if k % 2 else 0.5), 2)
        cases.append(
            (positions, np.zeros(20, dtype=int), np.full(20, 0.05), np.zeros(20, dtype=int), truth, [distance])
        )
    scale, _, dof, _, _, exponent = fit_position_density(cases)
    assert exponent == pytest.approx(np.log(3) / np.log(4), abs=0.2) and dof > 20
    assert scale * 2.0**exponent == pytest.approx(1.5, rel=0.2)


def test_creeping_steps_do_not_turn_the_heading():
    """Millimetre steps (solver noise while the patient all but stands) keep the heading; real steps set it,
    and a patient who stands turns on the spot."""
    from fallplan.fallrisk import WALKING as WALK
    from fallplan.patient.activities import assemble_trajectory

    rng = np.random.default_rng(0)
    straight = np.column_stack([0.3 * np.arange(6), np.zeros(6)])
    creep = straight[-1] + np.cumsum(rng.normal(0.0, 0.004, size=(6, 2)), axis=0)
    turn = creep[-1] + np.column_stack([np.zeros(4), 0.3 * np.arange(1, 5)])  # then a real left turn
    arrays = assemble_trajectory(np.vstack([straight, creep, turn]), 0.5, 0.0, None, False, False, 2.0, 2.0, 0.8)
    walking = arrays["activity"] == WALK
    rates = np.abs(arrays["turn_rate"])
    # The creeping points stand (their steps are under MIN_STEP_M), and the patient turns there, on
    # the spot at the generator's 0.8 rad/s, towards the real left turn; no walking point turns.
    creeping = np.arange(7, 11)  # the samples of the creep after the first, whose steps are all short
    assert not walking[creeping].any()
    assert np.all(rates[walking] < 0.2)
    assert rates.max() <= 0.8 + 1e-9
    assert arrays["heading"][-1] == pytest.approx(np.pi / 2)


def test_sampled_headings_do_not_turn_with_the_step_noise_and_samples_finish_where_walks_end(room2):
    """Straight mean steps with 0.03 m noise: the headings do not turn with the noise, and a sample
    stops where it first comes as close to its goal as generated walks end (goal jitter + MIN_STEP_M)."""
    from fallplan.fallrisk import WALKING
    from fallplan.patient import GeneratorConfig
    from fallplan.patient.activities import MIN_STEP_M
    from fallplan.prediction.sampler import ActivityTimeline

    goal_xy = {"Toilet": room2.place("Toilet").goal.pose.xy}
    field = CachedField(StraightToGoal(goal_xy, noise=0.03), *room2.bounds, 0.05)
    timeline = ActivityTimeline.from_generator(GeneratorConfig(), room2)
    sampler = TrajectorySampler(field, goal_xy, 50, 20, activities=timeline, goal_jitter=0.05)
    start = goal_xy["Toilet"] + np.array([0.0, -2.0])  # 2 m straight below the goal
    prediction = sampler.sample(start, {"Toilet": 1.0}, seed=0)
    walking = (prediction.activities == WALKING)[:, 1:-1]
    step = np.diff(prediction.positions, axis=1)
    noisy = np.abs(wrap_angle(np.diff(np.arctan2(step[..., 1], step[..., 0]), axis=1))) / 0.5
    turning = np.abs(prediction.turn_rates[:, 1:-1])
    # Facing its path smoothed at the scale of a step, a sample turns far less than its noisy steps.
    assert np.mean(turning[walking] > 0.2) < 0.5 * np.mean(noisy[walking] > 0.2)
    distance = np.linalg.norm(prediction.positions - goal_xy["Toilet"], axis=2)
    assert sampler.finish_radius == pytest.approx(0.05 + MIN_STEP_M)
    first = np.argmax(distance < sampler.finish_radius, axis=1)
    assert np.all(distance[np.arange(50), first] < sampler.finish_radius)  # all arrive within the horizon
    for row, k in enumerate(first):  # and stop where they first came that close
        assert np.all(prediction.positions[row, k:] == prediction.positions[row, k])


def _reference_step_test(free_space, start, end, start_bound, required):
    """The room rule's step test written out plainly (FreeSpace's module docstring)."""
    delta = end - start
    length = np.linalg.norm(delta, axis=1)
    end_bound = free_space.lower_bound(end)
    allowed = (end_bound + free_space.error_bound >= required) & (end_bound > 0)
    finer = np.flatnonzero(allowed & (start_bound + end_bound <= length))
    if len(finer):
        pieces = int(min(max(np.ceil(length[finer].max() / 0.1), 2), 12))
        for row in finer:
            ends = start[row] + np.arange(pieces + 1)[:, None] / pieces * delta[row]
            bounds = np.concatenate([[start_bound[row]], free_space.lower_bound(ends[1:-1]), [end_bound[row]]])
            allowed[row] = np.all((bounds[:-1] + bounds[1:] > length[row] / pieces) & (bounds[1:] > 0))
    return allowed, end_bound


def test_the_step_test_agrees_with_its_plain_form_and_is_exact(room2):
    free_space = FreeSpace(room2)
    rng = np.random.default_rng(5)
    starts = rng.uniform(*room2.bounds, size=(6000, 2))
    starts = starts[free_space.exact_clearance(starts) > 0.0][:2000]
    ends = starts + rng.normal(0.0, 0.25, size=starts.shape)
    start_bound = free_space.start_bound(starts)
    required = free_space.required_clearance(start_bound)
    # Batches of every size: a few steps near walls among many (checked on their own) and
    # batches where they are most (checked with the rest).
    for size in (1, 3, 10, 40, 100, 2000):
        for chunk in range(0, len(starts), size * 7 + 1):
            part = slice(chunk, chunk + size)
            args = starts[part], ends[part], start_bound[part], required[part]
            allowed, end_bound = free_space.step_allowed(*args)
            expected, expected_bound = _reference_step_test(free_space, *args)
            np.testing.assert_array_equal(allowed, expected)
            np.testing.assert_array_equal(end_bound, expected_bound)
    allowed, _ = free_space.step_allowed(starts, ends, start_bound, required)
    assert 0.2 < allowed.mean() < 0.95
    paths = np.stack([starts[allowed], ends[allowed]], axis=1)
    assert free_space.violations(paths) == (0, 0)


def test_a_model_trained_on_walks_that_pause_at_a_place_predicts_pauses_there_and_not_elsewhere(tmp_path):
    """Half of the training walks up a corridor stand 3 points at y = 2 m: the samples pause about as
    often, only there, for 3 points, standing still and turning on the spot, then walk on from where
    they stood; a model and its field saved and loaded keep it; without it, no sample pauses."""
    from fallplan.fallrisk import STANDING, WALKING
    from fallplan.patient.activities import assemble_trajectory
    from fallplan.prediction.sampler import ActivityTimeline
    from fallplan.trajectory import Trajectory

    rng = np.random.default_rng(3)
    walks = []
    for k in range(16):
        y = np.arange(0.5, 4.2, 0.3)
        path = np.column_stack([1.0 + rng.normal(0.0, 0.02, len(y)), y])
        if k % 2:  # a pause: the waypoint at 2.0 m held for 3 more points
            at = int(np.argmin(np.abs(y - 2.0)))
            path = np.insert(path, at, np.repeat(path[at : at + 1], 4, axis=0), axis=0)
        arrays = assemble_trajectory(path, 0.5, np.pi / 2, None, False, False, 2.0, 2.0, 0.8)
        walks.append(Trajectory(**arrays, start="S", goal="G"))
    model = MotionModel(seed=0).fit({"G": walks}, {"G": np.array([1.0, 4.1])})
    model.save(tmp_path, "unaided")
    loaded = MotionModel.load(tmp_path, "unaided")
    assert np.array_equal(loaded.pauses_.probability_, model.pauses_.probability_)
    CachedField(loaded, (0.0, 0.0), (2.0, 5.0), 0.05).save(tmp_path / "field.npz")
    field, _ = CachedField.load(tmp_path / "field.npz")
    assert np.array_equal(field.pauses.probability_, model.pauses_.probability_)
    timeline = ActivityTimeline(2.0, 2.0, 0.8, {"G": np.pi / 2}, frozenset())
    sampler = TrajectorySampler(field, {"G": np.array([1.0, 4.1])}, 200, 16, activities=timeline)
    prediction = sampler.sample(np.array([1.0, 0.8]), {"G": 1.0}, seed=0, previous_xy=np.array([1.0, 0.5]))
    standing = prediction.activities == STANDING
    walked_on = np.flip(np.logical_or.accumulate(np.flip(prediction.activities == WALKING, 1), 1), 1)
    still = np.zeros_like(standing)
    still[:, 1:] = np.all(prediction.positions[:, 1:] == prediction.positions[:, :-1], axis=-1)
    # standing still between walking points (a point that creeps, less than MIN_STEP_M each way, stands
    # too, by the generator's rule, but moves)
    paused = standing & walked_on & still
    assert 0.3 < paused.any(axis=1).mean() < 0.7
    assert np.all(np.abs(prediction.positions[paused][:, 1] - 2.0) < 0.4)
    assert set(paused.sum(axis=1)) == {0, 3}
    assert np.all(np.abs(prediction.turn_rates[paused]) <= 0.8 + 1e-9)
    pausing = np.flatnonzero(paused.any(axis=1))
    first = np.argmax(paused[pausing], axis=1)
    rows = pausing[:, None]
    held = prediction.positions[rows, first[:, None] + np.arange(-1, 3)]  # the point before and the 3 standing
    assert np.all(held == held[:, :1])
    walked = prediction.positions[rows, first[:, None] + 3] - prediction.positions[rows, first[:, None] + 4]
    assert np.all(np.linalg.norm(walked, axis=-1) > 0)  # and then it walks on
    again = sampler.sample(np.array([1.0, 0.8]), {"G": 1.0}, seed=0, previous_xy=np.array([1.0, 0.5]))
    assert np.array_equal(again.positions, prediction.positions)
    field.pauses = None  # without the pause model, no sample pauses
    plain = TrajectorySampler(field, {"G": np.array([1.0, 4.1])}, 200, 16, activities=timeline)
    samples = plain.sample(np.array([1.0, 0.8]), {"G": 1.0}, seed=0, previous_xy=np.array([1.0, 0.5]))
    stand = samples.activities == STANDING
    stand[:, 1:] &= np.all(samples.positions[:, 1:] == samples.positions[:, :-1], axis=-1)
    assert not np.any(
        stand[:, 1:] & np.flip(np.logical_or.accumulate(np.flip(samples.activities == WALKING, 1), 1), 1)[:, 1:]
    )


def test_the_arrival_point_teaches_no_step_and_samples_arrive_when_the_walks_do():
    """Walks up a corridor in 0.3 m steps that end 0-0.3 m short of their goal, each with the turn
    and the sitting down there: the standing after a walk's arrival point is no step of the walk
    (walk_steps leaves it out), so the step model keeps the walks' 0.3 m up to the goal instead of
    learning a stop where walks end (the old models: 0.02 m at 0.2 m from the goal, 0.17 m at 0.3 m),
    and samples from 1 m before the goal all arrive in 3 steps, as the walks would (before, 8 % crept
    and had not arrived after 7)."""
    from fallplan.fallrisk import WALKING
    from fallplan.patient.activities import assemble_trajectory
    from fallplan.prediction.motion_model import walk_steps
    from fallplan.trajectory import Trajectory

    rng = np.random.default_rng(5)
    goal = np.array([1.0, 4.1])
    walks = []
    for _ in range(16):
        y = np.arange(0.5 + rng.uniform(0.0, 0.3), 4.11, 0.3)
        path = np.column_stack([1.0 + rng.normal(0.0, 0.02, len(y)), y])
        arrays = assemble_trajectory(path, 0.5, np.pi / 2, 0.0, False, True, 2.0, 2.0, 0.8)
        walks.append(Trajectory(**arrays, start="S", goal="G"))
    xy, steps = walk_steps(walks[0])
    assert len(xy) == np.sum(walks[0].activity == WALKING) - 1
    np.testing.assert_allclose(np.linalg.norm(steps, axis=1), 0.3, atol=0.1)
    model = MotionModel(seed=0).fit({"G": walks}, {"G": goal})
    mean, _ = model.predict_step("G", goal - np.array([[0.0, 0.1], [0.0, 0.2], [0.0, 0.3]]))
    np.testing.assert_allclose(mean[:, 1], 0.3, atol=0.03)
    field = CachedField(model, (0.0, 0.0), (2.0, 5.0), 0.05)
    sampler = TrajectorySampler(field, {"G": goal}, 200, 8, goal_radius=0.15)
    prediction = sampler.sample(goal - [0.0, 1.0], {"G": 1.0}, seed=0, previous_xy=goal - [0.0, 1.3])
    distance = np.linalg.norm(prediction.positions - goal, axis=2)
    assert np.all(distance[:, 3:] < 0.15)


def test_finished_samples_get_a_floor_of_their_own():
    """Positions 2 s ahead of two kinds: samples still walking, whose spread (3-20 cm) is the truth's, and samples
    that all stand at their goal while the patients stop scattered about it, uniformly within 5 cm
    (the generator's goal jitter). Maximum likelihood gives the finished components a floor near the
    scatter's variance per axis (0.05**2 / 4), apart from the walking ones' floor; goal_mixture puts
    each floor on its own components."""
    from fallplan.prediction.evaluation import WALK_STATES, fit_position_density, goal_mixture

    rng = np.random.default_rng(0)
    finished = WALK_STATES.index("finished")
    cases = []
    for k in range(300):
        if k % 2:
            spread = rng.uniform(0.03, 0.2)
            positions = rng.normal(0.0, spread, (20, 2))
            truth = rng.normal(0.0, spread, 2)
            state = np.zeros(20, dtype=int)
        else:
            positions = rng.normal(0.0, 1e-3, (20, 2))
            radius, angle = 0.05 * np.sqrt(rng.uniform()), rng.uniform(0.0, 2 * np.pi)
            truth = radius * np.array([np.cos(angle), np.sin(angle)])
            state = np.full(20, finished)
        cases.append((positions, np.zeros(20, dtype=int), np.full(20, 0.05), state, truth))
    scale, floor, dof, floor_finished, _, _ = fit_position_density(cases)  # no distances: the slope is not learned
    assert floor_finished == pytest.approx(0.05**2 / 4, rel=0.5)
    assert abs(np.log(floor / floor_finished)) > 0.5 and 0.8 < scale < 1.5 and 2 < dof <= 1000
    positions = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.2, 0.0]])
    state = np.array([finished, finished, 0, 0])
    _, _, covariances = goal_mixture(
        positions, np.zeros(4, dtype=int), np.full(4, 0.25), [1e-4, 1e-4, 1e-2], state=state
    )
    np.testing.assert_allclose(np.diag(covariances[0]), [0.02 + 1e-4, 1e-4])  # walking: x spread 0.02 + its floor
    np.testing.assert_allclose(np.diag(covariances[1]), [1e-2, 1e-2])  # finished: its own floor


def test_where_patients_stop_scatters_more_the_farther_they_are_from_the_goal():
    """Finished samples all stand at the goal while the patients stop about it with a variance per axis of
    3e-4 m^2 plus 5e-3 m^2 per metre of their distance from the goal when predicted (0-1 m), beside
    walking cases: maximum likelihood finds both (fit_position_density), and goal_mixture makes the
    finished components that variance alone, whatever the finished samples' own spread."""
    from fallplan.prediction.evaluation import WALK_STATES, finished_variance, fit_position_density, goal_mixture

    rng = np.random.default_rng(1)
    finished = WALK_STATES.index("finished")
    cases = []
    for k in range(400):
        distance = rng.uniform(0.0, 1.0)
        if k % 4 == 0:
            spread = rng.uniform(0.03, 0.2)
            positions, truth = rng.normal(0.0, spread, (20, 2)), rng.normal(0.0, spread, 2)
            state = np.zeros(20, dtype=int)
        else:
            positions = rng.normal(0.0, 1e-3, (20, 2))
            truth = rng.normal(0.0, np.sqrt(3e-4 + 5e-3 * distance), 2)
            state = np.full(20, finished)
        cases.append((positions, np.zeros(20, dtype=int), np.full(20, 0.05), state, truth, np.array([distance])))
    scale, _, _, floor_finished, slope, _ = fit_position_density(cases)
    assert floor_finished == pytest.approx(3e-4, rel=0.6) and slope == pytest.approx(5e-3, rel=0.3)
    assert 0.7 < scale < 1.5
    positions = np.array([[0.0, 0.0], [0.1, 0.0], [1.0, 0.0], [1.2, 0.0]])
    state = np.array([finished, finished, 0, 0])
    variance = finished_variance(np.array([0.5]), 3e-4, 5e-3)
    _, _, covariances = goal_mixture(positions, np.zeros(4, dtype=int), np.full(4, 0.25), 1e-4, 1.0, state, variance)
    np.testing.assert_allclose(np.diag(covariances[0]), [0.02 + 1e-4, 1e-4])  # walking: its spread + its floor
    np.testing.assert_allclose(covariances[1], (3e-4 + 2.5e-3) * np.eye(2))  # finished: that variance alone
