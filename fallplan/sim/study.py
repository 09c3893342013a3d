"""One experiment protocol over several rooms: which room design, and which robot start, prevents most.

A study config is an experiment config (:mod:`fallplan.sim.experiment`) whose ``room`` is replaced
by a list ``rooms``; everything else is the protocol every room shares. Each entry names a room
file (a bundled name or a path) or a design-study blueprint (imported with
:func:`fallplan.room.herd.import_herd` when its room file is missing), the robot start for that
room and optionally its own patient starts::

    rooms:
      - {name: room2, room: room2, robot_start: main_door}
      - {name: Room-3, blueprint: ../../shared/reference/herd/Room-3-Inboard-Headwall_day.png}
    dataset: {out: ../out/designs/{room}/dataset, pairs: starts, per_pair: 6}
    models: {out: ../out/designs/{room}/models}
    ...

Every room has its own dataset, models and patients (they belong to one room's hash), so those
``out`` paths hold ``{room}``, replaced by the entry's name. The run writes one experiment folder
per room, ``OUT/NAME/`` (its own ``summary.md``), imported rooms under ``OUT/rooms/NAME.yaml``, and
across rooms ``OUT/rooms.csv`` and ``OUT/summary.md``: per room and start, the no-intervention CVaR
and the method with the largest paired CVaR reduction against it, with its 95 % interval.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

from fallplan.errors import ConfigError
from fallplan.io import atomic_path
from fallplan.room.spec import load_room
from fallplan.sim.experiment import (
    ConfigReader,
    ExperimentConfig,
    experiment_from_data,
    format_value,
    read_experiment_file,
    resolve_room,
    run_experiment,
    write_csv,
)

ROOM_PLACEHOLDER = "{room}"
ROOM_COLUMNS = (
    "room",
    "start",
    "robot_start",
    "none_cvar_30",
    "none_cvar_low",
    "none_cvar_high",
    "best_method",
    "best_cvar_reduction",
    "best_reduction_low",
    "best_reduction_high",
    "best_handoff_rate",
)
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


@dataclass(frozen=True)
class RoomEntry:
    """One room of a study.

    name : folder and table label (letters, digits, ``_ . -``)
    room : a bundled room name or a room YAML path (relative to the config); or
    blueprint : a design-study day blueprint (PNG), imported when ``OUT/rooms/NAME.yaml`` is missing
    robot_start : the robot start of this room (default: the protocol's, else the room's first)
    starts : this room's patient starts (default: the protocol's)
    """

    name: str
    room: str | None = None
    blueprint: Path | None = None
    robot_start: str | None = None
    starts: tuple[str, ...] | None = None

    def __post_init__(self):
        if not _NAME.fullmatch(self.name):
            raise ConfigError(f"name: expected letters, digits, '_', '.' or '-', got {self.name!r}")
        if (self.room is None) == (self.blueprint is None):
            raise ConfigError(f"{self.name}: give exactly one of 'room' and 'blueprint'")


@dataclass(frozen=True)
class StudyConfig:
    path: Path
    rooms: tuple[RoomEntry, ...]
    protocol: dict

    def room_file(self, entry: RoomEntry, out: Path) -> Path:
        if entry.blueprint is not None:
            return (out / "rooms" / f"{entry.name}.yaml").resolve()
        return resolve_room(self.path, entry.room, f"rooms: {entry.name}: room")


def is_study(path: str | Path) -> bool:
    """Whether the experiment config at ``path`` lists several rooms."""
    return "rooms" in read_experiment_file(Path(path))


def load_study(path: str | Path) -> StudyConfig:
    """Read a study config; the rooms themselves are read (and imported) by :func:`experiments_of`."""
    path = Path(path)
    data = read_experiment_file(path)
    if "room" in data:
        raise ConfigError(f"{path}: room: a study lists its rooms under 'rooms' (drop 'room')")
    entries = data.pop("rooms")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: rooms: expected a list of rooms, got {entries!r}")
    reader = ConfigReader(path)
    rooms = tuple(reader.build(RoomEntry, entry, f"rooms[{i}]") for i, entry in enumerate(entries))
    names = [r.name for r in rooms]
    for name in names:
        if names.count(name) > 1:
            raise ConfigError(f"{path}: rooms: the name {name!r} is used twice")
    for section in ("dataset", "models", "patients"):
        out = data[section].get("out") if isinstance(data.get(section), dict) else None
        if out is not None and ROOM_PLACEHOLDER not in str(out):
            raise ConfigError(
                f"{path}: {section}.out: every room needs its own folder; put {ROOM_PLACEHOLDER} in {out!r}"
            )
    return StudyConfig(path, rooms, data)


def experiments_of(study: StudyConfig, out: str | Path, scenarios: int | None = None) -> list[ExperimentConfig]:
    """One checked experiment config per room; blueprints without a room file are imported first."""
    out = Path(out)
    configs = []
    for entry in study.rooms:
        room_file = study.room_file(entry, out)
        if entry.blueprint is not None and not room_file.is_file():
            _import_blueprint(entry, room_file)
        data = _for_room(study.protocol, entry)
        try:
            configs.append(experiment_from_data(study.path, data, room_file, scenarios))
        except ConfigError as error:
            raise ConfigError(f"rooms: {entry.name}: {error}") from None
    return configs


def _for_room(protocol: dict, entry: RoomEntry) -> dict:
    data = {}
    for key, value in protocol.items():
        if isinstance(value, dict) and isinstance(value.get("out"), str):
            value = {**value, "out": value["out"].replace(ROOM_PLACEHOLDER, entry.name)}
        data[key] = value
    if entry.starts is not None:
        data["starts"] = list(entry.starts)
    if entry.robot_start is not None:
        data["scenario"] = {**(data.get("scenario") or {}), "robot_start": entry.robot_start}
    return data


def _import_blueprint(entry: RoomEntry, room_file: Path) -> None:
    from fallplan.room.herd import import_herd, write_room_yaml

    if not entry.blueprint.is_file():
        raise ConfigError(f"rooms: {entry.name}: blueprint: no such file {entry.blueprint}")
    room_file.parent.mkdir(parents=True, exist_ok=True)
    write_room_yaml(import_herd(entry.blueprint), room_file)


def run_study(
    study: StudyConfig,
    out: str | Path,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    scenarios: int | None = None,
) -> dict:
    """Run the protocol in every room (``OUT/NAME``), then write the table across rooms."""
    out = Path(out)
    configs = experiments_of(study, out, scenarios)  # every room read and checked before any run
    timings = {}
    for entry, config in zip(study.rooms, configs):
        timings[entry.name] = run_experiment(config, out / entry.name, workers, scheduler, progress)
    write_room_table(study, configs, out)
    return timings


def room_rows(entry: RoomEntry, config: ExperimentConfig, folder: Path) -> list[dict]:
    """Per start of one room: no-intervention CVaR and the largest paired CVaR reduction against it."""
    summary = _read_csv(folder / "summary.csv")
    paired = _read_csv(folder / "paired.csv")
    robot_start = config.scenario.robot_start or load_room(config.room_file).robot_starts[0].name
    rows = []
    for start in config.starts:
        none = next((r for r in summary if r["start"] == start and r["method"] == "none"), None)
        reductions = [
            p for p in paired if p["start"] == start and p["baseline"] == "none" and p["statistic"] == "cvar_30"
        ]
        if none is None or not reductions:
            raise ConfigError(f"{folder}: the study table needs the method 'none' and at least one other")
        best = min(reductions, key=lambda p: float(p["difference"]))
        handoff = next(r for r in summary if r["start"] == start and r["method"] == best["method"])
        rows.append(
            {
                "room": entry.name,
                "start": start,
                "robot_start": robot_start,
                "none_cvar_30": float(none["cvar_30"]),
                "none_cvar_low": float(none["cvar_low"]),
                "none_cvar_high": float(none["cvar_high"]),
                "best_method": best["method"],
                "best_cvar_reduction": float(best["difference"]),
                "best_reduction_low": float(best["low"]),
                "best_reduction_high": float(best["high"]),
                "best_handoff_rate": float(handoff["handoff_rate"]),
            }
        )
    return rows


def write_room_table(study: StudyConfig, configs: list[ExperimentConfig], out: Path) -> list[dict]:
    """``OUT/rooms.csv`` and ``OUT/summary.md`` across the rooms."""
    rows = [row for entry, c in zip(study.rooms, configs) for row in room_rows(entry, c, out / entry.name)]
    write_csv(out / "rooms.csv", ROOM_COLUMNS, [[format_value(r[c]) for c in ROOM_COLUMNS] for r in rows])
    first = configs[0]
    lines = [
        f"# Study: {len(configs)} rooms; {first.scenarios} scenarios per start; seed {first.seed}",
        "",
        "Per room and patient start: the pooled CVaR 30 % of the fall scores without intervention, and the "
        "method with the largest paired CVaR reduction against it (same patients) with its 95 % bootstrap "
        "interval over patients. Each room's own tables are in its folder.",
        "",
        "| room | start | robot start | no intervention: CVaR 30 % | best method | Δ CVaR 30 % [95 %] "
        "| hand-off rate |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| [{r['room']}]({r['room']}/summary.md) | {r['start']} | {r['robot_start']} | "
            f"{r['none_cvar_30']:.2f} [{r['none_cvar_low']:.2f}, {r['none_cvar_high']:.2f}] | {r['best_method']} | "
            f"{r['best_cvar_reduction']:+.3f} [{r['best_reduction_low']:+.3f}, {r['best_reduction_high']:+.3f}] | "
            f"{r['best_handoff_rate']:.2f} |"
        )
    with atomic_path(out / "summary.md") as temporary:
        temporary.write_text("\n".join(lines) + "\n")
    return rows


def _read_csv(path: Path) -> list[dict]:
    with open(path) as handle:
        return list(csv.DictReader(handle))
