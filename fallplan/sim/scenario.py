"""A closed-loop scenario: the robot watches a patient, replans every dt and brings the walker.

The true patient is never one of the predictor's samples: either walk ``patient`` of the start in
a separate patient set (an experiment's, :mod:`fallplan.sim.patients`), or a held-out test walk
of the start (its goal drawn from the start's prior). Every dt the robot observes the patient's
position, replans (:class:`Replanner`, with its commitment rule) and executes its
MathematicalProgram plan until the next observation. At each observation the hand-off rule
(:mod:`fallplan.planning.handoff_rule`, the same one the objective predicts with) decides
whether the patient takes the walker; from then on the patient follows a newly generated aided
walk from that pose to the same goal (the dataset's generator settings). A continuation that
fails to solve is reported (``failed_handoff``) and not counted as a hand-off; the patient then
goes on unaided. Fall scores are taken along the executed path with its activities and the
aided flag.

The loop is explicit, one dt at a time on plain data: :meth:`ClosedLoop.step` maps a
:class:`LoopState` to the next one (observe, replan, commit, move the robot, apply the hand-off
rule); :meth:`ScenarioRunner.run` is ``initial_state``, ``step`` until done, ``finish``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from fallplan import risk
from fallplan.errors import ConfigError, InfeasibleError
from fallplan.fallrisk import FallRiskModel
from fallplan.io import atomic_path, read_npz, read_yaml
from fallplan.memo import remembered
from fallplan.planning.cem import PRESETS
from fallplan.planning.handoff_rule import line_of_sight_for, takes_walker, walker_placed
from fallplan.planning.objective import ObjectiveConfig
from fallplan.planning.planners import METHODS, make_planner
from fallplan.robot.reach import pose_array, walker_position
from fallplan.sim.replan import STAGES, Replan, ReplanConfig, Replanner, ReplanState, free_space_of
from fallplan.trajectory import Trajectory

#: Arrays a saved scenario holds (what replays read).
SCENARIO_ARRAYS = ("t", "xy", "aided", "score", "goals", "replan_t", "intent", "robot_pose", "plan_walker")
#: Samples of each robot plan kept in the log (the walker's path), for replays.
PLAN_SAMPLES = 20
#: Aided walks after a hand-off kept per runner, by their inputs (:meth:`ScenarioRunner._continue_aided`).
CONTINUATION_CACHE = 32


@dataclass(frozen=True)
class ScenarioConfig:
    """One closed-loop run (the reference README's parameters by default).

    start, method, seed : the patient's start, the planner (``METHODS``), the scenario's seed
    robot_start : a name of the room's robot_starts; the first by default
    cem : a preset of :data:`fallplan.planning.cem.PRESETS` ("robust", or "paper": N = 100,
        elite 10 %, KL stop 0.2, nothing else)
    patient : index of the true patient among the start's walks in the runner's patient set;
        None draws a held-out test walk of the dataset with the seed
    objective : the objective's settings; its ``handoff`` rule is also what the execution applies
    replan : prediction, intent and commitment settings
    """

    start: str
    method: str
    seed: int = 0
    robot_start: str | None = None
    cem: str = "robust"
    patient: int | None = None
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    replan: ReplanConfig = field(default_factory=ReplanConfig)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ConfigError(f"scenario: unknown method {self.method!r}; choose one of {', '.join(METHODS)}")
        if self.cem not in PRESETS:
            raise ConfigError(f"scenario: cem must be one of {', '.join(PRESETS)}, got {self.cem!r}")
        if self.patient is not None and not (isinstance(self.patient, int) and self.patient >= 0):
            raise ConfigError(f"scenario: patient must be an index >= 0, got {self.patient!r}")

    @property
    def handoff(self):
        return self.objective.handoff

    @property
    def handoff_distance_m(self) -> float:
        """The hand-off reach, in planning and execution alike."""
        return self.objective.handoff.reach_m


@dataclass
class ScenarioResult:
    """The executed run: per-point arrays of the patient's path, per-replan logs, and a summary."""

    summary: dict
    arrays: dict

    def save(self, directory: str | Path) -> None:
        """``DIR/scenario.npz`` (arrays) and ``DIR/scenario.yaml`` (summary), each written atomically."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        with atomic_path(directory / "scenario.npz") as temporary, open(temporary, "wb") as handle:
            np.savez(handle, **self.arrays)
        with atomic_path(directory / "scenario.yaml") as temporary:
            temporary.write_text(yaml.safe_dump(self.summary, sort_keys=False))

    @staticmethod
    def load(directory: str | Path) -> ScenarioResult:
        directory = Path(directory)
        for name in ("scenario.yaml", "scenario.npz"):
            if not (directory / name).is_file():
                raise ConfigError(f"{directory}: not a scenario folder ({name} is missing)")
        summary = read_yaml(directory / "scenario.yaml", "the scenario summary")
        arrays = read_npz(directory / "scenario.npz", "the scenario arrays")
        missing = [key for key in SCENARIO_ARRAYS if key not in arrays]
        if missing:
            raise ConfigError(f"{directory / 'scenario.npz'}: not a scenario's arrays (missing {missing})")
        return ScenarioResult(summary, arrays)


def choose_patient(dataset, room, start: str, rng: np.random.Generator) -> Trajectory:
    """A held-out unaided walk of ``start``, its goal drawn from the start's prior."""
    priors = room.goals_of(start)
    goals = [g for g in priors if dataset.select(split="test", aided=False, start=start, goal=g)]
    if not goals:
        raise ConfigError(f"scenario: the dataset has no held-out walks from {start!r}")
    p = np.array([priors[g] for g in goals])
    goal = goals[rng.choice(len(goals), p=p / p.sum())]
    walks = dataset.select(split="test", aided=False, start=start, goal=goal)
    return dataset.trajectory(walks[rng.integers(len(walks))])


def patient_walk(patients, start: str, index: int) -> Trajectory:
    """Walk ``index`` of ``start`` in a patient set, counting the start's unaided walks in task order."""
    walks = patients.select(aided=False, start=start)
    if index >= len(walks):
        raise ConfigError(f"scenario: the patient set has {len(walks)} walks from {start!r}, not walk {index}")
    return patients.trajectory(walks[index])


@dataclass
class LoopState:
    """The closed loop between two observations (plain data).

    step : index of the next observation (time ``step * dt``)
    robot_pose : the robot base's pose (x, y, theta) at that time
    replan : the replanner's state (intent, committed target, robot plan)
    handoff : the observation at which the patient took the walker, or None
    done : the loop has ended (hand-off, or the walk's end)
    """

    step: int
    robot_pose: np.ndarray
    replan: ReplanState
    handoff: int | None = None
    done: bool = False


@dataclass
class StepRecord:
    """What one step observed and decided (for the log)."""

    t: float
    probabilities: np.ndarray
    robot_pose: np.ndarray
    replan: Replan | None
    plan: object | None
    plan_t0: float
    target_changes: int


def patient_takes_walker(rule, sight, replan_state: ReplanState, patient_xy, now: float) -> bool:
    """The execution's hand-off test: does the patient at ``patient_xy`` take the walker at time ``now``?

    The walker is where the robot's current plan has it; it is placed once the plan has arrived
    and the walker is still (:func:`walker_placed`); the committed target's t_I is the time rule's.
    """
    plan = replan_state.plan
    if plan is None:
        return False
    time_in_plan = now - replan_state.plan_t0
    speed = float(np.linalg.norm(plan.walker_velocity_at(time_in_plan)))
    placed = walker_placed(rule, time_in_plan, plan.arrival_time, speed)
    target_time = replan_state.target.t if replan_state.target is not None else np.inf
    return takes_walker(rule, sight, patient_xy, plan.walker_at(time_in_plan), now, placed, target_time)


class ClosedLoop:
    """One scenario's closed loop, advanced one dt at a time (see the module's docstring)."""

    def __init__(self, runner: ScenarioRunner, config: ScenarioConfig):
        room = runner.room
        if config.start not in room.goal_sets:
            raise ConfigError(
                f"scenario: unknown start {config.start!r}; starts with goals: {', '.join(room.goal_sets)}"
            )
        self.runner, self.config = runner, config
        patient_seed, planner_seed, self.aided_seed = np.random.SeedSequence(config.seed).spawn(3)
        if config.patient is None:
            self.patient = choose_patient(runner.dataset, room, config.start, np.random.default_rng(patient_seed))
        else:
            if runner.patients is None or config.start not in runner.patients:
                raise ConfigError(f"scenario: a patient index needs a runner with a patient set for {config.start!r}")
            self.patient = patient_walk(runner.patients[config.start], config.start, config.patient)
        self.replanner = Replanner(
            room,
            runner.fields,
            make_planner(config.method, config.objective, cem=PRESETS[config.cem]),
            config.start,
            robot=runner.robot,
            fall_model=runner.planning_fall_model,
            space=runner.robot.space,
            config=config.replan,
            free_space=runner.free_space,
            activities=runner.generator.config,
            predictions=runner.predictions_for(config),
        )
        self.replan_seeds = planner_seed.spawn(len(self.patient.t))
        self.dt = config.replan.dt
        self.rule = config.handoff
        self.sight = line_of_sight_for(room) if self.rule.line_of_sight else None

    def initial_state(self) -> LoopState:
        pose = pose_array(self.runner.robot_start(self.config.robot_start))
        return LoopState(0, pose, self.replanner.initial_state())

    def step(self, state: LoopState) -> tuple[LoopState, StepRecord]:
        """Observe, replan (with commitment), move the robot for dt and apply the hand-off rule."""
        if state.done:
            raise ConfigError("scenario: the loop has ended; no further step")
        i, patient, dt = state.step, self.patient, self.dt
        t = i * dt
        replan_state = self.replanner.observe(state.replan, patient.xy[i])
        record = None
        if self.config.method != "none":
            plan = replan_state.plan
            velocity = plan.walker_velocity_at(t - replan_state.plan_t0) if plan is not None else np.zeros(2)
            replan_state, record = self.replanner.replan(
                replan_state, state.robot_pose, seed=self.replan_seeds[i], robot_velocity=velocity, now=t
            )
        probabilities = np.exp(replan_state.log_posterior)
        log = StepRecord(
            t,
            probabilities / probabilities.sum(),
            np.asarray(state.robot_pose, dtype=float),
            record,
            replan_state.plan,
            replan_state.plan_t0,
            replan_state.target_changes,
        )
        if i + 1 == len(patient.t):
            return LoopState(i + 1, state.robot_pose, replan_state, None, True), log
        pose, handoff, plan = state.robot_pose, None, replan_state.plan
        if plan is not None:
            pose = plan.base_at(t + dt - replan_state.plan_t0)
            if patient_takes_walker(self.rule, self.sight, replan_state, patient.xy[i + 1], t + dt):
                handoff = i + 1
        return LoopState(i + 1, pose, replan_state, handoff, handoff is not None), log

    def finish(self, state: LoopState, records: list[StepRecord]) -> ScenarioResult:
        """The executed path (with the aided continuation), its scores and the logs."""
        runner, patient = self.runner, self.patient
        log = _Log(len(self.replanner.goals))
        for record in records:
            log.add(record)
        executed, failure = runner.executed_path(patient, state.handoff, self.aided_seed)
        scores = runner.fall_model.score_points(
            executed["xy"], executed["aided"], executed["activity"], executed["turn_rate"]
        )
        arrays = {**executed, "score": scores, **log.arrays(), "goals": np.array(self.replanner.goals)}
        summary = runner.summary(self.config, patient, state, failure, scores, log, self.dt)
        return ScenarioResult(summary, arrays)


class ScenarioRunner:
    """Runs scenarios in one room with one set of models; holds the Drake objects it needs.

    Parameters
    ----------
    room, dataset : the room and the dataset whose test split supplies the true patients
    fields : {"unaided", "aided"} CachedField of the trained models
    robot : RobotMotionPlanner (its reach lattice is shared)
    generator : PatientMotionGenerator for the aided continuation after the hand-off (built
        with the dataset's generator settings, :func:`fallplan.sim.experiment.make_runner`)
    patients : optional patient set, {start: Dataset}, that ``ScenarioConfig.patient`` indexes
    """

    def __init__(self, room, dataset, fields, robot, generator, fall_model: FallRiskModel | None = None, patients=None):
        self.room, self.dataset, self.fields = room, dataset, fields
        self.robot, self.generator, self.patients = robot, generator, patients
        self.fall_model = fall_model or FallRiskModel(room)
        self.planning_fall_model = self.fall_model.tabulated()
        self.free_space = free_space_of(room)  # the room rule of every scenario's predictions
        self._continuations: dict = {}  # see _continue_aided
        self._predictions: dict = {}  # see predictions_for

    def robot_start(self, name: str | None):
        if not self.room.robot_starts:
            raise ConfigError(f"scenario: {self.room.name} has no robot_starts")
        if name is None:
            return self.room.robot_starts[0].robot
        for start in self.room.robot_starts:
            if start.name == name:
                return start.robot
        raise ConfigError(
            f"scenario: unknown robot start {name!r}; the room has {[s.name for s in self.room.robot_starts]}"
        )

    def predictions_for(self, config: ScenarioConfig) -> dict:
        """The prediction store of the replanners of this start and replan configuration.

        A scenario's methods observe the same patient with the same seeds, so their replans
        predict the same futures; each is computed once (:meth:`Replanner._predict`).
        """
        return self._predictions.setdefault((config.start, config.replan), {})

    def closed_loop(self, config: ScenarioConfig) -> ClosedLoop:
        return ClosedLoop(self, config)

    def run(self, config: ScenarioConfig) -> ScenarioResult:
        loop = self.closed_loop(config)
        state, records = loop.initial_state(), []
        while not state.done:
            state, record = loop.step(state)
            records.append(record)
        return loop.finish(state, records)

    def executed_path(self, patient: Trajectory, handoff: int | None, seed):
        """The patient's path: the walk, then from the hand-off an aided walk to the same goal.

        Returns the arrays and, when the aided walk failed to solve, the reason (the patient then
        goes on unaided).
        """
        n = len(patient.t) if handoff is None else handoff
        keys = ("t", "xy", "activity", "turn_rate")
        parts = {**{k: getattr(patient, k)[:n] for k in keys}, "aided": np.zeros(n, dtype=bool)}
        if handoff is None:
            return parts, None
        heading = float(patient.heading[handoff])
        velocity = patient.speed[handoff] * np.array([np.cos(heading), np.sin(heading)])
        aided, failure = self._continue_aided(
            patient.xy[handoff], velocity, heading, patient.goal, seed, patient.t[handoff]
        )
        if aided is None:
            tail = {**{k: getattr(patient, k)[n:] for k in keys}, "aided": np.zeros(len(patient.t) - n, dtype=bool)}
            return {k: np.concatenate([parts[k], tail[k]]) for k in parts}, failure
        tail = {**{k: getattr(aided, k) for k in keys}, "aided": np.ones(len(aided.t), dtype=bool)}
        return {k: np.concatenate([parts[k], tail[k]]) for k in parts}, None

    def _continue_aided(
        self, xy, velocity, heading: float, goal: str, seed, t0
    ) -> tuple[Trajectory | None, str | None]:
        """The generator's aided walk from the hand-off (or None and why it failed), solved once per input.

        The methods of one scenario share its patient and seed, so two that hand off at the same
        observation ask for the same walk; the solve is deterministic, and the answer is reused
        (the last ``CONTINUATION_CACHE`` inputs are kept).
        """
        seed = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        xy, velocity = np.asarray(xy, dtype=float), np.asarray(velocity, dtype=float)
        key = (xy.tobytes(), velocity.tobytes(), float(heading), goal, seed.generate_state(4).tobytes(), float(t0))

        def solve():
            try:
                return self.generator.continue_aided(xy, velocity, heading, goal, seed=seed, t0=float(t0)), None
            except InfeasibleError as failure:
                return None, str(failure)

        return remembered(self._continuations, key, solve, CONTINUATION_CACHE)

    def summary(self, config, patient, state: LoopState, failure, scores, log, dt) -> dict:
        latency = log.latency_ms()
        robot_path = walker_position(log.robot_pose)
        handoff = state.handoff
        event = None if handoff is None else {"time_s": float(handoff * dt), "xy": patient.xy[handoff].tolist()}
        return {
            "room": self.room.name,
            "room_sha256": self.room.sha256,
            "config": _plain(asdict(config)),
            "patient": {
                "start": patient.start,
                "goal": patient.goal,
                "duration_s": float(patient.t[-1] - patient.t[0]),
                "task": patient.metadata.get("task"),
            },
            "handoff": event if failure is None else None,
            "failed_handoff": None if failure is None else {**event, "reason": failure},
            "scores": {
                "points": len(scores),
                "mean": float(np.mean(scores)),
                "cvar_30": float(risk.cvar(scores, 0.3)),
                "max": float(np.max(scores)),
            },
            "target_changes": int(state.replan.target_changes),
            "proposal_moves": log.proposal_moves(config.replan.keep_tolerance_m),
            "robot_path_length_m": float(np.sum(np.linalg.norm(np.diff(robot_path, axis=0), axis=1))),
            "replans": len(log.t),
            "latency_ms": latency,
        }


class _Log:
    """Per-replan records, padded to fixed shapes."""

    def __init__(self, n_goals: int):
        self.n_goals = n_goals
        self.t, self.intent, self.robot_pose_rows, self.intervention, self.proposed = [], [], [], [], []
        self.latency, self.plan_walker, self.predicted, self.weights, self.robot_plan_failed = [], [], [], [], []
        self.target_changes = []

    def add(self, step: StepRecord):
        t, record, plan, plan_t0 = step.t, step.replan, step.plan, step.plan_t0
        self.t.append(t)
        self.intent.append(step.probabilities)
        self.robot_pose_rows.append(np.asarray(step.robot_pose, dtype=float))
        self.target_changes.append(step.target_changes)
        for rows, chosen in (
            (self.intervention, None if record is None else record.intervention),
            (self.proposed, None if record is None else record.proposed),
        ):
            rows.append(
                np.full(4, np.nan) if chosen is None else np.array([chosen.x, chosen.y, t + chosen.t, chosen.cost])
            )
        self.latency.append([np.nan if record is None else 1000 * record.latency_s[s] for s in STAGES])
        self.robot_plan_failed.append(record is not None and record.robot_plan_error is not None)
        if plan is None:
            self.plan_walker.append(np.full((PLAN_SAMPLES, 2), np.nan))
        else:
            times = np.linspace(t - plan_t0, max(plan.arrival_time, t - plan_t0), PLAN_SAMPLES)
            self.plan_walker.append(np.array([plan.walker_at(s) for s in times]))
        if record is None:
            self.predicted.append(None)
            self.weights.append(None)
        else:
            self.predicted.append(record.prediction.positions.astype(np.float32))
            self.weights.append(record.prediction.weights)

    def proposal_moves(self, tolerance_m: float) -> int:
        """How often the planner's proposal moved farther than ``tolerance_m`` from its previous one."""
        proposed = np.array(self.proposed).reshape(-1, 4)[:, :2]
        proposed = proposed[np.all(np.isfinite(proposed), axis=1)]
        return int(np.sum(np.linalg.norm(np.diff(proposed, axis=0), axis=1) > tolerance_m))

    @property
    def robot_pose(self) -> np.ndarray:
        return np.array(self.robot_pose_rows)

    def latency_ms(self) -> dict:
        table = np.array(self.latency)
        if np.all(np.isnan(table)):
            return {}
        total = np.nansum(table, axis=1)
        out = {
            s: {"p50": float(np.nanpercentile(table[:, k], 50)), "p95": float(np.nanpercentile(table[:, k], 95))}
            for k, s in enumerate(STAGES)
        }
        out["total"] = {"p50": float(np.percentile(total, 50)), "p95": float(np.percentile(total, 95))}
        return out

    def arrays(self) -> dict:
        n = len(self.t)
        samples = max([p.shape[0] for p in self.predicted if p is not None], default=0)
        steps = max([p.shape[1] for p in self.predicted if p is not None], default=0)
        predicted = np.full((n, samples, steps, 2), np.nan, dtype=np.float32)
        weights = np.zeros((n, samples))
        for r, (p, w) in enumerate(zip(self.predicted, self.weights)):
            if p is not None:
                predicted[r, : p.shape[0]] = p
                weights[r, : len(w)] = w
        return {
            "replan_t": np.array(self.t),
            "intent": np.array(self.intent).reshape(n, self.n_goals),
            "robot_pose": self.robot_pose.reshape(n, 3),
            "intervention": np.array(self.intervention).reshape(n, 4),
            "proposed": np.array(self.proposed).reshape(n, 4),
            "target_changes": np.array(self.target_changes, dtype=np.int64),
            "latency_ms": np.array(self.latency).reshape(n, len(STAGES)),
            "plan_walker": np.array(self.plan_walker),
            "predicted": predicted,
            "predicted_weight": weights,
            "robot_plan_failed": np.array(self.robot_plan_failed),
        }


def _plain(value):
    """A dataclass dict with numpy scalars turned into Python ones, for YAML."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
