"""One replan of the robot: observe the patient, update the intent, predict, choose, plan the motion.

Every dt the closed loop calls :meth:`Replanner.observe` with the patient's observed position and
then :meth:`Replanner.replan` with the robot's pose. A replan

1. updates the intent posterior with the last observed step (paper Eq. 10),
2. samples K futures per goal from the unaided motion model, by the room rule (no position in
   furniture, a wall or off the floor, no step across one; :class:`FreeSpace`) and on the
   generator's activity timeline (a patient still at a sitting start rises first, a sample that
   reaches a sitting goal turns and sits down; :class:`ActivityTimeline`),
3. scores the futures unaided and, from every sample and step, aided (:func:`handoff_scores`,
   whose continuations obey the same room rule),
4. asks the planner for an intervention (x_I, y_I, t_I) on the robot's reach field,
5. commits: the robot keeps the intervention it is executing unless the new one improves the
   objective, evaluated on this replan's prediction, by ``commit_margin`` (a fraction of the
   current one's objective), or the current one has become infeasible,
6. plans the robot's motion to a new intervention with MathematicalProgram (facing the patient
   when it can).

Everything a replan changes lives in a :class:`ReplanState` (plain data; copy it to branch): the
observed positions, the intent posterior, the committed intervention and the robot plan that
executes it. :class:`Replanner` holds only what does not change (models, room, planner).
Times in a :class:`Replan` record are relative to the replan's clock (0 = now); times in the
state are absolute (the scenario's clock).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.special import logsumexp

from fallplan.errors import ConfigError, InfeasibleError
from fallplan.fallrisk import FallRiskModel, TabulatedFallRisk
from fallplan.memo import remembered
from fallplan.patient.config import GeneratorConfig
from fallplan.planning.handoff import handoff_scores
from fallplan.planning.objective import HandoffScores
from fallplan.planning.planners import Intervention
from fallplan.prediction import (
    CachedField,
    IntentEstimator,
    Prediction,
    TrajectorySampler,
)
from fallplan.prediction.free_space import FreeSpace
from fallplan.prediction.sampler import ActivityTimeline, AtStart
from fallplan.robot.reach import ConfigurationSpace, RobotReach
from fallplan.room.geometry import RoomGeometry
from fallplan.room.spec import Room

STAGES = ("intent", "sampling", "continuations", "reach", "planner", "robot_plan")
#: An observed position this close (m) to the start pose counts as "still at the start".
AT_START_TOLERANCE_M = 0.02
#: Predictions a shared store keeps (:meth:`Replanner._predict`): one scenario's replans (a walk of up to 32 s), about
#: 1 MB each with 100 samples.
PREDICTION_STORE = 64
#: One FreeSpace per room object (its clearance grid takes a tenth of a second to build).
_FREE_SPACES: dict[int, tuple[Room, FreeSpace]] = {}


def free_space_of(room: Room) -> FreeSpace:
    """The room's default :class:`FreeSpace`, built once per room object and reused."""
    cached = _FREE_SPACES.get(id(room))
    if cached is None or cached[0] is not room:
        cached = _FREE_SPACES[id(room)] = (room, FreeSpace(room))
    return cached[1]


@dataclass(frozen=True)
class ReplanConfig:
    """Prediction, intent and commitment settings of a replan (the paper's: 20 samples per goal over 20 steps).

    keep_tolerance_m : a new intervention this close to the current target keeps the robot's plan
    commit_margin : the current intervention is replaced only by one whose objective is lower by
        this fraction of the current one's; None replans toward every new choice (no commitment)
    """

    samples_per_goal: int = 20
    horizon: int = 20
    dt: float = 0.5
    goal_radius: float = 0.2
    forgetting: float = 0.1
    obs_cov: float = 0.01
    keep_tolerance_m: float = 0.25
    commit_margin: float | None = 0.05

    def __post_init__(self):
        if self.samples_per_goal < 1 or self.horizon < 1 or not self.dt > 0:
            raise ConfigError(f"replan: samples_per_goal and horizon must be >= 1 and dt > 0, got {self}")
        if not self.keep_tolerance_m >= 0:
            raise ConfigError(f"replan: keep_tolerance_m must be >= 0, got {self.keep_tolerance_m!r}")
        if self.commit_margin is not None and not self.commit_margin >= 0:
            raise ConfigError(f"replan: commit_margin must be >= 0 or null, got {self.commit_margin!r}")


@dataclass(frozen=True)
class Target:
    """The committed intervention: the walker at (x, y) by absolute time t (s)."""

    x: float
    y: float
    t: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


@dataclass
class ReplanState:
    """Everything that changes from replan to replan (plain data).

    observed : (n, 2) observed patient positions
    log_posterior : (G,) the intent's log posterior, in the estimator's goal order
    target : the committed intervention, or None
    plan, plan_t0 : the robot plan that executes it and the absolute time it started
    target_changes : how often the committed target moved to a new point (not the first choice)
    pending_intent_s : the time the intent updates took since the last replan
    """

    observed: np.ndarray
    log_posterior: np.ndarray
    target: Target | None = None
    plan: object | None = None
    plan_t0: float = 0.0
    target_changes: int = 0
    pending_intent_s: float = 0.0


@dataclass
class Replan:
    """What one replan saw and decided; ``latency_s`` has one entry per stage in ``STAGES``.

    ``proposed`` is the planner's choice; ``intervention`` the one the robot executes after the
    commitment rule (relative time), ``changed`` whether that is a new target.
    """

    probabilities: dict
    prediction: Prediction
    scores: HandoffScores
    intervention: Intervention | None
    robot_plan: object | None
    robot_plan_error: str | None
    latency_s: dict = field(default_factory=dict)
    robot_plan_kept: bool = False  # the current plan already serves the intervention
    proposed: Intervention | None = None
    changed: bool = False

    @property
    def total_latency_s(self) -> float:
        return float(sum(self.latency_s.values()))


class Replanner:
    """Intent, prediction, hand-off scores, planner and robot motion for one patient start.

    The methods are functions of a :class:`ReplanState`: they return a new state and never
    change the one they are given.

    Parameters
    ----------
    room : Room
    fields : dict with the "unaided" and "aided" :class:`CachedField`
    planner : a planner of :mod:`fallplan.planning.planners`
    start : the patient's start place (its goal set and priors come from the room)
    robot : RobotMotionPlanner, optional -- without it the replan stops at the intervention
    fall_model : FallRiskModel, optional (its baseline is tabulated for the replans)
    space : ConfigurationSpace, optional -- the reach lattice (shared with ``robot`` if given)
    free_space : FreeSpace, optional -- the room rule of the predicted samples and the aided
        continuations (default: the room's, :func:`free_space_of`)
    activities : ActivityTimeline or GeneratorConfig, optional -- the activities around the
        predicted walks; give the generator settings of the patients' data (a dataset's manifest)
        so that both timelines have one source (default: ``GeneratorConfig()``'s)
    goal_jitter : float, optional -- radius (m) around the goal where a predicted walk ends (the
        generator's ``jitter``; default: that of ``activities`` when it is a generator configuration, else 0)
    predictions : dict, optional -- a store that replanners built with the same arguments (all
        but the planner and the robot) share, so that each prediction is computed once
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
        free_space: FreeSpace | None = None,
        activities: ActivityTimeline | GeneratorConfig | dict | None = None,
        goal_jitter: float | None = None,
        predictions: dict | None = None,
    ):
        if start not in room.goal_sets:
            raise ConfigError(f"replan: start {start!r} is not a place with a goal set in {room.name}")
        missing = [mode for mode in ("unaided", "aided") if not isinstance(fields.get(mode), CachedField)]
        if missing:
            raise ConfigError(f"replan: no {' and '.join(missing)} motion model")
        self.room, self.planner, self.robot, self.start = room, planner, robot, start
        self.predictions = predictions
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
        self.free_space = free_space if free_space is not None else free_space_of(room)
        if activities is None:
            activities = GeneratorConfig()
        if not isinstance(activities, ActivityTimeline):
            if goal_jitter is None:
                values = activities if isinstance(activities, dict) else activities.to_dict()
                goal_jitter = float(values.get("jitter", 0.0))
            activities = ActivityTimeline.from_generator(activities, room)
        start_place = room.place(start)
        self.start_pose = None if start_place.start is None else start_place.start.pose
        self.sitting_start = bool(start_place.is_sitting_start)
        self.sampler = TrajectorySampler(
            fields["unaided"],
            self.goal_xy,
            cfg.samples_per_goal,
            cfg.horizon,
            cfg.dt,
            cfg.goal_radius,
            free_space=self.free_space,
            activities=activities,
            goal_jitter=goal_jitter or 0.0,
        )

    @property
    def goals(self) -> list[str]:
        return list(self.estimator.goals)

    def initial_state(self, log_posterior=None) -> ReplanState:
        """No observation yet; the intent at its prior (or at ``log_posterior``, normalised)."""
        if log_posterior is None:
            log_posterior = self.estimator.log_prior
        log_posterior = np.asarray(log_posterior, dtype=float)
        if log_posterior.shape != (len(self.goals),):
            raise ConfigError(f"replan: log_posterior needs one entry per goal {self.goals}")
        return ReplanState(np.empty((0, 2)), log_posterior - logsumexp(log_posterior))

    def probabilities(self, state: ReplanState) -> dict:
        return dict(zip(self.goals, np.exp(state.log_posterior - logsumexp(state.log_posterior)).tolist()))

    def observe(self, state: ReplanState, xy) -> ReplanState:
        """The state after one more observed position of the patient (the intent updated)."""
        xy = np.asarray(xy, dtype=float).reshape(-1)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise ConfigError(f"replan: the patient's observed position must be 2 finite numbers, got {xy.tolist()}")
        if not self.geometry.on_floor(xy[None])[0]:
            raise ConfigError(f"replan: the patient's observed position {xy.tolist()} is outside {self.room.name}")
        started = time.perf_counter()
        log_posterior = state.log_posterior
        if len(state.observed):
            self.estimator.log_posterior = state.log_posterior.copy()
            self.estimator.update_from_field(self.fields["unaided"], state.observed[-1], xy)
            log_posterior = self.estimator.log_posterior.copy()
        return replace(
            state,
            observed=np.vstack([state.observed, xy[None]]),
            log_posterior=log_posterior,
            pending_intent_s=state.pending_intent_s + time.perf_counter() - started,
        )

    def replan(
        self, state: ReplanState, robot_pose, seed=None, robot_velocity=(0.0, 0.0), now: float = 0.0
    ) -> tuple[ReplanState, Replan]:
        """Predict from the last observation, choose the intervention, commit, plan the robot's motion.

        Parameters
        ----------
        state : after at least one :meth:`observe`
        robot_pose : the robot base's pose (x, y, theta) now
        robot_velocity : (2,) the walker's velocity now, m/s
        now : the absolute time of this replan (s), the clock of ``state.target`` and ``state.plan_t0``

        Returns
        -------
        The new state and the record of this replan.
        """
        if not len(state.observed):
            raise ConfigError("replan: no observation of the patient yet")
        root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        sampling_seed, continuation_seed, planner_seed = root.spawn(3)
        latency = {"intent": state.pending_intent_s}
        probabilities = self.probabilities(state)

        prediction, scores, latency["sampling"], latency["continuations"] = self._predict(
            state, root, sampling_seed, continuation_seed, probabilities
        )

        started = time.perf_counter()
        reach = self.space.reach_from(robot_pose)
        latency["reach"] = time.perf_counter() - started

        started = time.perf_counter()
        proposed = self.planner.plan(scores, reach, self.geometry, seed=planner_seed)
        switch = self._switches(state, proposed, scores, reach, now)
        latency["planner"] = time.perf_counter() - started

        started = time.perf_counter()
        new_state = replace(state, pending_intent_s=0.0)
        robot_plan, error, kept, changed = None, None, False, False
        if switch and self.robot is not None:
            current = state.target
            kept = (
                current is not None
                and state.plan is not None
                and bool(
                    np.linalg.norm(current.xy - [proposed.x, proposed.y]) <= self.config.keep_tolerance_m
                    and state.plan_t0 + state.plan.arrival_time <= now + proposed.t + 1e-9
                )
            )
            if kept:
                new_state.target = replace(current, t=now + self._kept_time(current, proposed, scores, reach, now))
            else:
                robot_plan, error = self._plan_robot(reach, proposed, prediction, robot_velocity)
                if robot_plan is not None:
                    changed = current is not None
                    new_state.target = Target(proposed.x, proposed.y, now + proposed.t)
                    new_state.plan, new_state.plan_t0 = robot_plan, now
                    new_state.target_changes += int(changed)
        elif switch:  # no robot model: the decision alone
            changed = state.target is not None
            new_state.target = Target(proposed.x, proposed.y, now + proposed.t)
            new_state.target_changes += int(changed)
        latency["robot_plan"] = time.perf_counter() - started
        executed = self._executed(new_state.target, proposed, now)
        record = Replan(
            probabilities, prediction, scores, executed, robot_plan, error, latency, kept, proposed, changed
        )
        return new_state, record

    def _predict(self, state: ReplanState, root, sampling_seed, continuation_seed, probabilities):
        """The prediction and its hand-off scores, with the seconds each took.

        They depend on the observations and the seed alone, not on the planner or the robot: with
        a ``predictions`` store, replanners of one configuration (e.g. one scenario's methods)
        compute them once, and a reuse reports the seconds they took when computed.
        """
        if self.predictions is None:
            return self._compute_prediction(state, sampling_seed, continuation_seed, probabilities)
        key = (root.generate_state(4).tobytes(), state.observed.tobytes(), state.log_posterior.tobytes())
        return remembered(
            self.predictions,
            key,
            lambda: self._compute_prediction(state, sampling_seed, continuation_seed, probabilities),
            PREDICTION_STORE,
        )

    def _compute_prediction(self, state: ReplanState, sampling_seed, continuation_seed, probabilities):
        started = time.perf_counter()
        observed = state.observed
        prediction = self.sampler.sample(
            observed[-1],
            probabilities,
            seed=sampling_seed,
            heading=_heading(observed),
            previous_xy=observed[-2] if len(observed) > 1 else None,
            at_start=self.at_start(observed),
        )
        sampling_s = time.perf_counter() - started

        started = time.perf_counter()
        scores = handoff_scores(
            prediction,
            self.fall_model,
            self.fields["aided"],
            self.goal_xy,
            self.config.dt,
            seed=continuation_seed,
            goal_radius=self.config.goal_radius,
            free_space=self.free_space,
        )
        return prediction, scores, sampling_s, time.perf_counter() - started

    def at_start(self, observed: np.ndarray) -> AtStart | None:
        """The patient has not left the start place when every observation so far is at its start pose.

        ``elapsed`` counts the observations since the first (the trajectory's clock starts there).
        """
        if self.start_pose is None or not len(observed):
            return None
        if np.any(np.linalg.norm(observed - self.start_pose.xy, axis=1) > AT_START_TOLERANCE_M):
            return None
        elapsed = (len(observed) - 1) * self.config.dt
        return AtStart(float(self.start_pose.heading), self.sitting_start, elapsed)

    def _switches(self, state: ReplanState, proposed, scores, reach, now: float) -> bool:
        """Whether the robot turns to the planner's new choice (the commitment rule)."""
        if proposed is None:
            return False
        if state.target is None or (self.robot is not None and state.plan is None):
            return True
        margin = self.config.commit_margin
        if margin is None:
            return True
        current = np.array([[state.target.x, state.target.y, max(state.target.t - now, 0.0)]])
        value = float(self.planner.evaluate(scores, reach, self.geometry, current, committed=True)[0])
        if not np.isfinite(value):
            return True  # the current intervention has become infeasible
        return proposed.cost < value - margin * abs(value)

    def _kept_time(self, current: Target, proposed, scores, reach, now: float) -> float:
        """t_I (replan clock) of a kept target: the proposal's, or the current one when that is earlier and no worse.

        Where the patient is predicted to reach the walker only later, every t_I before that costs
        the same and the planner's is arbitrary among them; a later one would postpone the hand-off
        of a patient who walks faster than predicted (the hand-off waits for t_I).
        """
        earlier = max(current.t - now, 0.0)
        if earlier >= proposed.t:
            return proposed.t
        candidates = np.array([[proposed.x, proposed.y, proposed.t], [proposed.x, proposed.y, earlier]])
        cost = self.planner.evaluate(scores, reach, self.geometry, candidates, committed=True)
        return earlier if cost[1] <= cost[0] else proposed.t

    @staticmethod
    def _executed(target: Target | None, proposed, now: float):
        """The intervention the robot executes, in the replan's clock (the proposal's costs when it is the same)."""
        if target is None:
            return None
        if proposed is not None and np.allclose(
            [proposed.x, proposed.y, now + proposed.t], [target.x, target.y, target.t]
        ):
            return proposed
        return Intervention(target.x, target.y, target.t - now, float("nan"), float("nan"), 0)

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


def _heading(observed: np.ndarray) -> float | None:
    if len(observed) < 2:
        return None
    step = observed[-1] - observed[-2]
    return float(np.arctan2(step[1], step[0])) if np.linalg.norm(step) > 1e-3 else None
