"""One replan of the robot: observe the patient, update the intent, predict, choose, plan the motion.

Every dt the closed loop calls :meth:`Replanner.observe` with the patient's observed position and
then :meth:`Replanner.replan` with the robot's pose. A replan

1. updates the intent posterior with the last observed step (paper Eq. 10),
2. samples K futures per goal from the unaided motion model,
3. scores the futures unaided and, from every sample and step, aided (:func:`handoff_scores`),
4. asks the planner for an intervention (x_I, y_I, t_I) on the robot's reach field,
5. plans the robot's motion to it with MathematicalProgram (facing the patient when it can).

Times in a replan are relative to the replan's clock (0 = now).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from fallplan.errors import ConfigError, InfeasibleError
from fallplan.fallrisk import FallRiskModel, TabulatedFallRisk
from fallplan.planning.handoff import handoff_scores
from fallplan.planning.objective import HandoffScores
from fallplan.planning.planners import Intervention
from fallplan.prediction import (
    CachedField,
    IntentEstimator,
    Prediction,
    TrajectorySampler,
)
from fallplan.robot.reach import ConfigurationSpace, RobotReach
from fallplan.room.geometry import RoomGeometry
from fallplan.room.spec import Room

STAGES = ("intent", "sampling", "continuations", "reach", "planner", "robot_plan")


@dataclass(frozen=True)
class ReplanConfig:
    """Prediction and intent settings of a replan (the paper's: 20 samples per goal over 20 steps)."""

    samples_per_goal: int = 20
    horizon: int = 20
    dt: float = 0.5
    goal_radius: float = 0.2
    forgetting: float = 0.1
    obs_cov: float = 0.01

    def __post_init__(self):
        if self.samples_per_goal < 1 or self.horizon < 1 or not self.dt > 0:
            raise ConfigError(f"replan: samples_per_goal and horizon must be >= 1 and dt > 0, got {self}")


@dataclass
class Replan:
    """What one replan saw and decided; ``latency_s`` has one entry per stage in ``STAGES``."""

    probabilities: dict
    prediction: Prediction
    scores: HandoffScores
    intervention: Intervention | None
    robot_plan: object | None
    robot_plan_error: str | None
    latency_s: dict = field(default_factory=dict)
    robot_plan_kept: bool = False  # the current plan already serves the intervention

    @property
    def total_latency_s(self) -> float:
        return float(sum(self.latency_s.values()))


class Replanner:
    """Intent, prediction, hand-off scores, planner and robot motion for one patient start.

    Parameters
    ----------
    room : Room
    fields : dict with the "unaided" and "aided" :class:`CachedField`
    planner : a planner of :mod:`fallplan.planning.planners`
    start : the patient's start place (its goal set and priors come from the room)
    robot : RobotMotionPlanner, optional -- without it the replan stops at the intervention
    fall_model : FallRiskModel, optional (its baseline is tabulated for the replans)
    space : ConfigurationSpace, optional -- the reach lattice (shared with ``robot`` if given)
    """

    def __init__(
        self,
        room: Room,
        fields: dict,
        planner,
        start: str,
        robot=None,
        fall_model: FallRiskModel | TabulatedFallRisk | None = None,
        space: ConfigurationSpace | None = None,
        config: ReplanConfig | None = None,
    ):
        if start not in room.goal_sets:
            raise ConfigError(f"replan: start {start!r} is not a place with a goal set in {room.name}")
        missing = [mode for mode in ("unaided", "aided") if not isinstance(fields.get(mode), CachedField)]
        if missing:
            raise ConfigError(f"replan: no {' and '.join(missing)} motion model")
        self.room, self.planner, self.robot, self.start = room, planner, robot, start
        self.config = config or ReplanConfig()
        self.fields = fields
        fall_model = fall_model or FallRiskModel(room)
        self.fall_model = fall_model if isinstance(fall_model, TabulatedFallRisk) else fall_model.tabulated()
        self.space = space or (robot.space if robot is not None else ConfigurationSpace(RoomGeometry(room)))
        self.geometry = self.space.geometry
        self.goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
        priors = room.goals_of(start)
        unknown = sorted(set(priors) - set(fields["unaided"].goals))
        if unknown:
            raise ConfigError(f"replan: the motion models have no goals {unknown} of start {start!r}")
        cfg = self.config
        self.estimator = IntentEstimator(priors, cfg.forgetting, cfg.obs_cov)
        self.sampler = TrajectorySampler(
            fields["unaided"], self.goal_xy, cfg.samples_per_goal, cfg.horizon, cfg.dt, cfg.goal_radius
        )
        self.observed: list[np.ndarray] = []
        self._pending_intent_s = 0.0

    def observe(self, xy) -> dict:
        """Add one observed position of the patient; returns the intent posterior."""
        xy = np.asarray(xy, dtype=float).reshape(-1)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise ConfigError(f"replan: the patient's observed position must be 2 finite numbers, got {xy.tolist()}")
        if not self.geometry.on_floor(xy[None])[0]:
            raise ConfigError(f"replan: the patient's observed position {xy.tolist()} is outside {self.room.name}")
        started = time.perf_counter()
        if self.observed:
            self.estimator.update_from_field(self.fields["unaided"], self.observed[-1], xy)
        self.observed.append(xy)
        self._pending_intent_s += time.perf_counter() - started
        return self.estimator.as_dict()

    #: A current robot plan is kept when the new intervention is this close to its target (m).
    keep_tolerance_m = 0.1

    def replan(self, robot_pose, seed=None, robot_velocity=(0.0, 0.0), keep=None) -> Replan:
        """Predict from the last observation and choose the intervention and the robot's motion.

        Parameters
        ----------
        robot_pose : the robot base's pose (x, y, theta) now
        robot_velocity : (2,) the walker's velocity now, m/s
        keep : (target_xy, remaining_s), optional -- the robot's current plan; it is kept (no new
            MathematicalProgram) when the new intervention is within ``keep_tolerance_m`` of its
            target and the plan arrives in time for it
        """
        if not self.observed:
            raise ConfigError("replan: no observation of the patient yet")
        root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        sampling_seed, continuation_seed, planner_seed = root.spawn(3)
        latency = {"intent": self._pending_intent_s}
        self._pending_intent_s = 0.0
        probabilities = self.estimator.as_dict()

        started = time.perf_counter()
        prediction = self.sampler.sample(self.observed[-1], probabilities, seed=sampling_seed, heading=self._heading())
        latency["sampling"] = time.perf_counter() - started

        started = time.perf_counter()
        scores = handoff_scores(
            prediction, self.fall_model, self.fields["aided"], self.goal_xy, self.config.dt, seed=continuation_seed
        )
        latency["continuations"] = time.perf_counter() - started

        started = time.perf_counter()
        reach = RobotReach(self.room, robot_pose, space=self.space)
        latency["reach"] = time.perf_counter() - started

        started = time.perf_counter()
        intervention = self.planner.plan(scores, reach, self.geometry, seed=planner_seed)
        latency["planner"] = time.perf_counter() - started

        started = time.perf_counter()
        robot_plan, error, kept = None, None, False
        if intervention is not None and self.robot is not None:
            kept = keep is not None and bool(
                np.linalg.norm(np.asarray(keep[0]) - [intervention.x, intervention.y]) <= self.keep_tolerance_m
                and keep[1] <= intervention.t
            )
            if not kept:
                robot_plan, error = self._plan_robot(reach, intervention, prediction, robot_velocity)
        latency["robot_plan"] = time.perf_counter() - started
        return Replan(probabilities, prediction, scores, intervention, robot_plan, error, latency, kept)

    def _heading(self) -> float | None:
        if len(self.observed) < 2:
            return None
        step = self.observed[-1] - self.observed[-2]
        return float(np.arctan2(step[1], step[0])) if np.linalg.norm(step) > 1e-3 else None

    def _plan_robot(self, reach: RobotReach, intervention: Intervention, prediction: Prediction, robot_velocity):
        """The robot's motion facing where the patient is expected at t_I, or, failing that, any way round."""
        step = int(np.clip(np.searchsorted(prediction.times, intervention.t), 0, prediction.horizon))
        patient = np.sum(prediction.weights[:, None] * prediction.positions[:, step], axis=0)
        target = np.array([intervention.x, intervention.y])
        facing = patient if np.linalg.norm(patient - target) > 0.05 else None
        error = None
        for facing_xy in (facing, None) if facing is not None else (None,):
            try:
                plan = self.robot.plan(
                    reach.start_pose,
                    target,
                    intervention.t,
                    facing_xy=facing_xy,
                    start_velocity=robot_velocity,
                    reach=reach,
                )
                return plan, None
            except InfeasibleError as failure:
                error = str(failure)
        return None, error
