"""A motion model's predictive mean and variance cached on a grid, with bilinear interpolation.

Sampling K trajectories then costs K * H lookups instead of K * H GP predictions.
"""

from __future__ import annotations

import numpy as np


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

    def lookup(self, goal_index, xy) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear mean (N, 2) and variance (N, 2) at positions xy (N, 2) for goal indices (N,)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        goal_index = np.broadcast_to(np.asarray(goal_index), (len(xy),))
        u = np.clip((xy - self.lower) / self.resolution, 0.0, np.array(self.shape) - 1.000001)
        i0 = np.floor(u).astype(int)
        f = u - i0
        i, j = i0[:, 0], i0[:, 1]
        w = [
            ((1 - f[:, 0]) * (1 - f[:, 1]))[:, None],
            (f[:, 0] * (1 - f[:, 1]))[:, None],
            ((1 - f[:, 0]) * f[:, 1])[:, None],
            (f[:, 0] * f[:, 1])[:, None],
        ]

        def interpolate(table):
            return (
                w[0] * table[goal_index, i, j]
                + w[1] * table[goal_index, i + 1, j]
                + w[2] * table[goal_index, i, j + 1]
                + w[3] * table[goal_index, i + 1, j + 1]
            )

        return interpolate(self.mean), interpolate(self.variance)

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
