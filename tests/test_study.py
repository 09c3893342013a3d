"""One protocol over several rooms: the per-room experiments, the table across rooms, bad study configs."""

import csv
import re
from pathlib import Path

import pytest
import yaml

from fallplan.cli import main
from fallplan.sim.study import ROOM_COLUMNS, experiments_of, load_study

HERD_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "herd"
DESIGNS = Path(__file__).resolve().parents[1] / "experiments" / "designs.yaml"


def study_config(folder: Path, **changes) -> Path:
    config = {
        "rooms": [
            {"name": "room2", "room": "room2", "robot_start": "main_door"},
            {"name": "outboard", "room": "outboard", "robot_start": "visitor_corner"},
        ],
        "dataset": {"out": str(folder / "{room}" / "data"), "pairs": "starts", "per_pair": 3, "seed": 2},
        "models": {"out": str(folder / "{room}" / "models"), "max_points": 60},
        "patients": {"out": str(folder / "{room}" / "patients"), "seed": 5},
        "starts": ["Bed_R"],
        "scenarios": 2,
        "methods": ["none", "mean_cvar"],
        "seed": 3,
        **changes,
    }
    path = folder / "study.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def read(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def test_a_study_runs_each_room_and_compares_them(tmp_path, capsys):
    path = study_config(tmp_path)
    out = tmp_path / "out"
    assert main(["experiment", "--config", str(path), "--workers", "2", "--no-progress", "--out", str(out)]) == 0
    for room in ("room2", "outboard"):
        assert "| Bed_R | mean_cvar |" in (out / room / "summary.md").read_text()
        assert {r["method"] for r in read(out / room / "summary.csv")} == {"none", "mean_cvar"}
        manifest = yaml.safe_load((tmp_path / room / "data" / "manifest.yaml").read_text())
        assert all(pair.startswith("Bed_R:") for pair in manifest["pairs"])  # pairs: starts
    rows = read(out / "rooms.csv")
    assert list(rows[0]) == list(ROOM_COLUMNS)
    assert [(r["room"], r["start"], r["robot_start"]) for r in rows] == [
        ("room2", "Bed_R", "main_door"),
        ("outboard", "Bed_R", "visitor_corner"),
    ]
    for row in rows:
        paired = next(
            p
            for p in read(out / row["room"] / "paired.csv")
            if p["method"] == "mean_cvar" and p["baseline"] == "none" and p["statistic"] == "cvar_30"
        )
        assert row["best_method"] == "mean_cvar" and row["best_cvar_reduction"] == paired["difference"]
        none = next(r for r in read(out / row["room"] / "summary.csv") if r["method"] == "none")
        assert row["none_cvar_30"] == none["cvar_30"]
    text = (out / "summary.md").read_text()
    assert "| [outboard](outboard/summary.md) | Bed_R | visitor_corner |" in text
    assert "the study took" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"dataset": {"out": "shared/data"}}, r"dataset\.out: every room needs its own folder"),
        ({"rooms": [{"name": "a", "room": "room2"}, {"name": "a", "room": "outboard"}]}, "used twice"),
        ({"rooms": [{"name": "a", "room": "room2", "blueprint": "x.png"}]}, r"rooms\[0\]: .*exactly one"),
        ({"rooms": [{"name": "a b", "room": "room2"}]}, r"rooms\[0\]: name"),
        ({"rooms": [{"name": "a", "room": "room2", "colour": "red"}]}, r"rooms\[0\]: unknown field 'colour'"),
        ({"rooms": [{"name": "a", "blueprint": "missing.png"}]}, "a: blueprint: no such file"),
        ({"rooms": [{"name": "a", "room": "room2", "starts": ["Attic"]}]}, "rooms: a: .*unknown start 'Attic'"),
        ({"rooms": [{"name": "a", "room": "room2", "robot_start": "roof"}]}, "rooms: a: .*robot_start: unknown"),
        ({"rooms": [{"name": "a", "room": "attic"}]}, "rooms: a: room: no bundled room 'attic'"),
        ({"rooms": []}, "rooms: expected a list"),
        ({"room": "room2"}, "drop 'room'"),
    ],
)
def test_bad_study_configs_exit_2(tmp_path, capsys, change, match):
    path = study_config(tmp_path, **change)
    assert main(["experiment", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and err.count("\n") == 1, err
    assert not (tmp_path / "out" / "rooms.csv").exists()


def test_the_shipped_design_study_reads_every_room(tmp_path, monkeypatch):
    pytest.importorskip("zxingcpp", reason="blueprints need zxing-cpp (pip install 'fallplan[herd]')")
    if not HERD_DIR.is_dir():
        pytest.skip(
            f"the design study's blueprints are not at {HERD_DIR}, where experiments/designs.yaml reads them "
            "(put the project's shared folder beside the checkout, as ../shared)"
        )
    study = load_study(DESIGNS)
    monkeypatch.chdir(tmp_path)
    configs = experiments_of(study, "out")  # relative to the working directory, like --out
    imported = [e.name for e in study.rooms if e.blueprint is not None]
    assert len(imported) == 5 and [c.room_file.stem for c in configs[2:]] == imported
    assert all(c.room_file == tmp_path / "out" / "rooms" / f"{c.room_file.stem}.yaml" for c in configs[2:])
    assert all(c.starts == ("Bed_R", "Bed_L") for c in configs)
