"""The supplement's patient-motion problem in Drake's MathematicalProgram.

Decision variables are the waypoints zeta_0..zeta_h (a flat vector, zeta_t = z[2t:2t+2]) at a
fixed step dt. The problem is

    min   sum_t ||zeta_t - zeta_g||^2 + lambda * d_t            (d_t: soft-min squared distance
    s.t.  zeta_0 = start, zeta_{h-1} = zeta_h = goal                   to the support points)
          ||zeta_{t+1} - zeta_t|| <= v_max dt                    (speed, Lorentz cones, quadratic form)
          ||zeta_{t+1} - 2 zeta_t + zeta_{t-1}|| <= a_max dt^2   (acceleration, the same)
          angle(zeta_t - zeta_{t-1}, zeta_{t+1} - zeta_t) <= w_max dt   (turn rate, walking steps)
          sd(s_j) >= sqrt(r(s_j)^2 + (spacing_j/2)^2) at samples s_j of every segment
                                                                (clearance, one vectorised constraint)
          lower <= zeta_t <= upper                              (inside the room)

Quadratic and linear parts are added in matrix form; the support cost, the turn-rate and the
clearance constraints are vectorised Python evaluators with analytic gradients and declared
sparsity. Four details keep SNOPT's first attempt successful (see ``benchmarks/bench_patient.py``):
the turn-rate constraint has a small slack, so a patient at rest is strictly inside it instead of
on a degenerate, zero-gradient boundary; the clearance bound's corners near the ends are rounded
(:func:`smooth_ramp`) and its inflation uses the actual sub-segment lengths, not the longest
possible one (which made the first steps of a fast patient leaving a tight start infeasible); and
only (sample, obstacle) pairs near the warm start are constrained, with pairs added when a
solution needs them (:func:`solve_walk`).
The speed and acceleration cones are evaluated in their quadratic form, (v_max dt)^2 -
||step||^2 >= 0 (Drake's ``kNonconvex`` evaluation; the cone's radius is a constant here, so the
set is the same convex disc). Drake's default (``kConvexSmooth``) evaluates r - ||step||, which is
not differentiable at the cone's tip, with a gradient smoothed over sqrt(eps); every standing step
and the acceleration of every cruising step lie there, and SNOPT's subproblems then cycle until
its iteration limit. Long walks with many such steps failed so: Chair-Visitor -> Main Door at the
first attempt in more than half of the unaided draws.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import LorentzConeConstraint, MathematicalProgram

from fallplan import solving
from fallplan.errors import InfeasibleError
from fallplan.room.geometry import Rectangles

#: The optimisation enforces this fraction of the turn-rate limit, so that solver tolerances
#: and the constraint's slack at rest (see _TurnRateConstraint) never show in the post-check.
TURN_RATE_MARGIN = 0.95
#: Steps shorter than this (m per dt; 0.1 m/s at dt = 0.5 s) are standing, not walking: they carry
#: no heading, the turn-rate limit holds between longer steps, and the post-check measures those.
TURN_MIN_STEP_M = 0.05
#: SNOPT's major-iteration cap: a solve that needs more is stuck, and a retry with a longer
#: horizon (see PatientMotionGenerator) is cheaper than waiting.
SNOPT_MAJOR_ITERATIONS = 150
#: Solves with more clearance pairs when a solution violates one left out (see solve_walk).
CLEARANCE_ROUNDS = 3
#: Speed and acceleration cones as r^2 - ||x||^2 >= 0 (r constant): smooth at the tip (see the module docstring).
_CONE_FORM = LorentzConeConstraint.EvalType.kNonconvex
CLEARANCE_PAIR_TOLERANCE_M = 1e-6


@dataclass(frozen=True)
class WalkProblem:
    """One instance of the patient-motion problem (all lengths in metres, times in seconds)."""

    start: np.ndarray
    goal: np.ndarray
    horizon: int
    dt: float
    max_speed: float
    max_acceleration: float
    max_turn_rate: float
    support_weight: float
    smoothness_weight: float
    support_points: np.ndarray
    support_softmin: float
    obstacles: Rectangles
    clearance: float
    samples_per_segment: int
    end_relaxation_slope: float
    end_free_radius: float
    room_lower: np.ndarray
    room_upper: np.ndarray
    warm_start: np.ndarray
    start_velocity: np.ndarray | None = None
    solver: str = "snopt"
    pair_radius: float = np.inf  # clearance pairs farther apart than this (m) at the warm start are left out

    def sample_weights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Clearance samples as (first waypoint, second waypoint, fraction along the segment)."""
        n = self.samples_per_segment
        steps = np.repeat(np.arange(self.horizon), n)
        fraction = np.tile(np.arange(n) / n, self.horizon)
        first = np.append(steps, self.horizon)
        second = np.append(np.minimum(steps + 1, self.horizon), self.horizon)
        return first, second, np.append(fraction, 0.0)


#: Width (m) over which the corners of the relaxed clearance bound are rounded (see required_clearance).
CLEARANCE_BLEND_M = 0.04


def smooth_ramp(x, width: float = CLEARANCE_BLEND_M):
    """max(0, x) with its corner rounded by a parabola over |x| < width / 2; the value and the slope.

    Equal to max(0, x) outside that band and at most width / 8 above it inside: C1, so that a
    solver's linearisation does not jump where the bound switches branches.
    """
    x = np.asarray(x, float)
    half = 0.5 * width
    inside = np.abs(x) < half
    value = np.where(inside, (x + half) ** 2 / (2 * width), np.maximum(x, 0.0))
    slope = np.where(inside, (x + half) / width, (x > 0).astype(float))
    return value, slope


def required_clearance(points, base, start, goal, start_clearance, goal_clearance, slope, free_radius):
    """Clearance required at ``points``: ``base``, relaxed near a start or goal inside the band.

    Within ``free_radius`` of such an end the bound is the end's own clearance; beyond, it grows
    by ``slope`` per metre: r(p) = min(base, sd_end + slope * max(0, |p - end| - free_radius)),
    with every corner rounded over ``CLEARANCE_BLEND_M`` (:func:`smooth_ramp`): at most a quarter of
    that below the sharp bound where both ends' bounds and ``base`` meet, an eighth elsewhere.
    Returns the bound (P,) and its gradient (P, 2).
    """
    points = np.asarray(points, float).reshape(-1, 2)
    bound = np.full(len(points), float(base))
    gradient = np.zeros((len(points), 2))
    for end, end_clearance in ((start, start_clearance), (goal, goal_clearance)):
        if end_clearance >= base:
            continue
        offset = points - end
        distance = np.sqrt(np.sum(offset * offset, axis=1) + 1e-12)
        grow, grow_slope = smooth_ramp(distance - free_radius)
        relaxed = end_clearance + slope * grow
        relaxed_gradient = (slope * grow_slope / distance)[:, None] * offset
        # min(bound, relaxed) = bound - max(0, bound - relaxed), rounded the same way.
        cut, cut_slope = smooth_ramp(bound - relaxed)
        gradient = gradient - cut_slope[:, None] * (gradient - relaxed_gradient)
        bound = bound - cut
    return bound, gradient


def _autodiff_or_value(z, value_and_jacobian):
    """Evaluate ``value_and_jacobian(x) -> (f, J)`` on floats, or on AutoDiffXd by the chain rule."""
    if z.dtype != object:
        return value_and_jacobian(z)[0]
    x = ExtractValue(z).ravel()
    dx = ExtractGradient(z)
    value, jacobian = value_and_jacobian(x)
    # The solvers differentiate with respect to the decision variables themselves (dx = I); the
    # product is skipped then, since OpenBLAS threads make even this small one slow on a busy machine.
    if dx.shape != (len(x), len(x)) or not np.array_equal(dx, np.eye(len(x))):
        jacobian = jacobian @ dx
    return InitializeAutoDiff(value, jacobian).ravel()


class _SupportCost:
    """lambda * sum_t d_t, d_t = -tau log sum_i exp(-||zeta_t - e_i||^2 / tau)."""

    def __init__(self, support_points: np.ndarray, weight: float, softmin: float, n_waypoints: int):
        self.points = support_points
        self.weight = weight
        self.tau = softmin
        self.n = n_waypoints

    def value_and_gradient(self, z: np.ndarray):
        zeta = z.reshape(self.n, 2)
        delta = zeta[:, None, :] - self.points[None]
        d2 = np.sum(delta * delta, axis=-1)
        shift = d2.min(axis=1, keepdims=True)
        w = np.exp(-(d2 - shift) / self.tau)
        total = w.sum(axis=1, keepdims=True)
        softmin = shift[:, 0] - self.tau * np.log(total[:, 0])
        gradient = np.sum((w / total)[..., None] * 2 * delta, axis=1)
        return np.array([self.weight * softmin.sum()]), self.weight * gradient.reshape(1, -1)

    def __call__(self, z):
        return _autodiff_or_value(z, self.value_and_gradient)[0]


class _TurnRateConstraint:
    """cos(theta) (sqrt(|a|^2 |b|^2 + delta^4) - delta^2) - a.b <= slack for consecutive steps a, b.

    The constraint is homogeneous in the steps: without the slack, a patient standing still
    (a = b = 0) sits exactly on it with a zero gradient, and a nearly still one on a very curved
    part of it, where SNOPT stalls. The slack puts rest strictly inside. It is sized so that for
    steps of at least ``TURN_MIN_STEP_M`` the angle stays below the full limit ``check_angle``
    while the optimisation targets ``TURN_RATE_MARGIN`` of it.
    """

    DELTA = 1e-4

    def __init__(self, n_waypoints: int, check_angle: float):
        self.n = n_waypoints
        self.cos_max = np.cos(min(TURN_RATE_MARGIN * check_angle, np.pi))
        product = TURN_MIN_STEP_M**2
        self.slack = max(0.5 * (self.cos_max - np.cos(min(check_angle, np.pi))) * product, 0.0)

    def value_and_jacobian(self, z: np.ndarray):
        zeta = z.reshape(self.n, 2)
        a = zeta[1:-1] - zeta[:-2]
        b = zeta[2:] - zeta[1:-1]
        aa, bb, ab = np.sum(a * a, 1), np.sum(b * b, 1), np.sum(a * b, 1)
        root = np.sqrt(aa * bb + self.DELTA**4)
        value = self.cos_max * (root - self.DELTA**2) - ab
        d_a = self.cos_max * (bb / root)[:, None] * a - b
        d_b = self.cos_max * (aa / root)[:, None] * b - a
        rows = len(value)
        jacobian = np.zeros((rows, 2 * self.n))
        for k in range(rows):  # row k touches zeta_k, zeta_{k+1}, zeta_{k+2}
            jacobian[k, 2 * k : 2 * k + 2] = -d_a[k]
            jacobian[k, 2 * k + 2 : 2 * k + 4] = d_a[k] - d_b[k]
            jacobian[k, 2 * k + 4 : 2 * k + 6] = d_b[k]
        return value, jacobian

    def sparsity(self):
        return [(k, c) for k in range(self.n - 2) for c in range(2 * k, 2 * k + 6)]

    def __call__(self, z):
        return _autodiff_or_value(z, self.value_and_jacobian)


class _ClearanceConstraint:
    """sd(sample, obstacle) - required_clearance(sample) for (clearance sample, obstacle) pairs.

    ``pairs`` (R, 2) holds (sample index, obstacle index) rows; by default every pair.
    """

    def __init__(self, problem: WalkProblem, start_clearance: float, goal_clearance: float, pairs=None):
        self.problem = problem
        self.obstacles = problem.obstacles
        first, second, fraction = problem.sample_weights()
        h = problem.horizon
        # zeta_0 and the goal hold (zeta_{h-1}, zeta_h) are fixed: their samples need no constraint.
        free = ~(((first == 0) & (fraction == 0)) | (first >= h - 1))
        self.first, self.second, self.fraction = first[free], second[free], fraction[free]
        self.n = h + 1
        self.m = len(problem.obstacles)
        self.start_clearance, self.goal_clearance = start_clearance, goal_clearance
        # The sub-segments beside a sample lie in its own segment and, for a waypoint, the one before.
        self.before = np.where(self.fraction == 0, self.first - 1, -1)
        self.spacing_scale = 1.0 / (2 * problem.samples_per_segment) ** 2
        if pairs is None:
            pairs = np.argwhere(np.ones((len(self.first), self.m), dtype=bool))
        self.pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)

    def samples(self, z):
        zeta = z.reshape(self.n, 2)
        f = self.fraction[:, None]
        return (1 - f) * zeta[self.first] + f * zeta[self.second]

    def half_spacing_squared(self, z: np.ndarray):
        """(Half the sub-segment length)^2 summed over the sub-segments beside each sample, and its gradient.

        Returns the values (S,) and the gradients with respect to the sample's own segment's first
        and second waypoints and the previous waypoint, each (S, 2).
        """
        zeta = z.reshape(self.n, 2)
        step = zeta[self.second] - zeta[self.first]
        previous = np.where(self.before[:, None] >= 0, zeta[self.first] - zeta[np.maximum(self.before, 0)], 0.0)
        value = self.spacing_scale * (np.sum(step * step, 1) + np.sum(previous * previous, 1))
        d_second = 2 * self.spacing_scale * step
        d_previous = -2 * self.spacing_scale * previous
        return value, -d_second - d_previous, d_second, d_previous

    def all_values(self, z: np.ndarray):
        """Values (samples, obstacles) of every pair and their gradients with respect to the sample.

        Also the gradients of the bound with respect to the waypoints that set the spacing.
        """
        p = self.problem
        samples = self.samples(z)
        distance, gradient = self.obstacles.signed_distances(samples)
        relaxed, relaxed_gradient = required_clearance(
            samples,
            p.clearance,
            p.start,
            p.goal,
            self.start_clearance,
            self.goal_clearance,
            p.end_relaxation_slope,
            p.end_free_radius,
        )
        # Inflate by half the actual sub-segment lengths, so that whole segments keep the (relaxed)
        # clearance from a convex obstacle: sqrt(r^2 + (spacing / 2)^2) at both ends of a sub-segment.
        spacing, d_first, d_second, d_previous = self.half_spacing_squared(z)
        bound = np.sqrt(relaxed**2 + spacing)
        scale = 0.5 / bound
        bound_gradient = (2 * scale * relaxed)[:, None] * relaxed_gradient
        spacing_gradients = tuple(scale[:, None] * d for d in (d_first, d_second, d_previous))
        return distance - bound[:, None], gradient - bound_gradient[:, None, :], spacing_gradients

    def value_and_jacobian(self, z: np.ndarray):
        values, gradients, (d_first, d_second, d_previous) = self.all_values(z)
        sample, obstacle = self.pairs[:, 0], self.pairs[:, 1]
        g = gradients[sample, obstacle]
        rows = np.arange(len(self.pairs))
        f = self.fraction[sample][:, None]
        before = self.before[sample]
        jacobian = np.zeros((len(rows), self.n, 2))
        np.add.at(jacobian, (rows, self.first[sample]), (1 - f) * g - d_first[sample])
        np.add.at(jacobian, (rows, self.second[sample]), f * g - d_second[sample])
        has_before = before >= 0
        np.add.at(jacobian, (rows[has_before], before[has_before]), -d_previous[sample][has_before])
        return values[sample, obstacle], jacobian.reshape(len(rows), -1)

    def sparsity(self):
        sample = self.pairs[:, 0]
        waypoints = np.column_stack([self.first[sample], self.second[sample], self.before[sample]])
        rows = np.repeat(np.arange(len(sample)), 3)
        waypoints = waypoints.ravel()
        keep = waypoints >= 0
        rows, waypoints = rows[keep], waypoints[keep]
        pattern = set(zip(rows.tolist(), (2 * waypoints).tolist(), strict=True))
        pattern.update(zip(rows.tolist(), (2 * waypoints + 1).tolist(), strict=True))
        return sorted(pattern)

    def __call__(self, z):
        return _autodiff_or_value(z, self.value_and_jacobian)


def clearance_pairs(problem: WalkProblem, start_clearance: float, goal_clearance: float, waypoints=None):
    """(sample, obstacle) pairs closer than ``problem.pair_radius`` at ``waypoints`` (default: the warm start)."""
    constraint = _ClearanceConstraint(problem, start_clearance, goal_clearance)
    zeta = problem.warm_start if waypoints is None else waypoints
    distance = problem.obstacles.distances(constraint.samples(np.ravel(zeta)))
    return np.argwhere(distance <= problem.pair_radius)


def build_program(problem: WalkProblem, start_clearance: float, goal_clearance: float, pairs=None):
    """The MathematicalProgram of ``problem`` and its flat waypoint variables.

    ``pairs`` (R, 2): the (clearance sample, obstacle) pairs to constrain; by default those of
    :func:`clearance_pairs`.
    """
    h, dt = problem.horizon, problem.dt
    n = h + 1
    program = MathematicalProgram()
    z = program.NewContinuousVariables(2 * n, "zeta")
    waypoint = [z[2 * t : 2 * t + 2] for t in range(n)]

    program.AddQuadraticErrorCost(np.eye(2 * h), np.tile(problem.goal, h), z[2:]).evaluator().set_description(
        "goal_distance"
    )
    if problem.smoothness_weight > 0:
        second = np.zeros((2 * (n - 2), 2 * n))
        for t in range(n - 2):
            second[2 * t : 2 * t + 2, 2 * t : 2 * t + 6] = np.hstack([np.eye(2), -2 * np.eye(2), np.eye(2)])
        hessian = 2 * problem.smoothness_weight * second.T @ second
        program.AddQuadraticCost(hessian, np.zeros(2 * n), z, is_convex=True).evaluator().set_description("smoothness")
    if problem.support_weight > 0 and len(problem.support_points):
        cost = _SupportCost(problem.support_points, problem.support_weight, problem.support_softmin, n)
        program.AddCost(cost, z).evaluator().set_description("support_distance")

    program.AddBoundingBoxConstraint(problem.start, problem.start, waypoint[0]).evaluator().set_description("start")
    for t in (h - 1, h):
        program.AddBoundingBoxConstraint(problem.goal, problem.goal, waypoint[t]).evaluator().set_description(
            f"goal_hold[{t}]"
        )
    lower = np.minimum(problem.room_lower, np.minimum(problem.start, problem.goal))
    upper = np.maximum(problem.room_upper, np.maximum(problem.start, problem.goal))
    program.AddBoundingBoxConstraint(np.tile(lower, n), np.tile(upper, n), z).evaluator().set_description("inside_room")

    difference = np.hstack([-np.eye(2), np.eye(2)])
    speed_rows = np.vstack([np.zeros((1, 4)), difference])
    for t in range(h):
        constraint = program.AddLorentzConeConstraint(
            speed_rows, [problem.max_speed * dt, 0, 0], np.concatenate([waypoint[t], waypoint[t + 1]]), _CONE_FORM
        )
        constraint.evaluator().set_description(f"speed[{t}]")
    accel_bound = problem.max_acceleration * dt**2
    initial_velocity = np.zeros(2) if problem.start_velocity is None else np.asarray(problem.start_velocity)
    constraint = program.AddLorentzConeConstraint(
        speed_rows,
        np.concatenate([[accel_bound], -initial_velocity * dt]),
        np.concatenate([waypoint[0], waypoint[1]]),
        _CONE_FORM,
    )
    constraint.evaluator().set_description("acceleration[0]")
    second_difference = np.vstack([np.zeros((1, 6)), np.hstack([np.eye(2), -2 * np.eye(2), np.eye(2)])])
    for t in range(1, h):
        constraint = program.AddLorentzConeConstraint(
            second_difference,
            [accel_bound, 0, 0],
            np.concatenate([waypoint[t - 1], waypoint[t], waypoint[t + 1]]),
            _CONE_FORM,
        )
        constraint.evaluator().set_description(f"acceleration[{t}]")

    turn = _TurnRateConstraint(n, problem.max_turn_rate * dt)
    binding = program.AddConstraint(turn, np.full(n - 2, -np.inf), np.full(n - 2, turn.slack), z)
    binding.evaluator().set_description("turn_rate")
    binding.evaluator().SetGradientSparsityPattern(turn.sparsity())

    if len(problem.obstacles):
        if pairs is None:
            pairs = clearance_pairs(problem, start_clearance, goal_clearance)
        clearance = _ClearanceConstraint(problem, start_clearance, goal_clearance, pairs)
        rows = len(clearance.pairs)
        binding = program.AddConstraint(clearance, np.zeros(rows), np.full(rows, np.inf), z)
        binding.evaluator().set_description("clearance")
        binding.evaluator().SetGradientSparsityPattern(clearance.sparsity())

    program.SetInitialGuess(z, problem.warm_start.ravel())
    return program, z


def solve_walk(problem: WalkProblem, start_clearance: float, goal_clearance: float) -> np.ndarray:
    """Solve the problem; the waypoints (h + 1, 2), or :class:`InfeasibleError` with the details.

    The clearance constraint holds the (sample, obstacle) pairs near the warm start. A solution
    that comes closer than allowed to an obstacle of a pair left out gets those pairs added and
    is solved again from where it is (at most ``CLEARANCE_ROUNDS`` times), so the pairs left out
    never change the answer.
    """
    pairs = clearance_pairs(problem, start_clearance, goal_clearance)
    warm_start = problem.warm_start
    for _round in range(CLEARANCE_ROUNDS):
        program, z = build_program(replace(problem, warm_start=warm_start), start_clearance, goal_clearance, pairs)
        result = solving.solve(program, problem.solver, _solver_options(problem.solver))
        if not result.is_success():
            error = solving.failure(program, result, "", problem.solver)
            error.last_iterate = result.GetSolution(z).reshape(-1, 2)
            raise error
        waypoints = result.GetSolution(z).reshape(-1, 2)
        missing = _violated_pairs(problem, start_clearance, goal_clearance, waypoints, pairs)
        if not len(missing):
            return waypoints
        pairs, warm_start = np.vstack([pairs, missing]), waypoints
    error = InfeasibleError(
        f"{problem.solver}: the solution kept coming too close to obstacles left out of the problem",
        solver=problem.solver,
        status="clearance_pairs",
        infeasible_constraints=["clearance"],
    )
    error.last_iterate = waypoints
    raise error


def _violated_pairs(problem, start_clearance, goal_clearance, waypoints, pairs) -> np.ndarray:
    """Pairs not in ``pairs`` whose clearance the waypoints violate."""
    if not len(problem.obstacles):
        return np.empty((0, 2), dtype=int)
    constraint = _ClearanceConstraint(problem, start_clearance, goal_clearance)
    values = constraint.all_values(waypoints.ravel())[0]
    violated = values < -CLEARANCE_PAIR_TOLERANCE_M
    violated[pairs[:, 0], pairs[:, 1]] = False
    return np.argwhere(violated)


def _solver_options(solver: str) -> dict:
    if solver == "snopt":
        return {"Major iterations limit": SNOPT_MAJOR_ITERATIONS}
    return {"print_level": 0, "max_iter": 1000, "tol": 1e-7}
