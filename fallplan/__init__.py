"""fallplan: risk-aware walker delivery to prevent patient falls, on Drake.

Implements Sabbagh Novin, Yazdani, Merryweather and Hermans, "Risk-Aware Decision Making for
Service Robots to Minimize Risk of Patient Falls in Hospitals" (ICRA 2021).
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("fallplan")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+source"

from fallplan.paths import models_dir, room_path

__all__ = ["__version__", "models_dir", "room_path"]
