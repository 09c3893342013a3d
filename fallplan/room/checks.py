"""Whether a valid room runs the whole pipeline: the checks ``fallplan room check`` adds to the schema's.

:func:`~fallplan.room.spec.load_room` checks that a file describes a room. These checks look at what
breaks later, in generation, reach and the closed loop:

- every robot start: the base's and the walker's footprints (the collision boxes of ``models/``)
  clear of furniture and walls and on the floor, and a reach-lattice node near it;
- every start-goal pair of ``goal_sets``: a collision-free path for the patient at the unaided and
  at the aided clearance (the grid paths that warm-start the generator);
- every place: the robot, from every start, can bring the walker within the hand-off distance.

Errors are what would make a later command fail; warnings what is merely unusual.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from fallplan.errors import ConfigError, InfeasibleError, RoomSpecError
from fallplan.patient.config import UNAIDED, GeneratorConfig
from fallplan.patient.optimization import required_clearance
from fallplan.robot.reach import DEFAULT_MARGIN_M, FOOTPRINT_BOXES, ConfigurationSpace, RobotReach
from fallplan.room import polygons
from fallplan.room.geometry import RoomGeometry
from fallplan.room.occupancy import OccupancyGrid
from fallplan.room.spec import Room

#: The executed hand-off distance (m): the patient takes a placed walker this close (0.2 m^2 squared
#: distance in the authors' simulation; ``ScenarioConfig.handoff_distance_m``).
HANDOFF_DISTANCE_M = math.sqrt(0.2)
#: Overlaps shallower than this (m) between two pieces of furniture are not reported.
OVERLAP_TOLERANCE_M = 0.01
_FOOTPRINT_NAMES = ("base", "walker")


@dataclass(frozen=True)
class Finding:
    """One problem: the dotted field it concerns and what is wrong (with the value)."""

    field: str
    message: str


@dataclass
class RoomReport:
    """The outcome of :func:`check_room`."""

    room: Room
    errors: list[Finding] = field(default_factory=list)
    warnings: list[Finding] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors

    def raise_first(self) -> None:
        """Raise the first error as a one-line :class:`RoomSpecError` (naming how many more there are)."""
        if not self.errors:
            return
        first = self.errors[0]
        more = len(self.errors) - 1
        suffix = f" (and {more} more error{'s' if more > 1 else ''})" if more else ""
        raise RoomSpecError(self.room.source, first.field, first.message + suffix)


def check_room(room: Room, space: ConfigurationSpace | None = None) -> RoomReport:
    """Run every pipeline check on a loaded room.

    Parameters
    ----------
    room : Room
    space : ConfigurationSpace, optional
        The robot's reach lattice of the room (built when not given; it takes a few seconds).

    Returns
    -------
    RoomReport with the errors and warnings, in the file's order.
    """
    report = RoomReport(room)
    geometry = RoomGeometry(room)
    _check_layout(room, geometry, report)
    paths = _check_patient_paths(room, geometry, report)
    starts_ok = _check_robot_starts(room, geometry, report)
    if starts_ok and room.robot_starts:
        _check_reach(room, space or ConfigurationSpace(geometry), paths, report)
    return report


def footprint_corners(base_pose) -> list[np.ndarray]:
    """World corners (4, 2) of the base's and the walker's footprint boxes at a base pose (x, y, theta)."""
    x, y, theta = (float(v) for v in base_pose)
    c, s = math.cos(theta), math.sin(theta)
    boxes = []
    for cx, cy, hx, hy in FOOTPRINT_BOXES:
        center = np.array([x + c * cx - s * cy, y + s * cx + c * cy])
        boxes.append(polygons.box_corners(center, np.array([2 * hx, 2 * hy]), theta))
    return boxes


def overlap_depth(a: np.ndarray, b: np.ndarray) -> float:
    """How deep two convex polygons overlap (m, the least separating-axis overlap); <= 0 when apart."""
    depth = np.inf
    for polygon in (a, b):
        edges = np.roll(polygon, -1, axis=0) - polygon
        normals = np.column_stack([-edges[:, 1], edges[:, 0]]) / np.linalg.norm(edges, axis=1)[:, None]
        for normal in normals:
            pa, pb = a @ normal, b @ normal
            depth = min(depth, min(pa.max(), pb.max()) - max(pa.min(), pb.min()))
    return float(depth)


def _obstacles(room: Room):
    items = [(f"furniture {f.name!r}", f.polygon) for f in room.furniture]
    return items + [(f"walls[{i}]", w.polygon) for i, w in enumerate(room.walls)]


def _boundary_points(corners: np.ndarray, spacing: float = 0.02) -> np.ndarray:
    points = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        points.append(a + np.arange(n)[:, None] / n * (b - a))
    return np.vstack(points)


def _check_robot_starts(room: Room, geometry: RoomGeometry, report: RoomReport) -> bool:
    """Footprints clear of the room and on the floor; False when some start is unusable."""
    ok = True
    obstacles = _obstacles(room)
    for i, start in enumerate(room.robot_starts):
        path = f"robot_starts[{i}].robot"
        pose = (start.robot.x, start.robot.y, start.robot.heading)
        for part, corners in zip(_FOOTPRINT_NAMES, footprint_corners(pose)):
            where = np.round(corners.mean(axis=0), 3).tolist()
            hits = [(name, overlap_depth(corners, polygon)) for name, polygon in obstacles]
            hits = [(name, depth) for name, depth in hits if depth > 1e-9]
            if hits:
                name, depth = max(hits, key=lambda h: h[1])
                report.errors.append(
                    Finding(
                        path,
                        f"{list(pose)}: the {part}'s footprint (centre {where}) overlaps {name} by {depth:.3f} m",
                    )
                )
                ok = False
                continue
            boundary = _boundary_points(corners)
            off = ~geometry.on_floor(boundary)
            if off.any():
                report.errors.append(
                    Finding(
                        path,
                        f"{list(pose)}: the {part}'s footprint is off the floor at "
                        f"{np.round(boundary[np.argmax(off)], 3).tolist()}",
                    )
                )
                ok = False
                continue
            clearance = float(geometry.min_signed_distance(boundary).min()) if len(geometry.obstacles) else np.inf
            if clearance < DEFAULT_MARGIN_M:
                report.warnings.append(
                    Finding(
                        path,
                        f"{list(pose)}: the {part}'s footprint is {clearance:.3f} m from the room, less than the "
                        f"reach lattice's margin {DEFAULT_MARGIN_M} m (the robot starts from a nearby node)",
                    )
                )
    if not room.robot_starts:
        report.warnings.append(Finding("robot_starts", "none given: simulate and experiment need one"))
    return ok


def _check_patient_paths(room: Room, geometry: RoomGeometry, report: RoomReport) -> dict:
    """A path at each mode's clearance, relaxed near the ends as the generator relaxes it.

    Returns the unaided grid path of every pair that has one (the generator's warm start).
    """
    grid = OccupancyGrid(geometry, UNAIDED.clearance)
    distance = geometry.min_signed_distance(grid.points) if len(geometry.obstacles) else np.full(len(grid.points), 1e9)
    on_floor = geometry.on_floor(grid.points)
    config = GeneratorConfig()
    paths = {}
    for start, goals in room.goal_sets.items():
        start_xy = room.place(start).start.pose.xy
        for goal in goals:
            goal_xy = room.place(goal).goal.pose.xy
            for label, mode in (("unaided", config.unaided), ("aided", config.aided)):
                if not _connected(room, geometry, grid, distance, on_floor, start_xy, goal_xy, mode.clearance, config):
                    report.errors.append(
                        Finding(
                            f"goal_sets.{start}.{goal}",
                            f"no collision-free path for the patient from {np.round(start_xy, 3).tolist()} to "
                            f"{np.round(goal_xy, 3).tolist()} at the {label} clearance {mode.clearance} m",
                        )
                    )
                    break
            else:
                with contextlib.suppress(InfeasibleError):  # the generator falls back to its warm-start grid
                    paths[start, goal] = grid.shortest_path(start_xy, goal_xy)
    if not room.goal_sets:
        report.warnings.append(Finding("goal_sets", "none given: no patient start can be generated or simulated"))
    return paths


def _connected(room, geometry, grid, distance, on_floor, start_xy, goal_xy, clearance, config) -> bool:
    """Whether start and goal are joined by grid cells that keep the (end-relaxed) clearance."""
    ends = np.array([start_xy, goal_xy])
    end_clearance = geometry.min_signed_distance(ends) if len(geometry.obstacles) else np.full(2, 1e9)
    if np.any(end_clearance <= 0):
        return False
    required, _ = required_clearance(
        grid.points,
        clearance,
        start_xy,
        goal_xy,
        end_clearance[0],
        end_clearance[1],
        config.end_relaxation_slope,
        config.end_free_radius,
    )
    free = (on_floor & (distance >= required)).reshape(grid.shape)
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))
    flat = labels.ravel()
    near = [
        np.flatnonzero((np.linalg.norm(grid.points - xy, axis=1) <= 2 * grid.resolution) & (flat > 0)) for xy in ends
    ]
    return bool(set(flat[near[0]]) & set(flat[near[1]]))


def _check_reach(room: Room, space: ConfigurationSpace, paths: dict, report: RoomReport) -> None:
    """From every robot start, the walker can come within the hand-off distance of some walk of every place.

    Errors for a place none of whose walks (grid paths to or from it) the walker can come near:
    no hand-off is possible there. A warning when it cannot come that near the place itself.
    """
    ring = HANDOFF_DISTANCE_M * np.linspace(0, 1, 6)[:, None, None]
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    disc = (ring * np.stack([np.cos(angles), np.sin(angles)], axis=-1)[None]).reshape(-1, 2)
    for j, start in enumerate(room.robot_starts):
        try:
            reach = RobotReach(room, start.robot, space=space)
        except ConfigError as failure:
            report.errors.append(Finding(f"robot_starts[{j}].robot", str(failure)))
            continue

        def near(points, reach=reach) -> bool:
            time, _ = reach.lookup((np.asarray(points)[:, None, :] + disc[None]).reshape(-1, 2))
            return bool(np.isfinite(time).any())

        for i, place in enumerate(room.places):
            walks = [path for pair, path in paths.items() if place.name in pair]
            if walks and not any(near(path) for path in walks):
                report.errors.append(
                    Finding(
                        f"places[{i}]",
                        f"{place.name}: from robot_starts[{j}] ({start.name}) the robot cannot bring the walker "
                        f"within the hand-off distance {HANDOFF_DISTANCE_M:.2f} m of any walk to or from it",
                    )
                )
                continue
            for end_name in ("start", "goal"):
                end = getattr(place, end_name)
                if end is not None and not near(end.pose.xy[None]):
                    report.warnings.append(
                        Finding(
                            f"places[{i}].{end_name}.pose",
                            f"{place.name} {end.pose.xy.tolist()}: from {start.name} the walker cannot come within "
                            f"{HANDOFF_DISTANCE_M:.2f} m (only on the way)",
                        )
                    )
                    break


def _check_layout(room: Room, geometry: RoomGeometry, report: RoomReport) -> None:
    """Warnings for what is unusual but harmless."""
    used = set(room.goal_sets) | {g for goals in room.goal_sets.values() for g in goals}
    for i, place in enumerate(room.places):
        if place.name not in used:
            report.warnings.append(Finding(f"places[{i}]", f"{place.name!r} is in no goal set"))
    for i, light in enumerate(room.lights):
        if not geometry.on_floor(light.position[None])[0]:
            report.warnings.append(Finding(f"lights[{i}].position", f"{light.position.tolist()} is outside the room"))
    for i, item in enumerate(room.furniture):
        if not geometry.on_floor(item.polygon.mean(axis=0)[None])[0]:
            report.warnings.append(Finding(f"furniture[{i}]", f"{item.name!r} has its centre off the floor"))
        for other in room.furniture[i + 1 :]:
            depth = overlap_depth(item.polygon, other.polygon)
            if depth > OVERLAP_TOLERANCE_M:
                report.warnings.append(
                    Finding(f"furniture[{i}]", f"{item.name!r} overlaps {other.name!r} by {depth:.3f} m")
                )
