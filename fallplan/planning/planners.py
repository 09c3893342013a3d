"""The planners: no intervention, the paper's deterministic baseline, and CEM over a risk metric.

Each planner turns one replan's :class:`HandoffScores` and the robot's :class:`RobotReach` into
an :class:`Intervention` (where and when to put the walker) or None.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fallplan.errors import ConfigError
from fallplan.planning.cem import ROBUST, CEMConfig, CrossEntropyMethod
from fallplan.planning.handoff_rule import line_of_sight_for
from fallplan.planning.objective import (
    HandoffScores,
    ObjectiveConfig,
    evaluate_candidates,
    no_intervention_cost,
)
from fallplan.robot.reach import RobotReach
from fallplan.room.geometry import RoomGeometry


@dataclass(frozen=True)
class Intervention:
    """Put the walker at (x, y) by time t (s, in the prediction's clock)."""

    x: float
    y: float
    t: float
    cost: float
    no_intervention_cost: float
    evaluations: int

    @property
    def xyt(self) -> np.ndarray:
        return np.array([self.x, self.y, self.t])


class _CandidateCost:
    """J of candidates (N, 3): the objective, with the robot's feasibility and cost from its reach field.

    With ``committed`` the candidates are the intervention the robot is already executing: its
    plan arrives in time by construction, and t_I may be anything from now on.
    """

    def __init__(
        self,
        scores: HandoffScores,
        reach: RobotReach,
        geometry: RoomGeometry,
        objective: ObjectiveConfig,
        committed: bool = False,
    ):
        self.scores, self.reach, self.geometry, self.objective = scores, reach, geometry, objective
        self.committed = committed
        self.sight = line_of_sight_for(geometry.room) if objective.handoff.line_of_sight else None
        self.evaluations = 0

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        candidates = np.asarray(candidates, dtype=float).reshape(-1, 3)
        self.evaluations += len(candidates)
        # A finite arrival means a free lattice node: the walker's whole footprint clears the room
        # there, so the point is on free floor (tests/test_reach.py checks it).
        arrival, length = self.reach.lookup(candidates[:, :2])
        feasible = np.ones(len(candidates), dtype=bool) if self.committed else arrival <= candidates[:, 2]
        robot_cost = np.where(np.isfinite(length), length + arrival, 0.0)  # c_M: metres + seconds
        placed_from = np.minimum(arrival, candidates[:, 2])
        return evaluate_candidates(
            self.scores,
            candidates,
            self.objective,
            feasible,
            robot_cost,
            sight=self.sight,
            placed_from=placed_from,
            min_time_s=0.0 if self.committed else None,
        )


class NoIntervention:
    """The walker never comes."""

    name = "none"

    def plan(self, scores: HandoffScores, reach: RobotReach, geometry: RoomGeometry, seed=None) -> None:
        return None

    def evaluate(self, scores, reach, geometry, candidates, committed: bool = False) -> np.ndarray:
        return np.full(len(np.reshape(candidates, (-1, 3))), np.inf)


class CEMPlanner:
    """The paper's probabilistic planner: CEM over (x, y, t) on the chosen risk metric.

    With a CEM preset that asks for it (``CEMConfig.path_hints``, the robust one), the first
    population also holds each goal's mean predicted path, point by point at its step's time (a
    mixture initialisation): the hand-offs that need the robot on the patient's way are small
    targets that a Gaussian over the whole room rarely samples. The paper's preset has none.

    Parameters
    ----------
    metric : {"expected", "cvar", "mean_cvar", "worst_case"}
    objective : ObjectiveConfig, optional (its metric is replaced by ``metric``)
    cem : CEMConfig (default: the robust variant; ``fallplan.planning.PAPER`` for the paper's)
    """

    def __init__(self, metric: str = "mean_cvar", objective: ObjectiveConfig | None = None, cem: CEMConfig = ROBUST):
        self.objective = replace(objective or ObjectiveConfig(), metric=metric)
        self.cem = cem
        self.name = metric

    def plan(self, scores: HandoffScores, reach: RobotReach, geometry: RoomGeometry, seed=None) -> Intervention | None:
        lower, upper = geometry.room.bounds
        t_low, t_high = self.objective.min_time_s, float(scores.times[-1])
        if t_high <= t_low:
            raise ConfigError(f"planner: the prediction ends at {t_high} s, before the earliest intervention {t_low} s")
        cost = _CandidateCost(scores, reach, geometry, self.objective)
        search = CrossEntropyMethod(np.append(lower, t_low), np.append(upper, t_high), self.cem)
        hints = _path_points(scores, t_low) if self.cem.path_hints else None
        result = search.minimize(cost, seed=seed, hints=hints)
        if not np.isfinite(result.value):
            return None  # the robot can reach no useful point in time
        return Intervention(
            *map(float, result.x), float(result.value), no_intervention_cost(scores, self.objective), cost.evaluations
        )

    def evaluate(self, scores, reach, geometry, candidates, committed: bool = False) -> np.ndarray:
        """J of candidates (N, 3) as :meth:`plan` sees them (``committed``: already under way)."""
        return _CandidateCost(scores, reach, geometry, self.objective, committed)(candidates)


def _path_points(scores: HandoffScores, min_time: float):
    """Each goal's weighted mean predicted position at each step from ``min_time`` on, as (x, y, t) hints."""
    if scores.goal_index is None:
        return None
    goal_index = np.asarray(scores.goal_index)
    steps = scores.times >= min_time
    hints = []
    for goal in np.unique(goal_index):
        rows = goal_index == goal
        w = scores.weights[rows] / scores.weights[rows].sum()
        path = np.einsum("k,kto->to", w, scores.positions[rows])[steps]
        hints.append(np.column_stack([path, scores.times[steps]]))
    return np.vstack(hints)


class DeterministicPlanner:
    """The paper's baseline: the most probable goal's mean path, searched point by point.

    The most probable goal is the one with the largest total weight; its mean path is the
    weighted mean of its samples at each step. Every point of that path, and eight points
    around it at half the patient's reach, at its step's time, is a candidate, scored with the
    objective on that goal's samples alone as if the goal were certain.
    """

    name = "deterministic"

    def __init__(self, objective: ObjectiveConfig | None = None):
        self.objective = replace(objective or ObjectiveConfig(), metric="expected")

    def _certain(self, scores: HandoffScores) -> HandoffScores:
        """The most probable goal's samples alone, as if that goal were certain."""
        if scores.goal_index is None:
            raise ConfigError("deterministic planner: the hand-off scores carry no goal_index")
        goal_index = np.asarray(scores.goal_index)
        goals = np.unique(goal_index)
        totals = [scores.weights[goal_index == g].sum() for g in goals]
        likely = goal_index == goals[int(np.argmax(totals))]
        return HandoffScores(
            scores.positions[likely],
            scores.times,
            scores.weights[likely] / scores.weights[likely].sum(),
            scores.unaided[likely],
            scores.aided[likely],
            goal_index[likely],
        )

    def plan(self, scores: HandoffScores, reach: RobotReach, geometry: RoomGeometry, seed=None) -> Intervention | None:
        certain = self._certain(scores)
        weights = certain.weights[:, None, None]
        mean_path = np.sum(weights * certain.positions, axis=0)
        steps = np.flatnonzero(scores.times >= self.objective.min_time_s)
        # Each path point and a ring around it inside the patient's reach: the robot may not fit
        # exactly on the path, but the walker only has to be within reach of it.
        angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        offsets = np.vstack(
            [[0.0, 0.0], 0.5 * self.objective.reach_m * np.column_stack([np.cos(angles), np.sin(angles)])]
        )
        points = (mean_path[steps][:, None, :] + offsets[None]).reshape(-1, 2)
        candidates = np.column_stack([points, np.repeat(scores.times[steps], len(offsets))])
        cost = _CandidateCost(certain, reach, geometry, self.objective)
        values = cost(candidates)
        if not np.any(np.isfinite(values)):
            return None
        best = int(np.argmin(values))
        return Intervention(
            *map(float, candidates[best]),
            float(values[best]),
            no_intervention_cost(certain, self.objective),
            cost.evaluations,
        )

    def evaluate(self, scores, reach, geometry, candidates, committed: bool = False) -> np.ndarray:
        """J of candidates (N, 3) on the most probable goal's samples, as :meth:`plan` sees them."""
        return _CandidateCost(self._certain(scores), reach, geometry, self.objective, committed)(candidates)


#: The planners by method name, as experiments and the CLI name them.
METHODS = ("none", "deterministic", "expected", "cvar", "mean_cvar", "worst_case")


def make_planner(method: str, objective: ObjectiveConfig | None = None, cem: CEMConfig = ROBUST):
    """The planner of a method name (see ``METHODS``)."""
    if method == "none":
        return NoIntervention()
    if method == "deterministic":
        return DeterministicPlanner(objective)
    if method in ("expected", "cvar", "mean_cvar", "worst_case"):
        return CEMPlanner(method, objective, cem)
    raise ConfigError(f"planner: unknown method {method!r}; choose one of {', '.join(METHODS)}")
