"""The robot's reach field: how soon, and at what effort, it can bring the walker to every cell.

The robot pushes the walker ahead of it; both travel through cells that keep ``clearance`` (half
the width of the robot-plus-walker footprint and a margin) from furniture and walls. From the
walker's current position, the shortest collision-free path length to every cell gives the
arrival time of a trapezoidal speed profile (speed limit ``max_speed``, acceleration
``max_acceleration``) and the effort (path length). A candidate intervention (x, y, t) is
feasible when the walker can be at (x, y) by time t. Every lookup is O(1).
"""

from __future__ import annotations

import numpy as np

from fallplan.errors import ConfigError
from fallplan.room.geometry import RoomGeometry
from fallplan.room.occupancy import OccupancyGrid
from fallplan.room.spec import Room

#: Half the walker's width (0.56 m) and a 5 cm margin.
DEFAULT_CLEARANCE_M = 0.33


class RobotReach:
    """Arrival time and effort of the walker at every cell, from one starting position.

    Parameters
    ----------
    room : Room
    start_xy : (2,) where the walker is now (carried by the robot)
    clearance : float, m
    max_speed : float, m/s (the walker's limit, 0.4 in the paper)
    max_acceleration : float, m/s^2
    resolution : float, m
    """

    def __init__(self, room: Room, start_xy, clearance: float = DEFAULT_CLEARANCE_M, max_speed: float = 0.4,
                 max_acceleration: float = 0.5, resolution: float = 0.05, geometry: RoomGeometry | None = None):
        if not (max_speed > 0 and max_acceleration > 0 and clearance > 0):
            raise ConfigError("reach: max_speed, max_acceleration and clearance must be > 0")
        start_xy = np.asarray(start_xy, dtype=float)
        geometry = geometry or RoomGeometry(room)
        if not np.all(np.isfinite(start_xy)) or not geometry.in_free_space(start_xy[None], 0.0)[0]:
            raise ConfigError(f"reach: the robot's start {start_xy.tolist()} is inside furniture or off the floor")
        self.grid = OccupancyGrid(geometry, clearance, resolution)
        self.start_xy = start_xy
        self.max_speed = max_speed
        self.max_acceleration = max_acceleration
        self.path_length = self.grid.distances_from(start_xy)
        self.path_length[self.grid.cell_of(start_xy[None])] = 0.0  # the walker is already there
        self.arrival_time = self._time_for(self.path_length)

    def _time_for(self, length):
        v, a = self.max_speed, self.max_acceleration
        cruise = length / v + v / a  # accelerate to v, cruise, brake
        short = 2.0 * np.sqrt(np.maximum(length, 0.0) / a)  # never reaches v
        return np.where(length >= v * v / a, cruise, short)

    def lookup(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Arrival time (s) and path length (m) at points (P, 2); inf where unreachable."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        i, j = self.grid.cell_of(points)
        time, length = self.arrival_time[i, j].copy(), self.path_length[i, j].copy()
        outside = np.any((points < self.grid.origin - 0.5 * self.grid.resolution)
                         | (points > self.grid.origin + self.grid.resolution * (np.array(self.grid.shape) - 0.5)), axis=1)
        time[outside], length[outside] = np.inf, np.inf
        return time, length

    def feasible(self, candidates) -> np.ndarray:
        """Whether each candidate (x, y, t) (N, 3) can be reached in time."""
        candidates = np.asarray(candidates, dtype=float).reshape(-1, 3)
        time, _ = self.lookup(candidates[:, :2])
        return time <= candidates[:, 2]
