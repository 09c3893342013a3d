"""The experiment sweep end to end on a small config, its determinism across workers, and bad input."""

import csv
import re
import shutil

import numpy as np
import pytest
import yaml

from fallplan import room_path
from fallplan.cli import main
from fallplan.sim.experiment import (
    POINT_COLUMNS,
    SUMMARY_COLUMNS,
    TIMING_COLUMNS,
    load_experiment,
    run_experiment,
    write_tables,
)


@pytest.fixture(scope="module")
def small_config(tmp_path_factory, bed_r_fields):
    models, _, _ = bed_r_fields
    folder = tmp_path_factory.mktemp("experiment")
    config = {
        "room": str(room_path("room2")),
        "dataset": {"out": str(models.parent / "data")},
        "models": {"out": str(models)},
        "patients": {"out": str(folder / "patients"), "seed": 5},
        "starts": ["Bed_R"],
        "scenarios": 2,
        "methods": ["none", "mean_cvar"],
        "seed": 3,
        "scenario": {"cem": "paper", "replan": {"commit_margin": 0.05}},
    }
    path = folder / "small.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def read(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def one_worker(small_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("w1")
    assert (
        main(["experiment", "--config", str(small_config), "--workers", "1", "--no-progress", "--out", str(out)]) == 0
    )
    return out


def test_files_and_columns(one_worker):
    points = read(one_worker / "points.csv")
    assert list(points[0]) == list(POINT_COLUMNS)
    assert {p["method"] for p in points} == {"none", "mean_cvar"} and {p["scenario"] for p in points} == {"0", "1"}
    summary = read(one_worker / "summary.csv")
    assert list(summary[0]) == list(SUMMARY_COLUMNS) and len(summary) == 2
    none = next(r for r in summary if r["method"] == "none")
    assert float(none["handoff_rate"]) == 0.0 and float(none["mean_low"]) <= float(none["mean"]) <= float(
        none["mean_high"]
    )
    text = (one_worker / "summary.md").read_text()
    assert "| Bed_R | mean_cvar |" in text and "Paired differences against no intervention" in text
    assert "## The paper's claims" in text and "| no intervention worst | Bed_R | cvar_30 | mean_cvar - none |" in text
    claims = read(one_worker / "claims.csv")
    assert {c["verdict"] for c in claims} <= {"holds", "does not hold", "undecided"}
    assert int(none["failed_handoffs"]) == 0 and float(none["target_changes"]) == 0.0
    assert (one_worker / "figures" / "mean_and_cvar.png").stat().st_size > 10_000
    assert (one_worker / "figures" / "distribution_Bed_R.png").is_file()
    # The same patients for both methods (common random numbers).
    runs = [
        yaml.safe_load((one_worker / "scenarios" / "Bed_R" / "000" / m / "scenario.yaml").read_text())
        for m in ("none", "mean_cvar")
    ]
    assert runs[0]["patient"] == runs[1]["patient"]
    # Distinct patients: scenario i is walk i of the experiment's patient set, not a training walk.
    other = yaml.safe_load((one_worker / "scenarios" / "Bed_R" / "001" / "none" / "scenario.yaml").read_text())
    assert other["patient"]["task"] != runs[0]["patient"]["task"]
    assert runs[1]["config"]["patient"] == 0 and other["config"]["patient"] == 1


def test_two_workers_give_the_same_summary(one_worker, small_config, tmp_path):
    assert (
        main(["experiment", "--config", str(small_config), "--workers", "2", "--no-progress", "--out", str(tmp_path)])
        == 0
    )
    first, second = read(one_worker / "summary.csv"), read(tmp_path / "summary.csv")
    for a, b in zip(first, second, strict=True):
        assert {k: v for k, v in a.items() if k not in TIMING_COLUMNS} == {
            k: v for k, v in b.items() if k not in TIMING_COLUMNS
        }
    for name in ("points.csv", "paired.csv", "claims.csv"):
        assert (one_worker / name).read_text() == (tmp_path / name).read_text(), name


def test_resume_runs_only_what_is_missing(one_worker, small_config, tmp_path):
    shutil.copytree(one_worker, tmp_path / "out")
    shutil.rmtree(tmp_path / "out" / "scenarios" / "Bed_R" / "001" / "mean_cvar")
    run_experiment(load_experiment(small_config), tmp_path / "out", progress=False)
    assert (tmp_path / "out" / "points.csv").read_text() == (one_worker / "points.csv").read_text()


def test_tables_from_the_returned_results_equal_those_from_the_saved_folders(one_worker, small_config, tmp_path):
    """The run makes its tables from the results its workers return; re-read from the folders they are the same."""
    shutil.copytree(one_worker / "scenarios", tmp_path / "scenarios")
    write_tables(load_experiment(small_config), tmp_path)
    for name in ("points.csv", "summary.csv", "paired.csv", "claims.csv", "summary.md"):
        assert (tmp_path / name).read_bytes() == (one_worker / name).read_bytes(), name


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"starts": ["Attic"]}, "unknown start"),
        ({"room": "attic"}, "room: no bundled room 'attic'"),
        ({"methods": ["hope"]}, "unknown method"),
        ({"scenarios": 0}, "scenarios"),
        ({"colour": "red"}, "unknown field"),
        ({"scenario": {"objective": {"handoff": {"reach_m": -1.0}}}}, "scenario.objective.handoff: .*reach_m"),
        ({"scenario": {"replan": {"keep_tolerance": 0.1}}}, "scenario.replan: unknown field 'keep_tolerance'"),
        ({"scenario": {"cem": "fast"}}, "cem must be one of"),
        ({"scenarios": "many"}, "scenarios: expected an integer"),
        ({"dataset": {"out": "d", "generator": {"dt": 0}}}, "dataset.generator: .*dt"),
    ],
)
def test_bad_configs_exit_2(small_config, tmp_path, capsys, change, match):
    config = yaml.safe_load(small_config.read_text())
    config.update(change)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(config))
    assert main(["experiment", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and err.count("\n") == 1, err


def test_models_of_another_room_are_refused(small_config, tmp_path, capsys, bed_r_fields):
    models, _, _ = bed_r_fields
    assert (
        main(
            [
                "simulate",
                "--room",
                str(room_path("outboard")),
                "--models",
                str(models),
                "--start",
                "Bed_R",
                "--out",
                str(tmp_path / "s"),
            ]
        )
        == 2
    )
    assert "another room" in capsys.readouterr().err


def test_simulate_one_scenario(tmp_path, capsys, bed_r_fields):
    models, _, _ = bed_r_fields
    assert (
        main(
            [
                "simulate",
                "--room",
                str(room_path("room2")),
                "--models",
                str(models),
                "--start",
                "Bed_R",
                "--method",
                "expected",
                "--seed",
                "1",
                "--cem",
                "paper",
                "--out",
                str(tmp_path / "s"),
            ]
        )
        == 0
    )
    assert "Bed_R ->" in capsys.readouterr().out
    with np.load(tmp_path / "s" / "scenario.npz", allow_pickle=False) as data:
        assert {"xy", "score", "aided", "intent", "robot_pose", "predicted"} <= set(data.files)
    assert (
        main(
            [
                "simulate",
                "--room",
                str(room_path("room2")),
                "--models",
                str(models),
                "--start",
                "Bed_R",
                "--method",
                "hope",
                "--out",
                str(tmp_path / "t"),
            ]
        )
        == 2
    )


def test_claims_from_one_patient_per_start_are_undecided():
    from types import SimpleNamespace

    from fallplan.sim.experiment import claims

    methods = ("none", "deterministic", "expected", "cvar", "mean_cvar")
    per_run = {
        ("Bed_R", 0, m): SimpleNamespace(arrays={"score": np.linspace(1.0, 2.0, 9) + (0.0 if m == "none" else -0.5)})
        for m in methods
    }
    one = SimpleNamespace(seed=0, methods=methods, starts=("Bed_R",), scenarios=1)
    rows = claims(one, per_run)
    assert rows and {row["verdict"] for row in rows} == {"undecided"}
    per_run.update({("Bed_R", 1, m): per_run["Bed_R", 0, m] for m in methods})
    two = SimpleNamespace(seed=0, methods=methods, starts=("Bed_R",), scenarios=2)
    assert "holds" in {row["verdict"] for row in claims(two, per_run)}


def test_jobs_keep_a_scenarios_methods_together_and_the_costliest_first(small_config):
    """One job per (start, scenario) for the methods that bring the walker, "none" alone, indices in order."""
    from dataclasses import replace

    from fallplan.sim.experiment import scenario_dir, task_groups

    config = replace(load_experiment(small_config), methods=("none", "deterministic", "expected", "mean_cvar"))
    out = small_config.parent / "jobs"
    tasks = [
        (
            "room",
            "data",
            "models",
            None,
            config.scenario_config(0, i, method),
            str(scenario_dir(out, "Bed_R", i, method)),
        )
        for i in range(config.scenarios)
        for method in config.methods
    ]
    groups = task_groups(tasks, config)
    assert sorted(t[5] for g in groups for t in g) == sorted(t[5] for t in tasks)  # every task once
    assert [[t[4].method for t in g] for g in groups] == [["deterministic", "expected", "mean_cvar"], ["none"]] * 2
    assert [g[0][4].seed for g in groups] == [config.scenario_seed(0, 0)] * 2 + [config.scenario_seed(0, 1)] * 2


def test_bootstrap_intervals_are_those_of_one_resample_at_a_time():
    """The batched bootstrap draws the same patients and gives the same numbers, bit for bit, as a plain loop."""
    from fallplan import risk
    from fallplan.sim import experiment

    def plain_bootstrap(scores, statistic, rng):
        values = []
        for _ in range(experiment.BOOTSTRAP_RESAMPLES):
            pick = rng.integers(len(scores), size=len(scores))
            values.append(statistic(np.concatenate([scores[k] for k in pick])))
        return (float(statistic(np.concatenate(scores))), *map(float, np.percentile(values, [2.5, 97.5])))

    def plain_paired(groups_a, groups_b, statistic, rng):
        def pooled(groups, picks):
            return np.concatenate([groups[g][k] for g, pick in enumerate(picks) for k in pick])

        everyone = [np.arange(len(group)) for group in groups_a]
        value = statistic(pooled(groups_a, everyone)) - statistic(pooled(groups_b, everyone))
        draws = []
        for _ in range(experiment.BOOTSTRAP_RESAMPLES):
            picks = [rng.integers(len(group), size=len(group)) for group in groups_a]
            draws.append(statistic(pooled(groups_a, picks)) - statistic(pooled(groups_b, picks)))
        return (float(value), *map(float, np.percentile(draws, [2.5, 97.5])))

    data = np.random.default_rng(4)

    def patients(n):  # walks of different lengths; rounded scores, so that ties happen
        return [data.gamma(2.0, 2.0, data.integers(3, 40)).round(1) for _ in range(n)]

    cvar_30 = experiment.STATISTICS["cvar_30"]
    for statistic in (np.mean, experiment.STATISTICS["mean"], cvar_30, lambda z: float(risk.cvar(z, 0.1))):
        scores = patients(7)
        expected = plain_bootstrap(scores, statistic, np.random.default_rng(1))
        assert experiment._bootstrap(scores, statistic, np.random.default_rng(1)) == expected
        for sizes in ((6, 6, 6), (5, 8)):
            groups_a, groups_b = [patients(n) for n in sizes], [patients(n) for n in sizes]
            expected = plain_paired(groups_a, groups_b, statistic, np.random.default_rng(2))
            assert experiment.paired_difference(groups_a, groups_b, statistic, np.random.default_rng(2)) == expected
