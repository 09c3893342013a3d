"""An occupancy grid of a room: free cells at a clearance and shortest collision-free paths.

Patients' trajectory optimisation is warm-started from its shortest paths.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from fallplan.errors import InfeasibleError
from fallplan.room.geometry import RoomGeometry

_STEPS = np.array([[1, 0], [0, 1], [1, 1], [1, -1]])


class OccupancyGrid:
    """Free cells of a room: on the floor and at least ``clearance`` from every obstacle.

    Parameters
    ----------
    geometry : RoomGeometry
    clearance : float, metres
    resolution : float, metres
    """

    def __init__(self, geometry: RoomGeometry, clearance: float, resolution: float = 0.05):
        self.geometry = geometry
        lower, upper = geometry.room.bounds
        self.origin = lower
        self.resolution = resolution
        self.shape = tuple(int(n) for n in np.floor((upper - lower) / resolution).astype(int) + 1)
        gx, gy = np.meshgrid(*(lower[k] + resolution * np.arange(self.shape[k]) for k in range(2)), indexing="ij")
        self.points = np.column_stack([gx.ravel(), gy.ravel()])
        self.free = geometry.in_free_space(self.points, clearance).reshape(self.shape)
        self._graph = self._build_graph()

    def _build_graph(self):
        """8-connected graph of free cells, edge weights in metres."""
        nx, ny = self.shape
        i, j = np.indices(self.shape)
        free = self.free.ravel()
        rows, cols, weights = [], [], []
        for di, dj in _STEPS:
            ni, nj = i + di, j + dj
            valid = (ni >= 0) & (ni < nx) & (nj >= 0) & (nj < ny)
            a, b = (i * ny + j)[valid], (ni * ny + nj)[valid]
            both = free[a] & free[b]
            rows.append(a[both])
            cols.append(b[both])
            weights.append(np.full(both.sum(), self.resolution * np.hypot(di, dj)))
        rows, cols, weights = (np.concatenate(v) for v in (rows, cols, weights))
        return coo_matrix((weights, (rows, cols)), shape=(free.size, free.size)).tocsr()

    def nearest_free_cell(self, xy, max_distance: float = 0.6) -> int:
        """Flat index of the nearest free cell reachable from ``xy`` in a straight, collision-free line."""
        xy = np.asarray(xy, dtype=float)
        distance = np.linalg.norm(self.points - xy, axis=1)
        candidates = np.flatnonzero(self.free.ravel() & (distance <= max_distance))
        for cell in candidates[np.argsort(distance[candidates], kind="stable")][:200]:
            line = xy + np.linspace(0, 1, 12)[:, None] * (self.points[cell] - xy)
            if np.all(self.geometry.min_signed_distance(line) > 0):
                return int(cell)
        raise InfeasibleError(f"no free cell within {max_distance} m in sight of {np.round(xy, 3).tolist()}")

    def cell_of(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Grid indices (i, j) of the cells nearest to points (P, 2), clipped to the grid."""
        index = np.rint((np.asarray(points, float).reshape(-1, 2) - self.origin) / self.resolution).astype(int)
        return np.clip(index[:, 0], 0, self.shape[0] - 1), np.clip(index[:, 1], 0, self.shape[1] - 1)

    def shortest_path(self, start_xy, goal_xy) -> np.ndarray:
        """Polyline (K, 2) from start to goal through free cells (start and goal included)."""
        start_cell = self.nearest_free_cell(start_xy)
        goal_cell = self.nearest_free_cell(goal_xy)
        distances, predecessors = dijkstra(self._graph, directed=False, indices=start_cell, return_predecessors=True)
        if not np.isfinite(distances[goal_cell]):
            raise InfeasibleError(
                f"no collision-free path from {np.round(start_xy, 3).tolist()} to {np.round(goal_xy, 3).tolist()}"
            )
        cells = [goal_cell]
        while cells[-1] != start_cell:
            cells.append(predecessors[cells[-1]])
        path = self.points[cells[::-1]]
        return np.vstack([start_xy, path, goal_xy])


def path_length(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def resample_path(path: np.ndarray, n_points: int, step_length: float) -> np.ndarray:
    """``n_points`` positions walking along ``path`` at ``step_length`` per step, then holding at its end."""
    segment = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(segment)])
    s = np.minimum(step_length * np.arange(n_points), arc[-1])
    return np.column_stack([np.interp(s, arc, path[:, k]) for k in range(2)])
