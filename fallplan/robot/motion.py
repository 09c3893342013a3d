"""The robot's motion to an intervention, planned with MathematicalProgram on the MultibodyPlant.

The plant holds the room, the mobile manipulator (planar base x, y, theta; arm joints held at
zero) and the walker welded to its gripper, ``WALKER_OFFSET_M`` ahead of the base. Decision
variables are the plant's positions q_0..q_N at N + 1 knots a fixed step h = T / N apart, and
the turn bounds u_k:

    min   N sum_k (||p_{k+1} - p_k||^2 + (theta_{k+1} - theta_k)^2)      (effort)
    s.t.  q_0 = the current pose                                     (start)
          walker(q_N) = (x_I, y_I)                                   (PositionConstraint)
          theta_N within ``facing_tolerance`` of the patient's bearing  (facing, optional)
          |theta_{k+1} - theta_k| <= u_k <= omega_max h               (yaw rate)
          ||p_{k+1} - p_k|| + d u_k <= v_max h                        (walker speed, Lorentz cones)
          ||p_{k+1} - 2 p_k + p_{k-1}|| <= a_max h^2, from the current velocity, to rest
                                                                      (acceleration, Lorentz cones)
          signed distance(robot + walker, room) >= clearance at every knot and segment midpoint
                                                  (MinimumDistanceLowerBoundConstraint)
          |q_k - warm start_k| within a trust region                  (near the reach lattice's path)

p is the base position and d the walker's offset, so the walker moves at most v_max. The motion
takes T = 1.1 x the reach field's arrival time when that is well before t_I, else T = t_I; a plan that
cannot arrive by t_I is infeasible. The plan's robot cost c_M is the walker's path length (m)
plus the arrival time (s), the same definition as :class:`RobotReach` uses for every candidate.
The solver is warm-started from the reach lattice's shortest path; a plan is accepted only after
a dense SceneGraph check of the motion between knots (knots are doubled when it fails).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.multibody.inverse_kinematics import (
    MinimumDistanceLowerBoundConstraint,
    PositionConstraint,
)
from pydrake.solvers import MathematicalProgram, SnoptSolver, SolverOptions

from fallplan.errors import ConfigError, InfeasibleError
from fallplan.robot.reach import (
    WALKER_OFFSET_M,
    ConfigurationSpace,
    RobotReach,
    pose_array,
    walker_position,
)
from fallplan.room.geometry import RoomGeometry
from fallplan.room.occupancy import path_length
from fallplan.room.scene import build_scene
from fallplan.room.spec import Room
from fallplan.trajectory import wrap_angle

#: The motion takes this multiple of the reach field's arrival time when the deadline allows.
ARRIVAL_SLACK = 1.1


@dataclass(frozen=True)
class RobotMotionConfig:
    """Limits and discretisation of the robot's motion (metres, seconds, radians)."""

    max_speed: float = 0.4  # the walker's, m/s
    max_acceleration: float = 0.5  # the walker's, m/s^2
    max_yaw_rate: float = 1.0  # rad/s
    clearance: float = 0.03  # robot and walker to the room, at every knot
    knot_spacing: float = 0.3  # m along the warm-start path
    min_knots: int = 6
    max_knots: int = 16
    target_tolerance: float = 0.01  # m, walker position at the end
    facing_tolerance: float = 0.5  # rad
    trust_radius: float = 0.15  # m, how far a knot may leave the warm-start path
    trust_angle: float = 0.5  # rad
    major_iterations: int = 100

    def __post_init__(self):
        positive = (
            "max_speed",
            "max_acceleration",
            "max_yaw_rate",
            "clearance",
            "knot_spacing",
            "target_tolerance",
            "facing_tolerance",
            "trust_radius",
            "trust_angle",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"robot motion: {name} must be > 0, got {getattr(self, name)!r}")
        if not 2 <= self.min_knots <= self.max_knots:
            raise ConfigError(f"robot motion: need 2 <= min_knots <= max_knots, got {self.min_knots}, {self.max_knots}")


@dataclass(frozen=True)
class RobotPlan:
    """A planned robot motion: base poses (x, y, theta) and walker positions at knot times."""

    times: np.ndarray  # (N+1,) s from the plan's start
    base: np.ndarray  # (N+1, 3)
    walker: np.ndarray  # (N+1, 2)
    solve_time: float  # s

    @property
    def arrival_time(self) -> float:
        return float(self.times[-1])

    @property
    def path_length(self) -> float:
        """The walker's path length, m."""
        return path_length(self.walker)

    @property
    def cost(self) -> float:
        """c_M: path length (m) + arrival time (s)."""
        return self.path_length + self.arrival_time

    def base_at(self, t: float) -> np.ndarray:
        """Base pose (x, y, theta) at time t (s), held at the ends."""
        return np.array([np.interp(t, self.times, self.base[:, k]) for k in range(3)])

    def walker_at(self, t: float) -> np.ndarray:
        return np.array([np.interp(t, self.times, self.walker[:, k]) for k in range(2)])

    def walker_velocity_at(self, t: float) -> np.ndarray:
        """The walker's velocity (m/s) on the knot interval that holds t; zero after arrival."""
        if t >= self.times[-1] or len(self.times) < 2:
            return np.zeros(2)
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2))
        return (self.walker[k + 1] - self.walker[k]) / (self.times[k + 1] - self.times[k])


class RobotMotionPlanner:
    """Plans the robot's motion that brings the walker to an intervention point in time.

    Parameters
    ----------
    room : Room
    config : RobotMotionConfig
    space : ConfigurationSpace, optional -- the reach lattice whose paths warm-start the solver
    """

    def __init__(self, room: Room, config: RobotMotionConfig | None = None, space: ConfigurationSpace | None = None):
        self.room = room
        self.config = config or RobotMotionConfig()
        self.space = space or ConfigurationSpace(RoomGeometry(room))
        self.geometry = self.space.geometry
        self.scene = build_scene(room, with_robot=True, walker="welded")
        plant, scene_graph = self.scene.plant, self.scene.scene_graph
        _ignore_floor(self.scene)
        self.diagram = self.scene.builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self._scene_graph_context = scene_graph.GetMyContextFromRoot(self.context)
        self.nq = plant.num_positions()
        joints = [plant.GetJointByName(name, self.scene.robot) for name in ("base_x", "base_y", "base_theta")]
        self.base_index = np.array([j.position_start() for j in joints])
        self.walker_frame = plant.GetBodyByName("walker", self.scene.walker).body_frame()
        self.walker_offset = self._walker_offset()
        if abs(self.walker_offset - WALKER_OFFSET_M) > 1e-9:
            raise ConfigError(
                f"robot motion: the models put the walker {self.walker_offset} m ahead, "
                f"the reach field {WALKER_OFFSET_M} m"
            )

    def _walker_offset(self) -> float:
        q = np.zeros(self.nq)
        self.scene.plant.SetPositions(self.plant_context, q)
        p = self.walker_frame.CalcPoseInWorld(self.plant_context).translation()
        return float(p[0])

    def base_pose_for(self, walker_xy, heading: float) -> np.ndarray:
        """The base pose that puts the walker at ``walker_xy`` with the robot facing ``heading``."""
        return np.array(
            [
                walker_xy[0] - self.walker_offset * np.cos(heading),
                walker_xy[1] - self.walker_offset * np.sin(heading),
                heading,
            ]
        )

    def plan(
        self,
        start_pose,
        target_xy,
        deadline_s: float,
        facing_xy=None,
        start_velocity=(0.0, 0.0),
        reach: RobotReach | None = None,
    ) -> RobotPlan:
        """Plan the motion from ``start_pose`` (x, y, theta) that puts the walker at ``target_xy`` by ``deadline_s``.

        Parameters
        ----------
        facing_xy : (2,), optional -- where the patient will be; the robot then faces it, so that
            the walker's handles are on the patient's side
        start_velocity : (2,) the walker's velocity now, m/s
        reach : RobotReach from ``start_pose``, optional (built when not given)

        Raises
        ------
        InfeasibleError
            With the solver's status and the names of the violated constraints.
        """
        started = time.perf_counter()
        start_pose, target_xy = self._check_inputs(start_pose, target_xy, deadline_s, facing_xy, start_velocity)
        cfg = self.config
        reach = reach or RobotReach(self.room, start_pose, cfg.max_speed, cfg.max_acceleration, space=self.space)
        facing = None if facing_xy is None else float(np.arctan2(*(np.asarray(facing_xy, float) - target_xy)[::-1]))
        try:
            lattice = reach.path_to(target_xy, heading=facing)
        except ConfigError as error:
            raise InfeasibleError(
                f"robot motion: {error}", status="unreachable", infeasible_constraints=["walker_at_target"]
            ) from None
        lattice[-1] = self.base_pose_for(target_xy, lattice[-1, 2])
        length = _equivalent_length(lattice)
        knots = int(np.clip(np.ceil(length / cfg.knot_spacing), cfg.min_knots, cfg.max_knots))
        arrival_guess = float(reach.lookup(target_xy[None])[0][0])
        final_heading = None if facing is None else lattice[-1, 2] + float(wrap_angle(facing - lattice[-1, 2]))
        start_clearance = self.min_distance(start_pose)
        # Arrive soon after the reach field says the robot can (10 % slack keeps the speed limit from
        # binding at every knot); failing that, use all the time there is.
        durations = [deadline_s]
        if np.isfinite(arrival_guess) and ARRIVAL_SLACK * arrival_guess < 0.9 * deadline_s:
            durations.insert(0, max(ARRIVAL_SLACK * arrival_guess, 0.5))
        for duration in durations:
            try:
                guess = self._initial_guess(lattice, knots + 1, duration)
                plan = self._plan_with_duration(
                    start_pose, target_xy, duration, knots, guess, final_heading, start_velocity, start_clearance
                )
            except InfeasibleError as failure:
                error = failure
                continue
            return replace(plan, solve_time=time.perf_counter() - started)
        raise error

    def _plan_with_duration(
        self, start_pose, target_xy, duration, knots, guess, final_heading, start_velocity, start_clearance
    ):
        for _refinement in range(3):
            program, q, middle = self._program(
                start_pose, target_xy, duration, knots, final_heading, start_velocity, start_clearance
            )
            self._add_trust_region(program, q, guess)
            program.SetInitialGuess(q, guess)
            program.SetInitialGuess(middle, 0.5 * (guess[:-1] + guess[1:]))
            result = self._solve(program)
            if not (result.is_success() or self._feasible_iterate(program, result)):
                raise self._failure(program, result, target_xy, duration)
            solution = result.GetSolution(q)
            if self._touching_segment(solution) is None:
                base = solution[:, self.base_index]
                return RobotPlan(np.linspace(0.0, duration, knots + 1), base, walker_position(base), 0.0)
            # Knots clear the room but the motion between two of them does not: halve the spacing.
            guess = np.empty((2 * knots + 1, self.nq))
            guess[0::2], guess[1::2] = solution, 0.5 * (solution[:-1] + solution[1:])
            knots *= 2
        raise InfeasibleError(
            f"robot motion to {np.round(target_xy, 3).tolist()} in {duration:.2f} s: the motion between knots "
            "touches the room even at a finer spacing",
            solver="snopt",
            status="dense_check",
            infeasible_constraints=["clearance_between_knots"],
        )

    def _add_trust_region(self, program, q, guess) -> None:
        """Keep the knots near the collision-free warm start: the solver smooths and times that path."""
        cfg = self.config
        radius = np.array([cfg.trust_radius, cfg.trust_radius, cfg.trust_angle])
        for k in range(1, len(guess)):
            center = guess[k, self.base_index]
            program.AddBoundingBoxConstraint(
                center - radius, center + radius, q[k, self.base_index]
            ).evaluator().set_description(f"near_warm_start[{k}]")

    @staticmethod
    def _feasible_iterate(program, result) -> bool:
        """SNOPT stopped at its iteration limit on a point that satisfies every constraint: a usable plan."""
        return result.get_solution_result().name == "kIterationLimit" and not result.GetInfeasibleConstraintNames(
            program, tol=1e-6
        )

    def _failure(self, program, result, target_xy, deadline_s) -> InfeasibleError:
        names = sorted(set(result.GetInfeasibleConstraintNames(program, tol=1e-4)))
        status = result.get_solution_result().name
        return InfeasibleError(
            f"robot motion to {np.round(target_xy, 3).tolist()} by {deadline_s:.2f} s: snopt failed ({status}); "
            f"infeasible constraints: {', '.join(names[:8]) or 'none reported'}",
            solver="snopt",
            status=status,
            infeasible_constraints=names,
        )

    def _check_inputs(self, start_pose, target_xy, deadline_s, facing_xy, start_velocity):
        start_pose = pose_array(start_pose)
        target_xy = np.asarray(target_xy, dtype=float).reshape(-1)
        if start_pose.shape != (3,) or not np.all(np.isfinite(start_pose)):
            raise ConfigError(f"robot motion: start pose must be finite (x, y, theta), got {start_pose.tolist()}")
        if target_xy.shape != (2,) or not np.all(np.isfinite(target_xy)):
            raise ConfigError(f"robot motion: target must be finite (x, y), got {target_xy.tolist()}")
        if not (np.isfinite(deadline_s) and deadline_s > 0):
            raise ConfigError(f"robot motion: deadline must be a positive time, got {deadline_s!r}")
        if facing_xy is not None and not np.all(np.isfinite(np.asarray(facing_xy, float))):
            raise ConfigError(f"robot motion: facing point must be finite, got {facing_xy!r}")
        if not np.all(np.isfinite(np.asarray(start_velocity, float))):
            raise ConfigError(f"robot motion: start velocity must be finite, got {start_velocity!r}")
        if not self.geometry.in_free_space(target_xy[None], 0.0)[0]:
            raise InfeasibleError(f"robot motion: target {target_xy.tolist()} is inside furniture or off the floor")
        if self.min_distance(start_pose) < 0:
            raise InfeasibleError(
                f"robot motion: the robot's start {start_pose.tolist()} is in collision with the room"
            )
        return start_pose, target_xy

    def _program(self, start_pose, target_xy, duration, knots, facing, start_velocity, start_clearance):
        cfg, plant, n = self.config, self.scene.plant, knots + 1
        h = duration / knots
        program = MathematicalProgram()
        q = program.NewContinuousVariables(n * self.nq, "q").reshape(n, self.nq)
        turn = program.NewContinuousVariables(n - 1, "turn")  # |theta_{k+1} - theta_k|
        xs, ys, thetas = (q[:, i] for i in self.base_index)

        difference = np.eye(n - 1, n, 1) - np.eye(n - 1, n)
        effort = 2 * knots * difference.T @ difference
        for name, v in (("effort_x", xs), ("effort_y", ys), ("effort_theta", thetas)):
            program.AddQuadraticCost(effort, np.zeros(n), v, is_convex=True).evaluator().set_description(name)

        q_start = np.zeros(self.nq)
        q_start[self.base_index] = start_pose
        program.AddBoundingBoxConstraint(q_start, q_start, q[0]).evaluator().set_description("start")
        arm = np.setdiff1d(np.arange(self.nq), self.base_index)
        program.AddBoundingBoxConstraint(
            np.zeros((n - 1) * arm.size), np.zeros((n - 1) * arm.size), q[1:, arm].ravel()
        ).evaluator().set_description("arm_holds_walker")
        tolerance = np.array([cfg.target_tolerance, cfg.target_tolerance, 1.0])
        target = np.array([target_xy[0], target_xy[1], 0.0])
        at_target = PositionConstraint(
            plant,
            plant.world_frame(),
            target - tolerance,
            target + tolerance,
            self.walker_frame,
            np.zeros(3),
            self.plant_context,
        )
        program.AddConstraint(at_target, q[-1]).evaluator().set_description("walker_at_target")
        if facing is not None:
            program.AddBoundingBoxConstraint(
                facing - cfg.facing_tolerance, facing + cfg.facing_tolerance, thetas[-1]
            ).evaluator().set_description("facing_patient")

        # Yaw rate: |dtheta| <= turn_k <= omega h.
        program.AddBoundingBoxConstraint(0.0, cfg.max_yaw_rate * h, turn).evaluator().set_description("yaw_rate")
        for sign in (1.0, -1.0):
            program.AddLinearConstraint(
                np.hstack([np.eye(n - 1), -sign * difference]),
                np.zeros(n - 1),
                np.full(n - 1, np.inf),
                np.concatenate([turn, thetas]),
            ).evaluator().set_description("turn")
        # Walker speed: ||dp|| + d |dtheta| <= v h (the walker moves with the base and swings with its turn).
        for k in range(n - 1):
            rows = np.array([[0, 0, 0, 0, -self.walker_offset], [-1, 1, 0, 0, 0], [0, 0, -1, 1, 0]], dtype=float)
            program.AddLorentzConeConstraint(
                rows, [cfg.max_speed * h, 0, 0], [xs[k], xs[k + 1], ys[k], ys[k + 1], turn[k]]
            ).evaluator().set_description(f"walker_speed[{k}]")
        # Acceleration of the base's translation, from the current velocity, to rest at the end.
        bound = cfg.max_acceleration * h * h
        v0 = np.asarray(start_velocity, dtype=float) * h
        first = np.array([[0, 0, 0, 0], [-1, 1, 0, 0], [0, 0, -1, 1]], dtype=float)
        program.AddLorentzConeConstraint(
            first, [bound, -v0[0], -v0[1]], [xs[0], xs[1], ys[0], ys[1]]
        ).evaluator().set_description("acceleration[0]")
        program.AddLorentzConeConstraint(
            first, [bound, 0, 0], [xs[-2], xs[-1], ys[-2], ys[-1]]
        ).evaluator().set_description(f"acceleration[{n - 1}]")
        second = np.array([[0, 0, 0, 0, 0, 0], [1, -2, 1, 0, 0, 0], [0, 0, 0, 1, -2, 1]], dtype=float)
        for k in range(1, n - 1):
            program.AddLorentzConeConstraint(
                second, [bound, 0, 0], [xs[k - 1], xs[k], xs[k + 1], ys[k - 1], ys[k], ys[k + 1]]
            ).evaluator().set_description(f"acceleration[{k}]")

        # A robot that starts closer to the room than the bound may keep that distance for the first knot.
        near_start = MinimumDistanceLowerBoundConstraint(
            plant, min(cfg.clearance, 0.5 * start_clearance), self.plant_context, None, 0.05
        )
        clearance = MinimumDistanceLowerBoundConstraint(plant, cfg.clearance, self.plant_context, None, 0.05)
        for k in range(1, n):
            program.AddConstraint(near_start if k == 1 else clearance, q[k]).evaluator().set_description(
                f"clearance[{k}]"
            )
        # Segment midpoints too: knots at the bound on either side of a corner would cut it.
        middle = program.NewContinuousVariables((n - 1) * self.nq, "q_mid").reshape(n - 1, self.nq)
        halves = np.hstack([np.eye(self.nq), -0.5 * np.eye(self.nq), -0.5 * np.eye(self.nq)])
        for k in range(n - 1):
            program.AddLinearEqualityConstraint(
                halves, np.zeros(self.nq), np.concatenate([middle[k], q[k], q[k + 1]])
            ).evaluator().set_description(f"midpoint[{k}]")
            program.AddConstraint(near_start if k == 0 else clearance, middle[k]).evaluator().set_description(
                f"clearance_mid[{k}]"
            )
        return program, q, middle

    def _initial_guess(self, lattice: np.ndarray, n: int, duration: float) -> np.ndarray:
        """Plant positions (n, nq) along a lattice path of base poses, timed by a trapezoidal speed profile.

        The knots are h = duration / (n - 1) apart in time; accelerating from rest and braking to
        rest puts them closer together at the ends, so the trust region around them admits the
        acceleration limit.
        """
        arc = np.concatenate([[0.0], np.cumsum(_step_lengths(lattice))])
        s = arc[-1] * _trapezoid_fraction(np.linspace(0.0, 1.0, n), duration, arc[-1], self.config.max_acceleration)
        guess = np.zeros((n, self.nq))
        for column, index in enumerate(self.base_index):
            guess[:, index] = np.interp(s, arc, lattice[:, column])
        return guess

    def _solve(self, program):
        solver = SnoptSolver()
        if not solver.available():
            raise InfeasibleError("robot motion: SNOPT is not available in this Drake build", solver="snopt")
        options = SolverOptions()
        options.SetOption(solver.id(), "Major iterations limit", self.config.major_iterations)
        drake_logger = logging.getLogger("drake")
        level = drake_logger.level
        drake_logger.setLevel(logging.ERROR)
        try:
            return solver.Solve(program, solver_options=options)
        finally:
            drake_logger.setLevel(level)

    def min_distance(self, base_pose) -> float:
        """Smallest signed distance (m) between the robot-plus-walker and the room at a base pose."""
        q = np.zeros(self.nq)
        q[self.base_index] = base_pose
        return self._min_distance_at(q)

    def _min_distance_at(self, q) -> float:
        self.scene.plant.SetPositions(self.plant_context, q)
        query = self.scene.scene_graph.get_query_output_port().Eval(self._scene_graph_context)
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(max_distance=1.0)
        return min((p.distance for p in pairs), default=np.inf)

    def _touching_segment(self, q, per_segment: int = 4) -> int | None:
        """The first knot interval whose linear interpolation penetrates the room (SceneGraph), or None."""
        for k in range(len(q) - 1):
            for f in np.arange(1, per_segment) / per_segment:
                if self._min_distance_at((1 - f) * q[k] + f * q[k + 1]) < 0:
                    return k
        return None


def _step_lengths(poses: np.ndarray) -> np.ndarray:
    """Walker-equivalent length of each step of a base-pose path: translation plus d * |turn|."""
    return np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) + WALKER_OFFSET_M * np.abs(np.diff(poses[:, 2]))


def _trapezoid_fraction(tau: np.ndarray, duration: float, length: float, acceleration: float) -> np.ndarray:
    """Fraction of the path covered at times tau * duration by the rest-to-rest profile of the lowest peak speed.

    Accelerate at ``acceleration`` to the peak speed, cruise, brake; when the path is too long for
    the duration at that acceleration, the triangle profile (the best it can do) is used.
    """
    if length <= 0:
        return np.ones_like(tau)
    t = tau * duration
    discriminant = (acceleration * duration) ** 2 - 4 * acceleration * length
    peak = 0.5 * (acceleration * duration - np.sqrt(max(discriminant, 0.0)))
    ramp = peak / acceleration
    s = np.where(
        t < ramp,
        0.5 * acceleration * t**2,
        np.where(
            t > duration - ramp,
            length - 0.5 * acceleration * (duration - t) ** 2,
            0.5 * acceleration * ramp**2 + peak * (t - ramp),
        ),
    )
    return np.clip(s / s.max() if discriminant < 0 else s / length, 0.0, 1.0)


def _equivalent_length(poses: np.ndarray) -> float:
    return float(np.sum(_step_lengths(poses)))


def _ignore_floor(scene) -> None:
    """The robot and walker stand on the floor; only furniture and walls count for clearance."""
    plant, scene_graph = scene.plant, scene.scene_graph
    floor = [
        g
        for g in plant.GetCollisionGeometriesForBody(plant.world_body())
        if scene_graph.model_inspector().GetName(g) == "floor"
    ]
    moving = plant.CollectRegisteredGeometries(
        [plant.get_body(b) for m in (scene.robot, scene.walker) for b in plant.GetBodyIndices(m)]
    )
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeBetween(GeometrySet(floor), moving)
    )
