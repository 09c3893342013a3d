"""Datasets: determinism across workers and engines, resume, manifest, CLI and exports."""

import hashlib

import numpy as np
import pytest
import yaml

from fallplan import room_path
from fallplan.cli import main
from fallplan.patient.dataset import load_dataset
from fallplan.patient.export import ethucy_agents
from fallplan.patient.generate import generate_dataset

PAIRS = "Bed_R:Toilet,Toilet:Bed_L"


def sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def small_run(out, **kwargs):
    options = dict(pairs=PAIRS, per_pair=2, mode="both", seed=5, chunk_size=2, progress=False)
    options.update(kwargs)
    return generate_dataset(room_path("room2"), out, **options)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "data"
    manifest = small_run(out, workers=1)
    return out, manifest


def test_manifest_and_arrays(reference_run, room2):
    out, manifest = reference_run
    assert manifest["room_sha256"] == room2.sha256
    assert manifest["counts"]["requested"] == 8
    assert manifest["counts"]["solved"] + manifest["counts"]["failed"] == 8
    assert manifest["drake_version"] == "1.51.1" and manifest["fallplan_version"]
    assert manifest["generator"]["solver"] == "snopt" and manifest["seed"] == 5
    assert manifest["split"]["train"] + manifest["split"]["test"] == manifest["counts"]["solved"]
    on_disk = yaml.safe_load((out / "manifest.yaml").read_text())
    assert on_disk == manifest
    with np.load(out / "trajectories.npz", allow_pickle=False) as data:
        assert all(data[key].dtype != object for key in data.files)
    dataset = load_dataset(out)
    assert len(dataset) == manifest["counts"]["solved"]
    assert sorted(dataset.arrays["task"]) == list(dataset.arrays["task"])
    first = dataset.trajectory(0)
    assert first.start == "Bed_R" and first.goal == "Toilet" and not first.aided
    assert len(dataset.select(aided=True)) == int(dataset.arrays["aided"].sum())
    assert len(dataset.select(split="test")) == manifest["split"]["test"]
    assert not list(out.glob(".*")) and not list((out / "chunks").glob(".*"))


def test_two_workers_give_identical_arrays(reference_run, tmp_path):
    out, _ = reference_run
    small_run(tmp_path / "two", workers=2)
    assert sha256(tmp_path / "two" / "trajectories.npz") == sha256(out / "trajectories.npz")


def test_dask_gives_identical_arrays(reference_run, tmp_path):
    distributed = pytest.importorskip("distributed", reason="the Dask path needs fallplan[cluster]")
    out, _ = reference_run
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        small_run(tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert sha256(tmp_path / "dask" / "trajectories.npz") == sha256(out / "trajectories.npz")


def test_interrupted_run_resumes_to_the_same_result(reference_run, tmp_path):
    out, _ = reference_run
    partial = small_run(tmp_path / "resumed", workers=1, stop_after_chunks=2)
    assert partial["complete"] is False and partial["chunks_done"] == 2
    assert not (tmp_path / "resumed" / "trajectories.npz").exists()
    small_run(tmp_path / "resumed", workers=1, resume=True)
    assert sha256(tmp_path / "resumed" / "trajectories.npz") == sha256(out / "trajectories.npz")
    assert (tmp_path / "resumed" / "manifest.yaml").read_text() == (out / "manifest.yaml").read_text()


def test_failures_are_recorded(tmp_path):
    from fallplan.patient import GeneratorConfig

    manifest = small_run(tmp_path / "failing", mode="unaided", config=GeneratorConfig(max_horizon=12))
    assert manifest["counts"]["failed"] >= 1
    failure = manifest["failures"][0]
    assert {"task", "start", "goal", "aided", "sample", "reason"} <= set(failure)
    assert "max_horizon" in failure["reason"]


def test_cli_generate_and_bad_input(tmp_path, capsys, monkeypatch):
    room = str(room_path("room2"))
    out = tmp_path / "cli"
    monkeypatch.chdir(room_path("room2").parent)
    code = main(
        [
            "generate",
            "--room",
            room_path("room2").name,  # relative: the manifest records where it is from anywhere
            "--pairs",
            "Bed_R:Main Door",
            "--per-pair",
            "1",
            "--mode",
            "unaided",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0 and (out / "trajectories.npz").is_file()
    assert load_dataset(out).manifest["room_file"] == str(room_path("room2").resolve())
    capsys.readouterr()
    negative = tmp_path / "negative.yaml"
    negative.write_text("max_acceleration: -1.0\n")
    for args, words in [
        (["--config", str(negative), "--out", str(tmp_path / "d")], "max_acceleration must be > 0"),
        (["--pairs", "Bed_R:Main Door", "--out", str(out)], "not empty"),
        (["--pairs", "Bed_R:Kitchen", "--out", str(tmp_path / "a")], "Kitchen"),
        (["--pairs", "Bed_R:Bed_R", "--out", str(tmp_path / "b")], "same place"),
        (["--pairs", "Bed_R-Toilet", "--out", str(tmp_path / "c")], "START:GOAL"),
        (
            ["--pairs", "Bed_R:Main Door", "--per-pair", "1", "--resume", "--seed", "9", "--out", str(out)],
            "different settings",
        ),
    ]:
        code = main(["generate", "--room", room, "--no-progress", *args])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("error: ") and err.count("\n") == 1 and words in err, err
    assert not any((tmp_path / name).exists() for name in "abcd")


def test_cli_rejects_an_enclosed_goal(tmp_path, capsys):
    text = """
name: pocket
areas: [{name: room, floor_risk: 1.0, polygon: [[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]}]
furniture:
  - {name: left, kind: cabinet, height: 1.0, support: 1.1, box: {center: [2.55, 3.0], size: [0.1, 1.2]}}
  - {name: right, kind: cabinet, height: 1.0, support: 1.1, box: {center: [3.45, 3.0], size: [0.1, 1.2]}}
  - {name: bottom, kind: cabinet, height: 1.0, support: 1.1, box: {center: [3.0, 2.45], size: [1.0, 0.1]}}
  - {name: top, kind: cabinet, height: 1.0, support: 1.1, box: {center: [3.0, 3.55], size: [1.0, 0.1]}}
walls: []
places:
  - {name: A, start: {pose: [0.5, 0.5, 0.0]}}
  - {name: B, goal: {pose: [3.0, 3.0, 0.0]}}
goal_sets: {A: {B: 1.0}}
"""
    room_file = tmp_path / "pocket.yaml"
    room_file.write_text(text)
    code = main(["generate", "--room", str(room_file), "--no-progress", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "A:B" in err and "no collision-free path" in err
    assert not (tmp_path / "out").exists()


def test_exports(reference_run, tmp_path, capsys):
    out, _ = reference_run
    dataset = load_dataset(out)
    assert main(["export-csv", str(out), "--format", "ethucy", "--out", str(tmp_path / "eth.txt")]) == 0
    agents = ethucy_agents(tmp_path / "eth.txt")
    assert len(agents) == len(dataset)
    np.testing.assert_allclose(agents[0], dataset.trajectory(0).xy, atol=1e-4)
    assert (
        main(["export-csv", str(out), "--format", "points", "--split", "train", "--out", str(tmp_path / "points.csv")])
        == 0
    )
    lines = (tmp_path / "points.csv").read_text().splitlines()
    assert lines[0].startswith("trajectory,task,start,goal,aided,split,t,x,y")
    assert all(",train," in line for line in lines[1:])
    assert len(lines) - 1 == sum(len(dataset.trajectory(k)) for k in dataset.select(split="train"))


def test_killed_cli_run_resumes_to_the_same_result(tmp_path):
    """A real interruption: SIGKILL the command after its first chunk, then --resume."""
    import signal
    import subprocess
    import sys
    import time

    common = [
        "--room",
        str(room_path("room2")),
        "--pairs",
        "Bed_R:Main Door,Bed_R:Toilet,Main Door:Toilet",
        "--per-pair",
        "3",
        "--mode",
        "unaided",
        "--seed",
        "3",
        "--no-progress",
    ]
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    process = subprocess.Popen(
        [sys.executable, "-m", "fallplan", "generate", *common, "--out", str(killed)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while not list((killed / "chunks").glob("chunk_*.npz")) and time.monotonic() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert process.returncode == -signal.SIGKILL
    assert not (killed / "trajectories.npz").exists()
    done = len(list((killed / "chunks").glob("chunk_*.npz")))
    assert 1 <= done < 3
    assert main(["generate", *common, "--resume", "--out", str(killed)]) == 0
    assert main(["generate", *common, "--out", str(whole)]) == 0
    assert sha256(killed / "trajectories.npz") == sha256(whole / "trajectories.npz")
