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
from fallplan.prediction.free_space import FreeSpace, _gather_rows, _row_norm, gaussian_steps
from fallplan.prediction.sampler import Prediction
from fallplan.trajectory import wrap_angle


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

    rollouts = _roll_out(prediction, aided_field, goal_positions, np.random.default_rng(seed), goal_radius, free_space)
    aided = _scores_along(prediction, rollouts, fall_model, dt).reshape(S, H1, H1)
    aided = _after_the_walk_unaided(prediction, unaided, aided, goal_positions, goal_radius)
    scores = HandoffScores(
        prediction.positions, prediction.times, prediction.weights, unaided, aided, prediction.goal_index
    )
    scores.ranks, scores.totals, scores.flat_positions  # noqa: B018 - what every candidate's evaluation reuses, computed once here
    return scores


def walk_ends(prediction: Prediction, goal_positions: dict, goal_radius: float) -> np.ndarray:
    """(S,) the step at which each sample's walk ends at its goal; H+1 if it has not ended by the horizon.

    A walk ends as a generated walk does: at the point after its last walking or sit-down point,
    standing within ``goal_radius`` of its goal (from there on the sample stands to the horizon).
    """
    S, H1 = prediction.positions.shape[:2]
    active = prediction.activities != STANDING
    last_active = np.where(active.any(axis=1), H1 - 1 - np.argmax(active[:, ::-1], axis=1), -1)
    end = np.minimum(last_active + 1, H1 - 1)
    goals = np.array([goal_positions[prediction.goals[g]] for g in prediction.goal_index], dtype=float)
    at_goal = _row_norm(prediction.positions[np.arange(S), end] - goals) < goal_radius
    return np.where(at_goal & (last_active < H1 - 1), end, H1)


def _after_the_walk_unaided(prediction, unaided, aided, goal_positions, goal_radius) -> np.ndarray:
    """``aided`` with a hand-off after a sample's walk has ended scored as no hand-off (its unaided scores).

    The executed walk ends there (the closed loop's last observation), so a walker that comes
    later reaches no one; only the standing points the prediction adds to fill the horizon would
    be lowered by it.
    """
    H1 = unaided.shape[1]
    late = np.arange(H1)[None, :] > walk_ends(prediction, goal_positions, goal_radius)[:, None]  # (S, H+1)
    used = np.triu(np.ones((H1, H1), dtype=bool))  # aided[k, i, j] is read for j >= i only
    return np.where(late[:, :, None] & used[None], unaided[:, None, :], aided)


def _scores_along(prediction: Prediction, rollouts, fall_model: FallRiskModel, dt: float) -> np.ndarray:
    """Aided scores (S*H1, H1) by absolute step: row k*H1+i holds the continuation from (k, i) at steps i..H.

    A point is scored as :func:`fallplan.prediction.sampler.step_kinematics` and the standing
    flags of :func:`aided_continuations` would have it: the turn rate from the heading of the
    last step longer than 1 mm; a rollout that has arrived stands where it arrived, its turn
    rate 0 after the arrival step. Only the points the rollouts reached are scored, the standing
    tail once per rollout.
    """
    S, H1 = prediction.positions.shape[:2]
    R = S * H1
    start = prediction.positions.reshape(R, 2)
    first = np.arange(R) % H1  # the absolute step of each rollout's start
    heading = np.zeros(R)
    rest = start.copy()  # where each rollout stands after arriving
    arrival = np.where(rollouts.arrived, 0, H1)  # the relative step of arrival (H1: never)
    points, activities, turns, flat = [start], [np.where(rollouts.arrived, STANDING, WALKING)], [np.zeros(R)], []
    for step, rows, here, there, arriving in rollouts.steps:
        delta = there - here
        direction = np.arctan2(delta[:, 1], delta[:, 0])
        if step == 1:
            heading[rows] = direction
            turn = np.zeros(len(rows))
        else:
            moved = _row_norm(delta) > 1e-3
            previous = heading[rows]
            current = np.where(moved, direction, previous)
            turn = wrap_angle(current - previous) / dt
            heading[rows] = current
        points.append(there)
        activities.append(np.where(arriving, STANDING, WALKING))
        turns.append(turn)
        flat.append(rows * H1 + first[rows] + step)
        arrived = rows[arriving]
        rest[arrived] = there[arriving]
        arrival[arrived] = step
    standing = np.flatnonzero(arrival < H1)
    points.append(rest[standing])
    activities.append(np.full(len(standing), STANDING))
    turns.append(np.zeros(len(standing)))
    values = fall_model.score_points(
        np.concatenate(points), aided=True, activity=np.concatenate(activities), turn_rate=np.concatenate(turns)
    )
    scores = np.zeros((R, H1))
    scores.ravel()[np.arange(R) * H1 + first] = values[:R]
    scores.ravel()[np.concatenate(flat) if flat else np.zeros(0, dtype=np.intp)] = values[
        R : len(values) - len(standing)
    ]
    # After its arrival a rollout stands: the same score to the horizon.
    tail = np.arange(H1)[None, :] > (first + arrival)[standing, None]
    tail_values = values[len(values) - len(standing) :]
    scores[standing] = np.where(tail, tail_values[:, None], scores[standing])
    return scores


class _Rollouts:
    """The aided rollouts of one replan as they advanced: the start's arrival flags and, per step,
    ``(step, rows, here, there, arriving)`` of the rollouts moved at that step."""

    def __init__(self, arrived: np.ndarray):
        self.arrived = arrived
        self.steps: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []


def _roll_out(prediction, aided_field, goal_positions, rng, goal_radius, free_space) -> _Rollouts:
    """Advance the rollout from every sample k and step i (row k*(H+1)+i) to its goal.

    A rollout from step i is needed for H - i steps only (the horizon ends there) and a rollout
    that has arrived stands: only the others are advanced, in row order, each step drawing
    from ``rng`` for them alone.
    """
    S, H1 = prediction.positions.shape[:2]
    goal_names = [prediction.goals[g] for g in prediction.goal_index]
    field_goal = np.repeat(np.array([aided_field.goals.index(g) for g in goal_names]), H1)  # per (k, i)
    target = np.repeat(np.array([goal_positions[g] for g in goal_names], dtype=float), H1, axis=0)
    start = prediction.positions.reshape(S * H1, 2)
    offset = start - target
    arrived = np.sqrt(np.einsum("ij,ij->i", offset, offset)) < goal_radius
    rollouts = _Rollouts(arrived)
    need = H1 - 1 - np.tile(np.arange(H1), S)  # the steps each rollout is needed for
    rows = np.flatnonzero(~arrived & (need >= 1))
    here, target = start[rows], target[rows]
    corners = aided_field.corner_rows(field_goal[rows])
    if free_space is not None:
        bound = free_space.lower_bound(start)
        bound[::H1] = free_space.start_bound(prediction.positions[:, 0])
        required = free_space.required_clearance(bound)
        bound, required = bound[rows], required[rows]
    for step in range(1, H1):
        if not len(rows):
            break
        mean, variance = aided_field.interpolate(corners, here)
        std = np.sqrt(variance)
        if free_space is None:
            move = mean + std * rng.standard_normal(mean.shape)
        else:
            move, _, bound = free_space.advance(here, bound, required, gaussian_steps(mean, std, rng))
        there = here + move
        offset = there - target
        arriving = _row_norm(offset) < goal_radius
        rollouts.steps.append((step, rows, here, there, arriving))
        keep = ~arriving & (need[rows] > step)
        if np.count_nonzero(keep) < len(keep):
            keep = keep.nonzero()[0]
            rows, there, corners, target = (
                rows[keep],
                _gather_rows(there, keep),
                corners[:, keep],
                _gather_rows(target, keep),
            )
            if free_space is not None:
                bound, required = bound[keep], required[keep]
        here = there
    return rollouts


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
    rollouts = _roll_out(prediction, aided_field, goal_positions, rng, goal_radius, free_space)
    positions = np.repeat(prediction.positions.reshape(S * H1, 1, 2), H1, axis=1)
    last = np.zeros((S * H1, H1), dtype=np.intp)  # the step whose position each entry repeats
    arrival = np.where(rollouts.arrived, 0, H1)
    for step, rows, _, there, arriving in rollouts.steps:
        positions[rows, step] = there
        last[rows, step] = step
        arrival[rows[arriving]] = step
    np.maximum.accumulate(last, axis=1, out=last)
    positions = positions[np.arange(S * H1)[:, None], last]
    standing = np.arange(H1)[None, :] >= arrival[:, None]
    return positions, standing
