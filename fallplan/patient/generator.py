"""PatientMotionGenerator: seeded, checked patient trajectories between the places of a room."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from fallplan.errors import ConfigError, InfeasibleError
from fallplan.fallrisk import FallRiskModel
from fallplan.patient import activities, style
from fallplan.patient.config import GeneratorConfig, PatientSample
from fallplan.patient.optimization import TURN_MIN_STEP_M, WalkProblem, required_clearance, solve_walk
from fallplan.room import polygons
from fallplan.room.geometry import RoomGeometry
from fallplan.room.occupancy import OccupancyGrid, path_length
from fallplan.room.spec import Room
from fallplan.trajectory import Trajectory, densify

#: Clearance of the warm-start grid path (m); the optimisation then enforces the mode's own.
WARM_START_CLEARANCE_M = 0.1
#: A dense check may find a sample this much (m) inside the required clearance.
CLEARANCE_TOLERANCE_M = 2e-3
DENSE_SAMPLES_PER_SEGMENT = 10
#: The warm start walks the grid path at these fractions of the speed and acceleration limits.
WARM_START_SPEED_FRACTION = 0.95
WARM_START_ACCELERATION_FRACTION = 0.9
#: The horizon allows for a walk at this fraction of the speed limit (detours to supports included).
HORIZON_SPEED_FRACTION = 0.85
#: Where the optimum stands still (near a support, before the last steps), SNOPT leaves steps of a
#: millimetre or so in arbitrary directions. The walk holds every step shorter than
#: ``activities.MIN_STEP_M`` still (:func:`activities.arrive`); when that moves a step onto a limit,
#: only the steps shorter than this (m) are held. The dense post-check checks the result.
STANDING_STEP_M = 5e-3
#: A longer horizon's solve that ends with this status is not retried with the other solver.
LOCALLY_INFEASIBLE = "kInfeasibleConstraints"


class PatientMotionGenerator:
    """Generate patient trajectories in a room with the supplement's trajectory optimisation.

    Parameters
    ----------
    room : Room
    config : GeneratorConfig, optional
    fall_model : FallRiskModel, optional
        Its external support points are the supports patients seek (default: the room's model
        at 0.2 m, as the authors').
    check_with_scenegraph : bool
        Post-check every trajectory on a dense resampling against Drake's SceneGraph.
    """

    def __init__(
        self,
        room: Room,
        config: GeneratorConfig | None = None,
        fall_model: FallRiskModel | None = None,
        check_with_scenegraph: bool = True,
    ):
        self.room = room
        self.config = config or GeneratorConfig()
        self.geometry = RoomGeometry(room)
        self.fall_model = fall_model or FallRiskModel(room, resolution=0.2)
        self.warm_start_grid = OccupancyGrid(self.geometry, WARM_START_CLEARANCE_M)
        self._grids: dict[float, OccupancyGrid] = {}
        self._checker = SceneGraphClearance(room) if check_with_scenegraph else None

    # -- draws ---------------------------------------------------------------------------------

    def draw_sample(self, start: str, goal: str, aided: bool, rng: np.random.Generator) -> PatientSample:
        """Speed limit, support weight and jittered start and goal positions for one trajectory."""
        mode = self.config.mode(aided)
        max_speed = float(np.clip(rng.normal(mode.speed_mean, mode.speed_std), mode.speed_min, mode.speed_max))
        support_weight = float(rng.uniform(*mode.support_weight))
        start_place, goal_place = self.room.place(start), self.room.place(goal)
        start_xy = self._jitter(start_place.start.pose.xy, start_place.zone, mode.clearance, rng)
        goal_xy = self._jitter(goal_place.goal.pose.xy, goal_place.zone, mode.clearance, rng)
        return PatientSample(max_speed, support_weight, tuple(start_xy), tuple(goal_xy))

    def _jitter(self, nominal: np.ndarray, zone, clearance: float, rng: np.random.Generator) -> np.ndarray:
        radius = self.config.jitter
        if radius == 0:
            return nominal
        required = min(float(self.geometry.min_signed_distance(nominal[None])[0]), clearance)
        for _ in range(20):
            r, angle = radius * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
            candidate = nominal + r * np.array([np.cos(angle), np.sin(angle)])
            if zone is not None and not polygons.contains(zone, candidate[None])[0]:
                continue
            if (
                self.geometry.on_floor(candidate[None])[0]
                and self.geometry.min_signed_distance(candidate[None])[0] >= required
            ):
                return candidate
        return nominal

    # -- the walking part ----------------------------------------------------------------------

    def walk(
        self,
        start_xy,
        goal_xy,
        max_speed: float,
        support_weight: float,
        aided: bool,
        start_velocity=None,
        style_rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Solve for walking waypoints from ``start_xy`` to ``goal_xy``, as the patient walks them.

        The solver's waypoints with their short steps held still, ending where the walk has
        arrived (within ``activities.arrival_radius`` of ``goal_xy``) and the patient can stand still
        within the acceleration limit (see :func:`activities.arrive`). With
        ``style_rng``, the walk is re-timed in the configured walking style (its draws come from
        ``style_rng``) and checked again; without it, or in the default style, it is not.

        Raises
        ------
        InfeasibleError
            No collision-free path, a horizon longer than ``max_horizon``, or a failed solve.
        """
        config = self.config
        mode = config.mode(aided)
        start_xy, goal_xy = np.asarray(start_xy, float), np.asarray(goal_xy, float)
        if not max_speed > 0:
            raise ConfigError(f"max_speed must be > 0, got {max_speed!r}")
        if np.linalg.norm(goal_xy - start_xy) < 1e-6:
            raise ConfigError(f"start and goal are the same point {start_xy.tolist()}")
        start_clearance = float(self.geometry.min_signed_distance(start_xy[None])[0])
        goal_clearance = float(self.geometry.min_signed_distance(goal_xy[None])[0])
        for name, value, xy in (("start", start_clearance, start_xy), ("goal", goal_clearance, goal_xy)):
            if value <= 0:
                raise InfeasibleError(f"the {name} {np.round(xy, 3).tolist()} is inside an obstacle ({value:.3f} m)")
        path = self._warm_start_path(start_xy, goal_xy, mode.clearance)
        horizon = config.horizon or self._horizon_for(path_length(path), max_speed)
        initial_speed = 0.0 if start_velocity is None else float(np.linalg.norm(start_velocity))
        warm_start = timed_path(
            path,
            horizon + 1,
            config.dt,
            WARM_START_SPEED_FRACTION * max_speed,
            WARM_START_ACCELERATION_FRACTION * config.max_acceleration,
            initial_speed,
        )
        problem = self._problem(
            start_xy, goal_xy, max_speed, support_weight, mode.clearance, horizon, warm_start, start_velocity
        )
        waypoints = self._solve_with_retries(problem, start_clearance, goal_clearance)
        arrived = np.linalg.norm(waypoints - goal_xy, axis=1) < 1e-4
        last_away = np.flatnonzero(~arrived).max()
        waypoints = waypoints[: last_away + 2].copy()
        waypoints[-1] = goal_xy
        waypoints = self._arrived(waypoints, problem, start_clearance, goal_clearance)
        if style_rng is not None and config.style.active:
            waypoints = self._restyled(waypoints, problem, start_clearance, goal_clearance, style_rng)
        return waypoints

    def _arrived(self, waypoints, problem: WalkProblem, start_clearance, goal_clearance) -> np.ndarray:
        """The solved walk as the patient walks it (:func:`activities.arrive`), checked.

        The walk ends where the patient can stand still within the acceleration limit
        (:func:`activities.stop_step`). When holding the short steps moves a step onto a limit,
        only the millimetre steps are held, else none; the other
        short steps are then standing points by :func:`activities.walking_points`, not walking.
        """
        radius = activities.arrival_radius(self.config.jitter)
        stop = activities.stop_step(problem.max_acceleration, problem.dt)
        for hold in (activities.MIN_STEP_M, STANDING_STEP_M, 0.0):
            candidate = activities.arrive(waypoints, hold, radius, stop)
            try:
                self.check_walk(candidate, problem, start_clearance, goal_clearance)
                return candidate
            except InfeasibleError as error:
                failure = error
        raise failure

    #: Style draws tried on one solved walk at full strength.
    STYLE_ATTEMPTS = 4

    #: Strengths of a style draw tried, after the full one failed, before the plan's own timing.
    STYLE_WEAKER = (0.5, 0.25, 0.125)

    def _restyled(self, waypoints, problem: WalkProblem, start_clearance, goal_clearance, rng) -> np.ndarray:
        """The walk re-timed in the configured style, checked: up to ``STYLE_ATTEMPTS`` draws at full
        strength, then the last draw weakened, each as drawn and on the plan's vertices (see
        :mod:`fallplan.patient.style`).

        Raises
        ------
        InfeasibleError
            No draw passes the checks (a re-timing's chords cut the corners of a plan that takes
            them at its exact clearance, typically); the walk is reported, not kept in the
            optimiser's own timing.
        """
        config = self.config
        duration = config.dt * (len(waypoints) - 1)
        for attempt in range(self.STYLE_ATTEMPTS):
            draw = style.draw_style(duration, config.dt, config.style, problem.max_speed, config.max_acceleration, rng)
            strengths = (1.0,) if attempt < self.STYLE_ATTEMPTS - 1 else (1.0, *self.STYLE_WEAKER)
            for strength, on_vertices in ((s, v) for s in strengths for v in (False, True)):
                restyled = style.retime(waypoints, config.dt, config.style, draw, strength, on_vertices)
                try:
                    self.check_walk(restyled, problem, start_clearance, goal_clearance)
                    return restyled
                except InfeasibleError as error:
                    last = error
        raise InfeasibleError(
            f"walking style: {self.STYLE_ATTEMPTS} draws failed, the last down to strength "
            f"{self.STYLE_WEAKER[-1]:g}; last: {last}"
        )

    def _warm_start_path(self, start_xy, goal_xy, clearance: float) -> np.ndarray:
        """Grid path at the mode's clearance, or at the warm-start clearance when that has none."""
        if clearance not in self._grids:
            self._grids[clearance] = OccupancyGrid(self.geometry, clearance)
        try:
            return self._grids[clearance].shortest_path(start_xy, goal_xy)
        except InfeasibleError:
            return self.warm_start_grid.shortest_path(start_xy, goal_xy)

    def _problem(
        self, start_xy, goal_xy, max_speed, support_weight, clearance, horizon, warm_start, start_velocity
    ) -> WalkProblem:
        config = self.config
        radius = config.obstacle_margin + max_speed * config.dt
        near_path = self.geometry.signed_distances(warm_start)[0].min(axis=0) <= radius
        lower, upper = self.room.bounds
        return WalkProblem(
            start=start_xy,
            goal=goal_xy,
            horizon=horizon,
            dt=config.dt,
            max_speed=max_speed,
            max_acceleration=config.max_acceleration,
            max_turn_rate=config.max_turn_rate,
            support_weight=support_weight,
            smoothness_weight=config.smoothness_weight,
            support_points=self.fall_model.support_points,
            support_softmin=config.support_softmin,
            obstacles=self.geometry.obstacles.subset(np.flatnonzero(near_path)),
            clearance=clearance,
            samples_per_segment=config.samples_per_segment,
            end_relaxation_slope=config.end_relaxation_slope,
            end_free_radius=config.end_free_radius,
            room_lower=lower + clearance,
            room_upper=upper - clearance,
            warm_start=warm_start,
            start_velocity=None if start_velocity is None else np.asarray(start_velocity, float),
            solver=config.solver,
            pair_radius=radius,
        )

    def _solve_with_retries(self, problem: WalkProblem, start_clearance: float, goal_clearance: float) -> np.ndarray:
        """Solve; on failure retry once with a longer horizon from the last iterate, then with the other solver.

        The other solver is not tried when the longer horizon ended locally infeasible
        (``kInfeasibleConstraints``): it would start from that attempt's last iterate, a local
        minimiser of the constraint violation. In the paper's experiment every aided continuation
        that got there ran IPOPT into its iteration limit (5-40 s each) and failed all the same.
        """
        longer = min(self.config.max_horizon, int(np.ceil(1.3 * problem.horizon)))
        other = "ipopt" if problem.solver == "snopt" else "snopt"
        attempts = [(problem.solver, problem.horizon), (problem.solver, longer), (other, longer)]
        errors = []
        warm_start = problem.warm_start
        for solver, horizon in attempts:
            if solver == other and errors[-1].status == LOCALLY_INFEASIBLE:
                break
            if horizon != len(warm_start) - 1:
                warm_start = np.vstack([warm_start, np.repeat(warm_start[-1:], horizon + 1 - len(warm_start), axis=0)])
            attempt = replace(problem, solver=solver, horizon=horizon, warm_start=warm_start)
            try:
                return solve_walk(attempt, start_clearance, goal_clearance)
            except InfeasibleError as error:
                errors.append(error)
                last = getattr(error, "last_iterate", None)
                if last is not None and np.all(np.isfinite(last)):
                    warm_start = last
        first = errors[0]
        raise InfeasibleError(
            f"{len(errors)} attempts failed; first: {first}", first.solver, first.status, first.infeasible_constraints
        )

    def _horizon_for(self, length: float, max_speed: float) -> int:
        """Steps for the walk: its cruise at ``HORIZON_SPEED_FRACTION`` of the limit, two ramps, three to spare.

        The solution arrives about as fast as the limits allow (see :func:`timed_path`); the
        steps after its arrival are spent standing near the goal or a support, and a long tail of
        them is a flat, nearly degenerate part of the problem.
        """
        config = self.config
        cruise_steps = length / (HORIZON_SPEED_FRACTION * max_speed * config.dt)
        ramp_steps = max_speed / (config.max_acceleration * config.dt)
        horizon = int(np.ceil(cruise_steps + 2 * ramp_steps)) + 3
        if horizon > config.max_horizon:
            raise InfeasibleError(
                f"a {length:.2f} m walk at {max_speed:.2f} m/s needs about {horizon} steps "
                f"of {config.dt:g} s, more than max_horizon = {config.max_horizon}"
            )
        return max(horizon, 4)

    def check_walk(
        self, waypoints: np.ndarray, problem: WalkProblem, start_clearance: float, goal_clearance: float
    ) -> None:
        """Dense post-check of limits and clearance; :class:`InfeasibleError` on any violation.

        The acceleration is checked from the start velocity to the stop after the last waypoint,
        where the patient stands (or turns and sits down) still.
        """
        dt = problem.dt
        steps = np.diff(waypoints, axis=0)
        speed = np.linalg.norm(steps, axis=1) / dt
        if speed.max() > problem.max_speed * (1 + 1e-4) + 1e-6:
            raise InfeasibleError(f"post-check: speed {speed.max():.4f} m/s over the limit {problem.max_speed:.4f}")
        start_velocity = np.zeros((1, 2)) if problem.start_velocity is None else problem.start_velocity[None]
        velocity = np.vstack([start_velocity, steps / dt, np.zeros((1, 2))])
        acceleration = np.linalg.norm(np.diff(velocity, axis=0), axis=1) / dt
        if acceleration.max() > problem.max_acceleration * (1 + 1e-4) + 1e-6:
            raise InfeasibleError(f"post-check: acceleration {acceleration.max():.4f} m/s^2 over the limit")
        long_enough = np.linalg.norm(steps, axis=1) > TURN_MIN_STEP_M
        a, b = steps[:-1], steps[1:]
        both = long_enough[:-1] & long_enough[1:]
        if both.any():
            cosine = np.sum(a * b, 1)[both] / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))[both]
            angle = np.arccos(np.clip(cosine, -1, 1)).max()
            if angle > problem.max_turn_rate * dt + 1e-3:
                raise InfeasibleError(f"post-check: turn rate {angle / dt:.3f} rad/s over the limit")
        dense = densify(waypoints, DENSE_SAMPLES_PER_SEGMENT)
        # The relaxation near the ends is taken one sample spacing more generously than at the samples.
        spacing = problem.max_speed * dt / problem.samples_per_segment
        slack = problem.end_relaxation_slope * spacing
        required, _ = required_clearance(
            dense,
            problem.clearance,
            problem.start,
            problem.goal,
            start_clearance - slack,
            goal_clearance - slack,
            problem.end_relaxation_slope,
            problem.end_free_radius,
        )
        clearance = self._checker.min_distance(dense) if self._checker else self.geometry.min_signed_distance(dense)
        worst = int(np.argmin(clearance)) if clearance.min() <= 0 else int(np.argmin(clearance - required))
        if clearance[worst] <= 0 or clearance[worst] < required[worst] - CLEARANCE_TOLERANCE_M:
            raise InfeasibleError(
                f"post-check: {clearance[worst]:.4f} m from an obstacle at {np.round(dense[worst], 3).tolist()} "
                f"(needs {required[worst]:.3f} m)"
            )

    # -- whole trajectories --------------------------------------------------------------------

    def generate(self, start: str, goal: str, aided: bool = False, seed=None) -> Trajectory:
        """One checked trajectory from place ``start`` to place ``goal``.

        Parameters
        ----------
        start, goal : str
            Place names of the room (``goal`` must differ from ``start``).
        aided : bool
            Walk with the walker (the paper's tau_P'): no support seeking, wider clearance, the
            aided speed distribution.
        seed : int, numpy.random.SeedSequence or numpy.random.Generator
        """
        if start == goal:
            raise ConfigError(f"start and goal are the same place {start!r}")
        start_place, goal_place = self.room.place(start), self.room.place(goal)
        if start_place.start is None:
            raise ConfigError(f"place {start!r} has no start pose")
        if goal_place.goal is None:
            raise ConfigError(f"place {goal!r} has no goal pose")
        rng = np.random.default_rng(seed)
        sample = self.draw_sample(start, goal, aided, rng)
        began = time.perf_counter()
        waypoints = self.walk(
            sample.start_xy, sample.goal_xy, sample.max_speed, sample.support_weight, aided, style_rng=rng
        )
        solve_seconds = time.perf_counter() - began
        arrays = activities.assemble_trajectory(
            waypoints,
            self.config.dt,
            start_heading=start_place.start.pose.heading,
            goal_heading=goal_place.goal.pose.heading,
            sit_at_start=start_place.is_sitting_start,
            sit_at_goal=goal_place.is_sitting_goal,
            sit_to_stand_duration=self.config.sit_to_stand_duration,
            stand_to_sit_duration=self.config.stand_to_sit_duration,
            turn_rate=self.config.turn_in_place_rate,
        )
        metadata = {
            "max_speed": sample.max_speed,
            "support_weight": sample.support_weight,
            "walk_steps": len(waypoints) - 1,
            "solve_seconds": solve_seconds,
            "solver": self.config.solver,
        }
        return activities.make_trajectory(arrays, start, goal, aided, metadata)

    def continue_aided(self, xy, velocity, heading: float, goal: str, seed=None, t0: float = 0.0) -> Trajectory:
        """An aided trajectory from a mid-path pose and velocity (the hand-off) to place ``goal``."""
        goal_place = self.room.place(goal)
        if goal_place.goal is None:
            raise ConfigError(f"place {goal!r} has no goal pose")
        rng = np.random.default_rng(seed)
        mode = self.config.aided
        max_speed = float(np.clip(rng.normal(mode.speed_mean, mode.speed_std), mode.speed_min, mode.speed_max))
        max_speed = max(max_speed, float(np.linalg.norm(velocity)) * (1 + 1e-6))
        goal_xy = self._jitter(goal_place.goal.pose.xy, goal_place.zone, mode.clearance, rng)
        waypoints = self.walk(xy, goal_xy, max_speed, 0.0, aided=True, start_velocity=velocity)
        arrays = activities.assemble_trajectory(
            waypoints,
            self.config.dt,
            start_heading=heading,
            goal_heading=goal_place.goal.pose.heading,
            sit_at_start=False,
            sit_at_goal=goal_place.is_sitting_goal,
            sit_to_stand_duration=0.0,
            stand_to_sit_duration=self.config.stand_to_sit_duration,
            turn_rate=self.config.turn_in_place_rate,
            turn_at_start=False,
            t0=t0,
        )
        return activities.make_trajectory(arrays, "", goal, True, {"max_speed": max_speed, "support_weight": 0.0})


def timed_path(path, n_points: int, dt: float, speed: float, acceleration: float, initial_speed: float = 0.0):
    """``n_points`` positions dt apart along ``path``, walked as fast as ``speed`` and ``acceleration`` allow.

    The walk speeds up from ``initial_speed`` to at most ``speed``, cruises and brakes to rest at
    the path's end, then holds there. The optimum of the patient's problem arrives about this
    fast, so this timing is the warm start that leaves the solver least to do. When the path is
    too long for the points, the profile is stretched to arrive two points before the last.
    """
    path = np.asarray(path, float)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    length = arc[-1]
    if length <= 0:
        return np.repeat(path[-1:], n_points, axis=0)
    initial = min(max(initial_speed, 0.0), speed)
    peak = min(speed, np.sqrt(acceleration * length + 0.5 * initial**2))
    braking = acceleration
    if peak < initial:  # too short to brake at the limit: brake harder, from the initial speed
        peak, braking = initial, initial**2 / (2 * length)
    rise, fall = (peak - initial) / acceleration, peak / braking
    rise_length, fall_length = 0.5 * (initial + peak) * rise, 0.5 * peak * fall
    cruise = max(length - rise_length - fall_length, 0.0) / peak
    arrival = rise + cruise + fall
    t = dt * np.arange(n_points) * max(1.0, arrival / (dt * max(n_points - 3, 1)))
    after_rise, before_end = t - rise, np.maximum(arrival - t, 0.0)
    s = np.where(
        t < rise,
        initial * t + 0.5 * acceleration * t**2,
        np.where(
            t < rise + cruise,
            rise_length + peak * after_rise,
            length - 0.5 * braking * before_end**2,
        ),
    )
    s = np.clip(s, 0.0, length)
    return np.column_stack([np.interp(s, arc, path[:, k]) for k in range(2)])


class SceneGraphClearance:
    """Distance from points (at shin height) to the nearest furniture or wall, asked of SceneGraph."""

    QUERY_HEIGHT_M = 0.15

    def __init__(self, room: Room):
        from fallplan.room.scene import build_scene, proximity_geometry_names

        scene = build_scene(room, with_robot=False, walker=None)
        self._diagram = scene.builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        scene_graph_context = scene.scene_graph.GetMyContextFromRoot(self._context)
        self._query = scene.scene_graph.get_query_output_port().Eval(scene_graph_context)
        self._floor = {gid for gid, name in proximity_geometry_names(scene).items() if name == "floor"}

    def min_distance(self, points: np.ndarray, threshold: float = 2.0) -> np.ndarray:
        result = np.full(len(points), threshold)
        for k, (x, y) in enumerate(points):
            for hit in self._query.ComputeSignedDistanceToPoint([x, y, self.QUERY_HEIGHT_M], threshold):
                if hit.id_G not in self._floor:
                    result[k] = min(result[k], hit.distance)
        return result
