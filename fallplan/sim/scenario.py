"""A closed-loop scenario: the robot watches a patient, replans every dt and brings the walker.

The true patient is a held-out test walk of the chosen start (its goal drawn from the start's
prior), never one of the predictor's samples. Every dt the robot observes the patient's
position, replans (:class:`Replanner`) and executes its MathematicalProgram plan until the next
observation. When the placed walker (the robot has arrived, or holds it still) is within
``handoff_distance_m`` of the patient at any moment between two observations, the patient takes it at
the next one and from then on follows a newly generated aided trajectory from that pose to the same goal.
Fall scores are taken along the executed path with its activities and the aided flag.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from fallplan import risk
from fallplan.errors import ConfigError, InfeasibleError
from fallplan.fallrisk import FallRiskModel
from fallplan.io import atomic_path
from fallplan.planning import PAPER, ROBUST
from fallplan.planning.objective import ObjectiveConfig
from fallplan.planning.planners import METHODS, make_planner
from fallplan.robot.reach import pose_array, walker_position
from fallplan.sim.replan import STAGES, ReplanConfig, Replanner
from fallplan.trajectory import Trajectory

#: A walker moving slower than this (m/s) counts as placed: the patient can take it.
PLACED_SPEED_M_S = 0.1
#: Samples of each robot plan kept in the log (the walker's path), for replays.
PLAN_SAMPLES = 20


@dataclass(frozen=True)
class ScenarioConfig:
    """One closed-loop run (the reference README's parameters by default).

    cem : "robust" (restarts, our default) or "paper" (N = 100, elite 10 %, KL stop 0.2)
    """

    start: str
    method: str
    seed: int = 0
    robot_start: str | None = None  # a name of the room's robot_starts; the first by default
    handoff_distance_m: float = float(np.sqrt(0.2))
    cem: str = "robust"
    replan_tolerance_m: float = 0.25  # keep the current robot plan when the new target is this close
    planning_reach_m: float | None = None  # the objective's hand-off reach (default: the authors' sqrt(0.4) m)
    replan: ReplanConfig = field(default_factory=ReplanConfig)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ConfigError(f"scenario: unknown method {self.method!r}; choose one of {', '.join(METHODS)}")
        if self.cem not in ("robust", "paper"):
            raise ConfigError(f"scenario: cem must be 'robust' or 'paper', got {self.cem!r}")
        if self.planning_reach_m is not None and not self.planning_reach_m > 0:
            raise ConfigError(f"scenario: planning_reach_m must be > 0, got {self.planning_reach_m!r}")
        if not self.handoff_distance_m > 0:
            raise ConfigError(f"scenario: handoff_distance_m must be > 0, got {self.handoff_distance_m!r}")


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
        summary = yaml.safe_load((directory / "scenario.yaml").read_text())
        with np.load(directory / "scenario.npz", allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        return ScenarioResult(summary, arrays)


def _takes_walker(
    plan, start_s: float, dt: float, patient_from, patient_to, distance_m: float, substeps: int = 10
) -> bool:
    """Whether, during the next dt, the patient comes within ``distance_m`` of the placed walker.

    The walker is placed when the robot has arrived or holds it (nearly) still, at most
    ``PLACED_SPEED_M_S``; the patient moves linearly between observations.
    """
    for f in np.arange(1, substeps + 1) / substeps:
        time_in_plan = start_s + f * dt
        moving = np.linalg.norm(plan.walker_velocity_at(time_in_plan)) > PLACED_SPEED_M_S
        if time_in_plan < plan.arrival_time - 1e-9 and moving:
            continue
        patient = (1 - f) * np.asarray(patient_from) + f * np.asarray(patient_to)
        if np.linalg.norm(plan.walker_at(time_in_plan) - patient) <= distance_m:
            return True
    return False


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


class ScenarioRunner:
    """Runs scenarios in one room with one set of models; holds the Drake objects it needs.

    Parameters
    ----------
    room, dataset : the room and the dataset whose test split supplies the true patients
    fields : {"unaided", "aided"} CachedField of the trained models
    robot : RobotMotionPlanner (its reach lattice is shared)
    generator : PatientMotionGenerator for the aided continuation after the hand-off
    """

    def __init__(self, room, dataset, fields, robot, generator, fall_model: FallRiskModel | None = None):
        self.room, self.dataset, self.fields = room, dataset, fields
        self.robot, self.generator = robot, generator
        self.fall_model = fall_model or FallRiskModel(room)
        self.planning_fall_model = self.fall_model.tabulated()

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

    def run(self, config: ScenarioConfig) -> ScenarioResult:
        room = self.room
        if config.start not in room.goal_sets:
            raise ConfigError(
                f"scenario: unknown start {config.start!r}; starts with goals: {', '.join(room.goal_sets)}"
            )
        patient_seed, planner_seed, aided_seed = np.random.SeedSequence(config.seed).spawn(3)
        patient = choose_patient(self.dataset, room, config.start, np.random.default_rng(patient_seed))
        cem = ROBUST if config.cem == "robust" else PAPER
        objective = (
            ObjectiveConfig() if config.planning_reach_m is None else ObjectiveConfig(reach_m=config.planning_reach_m)
        )
        replanner = Replanner(
            room,
            self.fields,
            make_planner(config.method, objective, cem=cem),
            config.start,
            robot=self.robot,
            fall_model=self.planning_fall_model,
            space=self.robot.space,
            config=config.replan,
        )
        replanner.keep_tolerance_m = config.replan_tolerance_m
        replan_seeds = planner_seed.spawn(len(patient.t))
        dt = config.replan.dt
        log = _Log(len(replanner.estimator.goals))
        robot_pose = pose_array(self.robot_start(config.robot_start))
        plan, plan_t0 = None, 0.0
        handoff = None
        for i in range(len(patient.t)):
            t = i * dt
            replanner.observe(patient.xy[i])
            record = None
            if config.method != "none":
                velocity = plan.walker_velocity_at(t - plan_t0) if plan is not None else np.zeros(2)
                keep = self._remaining(plan, plan_t0, t)
                record = replanner.replan(robot_pose, seed=replan_seeds[i], robot_velocity=velocity, keep=keep)
                if record.robot_plan is not None:
                    plan, plan_t0 = record.robot_plan, t
            log.add(t, replanner.estimator.probabilities, robot_pose, record, plan, plan_t0)
            if i + 1 == len(patient.t):
                break
            if plan is not None:
                robot_pose = plan.base_at(t + dt - plan_t0)
                if _takes_walker(plan, t - plan_t0, dt, patient.xy[i], patient.xy[i + 1], config.handoff_distance_m):
                    handoff = i + 1
                    break
        executed, handoff_error = self._executed_path(patient, handoff, aided_seed)
        scores = self.fall_model.score_points(
            executed["xy"], executed["aided"], executed["activity"], executed["turn_rate"]
        )
        arrays = {**executed, "score": scores, **log.arrays(), "goals": np.array(replanner.estimator.goals)}
        summary = self._summary(config, patient, handoff, handoff_error, scores, executed, log, dt)
        return ScenarioResult(summary, arrays)

    @staticmethod
    def _remaining(plan, plan_t0: float, t: float):
        """The current plan's target and remaining arrival time (s from now), or None."""
        if plan is None:
            return None
        return plan.walker[-1], max(plan.arrival_time - (t - plan_t0), 0.0)

    def _executed_path(self, patient: Trajectory, handoff: int | None, seed):
        """The patient's path: the held-out walk, then from the hand-off an aided walk to the same goal."""
        n = len(patient.t) if handoff is None else handoff
        parts = {
            "t": patient.t[:n],
            "xy": patient.xy[:n],
            "activity": patient.activity[:n],
            "turn_rate": patient.turn_rate[:n],
            "aided": np.zeros(n, dtype=bool),
        }
        error = None
        if handoff is not None:
            heading = float(patient.heading[handoff])
            velocity = patient.speed[handoff] * np.array([np.cos(heading), np.sin(heading)])
            try:
                aided = self.generator.continue_aided(
                    patient.xy[handoff], velocity, heading, patient.goal, seed=seed, t0=float(patient.t[handoff])
                )
                tail = {
                    "t": aided.t,
                    "xy": aided.xy,
                    "activity": aided.activity,
                    "turn_rate": aided.turn_rate,
                    "aided": np.ones(len(aided.t), dtype=bool),
                }
            except InfeasibleError as failure:  # the walk goes on unaided; the log says why
                error = str(failure)
                tail = {
                    "t": patient.t[n:],
                    "xy": patient.xy[n:],
                    "activity": patient.activity[n:],
                    "turn_rate": patient.turn_rate[n:],
                    "aided": np.zeros(len(patient.t) - n, dtype=bool),
                }
            parts = {k: np.concatenate([parts[k], tail[k]]) for k in parts}
        return parts, error

    def _summary(self, config, patient, handoff, handoff_error, scores, executed, log, dt) -> dict:
        latency = log.latency_ms()
        robot_path = walker_position(log.robot_pose)
        return {
            "room": self.room.name,
            "room_sha256": self.room.sha256,
            "config": _plain(asdict(config)),
            "patient": {
                "start": patient.start,
                "goal": patient.goal,
                "duration_s": float(patient.t[-1] - patient.t[0]),
            },
            "handoff": None
            if handoff is None
            else {
                "time_s": float(handoff * dt),
                "xy": patient.xy[handoff].tolist(),
                "aided_walk_failed": handoff_error,
            },
            "scores": {
                "points": len(scores),
                "mean": float(np.mean(scores)),
                "cvar_30": float(risk.cvar(scores, 0.3)),
                "max": float(np.max(scores)),
            },
            "robot_path_length_m": float(np.sum(np.linalg.norm(np.diff(robot_path, axis=0), axis=1))),
            "replans": len(log.t),
            "latency_ms": latency,
        }


class _Log:
    """Per-replan records, padded to fixed shapes."""

    def __init__(self, n_goals: int):
        self.n_goals = n_goals
        self.t, self.intent, self.robot_pose_rows, self.intervention = [], [], [], []
        self.latency, self.plan_walker, self.predicted, self.weights, self.robot_plan_failed = [], [], [], [], []

    def add(self, t, probabilities, robot_pose, record, plan, plan_t0):
        self.t.append(t)
        self.intent.append(probabilities)
        self.robot_pose_rows.append(np.asarray(robot_pose, dtype=float))
        if record is None or record.intervention is None:
            self.intervention.append(np.full(4, np.nan))
        else:
            i = record.intervention
            self.intervention.append(np.array([i.x, i.y, t + i.t, i.cost]))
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
