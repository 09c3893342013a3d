"""The hand-off rule: when the patient can take the walker, the one model that planning and execution share.

The patient takes the walker at an observation step (every dt) when

* the walker is *placed*: the robot has reached the end of its motion plan and holds the walker
  still (slower than ``placed_speed_m_s``);
* the time rule allows it: with ``wait_for_t_i`` (the paper's model, the default) not before the
  intervention time t_I; without it, as soon as the walker is placed;
* the patient is within ``reach_m`` of the walker's handle (the walker reference point of
  :func:`fallplan.robot.reach.walker_position`); and
* with ``line_of_sight``, the straight segment from the patient to the handle crosses no wall
  and no furniture, checked on the room's occupancy grid (:class:`LineOfSight`). The first
  ``body_radius_m`` of the segment, at the patient, is not checked: a patient sitting on the
  bed's edge or the toilet is inside that furniture's footprint and reaches out of it.

The segment test is chosen over a geodesic distance on the grid: reaching for a handle is a
straight arm's movement, and an arm does not bend around a wall's end.

:func:`fallplan.planning.objective.handoff_steps` (every candidate, sample and predicted step)
and :func:`takes_walker` (the closed loop's execution) both call :func:`within_reach`, so the
planner predicts exactly the hand-off that the scenario executes (tests/test_objective.py checks
it on random plans and paths). The authors' code used sqrt(0.4) m in planning, available as
:data:`AUTHORS_REACH_M` (``reach_m: authors`` in a config file).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fallplan.errors import ConfigError

#: The hand-off distance of the authors' planning code, sqrt(0.4 m^2).
AUTHORS_REACH_M = float(np.sqrt(0.4))
#: The hand-off distance of the authors' simulated patient, sqrt(0.2 m^2); fallplan's default.
DEFAULT_REACH_M = float(np.sqrt(0.2))
#: Grid cell of the line-of-sight test (m); walls are 0.1 m thick.
SIGHT_RESOLUTION_M = 0.02


@dataclass(frozen=True)
class HandoffRule:
    """When the patient can take the walker (see the module's docstring).

    Attributes
    ----------
    reach_m : patient-to-handle distance within which the walker can be taken (m)
    line_of_sight : whether walls and furniture between patient and handle block the hand-off
    wait_for_t_i : whether the hand-off waits for the intervention time t_I (else: from placement)
    placed_speed_m_s : the walker counts as placed once arrived and slower than this (m/s)
    body_radius_m : how far a seated patient reaches out of the furniture they sit in (m)
    """

    reach_m: float = DEFAULT_REACH_M
    line_of_sight: bool = True
    wait_for_t_i: bool = True
    placed_speed_m_s: float = 0.1
    body_radius_m: float = 0.15

    def __post_init__(self):
        if not (np.isfinite(self.reach_m) and self.reach_m > 0):
            raise ConfigError(f"hand-off rule: reach_m must be > 0, got {self.reach_m!r}")
        if not self.placed_speed_m_s >= 0:
            raise ConfigError(f"hand-off rule: placed_speed_m_s must be >= 0, got {self.placed_speed_m_s!r}")
        if not 0 <= self.body_radius_m < self.reach_m:
            raise ConfigError(
                f"hand-off rule: body_radius_m must be in [0, reach_m={self.reach_m}), got {self.body_radius_m!r}"
            )


class LineOfSight:
    """Straight-segment visibility on a room's occupancy grid (walls, furniture and off-floor cells block).

    Parameters
    ----------
    geometry : RoomGeometry with walls as obstacles
    resolution : grid cell (m)
    """

    def __init__(self, geometry, resolution: float = SIGHT_RESOLUTION_M):
        lower, upper = geometry.room.bounds
        self.lower = np.asarray(lower, dtype=float)
        self.resolution = float(resolution)
        shape = np.ceil((np.asarray(upper, dtype=float) - self.lower) / resolution).astype(int) + 1
        ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        centres = self.lower + resolution * np.column_stack([ix.ravel(), iy.ravel()])
        on_floor = geometry.on_floor(centres)
        distance = geometry.min_signed_distance(centres) if len(geometry.obstacles) else np.full(len(centres), np.inf)
        self.blocked = (~on_floor | (distance < 0)).reshape(shape)
        self._blocked_padded = np.pad(self.blocked, 1, constant_values=True)  # off the grid is blocked
        # A lower bound on every point's distance to the nearest obstacle (the field is 1-Lipschitz).
        self.clearance = np.where(on_floor, distance, -np.inf).reshape(shape) - resolution / np.sqrt(2)
        self._clearance_padded = np.pad(self.clearance, 1, constant_values=-np.inf)  # off the grid: -inf

    def _padded_cells(self, points: np.ndarray) -> np.ndarray:
        """Each point's (..., 2) flat cell index in the grid padded by one cell; off the grid is the padding."""
        index = np.rint((np.asarray(points, dtype=float) - self.lower) / self.resolution)
        nx, ny = self.blocked.shape
        ix = np.clip(index[..., 0], -1, nx).astype(np.intp) + 1
        iy = np.clip(index[..., 1], -1, ny).astype(np.intp) + 1
        return ix * (ny + 2) + iy

    def is_blocked(self, points: np.ndarray) -> np.ndarray:
        """Whether each point (..., 2) lies in a blocked cell (outside the grid counts as blocked)."""
        return self._blocked_padded.ravel()[self._padded_cells(points)]

    def clearance_at(self, points: np.ndarray) -> np.ndarray:
        """A lower bound on each point's distance (P, 2) to the nearest obstacle; -inf off the grid or floor."""
        return self._clearance_padded.ravel()[self._padded_cells(points)]

    def clear(self, patient_xy: np.ndarray, handle_xy: np.ndarray, skip_m: float = 0.0, clearances=None) -> np.ndarray:
        """Whether each segment patient -> handle (P, 2 each) is free (the patient's seat ignored for ``skip_m``).

        A segment covered by the two obstacle-free discs around its ends is free at once; the
        others are sampled every half cell on the grid. ``clearances`` (patient, handle), each
        (P,), are :meth:`clearance_at` of the ends when the caller has them already.
        """
        patient_xy = np.asarray(patient_xy, dtype=float).reshape(-1, 2)
        handle_xy = np.asarray(handle_xy, dtype=float).reshape(-1, 2)
        delta = handle_xy - patient_xy
        length = np.linalg.norm(delta, axis=1)
        if clearances is None:
            clearances = self.clearance_at(patient_xy), self.clearance_at(handle_xy)
        at_patient, at_handle = clearances
        result = (at_patient > 0) & (length <= at_patient + np.maximum(at_handle, 0.0))
        hard = np.flatnonzero(~result)
        if len(hard):
            n = int(np.ceil(length[hard].max() / (0.5 * self.resolution))) + 1
            fraction = np.linspace(0.0, 1.0, n)
            points = patient_xy[hard, None, :] + fraction[None, :, None] * delta[hard, None, :]  # (P, n, 2)
            blocked = self.is_blocked(points)
            # A patient seated inside furniture reaches out of it: the blocked run that starts at
            # the patient is not an obstacle while it stays within ``skip_m``.
            seat = np.cumprod(blocked, axis=1).astype(bool) & (fraction[None, :] * length[hard, None] <= skip_m)
            result[hard] = ~np.any(blocked & ~seat, axis=1)
        return result


_SIGHT: dict = {}


def line_of_sight_for(room) -> LineOfSight:
    """The room's :class:`LineOfSight`, built once per room (by its hash) and process."""
    from fallplan.room.geometry import RoomGeometry

    key = (room.sha256, SIGHT_RESOLUTION_M)
    if key not in _SIGHT:
        _SIGHT[key] = LineOfSight(RoomGeometry(room, include_walls=True))
    return _SIGHT[key]


def within_reach(rule: HandoffRule, sight: LineOfSight | None, patient_xy, handle_xy) -> np.ndarray:
    """Whether a patient at each position (P, 2) can take a walker whose handle is at ``handle_xy`` (P, 2).

    Distance first; the line-of-sight test runs on the pairs within reach only.
    """
    patient_xy = np.asarray(patient_xy, dtype=float).reshape(-1, 2)
    handle_xy = np.broadcast_to(np.asarray(handle_xy, dtype=float), patient_xy.shape)
    result = np.sum((patient_xy - handle_xy) ** 2, axis=1) <= rule.reach_m**2
    index = np.flatnonzero(result)
    result[index] = unobstructed(rule, sight, patient_xy[index], handle_xy[index])
    return result


def unobstructed(rule: HandoffRule, sight: LineOfSight | None, patient_xy, handle_xy, clearances=None) -> np.ndarray:
    """The rule's line-of-sight part alone, for pairs (P, 2) already known to be within reach."""
    patient_xy = np.asarray(patient_xy, dtype=float).reshape(-1, 2)
    if not rule.line_of_sight or len(patient_xy) == 0:
        return np.ones(len(patient_xy), dtype=bool)
    if sight is None:
        raise ConfigError("hand-off rule: line_of_sight is on but no room occupancy grid (LineOfSight) was given")
    return sight.clear(patient_xy, handle_xy, rule.body_radius_m, clearances)


def walker_placed(rule: HandoffRule, time_in_plan: float, arrival_time: float, walker_speed: float) -> bool:
    """Whether the walker counts as placed ``time_in_plan`` seconds into a plan that arrives at ``arrival_time``."""
    return bool(time_in_plan >= arrival_time - 1e-9 and walker_speed <= rule.placed_speed_m_s)


def takes_walker(
    rule: HandoffRule,
    sight: LineOfSight | None,
    patient_xy,
    handle_xy,
    now: float,
    placed: bool,
    intervention_time: float,
) -> bool:
    """The execution's test at one observation: the patient at ``patient_xy`` takes the walker now.

    Parameters
    ----------
    now, intervention_time : s on the same clock (the intervention's t_I, absolute)
    placed : from :func:`walker_placed`
    """
    if not placed or (rule.wait_for_t_i and now < intervention_time - 1e-9):
        return False
    return bool(within_reach(rule, sight, np.asarray(patient_xy)[None], np.asarray(handle_xy)[None])[0])
