"""The paper's experiment: many closed-loop scenarios per start and method, tables of the outcome.

An experiment config (YAML, e.g. ``experiments/paper.yaml``) names the room, the dataset and the
models (built and cached when missing), the patient starts, the number of scenarios per start,
the methods, the seed and the robot's start. Scenario i of a start gets the same seed for every
method (common random numbers: the same true patient), derived with ``SeedSequence`` from the
experiment seed, so results do not depend on the number of workers. Each scenario is saved under
``DIR/scenarios/START/NNN/METHOD/`` as soon as it ends; a rerun skips finished ones (resume).
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from fallplan import risk
from fallplan.errors import ConfigError
from fallplan.io import atomic_path
from fallplan.parallel import make_executor
from fallplan.paths import room_path
from fallplan.planning.planners import METHODS
from fallplan.room.spec import load_room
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
    "time_to_handoff_s",
    "robot_path_m",
    "latency_p50_ms",
    "latency_p95_ms",
)
#: Wall-clock columns: they differ between runs, everything else repeats exactly.
TIMING_COLUMNS = ("latency_p50_ms", "latency_p95_ms")
POINT_COLUMNS = ("start", "scenario", "method", "t", "x", "y", "score", "aided")
BOOTSTRAP_RESAMPLES = 1000


@dataclass(frozen=True)
class ExperimentConfig:
    room_file: Path
    dataset_dir: Path
    dataset: dict
    models_dir: Path
    models: dict
    starts: tuple[str, ...]
    scenarios: int
    methods: tuple[str, ...]
    seed: int
    robot_start: str | None
    cem: str
    planning_reach_m: float | None = None

    def scenario_seed(self, start_index: int, scenario: int) -> int:
        return int(np.random.SeedSequence(self.seed, spawn_key=(start_index, scenario)).generate_state(1)[0])


def load_experiment(path: str | Path, scenarios: int | None = None) -> ExperimentConfig:
    """Read and check an experiment config; relative paths are relative to the config's folder."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such experiment config")
    data = yaml.safe_load(path.read_text())
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: an experiment config is a mapping")
    known = {
        "room",
        "dataset",
        "models",
        "starts",
        "scenarios",
        "methods",
        "seed",
        "robot_start",
        "cem",
        "planning_reach_m",
    }
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{path}: unknown field {unknown[0]!r}")
    here = path.parent

    def resolve(value, field_name):
        if not isinstance(value, str):
            raise ConfigError(f"{path}: {field_name}: expected a path, got {value!r}")
        return (here / value).resolve()

    room_value = data.get("room", "room2")
    room_file = room_path(room_value) if "/" not in str(room_value) else resolve(room_value, "room")
    dataset = dict(data.get("dataset") or {})
    models = dict(data.get("models") or {})
    for name, section in (("dataset", dataset), ("models", models)):
        if "out" not in section:
            raise ConfigError(f"{path}: {name}.out: missing (the folder that holds or will hold the {name})")
    config = ExperimentConfig(
        room_file=Path(room_file),
        dataset_dir=resolve(dataset.pop("out"), "dataset.out"),
        dataset=dataset,
        models_dir=resolve(models.pop("out"), "models.out"),
        models=models,
        starts=tuple(data.get("starts", ())),
        scenarios=int(scenarios if scenarios is not None else data.get("scenarios", 20)),
        methods=tuple(data.get("methods", ("none", "deterministic", "expected", "cvar", "mean_cvar"))),
        seed=int(data.get("seed", 0)),
        robot_start=data.get("robot_start"),
        cem=str(data.get("cem", "paper")),
        planning_reach_m=None if data.get("planning_reach_m") is None else float(data["planning_reach_m"]),
    )
    room = load_room(config.room_file)
    if config.scenarios < 1:
        raise ConfigError(f"{path}: scenarios: must be >= 1, got {config.scenarios}")
    for start in config.starts:
        if start not in room.goal_sets:
            raise ConfigError(f"{path}: starts: unknown start {start!r}; {room.name} has {', '.join(room.goal_sets)}")
    if not config.starts:
        raise ConfigError(f"{path}: starts: name at least one patient start")
    for method in config.methods:
        if method not in METHODS:
            raise ConfigError(f"{path}: methods: unknown method {method!r}; choose from {', '.join(METHODS)}")
    if config.robot_start is not None and config.robot_start not in [s.name for s in room.robot_starts]:
        raise ConfigError(f"{path}: robot_start: unknown {config.robot_start!r}")
    if config.cem not in ("paper", "robust"):
        raise ConfigError(f"{path}: cem: must be 'paper' or 'robust', got {config.cem!r}")
    return config


def ensure_models(
    config: ExperimentConfig, workers: int = 1, scheduler: str | None = None, progress: bool = True
) -> dict:
    """Generate the dataset and train the models when they are missing; check they belong to the room."""
    from fallplan.patient.dataset import load_dataset
    from fallplan.patient.generate import generate_dataset
    from fallplan.prediction.training import train_models

    room = load_room(config.room_file)
    timings = {}
    if not (config.dataset_dir / "manifest.yaml").is_file():
        began = time.perf_counter()
        resume = (config.dataset_dir / "run.yaml").is_file()
        generate_dataset(
            config.room_file,
            config.dataset_dir,
            workers=workers,
            scheduler=scheduler,
            resume=resume,
            progress=progress,
            **config.dataset,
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
        goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
        train_models(dataset, goal_xy, config.models_dir, **config.models)
        timings["models_s"] = time.perf_counter() - began
    check_models_room(config.models_dir, room)
    return timings


def check_models_room(models_dir: str | Path, room) -> dict:
    """The model folder's description, after checking its room hash against ``room``'s."""
    path = Path(models_dir) / "models.yaml"
    if not path.is_file():
        raise ConfigError(f"{models_dir}: not a model folder (models.yaml is missing)")
    description = yaml.safe_load(path.read_text())
    if not isinstance(description, dict) or description.get("room_sha256") != room.sha256:
        raise ConfigError(f"{path}: room_sha256: the models were trained for another room than {room.source}")
    return description


# One runner per worker process: the plant, the reach lattice and the fields are built once.
_RUNNERS: dict = {}


def make_runner(room_file: str, dataset_dir: str, models_dir: str):
    """A ScenarioRunner for these files, built once per process."""
    key = (room_file, dataset_dir, models_dir)
    if key not in _RUNNERS:
        from fallplan.patient import PatientMotionGenerator
        from fallplan.patient.dataset import load_dataset
        from fallplan.prediction import CachedField
        from fallplan.prediction.training import load_models
        from fallplan.robot import RobotMotionPlanner
        from fallplan.sim.scenario import ScenarioRunner

        room = load_room(room_file)
        _, models = load_models(models_dir)
        lower, upper = room.bounds
        fields = {mode: CachedField(model, lower, upper, 0.05) for mode, model in models.items()}
        _RUNNERS[key] = ScenarioRunner(
            room, load_dataset(dataset_dir), fields, RobotMotionPlanner(room), PatientMotionGenerator(room)
        )
    return _RUNNERS[key]


def run_task(room_file: str, dataset_dir: str, models_dir: str, scenario: dict, out_dir: str) -> str:
    """Run one scenario in this process and save it; returns its folder."""
    runner = make_runner(room_file, dataset_dir, models_dir)
    result = runner.run(ScenarioConfig(**scenario))
    result.save(out_dir)
    return out_dir


def scenario_dir(out: Path, start: str, index: int, method: str) -> Path:
    return out / "scenarios" / start / f"{index:03d}" / method


def run_experiment(
    config: ExperimentConfig, out: str | Path, workers: int = 1, scheduler: str | None = None, progress: bool = True
) -> dict:
    """Run every (start, scenario, method) not yet saved under ``out``, then write the tables."""
    out = Path(out)
    timings = ensure_models(config, workers, scheduler, progress)
    tasks = []
    for s, start in enumerate(config.starts):
        for i in range(config.scenarios):
            for method in config.methods:
                folder = scenario_dir(out, start, i, method)
                if (folder / "scenario.yaml").is_file():
                    continue
                scenario = {
                    "start": start,
                    "method": method,
                    "seed": config.scenario_seed(s, i),
                    "robot_start": config.robot_start,
                    "cem": config.cem,
                    "planning_reach_m": config.planning_reach_m,
                }
                tasks.append(
                    (str(config.room_file), str(config.dataset_dir), str(config.models_dir), scenario, str(folder))
                )
    began = time.perf_counter()
    with make_executor(workers, scheduler) as executor:
        futures = [executor.submit(run_task, *task) for task in tasks]
        for future in tqdm(futures, desc="scenarios", unit="run", disable=not progress):
            future.result()
    timings["scenarios_s"] = time.perf_counter() - began
    timings["scenarios_run"] = len(tasks)
    write_tables(config, out)
    return timings


def _collect(config: ExperimentConfig, out: Path):
    rows, per_run = [], {}
    for start in config.starts:
        for i in range(config.scenarios):
            for method in config.methods:
                result = ScenarioResult.load(scenario_dir(out, start, i, method))
                per_run[start, i, method] = result
                a = result.arrays
                for t, (x, y), score, aided in zip(a["t"], a["xy"], a["score"], a["aided"]):
                    rows.append((start, i, method, float(t), float(x), float(y), float(score), int(aided)))
    return rows, per_run


def _bootstrap(per_scenario_scores: list[np.ndarray], statistic, rng) -> tuple[float, float, float]:
    """Statistic of the pooled scores and its 95 % interval, resampling whole scenarios."""
    pooled = np.concatenate(per_scenario_scores)
    values = []
    n = len(per_scenario_scores)
    for _ in range(BOOTSTRAP_RESAMPLES):
        pick = rng.integers(n, size=n)
        values.append(statistic(np.concatenate([per_scenario_scores[k] for k in pick])))
    low, high = np.percentile(values, [2.5, 97.5])
    return float(statistic(pooled)), float(low), float(high)


def summarize(config: ExperimentConfig, per_run: dict) -> tuple[list[dict], list[dict]]:
    """Per (start, method) rows of SUMMARY_COLUMNS, and paired differences against no intervention."""
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2**20,)))
    cvar = lambda z: risk.cvar(z, 0.3)  # noqa: E731 - the worst 30 %
    summary, paired = [], []
    for start in config.starts:
        for method in config.methods:
            runs = [per_run[start, i, method] for i in range(config.scenarios)]
            scores = [r.arrays["score"] for r in runs]
            mean, mean_low, mean_high = _bootstrap(scores, np.mean, rng)
            tail, tail_low, tail_high = _bootstrap(scores, cvar, rng)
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
                    "time_to_handoff_s": float(np.mean([h["time_s"] for h in handoffs])) if handoffs else float("nan"),
                    "robot_path_m": float(np.mean([r.summary["robot_path_length_m"] for r in runs])),
                    "latency_p50_ms": float(np.percentile(latency, 50)) if np.isfinite(latency).all() else float("nan"),
                    "latency_p95_ms": float(np.percentile(latency, 95)) if np.isfinite(latency).all() else float("nan"),
                }
            )
            if method != "none" and "none" in config.methods:
                for name, statistic in (("mean", np.mean), ("cvar_30", cvar)):
                    differences = np.array(
                        [
                            statistic(per_run[start, i, method].arrays["score"])
                            - statistic(per_run[start, i, "none"].arrays["score"])
                            for i in range(config.scenarios)
                        ]
                    )
                    draws = [
                        differences[rng.integers(len(differences), size=len(differences))].mean()
                        for _ in range(BOOTSTRAP_RESAMPLES)
                    ]
                    low, high = np.percentile(draws, [2.5, 97.5])
                    paired.append(
                        {
                            "start": start,
                            "method": method,
                            "statistic": name,
                            "difference": float(differences.mean()),
                            "low": float(low),
                            "high": float(high),
                        }
                    )
    return summary, paired


def write_tables(config: ExperimentConfig, out: Path) -> list[dict]:
    """``points.csv``, ``summary.csv`` and ``summary.md`` from the saved scenarios."""
    rows, per_run = _collect(config, out)
    _write_csv(out / "points.csv", POINT_COLUMNS, rows)
    summary, paired = summarize(config, per_run)
    _write_csv(out / "summary.csv", SUMMARY_COLUMNS, [[_fmt(r[c]) for c in SUMMARY_COLUMNS] for r in summary])
    with atomic_path(out / "summary.md") as temporary:
        temporary.write_text(summary_markdown(config, summary, paired))
    return summary


def summary_markdown(config: ExperimentConfig, summary: list[dict], paired: list[dict]) -> str:
    lines = [
        f"# Experiment: {', '.join(config.starts)}; {config.scenarios} scenarios per start; seed {config.seed}",
        "",
        "Fall scores pooled along the executed paths; CVaR is the mean of the worst 30 %; brackets are 95 % "
        "bootstrap intervals over scenarios.",
        "",
        "| start | method | mean | CVaR 30 % | hand-off rate | time to hand-off (s) | robot path (m) "
        "| replan p50 / p95 (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in summary:
        lines.append(
            f"| {r['start']} | {r['method']} | {r['mean']:.2f} [{r['mean_low']:.2f}, {r['mean_high']:.2f}] | "
            f"{r['cvar_30']:.2f} [{r['cvar_low']:.2f}, {r['cvar_high']:.2f}] | {r['handoff_rate']:.2f} | "
            f"{r['time_to_handoff_s']:.1f} | {r['robot_path_m']:.2f} | "
            f"{r['latency_p50_ms']:.0f} / {r['latency_p95_ms']:.0f} |"
        )
    if paired:
        lines += [
            "",
            "Paired differences against no intervention (same patients), mean over scenarios [95 % interval]:",
            "",
            "| start | method | Δ mean | Δ CVaR 30 % |",
            "|---|---|---|---|",
        ]
        for start in config.starts:
            for method in config.methods:
                cells = {p["statistic"]: p for p in paired if p["start"] == start and p["method"] == method}
                if cells:
                    lines.append(
                        f"| {start} | {method} | "
                        + " | ".join(
                            f"{cells[s]['difference']:+.2f} [{cells[s]['low']:+.2f}, {cells[s]['high']:+.2f}]"
                            for s in ("mean", "cvar_30")
                        )
                        + " |"
                    )
    return "\n".join(lines) + "\n"


def _fmt(value):
    return f"{value:.6g}" if isinstance(value, float) else value


def _write_csv(path: Path, columns, rows) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(rows)
    with atomic_path(path) as temporary:
        temporary.write_text(buffer.getvalue())
