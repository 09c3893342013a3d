"""Goal-conditioned motion models: per goal, one ExactGP per output step (dx, dy) given (x, y).

The paper's model is a zero-mean GP on zeta_t -> zeta_{t+1} - zeta_t. Away from the training
data a zero-mean GP predicts steps shrinking to zero; ``prior_mean="goal_directed"`` instead fits
the GP to the residual of a step of the training data's mean length towards the goal.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from fallplan.errors import ConfigError, FallplanError
from fallplan.fallrisk import WALKING
from fallplan.io import atomic_path
from fallplan.prediction.gp import ExactGP

PRIOR_MEANS = ("zero", "goal_directed")
#: Consecutive waypoints lie ~0.3 m apart along a path; shorter length scales only memorise them.
LENGTHSCALE_BOUNDS_M = (0.25, 20.0)


def walking_transitions(trajectories) -> tuple[np.ndarray, np.ndarray]:
    """Inputs zeta_t (n, 2) and steps zeta_{t+1} - zeta_t (n, 2) of the walking samples."""
    inputs, steps = [], []
    for trajectory in trajectories:
        walking = np.flatnonzero(trajectory.activity[:-1] == WALKING)
        inputs.append(trajectory.xy[walking])
        steps.append(trajectory.xy[walking + 1] - trajectory.xy[walking])
    if not inputs:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack(inputs), np.vstack(steps)


class MotionModel:
    """Per-goal GP step models of one mode (unaided or aided).

    Parameters
    ----------
    max_points : int
        At most this many transitions per GP (a seeded subsample beyond), which keeps the exact
        GP's O(n^3) fit to seconds.
    prior_mean : {"zero", "goal_directed"}
    n_restarts : int
        Hyperparameter restarts per GP.
    seed : int
    """

    def __init__(self, max_points: int = 600, prior_mean: str = "zero", n_restarts: int = 1, seed: int = 0):
        if prior_mean not in PRIOR_MEANS:
            raise ConfigError(f"prior_mean must be one of {PRIOR_MEANS}, got {prior_mean!r}")
        if max_points < 10:
            raise ConfigError(f"max_points must be >= 10, got {max_points}")
        self.max_points = max_points
        self.prior_mean = prior_mean
        self.n_restarts = n_restarts
        self.seed = seed

    def fit(self, trajectories_by_goal: dict, goal_positions: dict) -> MotionModel:
        """Fit one pair of GPs per goal.

        Parameters
        ----------
        trajectories_by_goal : dict goal name -> list of Trajectory
        goal_positions : dict goal name -> (2,) goal position (for the goal-directed mean)
        """
        self.goals_ = sorted(trajectories_by_goal)
        self.goal_xy_ = {g: np.asarray(goal_positions[g], dtype=float) for g in self.goals_}
        self.gps_, self.mean_step_ = {}, {}
        rng = np.random.default_rng(self.seed)
        for goal in self.goals_:
            X, Y = walking_transitions(trajectories_by_goal[goal])
            if len(X) < 5:
                raise FallplanError(f"goal {goal!r}: only {len(X)} walking steps to learn from")
            if len(X) > self.max_points:
                keep = np.sort(rng.choice(len(X), self.max_points, replace=False))
                X, Y = X[keep], Y[keep]
            self.mean_step_[goal] = float(np.mean(np.linalg.norm(Y, axis=1)))
            residual = Y - self._prior(goal, X)
            self.gps_[goal] = tuple(
                ExactGP(
                    lengthscale=[0.5, 0.5],
                    signal_variance=max(np.var(residual[:, k]), 1e-4),
                    noise_variance=1e-3,
                    n_restarts=self.n_restarts,
                    random_state=int(rng.integers(2**31)),
                    lengthscale_bounds=LENGTHSCALE_BOUNDS_M,
                ).fit(X, residual[:, k])
                for k in range(2)
            )
        return self

    def _prior(self, goal: str, xy: np.ndarray) -> np.ndarray:
        if self.prior_mean == "zero":
            return np.zeros_like(xy)
        offset = self.goal_xy_[goal] - xy
        distance = np.linalg.norm(offset, axis=1, keepdims=True)
        step = np.minimum(self.mean_step_[goal], distance)
        return offset / np.maximum(distance, 1e-9) * step

    def predict_step(self, goal: str, xy: np.ndarray, include_noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Mean (N, 2) and standard deviation (N, 2) of the next step from positions xy (N, 2)."""
        self._check_goal(goal)
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        mean, std = np.empty_like(xy), np.empty_like(xy)
        for k, gp in enumerate(self.gps_[goal]):
            mean[:, k], std[:, k] = gp.predict(xy, return_std=True, include_noise=include_noise)
        return mean + self._prior(goal, xy), std

    def _check_goal(self, goal: str) -> None:
        if not hasattr(self, "gps_"):
            raise FallplanError("MotionModel is not fitted yet")
        if goal not in self.gps_:
            raise FallplanError(f"no motion model for goal {goal!r} (goals: {', '.join(self.goals_)})")

    # -- persistence: npz (training data, hyperparameters) + YAML --------------------------------

    def save(self, directory: str | Path, name: str, extra: dict | None = None) -> None:
        """Write ``NAME.npz`` and ``NAME.yaml`` in ``directory`` (no pickle)."""
        directory = Path(directory)
        arrays = {}
        for i, goal in enumerate(self.goals_):
            for k, gp in enumerate(self.gps_[goal]):
                arrays[f"g{i}_{k}_X"] = gp.X_train_
                arrays[f"g{i}_{k}_y"] = gp.y_train_
                arrays[f"g{i}_{k}_theta"] = gp.theta_
        description = {
            "goals": self.goals_,
            "goal_xy": {g: self.goal_xy_[g].tolist() for g in self.goals_},
            "mean_step": self.mean_step_,
            "max_points": self.max_points,
            "prior_mean": self.prior_mean,
            "n_restarts": self.n_restarts,
            "seed": self.seed,
            **(extra or {}),
        }
        with atomic_path(directory / f"{name}.npz") as temporary, open(temporary, "wb") as handle:
            np.savez(handle, **arrays)
        with atomic_path(directory / f"{name}.yaml") as temporary:
            temporary.write_text(yaml.safe_dump(json.loads(json.dumps(description)), sort_keys=False))

    @staticmethod
    def load(directory: str | Path, name: str) -> MotionModel:
        directory = Path(directory)
        try:
            description = yaml.safe_load((directory / f"{name}.yaml").read_text())
            data = np.load(directory / f"{name}.npz", allow_pickle=False)
        except (OSError, yaml.YAMLError, ValueError) as error:
            raise FallplanError(f"{directory}: cannot read motion model {name!r} ({error})") from None
        model = MotionModel(
            description["max_points"], description["prior_mean"], description["n_restarts"], description["seed"]
        )
        model.goals_ = list(description["goals"])
        model.goal_xy_ = {g: np.array(v) for g, v in description["goal_xy"].items()}
        model.mean_step_ = {g: float(v) for g, v in description["mean_step"].items()}
        model.gps_ = {}
        with data:
            for i, goal in enumerate(model.goals_):
                gps = []
                for k in range(2):
                    theta = data[f"g{i}_{k}_theta"]
                    lengthscale, signal, noise = np.exp(theta[:-2]), np.exp(theta[-2]), np.exp(theta[-1])
                    gp = ExactGP(lengthscale=lengthscale, signal_variance=signal, noise_variance=noise, optimize=False)
                    gps.append(gp.fit(data[f"g{i}_{k}_X"], data[f"g{i}_{k}_y"]))
                model.gps_[goal] = tuple(gps)
        return model
