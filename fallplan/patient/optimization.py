"""The supplement's patient-motion problem in Drake's MathematicalProgram.

Decision variables are the waypoints zeta_0..zeta_h (a flat vector, zeta_t = z[2t:2t+2]) at a
fixed step dt. The problem is

    min   sum_t ||zeta_t - zeta_g||^2 + lambda * d_t            (d_t: soft-min squared distance
    s.t.  zeta_0 = start, zeta_{h-1} = zeta_h = goal                   to the support points)
          ||zeta_{t+1} - zeta_t|| <= v_max dt                    (speed, Lorentz cones)
          ||zeta_{t+1} - 2 zeta_t + zeta_{t-1}|| <= a_max dt^2   (acceleration, Lorentz cones)
          angle(zeta_t - zeta_{t-1}, zeta_{t+1} - zeta_t) <= w_max dt   (turn rate)
          sd(s_j) >= sqrt(r(s_j)^2 + (spacing/2)^2) at samples s_j of every segment
                                                                (clearance, one vectorised constraint)
          lower <= zeta_t <= upper                              (inside the room)

Quadratic and linear parts are added in matrix form; the support cost, the turn-rate and the
clearance constraints are vectorised Python evaluators with analytic gradients and declared
sparsity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import MathematicalProgram

from fallplan import solving
from fallplan.room.geometry import Rectangles

#: The optimisation enforces this fraction of the turn-rate limit, so that solver tolerances
#: never show as a violation in the post-check.
TURN_RATE_MARGIN = 0.98
#: SNOPT's major-iteration cap: a solve that needs more is stuck, and a retry with a longer
#: horizon (see PatientMotionGenerator) is cheaper than waiting.
SNOPT_MAJOR_ITERATIONS = 150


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

    def sample_weights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Clearance samples as (first waypoint, second waypoint, fraction along the segment)."""
        n = self.samples_per_segment
        steps = np.repeat(np.arange(self.horizon), n)
        fraction = np.tile(np.arange(n) / n, self.horizon)
        first = np.append(steps, self.horizon)
        second = np.append(np.minimum(steps + 1, self.horizon), self.horizon)
        return first, second, np.append(fraction, 0.0)


def required_clearance(points, base, start, goal, start_clearance, goal_clearance, slope, free_radius):
    """Clearance required at ``points``: ``base``, relaxed near a start or goal inside the band.

    Within ``free_radius`` of such an end the bound is the end's own clearance; beyond, it grows
    by ``slope`` per metre: r(p) = min(base, sd_end + slope * max(0, |p - end| - free_radius)).
    Returns the bound (P,) and its gradient (P, 2).
    """
    points = np.asarray(points, float).reshape(-1, 2)
    bound = np.full(len(points), base)
    gradient = np.zeros((len(points), 2))
    for end, end_clearance in ((start, start_clearance), (goal, goal_clearance)):
        if end_clearance >= base:
            continue
        offset = points - end
        distance = np.sqrt(np.sum(offset * offset, axis=1) + 1e-12)
        beyond = distance > free_radius
        relaxed = end_clearance + slope * np.maximum(distance - free_radius, 0.0)
        tighter = relaxed < bound
        bound = np.where(tighter, relaxed, bound)
        grows = tighter & beyond
        gradient[tighter] = 0.0
        gradient[grows] = slope * offset[grows] / distance[grows, None]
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
    """cos(theta) (sqrt(|a|^2 |b|^2 + delta^4) - delta^2) - a.b <= 0 for consecutive steps a, b."""

    DELTA = 1e-3

    def __init__(self, n_waypoints: int, max_angle: float):
        self.n = n_waypoints
        self.cos_max = np.cos(min(max_angle, np.pi))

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
    """sd(sample, obstacle) - required_clearance(sample) for every (clearance sample, nearby obstacle) pair."""

    def __init__(self, problem: WalkProblem, start_clearance: float, goal_clearance: float):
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

    def samples(self, z):
        zeta = z.reshape(self.n, 2)
        f = self.fraction[:, None]
        return (1 - f) * zeta[self.first] + f * zeta[self.second]

    def value_and_jacobian(self, z: np.ndarray):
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
        # Inflate for the sample spacing so that whole segments keep the (relaxed) clearance.
        half_spacing = 0.5 * p.max_speed * p.dt / p.samples_per_segment
        bound = np.sqrt(relaxed**2 + half_spacing**2)
        bound_gradient = (relaxed / bound)[:, None] * relaxed_gradient
        value = distance - bound[:, None]
        g = (gradient - bound_gradient[:, None, :]).reshape(-1, 2)
        rows = value.size
        row = np.arange(rows)
        sample = row // self.m
        f = self.fraction[sample]
        jacobian = np.zeros((rows, 2 * self.n))
        for axis in range(2):
            np.add.at(jacobian, (row, 2 * self.first[sample] + axis), (1 - f) * g[:, axis])
            np.add.at(jacobian, (row, 2 * self.second[sample] + axis), f * g[:, axis])
        return value.ravel(), jacobian

    def sparsity(self):
        pattern = set()
        for j in range(len(self.first)):
            for o in range(self.m):
                for waypoint in (self.first[j], self.second[j]):
                    pattern.update({(j * self.m + o, 2 * waypoint), (j * self.m + o, 2 * waypoint + 1)})
        return sorted(pattern)

    def __call__(self, z):
        return _autodiff_or_value(z, self.value_and_jacobian)


def build_program(problem: WalkProblem, start_clearance: float, goal_clearance: float):
    """The MathematicalProgram of ``problem`` and its flat waypoint variables."""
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
            speed_rows, [problem.max_speed * dt, 0, 0], np.concatenate([waypoint[t], waypoint[t + 1]])
        )
        constraint.evaluator().set_description(f"speed[{t}]")
    accel_bound = problem.max_acceleration * dt**2
    initial_velocity = np.zeros(2) if problem.start_velocity is None else np.asarray(problem.start_velocity)
    constraint = program.AddLorentzConeConstraint(
        speed_rows, np.concatenate([[accel_bound], -initial_velocity * dt]), np.concatenate([waypoint[0], waypoint[1]])
    )
    constraint.evaluator().set_description("acceleration[0]")
    second_difference = np.vstack([np.zeros((1, 6)), np.hstack([np.eye(2), -2 * np.eye(2), np.eye(2)])])
    for t in range(1, h):
        constraint = program.AddLorentzConeConstraint(
            second_difference, [accel_bound, 0, 0], np.concatenate([waypoint[t - 1], waypoint[t], waypoint[t + 1]])
        )
        constraint.evaluator().set_description(f"acceleration[{t}]")

    turn = _TurnRateConstraint(n, TURN_RATE_MARGIN * problem.max_turn_rate * dt)
    binding = program.AddConstraint(turn, np.full(n - 2, -np.inf), np.zeros(n - 2), z)
    binding.evaluator().set_description("turn_rate")
    binding.evaluator().SetGradientSparsityPattern(turn.sparsity())

    if len(problem.obstacles):
        clearance = _ClearanceConstraint(problem, start_clearance, goal_clearance)
        rows = len(clearance.first) * clearance.m
        binding = program.AddConstraint(clearance, np.zeros(rows), np.full(rows, np.inf), z)
        binding.evaluator().set_description("clearance")
        binding.evaluator().SetGradientSparsityPattern(clearance.sparsity())

    program.SetInitialGuess(z, problem.warm_start.ravel())
    return program, z


def solve_walk(problem: WalkProblem, start_clearance: float, goal_clearance: float) -> np.ndarray:
    """Solve the problem; the waypoints (h + 1, 2), or :class:`InfeasibleError` with the details."""
    program, z = build_program(problem, start_clearance, goal_clearance)
    if problem.solver == "snopt":
        options = {"Major iterations limit": SNOPT_MAJOR_ITERATIONS}
    else:
        options = {"print_level": 0, "max_iter": 1000, "tol": 1e-7}
    result = solving.solve(program, problem.solver, options)
    if not result.is_success():
        error = solving.failure(program, result, "", problem.solver)
        error.last_iterate = result.GetSolution(z).reshape(-1, 2)
        raise error
    return result.GetSolution(z).reshape(-1, 2)
