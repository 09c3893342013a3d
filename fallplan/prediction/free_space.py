"""The room rule of predicted motion: no position in an obstacle or off the floor, no step across one.

Predicted samples (:class:`fallplan.prediction.TrajectorySampler`) and the aided continuations of
the hand-off scores (:func:`fallplan.planning.handoff.handoff_scores`) move by the same rule,
:meth:`FreeSpace.advance`:

1. a proposed step is accepted when its end keeps the required clearance and the whole segment
   is free (the test below);
2. otherwise the step's random part is redrawn, at most ``redraws`` times (this samples the step
   distribution conditioned on the free space, which is what a patient who does not walk into
   furniture does);
3. when every redraw is refused too, the first draw slides along the boundary: its component into
   the nearest obstacle (along the clearance field's gradient at the current position) is
   removed, and the rest is tested (redraws and slide are tested together, taken in this order);
4. a step refused even then is not taken: the sample stays where it is for this step, and a
   sample that stays for ``stuck_steps`` consecutive steps is reported (``Prediction.stuck``).

The test is conservative and exact, never approximate in the unsafe direction. The clearance
field c(p) = min(signed distance to the nearest furniture or wall, signed distance to the floor's
edge) is 1-Lipschitz; it is tabulated on a grid of spacing r, and the value at the nearest node
less r / sqrt(2) is a lower bound b(p) <= c(p). A segment is split at n + 1 checkpoints; it is
free when every checkpoint has b > 0 and each consecutive pair (a, a') satisfies
b(a) + b(a') > |a - a'|: the two discs of radii b(a), b(a') then cover the piece between them,
and no disc meets an obstacle. Every check is a grid lookup, vectorised over the samples. The end
discs alone (n = 1) decide most steps; the steps they do not clear are split into n pieces of at
most 0.1 m for the longest of them (n the same for a batch of steps tested together).
"""

from __future__ import annotations

import math

import numpy as np

from fallplan.errors import ConfigError
from fallplan.room import polygons
from fallplan.room.geometry import RoomGeometry
from fallplan.room.spec import Room

#: The grid extends this far (m) beyond the floor's bounding box; anything farther is off the floor.
_MARGIN_M = 0.3
#: Largest piece (m) between two checkpoints of a step; the test stays sound for any value.
_CHECKPOINT_SPACING_M = 0.1
_MAX_CHECKPOINTS = 12
#: The interior checkpoints' fractions (1, pieces - 1, 1) of a step split into ``pieces`` pieces.
_FRACTIONS = {n: (np.arange(1, n) / n)[:, None, None] for n in range(2, _MAX_CHECKPOINTS + 1)}


class RepeatedRows:
    """(2,) vectors repeated in rows, as many as asked (grown as needed): adding a (2,) vector to
    (n, 2) rows broadcasts along the length-2 axis, which numpy does several times slower."""

    def __init__(self, *vectors, rows: int = 256):
        self.vectors = [np.asarray(v, dtype=float) for v in vectors]
        self.rows = [np.tile(v, (rows, 1)) for v in self.vectors]
        self.capacity = rows

    def grow(self, n: int) -> None:
        self.capacity = max(n, 2 * self.capacity)
        self.rows = [np.tile(v, (self.capacity, 1)) for v in self.vectors]


def gaussian_steps(mean: np.ndarray, std: np.ndarray, rng: np.random.Generator):
    """A ``propose`` for :meth:`FreeSpace.advance`: steps N(mean, std^2) per row, fresh draws each call."""

    def propose(rows=None, count=1):
        if rows is None:
            step = rng.standard_normal(mean.shape)
            step *= std
            step += mean
            return step
        return redrawn_steps(mean, std, rows, count, rng)

    return propose


def redrawn_steps(mean: np.ndarray, std: np.ndarray, rows: np.ndarray, count: int, rng: np.random.Generator):
    """``count`` fresh N(mean, std^2) draws (len(rows), count, 2) of the steps of ``rows``: a refused
    step's redraws, for any ``propose``."""
    step = rng.standard_normal((len(rows), count, 2))
    step *= _gather_rows(std, rows)[:, None]
    step += _gather_rows(mean, rows)[:, None]
    return step


def _as_pairs(rows: np.ndarray) -> np.ndarray:
    """A C-contiguous (N, 2) float array as (N,) complex numbers (a view): numpy gathers and
    scatters a 1-D array several times faster than the rows of a 2-D one."""
    return rows.view(np.complex128).reshape(-1)


def _as_rows(pairs: np.ndarray) -> np.ndarray:
    """The (N, 2) float view of (N,) complex numbers."""
    return pairs.view(np.float64).reshape(-1, 2)


def _gather_rows(rows: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``rows[index]`` of an (N, 2) float array, by way of :func:`_as_pairs` where it is C-contiguous."""
    if not rows.flags.c_contiguous:
        return rows[index]
    return _as_rows(_as_pairs(rows)[index])


def _row_norm(vectors: np.ndarray) -> np.ndarray:
    """Length of each vector (..., 2): sqrt(x * x + y * y), as ``einsum`` and ``np.linalg.norm`` sum
    it, without their overhead."""
    square = vectors * vectors
    total = square[..., 0] + square[..., 1]
    return np.sqrt(total, out=total)


def _polygon_signed_distance(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed distance to a simple polygon's boundary: positive inside, negative outside."""
    distance = np.full(len(points), np.inf)
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        edge = b - a
        t = np.clip((points - a) @ edge / max(float(edge @ edge), 1e-18), 0.0, 1.0)
        distance = np.minimum(distance, np.hypot(*(points - a - t[:, None] * edge).T))
    return np.where(polygons.contains(polygon, points), distance, -distance)


class FreeSpace:
    """A room's clearance field on a grid, and the room rule of predicted steps.

    Parameters
    ----------
    room : Room
    resolution : float
        Grid spacing r (m); the lower bound is r / sqrt(2) below the exact clearance at worst.
    clearance : float
        Clearance (m) a predicted position keeps from furniture, walls and the floor's edge, as
        the nearest grid node sees it (a sample starting closer keeps at least its start's). Default 0.05 m, half the
        generator's unaided clearance: the body itself, not the comfort distance, which real walks
        give up near their start and goal.
    redraws : int
        Redraws of a refused step's random part before it slides.
    stuck_steps : int
        Consecutive refused steps after which a sample counts as stuck.
    """

    def __init__(
        self,
        room: Room,
        resolution: float = 0.02,
        clearance: float = 0.05,
        redraws: int = 3,
        stuck_steps: int = 3,
    ):
        if not resolution > 0 or not clearance >= 0 or redraws < 0 or stuck_steps < 1:
            raise ConfigError(
                "free space: resolution must be > 0, clearance >= 0, redraws >= 0 and stuck_steps >= 1, got "
                f"{resolution!r}, {clearance!r}, {redraws!r}, {stuck_steps!r}"
            )
        self.room = room
        self.resolution = float(resolution)
        self.clearance = float(clearance)
        self.redraws = int(redraws)
        self.stuck_steps = int(stuck_steps)
        self.geometry = RoomGeometry(room)
        lower, upper = room.bounds
        self.lower = np.asarray(lower, float) - _MARGIN_M
        self.shape = tuple(int(n) for n in np.ceil((np.asarray(upper) + _MARGIN_M - self.lower) / resolution) + 1)
        gx, gy = np.meshgrid(*(self.lower[k] + resolution * np.arange(self.shape[k]) for k in range(2)), indexing="ij")
        nodes = np.column_stack([gx.ravel(), gy.ravel()])
        self.values = self.exact_clearance(nodes).reshape(self.shape)
        self.error_bound = resolution / np.sqrt(2.0)
        gradient = np.stack(np.gradient(self.values, resolution), axis=-1)
        normals = gradient / np.maximum(np.linalg.norm(gradient, axis=-1, keepdims=True), 1e-12)
        # Flat tables with a border of -inf cells, where every point beyond the grid lands.
        self._bounds = np.pad(self.values - self.error_bound, 1, constant_values=-np.inf).ravel()
        # The end test of a step in one lookup: b + r / sqrt(2) where b > 0, -inf elsewhere, so
        # that "b + r / sqrt(2) >= required and b > 0" is "reach >= required" for any finite required.
        self._reach = np.where(self._bounds > 0, self._bounds + self.error_bound, -np.inf)
        self._positive = np.where(self._bounds > 0, self._bounds, -np.inf)
        self._normals = np.pad(normals, ((1, 1), (1, 1), (0, 0))).reshape(-1, 2)
        self._normal_pairs = _as_pairs(self._normals)
        self._padded_shape = np.array(self.shape) + 2
        self._scale = 1.0 / resolution
        self._offset = 1.5 - self.lower * self._scale  # +1 for the border, +0.5 to round by truncation
        self._last_cell = self._padded_shape - 1.0
        self._strides = np.array([self._padded_shape[1], 1], dtype=float)
        self._cell_rows = RepeatedRows(self._offset, self._last_cell)

    def exact_clearance(self, points) -> np.ndarray:
        """c(p): distance to the nearest obstacle or the floor's edge, negative inside or off the floor."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        floor = self.floor_clearance(points)
        if len(self.geometry.obstacles) == 0:
            return floor
        obstacles = np.empty(len(points))
        for chunk in range(0, len(points), 20_000):
            part = slice(chunk, chunk + 20_000)
            obstacles[part] = self.geometry.min_signed_distance(points[part])
        return np.minimum(floor, obstacles)

    def floor_clearance(self, points) -> np.ndarray:
        """A lower bound of the distance to the floor's edge (exact outside), positive on the floor.

        The largest signed distance over the floor's areas: exact for one area, never more than
        the distance to the edge of their union.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        floor = np.full(len(points), -np.inf)
        for area in self.room.areas:
            floor = np.maximum(floor, _polygon_signed_distance(area.polygon, points))
        return floor

    def _flat_node(self, points: np.ndarray) -> np.ndarray:
        """Index into the flat tables of the node nearest each point (..., 2)."""
        cell = points.reshape(-1, 2) * self._scale
        rows = self._cell_rows
        if len(cell) > rows.capacity:
            rows.grow(len(cell))
        offset, last = rows.rows
        cell += offset[: len(cell)]
        np.maximum(cell, 0.0, out=cell)
        np.minimum(cell, last[: len(cell)], out=cell)
        # Row-major flat index of the (non-negative) cells, exact in floating point, then to integers.
        np.floor(cell, out=cell)
        flat = (cell @ self._strides).astype(np.intp)
        return flat if points.ndim == 2 else flat.reshape(points.shape[:-1])

    def lower_bound(self, points) -> np.ndarray:
        """b(p) <= c(p) for points (..., 2); -inf beyond the grid."""
        return self._bounds[self._flat_node(np.asarray(points, dtype=float))]

    def start_bound(self, points) -> np.ndarray:
        """Clearance bound of observed positions: the grid's, or the exact value where that is <= 0."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        bound = self.lower_bound(points)
        close = bound <= 0
        if close.any():
            bound[close] = self.exact_clearance(points[close])
        return bound

    def normal(self, points) -> np.ndarray:
        """Unit direction (..., 2) in which the clearance grows fastest at the nearest node."""
        return self._normals[self._flat_node(np.asarray(points, dtype=float))]

    def step_allowed(self, start, end, start_bound, required) -> tuple[np.ndarray, np.ndarray]:
        """Whether each step start -> end (N, 2) is free and ends with clearance >= ``required`` (N,).

        ``start_bound`` (N,) is a lower bound of the clearance at ``start`` (the previous step's
        end bound, or that of the observed position). Returns the verdicts (N,) and the lower
        bounds at the ends (N,).
        """
        return self._step_test(start, end, start_bound, required, self._flat_node(end))

    def _step_test(self, start, end, start_bound, required, node):
        """:meth:`step_allowed` with the ends' flat grid nodes ``node`` (N,) given."""
        delta = end - start
        length = _row_norm(delta)
        # (Indexing a 1-D table with a 1-D index is numpy's fastest gather: several times np.take's.)
        end_bound = self._bounds[node]
        # The clearance asked for is met at the nearest grid node (to within the grid's error);
        # that the step never touches an obstacle is exact.
        allowed = self._reach[node] >= required
        # One piece first (the two end discs); only steps it cannot clear get more checkpoints.
        finer = start_bound + end_bound <= length
        finer &= allowed
        rows = finer.nonzero()[0]
        if not len(rows):
            return allowed, end_bound
        # All steps split at the spacing the longest of those steps needs (a step the end discs
        # clear keeps that verdict); only those steps when they are a few of many (their
        # checkpoints would otherwise be most of the work: the longest often needs 4-7 pieces).
        finer_length = length[rows]
        pieces = min(max(math.ceil(float(finer_length.max()) / _CHECKPOINT_SPACING_M), 2), _MAX_CHECKPOINTS)
        if 4 * len(rows) < len(length):
            allowed[rows] = self._pieces_free(
                _gather_rows(start, rows),
                _gather_rows(delta, rows),
                finer_length / pieces,
                start_bound[rows],
                end_bound[rows],
                pieces,
            )
            return allowed, end_bound
        free = self._pieces_free(start, delta, length / pieces, start_bound, end_bound, pieces)
        return np.where(finer, free, allowed), end_bound

    def _pieces_free(self, start, delta, piece, start_bound, end_bound, pieces) -> np.ndarray:
        """The disc test of steps (N, 2) split into ``pieces`` pieces of length ``piece`` (N,)."""
        # Checkpoint-major (pieces - 1, N, 2), so that every operation runs along the N steps.
        checkpoints = _FRACTIONS[pieces] * delta
        checkpoints += start
        # A checkpoint with b <= 0 fails whatever its neighbour's b is: -inf in this table.
        inner = self._positive[self._flat_node(checkpoints)]
        # The sums of consecutive bounds, start, inner checkpoints, end.
        sums = np.empty((pieces, len(start)))
        np.add(start_bound, inner[0], out=sums[0])
        np.add(inner[:-1], inner[1:], out=sums[1:-1])
        np.add(inner[-1], end_bound, out=sums[-1])
        # Every pair's sum exceeds the piece: the smallest does (no sum is NaN: no bound is +inf).
        return np.minimum.reduce(sums, axis=0) > piece

    def required_clearance(self, start_bound) -> np.ndarray:
        """The clearance each sample keeps: ``clearance``, or less where it starts closer."""
        return np.minimum(self.clearance, np.maximum(np.asarray(start_bound, float) + self.error_bound, 0.0))

    def advance(self, position, position_bound, required, propose, moving=None):
        """One step of every sample by the room rule (see the module docstring).

        Parameters
        ----------
        position : (N, 2) current positions; ``position_bound`` (N,) their clearance lower bounds
        required : (N,) clearance each end must keep, or one for all
        propose : callable(rows=None, count=1): ``propose()`` draws the steps (N, 2) of all rows,
            ``propose(rows, count)`` ``count`` further independent draws (len(rows), count, 2) of
            each of those rows
        moving : (N,) bool, the samples that move this step (others take a zero step); None: all

        Returns
        -------
        step : (N, 2) the steps taken (zero where refused)
        refused : (N,) bool, moving samples whose step was refused
        bound : (N,) clearance lower bounds after the step
        """
        proposal = propose()
        if not proposal.flags.c_contiguous:
            proposal = np.ascontiguousarray(proposal)
        if moving is not None and np.count_nonzero(moving) < len(moving):
            np.multiply(proposal, moving[:, None], out=proposal)
        else:
            moving = None
        # The nodes of the positions (for the slide's normal) and of the ends, in one lookup.
        points = np.empty((2, len(position), 2))
        points[0] = position
        end = np.add(position, proposal, out=points[1])
        nodes = self._flat_node(points)
        refused, bound = self._step_test(position, end, position_bound, required, nodes[1])
        np.logical_not(refused, out=refused)
        if moving is not None:
            refused &= moving
        rows = refused.nonzero()[0]
        if not len(rows):
            return proposal, refused, bound
        # The redraws and the slide of the first draw of every refused sample, in one test; each
        # sample takes the first allowed of them, in that order.
        tries = self.redraws + 1
        candidates = np.empty((len(rows), tries, 2))
        if self.redraws:
            candidates[:, :-1] = propose(rows, self.redraws)
        first = _gather_rows(proposal, rows)
        normal = _as_rows(self._normal_pairs[nodes[0, rows]])
        into = first * normal
        into = into[:, 0] + into[:, 1]
        np.minimum(into, 0.0, out=into)
        np.multiply(into[:, None], normal, out=normal)
        np.subtract(first, normal, out=candidates[:, -1])
        repeated = rows.repeat(tries)
        flat = candidates.reshape(-1, 2)
        origin = _gather_rows(position, repeated)
        end = origin + flat
        if getattr(required, "ndim", 0):
            required = required[repeated]
        ok, end_bound = self._step_test(origin, end, position_bound[repeated], required, self._flat_node(end))
        pick = ok.reshape(len(rows), tries).argmax(axis=1)
        pick += self._pick_offsets(tries, len(rows))
        accepted = ok[pick]
        if np.count_nonzero(accepted) == len(accepted):  # the usual case: every refused sample has an allowed try
            _as_pairs(proposal)[rows] = _as_pairs(flat)[pick]
            bound[rows] = end_bound[pick]
            refused[rows] = False
            return proposal, refused, bound
        chosen = flat[pick]
        chosen *= accepted[:, None]
        proposal[rows] = chosen
        bound[rows] = np.where(accepted, end_bound[pick], position_bound[rows])
        refused[rows] = ~accepted
        return proposal, refused, bound

    def _pick_offsets(self, tries: int, n: int) -> np.ndarray:
        """0, tries, 2 tries, ... (n of them): the first try of each of n rows in a flat list."""
        offsets = self.__dict__.get("_offsets")
        if offsets is None or offsets[0] != tries or len(offsets[1]) < n:
            offsets = self._offsets = (tries, np.arange(0, tries * max(n, 256), tries))
        return offsets[1][:n]

    def violations(self, positions) -> tuple[int, int]:
        """Exact check of sampled paths (S, T, 2), counted per sample.

        Returns the samples with a point in an obstacle or off the floor, and the samples with a
        step that touches or crosses an obstacle (exact segment-box test) or leaves the floor
        (checked every 5 mm, where the floor clearance of its ends does not already cover it).
        """
        positions = np.asarray(positions, dtype=float)
        S, T = positions.shape[:2]
        floor = self.floor_clearance(positions.reshape(-1, 2)).reshape(S, T)
        obstacles = self.geometry.min_signed_distance(positions.reshape(-1, 2)).reshape(S, T)
        inside = (np.minimum(floor, obstacles) <= 0).any(axis=1)
        start, end = positions[:, :-1].reshape(-1, 2), positions[:, 1:].reshape(-1, 2)
        hits = segments_touch_boxes(start, end, self.geometry.obstacles)
        length = np.linalg.norm(end - start, axis=1)
        uncovered = np.flatnonzero((floor[:, :-1] + floor[:, 1:]).ravel() <= length)
        if len(uncovered):
            pieces = int(max(1, np.ceil(length[uncovered].max() / 5e-3)))
            fraction = np.linspace(0, 1, pieces + 1)
            a, b = start[uncovered], end[uncovered]
            dense = a[:, None] + fraction[None, :, None] * (b - a)[:, None]
            on_floor = self.geometry.on_floor(dense.reshape(-1, 2)).reshape(len(dense), -1)
            hits[uncovered] |= ~on_floor.all(axis=1)
        crossing = hits.reshape(S, T - 1).any(axis=1)
        return int(inside.sum()), int(crossing.sum())


def segments_touch_boxes(start: np.ndarray, end: np.ndarray, boxes) -> np.ndarray:
    """Whether each segment start -> end (N, 2) touches or crosses any oriented box (closed sets).

    The slab test in each box's frame: the segment's parameter interval inside both slabs.
    """
    touch = np.zeros(len(start), dtype=bool)
    for m in range(len(boxes)):
        rotation, center, half = boxes.rotations[m], boxes.centers[m], boxes.half_sizes[m]
        a = (start - center) @ rotation
        d = (end - start) @ rotation
        low, high = np.zeros(len(start)), np.ones(len(start))
        for k in range(2):
            parallel = np.abs(d[:, k]) < 1e-15
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (-half[k] - a[:, k]) / d[:, k]
                t2 = (half[k] - a[:, k]) / d[:, k]
            entering, leaving = np.minimum(t1, t2), np.maximum(t1, t2)
            outside_slab = parallel & (np.abs(a[:, k]) > half[k])
            low = np.where(parallel, low, np.maximum(low, entering))
            high = np.where(parallel, np.where(outside_slab, -1.0, high), np.minimum(high, leaving))
        touch |= low <= high
    return touch
