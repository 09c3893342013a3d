"""What a blueprint never holds, as marked defaults: places, goal sets and a robot start.

- places: the patient stands ``STAND_OFF_M`` beside the bed's two long sides (Bed_L, Bed_R: left and
  right when walking from the bed's head, the end nearer a wall, to its foot), in front of each
  chair and the toilet (the side with the most room) and sits on it; stands in front of each sink
  (the bathroom's is Sink-Bath) and just inside the main door;
- goal sets: from every place to every other, equally likely;
- a robot start: the free base pose nearest to the main door's place whose base and walker
  footprints keep ``ROBOT_CLEARANCE_M`` from the room.

Defaults the pipeline checks reject (no path at the aided clearance, a blocked pose) are left out,
and the import's notes say which.
"""

from __future__ import annotations

import math

import numpy as np

from fallplan.errors import RoomSpecError
from fallplan.room import polygons
from fallplan.room.geometry import Rectangles

STAND_OFF_M = 0.3
#: Standing poses keep at least this from furniture and walls (more than the unaided clearance).
STANDING_CLEARANCE_M = 0.15
ROBOT_CLEARANCE_M = 0.06
SEATS = {"bed", "chair", "toilet", "sofa"}


class _Layout:
    """Obstacles and floor of the imported room, for choosing default poses."""

    def __init__(self, data: dict):
        names, corners = [], []
        for item in data["furniture"]:
            b = item["box"]
            names.append(item["name"])
            corners.append(polygons.box_corners(np.array(b["center"]), np.array(b["size"]), b["yaw"]))
        for i, wall in enumerate(data["walls"]):
            names.append(f"wall_{i}")
            corners.append(
                polygons.segment_rectangle(np.array(wall["start"]), np.array(wall["end"]), wall["thickness"])
            )
        self.obstacles = Rectangles.from_polygons(names, corners)
        self.areas = [np.array(a["polygon"][:-1]) for a in data["areas"]]

    def clearance(self, points) -> np.ndarray:
        points = np.asarray(points, float).reshape(-1, 2)
        distance = self.obstacles.distances(points).min(axis=1) if len(self.obstacles) else np.full(len(points), 9.0)
        return np.where(self.on_floor(points), distance, -1.0)

    def on_floor(self, points) -> np.ndarray:
        points = np.asarray(points, float).reshape(-1, 2)
        inside = np.zeros(len(points), bool)
        for polygon in self.areas:
            inside |= polygons.contains(polygon, points)
        return inside

    def in_bathroom(self, point) -> bool:
        return len(self.areas) > 1 and bool(polygons.contains(self.areas[-1], np.asarray(point)[None])[0])


def add_defaults(result, source: str) -> None:
    """Add places, goal sets and a robot start to an import (in place), then drop what the checks reject."""
    data = result.data
    layout = _Layout(data)
    data["places"], comments = _places(data, layout)
    result.comments.update({("places", i): text for i, text in enumerate(comments)})
    if not data["places"]:
        raise RoomSpecError(source, "places", "no default place fits the drawn room (no bed, chair, toilet or door)")
    data["goal_sets"] = _uniform_goal_sets([p["name"] for p in data["places"]])
    candidates = _robot_candidates(data, layout)
    if not candidates:
        raise RoomSpecError(source, "robot_starts", "no free robot pose near the main door")
    data["robot_starts"] = [{"name": "main_door", "robot": candidates.pop(0)}]
    _drop_rejected(result, source, candidates)


def _side_pose(center, axis, half, layout, seat: bool):
    """The freest standing pose beside one side of a box (its outward normal ``axis``)."""
    tangent = np.array([-axis[1], axis[0]])
    best = None
    for shift in (0.0, 0.15, -0.15, 0.3, -0.3):
        for extra in (0.0, -0.1, 0.1, 0.2):
            point = center + axis * (half + STAND_OFF_M + extra) + tangent * shift
            clearance = float(layout.clearance(point)[0])
            if clearance >= STANDING_CLEARANCE_M and (best is None or clearance > best[1] + 0.05):
                best = (point, clearance)
        if best is not None:
            break
    if best is None:
        return None
    heading = math.atan2(axis[1], axis[0])
    end = {"pose": [round(float(best[0][0]), 3), round(float(best[0][1]), 3), round(heading, 4)]}
    if seat:
        end["sitting_point"] = [round(float(v), 3) for v in center + axis * max(half - 0.15, 0.0)]
    return end


def _axes(box: dict):
    yaw = box["yaw"]
    u = np.array([math.cos(yaw), math.sin(yaw)])
    v = np.array([-u[1], u[0]])
    return np.array(box["center"]), u, v, np.array(box["size"]) / 2


def _places(data: dict, layout: _Layout):
    places, comments = [], []

    def add(name, end, furniture=None, comment=""):
        place = {"name": name}
        if furniture is not None:
            place["furniture"] = furniture
        place["start"] = end
        place["goal"] = dict(end)
        places.append(place)
        comments.append(f"default: {comment}")

    counts = {}
    for item in data["furniture"]:
        kind, box = item["kind"], item["box"]
        center, u, v, half = _axes(box)
        if kind == "bed":
            head = (
                u if _wall_distance(center + u * half[0], layout) < _wall_distance(center - u * half[0], layout) else -u
            )
            foot = -head
            right = np.array([foot[1], -foot[0]])
            for name, axis in (("Bed_R", right), ("Bed_L", -right)):
                end = _side_pose(center, axis, half[1], layout, seat=True)
                if end is not None:
                    add(name, end, item["name"], f"{STAND_OFF_M} m beside the bed's long side, sitting on its edge")
        elif kind in ("chair", "toilet", "sink"):
            sides = [(u, half[0]), (-u, half[0]), (v, half[1]), (-v, half[1])]
            ends = [_side_pose(center, a, h, layout, seat=kind != "sink") for a, h in sides]
            scored = [(float(layout.clearance(e["pose"][:2])[0]), e) for e in ends if e is not None]
            if not scored:
                continue
            end = max(scored, key=lambda s: s[0])[1]
            if kind == "toilet":
                name = "Toilet"
            elif kind == "sink":
                name = "Sink-Bath" if layout.in_bathroom(center) else "Sink"
            else:
                name = "Chair-Patient" if item["name"].startswith("chair_patient") else "Chair-Visitor"
            counts[name] = counts.get(name, 0) + 1
            label = name if counts[name] == 1 else f"{name}-{counts[name]}"
            seat = kind != "sink"
            add(label, end, item["name"] if seat else None, f"in front of {item['name']}, the side with most room")
    door = next((d for d in data["doors"] if d["name"] == "main_door"), None)
    if door is not None:
        end = _door_pose(np.array(door["polygon"][:-1]), layout)
        if end is not None:
            add("Main Door", end, None, "just inside the main door, facing into the room")
    return places, comments


def _wall_distance(point, layout: _Layout) -> float:
    walls = [i for i, n in enumerate(layout.obstacles.names) if n.startswith("wall_")]
    if not walls:
        return math.inf
    return float(layout.obstacles.subset(walls).distances(np.asarray(point)[None]).min())


def _door_pose(corners: np.ndarray, layout: _Layout):
    center, size, yaw = polygons.rectangle_to_box(corners)
    short = (
        np.array([-math.sin(yaw), math.cos(yaw)]) if size[0] >= size[1] else np.array([math.cos(yaw), math.sin(yaw)])
    )
    best = None
    for direction in (short, -short):
        for distance in np.arange(0.0, 1.01, 0.1):
            point = center + direction * distance
            clearance = float(layout.clearance(point)[0])
            if clearance >= STANDING_CLEARANCE_M and not layout.in_bathroom(point):
                if best is None or distance < best[0]:
                    best = (distance, point, direction)
                break
    if best is None:
        return None
    _, point, direction = best
    heading = math.atan2(direction[1], direction[0])
    return {"pose": [round(float(point[0]), 3), round(float(point[1]), 3), round(heading, 4)]}


def _uniform_goal_sets(names: list[str]) -> dict:
    return {start: _uniform([g for g in names if g != start]) for start in names if len(names) > 1}


def _uniform(goals: list[str]) -> dict:
    if not goals:
        return {}
    share = round(1.0 / len(goals), 6)
    priors = {g: share for g in goals}
    priors[goals[-1]] = round(1.0 - share * (len(goals) - 1), 6)
    return priors


def _robot_candidates(data: dict, layout: _Layout) -> list[list[float]]:
    """Free base poses (x, y, heading) around the main door's place (or the room's middle), nearest first."""
    from fallplan.room.checks import footprint_corners

    anchor = next((p["start"]["pose"][:2] for p in data["places"] if p["name"] == "Main Door"), None)
    if anchor is None:
        anchor = np.mean(np.array(data["areas"][0]["polygon"][:-1]), axis=0)
    anchor = np.asarray(anchor, float)
    radii = np.arange(0.5, 2.51, 0.1)
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    headings = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    found = []
    for radius in radii:
        for angle in angles:
            base = anchor + radius * np.array([math.cos(angle), math.sin(angle)])
            if layout.clearance(base)[0] < 0.2:
                continue
            for heading in headings:
                pose = [float(base[0]), float(base[1]), float(heading)]
                points = np.vstack([_boundary(c) for c in footprint_corners(pose)])
                if layout.clearance(points).min() >= ROBOT_CLEARANCE_M:
                    found.append([round(pose[0], 3), round(pose[1], 3), round(wrap(float(heading)), 4)])
                    break
        if len(found) >= 8:
            break
    return found


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _boundary(corners: np.ndarray, spacing: float = 0.03) -> np.ndarray:
    points = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        points.append(a + np.arange(n)[:, None] / n * (b - a))
    return np.vstack(points)


def _drop_rejected(result, source: str, candidates: list) -> None:
    """Run the room checks (all but the robot's reach) and leave out the defaults they reject."""
    from fallplan.room.checks import check_room
    from fallplan.room.spec import room_from_dict

    data = result.data
    for _ in range(20):
        room = room_from_dict(_plain(data), source=source)
        report = check_room(room, reach=False)
        if report.ok:
            return
        fixed = False
        for error in report.errors:
            parts = error.field.split(".")
            if parts[0] == "goal_sets" and len(parts) == 3 and parts[2] in data["goal_sets"].get(parts[1], {}):
                start, goal = parts[1], parts[2]
                remaining = [g for g in data["goal_sets"][start] if g != goal]
                if remaining:
                    data["goal_sets"][start] = _uniform(remaining)
                else:
                    del data["goal_sets"][start]
                result.notes.append(f"left out the default goal {start} -> {goal}: {error.message}")
                fixed = True
            elif parts[0].startswith("robot_starts") and candidates and not fixed:
                data["robot_starts"][0]["robot"] = candidates.pop(0)
                fixed = True
        if not fixed:
            report.raise_first()
    report.raise_first()


def _plain(data: dict) -> dict:
    from fallplan.room.herd import _plain as plain

    return plain(data)
