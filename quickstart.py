#!/usr/bin/env python3
"""The README's two commands: ``python3 quickstart.py demo`` and ``python3 quickstart.py test``.

Each creates ``.venv`` beside this file when missing, installs fallplan into it (with the test,
cluster and herd extras) and then runs ``fallplan demo`` or the whole test suite. Extra arguments are passed on.
Needs only Python 3.11+ and pip.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
STAMP = VENV / ".fallplan-installed"


def _python() -> Path:
    return BIN / ("python.exe" if os.name == "nt" else "python")


def _install_fingerprint() -> str:
    return hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()


def ensure_environment() -> None:
    """Create the virtual environment and install fallplan[test,cluster,herd] unless already done."""
    if not _python().exists():
        print(f"creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    if STAMP.exists() and STAMP.read_text() == _install_fingerprint():
        return
    print("installing fallplan and its dependencies (first run only)", flush=True)
    pip = [str(_python()), "-m", "pip", "install", "--disable-pip-version-check", "--quiet"]
    subprocess.run(pip + ["--upgrade", "pip"], check=True)
    subprocess.run(pip + ["-e", f"{ROOT}[test,cluster,herd]"], check=True)
    STAMP.write_text(_install_fingerprint())


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("demo", "test"):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    ensure_environment()
    command, rest = argv[0], argv[1:]
    if command == "demo":
        return subprocess.run([str(BIN / "fallplan"), "demo", *rest], cwd=ROOT).returncode
    return subprocess.run([str(_python()), "-m", "pytest", *rest], cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
