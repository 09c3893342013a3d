"""A non-editable install, used from another directory, finds the shipped models."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_models_ship_inside_the_wheel(tmp_path):
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target), str(ROOT)],
        check=True,
        capture_output=True,
    )
    assert (target / "fallplan" / "models" / "package.xml").is_file()
    probe = (
        "import fallplan, fallplan.room as r;"
        "from fallplan.room.scene import build_scene;"
        "room = r.load_room(fallplan.room_path('room2'));"
        "build_scene(room, walker='welded');"
        "print(fallplan.models_dir())"
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = dict(os.environ, PYTHONPATH=str(target))
    result = subprocess.run([sys.executable, "-c", probe], cwd=elsewhere, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()) == target / "fallplan" / "models"
