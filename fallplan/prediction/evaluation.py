"""Prediction quality on held-out trajectories, beside a constant-velocity baseline.

For every test trajectory and observed fraction f of its walking part: top-1 intent accuracy,
ADE/FDE of the most likely goal's mean rollout and of the best of the sampled futures, and the
negative log-likelihood of the true next step under the goal mixture. The constant-velocity
baseline extrapolates the last observed step (its intent guess is the goal best aligned with it;
its step noise is fitted on the training split).
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from fallplan.fallrisk import WALKING
from fallplan.prediction.field import CachedField
from fallplan.prediction.intent import IntentEstimator
from fallplan.prediction.sampler import TrajectorySampler

FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
COLUMNS = (
    "fraction",
    "trajectories",
    "intent_top1",
    "intent_top1_cv",
    "ade_mean",
    "fde_mean",
    "ade_best_of_k",
    "fde_best_of_k",
    "ade_cv",
    "fde_cv",
    "nll_next_step",
    "nll_next_step_cv",
)


def constant_velocity_noise(trajectories) -> float:
    """Per-axis variance (m^2) of the constant-velocity step prediction on training walks."""
    errors = []
    for trajectory in trajectories:
        walk = trajectory.xy[trajectory.activity == WALKING]
        steps = np.diff(walk, axis=0)
        if len(steps) > 1:
            errors.append(steps[1:] - steps[:-1])
    return float(np.mean(np.concatenate(errors) ** 2)) if errors else 0.01


def _gaussian_log_pdf(residual, variance):
    return -0.5 * np.sum(residual**2 / variance + np.log(2 * np.pi * variance), axis=-1)


def _mean_rollout(field: CachedField, goal_index: int, start, steps: int, goal_xy, goal_radius: float):
    path = [np.asarray(start, float)]
    for _ in range(steps):
        if np.linalg.norm(path[-1] - goal_xy) < goal_radius:
            path.append(path[-1])
            continue
        mean, _ = field.lookup(goal_index, path[-1][None])
        path.append(path[-1] + mean[0])
    return np.array(path[1:])


def evaluate(
    field: CachedField,
    trajectories,
    goal_sets: dict,
    goal_positions: dict,
    cv_variance: float,
    horizon: int = 20,
    samples_per_goal: int = 20,
    forgetting: float = 0.1,
    obs_cov: float = 0.01,
    goal_radius: float = 0.2,
    seed: int = 0,
    free_space=None,
) -> list[dict]:
    """One row per observed fraction (see ``COLUMNS``), averaged over the trajectories.

    ``free_space`` (a :class:`FreeSpace` or Room) is the room rule of the sampled futures.
    """
    sampler = TrajectorySampler(
        field, goal_positions, samples_per_goal, horizon, goal_radius=goal_radius, free_space=free_space
    )
    rng = np.random.default_rng(seed)
    per_fraction = {f: [] for f in FRACTIONS}
    for trajectory in trajectories:
        walk = trajectory.xy[trajectory.activity == WALKING]
        if len(walk) < 4 or trajectory.goal not in field.goals:
            continue
        priors = {g: p for g, p in goal_sets[trajectory.start].items() if g in field.goals}
        estimator = IntentEstimator(priors, forgetting, obs_cov)
        observed_until = 0
        for fraction in FRACTIONS:
            n_obs = max(1, int(round(fraction * (len(walk) - 1))))
            while observed_until < n_obs:
                estimator.update_from_field(field, walk[observed_until], walk[observed_until + 1])
                observed_until += 1
            per_fraction[fraction].append(
                _score_one(
                    field,
                    sampler,
                    estimator,
                    walk,
                    n_obs,
                    trajectory.goal,
                    goal_positions,
                    cv_variance,
                    horizon,
                    obs_cov,
                    goal_radius,
                    rng,
                )
            )
    rows = []
    for fraction in FRACTIONS:
        scores = per_fraction[fraction]
        row = {"fraction": fraction, "trajectories": len(scores)}
        for column in COLUMNS[2:]:
            row[column] = float(np.mean([s[column] for s in scores])) if scores else float("nan")
        rows.append(row)
    return rows


def _score_one(
    field, sampler, estimator, walk, n_obs, true_goal, goal_positions, cv_variance, horizon, obs_cov, goal_radius, rng
):
    probabilities = estimator.as_dict()
    current, previous = walk[n_obs], walk[n_obs - 1]
    velocity_step = current - previous
    goals = estimator.goals
    best_goal = goals[int(np.argmax(estimator.probabilities))]
    directions = {g: goal_positions[g] - current for g in goals}
    cosine = {
        g: np.dot(d, velocity_step) / (np.linalg.norm(d) * np.linalg.norm(velocity_step) + 1e-12)
        for g, d in directions.items()
    }
    cv_goal = max(cosine, key=cosine.get)

    future = walk[n_obs + 1 : n_obs + 1 + horizon]
    if len(future) == 0:
        future = walk[-1:]
    steps = len(future)
    mean_path = _mean_rollout(
        field, field.goals.index(best_goal), current, steps, goal_positions[best_goal], goal_radius
    )
    prediction = sampler.sample(current, probabilities, seed=rng)
    samples = prediction.positions[:, 1 : steps + 1]
    sample_errors = np.linalg.norm(samples - future[None], axis=2)
    cv_path = current + velocity_step * np.arange(1, steps + 1)[:, None]

    next_step = (walk[n_obs + 1] - current) if n_obs + 1 < len(walk) else np.zeros(2)
    index = np.array([field.goals.index(g) for g in goals])
    mean, variance = field.lookup(index, np.repeat(current[None], len(goals), axis=0))
    log_mixture = logsumexp(np.log(estimator.probabilities) + _gaussian_log_pdf(next_step[None] - mean, variance))
    cv_log = _gaussian_log_pdf(next_step - velocity_step, np.full(2, cv_variance))
    return {
        "intent_top1": float(best_goal == true_goal),
        "intent_top1_cv": float(cv_goal == true_goal),
        "ade_mean": float(np.mean(np.linalg.norm(mean_path - future, axis=1))),
        "fde_mean": float(np.linalg.norm(mean_path[-1] - future[-1])),
        "ade_best_of_k": float(sample_errors.mean(axis=1).min()),
        "fde_best_of_k": float(sample_errors[:, -1].min()),
        "ade_cv": float(np.mean(np.linalg.norm(cv_path - future, axis=1))),
        "fde_cv": float(np.linalg.norm(cv_path[-1] - future[-1])),
        "nll_next_step": float(-log_mixture),
        "nll_next_step_cv": float(-cv_log),
    }
