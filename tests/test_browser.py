"""An exported replay renders in headless Chromium: a screenshot shows the room's colours."""

import os
import shutil
import signal
import subprocess
import tempfile

import numpy as np
import pytest

from fallplan.viz.meshcat import (
    RoomView,
    record_scenario,
    start_meshcat,
    write_replay_html,
)

CHROMIUM = shutil.which("chromium")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--window-size=800,600",
    "--virtual-time-budget=8000",
]


@pytest.fixture(scope="module")
def scenario(room2, bed_r_fields):
    from fallplan.patient import PatientMotionGenerator
    from fallplan.patient.dataset import load_dataset
    from fallplan.robot import RobotMotionPlanner
    from fallplan.sim.scenario import ScenarioConfig, ScenarioRunner

    models, fields, _ = bed_r_fields
    runner = ScenarioRunner(
        room2, load_dataset(models.parent / "data"), fields, RobotMotionPlanner(room2), PatientMotionGenerator(room2)
    )
    return runner.run(ScenarioConfig("Bed_R", "mean_cvar", seed=2, cem="paper"))


def screenshot(html, png, attempts=3):
    """Headless Chromium's screenshot; a run that hangs (it happens now and then) is killed and retried."""
    for _ in range(attempts):
        with tempfile.TemporaryDirectory() as profile:
            browser = subprocess.Popen(
                [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", f"--screenshot={png}", html.as_uri()],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
            try:
                if browser.wait(timeout=60) == 0 and png.is_file():
                    return
            except subprocess.TimeoutExpired:
                os.killpg(browser.pid, signal.SIGKILL)
                browser.wait()
    pytest.fail(f"chromium made no screenshot of {html} in {attempts} attempts")


@pytest.mark.skipif(
    CHROMIUM is None and not os.environ.get("CI"), reason="Debian's chromium is not installed (.ci/run installs it)"
)
def test_replay_renders_in_chromium(room2, scenario, tmp_path):
    from PIL import Image  # matplotlib's dependency

    meshcat = start_meshcat()
    assert meshcat.web_url().startswith("http://localhost:")
    record_scenario(
        RoomView(meshcat, room2, top_view=True), scenario.arrays, [str(g) for g in scenario.arrays["goals"]]
    )
    html = write_replay_html(meshcat, tmp_path / "replay.html")
    assert html.stat().st_size > 1_000_000
    png = tmp_path / "replay.png"
    screenshot(html, png)
    pixels = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert pixels.std() > 20  # not blank

    def share(rgb, tolerance):
        return np.mean(np.all(np.abs(pixels - np.array(rgb)) < tolerance, axis=-1))

    # Colours as rendered with Meshcat's default lights (measured on a screenshot of room2).
    assert share((40, 71, 101), 30) > 0.005  # the bed (blue)
    assert share((84, 97, 63), 30) > 0.03  # the low-risk floor of the risk map (green)
    assert share((128, 52, 0), 40) > 0.0005  # the robot (orange)
    shutil.copyfile(png, os.environ.get("FALLPLAN_SCREENSHOT", tmp_path / "kept.png"))


def test_replay_and_view_commands(scenario, tmp_path):
    """`fallplan replay` writes the HTML; `fallplan view` serves on localhost and stops cleanly on Ctrl-C."""
    import sys
    import time

    scenario.save(tmp_path / "run")
    html = tmp_path / "replay.html"
    result = subprocess.run(
        [sys.executable, "-m", "fallplan", "replay", str(tmp_path / "run"), "--html", str(html)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert html.stat().st_size > 1_000_000 and "<html" in html.read_text()[:2000].lower()

    view = subprocess.Popen(
        [sys.executable, "-m", "fallplan", "view", str(tmp_path / "run")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = ""
        deadline = time.time() + 120
        while "Meshcat: http://localhost:" not in line and time.time() < deadline:
            line = view.stdout.readline()
        assert "Meshcat: http://localhost:" in line
        view.send_signal(signal.SIGINT)
        out, _ = view.communicate(timeout=60)
    finally:
        if view.poll() is None:
            view.kill()
    assert view.returncode == 0 and "stopped" in out
