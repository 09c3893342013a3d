"""Patient motion generation: the trajectory optimisation, its checks, activities and modes."""

from dataclasses import replace

import numpy as np
import pytest
from pydrake.solvers import SnoptSolver

from fallplan.errors import ConfigError, InfeasibleError, RoomSpecError
from fallplan.fallrisk import SIT_TO_STAND, STAND_TO_SIT, STANDING, WALKING, FallRiskModel
from fallplan.patient import GeneratorConfig, PatientMotionGenerator, activities, optimization
from fallplan.patient import generator as generator_module
from fallplan.patient.generator import SceneGraphClearance, timed_path
from fallplan.room.spec import room_from_dict
from fallplan.trajectory import densify as dense


@pytest.fixture(scope="module")
def generator(room2):
    return PatientMotionGenerator(room2)


@pytest.fixture(scope="module")
def clearance_checker(room2):
    return SceneGraphClearance(room2)


@pytest.fixture(scope="module")
def bed_to_toilet(generator):
    return generator.generate("Bed_R", "Toilet", seed=3)


def test_trajectory_from_bed_to_toilet(room2, bed_to_toilet, clearance_checker):
    trajectory = bed_to_toilet
    start, goal = room2.place("Bed_R").start.pose.xy, room2.place("Toilet").goal.pose.xy
    assert np.linalg.norm(trajectory.xy[0] - start) <= 0.05 + 1e-12  # jittered within the radius
    assert np.linalg.norm(trajectory.xy[-1] - goal) <= 0.05 + activities.arrival_radius(0.05)  # jitter, arrival
    np.testing.assert_allclose(np.diff(trajectory.t), 0.5)
    assert trajectory.activity[0] == SIT_TO_STAND and trajectory.activity[-1] == STAND_TO_SIT
    assert (trajectory.activity == WALKING).sum() >= 6
    assert trajectory.speed.max() <= trajectory.metadata["max_speed"] * (1 + 1e-4)
    assert clearance_checker.min_distance(dense(trajectory.xy)).min() > 0
    assert not trajectory.aided and trajectory.start == "Bed_R" and trajectory.goal == "Toilet"


def test_walking_part_keeps_clearance_away_from_the_ends(generator, clearance_checker):
    xy = generator.generate("Bed_L", "Toilet", seed=4).xy
    start, goal = xy[0], xy[-1]
    points = dense(xy)
    away = (np.linalg.norm(points - start, axis=1) > 0.6) & (np.linalg.norm(points - goal, axis=1) > 0.6)
    assert away.sum() > 30
    assert clearance_checker.min_distance(points[away]).min() >= 0.1 - 2e-3


def test_a_walking_point_has_a_step_of_the_arrival_length_beside_it(generator):
    """No generated walking point has both adjacent steps under MIN_STEP_M; the walk ends at its last such step
    (a creep shorter than that may follow where holding it would stop too hard), and the patient stops
    there within the acceleration limit."""
    for k, (start, goal) in enumerate((("Bed_R", "Toilet"), ("Main Door", "Bed_R"), ("Sink-Bath", "Bed_L"))):
        trajectory = generator.generate(start, goal, seed=k)
        step = np.linalg.norm(np.diff(trajectory.xy, axis=0), axis=1)
        before, after = np.append(0.0, step), np.append(step, 0.0)
        walking = np.flatnonzero(trajectory.activity == WALKING)
        assert np.all((before[walking] >= activities.MIN_STEP_M) | (after[walking] >= activities.MIN_STEP_M))
        assert before[walking[-1]] >= activities.MIN_STEP_M  # arrived by a full step
        assert np.all(step[walking[-1] :] < activities.MIN_STEP_M)  # then at most a creep: turning and sitting down
        velocity = np.diff(trajectory.xy, axis=0) / generator.config.dt
        stop = np.linalg.norm(np.diff(velocity[walking[-1] - 1 :], axis=0), axis=1) / generator.config.dt
        assert stop.max() <= generator.config.max_acceleration * (1 + 1e-4) + 1e-6


def test_arrival_holds_creeping_steps_and_ends_at_the_last_full_step():
    creep = np.array([[0.0, 0], [0.3, 0], [0.6, 0], [0.62, 0], [0.63, 0], [0.64, 0], [0.72, 0], [0.74, 0], [0.75, 0]])
    walk = activities.arrive(creep)
    # 0.62-0.64 are held at 0.6, then one step to 0.72; the last 3 cm are not walked.
    np.testing.assert_allclose(walk[:, 0], [0.0, 0.3, 0.6, 0.6, 0.6, 0.6, 0.72])
    np.testing.assert_array_equal(activities.walking_points(walk), [True, True, True, False, False, True, True])
    unheld = activities.arrive(creep, hold=0.0)  # the same end; the creep stays (standing by walking_points)
    np.testing.assert_allclose(unheld[:, 0], creep[:7, 0])
    arrays = activities.assemble_trajectory(unheld, 0.5, 0.0, None, False, False, 2.0, 2.0, 0.8)
    assert list(arrays["activity"][1:]) == [WALKING, WALKING, STANDING, STANDING, WALKING, WALKING, STANDING]
    # The solver passes its goal (x = 0.9) by 3 cm, waits by a support and comes back: it arrived at the pass.
    detour = np.array([[0.0, 0], [0.3, 0], [0.6, 0], [0.9, 0.03], [1.1, 0.2], [1.1, 0.2], [0.9, 0.0]])
    np.testing.assert_array_equal(activities.arrive(detour), detour[:4])
    # Within the generator's arrival radius (its 5 cm jitter + MIN_STEP_M), a pass 8 cm from the goal arrives.
    passing = np.array([[0.0, 0], [0.3, 0], [0.6, 0], [0.82, 0.0], [0.9, 0.13], [0.9, 0.13], [0.9, 0.0]])
    np.testing.assert_array_equal(activities.arrive(passing, radius=activities.arrival_radius(0.05)), passing[:4])
    assert len(activities.arrive(passing)) == len(passing)  # not within MIN_STEP_M before the end


def test_a_walk_that_arrives_at_speed_walks_on_until_it_can_stop():
    """At the arrival radius the patient steps 0.21 m per 0.5 s, a stop of 0.84 m/s^2 (limit 0.6): the walk
    follows the solver's slowing-down 5 cm past the goal (x = 1.0) to its 0.09 m step (a stop of 0.36 m/s^2),
    and the creep and the way back after it are not walked."""
    passing = np.array(
        [[0.0, 0], [0.15, 0], [0.45, 0], [0.75, 0], [0.96, 0], [1.05, 0], [1.08, 0], [1.04, 0], [1.0, 0]]
    )
    stop = activities.stop_step(0.6, 0.5)
    assert stop == pytest.approx(0.15)
    np.testing.assert_array_equal(activities.arrive(passing), passing[:5])  # without a stop limit: at the radius
    walk = activities.arrive(passing, stop=stop)
    np.testing.assert_array_equal(walk, passing[:6])
    assert np.linalg.norm(walk[-1] - walk[-2]) <= stop
    # Where the step at the radius is short enough already, the walk ends there as before.
    slow = np.array([[0.0, 0], [0.15, 0], [0.3, 0], [0.45, 0], [0.57, 0], [0.6, 0]])
    np.testing.assert_array_equal(activities.arrive(slow, stop=stop), activities.arrive(slow))


def test_the_post_check_counts_the_stop_after_the_last_waypoint(room2):
    """A walk cut off at speed stops harder than the acceleration limit: check_walk rejects it."""
    generator = PatientMotionGenerator(room2, check_with_scenegraph=False)
    problem, start_clearance, goal_clearance = captured_problem(generator, "Bed_R", "Toilet", seed=1)
    waypoints = optimization.solve_walk(problem, start_clearance, goal_clearance)
    generator.check_walk(waypoints, problem, start_clearance, goal_clearance)  # the solver stops at its goal
    steps = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    fast = int(np.argmax(steps)) + 1  # the end of the longest step
    assert steps[fast - 1] > activities.stop_step(problem.max_acceleration, problem.dt)
    with pytest.raises(InfeasibleError, match="acceleration"):
        generator.check_walk(waypoints[: fast + 1], problem, start_clearance, goal_clearance)


def test_same_seed_same_trajectory(generator):
    a = generator.generate("Bed_L", "Main Door", seed=11)
    b = generator.generate("Bed_L", "Main Door", seed=11)
    c = generator.generate("Bed_L", "Main Door", seed=12)
    np.testing.assert_array_equal(a.xy, b.xy)
    assert a.metadata["max_speed"] == b.metadata["max_speed"]
    assert a.metadata["max_speed"] != c.metadata["max_speed"]


def test_support_seeking_pulls_paths_toward_supports(room2):
    model = FallRiskModel(room2)
    distances = {}
    for weight in (0.0, 6.0):
        config = GeneratorConfig(
            jitter=0.0, unaided=replace(GeneratorConfig().unaided, support_weight=(weight, weight), speed_std=0.0)
        )
        generator = PatientMotionGenerator(room2, config, check_with_scenegraph=False)
        per_point = []
        for start, goal in (("Bed_R", "Main Door"), ("Bed_L", "Toilet"), ("Chair-Visitor", "Main Door")):
            trajectory = generator.generate(start, goal, seed=0)
            walking = trajectory.xy[trajectory.activity == WALKING]
            d = np.linalg.norm(walking[:, None, :] - model.support_points[None], axis=-1).min(axis=1)
            per_point.append(d)
        distances[weight] = np.concatenate(per_point).mean()
    assert distances[6.0] < distances[0.0] - 0.01, distances


def test_aided_mode(generator):
    trajectory = generator.generate("Bed_R", "Main Door", aided=True, seed=5)
    assert trajectory.aided
    assert trajectory.metadata["support_weight"] == 0.0
    assert trajectory.metadata["max_speed"] <= generator.config.aided.speed_max


def test_aided_continuation_from_mid_path(room2, generator, bed_to_toilet, clearance_checker):
    k = int(np.flatnonzero(bed_to_toilet.activity == WALKING)[3])
    xy, heading = bed_to_toilet.xy[k], bed_to_toilet.heading[k]
    velocity = (bed_to_toilet.xy[k + 1] - bed_to_toilet.xy[k]) / 0.5
    continuation = generator.continue_aided(xy, velocity, heading, "Toilet", seed=1, t0=bed_to_toilet.t[k])
    np.testing.assert_allclose(continuation.xy[0], xy)
    assert continuation.t[0] == bed_to_toilet.t[k]
    assert continuation.aided and SIT_TO_STAND not in continuation.activity
    first_velocity = (continuation.xy[1] - continuation.xy[0]) / 0.5
    assert np.linalg.norm(first_velocity - velocity) / 0.5 <= generator.config.max_acceleration * (1 + 1e-4)
    assert clearance_checker.min_distance(dense(continuation.xy)).min() > 0


def test_ipopt_is_selectable(room2):
    generator = PatientMotionGenerator(room2, GeneratorConfig(solver="ipopt"), check_with_scenegraph=False)
    trajectory = generator.generate("Bed_R", "Main Door", seed=2)
    assert trajectory.metadata["solver"] == "ipopt"


def test_failed_solve_reports_solver_status_and_constraints(room2):
    generator = PatientMotionGenerator(room2, GeneratorConfig(horizon=3, max_horizon=3), check_with_scenegraph=False)
    with pytest.raises(InfeasibleError) as caught:
        generator.generate("Bed_L", "Toilet", seed=0)
    error = caught.value
    assert error.solver in ("snopt", "ipopt") and error.status
    assert error.infeasible_constraints
    assert "infeasible constraints" in str(error)


def test_a_locally_infeasible_continuation_is_not_retried_with_the_other_solver(generator, monkeypatch):
    # A hand-off of the paper's experiment: the patient walks at 0.57 m/s toward the bed's corner,
    # too fast to keep the aided clearance. SNOPT ends both horizons locally infeasible; IPOPT,
    # started from there, used to run into its iteration limit for 5-40 s.
    solvers = []
    solve = generator_module.solve_walk
    monkeypatch.setattr(
        generator_module, "solve_walk", lambda problem, *a: solvers.append(problem.solver) or solve(problem, *a)
    )
    with pytest.raises(InfeasibleError) as caught:
        generator.continue_aided([5.1893, 3.2092], [-0.25, -0.5145], -2.023, "Toilet", seed=0, t0=5.0)
    assert caught.value.status == generator_module.LOCALLY_INFEASIBLE
    assert solvers == ["snopt", "snopt"] and str(caught.value).startswith("2 attempts failed")


def captured_problem(generator, start, goal, seed):
    """The WalkProblem the generator builds for one draw (its first attempt), and the clearances of its ends."""
    captured = {}

    def capture(problem, start_clearance, goal_clearance):
        captured.setdefault("problem", (problem, start_clearance, goal_clearance))  # not the retries'
        raise InfeasibleError("captured")

    original = optimization.solve_walk
    import fallplan.patient.generator as generator_module

    generator_module.solve_walk = capture
    try:
        sample = generator.draw_sample(start, goal, False, np.random.default_rng(seed))
        with pytest.raises(InfeasibleError):
            generator.walk(sample.start_xy, sample.goal_xy, sample.max_speed, sample.support_weight, False)
    finally:
        generator_module.solve_walk = original
    return captured["problem"]


def test_turn_rate_constraint_holds_rest_strictly_inside_and_the_limit_for_walking_steps():
    limit = 0.6
    turn = optimization._TurnRateConstraint(3, limit)
    rest = np.zeros(6)
    assert turn.value_and_jacobian(rest)[0][0] < turn.slack  # not on a zero-gradient boundary
    rng = np.random.default_rng(0)
    for _ in range(2000):
        lengths = rng.uniform(optimization.TURN_MIN_STEP_M, 0.6, size=2)
        first, angle = rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)
        a = lengths[0] * np.array([np.cos(first), np.sin(first)])
        b = lengths[1] * np.array([np.cos(first + angle), np.sin(first + angle)])
        z = np.concatenate([np.zeros(2), a, a + b])
        if turn.value_and_jacobian(z)[0][0] <= turn.slack:
            assert abs(angle) <= limit


def test_required_clearance_is_smooth_and_exact_away_from_its_corners():
    rng = np.random.default_rng(1)
    points = rng.uniform(-1.5, 2.5, size=(3000, 2))
    start, goal = np.zeros(2), np.array([1.0, 1.0])
    args = (0.1, start, goal, 0.02, 0.05, 0.25, 0.5)
    bound, gradient = optimization.required_clearance(points, *args)
    step = 1e-6
    numeric = np.column_stack(
        [
            (
                optimization.required_clearance(points + step * e, *args)[0]
                - optimization.required_clearance(points - step * e, *args)[0]
            )
            / (2 * step)
            for e in np.eye(2)
        ]
    )
    np.testing.assert_allclose(gradient, numeric, atol=1e-6)
    sharp = np.full(len(points), 0.1)
    for end, clearance in ((start, 0.02), (goal, 0.05)):
        distance = np.linalg.norm(points - end, axis=1)
        sharp = np.minimum(sharp, clearance + 0.25 * np.maximum(distance - 0.5, 0.0))
    assert np.all(bound <= sharp + 0.25 * optimization.CLEARANCE_BLEND_M / 8 + 1e-12)
    assert np.all(bound >= sharp - 2 * optimization.CLEARANCE_BLEND_M / 8 - 1e-12)  # two rounded minima


def test_clearance_jacobian_matches_finite_differences(room2):
    generator = PatientMotionGenerator(room2, GeneratorConfig(jitter=0.0), check_with_scenegraph=False)
    problem, start_clearance, goal_clearance = captured_problem(generator, "Toilet", "Bed_L", seed=0)
    constraint = optimization._ClearanceConstraint(problem, start_clearance, goal_clearance)
    z = problem.warm_start.ravel() + 0.02 * np.random.default_rng(2).normal(size=problem.warm_start.size)
    _, jacobian = constraint.value_and_jacobian(z)
    step = 1e-6
    numeric = np.column_stack(
        [
            (constraint.value_and_jacobian(z + step * e)[0] - constraint.value_and_jacobian(z - step * e)[0])
            / (2 * step)
            for e in np.eye(len(z))
        ]
    )
    np.testing.assert_allclose(jacobian, numeric, atol=1e-6)
    pattern = set(constraint.sparsity())
    assert set(zip(*np.nonzero(np.abs(numeric) > 1e-9), strict=True)) <= pattern


def test_clearance_pairs_left_out_are_added_when_the_solution_needs_them(room2):
    generator = PatientMotionGenerator(room2, GeneratorConfig(jitter=0.0), check_with_scenegraph=False)
    problem, start_clearance, goal_clearance = captured_problem(generator, "Bed_R", "Toilet", seed=1)
    none = replace(problem, pair_radius=0.0)
    assert len(optimization.clearance_pairs(none, start_clearance, goal_clearance)) == 0
    program, z = optimization.build_program(none, start_clearance, goal_clearance)
    unconstrained = SnoptSolver().Solve(program).GetSolution(z).reshape(-1, 2)
    no_pairs = np.empty((0, 2), dtype=int)
    assert len(optimization._violated_pairs(none, start_clearance, goal_clearance, unconstrained, no_pairs))
    waypoints = optimization.solve_walk(none, start_clearance, goal_clearance)
    generator.check_walk(waypoints, problem, start_clearance, goal_clearance)


def test_long_walks_with_standing_steps_solve_at_the_first_attempt(room2):
    # Chair-Visitor -> Main Door goes round the bed (about 5 m) and stands near supports: with the
    # cones' default smoothed-norm evaluation SNOPT cycled at their tips and stopped at its
    # iteration limit on these draws; in the quadratic form they solve at the first attempt.
    generator = PatientMotionGenerator(room2, check_with_scenegraph=False)
    for seed in (16, 22):
        problem, start_clearance, goal_clearance = captured_problem(generator, "Chair-Visitor", "Main Door", seed)
        waypoints = optimization.solve_walk(problem, start_clearance, goal_clearance)
        generator.check_walk(waypoints, problem, start_clearance, goal_clearance)
        assert np.linalg.norm(waypoints[-1] - problem.goal) < 1e-6


def test_warm_start_walks_within_the_limits():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.5]])
    for initial in (0.0, 0.3):
        xy = timed_path(path, 20, 0.5, 0.6, 0.5, initial_speed=initial)
        velocity = np.vstack([[initial, 0.0], np.diff(xy, axis=0) / 0.5])
        assert np.linalg.norm(velocity, axis=1).max() <= 0.6 + 1e-9
        along = np.linalg.norm(velocity, axis=1)
        assert np.abs(np.diff(along)).max() / 0.5 <= 0.5 + 1e-9
        np.testing.assert_allclose(xy[-3:], path[-1:].repeat(3, axis=0))
    assert np.linalg.norm(timed_path(path, 5, 0.5, 0.6, 0.5)[-3] - path[-1]) < 1e-9  # stretched to arrive


def test_too_slow_for_the_horizon_is_reported(room2):
    generator = PatientMotionGenerator(room2, GeneratorConfig(max_horizon=6), check_with_scenegraph=False)
    with pytest.raises(InfeasibleError, match="max_horizon"):
        generator.generate("Bed_L", "Toilet", seed=0)


def test_bad_requests(room2, generator):
    with pytest.raises(RoomSpecError, match="Kitchen"):
        generator.generate("Bed_R", "Kitchen")
    with pytest.raises(ConfigError, match="same place"):
        generator.generate("Toilet", "Toilet")
    with pytest.raises(ConfigError, match="no goal pose"):
        generator.generate("Bed_R", "Chair-Patient")
    with pytest.raises(ConfigError, match="max_acceleration"):
        GeneratorConfig(max_acceleration=0.0)
    with pytest.raises(ConfigError, match="speed_min"):
        GeneratorConfig(unaided=replace(GeneratorConfig().unaided, speed_min=-1.0))
    with pytest.raises(ConfigError, match="unknown keys"):
        GeneratorConfig.from_dict({"speed": 3})


def enclosed_goal_room():
    """A room whose goal sits in a pocket closed by furniture on every side."""

    def box(name, center, size):
        return {
            "name": name,
            "kind": "cabinet",
            "height": 1.0,
            "support": 1.1,
            "box": {"center": center, "size": size},
        }

    return room_from_dict(
        {
            "name": "pocket",
            "areas": [{"name": "room", "floor_risk": 1.0, "polygon": [[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]}],
            "furniture": [
                box("left", [2.55, 3.0], [0.1, 1.2]),
                box("right", [3.45, 3.0], [0.1, 1.2]),
                box("bottom", [3.0, 2.45], [1.0, 0.1]),
                box("top", [3.0, 3.55], [1.0, 0.1]),
            ],
            "walls": [],
            "places": [
                {"name": "A", "start": {"pose": [0.5, 0.5, 0.0]}},
                {"name": "B", "goal": {"pose": [3.0, 3.0, 0.0]}},
            ],
            "goal_sets": {"A": {"B": 1.0}},
        },
        source="pocket.yaml",
    )


def test_enclosed_goal_is_reported():
    generator = PatientMotionGenerator(enclosed_goal_room(), check_with_scenegraph=False)
    with pytest.raises(InfeasibleError, match="no collision-free path"):
        generator.generate("A", "B", seed=0)


def test_fall_scores_along_a_trajectory(room2, bed_to_toilet):
    model = FallRiskModel(room2)
    scores = model.score_trajectory(bed_to_toilet)
    assert scores.shape == (len(bed_to_toilet),)
    aided = model.score_trajectory(replace(bed_to_toilet, aided=True))
    assert np.all(aided <= scores + 1e-12) and np.any(aided < scores)
    sitting = bed_to_toilet.activity == SIT_TO_STAND
    expected = model.score_points(
        bed_to_toilet.xy[sitting], activity=SIT_TO_STAND, turn_rate=bed_to_toilet.turn_rate[sitting]
    )
    np.testing.assert_allclose(scores[sitting], expected)


def test_dense_resampling(bed_to_toilet):
    fine = bed_to_toilet.resample(0.1)
    assert len(fine) == 5 * (len(bed_to_toilet) - 1) + 1
    np.testing.assert_allclose(fine.xy[::5], bed_to_toilet.xy, atol=1e-12)
    np.testing.assert_array_equal(fine.activity[::5], bed_to_toilet.activity)
