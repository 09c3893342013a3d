"""Every example runs, in order, on its small settings, and writes what it says."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
OUTPUTS = {
    "01_room_and_fall_risk.py": ["riskmap.png"],
    "02_generate_patient_dataset.py": ["dataset/manifest.yaml"],
    "03_train_and_predict.py": ["models/models.yaml", "prediction.npz"],
    "04_plan_intervention.py": ["decision.txt"],
    "05_closed_loop_meshcat.py": ["scenario/scenario.yaml", "replay.html"],
    "06_drake_diagram.py": ["diagram/scenario.npz", "diagram/scenario.yaml"],
}


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return tmp_path_factory.mktemp("examples") / "example-out"


@pytest.mark.parametrize("name", sorted(OUTPUTS))
def test_example(name, out):
    env = dict(os.environ, MPLBACKEND="Agg")
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / name), "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip()
    for relative in OUTPUTS[name]:
        assert (out / relative).is_file(), relative
