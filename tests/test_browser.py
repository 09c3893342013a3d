"""An exported replay renders in headless Chromium: a screenshot shows the room's colours."""

import os
import shutil
import subprocess
import tempfile

import numpy as np
import pytest

from fallplan.viz.meshcat import RoomView, record_scenario, start_meshcat, write_replay_html

CHROMIUM = shutil.which("chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--window-size=800,600", "--virtual-time-budget=8000"]


@pytest.fixture(scope="module")
def scenario(room2, bed_r_fields):
    from fallplan.patient import PatientMotionGenerator
    from fallplan.patient.dataset import load_dataset
    from fallplan.robot import RobotMotionPlanner
    from fallplan.sim.scenario import ScenarioConfig, ScenarioRunner

    models, fields, _ = bed_r_fields
    runner = ScenarioRunner(room2, load_dataset(models.parent / "data"), fields, RobotMotionPlanner(room2), PatientMotionGenerator(room2))
    return runner.run(ScenarioConfig("Bed_R", "mean_cvar", seed=2, cem="paper"))


def screenshot(html, png):
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", f"--screenshot={png}", html.as_uri()],
                       check=True, capture_output=True, timeout=120)


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"), reason="Debian's chromium is not installed (.ci/run installs it)")
def test_replay_renders_in_chromium(room2, scenario, tmp_path):
    from PIL import Image  # matplotlib's dependency

    meshcat = start_meshcat()
    assert meshcat.web_url().startswith("http://localhost:")
    record_scenario(RoomView(meshcat, room2, top_view=True), scenario.arrays, [str(g) for g in scenario.arrays["goals"]])
    html = write_replay_html(meshcat, tmp_path / "replay.html")
    assert html.stat().st_size > 1_000_000
    png = tmp_path / "replay.png"
    screenshot(html, png)
    pixels = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert pixels.std() > 20  # not blank

    def share(rgb, tolerance=40):
        return np.mean(np.all(np.abs(pixels - np.array(rgb)) < tolerance, axis=-1))

    assert share((80, 120, 170)) > 0.01  # the bed (blue)
    assert share((110, 140, 90)) > 0.05  # the low-risk floor of the risk map (green)
    assert share((200, 80, 10)) > 0.001  # the robot (orange)
