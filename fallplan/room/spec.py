"""The room specification: a YAML file parsed once into typed, frozen dataclasses.

A :class:`Room` is the single source of truth for everything that knows about the room: the
fall-score grid, the 2-D geometry used by the planners and the Drake scene are all built from it.
The YAML schema is documented in ``models/rooms/README.md``; :func:`load_room` reads a file and
:func:`room_from_dict` validates an already parsed mapping.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fallplan.errors import RoomSpecError
from fallplan.room import polygons

#: Floor risk of each named floor type (the authors' fall-risk model).
FLOOR_TYPE_RISK = {"tile": 1.0, "rubber": 1.05, "carpet": 1.1}

#: How far (m) a rectangle's corners may be from a true rectangle.
RECTANGLE_TOLERANCE_M = 1e-6


def _frozen_array(values) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Pose2:
    """A planar pose in the room frame (metres, radians)."""

    x: float
    y: float
    heading: float = 0.0

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


@dataclass(frozen=True)
class Area:
    """A named floor area (a room of the suite) with its floor risk."""

    name: str
    polygon: np.ndarray  # (N, 2) vertices, counter-clockwise, not repeated
    floor_risk: float


@dataclass(frozen=True)
class Furniture:
    """A piece of furniture: an oriented rectangle with a height and a support level."""

    name: str
    kind: str
    polygon: np.ndarray  # (4, 2) corners, counter-clockwise
    height: float
    support: float

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Centre (2,), size (2,) along the box axes, and yaw of the rectangle."""
        return polygons.rectangle_to_box(self.polygon)


@dataclass(frozen=True)
class Wall:
    """A straight wall segment with a thickness (its centre line is start-end)."""

    start: np.ndarray
    end: np.ndarray
    thickness: float
    height: float

    @property
    def polygon(self) -> np.ndarray:
        """The wall's footprint rectangle, counter-clockwise."""
        return polygons.segment_rectangle(self.start, self.end, self.thickness)


@dataclass(frozen=True)
class Door:
    """A doorway region; standing in it lowers support."""

    name: str
    polygon: np.ndarray
    support: float


@dataclass(frozen=True)
class Light:
    """A point light on the ceiling (its floor position) with an intensity."""

    position: np.ndarray
    intensity: float


@dataclass(frozen=True)
class PlaceEnd:
    """Where a patient stands (``pose``) when leaving or arriving at a place, and where they sit."""

    pose: Pose2
    sitting_point: np.ndarray | None = None


@dataclass(frozen=True)
class Place:
    """A named place patients leave from or walk to (bed side, toilet, door...)."""

    name: str
    start: PlaceEnd | None
    goal: PlaceEnd | None
    zone: np.ndarray | None = None
    furniture: str | None = None  # the object one sits on at this place, if any

    @property
    def is_sitting_start(self) -> bool:
        return self.start is not None and self.start.sitting_point is not None

    @property
    def is_sitting_goal(self) -> bool:
        return self.goal is not None and self.goal.sitting_point is not None


@dataclass(frozen=True)
class RobotStart:
    """Initial pose of the robot base; the walker is in its grip, ahead of the base.

    The walker's pose is not part of the file: it is where the robot holds it
    (:func:`fallplan.robot.reach.walker_position`), the one truth every module uses.
    """

    name: str
    robot: Pose2


@dataclass(frozen=True)
class FallMapExtent:
    """The region the fall-score grid covers: lower-left corner and size (m)."""

    origin: np.ndarray
    size: np.ndarray


@dataclass(frozen=True)
class Room:
    """A hospital room: floor areas, furniture, walls, doors, lights, places and goal sets."""

    name: str
    source: str
    sha256: str
    areas: tuple[Area, ...]
    furniture: tuple[Furniture, ...]
    walls: tuple[Wall, ...]
    doors: tuple[Door, ...]
    lights: tuple[Light, ...]
    places: tuple[Place, ...]
    goal_sets: dict[str, dict[str, float]] = field(hash=False)
    robot_starts: tuple[RobotStart, ...]
    fall_map: FallMapExtent

    def place(self, name: str) -> Place:
        """The place called ``name``; :class:`RoomSpecError` if there is none."""
        for place in self.places:
            if place.name == name:
                return place
        known = ", ".join(p.name for p in self.places)
        raise RoomSpecError(self.source, "places", f"no place named {name!r} (known: {known})")

    def goals_of(self, start: str) -> dict[str, float]:
        """Goal names and prior probabilities for a patient leaving ``start``."""
        if start not in self.goal_sets:
            known = ", ".join(self.goal_sets)
            raise RoomSpecError(self.source, "goal_sets", f"no goal set for start {start!r} (known: {known})")
        return dict(self.goal_sets[start])

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower-left and upper-right corners of the union of floor areas."""
        vertices = np.vstack([a.polygon for a in self.areas])
        return vertices.min(axis=0), vertices.max(axis=0)


# ---------------------------------------------------------------------------------------------
# Loading and validation


def load_room(path: str | Path) -> Room:
    """Read and validate a room YAML file.

    Raises
    ------
    RoomSpecError
        For a missing or unreadable file, invalid YAML (with its line), or any invalid field.
    """
    path = Path(path)
    source = str(path)
    try:
        raw_bytes = path.read_bytes()
    except OSError as error:
        raise RoomSpecError(source, "", f"cannot read the file ({error.strerror})") from None
    try:
        text = raw_bytes.decode("utf-8")
    except UnicodeDecodeError as error:
        raise RoomSpecError(source, "", f"not UTF-8 text (byte {error.start})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "unknown line"
        problem = getattr(error, "problem", None) or "invalid YAML"
        raise RoomSpecError(source, "", f"invalid YAML at {where}: {problem}") from None
    return room_from_dict(data, source=source, sha256=hashlib.sha256(raw_bytes).hexdigest())


def room_from_dict(data: Any, source: str = "<memory>", sha256: str | None = None) -> Room:
    """Validate a parsed room mapping and build a :class:`Room`."""
    if sha256 is None:
        sha256 = hashlib.sha256(yaml.safe_dump(data, sort_keys=True).encode()).hexdigest()
    reader = _Reader(source)
    if data is None:
        raise RoomSpecError(source, "", "the file is empty")
    top = reader.mapping(
        data,
        "",
        required=("name", "areas", "furniture", "walls", "places"),
        optional=("description", "doors", "lights", "goal_sets", "robot_starts", "fall_map"),
    )
    areas = tuple(
        _area(reader, a, f"areas[{i}]") for i, a in enumerate(reader.sequence(top["areas"], "areas", min_len=1))
    )
    furniture = tuple(
        _furniture(reader, o, f"furniture[{i}]") for i, o in enumerate(reader.sequence(top["furniture"], "furniture"))
    )
    walls = tuple(_wall(reader, w, f"walls[{i}]") for i, w in enumerate(reader.sequence(top["walls"], "walls")))
    doors = tuple(_door(reader, d, f"doors[{i}]") for i, d in enumerate(reader.sequence(top.get("doors", []), "doors")))
    lights = tuple(
        _light(reader, lamp, f"lights[{i}]") for i, lamp in enumerate(reader.sequence(top.get("lights", []), "lights"))
    )
    places = tuple(
        _place(reader, p, f"places[{i}]") for i, p in enumerate(reader.sequence(top["places"], "places", min_len=1))
    )
    goal_sets = _goal_sets(reader, top.get("goal_sets", {}), places)
    robot_starts = tuple(
        _robot_start(reader, r, f"robot_starts[{i}]")
        for i, r in enumerate(reader.sequence(top.get("robot_starts", []), "robot_starts"))
    )
    fall_map = _fall_map(reader, top.get("fall_map"), areas)
    room = Room(
        name=reader.string(top["name"], "name"),
        source=source,
        sha256=sha256,
        areas=areas,
        furniture=furniture,
        walls=walls,
        doors=doors,
        lights=lights,
        places=places,
        goal_sets=goal_sets,
        robot_starts=robot_starts,
        fall_map=fall_map,
    )
    _check_names_unique(reader, places, "places")
    _check_place_positions(reader, room)
    return room


class _Reader:
    """Type checks that raise :class:`RoomSpecError` naming the source, field and value."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field_path: str, message: str) -> RoomSpecError:
        return RoomSpecError(self.source, field_path or "(top level)", message)

    def mapping(self, value, path, required=(), optional=()) -> dict:
        if not isinstance(value, dict):
            raise self.fail(path, f"expected a mapping, got {_describe(value)}")
        for key in value:
            if key not in required and key not in optional:
                allowed = ", ".join(list(required) + list(optional))
                raise self.fail(_join(path, str(key)), f"unknown key {key!r} (allowed: {allowed})")
        for key in required:
            if key not in value:
                raise self.fail(_join(path, key), "missing required key")
        return value

    def dictionary(self, value, path) -> dict:
        """A mapping whose keys are names chosen by the user (not schema keys)."""
        if not isinstance(value, dict):
            raise self.fail(path, f"expected a mapping, got {_describe(value)}")
        for key in value:
            self.string(key, f"{path} (key)")
        return value

    def sequence(self, value, path, min_len=0) -> list:
        if not isinstance(value, list):
            raise self.fail(path, f"expected a list, got {_describe(value)}")
        if len(value) < min_len:
            raise self.fail(path, f"expected at least {min_len} entries, got {len(value)}")
        return value

    def string(self, value, path) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.fail(path, f"expected a non-empty string, got {_describe(value)}")
        return value

    def number(self, value, path, positive=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(path, f"expected a finite number, got {_describe(value)}")
        if positive and value <= 0:
            raise self.fail(path, f"must be > 0, got {value!r}")
        return float(value)

    def vector(self, value, path, length) -> np.ndarray:
        items = self.sequence(value, path)
        if len(items) != length:
            raise self.fail(path, f"expected {length} numbers, got {_describe(value)}")
        return _frozen_array([self.number(v, f"{path}[{i}]") for i, v in enumerate(items)])

    def pose(self, value, path) -> Pose2:
        items = self.sequence(value, path)
        if len(items) not in (2, 3):
            raise self.fail(path, f"expected [x, y] or [x, y, heading], got {_describe(value)}")
        x, y, *rest = (self.number(v, f"{path}[{i}]") for i, v in enumerate(items))
        return Pose2(x, y, rest[0] if rest else 0.0)

    def polygon(self, value, path) -> np.ndarray:
        """A closed polygon (first vertex repeated last), returned open and counter-clockwise."""
        items = self.sequence(value, path)
        if len(items) < 4:
            raise self.fail(
                path, f"a closed polygon needs at least 4 vertices (3 + the first repeated), got {len(items)}"
            )
        vertices = np.array([self.vector(v, f"{path}[{i}]", 2) for i, v in enumerate(items)])
        if not np.array_equal(vertices[0], vertices[-1]):
            raise self.fail(
                path, f"polygon is not closed: first vertex {vertices[0].tolist()} != last {vertices[-1].tolist()}"
            )
        vertices = vertices[:-1]
        crossing = polygons.first_self_intersection(vertices)
        if crossing is not None:
            i, j = crossing
            raise self.fail(path, f"polygon self-intersects (edge {i} crosses edge {j})")
        area = polygons.signed_area(vertices)
        if abs(area) < 1e-9:
            raise self.fail(path, f"polygon has zero area ({area:.3g} m^2)")
        return _frozen_array(vertices if area > 0 else vertices[::-1])


def _describe(value) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text[:60] + '...' if len(text) > 60 else text}"


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _area(reader: _Reader, value, path) -> Area:
    entry = reader.mapping(value, path, required=("name", "polygon"), optional=("floor_type", "floor_risk"))
    if ("floor_type" in entry) == ("floor_risk" in entry):
        raise reader.fail(path, "give exactly one of floor_type or floor_risk")
    if "floor_type" in entry:
        floor_type = entry["floor_type"]
        if floor_type not in FLOOR_TYPE_RISK:
            raise reader.fail(
                f"{path}.floor_type", f"unknown floor type {floor_type!r} (known: {', '.join(FLOOR_TYPE_RISK)})"
            )
        risk = FLOOR_TYPE_RISK[floor_type]
    else:
        risk = reader.number(entry["floor_risk"], f"{path}.floor_risk", positive=True)
    return Area(reader.string(entry["name"], f"{path}.name"), reader.polygon(entry["polygon"], f"{path}.polygon"), risk)


def _furniture(reader: _Reader, value, path) -> Furniture:
    entry = reader.mapping(value, path, required=("name", "kind", "height", "support"), optional=("polygon", "box"))
    if ("polygon" in entry) == ("box" in entry):
        raise reader.fail(path, "give exactly one of polygon or box")
    if "polygon" in entry:
        polygon = reader.polygon(entry["polygon"], f"{path}.polygon")
        error = polygons.rectangle_error(polygon)
        if error > RECTANGLE_TOLERANCE_M:
            raise reader.fail(f"{path}.polygon", f"furniture must be a rectangle (corners off by {error:.3g} m)")
    else:
        box = reader.mapping(entry["box"], f"{path}.box", required=("center", "size"), optional=("yaw",))
        center = reader.vector(box["center"], f"{path}.box.center", 2)
        size = reader.vector(box["size"], f"{path}.box.size", 2)
        if np.any(size <= 0):
            raise reader.fail(f"{path}.box.size", f"must be > 0, got {size.tolist()}")
        yaw = reader.number(box.get("yaw", 0.0), f"{path}.box.yaw")
        polygon = _frozen_array(polygons.box_corners(center, size, yaw))
    return Furniture(
        name=reader.string(entry["name"], f"{path}.name"),
        kind=reader.string(entry["kind"], f"{path}.kind"),
        polygon=polygon,
        height=reader.number(entry["height"], f"{path}.height", positive=True),
        support=reader.number(entry["support"], f"{path}.support", positive=True),
    )


def _wall(reader: _Reader, value, path) -> Wall:
    entry = reader.mapping(value, path, required=("start", "end", "thickness"), optional=("height",))
    start = reader.vector(entry["start"], f"{path}.start", 2)
    end = reader.vector(entry["end"], f"{path}.end", 2)
    if np.linalg.norm(end - start) < 1e-6:
        raise reader.fail(path, f"wall has zero length (start {start.tolist()} = end)")
    return Wall(
        start=start,
        end=end,
        thickness=reader.number(entry["thickness"], f"{path}.thickness", positive=True),
        height=reader.number(entry.get("height", 2.4), f"{path}.height", positive=True),
    )


def _door(reader: _Reader, value, path) -> Door:
    entry = reader.mapping(value, path, required=("name", "polygon", "support"))
    return Door(
        name=reader.string(entry["name"], f"{path}.name"),
        polygon=reader.polygon(entry["polygon"], f"{path}.polygon"),
        support=reader.number(entry["support"], f"{path}.support", positive=True),
    )


def _light(reader: _Reader, value, path) -> Light:
    entry = reader.mapping(value, path, required=("position", "intensity"))
    return Light(
        position=reader.vector(entry["position"], f"{path}.position", 2),
        intensity=reader.number(entry["intensity"], f"{path}.intensity", positive=True),
    )


def _place_end(reader: _Reader, value, path) -> PlaceEnd:
    entry = reader.mapping(value, path, required=("pose",), optional=("sitting_point",))
    sitting = entry.get("sitting_point")
    return PlaceEnd(
        pose=reader.pose(entry["pose"], f"{path}.pose"),
        sitting_point=None if sitting is None else reader.vector(sitting, f"{path}.sitting_point", 2),
    )


def _place(reader: _Reader, value, path) -> Place:
    entry = reader.mapping(value, path, required=("name",), optional=("start", "goal", "zone", "furniture"))
    if "start" not in entry and "goal" not in entry:
        raise reader.fail(path, "a place needs a start, a goal or both")
    return Place(
        name=reader.string(entry["name"], f"{path}.name"),
        start=_place_end(reader, entry["start"], f"{path}.start") if "start" in entry else None,
        goal=_place_end(reader, entry["goal"], f"{path}.goal") if "goal" in entry else None,
        zone=reader.polygon(entry["zone"], f"{path}.zone") if "zone" in entry else None,
        furniture=reader.string(entry["furniture"], f"{path}.furniture") if "furniture" in entry else None,
    )


def _goal_sets(reader: _Reader, value, places) -> dict[str, dict[str, float]]:
    entries = reader.dictionary(value, "goal_sets")
    by_name = {p.name: p for p in places}
    goal_sets = {}
    for start, goals in entries.items():
        path = f"goal_sets.{start}"
        if start not in by_name or by_name[start].start is None:
            raise reader.fail(path, f"{start!r} is not a place with a start pose")
        goals = reader.dictionary(goals, path)
        if not goals:
            raise reader.fail(path, "a goal set needs at least one goal")
        priors = {}
        for goal, prior in goals.items():
            if goal not in by_name or by_name[goal].goal is None:
                raise reader.fail(f"{path}.{goal}", f"{goal!r} is not a place with a goal pose")
            if goal == start:
                raise reader.fail(f"{path}.{goal}", "a goal must differ from its start")
            priors[goal] = reader.number(prior, f"{path}.{goal}", positive=True)
        total = sum(priors.values())
        if abs(total - 1.0) > 1e-6:
            raise reader.fail(path, f"priors must sum to 1, got {total:.6g}")
        goal_sets[start] = priors
    return goal_sets


def _robot_start(reader: _Reader, value, path) -> RobotStart:
    if isinstance(value, dict) and "walker" in value:
        raise reader.fail(
            f"{path}.walker",
            f"{value['walker']!r}: the walker is where the robot holds it (ahead of the base); remove this field",
        )
    entry = reader.mapping(value, path, required=("name", "robot"))
    return RobotStart(
        name=reader.string(entry["name"], f"{path}.name"), robot=reader.pose(entry["robot"], f"{path}.robot")
    )


def _fall_map(reader: _Reader, value, areas) -> FallMapExtent:
    if value is None:
        lower = np.min([a.polygon.min(axis=0) for a in areas], axis=0)
        upper = np.max([a.polygon.max(axis=0) for a in areas], axis=0)
        return FallMapExtent(_frozen_array(lower), _frozen_array(upper - lower))
    entry = reader.mapping(value, "fall_map", required=("origin", "size"))
    size = reader.vector(entry["size"], "fall_map.size", 2)
    if np.any(size <= 0):
        raise reader.fail("fall_map.size", f"must be > 0, got {size.tolist()}")
    return FallMapExtent(reader.vector(entry["origin"], "fall_map.origin", 2), size)


def _check_names_unique(reader: _Reader, items, path):
    seen = set()
    for i, item in enumerate(items):
        if item.name in seen:
            raise reader.fail(f"{path}[{i}].name", f"duplicate name {item.name!r}")
        seen.add(item.name)


def _check_place_positions(reader: _Reader, room: Room):
    """Standing poses must be on the floor and clear of furniture; sitting points on the floor."""
    furniture_names = {f.name for f in room.furniture}
    for i, place in enumerate(room.places):
        path = f"places[{i}]"
        if place.furniture is not None and place.furniture not in furniture_names:
            raise reader.fail(f"{path}.furniture", f"unknown furniture {place.furniture!r}")
        for end_name in ("start", "goal"):
            end = getattr(place, end_name)
            if end is None:
                continue
            xy = end.pose.xy
            if not any(polygons.contains(a.polygon, xy[None])[0] for a in room.areas):
                raise reader.fail(f"{path}.{end_name}.pose", f"{xy.tolist()} is outside every area of the room")
            for item in room.furniture:
                if polygons.contains(item.polygon, xy[None])[0]:
                    raise reader.fail(f"{path}.{end_name}.pose", f"{xy.tolist()} is inside furniture {item.name!r}")
            if end.sitting_point is not None:
                inside = [f.name for f in room.furniture if polygons.contains(f.polygon, end.sitting_point[None])[0]]
                if inside and place.furniture not in inside:
                    raise reader.fail(
                        f"{path}.{end_name}.sitting_point",
                        f"{end.sitting_point.tolist()} is inside {inside[0]!r}, which is not this place's furniture",
                    )
