"""The tree passes ``ruff check`` and ``ruff format --check`` (settings in pyproject.toml)."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ruff") is None, reason="ruff is not installed (it comes with the test extra)"
)


def run_ruff(*args):
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args, "--no-cache", str(ROOT)], cwd=ROOT, capture_output=True, text=True
    )


def test_ruff_check_finds_nothing():
    result = run_ruff("check", "--output-format", "concise")
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_format_changes_nothing():
    result = run_ruff("format", "--check")
    assert result.returncode == 0, result.stdout + result.stderr
