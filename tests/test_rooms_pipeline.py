"""The whole pipeline on every shipped room: room check, generate, train, simulate every method, replay.

Small settings (one start, a few walks per pair, small GPs) keep it quick; the commands are the
CLI's, run in this process so that each room's Drake objects are built once.
"""

import numpy as np
import pytest
import yaml

from fallplan.cli import main
from fallplan.paths import models_dir
from fallplan.planning.planners import METHODS
from fallplan.room import load_room
from fallplan.room.checks import check_room

ROOM_FILES = sorted((models_dir() / "rooms").glob("*.yaml"))


def test_every_room_is_tested():
    assert {p.stem for p in ROOM_FILES} >= {"room2", "outboard"}


@pytest.mark.parametrize("room_file", ROOM_FILES, ids=lambda p: p.stem)
def test_pipeline_on_every_room(room_file, tmp_path, capsys):
    room = load_room(room_file)
    report = check_room(room)
    assert report.ok, report.errors
    start = next(iter(room.goal_sets))
    pairs = ",".join(f"{start}:{goal}" for goal in room.goal_sets[start])
    data, models = tmp_path / "data", tmp_path / "models"
    generate = ["generate", "--room", str(room_file), "--pairs", pairs, "--per-pair", "5", "--seed", "1"]
    assert main([*generate, "--workers", "2", "--no-progress", "--out", str(data)]) == 0
    assert main(["train", str(data), "--max-points", "80", "--out", str(models)]) == 0
    scores = {}
    for method in METHODS:
        out = tmp_path / "sim" / method
        command = ["simulate", "--room", str(room_file), "--models", str(models), "--start", start]
        assert main([*command, "--method", method, "--seed", "3", "--out", str(out)]) == 0
        summary = yaml.safe_load((out / "scenario.yaml").read_text())
        assert summary["room"] == room.name and summary["patient"]["start"] == start
        assert np.isfinite(summary["scores"]["mean"])
        scores[method] = summary
    assert scores["none"]["handoff"] is None
    assert len({s["patient"]["goal"] for s in scores.values()}) == 1  # the same true patient for every method
    html = tmp_path / "replay.html"
    assert main(["replay", str(tmp_path / "sim" / "mean_cvar"), "--room", str(room_file), "--html", str(html)]) == 0
    assert html.stat().st_size > 10_000
    assert "Traceback" not in capsys.readouterr().err
