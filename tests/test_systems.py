"""fallplan's closed loop as Drake systems: parity with the plain loop, Context cloning, live Meshcat."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from fallplan.patient import PatientMotionGenerator
from fallplan.patient.dataset import load_dataset
from fallplan.robot import RobotMotionPlanner
from fallplan.sim.replan import ReplanConfig
from fallplan.sim.scenario import ScenarioConfig, ScenarioResult, ScenarioRunner
from fallplan.sim.systems import build_closed_loop, run_scenario, simulate

TIMINGS = "latency_ms"  # wall-clock stage timings differ from run to run; everything else must not
#: Fewer and shorter predicted futures than the paper's 20 x 20 keep the suite fast; parity holds for any setting.
SMALL = ReplanConfig(samples_per_goal=8, horizon=12)


def scenario(method: str, seed: int) -> ScenarioConfig:
    return ScenarioConfig("Bed_R", method, seed=seed, cem="paper", replan=SMALL)


@pytest.fixture(scope="module")
def runner(room2, bed_r_fields):
    models, fields, _ = bed_r_fields
    dataset = load_dataset(models.parent / "data")
    return ScenarioRunner(room2, dataset, fields, RobotMotionPlanner(room2), PatientMotionGenerator(room2))


@pytest.fixture(scope="module")
def loop_runs(runner):
    """The plain loop's result of each (method, seed), run once for all the tests here."""
    cache = {}

    def run(method: str, seed: int) -> ScenarioResult:
        if (method, seed) not in cache:
            cache[method, seed] = runner.run(scenario(method, seed))
        return cache[method, seed]

    return run


def assert_same_run(a: ScenarioResult, b: ScenarioResult) -> None:
    assert sorted(a.arrays) == sorted(b.arrays)
    for name in a.arrays:
        if name != TIMINGS:
            np.testing.assert_array_equal(a.arrays[name], b.arrays[name], err_msg=name)
    assert {k: v for k, v in a.summary.items() if k != TIMINGS} == {k: v for k, v in b.summary.items() if k != TIMINGS}


PARITY_CASES = [("none", 4), ("expected", 4), ("mean_cvar", 4), ("cvar", 2)]


def test_the_diagram_reproduces_the_loop(runner, loop_runs):
    handoffs = []
    for method, seed in PARITY_CASES:
        loop = loop_runs(method, seed)
        assert_same_run(loop, run_scenario(runner, scenario(method, seed)))  # path, scores, interventions, plans
        handoffs.append(loop.summary["handoff"] is not None)
    assert any(handoffs) and not all(handoffs)  # both the switch to the aided walk and a whole unaided walk


def test_a_cloned_context_simulates_the_same(runner, loop_runs):
    config = scenario("expected", 4)
    builder = DiagramBuilder()
    loop = build_closed_loop(builder, runner, config)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(2.0 * config.replan.dt + 0.1)
    saved = simulator.get_context().Clone()
    first = simulate(loop, simulator)
    assert_same_run(first, loop_runs("expected", 4))
    simulator.reset_context(saved)  # back to the middle of the run
    assert_same_run(first, simulate(loop, simulator))
    simulator.reset_context(diagram.CreateDefaultContext())  # and from the start
    assert_same_run(first, simulate(loop, simulator))


def test_named_systems_and_ports(runner):
    builder = DiagramBuilder()
    loop = build_closed_loop(builder, runner, scenario("expected", 4))
    diagram = builder.Build()
    names = {system.get_name() for system in diagram.GetSystems()}
    assert {"patient", "planner", "fall_risk", "robot", "scene_graph", "robot_to_geometry"} <= names
    for port in ("position", "heading", "activity", "aided", "handoff", "state"):
        loop.patient.GetOutputPort(port)
    for port in ("patient_position", "robot_pose", "handoff"):
        loop.planner.GetInputPort(port)
    for port in ("robot_plan", "intervention", "intent", "decision"):
        loop.planner.GetOutputPort(port)
    assert loop.planner.GetOutputPort("intent").size() == len(loop.planner.goals)
    context = diagram.CreateDefaultContext()
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(1.0)
    segment = loop.planner.GetOutputPort("robot_plan").Eval(loop.planner.GetMyContextFromRoot(context))
    trajectory = segment.base_trajectory()
    for t in segment.t0 + segment.plan.times[[0, len(segment.plan.times) // 2, -1]]:
        np.testing.assert_allclose(trajectory.value(t).ravel(), segment.base_at(t), atol=1e-12)
    np.testing.assert_allclose(
        loop.robot.GetOutputPort("base_pose").Eval(loop.robot.GetMyContextFromRoot(context)), segment.base_at(1.0)
    )
    context = diagram.CreateDefaultContext()
    prior = loop.planner.GetOutputPort("intent").Eval(loop.planner.GetMyContextFromRoot(context))
    np.testing.assert_allclose(prior, [runner.room.goals_of("Bed_R")[g] for g in loop.planner.goals])
    assert np.all(np.isnan(loop.planner.GetOutputPort("intervention").Eval(loop.planner.GetMyContextFromRoot(context))))


def test_live_meshcat_draws_every_replan_and_records(runner, loop_runs, tmp_path):
    from fallplan.viz.live import add_live_view
    from fallplan.viz.meshcat import start_meshcat, write_replay_html

    config = scenario("mean_cvar", 4)
    meshcat = start_meshcat()
    builder = DiagramBuilder()
    loop = build_closed_loop(builder, runner, config)
    visualizer, _ = add_live_view(builder, loop, meshcat, top_view=True)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    visualizer.StartRecording()
    result = simulate(loop, simulator)
    diagram.ForcedPublish(simulator.get_context())
    visualizer.PublishRecording()
    replans = len(result.arrays["replan_t"])
    assert all(meshcat.HasPath(f"live/frames/{r}/observed") for r in range(1, replans))
    assert meshcat.HasPath("live/patient") and meshcat.HasPath("room")
    html = write_replay_html(meshcat, tmp_path / "replay.html").read_text()
    assert len(html) > 100_000
    assert_same_run(result, loop_runs("mean_cvar", 4))  # drawing changes nothing


def test_cli_simulate_with_either_engine_writes_the_same_files(bed_r_fields, tmp_path):
    from fallplan import room_path
    from fallplan.cli import main

    models, _, _ = bed_r_fields
    common = [
        "simulate",
        "--room",
        str(room_path("room2")),
        "--models",
        str(models),
        "--dataset",
        str(models.parent / "data"),
    ]
    common += ["--start", "Bed_R", "--method", "deterministic", "--seed", "4", "--cem", "paper"]
    assert main([*common, "--engine", "loop", "--out", str(tmp_path / "loop")]) == 0
    assert main([*common, "--engine", "drake", "--out", str(tmp_path / "drake")]) == 0
    assert_same_run(ScenarioResult.load(tmp_path / "loop"), ScenarioResult.load(tmp_path / "drake"))
