"""One replan's fall scores: unaided along the prediction, aided from every possible hand-off.

For each predicted sample k and each step i, the aided continuation starts at zeta_k,i and
rolls the aided motion model's cached field forward to the sample's goal; all S x (H+1)
continuations advance together, one vectorised lookup per step. With a ``free_space`` they move
by the same room rule as the predicted samples (:meth:`fallplan.prediction.free_space.FreeSpace.advance`):
no position in an obstacle, no step across one. The scores are what
:func:`fallplan.planning.objective.evaluate_candidates` needs for any candidate.
"""

from __future__ import annotations

import numpy as np

from fallplan.errors import ConfigError
from fallplan.fallrisk import STANDING, WALKING, FallRiskModel
from fallplan.planning.objective import HandoffScores
from fallplan.prediction.field import CachedField
from fallplan.prediction.free_space import FreeSpace, gaussian_steps
from fallplan.prediction.sampler import Prediction, step_kinematics


def handoff_scores(
    prediction: Prediction,
    fall_model: FallRiskModel,
    aided_field: CachedField,
    goal_positions: dict,
    dt: float,
    seed=None,
    goal_radius: float = 0.2,
    free_space: FreeSpace | None = None,
) -> HandoffScores:
    """Unaided scores (S, H+1) of the prediction and aided scores (S, H+1, H+1) of every hand-off.

    ``free_space`` is the room the continuations obey (the sampler's own, normally); without it
    they ignore the room.
    """
    S, H1 = prediction.positions.shape[:2]
    goal_names = [prediction.goals[g] for g in prediction.goal_index]
    missing = sorted(set(goal_names) - set(aided_field.goals))
    if missing:
        raise ConfigError(f"hand-off: the aided motion model has no goals {missing}")
    unaided = fall_model.score_points(
        prediction.positions.reshape(-1, 2),
        aided=False,
        activity=prediction.activities.ravel(),
        turn_rate=prediction.turn_rates.ravel(),
    ).reshape(S, H1)

    positions, standing = aided_continuations(
        prediction, aided_field, goal_positions, np.random.default_rng(seed), goal_radius, free_space
    )
    continuation = _scores_along(positions, standing, fall_model, dt)  # (S*H1, H1): relative step
    # aided[k, i, j] = continuation of (k, i) at relative step j - i.
    aided = np.zeros((S, H1, H1))
    relative = np.arange(H1)[None, :] - np.arange(H1)[:, None]  # (i, j)
    valid = relative >= 0
    continuation = continuation.reshape(S, H1, H1)
    index_i, index_j = np.nonzero(valid)
    aided[:, index_i, index_j] = continuation[:, index_i, relative[index_i, index_j]]
    scores = HandoffScores(
        prediction.positions, prediction.times, prediction.weights, unaided, aided, prediction.goal_index
    )
    scores.ranks, scores.prefix_sums, scores.flat_positions  # noqa: B018 - what every candidate's evaluation reuses, computed once here
    return scores


def _scores_along(positions: np.ndarray, standing: np.ndarray, fall_model: FallRiskModel, dt: float) -> np.ndarray:
    """Aided scores (S*H1, H1) of the rollouts; a rollout from step i is scored for its H1 - i used steps only."""
    rows, H1 = positions.shape[:2]
    _, _, turn_rate = step_kinematics(positions, dt, heading=None)
    activity = np.where(standing, STANDING, WALKING)
    used = np.arange(H1)[None, :] < (H1 - np.arange(rows) % H1)[:, None]
    scores = np.zeros((rows, H1))
    scores[used] = fall_model.score_points(
        positions[used], aided=True, activity=activity[used], turn_rate=turn_rate[used]
    )
    return scores


def aided_continuations(
    prediction: Prediction,
    aided_field: CachedField,
    goal_positions: dict,
    rng: np.random.Generator,
    goal_radius: float = 0.2,
    free_space: FreeSpace | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Aided rollouts from every sample k and step i to the sample's goal.

    Returns positions (S*(H+1), H+1, 2), row k*(H+1)+i starting at zeta_k,i, and whether each
    rollout has arrived (stands) at each of its steps. A rollout from step i is needed for
    H - i steps only (the horizon ends there) and a rollout that has arrived stands: only the
    others are advanced, and the rest of each row repeats its last position.
    """
    S, H1 = prediction.positions.shape[:2]
    goal_names = [prediction.goals[g] for g in prediction.goal_index]
    field_goal = np.repeat(np.array([aided_field.goals.index(g) for g in goal_names]), H1)  # per (k, i)
    target = np.repeat(np.array([goal_positions[g] for g in goal_names], dtype=float), H1, axis=0)
    start = prediction.positions.reshape(S * H1, 2)
    positions = np.repeat(start[:, None], H1, axis=1)
    arrived = np.linalg.norm(start - target, axis=1) < goal_radius
    standing = np.zeros((S * H1, H1), dtype=bool)
    standing[:, 0] = arrived
    step_of_row = np.tile(np.arange(H1), S)
    if free_space is not None:
        bound = free_space.lower_bound(start)
        bound[::H1] = free_space.start_bound(prediction.positions[:, 0])
        required = free_space.required_clearance(bound)
    for step in range(1, H1):
        rows = np.flatnonzero(~arrived & (step_of_row <= H1 - 1 - step))
        if not len(rows):
            break
        here = positions[rows, step - 1]
        mean, variance = aided_field.lookup(field_goal[rows], here)
        std = np.sqrt(variance)
        if free_space is None:
            move = mean + std * rng.standard_normal(mean.shape)
        else:
            propose = gaussian_steps(mean, std, rng)
            move, _, bound[rows] = free_space.advance(here, bound[rows], required[rows], propose)
        there = here + move
        positions[rows, step:] = there[:, None]
        arriving = np.linalg.norm(there - target[rows], axis=1) < goal_radius
        arrived[rows[arriving]] = True
        standing[:, step] = arrived
    standing[:, step:] = arrived[:, None]
    return positions, standing
