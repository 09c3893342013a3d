"""The intervention objective (paper Eq. 1 and 14, in cost form), vectorised over candidates.

J(x_I, y_I, t_I) = sum_t R({c_k,t}_k, w) + rho * c_M        (per-step metric, the default)
J(x_I, y_I, t_I) = R({sum_t c_k,t}_k, w) + rho * c_M        (per-sample totals, an option)

On each predicted sample k the hand-off step is the first step i with t_i >= t_I and
||zeta_k,i - (x_I, y_I)|| <= reach; the sample's fall scores before it are unaided, from it on
they come from the aided continuation that starts at zeta_k,i (computed once per replan for
every sample and step, :class:`HandoffScores`). A sample the walker never reaches stays unaided.
Candidates in furniture or off the floor, earlier than ``min_time`` or that the robot cannot
reach in time cost +inf.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fallplan import risk
from fallplan.errors import ConfigError

METRICS = ("expected", "cvar", "mean_cvar", "worst_case")


@dataclass(frozen=True)
class HandoffScores:
    """Fall scores of one replan's prediction, unaided and for every possible hand-off.

    positions : (S, H+1, 2) predicted positions; times : (H+1,) s; weights : (S,)
    unaided : (S, H+1) scores without the walker
    aided : (S, H+1, H+1) aided[k, i, j] = score at step j when sample k takes the walker at
        step i (only j >= i is used)
    goal_index : (S,) optional, the goal of each sample (the deterministic planner needs it)
    """

    positions: np.ndarray
    times: np.ndarray
    weights: np.ndarray
    unaided: np.ndarray
    aided: np.ndarray
    goal_index: np.ndarray | None = None

    def __post_init__(self):
        S, H1 = self.unaided.shape
        if self.positions.shape != (S, H1, 2) or self.aided.shape != (S, H1, H1) or self.weights.shape != (S,):
            raise ConfigError("objective: positions, unaided and aided scores and weights disagree in shape")
        if S == 0:
            raise ConfigError("objective: the prediction is empty")
        if not (np.all(np.isfinite(self.weights)) and np.all(self.weights >= 0) and self.weights.sum() > 0):
            raise ConfigError("objective: sample weights must be finite, >= 0 and not all zero")
        if self.goal_index is not None and np.shape(self.goal_index) != (S,):
            raise ConfigError("objective: goal_index must have one entry per sample")
        if not (np.all(np.isfinite(self.unaided)) and np.all(np.isfinite(self.aided)) and np.all(np.isfinite(self.positions))):
            raise ConfigError("objective: the prediction's scores and positions must be finite")


@dataclass(frozen=True)
class ObjectiveConfig:
    metric: str = "mean_cvar"
    alpha: float = risk.DEFAULT_ALPHA
    beta: float = 10.0
    rho: float = 0.001
    reach_m: float = np.sqrt(0.4)  # the authors' 0.4 m^2 in planning
    min_time_s: float = 0.5
    per_step: bool = True

    def __post_init__(self):
        if self.metric not in METRICS:
            raise ConfigError(f"objective: metric must be one of {', '.join(METRICS)}, got {self.metric!r}")
        if not 0 < self.alpha <= 1:
            raise ConfigError(f"objective: alpha is the tail fraction, in (0, 1]; got {self.alpha!r}")
        if self.beta < 0 or self.rho < 0 or not self.reach_m > 0:
            raise ConfigError("objective: beta and rho must be >= 0 and reach > 0")


def _metric(costs: np.ndarray, weights: np.ndarray, config: ObjectiveConfig) -> np.ndarray:
    """Risk metric over the last axis (samples)."""
    if config.metric == "expected":
        return risk.expected(costs, weights)
    if config.metric == "worst_case":
        return risk.worst_case(costs, weights)
    if config.metric == "cvar":
        return risk.cvar(costs, config.alpha, weights)
    return risk.mean_cvar(costs, config.alpha, config.beta, weights)


def handoff_steps(scores: HandoffScores, candidates: np.ndarray, reach_m: float) -> np.ndarray:
    """(N, S) first step at which each sample can take each candidate's walker; H+1 if never."""
    xy, t = candidates[:, None, None, :2], candidates[:, 2]
    d2 = np.sum((scores.positions[None] - xy) ** 2, axis=-1)  # (N, S, H+1)
    possible = (d2 <= reach_m**2) & (scores.times[None, None, :] >= t[:, None, None] - 1e-9)
    first = np.argmax(possible, axis=2)
    return np.where(possible.any(axis=2), first, scores.times.size)


def evaluate_candidates(scores: HandoffScores, candidates, config: ObjectiveConfig, feasible=None, robot_cost=None) -> np.ndarray:
    """J for each candidate (x, y, t) (N, 3).

    Parameters
    ----------
    feasible : (N,) bool, optional -- the robot can place the walker there in time, on free floor
    robot_cost : (N,) float, optional -- c_M of each candidate
    """
    candidates = np.asarray(candidates, dtype=float).reshape(-1, 3)
    S, H1 = scores.unaided.shape
    handoff = handoff_steps(scores, candidates, config.reach_m)  # (N, S)
    step = np.arange(H1)
    aided_rows = scores.aided[np.arange(S)[None, :], np.minimum(handoff, H1 - 1)]  # (N, S, H+1)
    after = step[None, None, :] >= handoff[:, :, None]
    costs = np.where(after, aided_rows, scores.unaided[None])  # (N, S, H+1)
    weights = scores.weights / scores.weights.sum()
    if config.per_step:
        fall = _metric(np.swapaxes(costs, 1, 2), weights, config).sum(axis=1)
    else:
        fall = _metric(costs.sum(axis=2), weights, config)
    total = fall + (0.0 if robot_cost is None else config.rho * np.asarray(robot_cost, dtype=float))
    bad = candidates[:, 2] < config.min_time_s
    if feasible is not None:
        bad |= ~np.asarray(feasible, dtype=bool)
    return np.where(bad, np.inf, total)


def no_intervention_cost(scores: HandoffScores, config: ObjectiveConfig) -> float:
    """The objective's fall term when the walker never comes."""
    weights = scores.weights / scores.weights.sum()
    if config.per_step:
        return float(_metric(scores.unaided.T, weights, config).sum())
    return float(_metric(scores.unaided.sum(axis=1), weights, config))
