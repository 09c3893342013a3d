"""Plain-numpy planar polygon helpers: area, simplicity, strict containment, rectangles.

Polygons are ``(N, 2)`` arrays of vertices without the closing repeat.
"""

from __future__ import annotations

import numpy as np

#: Points closer than this to an edge count as on the boundary (not strictly inside).
BOUNDARY_TOLERANCE_M = 1e-12

#: Points farther than this outside an edge's bounding box are farther than the tolerance from the edge,
#: with room for rounding, so the boundary test skips them.
_BOX_SLACK_M = 1e-9


def signed_area(vertices: np.ndarray) -> float:
    """Shoelace area: positive for counter-clockwise vertices."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _segments_cross(p1, p2, q1, q2) -> bool:
    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return True

    def on_segment(a, b, c):  # c collinear with a-b and within its box
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    return (
        (d1 == 0 and on_segment(q1, q2, p1))
        or (d2 == 0 and on_segment(q1, q2, p2))
        or (d3 == 0 and on_segment(p1, p2, q1))
        or (d4 == 0 and on_segment(p1, p2, q2))
    )


def first_self_intersection(vertices: np.ndarray) -> tuple[int, int] | None:
    """Indices of the first pair of non-adjacent edges that touch or cross, or None."""
    n = len(vertices)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # adjacent through the closing vertex
            if _segments_cross(vertices[i], vertices[(i + 1) % n], vertices[j], vertices[(j + 1) % n]):
                return i, j
    return None


def contains(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Whether each point (P, 2) lies strictly inside the polygon (boundary points do not)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    inside = np.zeros(len(points), dtype=bool)
    polygon = np.asarray(polygon, dtype=float)
    lower, upper = polygon.min(axis=0), polygon.max(axis=0)
    x, y = points[:, 0], points[:, 1]
    candidates = np.flatnonzero((x > lower[0]) & (x < upper[0]) & (y > lower[1]) & (y < upper[1]))
    if len(candidates) == 0:
        return inside
    x, y = x[candidates], y[candidates]
    edges = list(zip(polygon, np.roll(polygon, -1, axis=0)))
    odd = np.zeros(len(candidates), dtype=bool)
    for (ax, ay), (bx, by) in edges:  # even-odd rule: crossings of a ray towards +x
        straddles = np.flatnonzero((y < ay) != (y < by))
        if len(straddles):
            y_s = y[straddles]
            odd[straddles] ^= x[straddles] < ax + (y_s - ay) * (bx - ax) / (by - ay)
    hits = candidates[odd]
    if len(hits):
        inside[hits[~_on_boundary(edges, points[hits])]] = True
    return inside


def _on_boundary(edges, points) -> np.ndarray:
    """Whether each point (P, 2) lies within ``BOUNDARY_TOLERANCE_M`` of one of the polygon's ``edges``."""
    near = np.zeros(len(points), dtype=bool)
    x, y = points[:, 0], points[:, 1]
    slack = _BOX_SLACK_M
    for (ax, ay), (bx, by) in edges:
        rows = np.flatnonzero(
            (x >= min(ax, bx) - slack)
            & (x <= max(ax, bx) + slack)
            & (y >= min(ay, by) - slack)
            & (y <= max(ay, by) + slack)
        )
        if len(rows) == 0:
            continue
        ex, ey = bx - ax, by - ay
        rx, ry = x[rows] - ax, y[rows] - ay
        t = np.clip((rx * ex + ry * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        ox, oy = rx - t * ex, ry - t * ey
        near[rows] |= np.sqrt(ox * ox + oy * oy) <= BOUNDARY_TOLERANCE_M
    return near


def box_corners(center, size, yaw: float) -> np.ndarray:
    """Counter-clockwise corners of a rectangle with the given centre, size and yaw."""
    c, s = np.cos(yaw), np.sin(yaw)
    axes = np.array([[c, s], [-s, c]])  # rows: box x axis, box y axis
    half = 0.5 * np.asarray(size, dtype=float)
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    return np.asarray(center, dtype=float) + (signs * half) @ axes


def rectangle_to_box(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre, size and yaw of the rectangle with these four counter-clockwise corners.

    The box x axis runs along the first edge, so ``box_corners`` of the result returns the same
    corners (to rounding), possibly starting from another vertex.
    """
    center = corners.mean(axis=0)
    edge_x = corners[1] - corners[0]
    edge_y = corners[2] - corners[1]
    yaw = float(np.arctan2(edge_x[1], edge_x[0]))
    return center, np.array([np.linalg.norm(edge_x), np.linalg.norm(edge_y)]), yaw


def rectangle_error(corners: np.ndarray) -> float:
    """Largest corner distance (m) between a polygon and its fitted rectangle (inf if not 4 corners)."""
    if len(corners) != 4:
        return float("inf")
    center, size, yaw = rectangle_to_box(corners)
    return float(np.max(np.linalg.norm(box_corners(center, size, yaw) - corners, axis=1)))


def segment_rectangle(start, end, thickness: float) -> np.ndarray:
    """Counter-clockwise footprint of a wall of the given thickness along start-end."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    direction = end - start
    yaw = float(np.arctan2(direction[1], direction[0]))
    return box_corners(0.5 * (start + end), [np.linalg.norm(direction), thickness], yaw)
