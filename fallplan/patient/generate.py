"""Generate a synthetic patient dataset: tasks, seeds, parallel chunks, resume, manifest.

Every trajectory is a task with its own child seed ``SeedSequence(seed, spawn_key=(task,))``, so
the arrays are byte-identical for any number of workers and either engine. Tasks run in chunks;
each finished chunk is written atomically under ``DIR/chunks/``, and the final
``trajectories.npz`` and ``manifest.yaml`` are merged from the chunks in task order. An
interrupted run resumes by skipping the chunks already on disk.
"""

from __future__ import annotations

import hashlib
import json
import platform
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from fallplan.errors import ConfigError, InfeasibleError
from fallplan.io import atomic_path, read_yaml
from fallplan.parallel import make_executor
from fallplan.patient.config import GeneratorConfig
from fallplan.patient.dataset import SAMPLE_FIELDS, TEST, TRAIN, TRAJECTORY_FIELDS, pack, read_arrays, write_arrays
from fallplan.room.spec import Room, room_from_dict

RUN_FILE = "run.yaml"
CHUNK_DIR = "chunks"
#: Arrays every chunk file holds.
CHUNK_ARRAYS = ("offsets", "place_names", "failed_task", "failed_reason", *SAMPLE_FIELDS, *TRAJECTORY_FIELDS)
MODES = {"unaided": (False,), "aided": (True,), "both": (False, True)}


@dataclass(frozen=True)
class Task:
    """One trajectory to generate."""

    index: int
    start: str
    goal: str
    aided: bool
    sample: int
    split: int


def parse_pairs(room: Room, text: str) -> list[tuple[str, str]]:
    """``"all"`` (every start-goal pair of the room's goal sets) or ``"A:B,C:D"``."""
    if text.strip() == "all":
        pairs = [(start, goal) for start, goals in room.goal_sets.items() for goal in goals]
        if not pairs:
            raise ConfigError(f"{room.source}: the room has no goal sets, so --pairs all is empty")
        return pairs
    pairs = []
    for item in text.split(","):
        if item.count(":") != 1:
            raise ConfigError(f"--pairs: expected START:GOAL, got {item.strip()!r}")
        start, goal = (part.strip() for part in item.split(":"))
        start_place, goal_place = room.place(start), room.place(goal)
        if start == goal:
            raise ConfigError(f"--pairs: start and goal are the same place {start!r}")
        if start_place.start is None:
            raise ConfigError(f"--pairs: place {start!r} has no start pose")
        if goal_place.goal is None:
            raise ConfigError(f"--pairs: place {goal!r} has no goal pose")
        pairs.append((start, goal))
    return pairs


def plan_tasks(pairs, per_pair: int, mode: str, seed: int, test_fraction: float) -> list[Task]:
    """Tasks in a fixed order (pair, mode, sample); a seeded, stratified train/test split."""
    if per_pair < 1:
        raise ConfigError(f"--per-pair must be >= 1, got {per_pair}")
    if mode not in MODES:
        raise ConfigError(f"--mode must be one of {', '.join(MODES)}, got {mode!r}")
    if not 0 <= test_fraction < 1:
        raise ConfigError(f"test fraction must be in [0, 1), got {test_fraction}")
    tasks = []
    n_test = int(round(test_fraction * per_pair))
    for group, ((start, goal), aided) in enumerate((pair, aided) for pair in pairs for aided in MODES[mode]):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31, group)))
        test_samples = set(rng.permutation(per_pair)[:n_test].tolist())
        for sample in range(per_pair):
            split = TEST if sample in test_samples else TRAIN
            tasks.append(Task(len(tasks), start, goal, aided, sample, split))
    return tasks


def task_seed(seed: int, task: Task) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(task.index,))


# -- the worker side ------------------------------------------------------------------------------

_GENERATORS: dict[str, object] = {}


def _generator_for(room_text: str, room_source: str, config: dict):
    from fallplan.patient.generator import PatientMotionGenerator

    key = hashlib.sha256((room_text + json.dumps(config, sort_keys=True)).encode()).hexdigest()
    if key not in _GENERATORS:
        room = room_from_dict(yaml.safe_load(room_text), source=room_source)
        _GENERATORS[key] = PatientMotionGenerator(room, GeneratorConfig.from_dict(config))
    return _GENERATORS[key]


def run_chunk(room_text: str, room_source: str, config: dict, seed: int, tasks: list[dict]) -> dict:
    """Generate the trajectories of one chunk (runs in a worker); plain data in, plain data out."""
    generator = _generator_for(room_text, room_source, config)
    records, failures = [], []
    for fields in tasks:
        task = Task(**fields)
        try:
            trajectory = generator.generate(task.start, task.goal, aided=task.aided, seed=task_seed(seed, task))
            records.append({"task": task.index, "trajectory": trajectory, "split": task.split})
        except InfeasibleError as error:
            failures.append({"task": task.index, "reason": str(error)})
    arrays = pack(records, [place.name for place in generator.room.places])
    arrays["failed_task"] = np.array([f["task"] for f in failures], dtype=np.int64)
    arrays["failed_reason"] = np.array([f["reason"][:500] for f in failures], dtype="U500")
    return arrays


# -- the driver side ------------------------------------------------------------------------------


def _run_description(
    room: Room, room_file: Path, pairs, per_pair, mode, seed, test_fraction, chunk_size, config
) -> dict:
    return {
        "room_file": str(room_file.resolve()),  # readable from any working directory
        "room_sha256": room.sha256,
        "pairs": [f"{s}:{g}" for s, g in pairs],
        "per_pair": per_pair,
        "mode": mode,
        "seed": seed,
        "test_fraction": test_fraction,
        "chunk_size": chunk_size,
        "generator": config.to_dict(),
    }


def _prepare_output(out: Path, description: dict, resume: bool) -> None:
    run_file = out / RUN_FILE
    if resume:
        if not run_file.is_file():
            raise ConfigError(f"{out}: --resume needs a run started in this folder ({RUN_FILE} is missing)")
        previous = read_yaml(run_file, "the interrupted run's settings")
        changed = sorted(k for k in description if previous.get(k) != description[k] and k != "room_file")
        if changed:
            raise ConfigError(f"{out}: --resume with different settings than the interrupted run: {', '.join(changed)}")
        return
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"{out}: the output folder is not empty (use --resume to finish an interrupted run)")
    with atomic_path(run_file) as temporary:
        temporary.write_text(yaml.safe_dump(description, sort_keys=False))


def _preflight(room: Room, config: GeneratorConfig, pairs) -> None:
    """Fail before writing anything when a pair has no collision-free path at all."""
    from fallplan.room.geometry import RoomGeometry
    from fallplan.room.occupancy import OccupancyGrid

    grid = OccupancyGrid(RoomGeometry(room), min(config.unaided.clearance, 0.1))
    for start, goal in pairs:
        try:
            grid.shortest_path(room.place(start).start.pose.xy, room.place(goal).goal.pose.xy)
        except InfeasibleError as error:
            raise ConfigError(f"pair {start}:{goal}: {error}") from None


@dataclass(frozen=True)
class DatasetPlan:
    """Everything a dataset run is: the room, its tasks in order, their chunks and the settings."""

    room: Room
    room_file: Path
    room_text: str
    seed: int
    config: GeneratorConfig
    tasks: list[Task]
    chunks: list[list[Task]]
    description: dict


def chunk_path(out: Path, k: int) -> Path:
    """Where chunk ``k`` of a run in ``out`` is kept."""
    return Path(out) / CHUNK_DIR / f"chunk_{k:05d}.npz"


def plan_dataset(
    room_file: str | Path,
    pairs: str = "all",
    per_pair: int = 20,
    mode: str = "both",
    seed: int = 0,
    config: GeneratorConfig | None = None,
    test_fraction: float = 0.2,
    chunk_size: int = 4,
) -> DatasetPlan:
    """Check the request against the room and lay out its tasks and chunks (nothing is written)."""
    from fallplan.room import load_room

    room_file = Path(room_file)
    room = load_room(room_file)
    config = config or GeneratorConfig()
    pair_list = parse_pairs(room, pairs)
    tasks = plan_tasks(pair_list, per_pair, mode, seed, test_fraction)
    if chunk_size < 1:
        raise ConfigError(f"chunk size must be >= 1, got {chunk_size}")
    description = _run_description(room, room_file, pair_list, per_pair, mode, seed, test_fraction, chunk_size, config)
    _preflight(room, config, pair_list)
    chunks = [tasks[i : i + chunk_size] for i in range(0, len(tasks), chunk_size)]
    return DatasetPlan(room, room_file, room_file.read_text(), seed, config, tasks, chunks, description)


def _check_chunks_on_disk(out: Path, n_chunks: int) -> None:
    """Fail before any work when a finished chunk of an interrupted run cannot be read back."""
    for k in range(n_chunks):
        path = chunk_path(out, k)
        if path.is_file():
            arrays = read_arrays(path)
            missing = [key for key in CHUNK_ARRAYS if key not in arrays]
            if missing:
                raise ConfigError(f"{path}: not a chunk of this run (missing arrays {missing}); delete it to redo it")


def run_chunks(
    plan: DatasetPlan,
    out: Path,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    stop_after_chunks: int | None = None,
) -> int:
    """Generate the chunks not yet in ``out`` (at most ``stop_after_chunks``); the number now done."""
    _check_chunks_on_disk(out, len(plan.chunks))
    missing = [k for k in range(len(plan.chunks)) if not chunk_path(out, k).is_file()]
    pending = missing if stop_after_chunks is None else missing[:stop_after_chunks]
    chunk_path(out, 0).parent.mkdir(parents=True, exist_ok=True)
    bar = _progress_bar(len(plan.tasks), len(plan.tasks) - sum(len(plan.chunks[k]) for k in missing), progress)
    failures = 0
    # Local runs keep only a few chunks in flight, so that each is written as soon as it is done
    # (an interruption loses at most those); a cluster gets them all at once.
    max_in_flight = len(pending) if scheduler else 2 * workers
    queue = iter(pending)
    with make_executor(workers, scheduler) as executor:
        in_flight = {}

        def submit_next() -> None:
            k = next(queue, None)
            if k is not None:
                tasks = [asdict(t) for t in plan.chunks[k]]
                arguments = (plan.room_text, str(plan.room_file), plan.config.to_dict(), plan.seed, tasks)
                in_flight[executor.submit(run_chunk, *arguments)] = k

        for _ in range(max_in_flight):
            submit_next()
        while in_flight:
            done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            for future in done:
                k = in_flight.pop(future)
                arrays = future.result()
                write_arrays(chunk_path(out, k), arrays)
                failures += len(arrays["failed_task"])
                bar.update(len(plan.chunks[k]))
                bar.set_postfix(failed=failures)
                submit_next()
    bar.close()
    return sum(chunk_path(out, k).is_file() for k in range(len(plan.chunks)))


def generate_dataset(
    room_file: str | Path,
    out: str | Path,
    pairs: str = "all",
    per_pair: int = 20,
    mode: str = "both",
    seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    config: GeneratorConfig | None = None,
    test_fraction: float = 0.2,
    chunk_size: int = 4,
    progress: bool = True,
    stop_after_chunks: int | None = None,
) -> dict:
    """Generate a dataset into ``out``: :func:`plan_dataset`, :func:`run_chunks`, :func:`merge_chunks`.

    Returns the run's status, ``complete``, ``chunks_done`` and ``chunks``, which a complete run's
    manifest (as written) holds too. A run stopped early (``stop_after_chunks`` chunks, as an
    interruption would) returns only the status; call again with ``resume=True`` to finish it.
    """
    out = Path(out)
    plan = plan_dataset(room_file, pairs, per_pair, mode, seed, config, test_fraction, chunk_size)
    _prepare_output(out, plan.description, resume)
    done = run_chunks(plan, out, workers, scheduler, progress, stop_after_chunks)
    status = {"complete": done == len(plan.chunks), "chunks_done": done, "chunks": len(plan.chunks)}
    if not status["complete"]:
        return status
    return merge_chunks(plan, out)


def _progress_bar(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="traj", desc="trajectories", disable=not enabled, dynamic_ncols=True)


def merge_chunks(plan: DatasetPlan, out: Path) -> dict:
    """Merge the chunks of ``out`` in task order into ``trajectories.npz`` and write ``manifest.yaml``."""
    parts = [read_arrays(chunk_path(out, k)) for k in range(len(plan.chunks))]
    place_names = [str(n) for n in parts[0]["place_names"]]
    merged = _concatenate(parts)
    merged["place_names"] = np.array(place_names, dtype="U64")
    write_arrays(out / "trajectories.npz", merged)
    failed = {int(t): str(r) for part in parts for t, r in zip(part["failed_task"], part["failed_reason"])}
    manifest = _manifest(plan.room, plan.description, plan.tasks, merged, failed)
    manifest.update(complete=True, chunks_done=len(plan.chunks), chunks=len(plan.chunks))
    with atomic_path(out / "manifest.yaml") as temporary:
        temporary.write_text(yaml.safe_dump(manifest, sort_keys=False, width=120))
    return manifest


def _concatenate(parts: list[dict]) -> dict:
    offsets, shift = [np.zeros(1, dtype=np.int64)], 0
    for part in parts:
        offsets.append(part["offsets"][1:] + shift)
        shift += int(part["offsets"][-1])
    merged = {"offsets": np.concatenate(offsets)}
    for key in (
        "t",
        "x",
        "y",
        "heading",
        "speed",
        "turn_rate",
        "activity",
        "task",
        "start",
        "goal",
        "aided",
        "split",
        "max_speed",
        "support_weight",
    ):
        merged[key] = np.concatenate([part[key] for part in parts])
    return merged


def _manifest(room: Room, description: dict, tasks: list[Task], merged: dict, failed: dict) -> dict:
    import fallplan

    solved = len(merged["task"])
    by_mode = {}
    for aided, name in ((False, "unaided"), (True, "aided")):
        requested = sum(t.aided == aided for t in tasks)
        if requested:
            ok = int(np.sum(merged["aided"] == aided))
            by_mode[name] = {"requested": requested, "solved": ok, "failed": requested - ok}
    return {
        "fallplan_version": fallplan.__version__,
        "drake_version": _distribution_version("drake"),
        "numpy_version": np.__version__,
        "python_version": platform.python_version(),
        "room_file": description["room_file"],
        "room_sha256": room.sha256,
        "room_name": room.name,
        "seed": description["seed"],
        "pairs": description["pairs"],
        "per_pair": description["per_pair"],
        "mode": description["mode"],
        "generator": description["generator"],
        "counts": {
            "requested": len(tasks),
            "solved": solved,
            "failed": len(failed),
            "samples": int(merged["offsets"][-1]),
            **by_mode,
        },
        "split": {
            "test_fraction": description["test_fraction"],
            "train": int(np.sum(merged["split"] == TRAIN)),
            "test": int(np.sum(merged["split"] == TEST)),
        },
        "failures": [
            {
                "task": t,
                "start": tasks[t].start,
                "goal": tasks[t].goal,
                "aided": tasks[t].aided,
                "sample": tasks[t].sample,
                "reason": failed[t],
            }
            for t in sorted(failed)
        ],
    }


def _distribution_version(name: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None
