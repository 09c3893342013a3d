"""The patient dataset on disk: ``trajectories.npz`` (ragged arrays) and ``manifest.yaml``.

``trajectories.npz`` holds no object arrays. Samples of all trajectories are concatenated;
trajectory k owns rows ``offsets[k]:offsets[k + 1]`` of ``t, x, y, heading, speed, turn_rate,
activity``. Per trajectory: ``task`` (index in the run's task list), ``start`` and ``goal``
(indices into ``place_names``), ``aided``, ``split`` (0 train, 1 test), ``max_speed`` and
``support_weight``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from fallplan.errors import FallplanError
from fallplan.io import atomic_path, read_npz, read_yaml
from fallplan.patient.config import GeneratorConfig
from fallplan.trajectory import Trajectory

SAMPLE_FIELDS = ("t", "x", "y", "heading", "speed", "turn_rate", "activity")
TRAJECTORY_FIELDS = ("task", "start", "goal", "aided", "split", "max_speed", "support_weight")
TRAIN, TEST = 0, 1


def pack(records: list[dict], place_names: list[str]) -> dict[str, np.ndarray]:
    """Arrays of a list of ``{"task", "trajectory", "split"}`` records, in the given order."""
    index = {name: k for k, name in enumerate(place_names)}
    trajectories = [r["trajectory"] for r in records]
    lengths = np.array([len(tr) for tr in trajectories], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)

    def cat(values, dtype):
        return np.concatenate(values).astype(dtype) if values else np.zeros(0, dtype)

    return {
        "place_names": np.array(place_names, dtype="U64"),
        "offsets": offsets,
        "t": cat([tr.t for tr in trajectories], np.float64),
        "x": cat([tr.xy[:, 0] for tr in trajectories], np.float64),
        "y": cat([tr.xy[:, 1] for tr in trajectories], np.float64),
        "heading": cat([tr.heading for tr in trajectories], np.float64),
        "speed": cat([tr.speed for tr in trajectories], np.float64),
        "turn_rate": cat([tr.turn_rate for tr in trajectories], np.float64),
        "activity": cat([tr.activity for tr in trajectories], np.int8),
        "task": np.array([r["task"] for r in records], dtype=np.int64),
        "start": np.array([index[tr.start] for tr in trajectories], dtype=np.int16),
        "goal": np.array([index[tr.goal] for tr in trajectories], dtype=np.int16),
        "aided": np.array([tr.aided for tr in trajectories], dtype=bool),
        "split": np.array([r["split"] for r in records], dtype=np.int8),
        "max_speed": np.array([tr.metadata["max_speed"] for tr in trajectories], dtype=np.float64),
        "support_weight": np.array([tr.metadata["support_weight"] for tr in trajectories], dtype=np.float64),
    }


def write_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Save arrays as an uncompressed npz, atomically."""
    with atomic_path(path, suffix=".npz") as temporary, open(temporary, "wb") as handle:
        np.savez(handle, **arrays)


def read_arrays(path: Path) -> dict[str, np.ndarray]:
    return read_npz(path)


@dataclass
class Dataset:
    """A generated patient dataset, read back from its folder.

    Attributes
    ----------
    arrays : dict of numpy arrays (see the module docstring)
    manifest : dict, the parsed ``manifest.yaml``
    """

    arrays: dict[str, np.ndarray]
    manifest: dict
    path: Path

    def __len__(self) -> int:
        return len(self.arrays["task"])

    @property
    def place_names(self) -> list[str]:
        return [str(name) for name in self.arrays["place_names"]]

    def trajectory(self, k: int) -> Trajectory:
        a = self.arrays
        rows = slice(a["offsets"][k], a["offsets"][k + 1])
        names = self.place_names
        return Trajectory(
            t=a["t"][rows],
            xy=np.column_stack([a["x"][rows], a["y"][rows]]),
            heading=a["heading"][rows],
            speed=a["speed"][rows],
            turn_rate=a["turn_rate"][rows],
            activity=a["activity"][rows],
            start=names[a["start"][k]],
            goal=names[a["goal"][k]],
            aided=bool(a["aided"][k]),
            metadata={
                "task": int(a["task"][k]),
                "split": "test" if a["split"][k] == TEST else "train",
                "max_speed": float(a["max_speed"][k]),
                "support_weight": float(a["support_weight"][k]),
            },
        )

    def select(
        self, split: str | None = None, aided: bool | None = None, goal: str | None = None, start: str | None = None
    ) -> list[int]:
        """Indices of the trajectories matching every given filter."""
        a = self.arrays
        keep = np.ones(len(self), dtype=bool)
        if split is not None:
            if split not in ("train", "test"):
                raise FallplanError(f"split must be 'train' or 'test', got {split!r}")
            keep &= a["split"] == (TEST if split == "test" else TRAIN)
        if aided is not None:
            keep &= a["aided"] == aided
        names = self.place_names
        for field_name, value in (("goal", goal), ("start", start)):
            if value is not None:
                keep &= a[field_name] == (names.index(value) if value in names else -1)
        return [int(k) for k in np.flatnonzero(keep)]

    def trajectories(self, **filters) -> list[Trajectory]:
        return [self.trajectory(k) for k in self.select(**filters)]


def load_dataset(directory: str | Path) -> Dataset:
    """Read ``trajectories.npz`` and ``manifest.yaml`` from a dataset folder."""
    directory = Path(directory)
    npz, manifest_path = directory / "trajectories.npz", directory / "manifest.yaml"
    for path in (npz, manifest_path):
        if not path.is_file():
            raise FallplanError(f"{directory}: not a dataset folder ({path.name} is missing)")
    manifest = read_yaml(manifest_path, "the dataset manifest")
    _check_manifest(manifest, manifest_path)
    arrays = read_arrays(npz)
    missing = [k for k in ("offsets",) + SAMPLE_FIELDS + TRAJECTORY_FIELDS if k not in arrays]
    if missing:
        raise FallplanError(f"{npz}: missing arrays {missing}")
    return Dataset(arrays, manifest, directory)


MANIFEST_KEYS = ("room_file", "room_sha256", "seed", "generator", "counts", "split")


def _check_manifest(manifest: dict, path: Path) -> None:
    """A manifest as ``fallplan generate`` writes it: its keys, and a generator section that is whole."""
    missing = [key for key in MANIFEST_KEYS if key not in manifest]
    if missing:
        raise FallplanError(f"{path}: missing {missing} (truncated, or not written by fallplan generate)")
    generator = manifest["generator"]
    required = {f.name for f in fields(GeneratorConfig)} - {"style"}  # the default style is not written
    absent = sorted(required - set(generator)) if isinstance(generator, dict) else sorted(required)
    if absent:
        raise FallplanError(f"{path}: generator: missing {absent} (truncated, or not written by fallplan generate)")
    try:
        GeneratorConfig.from_dict(generator)
    except FallplanError as error:
        raise FallplanError(f"{path}: {error}") from None
