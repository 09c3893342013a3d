"""2-D geometry of a room for planning: obstacles as oriented rectangles, signed distances.

Every piece of furniture and every wall is an oriented rectangle, exactly the box that the Drake
scene welds to the world, so the analytic signed distance here equals SceneGraph's
``ComputeSignedDistanceToPoint`` for a query point within the boxes' height.

The functions accept float arrays, and :meth:`RoomGeometry.min_signed_distance` also accepts
arrays of ``pydrake.autodiffutils.AutoDiffXd`` so that it can be used inside a
MathematicalProgram constraint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fallplan.room import polygons
from fallplan.room.spec import Room


@dataclass(frozen=True)
class Rectangles:
    """A stack of M oriented rectangles: centres (M, 2), half sizes (M, 2), rotations (M, 2, 2).

    ``rotations[m]`` has the rectangle's x and y axes as its columns (world from box).
    """

    names: tuple[str, ...]
    centers: np.ndarray
    half_sizes: np.ndarray
    rotations: np.ndarray

    @staticmethod
    def from_polygons(names, corner_sets) -> Rectangles:
        boxes = [polygons.rectangle_to_box(np.asarray(c)) for c in corner_sets]
        centers = np.array([b[0] for b in boxes]).reshape(-1, 2)
        half_sizes = 0.5 * np.array([b[1] for b in boxes]).reshape(-1, 2)
        yaws = np.array([b[2] for b in boxes])
        c, s = np.cos(yaws), np.sin(yaws)
        rotations = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2).reshape(-1, 2, 2)
        return Rectangles(tuple(names), centers, half_sizes, rotations)

    def __len__(self) -> int:
        return len(self.names)

    def subset(self, indices) -> Rectangles:
        indices = np.asarray(indices, dtype=int)
        return Rectangles(
            tuple(self.names[i] for i in indices),
            self.centers[indices],
            self.half_sizes[indices],
            self.rotations[indices],
        )

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (P, M) from every point to every rectangle, without the gradient."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        rotations = self.rotations
        dx = np.subtract.outer(points[:, 0], self.centers[:, 0])
        dy = np.subtract.outer(points[:, 1], self.centers[:, 1])
        ex = _abs_sum_of_products(dx, rotations[:, 0, 0], dy, rotations[:, 1, 0], out=None)
        ex -= self.half_sizes[:, 0]
        ey = _abs_sum_of_products(dx, rotations[:, 0, 1], dy, rotations[:, 1, 1], out=dx)  # dx is spent
        ey -= self.half_sizes[:, 1]
        # Beyond a corner (both excesses positive) the distance is the corner's; elsewhere it is the
        # larger excess: the distance past one side, or minus the depth inside.
        beyond_corner = np.greater(ex, 0.0, out=np.empty(ex.shape, dtype=bool))
        beyond_corner &= ey > 0.0
        distance = np.maximum(ex, ey, out=dy)
        return np.hypot(ex, ey, out=distance, where=beyond_corner)

    def signed_distances(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance from every point to every rectangle, and its gradient.

        Parameters
        ----------
        points : (P, 2) array

        Returns
        -------
        distance : (P, M) array, metres; negative inside (minus the depth to the nearest side)
        gradient : (P, M, 2) array, d distance / d point (unit length almost everywhere)
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        local = np.einsum("mji,pmj->pmi", self.rotations, points[:, None, :] - self.centers[None])
        sign = np.where(local >= 0, 1.0, -1.0)
        excess = np.abs(local) - self.half_sizes[None]  # per axis, positive outside that slab
        outside = np.maximum(excess, 0.0)
        outside_norm = np.linalg.norm(outside, axis=-1)
        is_outside = outside_norm > 0
        inside_axis = np.argmax(excess, axis=-1)
        inside_depth = np.take_along_axis(excess, inside_axis[..., None], -1)[..., 0]
        distance = np.where(is_outside, outside_norm, inside_depth)

        local_gradient = np.zeros_like(local)
        safe_norm = np.where(is_outside, outside_norm, 1.0)
        local_gradient[is_outside] = (outside * sign)[is_outside] / safe_norm[is_outside][:, None]
        inside_mask = ~is_outside
        axis_one_hot = np.eye(2)[inside_axis]
        local_gradient[inside_mask] = (axis_one_hot * sign)[inside_mask]
        gradient = np.einsum("mij,pmj->pmi", self.rotations, local_gradient)
        return distance, gradient


class RoomGeometry:
    """Obstacles (furniture and walls) and floor areas of a room, for distance queries.

    Parameters
    ----------
    room : Room
    include_walls : bool
        Whether walls count as obstacles (they do for clearance; the fall-risk model treats them
        as support segments instead).
    """

    def __init__(self, room: Room, include_walls: bool = True):
        self.room = room
        names = [f.name for f in room.furniture]
        corners = [f.polygon for f in room.furniture]
        if include_walls:
            names += [f"wall_{i}" for i in range(len(room.walls))]
            corners += [w.polygon for w in room.walls]
        self.obstacles = Rectangles.from_polygons(names, corners)

    def signed_distances(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-obstacle signed distance (P, M) and gradient (P, M, 2); see :class:`Rectangles`."""
        return self.obstacles.signed_distances(points)

    def min_signed_distance(self, points: np.ndarray, obstacle_indices=None):
        """Signed distance from each point to the nearest obstacle.

        Parameters
        ----------
        points : (P, 2) float array, or (P, 2) array of AutoDiffXd
        obstacle_indices : optional sequence of obstacle indices to consider

        Returns
        -------
        (P,) array of the same scalar type: floats, or AutoDiffXd carrying the chain-ruled
        derivatives of the input points.
        """
        obstacles = self.obstacles if obstacle_indices is None else self.obstacles.subset(obstacle_indices)
        points = np.asarray(points)
        if points.dtype != object:
            return obstacles.distances(points).min(axis=1)
        return _autodiff_min_distance(obstacles, points.reshape(-1, 2))

    def in_free_space(self, points: np.ndarray, clearance: float = 0.0) -> np.ndarray:
        """Whether each point is on the floor and at least ``clearance`` from every obstacle."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        on_floor = self.on_floor(points)
        free = np.ones(len(points), dtype=bool)
        if len(self.obstacles):
            free = self.min_signed_distance(points) >= clearance
        return on_floor & free

    def on_floor(self, points: np.ndarray) -> np.ndarray:
        """Whether each point lies strictly inside some floor area."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        result = np.zeros(len(points), dtype=bool)
        for area in self.room.areas:
            result |= polygons.contains(area.polygon, points)
        return result


def _abs_sum_of_products(a, u, b, v, out):
    """``|a u + b v|`` elementwise, into ``out`` (which may be ``a``) or a new array."""
    product = b * v
    out = np.multiply(a, u, out=out)
    out += product
    return np.abs(out, out=out)


def _autodiff_min_distance(obstacles: Rectangles, points: np.ndarray) -> np.ndarray:
    from pydrake.autodiffutils import AutoDiffXd

    values = np.array([[p.value() for p in row] for row in points])
    distance, gradient = obstacles.signed_distances(values)
    nearest = np.argmin(distance, axis=1)
    result = np.empty(len(points), dtype=object)
    for k, row in enumerate(points):
        dx, dy = row[0].derivatives(), row[1].derivatives()
        g = gradient[k, nearest[k]]
        result[k] = AutoDiffXd(distance[k, nearest[k]], g[0] * dx + g[1] * dy)
    return result
