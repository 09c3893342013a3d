"""Where walks toward a goal stop mid-walk, how often and for how long: a pause model per goal.

A walk pauses mid-walk when it stands (a run of points that do not walk,
:func:`fallplan.patient.activities.walking_points`) between two walking points. On a coarse grid over
the room (``CELL_M``), the model counts per goal how often the training walks *pass* a cell (a walking
point enters it: its cell differs from the previous walking point's) and how many of those passes
pause in it (the walking point before the standing run lies in the cell). The probability that a pass
pauses is their ratio; the number of standing points of a pause is drawn from the goal's pauses in the
training walks. A model is plain arrays (saved with the motion model and its field, no pickle).
"""

from __future__ import annotations

import numpy as np

from fallplan.errors import FallplanError
from fallplan.fallrisk import WALKING

#: Grid spacing (m): the shortest length scale the step GPs resolve
#: (``motion_model.LENGTHSCALE_BOUNDS_M``), about one and a half median walking steps.
CELL_M = 0.25

_KEYS = ("probability", "lower", "cell", "durations")


class PauseModel:
    """Per goal: the probability that a pass through a grid cell pauses, and the pause durations.

    Attributes (after :meth:`fit`)
    ----------
    goals_ : list of goal names
    lower_ : (2,) the grid's lower corner (m); ``cell_`` its spacing (m); ``shape_`` its cells (nx, ny)
    probability_ : (G, nx, ny) probability that a pass through a cell pauses there
    durations_ : (G, D) counts of pauses with 1..D standing points (all zero: the goal never pauses)
    """

    def __init__(self, cell: float = CELL_M):
        self.cell = float(cell)

    def fit(self, trajectories_by_goal: dict, goals=None) -> PauseModel:
        """Count passes and pauses of the walks (dict goal -> list of Trajectory), goals in ``goals`` order."""
        self.goals_ = list(goals if goals is not None else sorted(trajectories_by_goal))
        runs = {
            g: [r for r in map(_walking_run, trajectories_by_goal.get(g, [])) if r is not None] for g in self.goals_
        }
        points = [xy for per_goal in runs.values() for xy, _ in per_goal]
        if not points:
            raise FallplanError("pause model: no walking points to learn from")
        everything = np.vstack(points)
        self.cell_ = self.cell
        self.lower_ = everything.min(axis=0) - self.cell_
        self.shape_ = tuple(int(n) for n in np.floor((everything.max(axis=0) - self.lower_) / self.cell_) + 2)
        passes = np.zeros((len(self.goals_), *self.shape_))
        pauses = np.zeros_like(passes)
        lengths = [[] for _ in self.goals_]
        for g, goal in enumerate(self.goals_):
            for xy, standing in runs[goal]:
                cells = self._cells(xy)
                entering = np.r_[True, np.any(cells[1:] != cells[:-1], axis=1)]
                np.add.at(passes[g], tuple(cells[entering].T), 1)
                pausing = standing > 0
                lengths[g].extend(standing[pausing].tolist())
                passes_pausing = np.unique(np.cumsum(entering)[pausing], return_index=True)[1]  # once a pass
                np.add.at(pauses[g], tuple(cells[pausing][passes_pausing].T), 1)
        self.probability_ = np.divide(pauses, passes, out=np.zeros_like(passes), where=passes > 0)
        longest = max((max(n) for n in lengths if n), default=1)
        self.durations_ = np.zeros((len(self.goals_), longest))
        for g, n in enumerate(lengths):
            np.add.at(self.durations_[g], np.asarray(n, dtype=int) - 1, 1)
        return self

    @property
    def pauses_anywhere(self) -> bool:
        """Whether any goal's walks paused at all."""
        return bool(np.any(self.probability_ > 0))

    def _cells(self, xy) -> np.ndarray:
        """Integer grid cells (N, 2) of positions xy (N, 2), clipped to the grid."""
        cells = np.floor((np.asarray(xy, dtype=float) - self.lower_) / self.cell_).astype(np.intp)
        return np.clip(cells, 0, np.array(self.shape_) - 1)

    def cell_index(self, xy) -> np.ndarray:
        """Flat cell index (N,) of positions xy (N, 2)."""
        cells = self._cells(xy)
        return cells[:, 0] * self.shape_[1] + cells[:, 1]

    def pause_probability(self, goal_index, cell_index) -> np.ndarray:
        """Probability (N,) that a pass toward goal ``goal_index`` (N,) through cell ``cell_index`` (N,) pauses."""
        return self.probability_.reshape(len(self.goals_), -1)[goal_index, cell_index]

    def draw_standing_points(self, goal_index, rng) -> np.ndarray:
        """Number of standing points (N,) of pauses toward goals ``goal_index`` (N,), from their pauses."""
        counts = self.durations_[goal_index]
        cumulative = np.cumsum(counts, axis=1)
        u = rng.random(len(counts)) * cumulative[:, -1]
        return 1 + np.sum(cumulative <= u[:, None], axis=1)

    # -- persistence: plain arrays --------------------------------------------------------------

    def to_arrays(self, prefix: str = "pause_") -> dict:
        return {
            f"{prefix}probability": self.probability_,
            f"{prefix}lower": self.lower_,
            f"{prefix}cell": np.array(self.cell_),
            f"{prefix}durations": self.durations_,
        }

    @staticmethod
    def from_arrays(arrays, goals, prefix: str = "pause_") -> PauseModel | None:
        """The model saved by :meth:`to_arrays`, or None when ``arrays`` has none (an older file)."""
        if f"{prefix}probability" not in arrays:
            return None
        model = PauseModel(float(arrays[f"{prefix}cell"]))
        model.cell_ = model.cell
        model.goals_ = list(goals)
        model.lower_ = np.asarray(arrays[f"{prefix}lower"], dtype=float)
        model.probability_ = np.asarray(arrays[f"{prefix}probability"], dtype=float)
        model.durations_ = np.asarray(arrays[f"{prefix}durations"], dtype=float)
        if model.probability_.ndim != 3 or len(model.probability_) != len(model.goals_):
            raise FallplanError("pause model: its probabilities do not match the goals")
        model.shape_ = model.probability_.shape[1:]
        return model


def _walking_run(trajectory) -> tuple[np.ndarray, np.ndarray] | None:
    """The walking points (n, 2) of a walk and the number of standing points after each (n,) before
    the next walking point; None when it has fewer than two walking points."""
    walking = np.flatnonzero(trajectory.activity == WALKING)
    if len(walking) < 2:
        return None
    return trajectory.xy[walking], np.r_[np.diff(walking) - 1, 0]
