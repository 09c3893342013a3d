"""fallplan's closed loop as Drake systems: the patient, the risk-aware planner and the robot in a Diagram.

The systems are adapters around the core: each keeps its state in the Context (abstract state,
updated by a periodic unrestricted event every dt) and calls the same functions as the plain loop
in :mod:`fallplan.sim.scenario`, which stays the reference the Diagram reproduces exactly.

``PatientSystem``
    input ``walker_motion`` (the walker's pose over time, as the robot executes it, and the
    intervention time it is handed over at);
    outputs ``position`` (2), ``heading`` (1), ``activity`` (1), ``aided`` (1), ``handoff`` (1)
    and ``state`` (a :class:`PatientSample`). State: the path being followed and the hand-off step.
``FallRiskMonitor``
    inputs ``patient_state`` and ``aided``; output ``fall_score`` (1), from the FallRiskModel.
``RiskAwarePlanner``
    inputs ``patient_position`` (2), ``robot_pose`` (3, x y theta) and ``handoff`` (1: the
    patient has taken the walker; the planner then stops);
    outputs ``robot_plan`` (a :class:`PlanSegment`, or None before the first plan),
    ``intervention`` (4: x, y, t_I in simulation time, cost; NaN when none), ``intent`` (one per
    goal) and ``decision`` (a :class:`Decision`, what the planner saw and chose).
``RobotPlanFollower``
    input ``robot_plan``; outputs ``base_pose`` (3), ``positions`` (the plant's generalized
    positions, into ``MultibodyPositionToGeometryPose``) and ``walker_motion``.

The robot is kinematic: the follower puts the plan's base poses on the plant's planar joints and
SceneGraph (and any visualizer) sees the robot and the walker it holds move. The plan is what the
loop executes exactly; a PID on a continuous plant would track it with an error, so neither the
hand-off nor the planner's next start would match the reference, at the cost of integrating
dynamics nobody asked about. A user with a real base controller replaces the follower: the
planner only needs the measured ``robot_pose``.

At an observation the loop first applies the hand-off rule (to the plan made at the step before)
and only then replans. Drake's updates at one time are simultaneous and cannot chain the two, so
the patient applies the rule in a cache entry that its outputs read (the planner sees ``handoff``
at the hand-off step and does not replan, as the loop does) and its periodic update latches it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem, ValueProducer
from pydrake.systems.primitives import LogVectorOutput
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.trajectories import PiecewisePolynomial

from fallplan.errors import ConfigError
from fallplan.robot.reach import pose_array
from fallplan.room.scene import populate_plant
from fallplan.sim.replan import Replanner, ReplanState, Target
from fallplan.sim.scenario import (
    ClosedLoop,
    LoopState,
    ScenarioConfig,
    ScenarioResult,
    ScenarioRunner,
    StepRecord,
    _Log,
    patient_takes_walker,
)
from fallplan.trajectory import Trajectory

_TIME_EPS = 1e-9


def _step_at(t: float, dt: float) -> int:
    return int(np.floor(t / dt + _TIME_EPS))


def _fresh(seed: np.random.SeedSequence) -> np.random.SeedSequence:
    """A copy of ``seed`` that has spawned nothing yet (spawning mutates a SeedSequence; a rerun must not see it)."""
    return np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key, pool_size=seed.pool_size)


@dataclass(frozen=True)
class PlanSegment:
    """A robot plan, the simulation time (s) at which it starts and the committed intervention it serves."""

    plan: object  # RobotPlan
    t0: float
    target: Target | None = None

    def as_replan_state(self) -> ReplanState:
        """The part of a replanner's state the hand-off rule reads: the plan, its start and the target."""
        return ReplanState(np.empty((0, 2)), np.empty(0), target=self.target, plan=self.plan, plan_t0=self.t0)

    def base_at(self, t: float) -> np.ndarray:
        return self.plan.base_at(t - self.t0)

    def walker_at(self, t: float) -> np.ndarray:
        return self.plan.walker_at(t - self.t0)

    def base_trajectory(self) -> PiecewisePolynomial:
        """The base poses (x, y, theta) over simulation time, linear between knots (for a TrajectorySource)."""
        return PiecewisePolynomial.FirstOrderHold(self.t0 + self.plan.times, self.plan.base.T)


@dataclass(frozen=True)
class PatientSample:
    """The patient at one time: position, heading, turn rate, activity code, aided flag."""

    t: float
    xy: np.ndarray
    heading: float
    turn_rate: float
    activity: int
    aided: bool


@dataclass(frozen=True)
class PatientState:
    """The path the patient follows (arrays per dt sample), the hand-off step and the last step applied.

    ``handoff_error`` says why the aided walk could not be made (the patient then walks on unaided).
    """

    path: dict
    handoff: int | None = None
    handoff_error: str | None = None
    last_step: int = -1

    @property
    def samples(self) -> int:
        return len(self.path["t"])

    def sample(self, t: float, dt: float) -> PatientSample:
        """The patient at time t: a path sample at a step time, positions interpolated in between."""
        k = min(_step_at(t, dt), self.samples - 1)
        fraction = min(max(t / dt - k, 0.0), 1.0)
        xy = self.path["xy"][k]
        if fraction > _TIME_EPS and k + 1 < self.samples:
            xy = (1 - fraction) * xy + fraction * self.path["xy"][k + 1]
        p = self.path
        return PatientSample(
            float(t),
            np.array(xy, dtype=float),
            float(p["heading"][k]),
            float(p["turn_rate"][k]),
            int(p["activity"][k]),
            bool(p["aided"][k]),
        )


def _walk_path(walk: Trajectory) -> dict:
    keys = ("t", "xy", "heading", "activity", "turn_rate")
    return {**{k: getattr(walk, k) for k in keys}, "aided": np.zeros(len(walk.t), dtype=bool)}


def _travel_heading(xy: np.ndarray, initial: float) -> np.ndarray:
    """Direction of travel at each sample of a path (the previous one held while standing)."""
    heading = np.empty(len(xy))
    current = initial
    for k in range(len(xy)):
        step = xy[min(k + 1, len(xy) - 1)] - xy[k]
        if np.linalg.norm(step) > 1e-6:
            current = float(np.arctan2(step[1], step[0]))
        heading[k] = current
    return heading


class PatientSystem(LeafSystem):
    """The true patient: its walk until it takes the walker, then an aided walk to the same goal.

    Parameters
    ----------
    scenario : the loop's :class:`fallplan.sim.scenario.ClosedLoop` of the scenario (its patient,
        hand-off rule, line of sight, dt and seeds; its runner makes the aided walk)
    """

    def __init__(self, scenario: ClosedLoop):
        super().__init__()
        self.scenario, self.walk, self.dt = scenario, scenario.patient, scenario.dt
        dt = self.dt
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(self.initial_state()))
        self._walker = self.DeclareAbstractInputPort("walker_motion", AbstractValue.Make(None))
        self._now = self.DeclareCacheEntry(
            "the patient with the hand-off rule applied up to now",
            ValueProducer(allocate=lambda: AbstractValue.Make(self.initial_state()), calc=self._CalcNow),
            {self.time_ticket(), self.abstract_state_ticket(self._state_index), self._walker.ticket()},
        )
        self.DeclareVectorOutputPort("position", 2, lambda c, o: o.SetFromVector(self._sample(c).xy))
        self.DeclareVectorOutputPort("heading", 1, lambda c, o: o.SetAtIndex(0, self._sample(c).heading))
        self.DeclareVectorOutputPort("activity", 1, lambda c, o: o.SetAtIndex(0, self._sample(c).activity))
        self.DeclareVectorOutputPort("aided", 1, lambda c, o: o.SetAtIndex(0, float(self._sample(c).aided)))
        self.DeclareVectorOutputPort(
            "handoff", 1, lambda c, o: o.SetAtIndex(0, float(self._now_state(c).handoff is not None))
        )
        self.DeclareAbstractOutputPort(
            "state", lambda: AbstractValue.Make(self.initial_state().sample(0.0, dt)), self._CalcSample
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(dt, 0.0, self._Latch)

    def initial_state(self) -> PatientState:
        return PatientState(_walk_path(self.walk))

    def get_state(self, context) -> PatientState:
        """The patient's latched state in this system's context."""
        return context.get_abstract_state(self._state_index).get_value()

    def finished(self, context) -> bool:
        """Whether the last sample of the path has been reached and applied."""
        state = self.get_state(context)
        return state.last_step >= state.samples - 1

    def _CalcNow(self, context, value) -> None:
        state = self.get_state(context)
        k = _step_at(context.get_time(), self.dt)
        if k > state.last_step:
            state = self._apply_step(state, k, self._walker.Eval(context))
        value.set_value(state)

    def _apply_step(self, state: PatientState, k: int, motion: PlanSegment | None) -> PatientState:
        """Observation k: the loop's hand-off rule on the walker as the plan of step k - 1 has put it."""
        if state.handoff is not None or motion is None or not 1 <= k < len(self.walk.t):
            return replace(state, last_step=k)
        scenario = self.scenario
        now = (k - 1) * self.dt + self.dt  # the loop's clock arithmetic, to the last bit
        if not patient_takes_walker(scenario.rule, scenario.sight, motion.as_replan_state(), self.walk.xy[k], now):
            return replace(state, last_step=k)
        executed, failure = scenario.runner.executed_path(self.walk, k, scenario.aided_seed)
        tail = self.walk.heading[k:] if failure else _travel_heading(executed["xy"][k:], float(self.walk.heading[k]))
        path = {**executed, "heading": np.concatenate([self.walk.heading[:k], tail])}
        return PatientState(path, handoff=k, handoff_error=failure, last_step=k)

    def _now_state(self, context) -> PatientState:
        return self._now.Eval(context)

    def _sample(self, context) -> PatientSample:
        return self._now_state(context).sample(context.get_time(), self.dt)

    def _CalcSample(self, context, output) -> None:
        output.set_value(self._sample(context))

    def _Latch(self, context, state) -> None:
        state.get_mutable_abstract_state(self._state_index).set_value(self._now_state(context))


class FallRiskMonitor(LeafSystem):
    """The patient's current fall score (the FallRiskModel with the motion factors)."""

    def __init__(self, fall_model):
        super().__init__()
        self.fall_model = fall_model
        self._state = self.DeclareAbstractInputPort("patient_state", AbstractValue.Make(None))
        self._aided = self.DeclareVectorInputPort("aided", 1)
        self.DeclareVectorOutputPort("fall_score", 1, self._CalcScore)

    def _CalcScore(self, context, output) -> None:
        sample = self._state.Eval(context)
        aided = bool(self._aided.Eval(context)[0] > 0.5)
        score = self.fall_model.score_points(
            sample.xy[None], np.array([aided]), np.array([sample.activity]), np.array([sample.turn_rate])
        )
        output.SetAtIndex(0, float(score[0]))


@dataclass
class PlannerState:
    """What the planner knows between replans: the replanner's state, the next step and the log."""

    step: int
    replan: ReplanState
    log: _Log
    stopped: bool = False  # the patient has taken the walker

    def __deepcopy__(self, memo):
        return PlannerState(self.step, copy.deepcopy(self.replan, memo), _copy_log(self.log), self.stopped)


def _copy_log(log: _Log) -> _Log:
    """A new log with the same rows (rows are never modified once logged, so they are shared)."""
    new = _Log(log.n_goals)
    for name, rows in vars(log).items():
        if isinstance(rows, list):
            setattr(new, name, list(rows))
    return new


@dataclass(frozen=True)
class Decision:
    """One replan, for drawing: time, intent, observed path, predicted samples, intervention, plan."""

    t: float
    goals: tuple
    intent: np.ndarray
    observed: np.ndarray
    predicted: np.ndarray | None  # (S, H+1, 2)
    predicted_weight: np.ndarray | None
    intervention: np.ndarray  # (x, y, t_I, cost), NaN when none
    plan_walker: np.ndarray  # (PLAN_SAMPLES, 2), NaN when no plan


class RiskAwarePlanner(LeafSystem):
    """Every dt: observe the patient, update the intent, predict, choose the intervention, plan the robot.

    Parameters
    ----------
    scenario : the loop's :class:`fallplan.sim.scenario.ClosedLoop` of the scenario: its
        Replanner (models, planner, robot motion planner) does the work, its seeds seed the
        replans; the replanner's state, the log and the step live in this system's Context
    """

    def __init__(self, scenario: ClosedLoop):
        super().__init__()
        self.scenario = scenario
        self.replanner: Replanner = scenario.replanner
        self.method, self.dt = scenario.config.method, scenario.dt
        self.goals = tuple(self.replanner.goals)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(self.initial_state()))
        self._patient = self.DeclareVectorInputPort("patient_position", 2)
        self._robot = self.DeclareVectorInputPort("robot_pose", 3)
        self._handoff = self.DeclareVectorInputPort("handoff", 1)
        state_only = {self.abstract_state_ticket(self._state_index)}
        self.DeclareAbstractOutputPort(
            "robot_plan", lambda: AbstractValue.Make(None), self._CalcPlan, prerequisites_of_calc=state_only
        )
        self.DeclareVectorOutputPort("intervention", 4, self._CalcIntervention, prerequisites_of_calc=state_only)
        self.DeclareVectorOutputPort("intent", len(self.goals), self._CalcIntent, prerequisites_of_calc=state_only)
        self.DeclareAbstractOutputPort(
            "decision", lambda: AbstractValue.Make(None), self._CalcDecision, prerequisites_of_calc=state_only
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.dt, 0.0, self._Replan)

    def initial_state(self) -> PlannerState:
        return PlannerState(0, self.replanner.initial_state(), _Log(len(self.goals)))

    def get_state(self, context) -> PlannerState:
        return context.get_abstract_state(self._state_index).get_value()

    def _Replan(self, context, state) -> None:
        current = self.get_state(context)
        if current.stopped:
            return
        if self._handoff.Eval(context)[0] > 0.5:
            next_state = replace(current, stopped=True)
        else:
            next_state = self.step(current, self._patient.Eval(context), self._robot.Eval(context))
        state.get_mutable_abstract_state(self._state_index).set_value(next_state)

    def step(self, current: PlannerState, patient_xy, robot_pose) -> PlannerState:
        """The loop's observe-and-replan of step ``current.step`` (a function of the state and the inputs)."""
        k, dt, replanner = current.step, self.dt, self.replanner
        t = k * dt
        robot_pose = np.array(robot_pose, dtype=float)
        replan_state = replanner.observe(current.replan, np.array(patient_xy))
        record = None
        if self.method != "none":
            plan = replan_state.plan
            velocity = plan.walker_velocity_at(t - replan_state.plan_t0) if plan is not None else np.zeros(2)
            seed = _fresh(self.scenario.replan_seeds[k])
            replan_state, record = replanner.replan(replan_state, robot_pose, seed=seed, robot_velocity=velocity, now=t)
        probabilities = np.exp(replan_state.log_posterior)
        log = _copy_log(current.log)
        log.add(
            StepRecord(
                t,
                probabilities / probabilities.sum(),
                robot_pose,
                record,
                replan_state.plan,
                replan_state.plan_t0,
                replan_state.target_changes,
            )
        )
        return PlannerState(k + 1, replan_state, log)

    def _CalcPlan(self, context, output) -> None:
        replan = self.get_state(context).replan
        if replan.plan is None:
            output.set_value(None)
            return
        output.set_value(PlanSegment(replan.plan, replan.plan_t0, replan.target))

    def _CalcIntervention(self, context, output) -> None:
        log = self.get_state(context).log
        output.SetFromVector(log.intervention[-1] if log.intervention else np.full(4, np.nan))

    def _CalcIntent(self, context, output) -> None:
        log_p = self.get_state(context).replan.log_posterior
        output.SetFromVector(np.exp(log_p - np.logaddexp.reduce(log_p)))

    def _CalcDecision(self, context, output) -> None:
        state = self.get_state(context)
        log = state.log
        if not log.t:
            output.set_value(None)
            return
        predicted, weight = log.predicted[-1], log.weights[-1]
        output.set_value(
            Decision(
                float(log.t[-1]),
                self.goals,
                np.asarray(log.intent[-1]),
                np.array(state.replan.observed),
                None if predicted is None else predicted.astype(float),
                weight,
                log.intervention[-1],
                log.plan_walker[-1],
            )
        )


class RobotPlanFollower(LeafSystem):
    """Puts the robot plan's base poses on the plant's planar joints (a kinematic robot).

    Parameters
    ----------
    plant : the finalized plant whose positions are output (the arm and any other joint stay at 0)
    robot : the robot's model instance
    start_pose : the base pose (x, y, theta) before the first plan
    """

    def __init__(self, plant: MultibodyPlant, robot, start_pose):
        super().__init__()
        self.start_pose = pose_array(start_pose)
        joints = [plant.GetJointByName(name, robot) for name in ("base_x", "base_y", "base_theta")]
        self.base_index = np.array([joint.position_start() for joint in joints])
        self.nq = plant.num_positions()
        self._plan = self.DeclareAbstractInputPort("robot_plan", AbstractValue.Make(None))
        self.DeclareVectorOutputPort("base_pose", 3, lambda c, o: o.SetFromVector(self._base(c)))
        self.DeclareVectorOutputPort("positions", self.nq, self._CalcPositions)
        self.DeclareAbstractOutputPort("walker_motion", lambda: AbstractValue.Make(None), self._CalcWalker)

    def _base(self, context) -> np.ndarray:
        segment = self._plan.Eval(context)
        return self.start_pose if segment is None else segment.base_at(context.get_time())

    def _CalcPositions(self, context, output) -> None:
        q = np.zeros(self.nq)
        q[self.base_index] = self._base(context)
        output.SetFromVector(q)

    def _CalcWalker(self, context, output) -> None:
        output.set_value(self._plan.Eval(context))


def add_kinematic_robot(builder: DiagramBuilder, room, start_pose) -> tuple:
    """SceneGraph, a plant with the room, the robot and the walker welded to its gripper, and a follower.

    The plant is not simulated: ``MultibodyPositionToGeometryPose`` turns the follower's positions
    into SceneGraph poses. Returns (follower, plant, scene_graph).
    """
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    plant = MultibodyPlant(0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    robot, _ = populate_plant(plant, room, with_robot=True, walker="welded")
    follower = builder.AddNamedSystem("robot", RobotPlanFollower(plant, robot, start_pose))
    to_pose = builder.AddNamedSystem("robot_to_geometry", MultibodyPositionToGeometryPose(plant))
    builder.Connect(follower.GetOutputPort("positions"), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    return follower, plant, scene_graph


@dataclass
class LoopSystems:
    """The systems :func:`build_closed_loop` added, and how to turn a simulated Context into a result.

    ``scenario`` is the plain loop's :class:`fallplan.sim.scenario.ClosedLoop` of the same
    scenario: the systems take its patient, replanner, hand-off rule and seeds.
    """

    scenario: ClosedLoop
    patient: PatientSystem
    planner: RiskAwarePlanner
    robot: RobotPlanFollower
    monitor: FallRiskMonitor
    plant: MultibodyPlant
    scene_graph: SceneGraph
    position_log: object
    score_log: object

    @property
    def runner(self) -> ScenarioRunner:
        return self.scenario.runner

    @property
    def config(self) -> ScenarioConfig:
        return self.scenario.config

    def finished(self, root_context) -> bool:
        return self.patient.finished(self.patient.GetMyContextFromRoot(root_context))

    def monitor_callback(self, root_context):
        """For ``Simulator.set_monitor``: stop once the patient's path has been walked."""
        if self.finished(root_context):
            return EventStatus.ReachedTermination(self.patient, "the patient has reached the end of the path")
        return EventStatus.Succeeded()

    def end_time(self) -> float:
        """An upper bound of the simulated time (the monitor stops the simulation when the path ends)."""
        return self.scenario.dt * (len(self.scenario.patient.t) + 10_000)

    def result(self, root_context) -> ScenarioResult:
        """The run as the loop reports it: executed path, fall scores from the monitor's log, per-replan log."""
        patient = self.patient.get_state(self.patient.GetMyContextFromRoot(root_context))
        planner = self.planner.get_state(self.planner.GetMyContextFromRoot(root_context))
        n = patient.samples
        if patient.last_step < n - 1:
            raise ConfigError(f"closed loop: the simulation stopped at step {patient.last_step} of {n}")
        scores = self.score_log.FindLog(root_context).data()[0, :n].copy()
        executed = {name: patient.path[name] for name in ("t", "xy", "activity", "turn_rate", "aided")}
        scenario, runner = self.scenario, self.scenario.runner
        arrays = {**executed, "score": scores, **planner.log.arrays(), "goals": np.array(self.planner.goals)}
        final = LoopState(planner.step, self.robot.start_pose, planner.replan, patient.handoff, True)
        summary = runner.summary(
            scenario.config, scenario.patient, final, patient.handoff_error, scores, planner.log, scenario.dt
        )
        return ScenarioResult(summary, arrays)


def build_closed_loop(builder: DiagramBuilder, runner: ScenarioRunner, config: ScenarioConfig) -> LoopSystems:
    """Add one scenario's patient, planner, robot (in a MultibodyPlant) and fall-risk monitor to ``builder``.

    Every input is connected (the planner observes the patient's true position). To put a system
    of your own between the patient and the planner, use :func:`add_scenario_systems`.
    """
    loop = add_scenario_systems(builder, runner, config)
    builder.Connect(loop.patient.GetOutputPort("position"), loop.planner.GetInputPort("patient_position"))
    return loop


def add_scenario_systems(builder: DiagramBuilder, runner: ScenarioRunner, config: ScenarioConfig) -> LoopSystems:
    """Like :func:`build_closed_loop`, but the planner's ``patient_position`` input is left to the caller."""
    scenario = runner.closed_loop(config)
    dt = scenario.dt
    patient = builder.AddNamedSystem("patient", PatientSystem(scenario))
    planner = builder.AddNamedSystem("planner", RiskAwarePlanner(scenario))
    monitor = builder.AddNamedSystem("fall_risk", FallRiskMonitor(runner.fall_model))
    follower, plant, scene_graph = add_kinematic_robot(builder, runner.room, scenario.initial_state().robot_pose)
    builder.Connect(planner.GetOutputPort("robot_plan"), follower.GetInputPort("robot_plan"))
    builder.Connect(follower.GetOutputPort("walker_motion"), patient.GetInputPort("walker_motion"))
    builder.Connect(follower.GetOutputPort("base_pose"), planner.GetInputPort("robot_pose"))
    builder.Connect(patient.GetOutputPort("handoff"), planner.GetInputPort("handoff"))
    builder.Connect(patient.GetOutputPort("state"), monitor.GetInputPort("patient_state"))
    builder.Connect(patient.GetOutputPort("aided"), monitor.GetInputPort("aided"))
    position_log = LogVectorOutput(patient.GetOutputPort("position"), builder, dt)
    position_log.set_name("patient_position_log")
    score_log = LogVectorOutput(monitor.GetOutputPort("fall_score"), builder, dt)
    score_log.set_name("fall_score_log")
    return LoopSystems(scenario, patient, planner, follower, monitor, plant, scene_graph, position_log, score_log)


def simulate(loop: LoopSystems, simulator: Simulator) -> ScenarioResult:
    """Advance ``simulator`` (whose system holds ``loop``) until the patient's path ends; return the result."""
    simulator.set_monitor(loop.monitor_callback)
    context = simulator.get_context()
    simulator.AdvanceTo(loop.end_time())
    if not loop.finished(context):
        raise ConfigError("closed loop: the simulation ended before the patient's path did")
    return loop.result(context)


def run_scenario(runner: ScenarioRunner, config: ScenarioConfig, realtime_rate: float = 0.0) -> ScenarioResult:
    """One scenario through a Diagram and ``Simulator``: the same result as ``runner.run(config)``."""
    builder = DiagramBuilder()
    loop = build_closed_loop(builder, runner, config)
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(realtime_rate)
    return simulate(loop, simulator)
