"""The robot's motion to an intervention, planned with MathematicalProgram on the MultibodyPlant.

The plant holds the room, the mobile manipulator (planar base x, y, theta; arm joints held at
zero) and the walker welded to its gripper, ``WALKER_OFFSET_M`` ahead of the base. Decision
variables are the plant's positions q_0..q_N at N + 1 knots a fixed step h = T / N apart, and
the walker's positions w_0..w_N:

    min   N sum_k (||p_{k+1} - p_k||^2 + (theta_{k+1} - theta_k)^2)      (effort)
    s.t.  q_0 = the current pose                                     (start)
          walker(q_N) = (x_I, y_I)                                   (PositionConstraint)
          theta_N within ``facing_tolerance`` of the patient's bearing  (facing, optional)
          w_k = p_k + d (cos theta_k, sin theta_k)                    (walker kinematics)
          |theta_{k+1} - theta_k| <= omega_max h                      (yaw rate)
          ||w_{k+1} - w_k|| <= v_max h                                (walker speed, Lorentz cones)
          ||w_{k+1} - 2 w_k + w_{k-1}|| <= a_max h^2, from the current velocity, to rest
                                                                      (acceleration, Lorentz cones)
          signed distance(robot or walker, piece of the room) >= clearance for every pair near
              the point, at every knot and segment midpoint, at the quarters of intervals whose
              warm start passes near the room, and at the eighths of intervals that cut a corner
              (one DistanceConstraint per pair)
          |q_k - warm start_k| within a trust region                  (near the reach lattice's path)

p is the base position and d the walker's offset. The clearance is one smooth constraint per
pair of geometries, not one minimum over all pairs: where the robot turns between two walls, the
walker near one and the base near the other, the closest pair switches back and forth, and a
single minimum-distance constraint (its gradient jumping with it) made SNOPT zig-zag to its
iteration limit or to a local infeasibility (such turns planned from 3 and 6 of 20 warm starts
moved by 2 mm; one constraint per robot body planned all 40). A point's pairs are those
within ``pair_distance`` of it at the warm start; a solution that brings a point nearer than the
clearance to any other piece of the room is solved again with that pair held too, so every pair
keeps the clearance at every point. The warm start is the reach lattice's shortest
path to the target (facing the patient when asked) among those whose edges keep the clearance
between their nodes too (the lattice tests only its nodes; a turn about the walker swings the
base's far corners about 0.2 m, and a warm start that cut a corner of the room ran SNOPT out of
iterations, `RobotMotionPlanner._clear_edges`), timed by the trapezoid the reach field uses for
its length (walker displacement plus d |turn|, which the speed and yaw-rate limits always
allow); the motion takes 1.1 x that time when it is well before t_I, else T = t_I. A path that
needs more than t_I is reported infeasible without solving. The plan's robot cost c_M is the
walker's path length (m) plus the arrival time (s), the same definition as :class:`RobotReach`
uses for every candidate. A plan is accepted only after a dense SceneGraph check of the motion
between the samples (every ``DENSE_CHECK_SPACING`` of motion of any point of the robot); an
interval that fails it is solved again with its eighths constrained, from the solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.multibody.inverse_kinematics import DistanceConstraint, PositionConstraint
from pydrake.solvers import ExpressionConstraint, MathematicalProgram
from pydrake.symbolic import cos, sin

from fallplan import solving
from fallplan.errors import ConfigError, InfeasibleError
from fallplan.robot.reach import (
    FOOTPRINT_BOXES,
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

#: The motion takes this multiple of its warm start's rest-to-rest time when the deadline allows.
ARRIVAL_SLACK = 1.1
#: ... and at least this much longer (s): a short move may have to leave a wall first.
MIN_SLACK_S = 0.5
#: A path whose rest-to-rest time exceeds the deadline by this factor is reported infeasible unsolved.
TOO_SLOW = 1.05
#: Where an interval that cuts a corner gets more clearance samples (fractions of it; the middle has one).
PROBES = (0.125, 0.25, 0.375, 0.625, 0.75, 0.875)
#: The probes (indices into ``PROBES``: its quarters) of an interval whose warm start passes near the
#: room; one that the dense check still finds cutting a corner gets all of ``PROBES``.
NEAR_PROBES = (1, 4)
ALL_PROBES = tuple(range(len(PROBES)))
#: The dense check looks at the motion between knots wherever a point of the robot or the walker has
#: moved this far (m), and at least this often per knot interval.
DENSE_CHECK_SPACING = 0.02
MIN_DENSE_CHECKS = 8
#: The dense check asks SceneGraph for distances up to this far (m); anything farther counts as this far.
CLEARANCE_CAP = 0.25
#: The farthest point of the footprints from the base's origin (m): how far a turn moves any point.
FOOTPRINT_RADIUS = float(max(np.hypot(abs(cx) + hx, abs(cy) + hy) for cx, cy, hx, hy in FOOTPRINT_BOXES))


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
    probe_distance: float = 0.12  # m: warm-start intervals this near the room are sampled at their quarters
    # m: a point keeps the clearance from each piece of the room this much farther than it at the warm start
    # (and from any piece the solution brings it nearer than the clearance)
    pair_distance: float = 0.15
    major_iterations: int = 100
    # SNOPT's, relative: the effort only smooths the motion, so its optimum is not needed to 1e-6.
    optimality_tolerance: float = 1e-4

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
            "optimality_tolerance",
            "probe_distance",
            "pair_distance",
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
        self._programs: dict[int, _MotionProgram] = {}
        self._edge_verdicts: dict[tuple[int, int], bool] = {}
        self._node_clearances: dict[int, float] = {}
        self._heading_step = 2 * np.pi / len(self.space.headings)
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
            lattice = self._warm_start_path(reach, target_xy, facing, deadline_s)
        except ConfigError as error:
            raise InfeasibleError(
                f"robot motion: {error}", status="unreachable", infeasible_constraints=["walker_at_target"]
            ) from None
        length = _equivalent_length(lattice)
        knots = int(np.clip(np.ceil(length / cfg.knot_spacing), cfg.min_knots, cfg.max_knots))
        # The time this path takes at the limits (the reach field's is the quickest heading's path,
        # which is shorter than the one that faces the patient).
        arrival_guess = float(reach.time_for_length(length))
        final_heading = None if facing is None else lattice[-1, 2] + float(wrap_angle(facing - lattice[-1, 2]))
        if (
            final_heading is not None
            and abs(final_heading - lattice[-1, 2]) > cfg.facing_tolerance + self._heading_step / 2
        ):
            # The lattice reaches the target only turned away from the patient: no plan near it faces them.
            raise InfeasibleError(
                f"robot motion to {np.round(target_xy, 3).tolist()}: the walker reaches it only turned "
                f"{abs(final_heading - lattice[-1, 2]):.2f} rad away from the patient",
                status="facing_unreachable",
                infeasible_constraints=["facing_patient"],
            )
        request = _Request(
            start_pose, target_xy, final_heading, np.asarray(start_velocity, float), self.min_distance(start_pose)
        )
        # Arrive soon after the reach field says the robot can (10 % slack keeps the speed limit from
        # binding at every knot); failing that, use all the time there is.
        if arrival_guess > TOO_SLOW * deadline_s:
            # The path near the lattice's takes longer than the deadline even at the limits.
            raise InfeasibleError(
                f"robot motion to {np.round(target_xy, 3).tolist()}: its path needs {arrival_guess:.2f} s at the "
                f"speed and acceleration limits, the deadline is {deadline_s:.2f} s; infeasible constraints: "
                "walker_speed",
                status="too_slow",
                infeasible_constraints=["walker_speed"],
            )
        durations = [deadline_s]
        quick = max(ARRIVAL_SLACK * arrival_guess, arrival_guess + MIN_SLACK_S)
        if quick < 0.9 * deadline_s:
            durations.insert(0, quick)
        for duration in durations:
            try:
                plan = self._plan_with_duration(
                    request, duration, knots, self._initial_guess(lattice, knots + 1, duration)
                )
            except InfeasibleError as failure:
                error = failure
                continue
            return replace(plan, solve_time=time.perf_counter() - started)
        raise error

    def _warm_start_path(self, reach: RobotReach, target_xy, facing: float | None, deadline_s: float) -> np.ndarray:
        """The lattice path (K, 3) that warm-starts the program: the shortest whose edges keep the clearance.

        When that detour takes longer than the deadline allows, the shortest lattice path (which may
        cut a corner between nodes) is the better start.
        """
        clear = self._ending_at(reach.path_to(target_xy, heading=facing, clear_edges=self._clear_edges), target_xy)
        if reach.time_for_length(_equivalent_length(clear)) <= TOO_SLOW * deadline_s:
            return clear
        return min(clear, self._ending_at(reach.path_to(target_xy, heading=facing), target_xy), key=_equivalent_length)

    def _ending_at(self, path: np.ndarray, target_xy) -> np.ndarray:
        """The lattice ``path`` with its last pose moved to put the walker exactly at ``target_xy``."""
        path[-1] = self.base_pose_for(target_xy, path[-1, 2])
        return path

    def _plan_with_duration(self, request: _Request, duration: float, knots: int, guess: np.ndarray) -> RobotPlan:
        for _refinement in range(2):
            program = self._program_for(knots)
            centers = guess
            probed = dict.fromkeys(self._near_intervals(guess), NEAR_PROBES)
            pairs: dict[str, list] = {}
            while True:
                result = program.solve(request, duration, guess, centers, probed, pairs)
                if not (result.is_success() or solving.feasible_iterate(program.program, result)):
                    raise solving.failure(
                        program.program,
                        result,
                        f"robot motion to {np.round(request.target_xy, 3).tolist()} by {duration:.2f} s",
                        "snopt",
                    )
                solution = result.GetSolution(program.q)
                unheld = program.unheld_pairs(result)
                if unheld:
                    # A point came nearer a piece of the room than the clearance where no constraint held
                    # that pair: hold it too, and solve again from the same start.
                    pairs = pairs | {name: [*pairs.get(name, ()), *more] for name, more in unheld.items()}
                    continue
                touching = self._touching_segments(solution)
                if not touching:
                    base = solution[:, self.base_index]
                    return RobotPlan(np.linspace(0.0, duration, knots + 1), base, walker_position(base), 0.0)
                if all(probed.get(k) == ALL_PROBES for k in touching):
                    break
                # The samples clear the room but the motion between two of them cuts a corner: sample
                # those intervals at their eighths too, and solve again from this solution.
                probed = probed | dict.fromkeys(touching, ALL_PROBES)
                guess = solution
            # Even the eighths do not keep the motion clear: halve the knot spacing.
            guess = np.empty((2 * knots + 1, self.nq))
            guess[0::2], guess[1::2] = solution, 0.5 * (solution[:-1] + solution[1:])
            knots *= 2
        raise InfeasibleError(
            f"robot motion to {np.round(request.target_xy, 3).tolist()} in {duration:.2f} s: the motion between knots "
            "touches the room even at a finer spacing",
            solver="snopt",
            status="dense_check",
            infeasible_constraints=["clearance_between_knots"],
        )

    def _program_for(self, knots: int) -> _MotionProgram:
        """The program with ``knots`` intervals, built on first use and then only updated."""
        if knots not in self._programs:
            self._programs[knots] = _MotionProgram(self, knots)
        return self._programs[knots]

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

    def min_distance(self, base_pose) -> float:
        """Smallest signed distance (m) between the robot-plus-walker and the room at a base pose, capped at 1 m."""
        q = np.zeros(self.nq)
        q[self.base_index] = base_pose
        return self._clearance_at(q, 1.0)

    def _near_intervals(self, q) -> set[int]:
        """Intervals whose knots or middle come within ``probe_distance`` of the room (where solutions cut corners)."""
        cap = self.config.probe_distance
        distance = [self._clearance_at(x, cap) for x in q]
        middle = [self._clearance_at(x, cap) for x in 0.5 * (q[:-1] + q[1:])]
        near = np.minimum(np.minimum(distance[:-1], distance[1:]), middle) < self.config.probe_distance
        return set(np.flatnonzero(near).tolist())

    def pairs_within(self, q, distance: float) -> list[tuple]:
        """The (room, robot-or-walker) geometry pairs closer than ``distance`` (m) at configuration ``q``."""
        self.scene.plant.SetPositions(self.plant_context, q)
        query = self.scene.scene_graph.get_query_output_port().Eval(self._scene_graph_context)
        return [(p.id_A, p.id_B) for p in query.ComputeSignedDistancePairwiseClosestPoints(distance)]

    def _clearance_at(self, q, cap: float) -> float:
        """The smallest signed distance (m) of the robot-plus-walker to the room at ``q``, or ``cap`` if larger."""
        self.scene.plant.SetPositions(self.plant_context, q)
        query = self.scene.scene_graph.get_query_output_port().Eval(self._scene_graph_context)
        return min((p.distance for p in query.ComputeSignedDistancePairwiseClosestPoints(cap)), default=cap)

    def _clear_edges(self, nodes_a, nodes_b) -> np.ndarray:
        """Whether the motion along each lattice edge (flat nodes ``nodes_a[i]`` to ``nodes_b[i]``) keeps the clearance.

        The lattice tests its nodes only; a turn about the walker sweeps the base's far corners
        about 0.2 m, and a corner of the room can reach in between. An edge keeps the clearance
        when no check point of the dense check's spacing on it comes closer to the room than the
        clearance (or than its closer end, if that is closer). Verdicts are remembered: they
        depend only on the room.
        """
        verdicts = np.empty(len(nodes_a), dtype=bool)
        for i, (a, b) in enumerate(zip(np.asarray(nodes_a).tolist(), np.asarray(nodes_b).tolist(), strict=True)):
            key = (min(a, b), max(a, b))
            if key not in self._edge_verdicts:
                self._edge_verdicts[key] = self._keeps_clearance(
                    *self.space.base_poses(key), *map(self._node_clearance, key)
                )
            verdicts[i] = self._edge_verdicts[key]
        return verdicts

    def _node_clearance(self, node: int) -> float:
        """The clearance (m, capped at ``CLEARANCE_CAP``) of the robot-plus-walker at a lattice node, remembered."""
        if node not in self._node_clearances:
            q = np.zeros(self.nq)
            q[self.base_index] = self.space.base_poses([node])[0]
            self._node_clearances[node] = self._clearance_at(q, CLEARANCE_CAP)
        return self._node_clearances[node]

    def _keeps_clearance(self, pose_a, pose_b, clear_a: float, clear_b: float) -> bool:
        """Whether the linear motion between two base poses, of clearances ``clear_a`` and ``clear_b`` (m), keeps the
        clearance at the dense check's spacing."""
        pose_b = np.array([pose_b[0], pose_b[1], pose_a[2] + wrap_angle(pose_b[2] - pose_a[2])])
        q0, q1 = np.zeros(self.nq), np.zeros(self.nq)
        q0[self.base_index], q1[self.base_index] = pose_a, pose_b
        step = pose_b - pose_a
        travel = float(np.linalg.norm(step[:2]) + FOOTPRINT_RADIUS * abs(step[2]))
        checks = max(int(np.ceil(travel / DENSE_CHECK_SPACING)), 2)
        ends = (clear_a, clear_b)
        bound = min(self.config.clearance, *ends)
        return not self._touches_between(q0, q1, checks, travel / checks, (0, ends[0]), (checks, ends[1]), bound)

    def _touching_segments(self, q) -> set[int]:
        """Knot intervals whose linear interpolation comes closer to the room than half the check spacing (SceneGraph).

        Each interval is checked at points between which no point of the robot and the walker
        moves more than ``DENSE_CHECK_SPACING``; a motion whose check points all keep half that
        spacing from a convex piece of the room does not touch it in between. No point moves more
        than ``travel`` L along an interval, so clearances d_a and d_b at two check points a
        distance L_ab apart keep at least (d_a + d_b - L_ab) / 2 at every point between them: the
        check points there are not looked at when that is enough (the verdict is the same).
        """
        step = np.diff(q[:, self.base_index], axis=0)
        travel = np.linalg.norm(step[:, :2], axis=1) + FOOTPRINT_RADIUS * np.abs(step[:, 2])
        ends = [self._clearance_at(x, CLEARANCE_CAP) for x in q]
        touching = set()
        for k, distance in enumerate(travel):
            checks = max(int(np.ceil(distance / DENSE_CHECK_SPACING)), MIN_DENSE_CHECKS)
            if self._touches_between(q[k], q[k + 1], checks, distance / checks, (0, ends[k]), (checks, ends[k + 1])):
                touching.add(k)
        return touching

    def _touches_between(self, q0, q1, checks: int, spacing: float, first, last, bound=DENSE_CHECK_SPACING / 2) -> bool:
        """Whether a check point i/checks of the motion q0 -> q1 strictly between ``first`` and ``last`` is too close.

        Too close is nearer the room than ``bound`` (m), by default half the dense check's spacing (touching).
        ``first`` and ``last`` are (index, clearance) of two check points; ``spacing`` (m) bounds how
        far any point moves from one check point to the next.
        """
        (a, clear_a), (b, clear_b) = first, last
        if b - a < 2 or 0.5 * (clear_a + clear_b - (b - a) * spacing) >= bound:
            return False
        m = (a + b) // 2
        clear_m = self._clearance_at((1 - m / checks) * q0 + (m / checks) * q1, CLEARANCE_CAP)
        if clear_m < bound:
            return True
        return self._touches_between(q0, q1, checks, spacing, first, (m, clear_m), bound) or self._touches_between(
            q0, q1, checks, spacing, (m, clear_m), last, bound
        )


@dataclass
class _Request:
    """What one plan asks of every program it solves."""

    start_pose: np.ndarray  # (x, y, theta)
    target_xy: np.ndarray
    final_heading: float | None  # facing the patient, or None
    start_velocity: np.ndarray  # the walker's, m/s
    start_clearance: float  # the robot's, to the room, m


class _MotionProgram:
    """The robot's MathematicalProgram for one number of knots: built once, its parameters updated.

    Decision variables in named blocks: the plant's positions ``q`` (N + 1, nq), of which
    ``position`` (N + 1, 2) and ``heading`` (N + 1,) are the base's; ``walker`` (N + 1, 2) the
    walker's positions; ``middle`` (N, nq) the segment midpoints and ``probe`` (N, 6, nq) the
    other eighths of each interval. A solve updates what depends on the request and the duration
    (h = T / N): the start, the target, the facing band, the speed, acceleration and yaw-rate
    bounds, the probes in use, the trust region and the warm start.
    """

    def __init__(self, planner: RobotMotionPlanner, knots: int):
        cfg, plant, nq = planner.config, planner.scene.plant, planner.nq
        self.planner, self.config, self.knots = planner, cfg, knots
        n = knots + 1
        self.program = program = MathematicalProgram()
        self.q = program.NewContinuousVariables(n * nq, "q").reshape(n, nq)
        self.middle = program.NewContinuousVariables((n - 1) * nq, "q_mid").reshape(n - 1, nq)
        base = planner.base_index
        self.position, self.heading = self.q[:, base[:2]], self.q[:, base[2]]
        difference = np.eye(n - 1, n, 1) - np.eye(n - 1, n)  # (v_{k+1} - v_k) over the knots

        effort = 2 * knots * difference.T @ difference
        for name, block in (("effort_x", self.position[:, 0]), ("effort_y", self.position[:, 1])):
            program.AddQuadraticCost(effort, np.zeros(n), block, is_convex=True).evaluator().set_description(name)
        program.AddQuadraticCost(effort, np.zeros(n), self.heading, is_convex=True).evaluator().set_description(
            "effort_theta"
        )

        self.start = program.AddBoundingBoxConstraint(np.zeros(nq), np.zeros(nq), self.q[0])
        self.start.evaluator().set_description("start")
        arm = np.setdiff1d(np.arange(nq), base)
        arm_positions = self.q[1:, arm].ravel()
        program.AddBoundingBoxConstraint(0.0, 0.0, arm_positions).evaluator().set_description("arm_holds_walker")
        at_target = PositionConstraint(
            plant,
            plant.world_frame(),
            np.zeros(3),
            np.zeros(3),
            planner.walker_frame,
            np.zeros(3),
            planner.plant_context,
        )
        self.at_target = program.AddConstraint(at_target, self.q[-1])
        self.at_target.evaluator().set_description("walker_at_target")
        self.facing = program.AddBoundingBoxConstraint(-np.inf, np.inf, self.heading[-1])
        self.facing.evaluator().set_description("facing_patient")

        # Yaw rate: |theta_{k+1} - theta_k| <= omega h.
        self.yaw_rate = program.AddLinearConstraint(difference, np.zeros(n - 1), np.zeros(n - 1), self.heading)
        self.yaw_rate.evaluator().set_description("yaw_rate")

        # The walker, d ahead of the base: w_k = p_k + d (cos theta_k, sin theta_k).
        self.walker = program.NewContinuousVariables(n * 2, "walker").reshape(n, 2)
        d = planner.walker_offset
        # One small constraint per knot: Drake evaluates an expression constraint's whole symbolic
        # Jacobian, which for all knots at once is mostly zeros.
        for k, theta in enumerate(self.heading):
            with np.errstate(invalid="ignore"):  # symbolic arithmetic on object arrays trips numpy's float flags
                rows = self.walker[k] - self.position[k] - np.array([d * cos(theta), d * sin(theta)])
            kinematics = ExpressionConstraint(rows, np.zeros(2), np.zeros(2))
            kinematics.set_description(f"walker_kinematics[{k}]")
            program.AddConstraint(kinematics, kinematics.vars())
        # Walker speed: ||w_{k+1} - w_k|| <= v h.
        eye2, zero2 = np.eye(2), np.zeros((1, 2))
        self.first_difference = np.block([[zero2, zero2], [-eye2, eye2]])
        self.second_difference = np.block([[zero2, zero2, zero2], [eye2, -2 * eye2, eye2]])
        self.speed = [
            program.AddLorentzConeConstraint(
                self.first_difference, np.zeros(3), np.concatenate([self.walker[k], self.walker[k + 1]])
            )
            for k in range(n - 1)
        ]
        # The walker's acceleration, from its current velocity, to rest at the end.
        self.acceleration = [
            program.AddLorentzConeConstraint(
                self.first_difference, np.zeros(3), np.concatenate([self.walker[0], self.walker[1]])
            )
        ]
        for k in range(1, n - 1):
            block = np.concatenate([self.walker[k - 1], self.walker[k], self.walker[k + 1]])
            self.acceleration.append(program.AddLorentzConeConstraint(self.second_difference, np.zeros(3), block))
        self.acceleration.append(
            program.AddLorentzConeConstraint(
                self.first_difference, np.zeros(3), np.concatenate([self.walker[-2], self.walker[-1]])
            )
        )
        for k, binding in enumerate(self.speed):
            binding.evaluator().set_description(f"walker_speed[{k}]")
        for k, binding in enumerate(self.acceleration):
            binding.evaluator().set_description(f"acceleration[{k}]")

        halves = np.hstack([np.eye(nq), -0.5 * np.eye(nq), -0.5 * np.eye(nq)])
        for k in range(n - 1):
            program.AddLinearEqualityConstraint(
                halves, np.zeros(nq), np.concatenate([self.middle[k], self.q[k], self.q[k + 1]])
            ).evaluator().set_description(f"midpoint[{k}]")
        # Points at every eighth of each interval (but the middle); the clearance of its quarters is added
        # to the intervals whose warm start passes near the room, that of all to those the dense check
        # found cutting a corner (see solve). A probe point is tied to its interval only while its
        # clearance is asked for; unused, it is held at zero, out of the solver's way.
        self.probe = program.NewContinuousVariables((n - 1) * len(PROBES) * nq, "q_probe").reshape(n - 1, -1, nq)
        self._probe_weights = [np.hstack([np.eye(nq), -(1 - f) * np.eye(nq), -f * np.eye(nq)]) for f in PROBES]
        self._probe_held = {
            (k, j): program.AddBoundingBoxConstraint(0.0, 0.0, self.probe[k, j])
            for k in range(n - 1)
            for j in range(len(PROBES))
        }
        self._pair_constraints: dict[tuple[str, tuple], DistanceConstraint] = {}
        self._probe_links: list[tuple[int, int]] = []
        self._per_request: list = []
        self._held_pairs: dict[str, tuple[float, set]] = {}
        self.trust = program.AddBoundingBoxConstraint(
            np.zeros(3 * knots), np.zeros(3 * knots), self.q[1:, base].ravel()
        )
        self.trust.evaluator().set_description("near_warm_start")

    def _pair_clearance(self, name: str, pair: tuple, bound: float) -> DistanceConstraint:
        """The constraint that one pair (a piece of the room; the robot or the walker) keeps ``bound`` (m) at one point.

        Each binding has its own evaluator (a description belongs to the evaluator, and a shared one
        would name every binding after the last); those of the program's clearance are kept for reuse,
        those of the start's own bound (a new one for every start) are not.
        """
        if (name, pair) in self._pair_constraints and bound == self.config.clearance:
            return self._pair_constraints[name, pair]
        planner = self.planner
        inspector = planner.scene.scene_graph.model_inspector()
        constraint = DistanceConstraint(planner.scene.plant, pair, planner.plant_context, bound, np.inf)
        first, second = (inspector.GetName(g).split("::")[-1] for g in pair)
        constraint.set_description(f"{name}:{first}/{second}")
        if bound == self.config.clearance:
            self._pair_constraints[name, pair] = constraint
        return constraint

    def _clearance_points(self, q: np.ndarray) -> list:
        """(name, variables, configuration) of every point that must clear the room, with knots at ``q`` (N + 1, nq)."""
        points = [(f"clearance[{k}]", self.q[k], q[k]) for k in range(1, self.knots + 1)]
        points += [(f"clearance_mid[{k}]", self.middle[k], 0.5 * (q[k] + q[k + 1])) for k in range(self.knots)]
        points += [
            (f"clearance_probe[{k},{j}]", self.probe[k, j], (1 - PROBES[j]) * q[k] + PROBES[j] * q[k + 1])
            for k, j in self._probe_links
        ]
        return points

    def _set_per_request(self, start_clearance: float, probed: dict, centers: np.ndarray, extra: dict) -> None:
        """The constraints that change with the request: the probes and the clearance of every point.

        The probe points ``probed[k]`` (indices into ``PROBES``) of each interval k are tied to it.
        Every point (knot, midpoint, probe) keeps the clearance from each piece of the room within
        ``pair_distance`` of it at the trust region's centre, and from the pairs ``extra[name]``: one
        smooth constraint per pair, so that no constraint switches between pieces of the room. A
        robot that starts closer to the room than the bound may keep half its distance on the first
        interval. All of these are added afresh, in one order, for every solve, so that a program's
        constraints never depend on the requests it solved before.
        """
        for binding in self._per_request:
            self.program.RemoveConstraint(binding)
        planner, cfg, nq = self.planner, self.config, self.planner.nq
        for point in self._probe_links:
            self._probe_held[point].evaluator().set_bounds(np.zeros(nq), np.zeros(nq))
        self._probe_links = sorted((k, j) for k, probes in probed.items() for j in probes)
        added = []
        for k, j in self._probe_links:
            self._probe_held[k, j].evaluator().set_bounds(np.full(nq, -np.inf), np.full(nq, np.inf))
            link = self.program.AddLinearEqualityConstraint(
                self._probe_weights[j], np.zeros(nq), np.concatenate([self.probe[k, j], self.q[k], self.q[k + 1]])
            )
            link.evaluator().set_description(f"probe[{k},{j}]")
            added.append(link)
        near_start = min(cfg.clearance, 0.5 * start_clearance)
        first = {"clearance[1]", "clearance_mid[0]", *(f"clearance_probe[0,{j}]" for j in range(len(PROBES)))}
        self._held_pairs = {}
        for name, variables, center in self._clearance_points(centers):
            bound = near_start if name in first else cfg.clearance
            pairs = planner.pairs_within(center, bound + cfg.pair_distance)
            pairs += [pair for pair in extra.get(name, ()) if pair not in pairs]
            for pair in pairs:
                added.append(self.program.AddConstraint(self._pair_clearance(name, pair, bound), variables))
            self._held_pairs[name] = (bound, set(pairs))
        self._per_request = added

    def unheld_pairs(self, result) -> dict:
        """{point: pairs} of the points that the solution in ``result`` brings nearer a piece of the room than their
        bound, with no constraint on that pair: the pairs near each such point, to hold too."""
        planner, cfg = self.planner, self.config
        solution = result.GetSolution(self.q)
        unheld = {}
        for name, _, x in self._clearance_points(solution):
            bound, held = self._held_pairs[name]
            if any(pair not in held for pair in planner.pairs_within(x, bound)):
                unheld[name] = planner.pairs_within(x, bound + cfg.pair_distance)
        return unheld

    def solve(self, request: _Request, duration: float, guess: np.ndarray, centers=None, probed=None, pairs=None):
        """Update the parameters for ``request`` in ``duration`` s from ``guess`` (N + 1, nq), and solve.

        ``centers`` (N + 1, nq), default ``guess``: the trust region's; ``probed``: {interval: the
        indices into ``PROBES`` of its points that must clear the room too}; ``pairs``: {point: the
        geometry pairs it must keep the clearance from, besides those near it at the centre}.
        """
        cfg, planner = self.config, self.planner
        h = duration / self.knots
        q_start = np.zeros(planner.nq)
        q_start[planner.base_index] = request.start_pose
        self.start.evaluator().set_bounds(q_start, q_start)
        tolerance = np.array([cfg.target_tolerance, cfg.target_tolerance, 1.0])
        target = np.array([request.target_xy[0], request.target_xy[1], 0.0])
        self.at_target.evaluator().set_bounds(target - tolerance, target + tolerance)
        if request.final_heading is None:
            self.facing.evaluator().set_bounds([-np.inf], [np.inf])
        else:
            band = request.final_heading + np.array([-1.0, 1.0]) * cfg.facing_tolerance
            self.facing.evaluator().set_bounds(band[:1], band[1:])
        self.yaw_rate.evaluator().set_bounds(
            np.full(self.knots, -cfg.max_yaw_rate * h), np.full(self.knots, cfg.max_yaw_rate * h)
        )
        for binding in self.speed:
            binding.evaluator().UpdateCoefficients(self.first_difference, [cfg.max_speed * h, 0.0, 0.0])
        bound = cfg.max_acceleration * h * h
        initial = request.start_velocity * h
        self.acceleration[0].evaluator().UpdateCoefficients(self.first_difference, [bound, -initial[0], -initial[1]])
        for binding in self.acceleration[1:-1]:
            binding.evaluator().UpdateCoefficients(self.second_difference, [bound, 0.0, 0.0])
        self.acceleration[-1].evaluator().UpdateCoefficients(self.first_difference, [bound, 0.0, 0.0])
        centers = guess if centers is None else centers
        self._set_per_request(request.start_clearance, probed or {}, centers, pairs or {})
        # Keep the knots near the collision-free warm start: the solver smooths and times that path.
        radius = np.array([cfg.trust_radius, cfg.trust_radius, cfg.trust_angle])
        centers = centers[1:, planner.base_index]
        self.trust.evaluator().set_bounds((centers - radius).ravel(), (centers + radius).ravel())
        self.program.SetInitialGuess(self.q, guess)
        self.program.SetInitialGuess(self.middle, 0.5 * (guess[:-1] + guess[1:]))
        for k, j in self._probe_held:
            f = PROBES[j]
            point = (1 - f) * guess[k] + f * guess[k + 1] if (k, j) in self._probe_links else np.zeros(planner.nq)
            self.program.SetInitialGuess(self.probe[k, j], point)
        self.program.SetInitialGuess(self.walker, walker_position(guess[:, planner.base_index]))
        options = {
            "Major iterations limit": cfg.major_iterations,
            "Major optimality tolerance": cfg.optimality_tolerance,
        }
        return solving.solve(self.program, "snopt", options)


def _step_lengths(poses: np.ndarray) -> np.ndarray:
    """Length of each step of a base-pose path as the reach field counts it: the walker's displacement plus d |turn|."""
    walker = walker_position(poses)
    return np.linalg.norm(np.diff(walker, axis=0), axis=1) + WALKER_OFFSET_M * np.abs(np.diff(poses[:, 2]))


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
