"""The fall-score model of a room (Sabbagh Novin et al.), exactly as the authors' code computes it.

The baseline score of a point is the product of four environment factors,

    B = F_L * F_F * F_S * F_D    (lighting, floor, support, door),

with 0.1 on furniture and 0 off the floor. A patient's score at a trajectory point adds the
motion factors: the walker (x 0.8 when held), the activity and the turn rate, then maps the
product s to ``10 s - 5``. The rules and their parameters are listed in
:class:`FallRiskParameters`; the model is vectorised and never imports Drake.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fallplan.errors import ConfigError
from fallplan.room import polygons
from fallplan.room.spec import Room

#: Activity codes used in every trajectory array.
WALKING, SIT_TO_STAND, STAND_TO_SIT, STANDING = 0, 1, 2, 3
ACTIVITY_NAMES = ("walking", "sit_to_stand", "stand_to_sit", "standing")

#: Largest fall-score grid a model builds (a 10 m room at 2.5 mm).
MAX_GRID_CELLS = 16_000_000

_NEIGHBOUR_STEPS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])


@dataclass(frozen=True)
class FallRiskParameters:
    """Every constant of the fall-score model (defaults: the authors' values)."""

    support_search_radius_m: float = 1.5
    full_support_distance_m: float = 0.8
    support_factor_near: float = 0.8
    wall_support: float = 1.1
    wall_projection_min: float = 1e-5
    floor_transition_factor: float = 1.05
    light_term_at_zero_distance: float = 1000.0
    dim_light_threshold: float = 100.0
    medium_light_threshold: float = 500.0
    dim_light_factor: float = 1.07
    medium_light_factor: float = 1.03
    occupied_score: float = 0.1
    walker_factor: float = 0.8
    low_score_threshold: float = 0.3
    activity_factors: tuple[float, ...] = (1.2, 1.05, 1.1, 1.0)  # by activity code
    turn_rate_low_rad_s: float = 0.2
    turn_rate_high_rad_s: float = 0.4
    turn_factor_low: float = 1.2
    turn_factor_high: float = 1.4
    score_scale: float = 10.0
    score_offset: float = -5.0


@dataclass(frozen=True)
class FallGrid:
    """A regular grid of points: value[i, j] sits at ``origin + (i, j) * resolution``."""

    origin: np.ndarray
    resolution: float
    shape: tuple[int, int]

    @property
    def xs(self) -> np.ndarray:
        return self.origin[0] + self.resolution * np.arange(self.shape[0])

    @property
    def ys(self) -> np.ndarray:
        return self.origin[1] + self.resolution * np.arange(self.shape[1])

    def points(self) -> np.ndarray:
        """(shape[0] * shape[1], 2) grid points, row-major in (i, j)."""
        gx, gy = np.meshgrid(self.xs, self.ys, indexing="ij")
        return np.column_stack([gx.ravel(), gy.ravel()])


@dataclass(frozen=True)
class FactorLayers:
    """The baseline score and its four factors at a set of points.

    The factors are 0 off the floor and on furniture (as in the authors' layers); the baseline is
    0 off the floor and ``occupied_score`` on furniture.
    """

    baseline: np.ndarray
    support: np.ndarray
    floor: np.ndarray
    door: np.ndarray
    light: np.ndarray
    occupied: np.ndarray = field(repr=False)


class FallRiskModel:
    """Fall scores of a room, aided or not, at grid cells or arbitrary points.

    Parameters
    ----------
    room : Room
    resolution : float
        Grid spacing (m) of the fall map; the external support points and the floor-transition
        neighbours live on this grid, as in the authors' code (0.2 m there).
    parameters : FallRiskParameters, optional
    """

    def __init__(self, room: Room, resolution: float = 0.2, parameters: FallRiskParameters | None = None):
        if not resolution > 0:
            raise ConfigError(f"resolution must be > 0, got {resolution!r}")
        size = room.fall_map.size
        shape = (int(round(size[0] / resolution)), int(round(size[1] / resolution)))
        if shape[0] * shape[1] > MAX_GRID_CELLS:
            raise ConfigError(
                f"{room.source}: fall_map: a {size[0]:g} x {size[1]:g} m map at {resolution:g} m has "
                f"{shape[0] * shape[1]:,} cells (at most {MAX_GRID_CELLS:,})"
            )
        self.room = room
        self.resolution = float(resolution)
        self.parameters = parameters or FallRiskParameters()
        self.grid = FallGrid(np.asarray(room.fall_map.origin, dtype=float), self.resolution, shape)
        self.support_points, self.support_levels, self._grid_occupied = self._external_support_points()
        self.support_point_areas = self.area_index(self.support_points)
        self._wall_starts = np.array([w.start for w in room.walls]).reshape(-1, 2)
        self._wall_ends = np.array([w.end for w in room.walls]).reshape(-1, 2)
        self._light_positions = np.array([light.position for light in room.lights]).reshape(-1, 2)
        self._light_intensities = np.array([light.intensity for light in room.lights])
        self._light_areas = self.area_index(self._light_positions)
        self._grid_layers: FactorLayers | None = None

    # -- geometry on the model's grid ---------------------------------------------------------

    def _external_support_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid neighbours just outside each piece of furniture, with its support level.

        Also returns which grid points (flattened) lie on furniture.
        """
        grid_points = self.grid.points()
        index = np.indices(self.grid.shape).reshape(2, -1).T
        points, levels = [], []
        grid_occupied = np.zeros(len(grid_points), dtype=bool)
        for item in self.room.furniture:
            inside = polygons.contains(item.polygon, grid_points)
            grid_occupied |= inside
            occupied = index[inside]
            if len(occupied) == 0:
                continue
            neighbours = (occupied[:, None, :] + _NEIGHBOUR_STEPS[None]).reshape(-1, 2)
            neighbour_xy = self.grid.origin + self.resolution * neighbours
            outside = ~polygons.contains(item.polygon, neighbour_xy)
            points.append(neighbour_xy[outside])
            levels.append(np.full(outside.sum(), item.support))
        if not points:
            return np.zeros((0, 2)), np.zeros(0), grid_occupied
        return np.vstack(points), np.concatenate(levels), grid_occupied

    def area_index(self, points: np.ndarray) -> np.ndarray:
        """Index of the floor area of each point: the last listed area containing it, else -1."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        index = np.full(len(points), -1)
        for k, area in enumerate(self.room.areas):
            index[polygons.contains(area.polygon, points)] = k
        return index

    def occupied(self, points: np.ndarray) -> np.ndarray:
        """Whether each point lies strictly inside a piece of furniture."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        result = np.zeros(len(points), dtype=bool)
        for item in self.room.furniture:
            result |= polygons.contains(item.polygon, points)
        return result

    # -- the four factors ----------------------------------------------------------------------

    def support_distance(self, points: np.ndarray, areas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance to the nearest support (support point in the same area, or wall) and its level."""
        p = self.parameters
        distance = np.full(len(points), p.support_search_radius_m)
        level = np.ones(len(points))
        for area in np.unique(areas):
            in_area = np.flatnonzero(areas == area)
            candidates = self.support_point_areas == area
            if not candidates.any():
                continue
            support_xy, support_level = self.support_points[candidates], self.support_levels[candidates]
            chunk = max(1, 2_000_000 // len(support_xy))
            for lo in range(0, len(in_area), chunk):
                rows = in_area[lo : lo + chunk]
                dx = points[rows, 0, None] - support_xy[None, :, 0]
                dy = points[rows, 1, None] - support_xy[None, :, 1]
                d2 = dx * dx + dy * dy
                nearest = np.argmin(d2, axis=1)  # first of equals, as in a sequential scan
                d_min = np.sqrt(d2[np.arange(len(rows)), nearest])
                closer = d_min < distance[rows]
                distance[rows] = np.where(closer, d_min, distance[rows])
                level[rows] = np.where(closer, support_level[nearest], level[rows])
        for start, end in zip(self._wall_starts, self._wall_ends):
            direction = end - start
            t = ((points - start) @ direction) / (direction @ direction)
            offset = points - (start + t[:, None] * direction)
            d = np.sqrt(offset[:, 0] ** 2 + offset[:, 1] ** 2)
            closer = (t >= p.wall_projection_min) & (t <= 1.0) & (d < distance)
            distance = np.where(closer, d, distance)
            level = np.where(closer, p.wall_support, level)
        return distance, level

    def support_factor(self, points: np.ndarray, areas: np.ndarray) -> np.ndarray:
        p = self.parameters
        distance, level = self.support_distance(points, areas)
        span = p.support_search_radius_m - p.full_support_distance_m
        ramp = p.support_factor_near + (1.0 - p.support_factor_near) * (distance - p.full_support_distance_m) / span
        g = np.where(
            distance <= p.full_support_distance_m,
            p.support_factor_near,
            np.where(distance <= p.support_search_radius_m, ramp, 1.0),
        )
        return g / level

    def _floor_values(self, areas: np.ndarray) -> np.ndarray:
        risks = np.array([a.floor_risk for a in self.room.areas] + [0.0])
        return risks[areas]  # index -1 picks the trailing 0

    def floor_factor(self, points: np.ndarray, areas: np.ndarray) -> np.ndarray:
        p = self.parameters
        value = self._floor_values(areas)
        neighbours = (points[None] + self.resolution * _NEIGHBOUR_STEPS[:, None, :]).reshape(-1, 2)
        neighbour_value = self._floor_values(self.area_index(neighbours)).reshape(len(_NEIGHBOUR_STEPS), -1)
        changes = np.count_nonzero((neighbour_value != 0) & (neighbour_value != value[None]), axis=0)
        return value * p.floor_transition_factor**changes

    def door_factor(self, points: np.ndarray) -> np.ndarray:
        factor = np.ones(len(points))
        for door in self.room.doors:
            factor[polygons.contains(door.polygon, points)] = 1.0 / door.support
        return factor

    def light_factor(self, points: np.ndarray, areas: np.ndarray) -> np.ndarray:
        p = self.parameters
        intensity = np.ones(len(points))
        for position, power, area in zip(self._light_positions, self._light_intensities, self._light_areas):
            d2 = np.sum((points - position) ** 2, axis=1)
            with np.errstate(divide="ignore"):
                term = np.where(d2 == 0, p.light_term_at_zero_distance, power / np.where(d2 == 0, 1.0, d2))
            intensity += np.where(areas == area, term, 0.0)
        return np.where(
            intensity <= p.dim_light_threshold,
            p.dim_light_factor,
            np.where(intensity < p.medium_light_threshold, p.medium_light_factor, 1.0),
        )

    # -- baseline and scores ----------------------------------------------------------------

    def factor_layers(self, points: np.ndarray, occupied: np.ndarray | None = None) -> FactorLayers:
        """The baseline score and its factors at each point (P, 2); see :class:`FactorLayers`.

        ``occupied`` may pass :meth:`occupied` of these points when it is already known.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        areas = self.area_index(points)
        on_floor = areas >= 0
        occupied = self.occupied(points) if occupied is None else occupied
        support = np.zeros(len(points))
        floor = np.zeros(len(points))
        door = np.zeros(len(points))
        light = np.zeros(len(points))
        free = on_floor & ~occupied
        if free.any():
            free_points, free_areas = points[free], areas[free]
            support[free] = self.support_factor(free_points, free_areas)
            floor[free] = self.floor_factor(free_points, free_areas)
            door[free] = self.door_factor(free_points)
            light[free] = self.light_factor(free_points, free_areas)
        baseline = light * floor * support * door
        baseline[on_floor & occupied] = self.parameters.occupied_score
        return FactorLayers(baseline, support, floor, door, light, occupied)

    def baseline(self, points: np.ndarray) -> np.ndarray:
        """Baseline fall score B at arbitrary points (P, 2)."""
        return self.factor_layers(points).baseline

    def grid_layers(self) -> FactorLayers:
        """Factor layers on the model's grid, each reshaped to ``grid.shape`` (cached)."""
        if self._grid_layers is None:
            flat = self.factor_layers(self.grid.points(), occupied=self._grid_occupied)
            self._grid_layers = FactorLayers(
                *(
                    getattr(flat, name).reshape(self.grid.shape)
                    for name in ("baseline", "support", "floor", "door", "light", "occupied")
                )
            )
        return self._grid_layers

    def tabulated(self, resolution: float = 0.02) -> TabulatedFallRisk:
        """This model with the baseline looked up in a fine table: for planning's many queries."""
        return TabulatedFallRisk(self, resolution)

    def baseline_grid(self) -> np.ndarray:
        """Baseline fall score on the model's grid, shape ``grid.shape``."""
        return self.grid_layers().baseline

    def score_product(self, baseline, aided=False, activity=WALKING, turn_rate=0.0) -> np.ndarray:
        """The raw product s of the baseline and the motion factors (before ``10 s - 5``)."""
        p = self.parameters
        s = np.asarray(baseline, dtype=float) * np.where(aided, p.walker_factor, 1.0)
        s = np.where(s <= p.low_score_threshold, 1.0, s)
        s = s * np.asarray(p.activity_factors)[np.asarray(activity, dtype=int)]
        omega = np.abs(np.asarray(turn_rate, dtype=float))
        turn = np.where(
            omega >= p.turn_rate_high_rad_s,
            p.turn_factor_high,
            np.where(omega > p.turn_rate_low_rad_s, p.turn_factor_low, 1.0),
        )
        return s * turn

    def score_points(self, points, aided=False, activity=WALKING, turn_rate=0.0, raw=False) -> np.ndarray:
        """Fall score at each point with the motion factors (arrays broadcast against P).

        Parameters
        ----------
        points : (P, 2) array
        aided : bool or (P,) bool array, whether the patient holds the walker
        activity : int or (P,) int array of activity codes
        turn_rate : float or (P,) array, rad/s
        raw : bool, return the product s instead of ``10 s - 5``
        """
        s = self.score_product(self.baseline(points), aided, activity, turn_rate)
        return s if raw else self.to_score(s)

    def score_trajectory(self, trajectory, raw: bool = False) -> np.ndarray:
        """Fall score at every sample of a :class:`fallplan.trajectory.Trajectory`.

        Uses its positions, activities, turn rates and aided flag (a bool, or a per-sample array
        in ``trajectory.metadata["aided_mask"]`` for a trajectory that takes the walker midway).
        """
        aided = trajectory.metadata.get("aided_mask", trajectory.aided)
        return self.score_points(trajectory.xy, aided, trajectory.activity, trajectory.turn_rate, raw=raw)

    def to_score(self, product) -> np.ndarray:
        """Map the raw product s to the reported fall score ``10 s - 5``."""
        p = self.parameters
        return p.score_scale * np.asarray(product) + p.score_offset


class TabulatedFallRisk:
    """A :class:`FallRiskModel` whose baseline at arbitrary points is the nearest entry of a table.

    The table covers the room's bounds at ``resolution``; the motion factors are the model's.
    Planning scores thousands of predicted points per replan; the table makes that a lookup,
    within half a cell of the exact baseline's position.
    """

    def __init__(self, model: FallRiskModel, resolution: float = 0.02):
        if not resolution > 0:
            raise ConfigError(f"resolution must be > 0, got {resolution!r}")
        self.model, self.room, self.parameters = model, model.room, model.parameters
        lower, upper = model.room.bounds
        self.lower, self.resolution = lower, resolution
        self.shape = tuple(int(n) for n in np.floor((upper - lower) / resolution).astype(int) + 1)
        gx, gy = np.meshgrid(*(lower[k] + resolution * np.arange(self.shape[k]) for k in range(2)), indexing="ij")
        self.table = model.baseline(np.column_stack([gx.ravel(), gy.ravel()])).reshape(self.shape)

    def baseline(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        # Per axis: numpy is several times slower along a length-2 axis than along the P points.
        x, y = (np.rint((points[:, k] - self.lower[k]) / self.resolution).astype(int) for k in range(2))
        inside = (x >= 0) & (x < self.shape[0]) & (y >= 0) & (y < self.shape[1])
        np.clip(x, 0, self.shape[0] - 1, out=x)
        np.clip(y, 0, self.shape[1] - 1, out=y)
        return np.where(inside, self.table[x, y], 0.0)

    def score_points(self, points, aided=False, activity=WALKING, turn_rate=0.0, raw=False) -> np.ndarray:
        s = self.model.score_product(self.baseline(points), aided, activity, turn_rate)
        return s if raw else self.model.to_score(s)
