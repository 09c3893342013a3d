"""The benchmarks track themselves: each writes its figures as JSON, and a run is set beside the previous one."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def _figures_module():
    spec = importlib.util.spec_from_file_location("figures", BENCHMARKS / "figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("script", sorted(p.name for p in BENCHMARKS.glob("bench_*.py")))
def test_every_benchmark_takes_a_json_file(script):
    shown = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), "--help"], capture_output=True, text=True, timeout=120
    )
    assert shown.returncode == 0, shown.stderr
    assert "--json FILE" in shown.stdout


def test_a_run_is_printed_beside_the_previous_one_and_a_regression_is_marked(tmp_path):
    figures = _figures_module()
    old, new = figures.Figures("bench_example"), figures.Figures("bench_example")
    old.add("solve p50", 0.10, "s")
    new.add("solve p50", 0.20, "s")
    old.add("solved", 50, "of 54", lower_is_better=False)
    new.add("solved", 52, "of 54", lower_is_better=False)
    new.add("a new figure", 1.0)
    old.write(tmp_path / "old.json")
    new.write(tmp_path / "new.json")

    record = json.loads((tmp_path / "new.json").read_text())
    assert record["benchmark"] == "bench_example" and len(record["machine"]["load_average"]) == 3
    table = figures.compare(record, json.loads((tmp_path / "old.json").read_text())).splitlines()
    rows = {line.split("  ")[0]: line for line in table[2:]}
    assert "+100%" in rows["solve p50"] and rows["solve p50"].endswith("<-- worse")
    assert "worse" not in rows["solved"]
    assert "a new figure" in table[-1] and "worse" not in table[-1]
