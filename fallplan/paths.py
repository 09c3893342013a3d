"""Where fallplan's shipped models (rooms, robot, walker) live.

In a wheel, ``models/`` is installed as ``fallplan/models``; in a source checkout it is the
top-level ``models/`` folder beside the package.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def models_dir() -> Path:
    """The folder holding ``package.xml`` of the ``fallplan`` Drake package."""
    for candidate in (_PACKAGE_DIR / "models", _PACKAGE_DIR.parent / "models"):
        if (candidate / "package.xml").is_file():
            return candidate
    raise FileNotFoundError(f"fallplan models not found next to {_PACKAGE_DIR}; reinstall fallplan")


def room_path(name: str) -> Path:
    """Path of a bundled room file, e.g. ``room_path("room2")``."""
    path = models_dir() / "rooms" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (models_dir() / "rooms").glob("*.yaml"))
        raise FileNotFoundError(f"no bundled room {name!r} (bundled: {', '.join(known)})")
    return path
