"""A motion model's predictive mean and variance cached on a grid, with bilinear interpolation.

Sampling K trajectories then costs K * H lookups instead of K * H GP predictions. A field can be
saved (npz, no pickle) beside its model and read back, so that it is computed once, at training.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fallplan.errors import FallplanError
from fallplan.io import atomic_path
from fallplan.prediction.free_space import RepeatedRows
from fallplan.prediction.pauses import PauseModel

#: The predictive density's variance floor of an uncalibrated model (m^2), as in motion_model.
POSITION_FLOOR_M2 = 1e-4


class CachedField:
    """Step mean and variance of every goal of a :class:`MotionModel` on a regular grid.

    Parameters
    ----------
    model : MotionModel (fitted)
    lower, upper : (2,) corners of the region (m)
    resolution : float, grid spacing (m), default 0.05
    """

    def __init__(self, model, lower, upper, resolution: float = 0.05):
        self.goals = list(model.goals_)
        self.step_correlation = float(getattr(model, "step_correlation_", 0.0))  # for the sampler's AR(1) steps
        # and rho by the distance from the goal (one value: the same everywhere)
        self.correlation_distances = np.asarray(getattr(model, "variance_distances_", np.zeros(1)), dtype=float)
        self.step_correlations = np.asarray(getattr(model, "step_correlations_", [self.step_correlation]), dtype=float)
        if len(self.step_correlations) != len(self.correlation_distances):
            self.correlation_distances, self.step_correlations = np.zeros(1), np.array([self.step_correlation])
        # how a walk's step changes along and across its travel at those distances (None: models from before it)
        self.step_changes = _step_changes(getattr(model, "step_changes_", None), self.correlation_distances)
        self.position_floor = float(getattr(model, "position_floor_m2_", POSITION_FLOOR_M2))  # the density's floor
        self.position_scale = float(getattr(model, "position_scale_", 1.0))  # and the scale of its samples' spread
        self.position_dof = float(getattr(model, "position_dof_", np.inf))  # and its tails (inf: Gaussian)
        # and the floor of the samples that have finished their walk
        self.position_floor_finished = float(getattr(model, "position_floor_finished_m2_", self.position_floor))
        # and its growth with the patient's distance from the goal (None: models from before it)
        self.position_floor_finished_slope = _optional_float(getattr(model, "position_floor_finished_slope_m2_", None))
        # and the growth of the scale with the patient's distance from the goal (0: one scale)
        self.position_scale_exponent = float(getattr(model, "position_scale_exponent_", 0.0))
        self.pauses = getattr(model, "pauses_", None)  # where the sampler's walks pause
        self.lower = np.asarray(lower, dtype=float)
        self.resolution = float(resolution)
        self.shape = tuple(int(n) for n in np.ceil((np.asarray(upper) - self.lower) / resolution).astype(int) + 1)
        gx, gy = np.meshgrid(*(self.lower[k] + resolution * np.arange(self.shape[k]) for k in range(2)), indexing="ij")
        points = np.column_stack([gx.ravel(), gy.ravel()])
        self.mean = np.empty((len(self.goals), *self.shape, 2))
        self.variance = np.empty((len(self.goals), *self.shape, 2))
        for g, goal in enumerate(self.goals):
            mean, std = model.predict_step(goal, points)
            self.mean[g] = mean.reshape(*self.shape, 2)
            self.variance[g] = (std**2).reshape(*self.shape, 2)

    def covers(self, lower, upper, resolution: float) -> bool:
        """Whether this field is the grid ``CachedField(model, lower, upper, resolution)`` would build."""
        shape = tuple(int(n) for n in np.ceil((np.asarray(upper) - np.asarray(lower)) / resolution).astype(int) + 1)
        return (
            np.array_equal(self.lower, np.asarray(lower, dtype=float))
            and self.resolution == float(resolution)
            and self.shape == shape
        )

    def save(self, path: str | Path, source_sha256: str = "") -> None:
        """Write the field to ``path`` (npz), atomically; ``source_sha256`` names the model it came from."""
        arrays = {
            "goals": np.array(self.goals, dtype="U64"),
            "lower": self.lower,
            "resolution": np.array(self.resolution),
            "step_correlation": np.array(self.step_correlation),
            "correlation_distances": self.correlation_distances,
            "step_correlations": self.step_correlations,
            **({} if getattr(self, "step_changes", None) is None else {"step_changes": self.step_changes}),
            "position_floor": np.array(self.position_floor),
            "position_scale": np.array(self.position_scale),
            "position_dof": np.array(self.position_dof),
            "position_floor_finished": np.array(self.position_floor_finished),
            "position_scale_exponent": np.array(getattr(self, "position_scale_exponent", 0.0)),
            **(
                {}
                if self.position_floor_finished_slope is None
                else {"position_floor_finished_slope": np.array(self.position_floor_finished_slope)}
            ),
            "mean": self.mean,
            "variance": self.variance,
            "source_sha256": np.array(source_sha256, dtype="U64"),
            **(self.pauses.to_arrays() if getattr(self, "pauses", None) is not None else {}),
        }
        with atomic_path(Path(path), suffix=".npz") as temporary, open(temporary, "wb") as handle:
            np.savez(handle, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> tuple[CachedField, str]:
        """A field written by :meth:`save`, and the SHA-256 of the model it came from."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
            field = cls.__new__(cls)
            field.goals = [str(g) for g in arrays["goals"]]
            field.lower = arrays["lower"].astype(float)
            field.resolution = float(arrays["resolution"])
            field.step_correlation = float(arrays["step_correlation"]) if "step_correlation" in arrays else 0.0
            field.correlation_distances = arrays.get("correlation_distances", np.zeros(1)).astype(float)
            field.step_correlations = arrays.get("step_correlations", np.array([field.step_correlation])).astype(float)
            field.step_changes = _step_changes(arrays.get("step_changes"), field.correlation_distances)
            field.position_floor = float(arrays.get("position_floor", POSITION_FLOOR_M2))
            field.position_scale = float(arrays.get("position_scale", 1.0))
            field.position_dof = float(arrays.get("position_dof", np.inf))
            field.position_floor_finished = float(arrays.get("position_floor_finished", field.position_floor))
            field.position_floor_finished_slope = _optional_float(arrays.get("position_floor_finished_slope"))
            field.position_scale_exponent = float(arrays.get("position_scale_exponent", 0.0))
            field.mean, field.variance = arrays["mean"].astype(float), arrays["variance"].astype(float)
            source = str(arrays["source_sha256"])
            field.pauses = PauseModel.from_arrays(arrays, field.goals)
        except (OSError, ValueError, KeyError) as error:
            raise FallplanError(f"{path}: not a cached field ({error})") from None
        field.shape = tuple(int(n) for n in field.mean.shape[1:3])
        if field.mean.shape != (len(field.goals), *field.shape, 2) or field.variance.shape != field.mean.shape:
            raise FallplanError(f"{path}: mean and variance do not match the goals and the grid")
        if field.step_correlations.shape != field.correlation_distances.shape:
            raise FallplanError(f"{path}: step_correlations and correlation_distances differ in length")
        return field, source

    def lookup(self, goal_index, xy) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear mean (N, 2) and variance (N, 2) at positions xy (N, 2) for goal indices (N,)."""
        return self.interpolate(self.corner_rows(goal_index), xy)

    def corner_rows(self, goal_index) -> np.ndarray:
        """(4, N) rows of the table at the corners of cell 0 of each goal index (N,): what
        :meth:`interpolate` needs, computed once for rollouts that keep their goals."""
        _, corners, _, _, goal_stride = self._table()
        return corners + np.asarray(goal_index).reshape(-1) * goal_stride

    def interpolate(self, corner_rows: np.ndarray, xy) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`lookup` at positions xy (N, 2) of the goals whose :meth:`corner_rows` are given."""
        if not (type(xy) is np.ndarray and xy.ndim == 2 and xy.shape[1] == 2 and xy.dtype == np.float64):
            xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        table, _, rows, strides, _ = self._table()
        u = xy * (1.0 / self.resolution)
        if len(u) > rows.capacity:
            rows.grow(len(u))
        origin, last = rows.rows
        u -= origin[: len(u)]
        np.maximum(u, 0.0, out=u)
        np.minimum(u, last[: len(u)], out=u)
        i0 = np.floor(u)  # the cells' corners (u >= 0)
        cell = (i0 @ strides).astype(np.intp)
        # The four corners of every cell, mean and variance together, in one gather; corner-major
        # (4, N, 2, 2), and the weights (4, N), so that every operation runs along the N points.
        values = np.take(table, corner_rows + cell, axis=0)
        # (1 - f, f) per axis, then the products (1 - fx)(1 - fy), fx (1 - fy), (1 - fx) fy, fx fy.
        sides = np.empty((2, len(u), 2))
        np.subtract(u, i0, out=sides[1])
        np.subtract(1.0, sides[1], out=sides[0])
        weights = (sides[None, :, :, 0] * sides[:, None, :, 1]).reshape(4, len(u))
        # (quantity, N, axis): the mean and the variance come out contiguous.
        value = np.einsum("cn,cnqk->qnk", weights, values)
        return value[0], value[1]

    def _table(self):
        """Mean and variance side by side, (G * nx * ny, 2, 2), the corner offsets, the grid's origin and
        last cell in rows, and the strides of a cell and of a goal (built once)."""
        cached = self.__dict__.get("_lookup")
        if cached is None:
            table = np.concatenate([self.mean, self.variance], axis=-1).reshape(-1, 2, 2)
            nx, ny = self.shape
            corners = np.array([[0], [ny], [1], [ny + 1]], dtype=np.intp)
            last = np.array(self.shape, dtype=float) - 1.000001
            rows = RepeatedRows(self.lower * (1.0 / self.resolution), last)
            cached = self._lookup = (table, corners, rows, np.array([ny, 1], dtype=float), nx * ny)
        return cached

    def error_against(self, model, points, goal_index) -> tuple[float, float]:
        """Interpolation error against the exact model at points (P, 2) for goal indices (P,).

        Returns the mean absolute error of the step mean (m) and the mean relative error of the
        step variance.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        goal_index = np.asarray(goal_index)
        mean, variance = self.lookup(goal_index, points)
        exact_mean, exact_variance = np.empty_like(mean), np.empty_like(variance)
        for g, goal in enumerate(self.goals):
            rows = goal_index == g
            step_mean, step_std = model.predict_step(goal, points[rows])
            exact_mean[rows], exact_variance[rows] = step_mean, step_std**2
        return float(np.mean(np.abs(mean - exact_mean))), float(
            np.mean(np.abs(variance - exact_variance) / exact_variance)
        )


def _optional_float(value) -> float | None:
    return None if value is None else float(value)


def _step_changes(value, distances: np.ndarray) -> np.ndarray | None:
    """A motion model's ``step_changes_`` as (len(distances), 2) floats, or None (none, or not a pair per distance)."""
    if value is None:
        return None
    changes = np.asarray(value, dtype=float)
    return changes if changes.shape == (len(distances), 2) else None
