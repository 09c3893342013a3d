"""The robot's motion planned with MathematicalProgram on the MultibodyPlant (room2)."""

import itertools
from dataclasses import replace

import numpy as np
import pytest
from pydrake.geometry import Box, Role

from fallplan.errors import ConfigError, InfeasibleError
from fallplan.robot import RobotMotionPlanner, RobotReach
from fallplan.robot.motion import DENSE_CHECK_SPACING, FOOTPRINT_RADIUS, MIN_DENSE_CHECKS, _MotionProgram
from fallplan.robot.reach import FOOTPRINT_BOXES


@pytest.fixture(scope="module")
def planner(room2):
    return RobotMotionPlanner(room2)


@pytest.fixture(scope="module")
def start(room2):
    return room2.robot_starts[0].robot


@pytest.fixture(scope="module")
def reach(room2, planner, start):
    return RobotReach(room2, start, space=planner.space)


def test_footprint_matches_the_models(planner):
    """The reach lattice's boxes are the robot's and the walker's collision boxes in the plant."""
    plant, inspector = planner.scene.plant, planner.scene.scene_graph.model_inspector()
    sizes = []
    for body in ("base_link", "walker"):
        instance = planner.scene.robot if body == "base_link" else planner.scene.walker
        (geometry,) = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(body, instance))
        shape = inspector.GetShape(geometry)
        assert isinstance(shape, Box)
        sizes.append((shape.width() / 2, shape.depth() / 2))
    assert [tuple(np.round(b[2:], 6)) for b in FOOTPRINT_BOXES] == [tuple(np.round(s, 6)) for s in sizes]
    assert planner.walker_offset == pytest.approx(FOOTPRINT_BOXES[1][0])
    assert all(inspector.GetProximityProperties(g) is not None for g in inspector.GetAllGeometryIds(Role.kProximity))


def test_plan_reaches_the_target_in_time_within_the_limits(planner, start, reach):
    target = np.array([4.9, 3.5])
    deadline = reach.lookup(target[None])[0][0] + 1.0
    plan = planner.plan(start, target, deadline, reach=reach)
    cfg = planner.config
    assert plan.arrival_time <= deadline + 1e-6
    np.testing.assert_allclose(plan.walker[-1], target, atol=cfg.target_tolerance + 1e-6)
    np.testing.assert_allclose(plan.base[0], [start.x, start.y, start.heading], atol=1e-9)
    dt = np.diff(plan.times)
    speed = np.linalg.norm(np.diff(plan.walker, axis=0), axis=1) / dt
    assert speed.max() <= cfg.max_speed * (1 + 1e-4)
    assert np.all(np.abs(np.diff(plan.base[:, 2])) / dt <= cfg.max_yaw_rate * (1 + 1e-4))
    velocity = np.vstack([np.zeros(2), np.diff(plan.walker, axis=0) / dt[:, None], np.zeros(2)])  # from and to rest
    assert np.linalg.norm(np.diff(velocity, axis=0), axis=1).max() / dt[0] <= cfg.max_acceleration * (1 + 1e-3)
    # Dense check along the executed motion, with SceneGraph: no penetration anywhere.
    for t in np.linspace(0, plan.arrival_time, 60):
        assert planner.min_distance(plan.base_at(t)) >= 0
    assert plan.cost == pytest.approx(plan.path_length + plan.arrival_time)
    assert plan.walker_velocity_at(plan.arrival_time + 1) == pytest.approx(np.zeros(2))


def test_facing_the_patient(planner, start, reach):
    target, patient = np.array([4.9, 3.5]), np.array([4.4, 3.5])
    plan = planner.plan(start, target, 20.0, facing_xy=patient, reach=reach)
    bearing = np.arctan2(*(patient - target)[::-1])
    error = (plan.base[-1, 2] - bearing + np.pi) % (2 * np.pi) - np.pi
    assert abs(error) <= planner.config.facing_tolerance + 1e-6


def test_too_early_is_infeasible_with_constraint_names(planner, start, reach):
    target = np.array([4.9, 3.5])
    with pytest.raises(InfeasibleError) as caught:
        planner.plan(start, target, 0.5 * reach.lookup(target[None])[0][0], reach=reach)
    assert caught.value.status and caught.value.infeasible_constraints
    assert "infeasible constraints" in str(caught.value)


@pytest.mark.parametrize(
    ("target", "deadline", "error", "match"),
    [
        ((5.56, 5.11), 10.0, InfeasibleError, "inside furniture"),
        ((np.nan, 3.0), 10.0, ConfigError, "target must be finite"),
        ((4.9, 3.5), -1.0, ConfigError, "deadline"),
        ((4.9, 3.5), np.inf, ConfigError, "deadline"),
    ],
)
def test_bad_requests(planner, start, target, deadline, error, match):
    with pytest.raises(error, match=match):
        planner.plan(start, target, deadline)


@pytest.mark.parametrize("target", [(5.09, 4.45), (4.79, 4.18), (5.06, 4.32)])
def test_motions_past_the_chair_corner_clear_the_room_between_knots(planner, start, reach, target):
    """Targets whose shortest motion passes the patient chair's corner (where knots and midpoints alone cut it)."""
    target = np.array(target)
    plan = planner.plan(start, target, reach.lookup(target[None])[0][0] + 0.5, reach=reach)
    walker = np.concatenate([np.linspace(a, b, 20, endpoint=False) for a, b in zip(plan.walker[:-1], plan.walker[1:])])
    assert np.linalg.norm(np.diff(walker, axis=0), axis=1).max() < 0.02
    for t in np.linspace(0.0, plan.arrival_time, 20 * (len(plan.times) - 1) + 1):
        assert planner.min_distance(plan.base_at(t)) >= 0


def test_the_dense_check_finds_a_collision_between_clear_samples(planner):
    """Two poses 5 cm clear of the room whose straight motion between them passes through the bathroom's wall."""
    free = [pose for pose in ((4.8, 3.4, 0.0), (4.8, 4.2, 0.0)) if planner.min_distance(pose) > 0.05]
    q = np.zeros((2, planner.nq))
    q[:, planner.base_index] = free
    assert len(free) == 2, "the test's premise failed: a pose is not clear of the room"
    assert planner._touching_segments(q) == {0}


def test_the_dense_check_skips_only_points_that_its_neighbours_prove_clear(planner, start, reach, monkeypatch):
    """Its verdicts equal those of looking at every check point: a plan's motion sampled finely (short
    intervals, mostly proven clear by their ends) and random jumps near it (some touch the room)."""
    rng = np.random.default_rng(3)
    plan = planner.plan(start, (4.9, 3.5), reach.lookup(np.array([[4.9, 3.5]]))[0][0] + 1.0, reach=reach)
    fine = np.array([plan.base_at(t) for t in np.linspace(0.0, plan.arrival_time, 30)])
    jumps = plan.base[rng.integers(len(plan.base), size=40)] + rng.normal(0, [0.2, 0.2, 0.3], (40, 3))
    poses = np.array([pose for pose in np.vstack([fine, jumps]) if planner.min_distance(pose) > 0.01])
    q = np.zeros((len(poses), planner.nq))
    q[:, planner.base_index] = poses
    travel = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) + FOOTPRINT_RADIUS * np.abs(np.diff(poses[:, 2]))
    every_point, points = set(), 0
    for k, distance in enumerate(travel):
        checks = max(int(np.ceil(distance / DENSE_CHECK_SPACING)), MIN_DENSE_CHECKS)
        points += checks - 1
        if any(
            planner.min_distance((1 - f) * poses[k] + f * poses[k + 1]) < 0.01 for f in np.arange(1, checks) / checks
        ):
            every_point.add(k)
    looked = []
    clearance_at = planner._clearance_at
    monkeypatch.setattr(planner, "_clearance_at", lambda x, cap: looked.append(x) or clearance_at(x, cap))
    assert planner._touching_segments(q) == every_point
    assert every_point, "the test's premise failed: no interval touches the room"
    assert len(looked) - len(q) < points / 2, "the dense check looked at most check points"


def test_start_in_collision(planner):
    with pytest.raises(InfeasibleError, match="in collision"):
        planner.plan((5.56, 5.11, 0.0), (4.9, 3.5), 10.0)


def test_reach_and_plan_agree_on_random_targets(room2, planner, start, reach):
    """200 targets uniform over the room's extent, deadlines uniform in [0.5, 10] s."""
    rng = np.random.default_rng(7)
    lower, upper = room2.bounds
    agree, reachable, reachable_agree = 0, 0, 0
    for _ in range(200):
        target, deadline = rng.uniform(lower, upper), rng.uniform(0.5, 10.0)
        says_reach = bool(reach.feasible([[*target, deadline]])[0])
        try:
            planner.plan(start, target, deadline, reach=reach)
            says_plan = True
        except InfeasibleError:
            says_plan = False
        agree += says_reach == says_plan
        if np.isfinite(reach.lookup(target[None])[0][0]):
            reachable += 1
            reachable_agree += says_reach == says_plan
    print(
        f"agreement {agree / 200:.3f}; on the {reachable} reachable targets {reachable_agree / max(reachable, 1):.3f}"
    )
    assert agree >= 190


def test_programs_are_built_once_and_updated_with_the_same_results(room2, planner, start, reach):
    targets = [np.array([4.9, 3.5]), np.array([5.2, 4.4]), np.array([4.9, 3.5])]
    plans = [planner.plan(start, t, reach.lookup(t[None])[0][0] + 1.5, reach=reach) for t in targets]
    programs = dict(planner._programs)
    again = planner.plan(start, targets[1], reach.lookup(targets[1][None])[0][0] + 1.5, reach=reach)
    assert planner._programs == programs  # no new program for a structure already built
    fresh = RobotMotionPlanner(room2, space=planner.space)
    for target, plan in ((targets[1], again), (targets[0], plans[2])):
        expected = fresh.plan(start, target, reach.lookup(target[None])[0][0] + 1.5, reach=reach)
        # Bit for bit: a program's constraints do not depend on the requests it solved before, so a
        # plan does not depend on which plans a worker made earlier.
        np.testing.assert_array_equal(plan.base, expected.base)
        fresh = RobotMotionPlanner(room2, space=planner.space)


def test_a_facing_the_lattice_cannot_reach_is_reported_without_solving(planner, start, reach):
    target = np.array([4.9, 3.5])
    heading = reach.path_to(target)[-1, 2]
    # Every heading the lattice reaches at the target, and the bearing farthest from all of them.
    cell, _ = reach.space.cell_of(target[None])
    reachable = reach.space.headings[np.isfinite(reach.node_length[cell[0]])]
    candidates = np.linspace(-np.pi, np.pi, 721)
    gap = np.array([np.min(np.abs((c - reachable + np.pi) % (2 * np.pi) - np.pi)) for c in candidates])
    bearing = candidates[np.argmax(gap)]
    cfg = planner.config
    assert gap.max() > cfg.facing_tolerance + cfg.trust_angle, (
        f"the test's premise failed: every facing is reachable at {target.tolist()} (lattice heading {heading:.2f})"
    )
    patient = target + 0.5 * np.array([np.cos(bearing), np.sin(bearing)])
    with pytest.raises(InfeasibleError) as caught:
        planner.plan(start, target, 20.0, facing_xy=patient, reach=reach)
    assert caught.value.status == "facing_unreachable"


#: The request that failed on 1 of the 40 replans of ``benchmarks/bench_replan.py`` (paper CEM, the
#: models of /work/data/paper5): the robot at its start, the walker to just behind it, no facing. Its
#: shortest lattice path turns the robot about the walker next to a corner of the room, which reaches
#: between two of the lattice's headings, so the warm start cut the corner and SNOPT ran out of iterations.
BENCHMARK_FAILURE = (np.array([5.926220318813961, 2.4266922577742407]), 7.1291333203031115)


def test_the_default_planner_plans_the_replan_benchmarks_failing_request(planner, start, reach):
    target, deadline = BENCHMARK_FAILURE
    plan = planner.plan(start, target, deadline, reach=reach)
    np.testing.assert_allclose(plan.walker[-1], target, atol=planner.config.target_tolerance + 1e-6)
    assert plan.arrival_time <= deadline + 1e-6


def _closest_between(planner, poses, samples=12):
    """The smallest clearance (m) on the straight motions between consecutive base poses, endpoints excluded."""
    q = np.zeros(planner.nq)
    closest = []
    for a, b in itertools.pairwise(poses):
        for f in np.arange(1, samples) / samples:
            q[planner.base_index] = (1 - f) * a + f * b
            closest.append(planner._clearance_at(q, 1.0))
    return min(closest)


def test_the_warm_start_path_keeps_the_clearance_between_lattice_nodes(planner, start, reach):
    """The shortest lattice path to the request cuts a corner between nodes; the path the planner asks for does not."""
    target, _ = BENCHMARK_FAILURE
    clearance = planner.config.clearance
    shortest = reach.path_to(target)
    assert _closest_between(planner, shortest[1:]) < clearance - 0.005  # the failure's cause: 0.017 m
    clear = reach.path_to(target, clear_edges=planner._clear_edges)
    np.testing.assert_allclose(clear[0], shortest[0])
    np.testing.assert_allclose(clear[-1], shortest[-1])
    assert _closest_between(planner, clear[1:]) >= clearance - 0.005


def test_the_warm_start_path_does_not_depend_on_the_requests_before(room2, planner, start):
    """Searches without refused edges are remembered per reach field; a path is the same from a fresh one."""
    target, _ = BENCHMARK_FAILURE
    fresh = RobotReach(room2, start, space=planner.space).path_to(target, clear_edges=planner._clear_edges)
    used = RobotReach(room2, start, space=planner.space)
    for other in ([6.16, 2.24], [5.9, 2.3], [4.9, 3.5]):
        used.path_to(np.array(other), clear_edges=planner._clear_edges)
    np.testing.assert_array_equal(used.path_to(target, clear_edges=planner._clear_edges), fresh)


def test_each_clearance_constraint_is_named_for_its_own_point_and_pair(planner, start, reach):
    """A violated clearance is reported by its own knot, midpoint or probe and pair (descriptions are per evaluator)."""
    target = np.array([4.9, 3.5])
    planner.plan(start, target, reach.lookup(target[None])[0][0] + 1.0, reach=reach)
    for program in planner._programs.values():
        names = [
            b.evaluator().get_description()
            for b in program.program.GetAllConstraints()
            if b.evaluator().get_description().startswith("clearance")
        ]
        assert len(names) == len(set(names))
        points = {name.split(":")[0] for name in names}
        assert points <= {point for point, _, _ in program._clearance_points(np.zeros((program.knots + 1, planner.nq)))}
        assert all(len(name.split(":")[1].split("/")) == 2 for name in names)


#: Requests of ``benchmarks/bench_replan.py`` (the models of /work/data/paper5; replan 5 at 4868d3c,
#: replan 19 at ae0d43c) that SNOPT failed, at the iteration limit or locally infeasible: the robot
#: turns about 90 degrees between the wall behind the door and the bathroom's wall, the walker near the
#: one and the base near the other at once. One minimum-distance constraint over all pairs switched
#: between the two, and SNOPT zig-zagged (it planned them from 3 and 6 of 20 warm starts moved by 2 mm).
TURNS_BETWEEN_WALLS = [
    (np.array([6.174423086543588, 2.5486182485342628]), 6.940456860997684),
    (np.array([6.103930679235958, 2.3010478241115977]), 6.201310120171968),
]
TURN_BETWEEN_WALLS = TURNS_BETWEEN_WALLS[0]


def _keeps_clearance_everywhere(planner, plan):
    """Whether every knot and midpoint of ``plan`` after the first interval keeps the clearance from every pair."""
    q = np.zeros((len(plan.base), planner.nq))
    q[:, planner.base_index] = plan.base
    points = [*q[2:], *(0.5 * (q[1:-1] + q[2:]))]
    return min(planner._clearance_at(x, 1.0) for x in points) >= planner.config.clearance - 1e-5


@pytest.mark.parametrize("target, deadline", TURNS_BETWEEN_WALLS)
def test_the_default_planner_plans_a_turn_between_two_walls(planner, start, reach, target, deadline):
    plan = planner.plan(start, target, deadline, reach=reach)
    np.testing.assert_allclose(plan.walker[-1], target, atol=planner.config.target_tolerance + 1e-6)
    assert plan.arrival_time <= deadline + 1e-6
    assert _keeps_clearance_everywhere(planner, plan)


def test_a_turn_between_two_walls_plans_from_warm_starts_moved_by_millimetres(planner, start, reach, monkeypatch):
    """Whether the solver finds the plan does not hang on the warm start's last millimetres (seeded draws)."""
    target, deadline = TURN_BETWEEN_WALLS
    initial_guess = planner._initial_guess
    for seed in range(4):
        rng = np.random.default_rng(seed)

        def moved(lattice, n, duration, rng=rng):
            guess = initial_guess(lattice, n, duration)
            guess[1:-1, planner.base_index[:2]] += rng.normal(0.0, 0.002, (n - 2, 2))
            return guess

        monkeypatch.setattr(planner, "_initial_guess", moved)
        plan = planner.plan(start, target, deadline, reach=reach)
        np.testing.assert_allclose(plan.walker[-1], target, atol=planner.config.target_tolerance + 1e-6)


def test_a_piece_of_the_room_that_the_solution_comes_near_is_held_too(room2, planner, start, reach, monkeypatch):
    """With pairs chosen only where the warm start touches the room, the plan still keeps the clearance from all."""
    narrow = RobotMotionPlanner(room2, replace(planner.config, pair_distance=1e-3), space=planner.space)
    unheld = []
    find_unheld = _MotionProgram.unheld_pairs
    monkeypatch.setattr(
        _MotionProgram, "unheld_pairs", lambda self, result: unheld.append(find_unheld(self, result)) or unheld[-1]
    )
    target, deadline = TURN_BETWEEN_WALLS
    plan = narrow.plan(start, target, deadline, reach=reach)
    assert unheld[0] and not unheld[-1]  # the first solution came too near an unheld piece; the last did not
    assert _keeps_clearance_everywhere(narrow, plan)
