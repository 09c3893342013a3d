"""The robot's reach field: how soon, and at what effort, it can bring the walker to every cell.

The robot holds the walker ``WALKER_OFFSET_M`` ahead of its base. Its configuration space is a
lattice of (walker cell, heading) nodes; a node is free when the robot's and the walker's
footprints (``FOOTPRINT_BOXES``, the collision boxes of ``models/``) keep ``margin`` from every
piece of furniture and wall and stay on the floor. Lattice edges translate the robot to a
neighbouring cell at the same heading, or turn it by one heading step about the walker (the base
is holonomic). Edge lengths are the walker's displacement; a turn counts as the distance the
walker would cover in the time the turn takes, so that turning takes time too.

From the robot's pose, the shortest lattice path to every node gives, per walker cell, the
effort (path length, m) and the arrival time of a trapezoidal speed profile (``max_speed``,
``max_acceleration``). A candidate intervention (x, y, t) is feasible when the walker can be at
(x, y) by time t. Every lookup is O(1); :meth:`RobotReach.path_to` gives the lattice path that
warm-starts :class:`fallplan.robot.RobotMotionPlanner`.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from fallplan.errors import ConfigError
from fallplan.memo import remembered
from fallplan.room.geometry import RoomGeometry
from fallplan.room.spec import Room
from fallplan.trajectory import wrap_angle

#: Where the welded walker's origin sits ahead of the base, m (models/robot, models/walker).
WALKER_OFFSET_M = 0.49
#: Footprints in the base frame: (centre x, centre y, half length, half width), m: the base and the walker.
FOOTPRINT_BOXES = ((0.0, 0.0, 0.29, 0.19), (WALKER_OFFSET_M, 0.0, 0.18, 0.28))
DEFAULT_MARGIN_M = 0.03
#: Reach fields a configuration space keeps for the poses last asked for.
REACH_CACHE_SIZE = 4
#: How often :meth:`RobotReach.path_to` searches again for a path that leaves out the edges refused so far.
MAX_CLEAR_SEARCHES = 8
#: Searches without refused edges that a reach field keeps, by the set of edges left out.
CLEAR_SEARCH_CACHE_SIZE = 8

#: Lattice moves (16-connected: the knight's moves keep grid paths within 3 % of straight lines).
_TRANSLATIONS = np.array([[1, 0], [0, 1], [1, 1], [1, -1], [1, 2], [2, 1], [1, -2], [2, -1]])


def footprint_points(spacing: float = 0.05) -> np.ndarray:
    """Points (M, 2) on the boundaries of the footprint boxes, base frame, at most ``spacing`` apart."""
    points = []
    for cx, cy, hx, hy in FOOTPRINT_BOXES:
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]]) + [cx, cy]
        for a, b in itertools.pairwise(corners):
            n = int(np.ceil(np.linalg.norm(b - a) / spacing))
            points.append(a + np.arange(n)[:, None] / n * (b - a))
    return np.vstack(points)


class ConfigurationSpace:
    """Free (walker cell, heading) nodes of the robot-plus-walker and the lattice graph between them.

    Parameters
    ----------
    geometry : RoomGeometry
    margin : float, m -- clearance of the footprints from the room
    resolution : float, m -- walker cell size
    headings : int -- number of headings, 2 pi / headings apart
    turn_length : float, m per radian -- what a turn in place counts as in path length: the arc
        the walker sweeps when the base turns, d * dtheta, the same bound the planned motion puts
        on the walker's speed (||dp|| + d |dtheta| <= v h), so that a reachable candidate is one
        the motion planner can also reach in time
    """

    def __init__(
        self,
        geometry: RoomGeometry,
        margin: float = DEFAULT_MARGIN_M,
        resolution: float = 0.05,
        headings: int = 24,
        turn_length: float = WALKER_OFFSET_M,
    ):
        if not (margin >= 0 and resolution > 0 and headings >= 4 and turn_length > 0):
            raise ConfigError(
                "configuration space: need margin >= 0, resolution > 0, turn_length > 0 and at least 4 headings"
            )
        self.turn_length = turn_length * 2 * np.pi / headings
        self.geometry = geometry
        lower, upper = geometry.room.bounds
        self.origin, self.resolution, self.margin = lower, resolution, margin
        self.shape = tuple(int(n) for n in np.floor((upper - lower) / resolution).astype(int) + 1)
        self.headings = 2 * np.pi * np.arange(headings) / headings
        gx, gy = np.meshgrid(*(lower[k] + resolution * np.arange(self.shape[k]) for k in range(2)), indexing="ij")
        self.cells = np.column_stack([gx.ravel(), gy.ravel()])  # walker positions
        self.free = self._free_nodes()  # (cells, headings)
        self.graph = self._build_graph()

    def base_poses(self, nodes) -> np.ndarray:
        """Base poses (x, y, theta) (K, 3) of flat node indices."""
        cell, k = np.divmod(np.asarray(nodes), len(self.headings))
        theta = self.headings[k]
        walker = self.cells[cell]
        return np.column_stack(
            [walker[:, 0] - WALKER_OFFSET_M * np.cos(theta), walker[:, 1] - WALKER_OFFSET_M * np.sin(theta), theta]
        )

    def _free_nodes(self) -> np.ndarray:
        """Free (cell, heading) nodes: every footprint point on the floor and ``margin`` from the room.

        The answer is the point test's on every point, computed without the pairs that cannot
        change it: an obstacle farther than the footprint's reach plus the margin from a cell is
        farther than the margin from all its points (signed distance is 1-Lipschitz), and a cell
        deeper than that reach inside a floor area has all its points on the floor.
        """
        body = footprint_points() - [WALKER_OFFSET_M, 0.0]  # relative to the walker
        reach = float(np.linalg.norm(body, axis=1).max()) + 1e-9
        free = np.zeros((len(self.cells), len(self.headings)), dtype=bool)
        # The walker's box contains a disc of its half length about its centre: cells closer than
        # that to the room are never free, whatever the heading.
        candidates = np.flatnonzero(self.geometry.in_free_space(self.cells, self.margin + FOOTPRINT_BOXES[1][2]))
        cells = self.cells[candidates]
        obstacles = self.geometry.obstacles
        near = obstacles.distances(cells) <= reach + self.margin if len(obstacles) else np.zeros((len(cells), 0), bool)
        on_floor_whatever_heading = _deep_inside(cells, [area.polygon for area in self.geometry.room.areas], reach)
        # At each heading the footprint lies in a smaller disc about its own centre, which prunes further.
        centre = 0.5 * (body.min(axis=0) + body.max(axis=0))
        radius = float(np.linalg.norm(body - centre, axis=1).max()) + 1e-9
        for k, theta in enumerate(self.headings):
            c, s = np.cos(theta), np.sin(theta)
            rotation = np.array([[c, s], [-s, c]])
            points = cells[:, None, :] + (body @ rotation)[None]
            near_here = near.copy()
            rows = np.flatnonzero(near.any(axis=1))
            near_here[rows] &= obstacles.distances(cells[rows] + centre @ rotation) <= radius + self.margin
            ok = np.ones(len(cells), dtype=bool)
            for m in range(near.shape[1]):
                rows = np.flatnonzero(near_here[:, m] & ok)
                if len(rows):
                    distance = obstacles.subset([m]).distances(points[rows].reshape(-1, 2))
                    ok[rows] = distance.reshape(len(rows), -1).min(axis=1) >= self.margin
            rows = np.flatnonzero(ok & ~on_floor_whatever_heading)
            if len(rows):
                ok[rows] = self.geometry.on_floor(points[rows].reshape(-1, 2)).reshape(len(rows), -1).all(axis=1)
            free[candidates, k] = ok
        return free

    def _build_graph(self):
        nx, ny = self.shape
        nh = len(self.headings)
        i, j = np.indices(self.shape)
        cell = (i * ny + j).ravel()
        rows, cols, weights = [], [], []
        for di, dj in _TRANSLATIONS:
            ni, nj = (i + di).ravel(), (j + dj).ravel()
            valid = (ni >= 0) & (ni < nx) & (nj >= 0) & (nj < ny)
            a, b = cell[valid], (ni * ny + nj)[valid]
            for k in range(nh):
                both = self.free[a, k] & self.free[b, k]
                rows.append(a[both] * nh + k)
                cols.append(b[both] * nh + k)
                weights.append(np.full(both.sum(), self.resolution * np.hypot(di, dj)))
        for k in range(nh):
            both = self.free[:, k] & self.free[:, (k + 1) % nh]
            rows.append(np.flatnonzero(both) * nh + k)
            cols.append(np.flatnonzero(both) * nh + (k + 1) % nh)
            weights.append(np.full(both.sum(), self.turn_length))
        rows, cols, weights = (np.concatenate(v) for v in (rows, cols, weights))
        size = self.free.size
        return _both_ways(coo_matrix((weights, (rows, cols)), shape=(size, size)).tocsr())

    def reach_from(self, start_pose, max_speed: float = 0.4, max_acceleration: float = 0.5) -> RobotReach:
        """The :class:`RobotReach` from ``start_pose``, shared while the robot stays there (read it, do not change it).

        A robot that waits, or has not set off yet, replans from the same pose: its field is
        computed once and kept with the last few others.
        """
        key = (pose_array(start_pose).tobytes(), float(max_speed), float(max_acceleration))
        cache = self.__dict__.setdefault("_reach_cache", {})
        return remembered(
            cache,
            key,
            lambda: RobotReach(self.geometry.room, start_pose, max_speed, max_acceleration, space=self),
            REACH_CACHE_SIZE,
        )

    def cell_of(self, points) -> np.ndarray:
        """Flat cell index nearest to each point (P, 2), and whether the point lies on the lattice's extent."""
        index = np.rint((np.asarray(points, float).reshape(-1, 2) - self.origin) / self.resolution).astype(int)
        inside = np.all((index >= 0) & (index < np.array(self.shape)), axis=1)
        index = np.clip(index, 0, np.array(self.shape) - 1)
        return index[:, 0] * self.shape[1] + index[:, 1], inside

    def nearest_free_node(self, base_pose, max_distance: float = 0.2) -> tuple[int, float]:
        """The free node closest to a base pose (within ``max_distance`` of its walker) and the distance to it (m)."""
        offset = np.linalg.norm(self.cells - walker_position(base_pose), axis=1)
        turn = np.abs(wrap_angle(self.headings - base_pose[2])) * WALKER_OFFSET_M
        cost = offset[:, None] + turn[None, :]
        cost[~self.free | (offset[:, None] > max_distance)] = np.inf
        node = int(np.argmin(cost))
        return node, float(cost.ravel()[node])


class RobotReach:
    """Arrival time and effort of the walker at every cell, from the robot's pose.

    Parameters
    ----------
    room : Room
    start_pose : (3,) the robot base's pose (x, y, theta); the walker is ``WALKER_OFFSET_M`` ahead
    max_speed : float, m/s (the walker's limit, 0.4 in the paper)
    max_acceleration : float, m/s^2
    space : ConfigurationSpace, optional -- built for the room when not given (reuse it across replans)
    """

    def __init__(
        self,
        room: Room,
        start_pose,
        max_speed: float = 0.4,
        max_acceleration: float = 0.5,
        space: ConfigurationSpace | None = None,
    ):
        if not (max_speed > 0 and max_acceleration > 0):
            raise ConfigError("reach: max_speed and max_acceleration must be > 0")
        start_pose = pose_array(start_pose)
        if start_pose.shape != (3,) or not np.all(np.isfinite(start_pose)):
            raise ConfigError(
                f"reach: the robot's start must be a finite pose (x, y, theta), got {start_pose.tolist()}"
            )
        self.space = space or ConfigurationSpace(RoomGeometry(room))
        self.start_pose = start_pose
        self.start_xy = walker_position(start_pose)
        self.max_speed, self.max_acceleration = max_speed, max_acceleration
        self.start_node, offset = self.space.nearest_free_node(start_pose)
        if not np.isfinite(offset):
            raise ConfigError(
                f"reach: the robot's start {np.round(start_pose, 3).tolist()} is inside furniture, off the floor or "
                f"closer than {self.space.margin} m to the room"
            )
        distances, self._predecessors = dijkstra(
            self.space.graph, directed=True, indices=self.start_node, return_predecessors=True
        )
        self.node_length = (distances + offset).reshape(self.space.free.shape)
        self.node_length[self.start_node // len(self.space.headings), self.start_node % len(self.space.headings)] = 0.0
        self.path_length = self.node_length.min(axis=1).reshape(self.space.shape)
        self.arrival_time = self.time_for_length(self.path_length)
        self._clear_searches: dict[frozenset, tuple[np.ndarray, np.ndarray]] = {}  # see _clear_node_path

    def time_for_length(self, length):
        """Rest-to-rest time (s) of a path of ``length`` (m) at the speed and acceleration limits."""
        v, a = self.max_speed, self.max_acceleration
        cruise = length / v + v / a  # accelerate to v, cruise, brake
        short = 2.0 * np.sqrt(np.maximum(length, 0.0) / a)  # never reaches v
        return np.where(length >= v * v / a, cruise, short)

    def lookup(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Arrival time (s) and path length (m) at points (P, 2); inf where unreachable."""
        cell, inside = self.space.cell_of(points)
        time, length = self.arrival_time.ravel()[cell], self.path_length.ravel()[cell]
        return np.where(inside, time, np.inf), np.where(inside, length, np.inf)

    def feasible(self, candidates) -> np.ndarray:
        """Whether each candidate (x, y, t) (N, 3) can be reached in time."""
        candidates = np.asarray(candidates, dtype=float).reshape(-1, 3)
        time, _ = self.lookup(candidates[:, :2])
        return time <= candidates[:, 2]

    def path_to(self, xy, heading: float | None = None, clear_edges=None) -> np.ndarray:
        """Base poses (K, 3) of the shortest lattice path that brings the walker to ``xy``.

        With ``heading``, the path ends at the reachable heading closest to it; otherwise at
        the quickest one. The first pose is the robot's start.

        Parameters
        ----------
        clear_edges : callable, optional
            ``clear_edges(nodes_a, nodes_b)`` -> bool array: whether the motion along each lattice
            edge between flat nodes ``nodes_a[i]`` and ``nodes_b[i]`` keeps clear of the room (the
            lattice tests only its nodes). The path then uses only edges it accepts: edges it
            refuses are left out and the search is repeated, ``MAX_CLEAR_SEARCHES`` times at most;
            when no path of accepted edges is found, the shortest path is returned.
        """
        nodes = self._node_path(xy, heading, self.node_length, self._predecessors)
        if clear_edges is not None:
            nodes = self._clear_node_path(nodes, xy, heading, clear_edges)
        poses = self.space.base_poses(nodes)
        poses[:, 2] = (
            self.start_pose[2]
            + np.concatenate([[0.0], np.cumsum(wrap_angle(np.diff(poses[:, 2])))])
            + wrap_angle(poses[0, 2] - self.start_pose[2])
        )
        return np.vstack([self.start_pose, poses])

    def _node_path(self, xy, heading, node_length, predecessors) -> np.ndarray:
        """Flat nodes from the start node to the node of ``xy`` chosen as :meth:`path_to` says."""
        cell, inside = self.space.cell_of(xy)
        lengths = node_length[cell[0]]
        if not inside[0] or not np.any(np.isfinite(lengths)):
            raise ConfigError(f"reach: the walker cannot be brought to {np.round(np.asarray(xy, float), 3).tolist()}")
        if heading is None:
            k = int(np.argmin(lengths))
        else:
            turn = np.abs(wrap_angle(self.space.headings - heading))
            k = int(np.argmin(np.where(np.isfinite(lengths), turn, np.inf)))
        nodes = [int(cell[0]) * len(self.space.headings) + k]
        while nodes[-1] != self.start_node:
            nodes.append(int(predecessors[nodes[-1]]))
        return np.array(nodes[::-1])

    def _clear_node_path(self, nodes, xy, heading, clear_edges) -> np.ndarray:
        """The shortest node path whose edges ``clear_edges`` accepts (see :meth:`path_to`), else ``nodes``.

        Each search leaves out every edge refused so far in this call; a search is remembered by
        that set of edges (the next request from this pose often meets the same corners), so the
        path never depends on the requests asked before.
        """
        shortest, refused = nodes, frozenset()
        for _search in range(MAX_CLEAR_SEARCHES):
            ok = np.asarray(clear_edges(nodes[:-1], nodes[1:]), dtype=bool)
            if ok.all():
                return nodes
            refused = refused | {(min(a, b), max(a, b)) for a, b in zip(nodes[:-1][~ok], nodes[1:][~ok], strict=True)}
            distances, predecessors = remembered(
                self._clear_searches,
                refused,
                lambda edges=refused: self._search_without(edges),
                CLEAR_SEARCH_CACHE_SIZE,
            )
            try:
                nodes = self._node_path(xy, heading, distances, predecessors)
            except ConfigError:
                break
        return shortest

    def _search_without(self, edges) -> tuple[np.ndarray, np.ndarray]:
        """Node lengths (cells, headings) and predecessors of the lattice search from the start without ``edges``."""
        graph = _without_edges(self.space.graph, np.array(sorted(edges)))
        distances, predecessors = dijkstra(graph, directed=True, indices=self.start_node, return_predecessors=True)
        return distances.reshape(self.space.free.shape), predecessors


def _without_edges(graph: csr_matrix, edges: np.ndarray) -> csr_matrix:
    """A copy of the two-way lattice ``graph`` in which the edges (E, 2) of node pairs are cut both ways."""
    graph = graph.copy()
    for a, b in edges:
        for u, v in ((a, b), (b, a)):
            row = slice(graph.indptr[u], graph.indptr[u + 1])
            graph.data[row][graph.indices[row] == v] = np.inf
    return graph


def _both_ways(graph: csr_matrix) -> csr_matrix:
    """The one-way lattice ``graph`` with every edge also stored backwards, for a directed search.

    Row u lists u's own edges, then the edges into u, each in CSR order: the order in which an
    undirected :func:`scipy.sparse.csgraph.dijkstra` scans them, so that equal-length paths break
    ties the same way (same distances, same predecessors), without that search transposing the
    graph on every call.
    """
    backward = graph.T.tocsr()
    size = graph.shape[0]
    own, into = np.diff(graph.indptr), np.diff(backward.indptr)
    indptr = np.concatenate([[0], np.cumsum(own + into)])
    rows = np.concatenate([np.repeat(np.arange(size), own), np.repeat(np.arange(size), into)])
    second = np.concatenate([np.zeros(graph.nnz, dtype=int), np.ones(backward.nnz, dtype=int)])
    order = np.lexsort((np.arange(len(rows)), second, rows))  # CSR order kept within each part
    indices = np.concatenate([graph.indices, backward.indices])[order]
    weights = np.concatenate([graph.data, backward.data])[order]
    return csr_matrix((weights, indices, indptr.astype(indices.dtype)), shape=graph.shape)


def _deep_inside(points, polygons_, depth: float) -> np.ndarray:
    """Whether each point (P, 2) lies inside some polygon farther than ``depth`` from its edges."""
    from fallplan.room import polygons

    result = np.zeros(len(points), dtype=bool)
    for polygon in polygons_:
        corners = np.asarray(polygon, float)
        start, end = corners, np.roll(corners, -1, axis=0)
        edge = end - start
        along = np.einsum("pek,ek->pe", points[:, None, :] - start[None], edge) / np.sum(edge * edge, axis=1)
        closest = start[None] + np.clip(along, 0.0, 1.0)[..., None] * edge[None]
        edge_distance = np.linalg.norm(points[:, None, :] - closest, axis=-1).min(axis=1)
        result |= polygons.contains(corners, points) & (edge_distance > depth)
    return result


def walker_position(base_poses) -> np.ndarray:
    """Where the held walker is, (..., 2), for base poses (x, y, theta) (..., 3)."""
    poses = np.asarray(base_poses, dtype=float)
    heading = poses[..., 2]
    return poses[..., :2] + WALKER_OFFSET_M * np.stack([np.cos(heading), np.sin(heading)], axis=-1)


def pose_array(pose) -> np.ndarray:
    """(x, y, theta) of a :class:`fallplan.room.spec.Pose2` or a sequence of three numbers."""
    if hasattr(pose, "heading"):
        return np.array([pose.x, pose.y, pose.heading], dtype=float)
    return np.asarray(pose, dtype=float).reshape(-1)
