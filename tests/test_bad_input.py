"""Bad input everywhere: every command, fed broken versions of every file it reads and out-of-range numbers.

Each case must end in exactly one ``error:`` line on stderr naming the file (or its folder) or the
option, exit code 2, no traceback and nothing written. The cases are generated: every file a
command reads, in every kind of damage (empty, truncated, garbage, and for YAML not-YAML and the
wrong type, for npz unrelated arrays), and every numeric option with values out of its range.
"""

import io
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from fallplan import room_path
from fallplan.cli import main
from fallplan.patient.generate import generate_dataset

PAIRS = "Bed_R:Toilet,Bed_R:Main Door"
MODEL_FILES = (
    "models/models.yaml",
    "models/unaided.yaml",
    "models/unaided.npz",
    "models/aided.yaml",
    "models/aided.npz",
)
DATA_FILES = ("data/manifest.yaml", "data/trajectories.npz")
SCENARIO_FILES = ("scenario/scenario.yaml", "scenario/scenario.npz")

#: command name -> (arguments with {root} and {out}, the files it reads, relative to the root)
COMMANDS = {
    "room check": ("room check {root}/room.yaml", ("room.yaml",)),
    "riskmap": ("riskmap {root}/room.yaml --out {out}", ("room.yaml",)),
    "generate": (
        "generate --room {root}/room.yaml --config {root}/generator.yaml --pairs Bed_R:Toilet --per-pair 1 "
        "--no-progress --out {out}",
        ("room.yaml", "generator.yaml"),
    ),
    "generate --resume": (
        'generate --room {root}/room.yaml --pairs "$PAIRS" --per-pair 3 --no-progress --resume --out {root}/partial',
        ("partial/run.yaml", "partial/chunks/chunk_00000.npz"),
    ),
    "export-csv": ("export-csv {root}/data --out {out}", DATA_FILES),
    "train": ("train {root}/data --room {root}/room.yaml --max-points 20 --out {out}", ("room.yaml", *DATA_FILES)),
    "evaluate-prediction": (
        "evaluate-prediction {root}/models {root}/data --room {root}/room.yaml --out {out}",
        ("room.yaml", *MODEL_FILES, *DATA_FILES),
    ),
    "simulate": (
        "simulate --room {root}/room.yaml --models {root}/models --dataset {root}/data --start Bed_R --method none "
        "--out {out}",
        ("room.yaml", *MODEL_FILES, *DATA_FILES),
    ),
    "experiment": (
        "experiment --config {root}/experiment.yaml --no-progress --out {out}",
        ("experiment.yaml", *MODEL_FILES, *DATA_FILES),
    ),
    "replay": ("replay {root}/scenario --room {root}/room.yaml --html {out}", ("room.yaml", *SCENARIO_FILES)),
    "view": ("view {root}/scenario --room {root}/room.yaml", ("room.yaml", *SCENARIO_FILES)),
}

#: command -> option -> values out of its range (or not numbers)
NUMERIC_OPTIONS = {
    "riskmap {root}/room.yaml --out {out}": {"--resolution": ("0", "-0.2", "nan", "inf", "x")},
    "generate --room {root}/room.yaml --no-progress --out {out}": {
        "--per-pair": ("0", "-3", "1.5", "x"),
        "--seed": ("-1", "0.5", "x"),
        "--workers": ("0", "-2"),
        "--test-fraction": ("-0.1", "1", "1.5", "nan", "x"),
    },
    "train {root}/data --out {out}": {"--max-points": ("0", "-1", "x"), "--seed": ("-1", "x")},
    "evaluate-prediction {root}/models {root}/data --out {out}": {"--field-resolution": ("0", "-1", "nan", "inf")},
    "simulate --room {root}/room.yaml --models {root}/models --start Bed_R --out {out}": {"--seed": ("-1", "x")},
    "experiment --config {root}/experiment.yaml --out {out}": {"--scenarios": ("0", "-1", "x"), "--workers": ("0",)},
    "view {root}/scenario": {"--port": ("-1", "65536", "x")},
    "demo --out {out}": {"--workers": ("0", "-1")},
}


def _damaged(path: Path, kind: str) -> bytes:
    data = path.read_bytes()
    return {
        "empty": lambda: b"",
        "truncated": lambda: data[: len(data) // 2],
        "garbage": lambda: bytes(np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8)),
        "not-yaml": lambda: b"name: [unclosed, list\n  - : :\n",
        "wrong-type": lambda: b"- just\n- a list\n",
        "other-arrays": lambda: _npz_bytes(unrelated=np.arange(3)),
    }[kind]()


def _npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _kinds(name: str):
    common = ("empty", "truncated", "garbage")
    return common + (("not-yaml", "wrong-type") if name.endswith(".yaml") else ("other-arrays",))


FILE_CASES = [
    pytest.param(command, name, kind, id=f"{command}:{name}:{kind}")
    for command, (_, files) in COMMANDS.items()
    for name in files
    for kind in _kinds(name)
]
NUMBER_CASES = [
    pytest.param(command, option, value, id=f"{command.split()[0]}:{option}={value}")
    for command, options in NUMERIC_OPTIONS.items()
    for option, values in options.items()
    for value in values
]


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    """A small valid set of every file the commands read: room, configs, dataset, models, scenario, partial run."""
    root = tmp_path_factory.mktemp("valid")
    shutil.copy(room_path("room2"), root / "room.yaml")
    (root / "generator.yaml").write_text("dt: 0.5\njitter: 0.05\n")
    pairs = ["--pairs", PAIRS, "--no-progress"]
    assert (
        main(["generate", "--room", str(root / "room.yaml"), *pairs, "--per-pair", "3", "--out", str(root / "data")])
        == 0
    )
    assert main(["train", str(root / "data"), "--max-points", "20", "--out", str(root / "models")]) == 0
    simulate = ["simulate", "--room", str(root / "room.yaml"), "--models", str(root / "models"), "--start", "Bed_R"]
    assert main([*simulate, "--method", "none", "--out", str(root / "scenario")]) == 0
    experiment = {
        "room": "./room.yaml",
        "dataset": {"out": "data"},
        "models": {"out": "models"},
        "starts": ["Bed_R"],
        "scenarios": 1,
        "methods": ["none"],
    }
    (root / "experiment.yaml").write_text(yaml.safe_dump(experiment))
    generate_dataset(root / "room.yaml", root / "partial", pairs=PAIRS, per_pair=3, progress=False, stop_after_chunks=1)
    assert (root / "partial" / "chunks" / "chunk_00000.npz").is_file()
    return root


def _listing(root: Path) -> dict:
    return {p.relative_to(root): p.stat().st_mtime_ns for p in root.rglob("*")}


def _run(argv: list[str], capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as stop:
        code = stop.code
    captured = capsys.readouterr()
    return code, captured.err


def _assert_one_error(code, err, *names):
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    assert any(name in lines[0] for name in names), (names, err)


@pytest.mark.parametrize(("command", "name", "kind"), FILE_CASES)
def test_broken_files(valid, tmp_path, capsys, command, name, kind):
    root = tmp_path / "case"
    shutil.copytree(valid, root)
    target = root / name
    target.write_bytes(_damaged(target, kind))
    before = _listing(root)
    out = tmp_path / "out"
    template, _ = COMMANDS[command]
    argv = shlex.split(template.format(root=root, out=out).replace("$PAIRS", PAIRS))
    code, err = _run(argv, capsys)
    _assert_one_error(code, err, str(target), str(target.parent))
    assert not out.exists(), "nothing may be written"
    assert _listing(root) == before


@pytest.mark.parametrize(("command", "option", "value"), NUMBER_CASES)
def test_out_of_range_numbers(valid, tmp_path, capsys, command, option, value):
    out = tmp_path / "out"
    argv = [*command.format(root=valid, out=out).split(), option, value]
    code, err = _run(argv, capsys)
    _assert_one_error(code, err, option)
    assert not out.exists()


def test_the_cases_cover_every_command():
    commands = {c.split()[0] for c in COMMANDS} | {c.split()[0] for c in NUMERIC_OPTIONS}
    assert commands >= {"room", "riskmap", "generate", "export-csv", "train", "evaluate-prediction", "simulate"}
    assert commands >= {"experiment", "replay", "view", "demo"}
    assert len(FILE_CASES) + len(NUMBER_CASES) > 200
