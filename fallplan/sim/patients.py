"""An experiment's patient set: one distinct generated walk per scenario, disjoint from the training walks.

For every start the set holds ``scenarios + spares`` unaided walks, generated with the generator
settings of the training dataset's manifest (the settings the models learned from) but their own
seeds. Walk j of a start has its goal drawn from the start's prior with
``SeedSequence(seed, spawn_key=(start's index in the room's goal sets, j))``, and its own task
seed, so a set for more scenarios begins with the same walks as a smaller one. Scenario i of a
start is the start's i-th walk that solved; the spares stand in for walks that did not. Each
start's walks are a dataset folder ``OUT/<start>/`` (``fallplan generate``'s format).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from fallplan.errors import ConfigError


@dataclass(frozen=True)
class PatientSetConfig:
    """Where the patient set lives and how it is drawn.

    out : folder of the set (one dataset folder per start)
    seed : the set's seed (its walks and goals; keep it apart from the training dataset's)
    spare_fraction : extra walks per start, as a fraction of the scenarios (at least 2)
    """

    out: Path
    seed: int = 1
    spare_fraction: float = 0.1

    def __post_init__(self):
        if not 0 <= self.spare_fraction <= 1:
            raise ConfigError(f"patients: spare_fraction must be in [0, 1], got {self.spare_fraction!r}")

    def walks_per_start(self, scenarios: int) -> int:
        return scenarios + max(2, math.ceil(self.spare_fraction * scenarios))


def folder_name(start: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in start)


def patient_goals(room, start: str, count: int, seed: int) -> list[str]:
    """The goals of the start's first ``count`` walks, each drawn from the start's prior."""
    priors = room.goals_of(start)
    goals = list(priors)
    p = np.array([priors[g] for g in goals], dtype=float)
    key = list(room.goal_sets).index(start)
    return [
        goals[np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key, j))).choice(len(goals), p=p / p.sum())]
        for j in range(count)
    ]


def start_seed(room, start: str, seed: int) -> int:
    key = list(room.goal_sets).index(start)
    return int(np.random.SeedSequence(seed, spawn_key=(2**16, key)).generate_state(1)[0])


def ensure_patients(
    config: PatientSetConfig,
    room_file: Path,
    room,
    starts,
    scenarios: int,
    training,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
) -> dict:
    """Generate the missing per-start patient datasets; returns {start: Dataset}.

    Parameters
    ----------
    training : the training Dataset (its manifest's generator settings are used; its walks must
        not reappear in the set)
    """
    from fallplan.patient.config import GeneratorConfig
    from fallplan.patient.dataset import load_dataset
    from fallplan.patient.generate import generate_dataset

    generator = GeneratorConfig.from_dict(training.manifest.get("generator"))
    count = config.walks_per_start(scenarios)
    sets = {}
    for start in starts:
        folder = Path(config.out) / folder_name(start)
        goals = patient_goals(room, start, count, config.seed)
        pairs = [f"{start}:{g}" for g in goals]
        manifest_path = folder / "manifest.yaml"
        if manifest_path.is_file():
            manifest = yaml.safe_load(manifest_path.read_text())
            if manifest.get("pairs", [])[: len(pairs)] != pairs or manifest.get("room_sha256") != room.sha256:
                raise ConfigError(
                    f"{folder}: patients.out: this patient set was drawn for another room, seed or fewer scenarios"
                    " (use another folder)"
                )
        else:
            generate_dataset(
                room_file,
                folder,
                pairs=",".join(pairs),
                per_pair=1,
                mode="unaided",
                seed=start_seed(room, start, config.seed),
                workers=workers,
                scheduler=scheduler,
                resume=(folder / "run.yaml").is_file(),
                config=generator,
                test_fraction=0.0,
                progress=progress,
            )
        patients = load_dataset(folder)
        solved = len(patients.select(aided=False, start=start))
        if solved < scenarios:
            raise ConfigError(
                f"{folder}: patients: only {solved} of {count} walks from {start!r} solved, {scenarios} needed;"
                " raise patients.spare_fraction"
            )
        _check_disjoint(patients, training, start, folder)
        sets[start] = patients
    return sets


def _check_disjoint(patients, training, start: str, folder: Path) -> None:
    """No walk of the set repeats a training walk (same start point and first steps)."""
    train = [training.trajectory(k).xy[:3] for k in training.select(split="train", aided=False, start=start)]
    if not train:
        return
    heads = np.array([t for t in train if len(t) == 3])
    for k in patients.select(aided=False, start=start):
        xy = patients.trajectory(k).xy[:3]
        if len(xy) == 3 and len(heads) and np.min(np.abs(heads - xy[None]).max(axis=(1, 2))) < 1e-9:
            raise ConfigError(f"{folder}: patients: walk {k} repeats a training walk; use another patients.seed")
