"""Closed-loop scenarios on room2 with the small Bed_R models."""

import numpy as np
import pytest

from fallplan import risk
from fallplan.errors import ConfigError
from fallplan.patient import PatientMotionGenerator
from fallplan.patient.dataset import load_dataset
from fallplan.planning.handoff_rule import line_of_sight_for, within_reach
from fallplan.robot import RobotMotionPlanner
from fallplan.sim.replan import STAGES
from fallplan.sim.scenario import ScenarioConfig, ScenarioResult, ScenarioRunner


@pytest.fixture(scope="module")
def runner(room2, bed_r_fields):
    models, fields, _ = bed_r_fields
    dataset = load_dataset(models.parent / "data")
    return ScenarioRunner(room2, dataset, fields, RobotMotionPlanner(room2), PatientMotionGenerator(room2))


def test_a_mean_cvar_scenario(runner, tmp_path):
    result = runner.run(ScenarioConfig("Bed_R", "mean_cvar", seed=4))
    a, s = result.arrays, result.summary
    n = len(a["t"])
    assert a["xy"].shape == (n, 2) and a["score"].shape == (n,) and np.all(np.isfinite(a["score"]))
    assert s["patient"]["start"] == "Bed_R" and s["patient"]["goal"] in ("Toilet", "Main Door")
    held_out = [
        t for t in runner.dataset.trajectories(split="test", aided=False, start="Bed_R", goal=s["patient"]["goal"])
    ]
    first = int(np.argmax(a["aided"])) if a["aided"].any() else n
    assert any(len(w.t) >= first and np.allclose(w.xy[:first], a["xy"][:first]) for w in held_out)  # the true patient
    assert a["latency_ms"].shape == (len(a["replan_t"]), len(STAGES))
    assert a["intent"].shape[1] == len(a["goals"])
    np.testing.assert_allclose(a["intent"].sum(axis=1), 1.0)
    if s["handoff"] is not None:
        assert a["aided"][first:].all() and not a["aided"][:first].any()
        walker = a["plan_walker"][len(a["replan_t"]) - 1, -1]  # where the last plan put it
        assert np.linalg.norm(a["xy"][first] - walker) <= np.sqrt(0.2) + 1e-9
    result.save(tmp_path / "run")
    again = ScenarioResult.load(tmp_path / "run")
    assert again.summary == s
    np.testing.assert_array_equal(again.arrays["score"], a["score"])


def test_no_intervention_and_common_random_numbers(runner):
    none = runner.run(ScenarioConfig("Bed_R", "none", seed=4))
    assert none.summary["handoff"] is None and not none.arrays["aided"].any()
    planned = runner.run(ScenarioConfig("Bed_R", "expected", seed=4))
    assert planned.summary["patient"] == none.summary["patient"]  # the same patient for every method
    again = runner.run(ScenarioConfig("Bed_R", "expected", seed=4))
    np.testing.assert_array_equal(again.arrays["score"], planned.arrays["score"])


def test_bad_scenarios(runner):
    with pytest.raises(ConfigError, match="unknown method"):
        ScenarioConfig("Bed_R", "hope")
    with pytest.raises(ConfigError, match="unknown start"):
        runner.run(ScenarioConfig("Attic", "none"))
    with pytest.raises(ConfigError, match="unknown robot start"):
        runner.run(ScenarioConfig("Bed_R", "expected", robot_start="roof"))


def test_a_bed_r_handoff_happens_within_reach_and_sight(runner, room2):
    # The scenario's default CEM, whose first population holds the predicted paths: it reaches the
    # patient in 7 of seeds 0-7 here (the paper's in 5), and which ones changes with any change to the
    # scores (seed 4 missed before the samples' turn limit, seed 1 with it): a patient it reaches.
    result = runner.run(ScenarioConfig("Bed_R", "mean_cvar", seed=2))
    a, s = result.arrays, result.summary
    assert s["handoff"] is not None and s["failed_handoff"] is None
    first = int(np.argmax(a["aided"]))
    assert first > 0 and a["aided"][first:].all() and s["handoff"]["time_s"] == pytest.approx(a["t"][first])
    walker = a["plan_walker"][-1, -1]  # the last plan's end: where the walker stood
    rule = ScenarioConfig("Bed_R", "mean_cvar").handoff
    assert within_reach(rule, line_of_sight_for(room2), a["xy"][first][None], walker[None])[0]
    assert s["target_changes"] == int(a["target_changes"][-1])


def test_planners_lower_the_executed_cvar_on_a_fixed_set_of_patients(runner):
    """Seeds 1 and 2 (held-out walks of the small Bed_R set): some planner beats no intervention on CVaR."""
    pooled = {}
    for method in ("none", "deterministic", "mean_cvar"):
        runs = [runner.run(ScenarioConfig("Bed_R", method, seed=seed, cem="paper")) for seed in (1, 2)]
        pooled[method] = risk.cvar(np.concatenate([r.arrays["score"] for r in runs]), 0.3)
    assert min(pooled["deterministic"], pooled["mean_cvar"]) < pooled["none"] - 0.1, pooled


def test_an_aided_walk_is_solved_once_per_input(runner, monkeypatch):
    """Methods that hand off at the same observation reuse the walk (and a failure), without a second solve."""
    calls = []
    solve = runner.generator.continue_aided

    def counted(*args, **kwargs):
        calls.append(args)
        return solve(*args, **kwargs)

    monkeypatch.setattr(runner.generator, "continue_aided", counted)
    monkeypatch.setattr(runner, "_continuations", {})
    patient = runner.dataset.trajectory(runner.dataset.select(split="test", aided=False, start="Bed_R")[0])
    step = len(patient.t) // 2
    seed = np.random.SeedSequence(4).spawn(3)[2]
    first, failure = runner.executed_path(patient, step, seed)
    again, _ = runner.executed_path(patient, step, np.random.SeedSequence(4).spawn(3)[2])
    assert failure is None and len(calls) == 1 and first["aided"][step:].all()
    for key in first:
        np.testing.assert_array_equal(again[key], first[key])
    runner.executed_path(patient, step, np.random.SeedSequence(5).spawn(3)[2])
    assert len(calls) == 2  # another seed is another walk
    lower, upper = runner.room.bounds
    grid = np.stack(np.meshgrid(*(np.linspace(lower[d], upper[d], 40) for d in range(2))), axis=-1).reshape(-1, 2)
    inside = grid[np.argmin(runner.generator.geometry.min_signed_distance(grid))]  # in furniture: no walk
    answers = [runner._continue_aided(inside, np.zeros(2), 0.0, patient.goal, seed, 1.0) for _ in "ab"]
    assert answers[0][0] is None and "inside an obstacle" in answers[0][1]
    assert answers[1] == answers[0] and len(calls) == 3


def test_a_scenarios_methods_share_their_predictions(runner, monkeypatch):
    """A method's run is the same with a cold store and after another method filled it; the second predicts less."""
    import fallplan.sim.replan as replan

    calls = []
    scores = replan.handoff_scores
    monkeypatch.setattr(replan, "handoff_scores", lambda *a, **k: calls.append(1) or scores(*a, **k))
    monkeypatch.setattr(runner, "_predictions", {})
    cold = runner.run(ScenarioConfig("Bed_R", "expected", seed=6))
    computed = len(calls)
    assert computed == cold.summary["replans"]
    runner.run(ScenarioConfig("Bed_R", "mean_cvar", seed=6))
    assert len(calls) < computed + cold.summary["replans"]  # at least its first replans were shared
    warm = runner.run(ScenarioConfig("Bed_R", "expected", seed=6))
    assert warm.summary["replans"] == cold.summary["replans"]
    for key in cold.arrays:
        if key != "latency_ms":
            np.testing.assert_array_equal(warm.arrays[key], cold.arrays[key], err_msg=key)
