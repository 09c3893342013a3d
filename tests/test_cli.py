"""The fallplan command: room check, riskmap, demo; bad input gives one error line and exit 2."""

import copy
import subprocess
import sys

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fallplan import room_path
from fallplan.cli import main


def run_cli(capsys, *args):
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_error_line(code, err):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err


def test_room_check(capsys):
    code, out, err = run_cli(capsys, "room", "check", str(room_path("room2")))
    assert code == 0 and err == ""
    assert "room 'room2'" in out and "goals from Bed_R: Toilet 0.30, Main Door 0.70" in out


def test_riskmap_equals_the_authors_grid(tmp_path, capsys, reference_dir):
    out_csv, out_png = tmp_path / "map.csv", tmp_path / "map.png"
    code, _out, _ = run_cli(
        capsys, "riskmap", str(room_path("room2")), "--resolution", "0.2", "--out", str(out_csv), "--png", str(out_png)
    )
    assert code == 0
    ours = np.loadtxt(out_csv, delimiter=",")
    theirs = np.loadtxt(reference_dir / "room2_baseline_scores_50x50.csv", delimiter=",")
    assert ours.shape == theirs.shape and np.max(np.abs(ours - theirs)) <= 1e-6
    first_line = out_csv.read_text().splitlines()[0]
    assert first_line.count(",") == 49 and first_line.startswith("0.000000,")
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_riskmap_other_resolution(tmp_path, capsys):
    out_csv = tmp_path / "fine.csv"
    code, _, _ = run_cli(capsys, "riskmap", str(room_path("outboard")), "--resolution", "0.05", "--out", str(out_csv))
    assert code == 0
    assert np.loadtxt(out_csv, delimiter=",").shape == (80, 108)


def test_bad_resolution(tmp_path, capsys):
    with pytest.raises(SystemExit) as caught:
        main(["riskmap", str(room_path("room2")), "--resolution", "-1", "--out", str(tmp_path / "x.csv")])
    assert caught.value.code == 2
    assert "must be > 0" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize(
    "content",
    [b"", b"- a\n- b\n", b"name: [\n", b"\x00\x01\x02\xff garbage", b"name: room\nareas: 3\n"],
    ids=["empty", "list", "invalid-yaml", "binary", "wrong-type"],
)
def test_broken_room_files(tmp_path, capsys, content):
    path = tmp_path / "broken.yaml"
    path.write_bytes(content)
    code, _out, err = run_cli(capsys, "room", "check", str(path))
    assert_one_error_line(code, err)
    assert str(path) in err
    code, _, err = run_cli(capsys, "riskmap", str(path), "--out", str(tmp_path / "map.csv"))
    assert_one_error_line(code, err)
    assert not (tmp_path / "map.csv").exists()


def test_truncated_and_missing_keys(tmp_path, capsys):
    text = room_path("room2").read_text()
    truncated = tmp_path / "truncated.yaml"
    truncated.write_text(text[: len(text) // 2])
    assert_one_error_line(*run_cli(capsys, "room", "check", str(truncated))[::2])
    data = yaml.safe_load(text)
    del data["walls"]
    missing = tmp_path / "missing.yaml"
    missing.write_text(yaml.safe_dump(data))
    code, _, err = run_cli(capsys, "room", "check", str(missing))
    assert_one_error_line(code, err)
    assert "walls: missing required key" in err


def test_subprocess_exit_code_and_no_traceback(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("- not\n- a mapping\n")
    result = subprocess.run(
        [sys.executable, "-m", "fallplan", "room", "check", str(path)], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1
    assert "Traceback" not in result.stderr


def test_a_closed_output_pipe_ends_quietly(tmp_path):
    command = [sys.executable, "-m", "fallplan", "riskmap", str(room_path("room2")), "--out", str(tmp_path / "r.csv")]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    process.stdout.close()  # like `| head -0`: nobody reads what fallplan prints
    err = process.stderr.read()
    assert process.wait() == 141 and err == "", err
    assert (tmp_path / "r.csv").is_file()


def test_demo_runs_the_pipeline_and_a_second_run_reuses_it(tmp_path, capsys):
    demo = tmp_path / "demo"
    code, out, _ = run_cli(capsys, "demo", "--out", str(demo), "--no-progress")
    assert code == 0
    for name in ("replay.html", "riskmap.png", "fall_distribution.png", "summary.md"):
        assert (demo / name).stat().st_size > 1000, name
    summary = (demo / "summary.md").read_text()
    assert all(
        f"| Bed_R | {method} |" in summary for method in ("none", "deterministic", "expected", "cvar", "mean_cvar")
    )
    assert "replay.html" in out
    before = (demo / "experiment" / "points.csv").read_text()
    code, out, _ = run_cli(capsys, "demo", "--out", str(demo), "--no-progress")
    assert code == 0 and (demo / "experiment" / "points.csv").read_text() == before


# -- hypothesis: mutated room files never produce a traceback ---------------------------------

ROOM2_DATA = yaml.safe_load(room_path("room2").read_text())

junk = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=3),
    max_leaves=8,
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            yield from _paths(value, prefix + (index,))


ALL_PATHS = [p for p in _paths(ROOM2_DATA) if p]


@st.composite
def mutated_room_text(draw):
    data = copy.deepcopy(ROOM2_DATA)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(ALL_PATHS))
        parent = data
        try:
            for key in path[:-1]:
                parent = parent[key]
            action = draw(st.sampled_from(["delete", "replace", "number"]))
            if action == "delete":
                del parent[path[-1]]
            elif action == "replace":
                parent[path[-1]] = draw(junk)
            else:
                parent[path[-1]] = draw(st.floats(-20, 20))
        except (KeyError, IndexError, TypeError):
            pass  # an earlier mutation removed or retyped this path
    text = yaml.safe_dump(data, sort_keys=False)
    if draw(st.booleans()):
        cut = draw(st.integers(0, len(text)))
        text = text[:cut] + draw(st.text(max_size=5))
    return text


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=mutated_room_text())
def test_mutated_room_files_never_crash(tmp_path, capsys, text):
    path = tmp_path / "mutated.yaml"
    path.write_text(text)
    code, _out, err = run_cli(capsys, "room", "check", str(path))
    if code != 0:
        assert_one_error_line(code, err)


def test_the_simulate_path_does_not_import_what_only_training_needs():
    """What ``fallplan simulate`` imports to build a scenario runner leaves SciPy's optimizers out (start-up time)."""
    probe = (
        "import sys, fallplan.cli, fallplan.sim.experiment, fallplan.sim.scenario, fallplan.patient, "
        "fallplan.prediction.training, fallplan.robot; "
        "print(sorted(m for m in ('scipy.optimize', 'scipy.spatial', 'fallplan.viz') if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]", result.stdout + result.stderr
