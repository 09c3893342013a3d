"""The paper's experiment: many closed-loop scenarios per start and method, tables of the outcome.

An experiment config (YAML, e.g. ``experiments/paper.yaml``) names the room, the dataset and the
models (built and cached when missing), the patient set (generated when missing,
:mod:`fallplan.sim.patients`), the patient starts, the number of scenarios per start, the
methods, the seed and the scenario settings. Its sections are the dataclasses they configure
(:class:`DatasetConfig` with the :class:`GeneratorConfig`, :class:`ModelsConfig`,
:class:`PatientSetConfig`, :class:`ScenarioSettings` with the :class:`ObjectiveConfig`, its
:class:`HandoffRule` and the :class:`ReplanConfig`), read by one loader, :func:`load_experiment`,
with their defaults and one-line errors that name the file and the field.

Scenario i of a start gets the same seed and the same true patient for every method (common
random numbers), derived with ``SeedSequence`` from the experiment seed, so results do not depend
on the number of workers. With a patient set, scenario i of a start is the set's i-th walk of that
start, a distinct patient per scenario. Each scenario is saved under
``DIR/scenarios/START/NNN/METHOD/`` as soon as it ends; a rerun skips finished ones (resume).
"""

from __future__ import annotations

import csv
import io
import time
import types
import typing
from concurrent.futures import Executor
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fallplan import risk
from fallplan.errors import ConfigError
from fallplan.io import atomic_path, read_yaml
from fallplan.parallel import make_executor
from fallplan.paths import room_path
from fallplan.patient.config import GeneratorConfig
from fallplan.planning.handoff_rule import AUTHORS_REACH_M, DEFAULT_REACH_M, HandoffRule  # noqa: F401 - config types
from fallplan.planning.objective import ObjectiveConfig
from fallplan.planning.planners import METHODS
from fallplan.room.spec import load_room
from fallplan.sim.patients import PatientSetConfig, ensure_patients
from fallplan.sim.replan import ReplanConfig
from fallplan.sim.scenario import ScenarioConfig, ScenarioResult

SUMMARY_COLUMNS = (
    "start",
    "method",
    "scenarios",
    "points",
    "mean",
    "mean_low",
    "mean_high",
    "cvar_30",
    "cvar_low",
    "cvar_high",
    "handoff_rate",
    "failed_handoffs",
    "time_to_handoff_s",
    "target_changes",
    "robot_path_m",
    "latency_p50_ms",
    "latency_p95_ms",
)
#: Wall-clock columns: they differ between runs, everything else repeats exactly.
TIMING_COLUMNS = ("latency_p50_ms", "latency_p95_ms")
PAIRED_COLUMNS = ("start", "method", "baseline", "statistic", "difference", "low", "high")
POINT_COLUMNS = ("start", "scenario", "method", "t", "x", "y", "score", "aided")
BOOTSTRAP_RESAMPLES = 1000
#: Named values a config may give instead of a number.
NAMED_VALUES = {"reach_m": {"authors": AUTHORS_REACH_M, "default": DEFAULT_REACH_M}}


@dataclass(frozen=True)
class DatasetConfig:
    """The training dataset (``fallplan generate``'s settings); generated when ``out`` has none.

    ``pairs`` is ``"all"`` (every start-goal pair of the room), ``"starts"`` (the experiment's starts
    to each of their goals) or ``"START:GOAL,START:GOAL"``.
    """

    out: Path
    pairs: str = "all"
    per_pair: int = 20
    mode: str = "both"
    seed: int = 0
    test_fraction: float = 0.2
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)


@dataclass(frozen=True)
class ModelsConfig:
    """The motion models (``fallplan train``'s settings and defaults); trained when ``out`` has none."""

    out: Path
    max_points: int = 600
    prior_mean: str = "zero"
    seed: int = 0
    validation_fraction: float = 0.2


@dataclass(frozen=True)
class ScenarioSettings:
    """What every scenario of the experiment shares (see :class:`ScenarioConfig`)."""

    robot_start: str | None = None
    cem: str = "paper"
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    replan: ReplanConfig = field(default_factory=ReplanConfig)

    def scenario(self, start: str, method: str, seed: int, patient: int | None = None) -> ScenarioConfig:
        return ScenarioConfig(
            start,
            method,
            seed=seed,
            robot_start=self.robot_start,
            cem=self.cem,
            patient=patient,
            objective=self.objective,
            replan=self.replan,
        )


@dataclass(frozen=True)
class ExperimentConfig:
    room_file: Path
    dataset: DatasetConfig
    models: ModelsConfig
    starts: tuple[str, ...]
    scenarios: int = 20
    methods: tuple[str, ...] = ("none", "deterministic", "expected", "cvar", "mean_cvar")
    seed: int = 0
    patients: PatientSetConfig | None = None
    scenario: ScenarioSettings = field(default_factory=ScenarioSettings)

    @property
    def dataset_dir(self) -> Path:
        return self.dataset.out

    @property
    def models_dir(self) -> Path:
        return self.models.out

    def scenario_seed(self, start_index: int, scenario: int) -> int:
        return int(np.random.SeedSequence(self.seed, spawn_key=(start_index, scenario)).generate_state(1)[0])

    def scenario_config(self, start_index: int, scenario: int, method: str) -> ScenarioConfig:
        patient = scenario if self.patients is not None else None
        return self.scenario.scenario(
            self.starts[start_index], method, self.scenario_seed(start_index, scenario), patient
        )


def load_experiment(path: str | Path, scenarios: int | None = None) -> ExperimentConfig:
    """Read and check an experiment config; relative paths are relative to the config's folder.

    ``scenarios`` overrides the config's number of scenarios per start.
    """
    path = Path(path)
    data = read_experiment_file(path)
    if "rooms" in data:
        raise ConfigError(f"{path}: rooms: a config over several rooms is read by fallplan.sim.study.load_study")
    room_file = resolve_room(path, data.pop("room", "room2"), "room")
    return experiment_from_data(path, data, room_file, scenarios)


def resolve_room(path: Path, value, where: str) -> Path:
    """A config's room: a bundled room's name, or a room file's path relative to the config."""
    if not isinstance(value, str):
        raise ConfigError(f"{path}: {where}: expected a room name or a path, got {value!r}")
    if "/" in value or value.endswith(".yaml"):
        return (path.parent / value).resolve()
    try:
        return room_path(value)
    except FileNotFoundError as error:
        raise ConfigError(f"{path}: {where}: {error}") from None


def read_experiment_file(path: Path) -> dict:
    """The experiment config's top-level mapping."""
    if not path.is_file():
        raise ConfigError(f"{path}: no such experiment config")
    return dict(read_yaml(path, "the experiment config"))


def experiment_from_data(path: Path, data: dict, room_file: Path, scenarios: int | None = None) -> ExperimentConfig:
    """Build and check the config of one room from the YAML mapping ``data`` (without its ``room``)."""
    if "room_file" in data:
        raise ConfigError(f"{path}: unknown field 'room_file' (the room is 'room')")
    if scenarios is not None:
        data = {**data, "scenarios": scenarios}
    for name in ("dataset", "models"):
        if not isinstance(data.get(name), dict) or "out" not in data[name]:
            raise ConfigError(f"{path}: {name}.out: missing (the folder that holds or will hold the {name})")
    config = ConfigReader(path).build(ExperimentConfig, {**data, "room_file": str(room_file)}, "")
    _check_against_room(config, path)
    return config


class ConfigReader:
    """Builds nested frozen dataclasses from YAML mappings, checking names and types."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, where: str, message: str):
        raise ConfigError(f"{self.path}: {where}: {message}" if where else f"{self.path}: {message}")

    def build(self, cls, data, where: str):
        if cls is GeneratorConfig:
            try:
                return GeneratorConfig.from_dict(data)
            except ConfigError as error:
                self.fail(where, str(error))
        if not isinstance(data, dict):
            self.fail(where, f"expected a mapping, got {data!r}")
        hints = typing.get_type_hints(cls)
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            self.fail(where, f"unknown field {unknown[0]!r} (known: {', '.join(names)})")
        values = {name: self.value(hints[name], data[name], _join(where, name)) for name in names if name in data}
        try:
            return cls(**values)
        except (ConfigError, TypeError) as error:
            self.fail(where, str(error))

    def value(self, kind, value, where: str):
        name = where.rsplit(".", 1)[-1]
        if isinstance(value, str) and value in NAMED_VALUES.get(name, {}):
            return NAMED_VALUES[name][value]
        origin, arguments = typing.get_origin(kind), typing.get_args(kind)
        if origin in (typing.Union, types.UnionType):
            if value is None and type(None) in arguments:
                return None
            options = [a for a in arguments if a is not type(None)]
            return self.value(options[0], value, where)
        if origin is tuple:
            if not isinstance(value, (list, tuple)):
                self.fail(where, f"expected a list, got {value!r}")
            return tuple(self.value(arguments[0], v, where) for v in value)
        if is_dataclass(kind):
            return self.build(kind, value, where)
        if kind is Path:
            if not isinstance(value, str):
                self.fail(where, f"expected a path, got {value!r}")
            return (self.path.parent / value).resolve()
        if kind is bool:
            if not isinstance(value, bool):
                self.fail(where, f"expected true or false, got {value!r}")
            return value
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(where, f"expected an integer, got {value!r}")
            return value
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(where, f"expected a number, got {value!r}")
            return float(value)
        if kind is str and not isinstance(value, str):
            self.fail(where, f"expected a string, got {value!r}")
        return value


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def _check_against_room(config: ExperimentConfig, path: Path) -> None:
    room = load_room(config.room_file)
    if config.scenarios < 1:
        raise ConfigError(f"{path}: scenarios: must be >= 1, got {config.scenarios}")
    if not config.starts:
        raise ConfigError(f"{path}: starts: name at least one patient start")
    for start in config.starts:
        if start not in room.goal_sets:
            raise ConfigError(f"{path}: starts: unknown start {start!r}; {room.name} has {', '.join(room.goal_sets)}")
    for method in config.methods:
        if method not in METHODS:
            raise ConfigError(f"{path}: methods: unknown method {method!r}; choose from {', '.join(METHODS)}")
    robot_start = config.scenario.robot_start
    if robot_start is not None and robot_start not in [s.name for s in room.robot_starts]:
        raise ConfigError(f"{path}: scenario.robot_start: unknown {robot_start!r}")
    try:
        config.scenario.scenario(config.starts[0], config.methods[0], 0)
    except ConfigError as error:
        raise ConfigError(f"{path}: scenario: {error}") from None


def ensure_models(
    config: ExperimentConfig, workers: int = 1, scheduler: str | None = None, progress: bool = True
) -> dict:
    """Generate the dataset and train the models when they are missing; check they belong to the room."""
    from fallplan.patient.dataset import load_dataset
    from fallplan.patient.generate import generate_dataset

    room = load_room(config.room_file)
    timings = {}
    if not (config.dataset_dir / "manifest.yaml").is_file():
        began = time.perf_counter()
        resume = (config.dataset_dir / "run.yaml").is_file()
        pairs = config.dataset.pairs
        if pairs == "starts":
            pairs = ",".join(f"{start}:{goal}" for start in config.starts for goal in room.goal_sets[start])
        generate_dataset(
            config.room_file,
            config.dataset_dir,
            workers=workers,
            scheduler=scheduler,
            resume=resume,
            progress=progress,
            pairs=pairs,
            per_pair=config.dataset.per_pair,
            mode=config.dataset.mode,
            seed=config.dataset.seed,
            test_fraction=config.dataset.test_fraction,
            config=config.dataset.generator,
        )
        timings["dataset_s"] = time.perf_counter() - began
    dataset = load_dataset(config.dataset_dir)
    if dataset.manifest.get("room_sha256") != room.sha256:
        raise ConfigError(
            f"{config.dataset_dir}: the dataset was generated for another room "
            f"(room hash differs from {config.room_file})"
        )
    if not (config.models_dir / "models.yaml").is_file():
        began = time.perf_counter()
        train_room_models(dataset, room, config.models)
        timings["models_s"] = time.perf_counter() - began
    check_models_room(config.models_dir, room)
    if config.patients is not None:
        began = time.perf_counter()
        ensure_patients(
            config.patients,
            config.room_file,
            room,
            config.starts,
            config.scenarios,
            dataset,
            workers,
            scheduler,
            progress,
        )
        timings["patients_s"] = time.perf_counter() - began
    return timings


def train_room_models(dataset, room, models: ModelsConfig) -> dict:
    """Train and save the motion models of ``room`` on ``dataset`` with ``models``' settings
    (what ``fallplan train`` does); returns the model folder's description."""
    from fallplan.prediction.training import train_models

    return train_models(
        dataset,
        {p.name: p.goal.pose.xy for p in room.places if p.goal is not None},
        models.out,
        max_points=models.max_points,
        prior_mean=models.prior_mean,
        seed=models.seed,
        validation_fraction=models.validation_fraction,
        bounds=room.bounds,
        room=room,
    )


def check_models_room(models_dir: str | Path, room) -> dict:
    """The model folder's description, after checking its room hash against ``room``'s."""
    path = Path(models_dir) / "models.yaml"
    if not path.is_file():
        raise ConfigError(f"{models_dir}: not a model folder (models.yaml is missing)")
    description = read_yaml(path, "the model description")
    if description.get("room_sha256") != room.sha256:
        raise ConfigError(f"{path}: room_sha256: the models were trained for another room than {room.source}")
    return description


# One runner per worker process: the plant, the reach lattice and the fields are built once.
_RUNNERS: dict = {}


def make_runner(room_file: str, dataset_dir: str, models_dir: str, patients_dir: str | None = None):
    """A ScenarioRunner for these files, built once per process.

    The aided continuations use the generator settings of the dataset's manifest; ``patients_dir``
    is a patient set's folder (one dataset per start, :mod:`fallplan.sim.patients`).
    """
    key = (room_file, dataset_dir, models_dir, patients_dir)
    if key not in _RUNNERS:
        from fallplan.patient import PatientMotionGenerator
        from fallplan.patient.dataset import load_dataset
        from fallplan.prediction.training import load_fields, load_models
        from fallplan.robot import RobotMotionPlanner
        from fallplan.sim.scenario import ScenarioRunner

        room = load_room(room_file)
        _, models = load_models(models_dir)
        lower, upper = room.bounds
        fields = load_fields(models_dir, models, lower, upper)
        dataset = load_dataset(dataset_dir)
        generator = PatientMotionGenerator(room, GeneratorConfig.from_dict(dataset.manifest.get("generator")))
        patients = None
        if patients_dir is not None:
            from fallplan.sim.patients import folder_name

            patients = {
                start: load_dataset(Path(patients_dir) / folder_name(start))
                for start in room.goal_sets
                if (Path(patients_dir) / folder_name(start) / "manifest.yaml").is_file()
            }
        _RUNNERS[key] = ScenarioRunner(room, dataset, fields, RobotMotionPlanner(room), generator, patients=patients)
    return _RUNNERS[key]


def run_task(
    room_file: str, dataset_dir: str, models_dir: str, patients_dir: str | None, scenario: ScenarioConfig, out_dir: str
) -> ScenarioResult:
    """Run one scenario in this process and save it in ``out_dir``; returns the result as saved.

    The result comes back as loading the saved folder would give it (the summary through
    :func:`as_loaded`, the arrays as ``np.savez`` stores them), so that tables made from returned
    results equal tables made from the folders.
    """
    runner = make_runner(room_file, dataset_dir, models_dir, patients_dir)
    result = runner.run(scenario)
    result.save(out_dir)
    return ScenarioResult(
        as_loaded(result.summary), {key: np.asanyarray(value) for key, value in result.arrays.items()}
    )


def run_tasks(tasks: list[tuple]) -> list[ScenarioResult]:
    """Run several :func:`run_task` tasks one after another in this process; returns their results."""
    return [run_task(*task) for task in tasks]


def as_loaded(value):
    """A saved summary's value as ``yaml.safe_load`` reads it back: tuples become lists, the rest stays."""
    if isinstance(value, dict):
        return {key: as_loaded(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [as_loaded(item) for item in value]
    return value


def scenario_dir(out: Path, start: str, index: int, method: str) -> Path:
    return out / "scenarios" / start / f"{index:03d}" / method


def run_experiment(
    config: ExperimentConfig, out: str | Path, workers: int = 1, scheduler: str | None = None, progress: bool = True
) -> dict:
    """Run every (start, scenario, method) not yet saved under ``out``, then write the tables."""
    out = Path(out)
    timings = ensure_models(config, workers, scheduler, progress)
    tasks = []
    # Scenario by scenario across the starts: an interrupted run leaves the first scenarios of every start.
    for i in range(config.scenarios):
        for s, start in enumerate(config.starts):
            for method in config.methods:
                folder = scenario_dir(out, start, i, method)
                if (folder / "scenario.yaml").is_file():
                    continue
                scenario = config.scenario_config(s, i, method)
                patients = None if config.patients is None else str(config.patients.out)
                tasks.append(
                    (
                        str(config.room_file),
                        str(config.dataset_dir),
                        str(config.models_dir),
                        patients,
                        scenario,
                        str(folder),
                    )
                )
    began = time.perf_counter()
    results = {}
    with make_executor(workers, scheduler) as executor:
        groups = task_groups(tasks, config)
        futures = [executor.submit(run_tasks, group) for group in groups]
        with tqdm(total=len(tasks), desc="scenarios", unit="run", disable=not progress) as bar:
            for group, future in zip(groups, futures):
                results.update((task[5], result) for task, result in zip(group, future.result()))
                bar.update(len(group))
        timings["scenarios_s"] = time.perf_counter() - began
        timings["scenarios_run"] = len(tasks)
        write_tables(config, out, results, executor)
    return timings


#: A scenario's relative cost per step of its patient's walk, by method (CEM methods replan with ~2,300 evaluations).
METHOD_COST = {"none": 0.05, "deterministic": 0.4}


def task_groups(tasks: list[tuple], config: ExperimentConfig) -> list[list[tuple]]:
    """The tasks as the jobs a worker runs: one scenario's methods together, the costliest jobs first.

    The methods that bring the walker share one job per (start, scenario): their patient and
    seed are the same, so hand-offs at the same observation reuse one aided walk (see
    :meth:`ScenarioRunner._continue_aided`), which needs them in one process. "none" runs alone.
    Jobs keep the scenario indices' order, so an interrupted run still leaves the first
    scenarios of every start; within one index the costliest come first, so at the end of the
    run no worker waits long for another. A task's cost is its method's (:data:`METHOD_COST`,
    1 for a CEM method) times the steps of its patient's walk when there is a patient set. The
    grouping decides nothing about a result: every scenario has its own seed and folder.
    """
    steps = _patient_steps(config)

    def cost(task):
        scenario = task[4]
        return METHOD_COST.get(scenario.method, 1.0) * steps.get((scenario.start, scenario.patient), 1)

    blocks: dict[int, dict] = {}
    for task in tasks:
        scenario = task[4]
        job = (scenario.start, "none") if scenario.method == "none" else (scenario.start, "walker")
        blocks.setdefault(_scenario_index(task), {}).setdefault(job, []).append(task)
    return [
        group
        for index in sorted(blocks)
        for group in sorted(blocks[index].values(), key=lambda g: sum(map(cost, g)), reverse=True)
    ]


def _scenario_index(task: tuple) -> int:
    return int(Path(task[5]).parent.name)  # .../scenarios/START/INDEX/METHOD


def _patient_steps(config: ExperimentConfig) -> dict:
    """{(start, patient index): observation steps of that patient's walk}, from the experiment's patient set."""
    from fallplan.patient.dataset import load_dataset
    from fallplan.sim.patients import folder_name
    from fallplan.sim.scenario import patient_walk

    if config.patients is None:
        return {}
    steps = {}
    for start in config.starts:
        folder = Path(config.patients.out) / folder_name(start)
        if not (folder / "manifest.yaml").is_file():
            continue
        patients = load_dataset(folder)
        for index in range(config.scenarios):
            try:
                steps[start, index] = len(patient_walk(patients, start, index).t)
            except ConfigError:
                continue
    return steps


def _collect(config: ExperimentConfig, out: Path, results: dict | None = None):
    rows, per_run = [], {}
    results = results or {}
    for start in config.starts:
        for i in range(config.scenarios):
            for method in config.methods:
                folder = scenario_dir(out, start, i, method)
                result = results.get(str(folder)) or ScenarioResult.load(folder)
                per_run[start, i, method] = result
                a = result.arrays
                for t, (x, y), score, aided in zip(a["t"], a["xy"], a["score"], a["aided"]):
                    rows.append((start, i, method, float(t), float(x), float(y), float(score), int(aided)))
    return rows, per_run


def _bootstrap(per_scenario_scores: list[np.ndarray], statistic, rng) -> tuple[float, float, float]:
    """Statistic of the pooled scores and its 95 % interval, resampling whole scenarios (patients)."""
    pooled = np.concatenate(per_scenario_scores)
    n = len(per_scenario_scores)
    picks = rng.integers(n, size=(BOOTSTRAP_RESAMPLES, n))  # the same draws as one call per resample
    low, high = np.percentile(_resampled(per_scenario_scores, picks, statistic), [2.5, 97.5])
    return float(statistic(pooled)), float(low), float(high)


def _cvar_30(z) -> float:
    return float(risk.cvar(z, 0.3))


def _mean(z) -> float:
    return float(np.mean(z))


STATISTICS = {"mean": _mean, "cvar_30": _cvar_30}


def _resampled(scores: list[np.ndarray], picks: np.ndarray, statistic) -> np.ndarray:
    """``statistic`` of ``np.concatenate([scores[i] for i in row])`` for each row of ``picks`` (R, m), bit for bit.

    The mean and CVaR 30 % are computed for all rows at once: each row's pooled scores are
    gathered by one index, and the CVaR's descending order comes from one sort of all scores
    (a row's sorted scores are the sorted scores of its patients, repeated as often as drawn).
    """
    if statistic in (np.mean, _mean):
        flat = np.concatenate(scores)
        lengths = np.array([len(z) for z in scores])
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        sizes = lengths[picks].ravel()
        ends = np.cumsum(sizes)
        index = np.arange(ends[-1]) - np.repeat(ends - sizes - starts[picks].ravel(), sizes)
        sizes = lengths[picks].sum(axis=1)
        return _row_sums(flat[index], sizes) / sizes  # np.mean: the pairwise sum over the count
    if statistic is _cvar_30 and all(np.all(np.isfinite(z)) for z in scores):
        return _resampled_cvar(scores, picks, 0.3)
    return np.array([statistic(np.concatenate([scores[i] for i in row])) for row in picks])


def _resampled_cvar(scores: list[np.ndarray], picks: np.ndarray, alpha: float) -> np.ndarray:
    """:func:`risk.cvar` (equal weights) of each row's pooled scores, as :func:`_resampled` describes."""
    owner = np.repeat(np.arange(len(scores)), [len(z) for z in scores])
    order = np.argsort(-np.concatenate(scores), kind="stable")
    descending, owner = np.concatenate(scores)[order], owner[order]
    rows = len(picks)
    counts = np.bincount((np.arange(rows)[:, None] * len(scores) + picks).ravel(), minlength=rows * len(scores))
    repeats = counts.reshape(rows, len(scores))[:, owner]
    pooled = np.repeat(np.tile(descending, rows), repeats.ravel())  # each row's scores, largest first
    sizes = repeats.sum(axis=1)
    taken = {int(n): _tail_weights(int(n), alpha) for n in np.unique(sizes)}
    weighted = pooled * np.concatenate([taken[int(n)] for n in sizes])
    return _row_sums(weighted, sizes) / alpha


def _tail_weights(n: int, alpha: float) -> np.ndarray:
    """The weight that :func:`risk.cvar` gives each of ``n`` equally weighted scores, largest first."""
    weights = np.full(n, 1.0 / n)
    return np.clip(alpha - (np.cumsum(weights) - weights), 0.0, weights)


def _row_sums(values: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """The sum (numpy's pairwise one, as ``np.sum`` of the run alone) of each consecutive run of ``sizes`` entries."""
    ends, add = np.cumsum(sizes).tolist(), np.add.reduce
    return np.array([add(values[end - size : end]) for end, size in zip(ends, sizes.tolist())])


def paired_difference(groups_a: list[list], groups_b: list[list], statistic, rng) -> tuple[float, float, float]:
    """Statistic(a) - statistic(b) of the pooled scores, with a paired 95 % bootstrap interval.

    ``groups_a[g][i]`` and ``groups_b[g][i]`` are the scores of patient i of group g (a start)
    under two methods; each resample draws the same patients for both, within every group.
    """
    sizes = [len(group) for group in groups_a]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
    if len(set(sizes)) == 1:  # the same draws as one call per group and resample
        picks = rng.integers(sizes[0], size=(BOOTSTRAP_RESAMPLES, len(sizes), sizes[0]))
        picks = (picks + offsets[None, :, None]).reshape(BOOTSTRAP_RESAMPLES, -1)
    else:
        picks = np.array(
            [
                np.concatenate([offset + rng.integers(size, size=size) for size, offset in zip(sizes, offsets)])
                for _ in range(BOOTSTRAP_RESAMPLES)
            ]
        )
    a, b = [z for group in groups_a for z in group], [z for group in groups_b for z in group]
    value = statistic(np.concatenate(a)) - statistic(np.concatenate(b))
    draws = _resampled(a, picks, statistic) - _resampled(b, picks, statistic)
    low, high = np.percentile(draws, [2.5, 97.5])
    return float(value), float(low), float(high)


def summarize(config: ExperimentConfig, per_run: dict) -> tuple[list[dict], list[dict]]:
    """Per (start, method) rows of SUMMARY_COLUMNS, and paired differences against the baselines.

    The paired rows compare each method with no intervention and with the deterministic
    baseline on the same patients (mean and CVaR 30 % of the pooled scores).
    """
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2**20,)))
    summary, paired = [], []
    for start in config.starts:
        for method in config.methods:
            runs = [per_run[start, i, method] for i in range(config.scenarios)]
            scores = [r.arrays["score"] for r in runs]
            mean, mean_low, mean_high = _bootstrap(scores, np.mean, rng)
            tail, tail_low, tail_high = _bootstrap(scores, _cvar_30, rng)
            handoffs = [r.summary["handoff"] for r in runs if r.summary["handoff"] is not None]
            latency = np.concatenate(
                [np.nansum(r.arrays["latency_ms"], axis=1) for r in runs if method != "none"] or [np.array([np.nan])]
            )
            summary.append(
                {
                    "start": start,
                    "method": method,
                    "scenarios": len(runs),
                    "points": int(sum(len(z) for z in scores)),
                    "mean": mean,
                    "mean_low": mean_low,
                    "mean_high": mean_high,
                    "cvar_30": tail,
                    "cvar_low": tail_low,
                    "cvar_high": tail_high,
                    "handoff_rate": len(handoffs) / len(runs),
                    "failed_handoffs": int(sum(r.summary.get("failed_handoff") is not None for r in runs)),
                    "time_to_handoff_s": float(np.mean([h["time_s"] for h in handoffs])) if handoffs else float("nan"),
                    "target_changes": float(np.mean([r.summary.get("target_changes", 0) for r in runs])),
                    "robot_path_m": float(np.mean([r.summary["robot_path_length_m"] for r in runs])),
                    "latency_p50_ms": float(np.percentile(latency, 50)) if np.isfinite(latency).all() else float("nan"),
                    "latency_p95_ms": float(np.percentile(latency, 95)) if np.isfinite(latency).all() else float("nan"),
                }
            )
        for baseline in ("none", "deterministic"):
            if baseline not in config.methods:
                continue
            for method in config.methods:
                if method == baseline:
                    continue
                for name, statistic in STATISTICS.items():
                    value, low, high = paired_difference(
                        [_scores(per_run, config, start, method)],
                        [_scores(per_run, config, start, baseline)],
                        statistic,
                        rng,
                    )
                    paired.append(
                        {
                            "start": start,
                            "method": method,
                            "baseline": baseline,
                            "statistic": name,
                            "difference": value,
                            "low": low,
                            "high": high,
                        }
                    )
    return summary, paired


def _scores(per_run: dict, config: ExperimentConfig, start: str, method: str) -> list[np.ndarray]:
    return [per_run[start, i, method].arrays["score"] for i in range(config.scenarios)]


def verdict(low: float, high: float) -> str:
    """For a claim "a is lower than b" on a 95 % interval of a - b."""
    if high < 0:
        return "holds"
    if low > 0:
        return "does not hold"
    return "undecided"


def claims(config: ExperimentConfig, per_run: dict) -> list[dict]:
    """The claims of the paper's Section IV-B, each as paired differences with 95 % intervals and a verdict.

    1. No intervention is worst (per start, mean and CVaR): every method is lower than none;
       the row shows the method closest to none.
    2. CVaR and expected + CVaR are best on CVaR (pooled over the starts, resampled per start):
       each is lower than the deterministic baseline and than expected cost.
    3. Where the robot must choose (Bed_R), expected + CVaR is best (mean and CVaR): lower than
       every other method.
    """
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2**21,)))
    methods, starts, rows = config.methods, config.starts, []

    def compare(method, other, statistic, among):
        groups = [_scores(per_run, config, s, method) for s in among]
        others = [_scores(per_run, config, s, other) for s in among]
        return paired_difference(groups, others, STATISTICS[statistic], rng)

    if "none" in methods:
        for start in starts:
            for statistic in STATISTICS:
                results = {m: compare(m, "none", statistic, [start]) for m in methods if m != "none"}
                if not results:
                    continue
                verdicts = [verdict(low, high) for _, low, high in results.values()]
                overall = (
                    "holds"
                    if all(v == "holds" for v in verdicts)
                    else "does not hold"
                    if any(v == "does not hold" for v in verdicts)
                    else "undecided"
                )
                closest = max(results, key=lambda m: results[m][0])
                rows.append(
                    _claim_row(
                        "no intervention worst", start, statistic, f"{closest} - none", results[closest], overall
                    )
                )
    for best in ("cvar", "mean_cvar"):
        for other in ("deterministic", "expected"):
            if best in methods and other in methods:
                result = compare(best, other, "cvar_30", starts)
                rows.append(_claim_row("CVaR-based best on CVaR", "all starts", "cvar_30", f"{best} - {other}", result))
    if "Bed_R" in starts and "mean_cvar" in methods:
        for statistic in STATISTICS:
            for other in methods:
                if other != "mean_cvar":
                    result = compare("mean_cvar", other, statistic, ["Bed_R"])
                    rows.append(
                        _claim_row(
                            "expected + CVaR best where the robot must choose",
                            "Bed_R",
                            statistic,
                            f"mean_cvar - {other}",
                            result,
                        )
                    )
    if config.scenarios < 2:  # one patient per start: the bootstrap interval has no width, nothing is decided
        for row in rows:
            row["verdict"] = "undecided"
    return rows


def _claim_row(claim, starts, statistic, comparison, result, outcome=None) -> dict:
    value, low, high = result
    return {
        "claim": claim,
        "starts": starts,
        "statistic": statistic,
        "comparison": comparison,
        "difference": value,
        "low": low,
        "high": high,
        "verdict": outcome or verdict(low, high),
    }


def write_tables(
    config: ExperimentConfig, out: Path, results: dict | None = None, executor: Executor | None = None
) -> tuple[list[dict], list[dict]]:
    """``points.csv``, ``summary.csv``, ``paired.csv``, ``claims.csv`` and ``summary.md`` from the saved
    scenarios; returns the summary and paired rows.

    ``results`` maps scenario folders (as ``str``) to the :class:`ScenarioResult` :func:`run_task`
    returned for them; those are not read back, every other scenario is loaded from its folder.
    With an ``executor``, the claims are computed there while this process makes the summary
    (each has its own random stream: the tables are the same either way).
    """
    rows, per_run = _collect(config, out, results)
    pending = None
    if executor is not None:
        scores = {key: ScenarioResult({}, {"score": result.arrays["score"]}) for key, result in per_run.items()}
        pending = executor.submit(claims, config, scores)
    write_csv(out / "points.csv", POINT_COLUMNS, rows)
    summary, paired = summarize(config, per_run)
    claim_rows = claims(config, per_run) if pending is None else pending.result()
    write_csv(out / "summary.csv", SUMMARY_COLUMNS, [[format_value(r[c]) for c in SUMMARY_COLUMNS] for r in summary])
    write_csv(out / "paired.csv", PAIRED_COLUMNS, [[format_value(r[c]) for c in PAIRED_COLUMNS] for r in paired])
    if claim_rows:
        columns = list(claim_rows[0])
        write_csv(out / "claims.csv", columns, [[format_value(r[c]) for c in columns] for r in claim_rows])
    with atomic_path(out / "summary.md") as temporary:
        temporary.write_text(summary_markdown(config, summary, paired, claim_rows))
    return summary, paired


def summary_markdown(config: ExperimentConfig, summary: list[dict], paired: list[dict], claim_rows=()) -> str:
    patients = (
        "each scenario of a start is a distinct walk of the experiment's patient set"
        if config.patients is not None
        else "patients are held-out test walks of the dataset (they may repeat across scenarios)"
    )
    lines = [
        f"# Experiment: {', '.join(config.starts)}; {config.scenarios} scenarios per start; seed {config.seed}",
        "",
        f"Fall scores pooled along the executed paths; CVaR is the mean of the worst 30 %; brackets are 95 % "
        f"bootstrap intervals over patients ({patients}). Failed: hand-offs whose aided walk did not solve "
        "(not counted as hand-offs). Target changes: per scenario, how often the robot turned to a new point.",
        "",
        "| start | method | mean | CVaR 30 % | hand-off rate | failed | time to hand-off (s) | target changes "
        "| robot path (m) | replan p50 / p95 (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary:
        lines.append(
            f"| {r['start']} | {r['method']} | {r['mean']:.2f} [{r['mean_low']:.2f}, {r['mean_high']:.2f}] | "
            f"{r['cvar_30']:.2f} [{r['cvar_low']:.2f}, {r['cvar_high']:.2f}] | {r['handoff_rate']:.2f} | "
            f"{r['failed_handoffs']} | {r['time_to_handoff_s']:.1f} | {r['target_changes']:.1f} | "
            f"{r['robot_path_m']:.2f} | {r['latency_p50_ms']:.0f} / {r['latency_p95_ms']:.0f} |"
        )
    for baseline, title in (("none", "no intervention"), ("deterministic", "the deterministic baseline")):
        rows = [p for p in paired if p["baseline"] == baseline]
        if not rows:
            continue
        lines += [
            "",
            f"Paired differences against {title} (same patients; pooled statistic, method minus baseline) "
            "[95 % interval]:",
            "",
            "| start | method | Δ mean | Δ CVaR 30 % |",
            "|---|---|---|---|",
        ]
        for start in config.starts:
            for method in config.methods:
                cells = {p["statistic"]: p for p in rows if p["start"] == start and p["method"] == method}
                if cells:
                    lines.append(
                        f"| {start} | {method} | "
                        + " | ".join(
                            f"{cells[s]['difference']:+.3f} [{cells[s]['low']:+.3f}, {cells[s]['high']:+.3f}]"
                            for s in STATISTICS
                        )
                        + " |"
                    )
    if claim_rows:
        lines += [
            "",
            "## The paper's claims (Section IV-B)",
            "",
            "Each row: a paired difference (first method minus second, same patients) with its 95 % interval; "
            "a claim that one method is lower holds when the interval lies below 0, does not hold when it "
            'lies above 0, and is undecided otherwise. For "no intervention worst" the row shows the method '
            "closest to no intervention and the verdict covers every method.",
            "",
            "| claim | starts | statistic | comparison | difference [95 %] | verdict |",
            "|---|---|---|---|---|---|",
        ]
        for r in claim_rows:
            lines.append(
                f"| {r['claim']} | {r['starts']} | {r['statistic']} | {r['comparison']} | "
                f"{r['difference']:+.3f} [{r['low']:+.3f}, {r['high']:+.3f}] | {r['verdict']} |"
            )
    return "\n".join(lines) + "\n"


def format_value(value):
    return f"{value:.6g}" if isinstance(value, float) else value


def write_csv(path: Path, columns, rows) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(rows)
    with atomic_path(path) as temporary:
        temporary.write_text(buffer.getvalue())
