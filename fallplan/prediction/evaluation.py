"""Prediction quality on held-out trajectories, beside a constant-velocity baseline.

For every test trajectory and observed fraction f of its walking part: top-1 intent accuracy,
ADE/FDE of the most likely goal's mean rollout and of the best of the sampled futures, and the
negative log-likelihood of the true next step under the goal mixture. The constant-velocity
baseline extrapolates the last observed step (its intent guess is the goal best aligned with it;
its step noise is fitted on the training split).

Calibration: the sampled futures at a lead time, summarised as a Gaussian per goal (the goal's
samples' mean and covariance, weighted by the goal's probability; the goal's samples that have
arrived by then, those that pause and those still walking make one each, see :func:`goal_mixture`),
give a predictive density p.
Its q-region is the highest-density region of mass q; the true position lies in it when
p(true) exceeds the (1 - q) quantile of p over draws from the mixture. The columns give, for the
next step and for the position ``LEAD_STEPS`` ahead (2 s at dt = 0.5 s), the share of true
positions inside the 50 % and 90 % regions (a calibrated model has 0.5 and 0.9) and the NLL of
the true position, each beside the constant-velocity baseline (an isotropic Gaussian around the
extrapolated position whose variance at each lead is fitted on the training walks). Every goal's
Gaussian is the motion model's density of a position: the samples' covariance times
``CachedField.position_scale`` (times the patient's distance from the goal to the power
``CachedField.position_scale_exponent``, :func:`spread_scale`) plus ``CachedField.position_floor``
(m^2 per axis; for the samples that have finished their walk, ``CachedField.position_floor_finished``
plus ``CachedField.position_floor_finished_slope`` per metre of the patient's distance from their
goal, :func:`finished_variance`, instead of their spread), and a Student t with
``CachedField.position_dof`` degrees of freedom rather than a Gaussian (the patients' deviations are
heavy-tailed), all learned on held-out walks (the validation split and the cross-fitted folds of the
other training walks) by :func:`calibrate_position_density` (1, 1e-4 m^2 and a Gaussian for an
uncalibrated model).
``arrived_2s`` is the share of the windows whose walk has ended ``LEAD_STEPS`` ahead and
``arrived_2s_predicted`` the predicted probability of it (the weight of the samples that have
finished by then): where the two differ, the mixture puts the wrong weight on its finished
components, and the coverage near the goal is off whatever their spread.
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln, logsumexp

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
    "coverage50_next",
    "coverage50_next_cv",
    "coverage90_next",
    "coverage90_next_cv",
    "coverage50_2s",
    "coverage50_2s_cv",
    "coverage90_2s",
    "coverage90_2s_cv",
    "nll_2s",
    "nll_2s_cv",
    "arrived_2s",
    "arrived_2s_predicted",
)
#: The lead of the "2 s" columns, in steps of dt = 0.5 s.
LEAD_STEPS = 4
#: Variance (m^2) added to every per-goal sample covariance: 1 cm, so that samples that stand
#: still at a goal do not make a degenerate density.
COVARIANCE_FLOOR_M2 = 1e-4
_MIXTURE_DRAWS = 2000


def constant_velocity_noise(trajectories, lead: int = 1) -> float:
    """Per-axis variance (m^2) of the constant-velocity prediction ``lead`` steps ahead on training walks.

    The prediction from walking point t is x_t + lead (x_t - x_{t-1}); the truth is the
    trajectory's position ``lead`` steps later (standing at the goal once the walk has ended).
    """
    errors = []
    for trajectory in trajectories:
        walking = np.flatnonzero(trajectory.activity == WALKING)
        if len(walking) < 3:
            continue
        t = walking[1:-1]
        velocity = trajectory.xy[t] - trajectory.xy[t - 1]
        future = trajectory.xy[np.minimum(t + lead, len(trajectory) - 1)]
        errors.append(future - trajectory.xy[t] - lead * velocity)
    return float(np.mean(np.concatenate(errors) ** 2)) if errors else 0.01 * lead**2


def goal_mixture(
    positions: np.ndarray,
    goal_index: np.ndarray,
    weights: np.ndarray,
    floor: float = COVARIANCE_FLOOR_M2,
    scale: float = 1.0,
    state: np.ndarray | None = None,
    variance_finished: np.ndarray | None = None,
):
    """A Gaussian per goal from samples (S, 2): (weights (G,), means (G, 2), covariances (G, 2, 2)).

    Each covariance is the samples' times ``scale`` (one value, or one per goal index:
    :func:`spread_scale`), with ``floor`` (m^2) added to its diagonal.
    With ``state`` (S,; :func:`walk_state`), the samples still walking, those that pause on the
    way and those that stand where they have arrived make one Gaussian each per goal (weighted by
    their share): a few samples still on their way do not spread the density of the many that
    stand at the goal over the whole approach. ``floor`` may then be one value per ``WALK_STATES``.
    ``variance_finished`` (m^2, one value per goal index; :func:`finished_variance`), given with
    ``state``, is the covariance of the finished samples' components instead (times the identity,
    about their mean): where the patient stops is not where the samples stopped.
    """
    weights_, means, covariances, states, goals = _components(positions, goal_index, weights, state)
    floors = np.broadcast_to(np.asarray(floor, dtype=float), (len(WALK_STATES),))[states]
    scales = np.asarray(scale, dtype=float)
    scales = scales[goals] if scales.ndim else np.full(len(goals), float(scales))
    covariances = scales[:, None, None] * covariances + floors[:, None, None] * np.eye(2)
    if variance_finished is not None and state is not None:
        done = states == WALK_STATES.index("finished")
        covariances[done] = np.asarray(variance_finished, dtype=float)[goals[done], None, None] * np.eye(2)
    return weights_, means, covariances


def finished_variance(distance, floor_finished: float, slope: float) -> np.ndarray:
    """Variance (m^2 per axis) of where the patient stops about the mean of a goal's finished samples,
    the patient ``distance`` (m) from that goal now: ``floor_finished + slope * distance``.

    A finished sample stands where it first came within the arrival radius of its goal's position;
    the patient stops where its walk reaches the radius of its own goal, drawn within the goal
    jitter, and the sampled paths into the goal do not know that draw. How far the two lie apart
    is therefore no spread of the samples; it shrinks as the patient nears the goal, whose path
    then tells where it stops (paper5's held-out walks: 1.8 cm at the goal, 3.6 cm 0.2 m from it,
    5.3 cm 0.5 m from it, by maximum likelihood in :func:`fit_position_density`).
    """
    return floor_finished + slope * np.asarray(distance, dtype=float)


#: Nearer to its goal than this (m, about a step), the patient's distance scales the samples' spread as at it.
POSITION_SCALE_MIN_DISTANCE_M = 0.25


def spread_scale(distance, scale: float, exponent: float) -> np.ndarray:
    """The factor of the samples' covariance (one per goal) with the patient ``distance`` (m) from each goal:
    ``scale * max(distance, POSITION_SCALE_MIN_DISTANCE_M) ** exponent``.

    The samples 2 s ahead spread about as much as the patients do, but not equally along the walk:
    far from the goal the patients spread wider than the samples (the routes they take differ more
    than the step noise draws), near it narrower (they steer into the goal, the samples' noise does
    not). One scale was the compromise: on paper9's held-out walks with paper10's models, the
    patients still walking at 10-50 % of their walk fell inside the 50 % region 0.48 of the time,
    those at 60-90 % 0.66. The exponent is learned with the scale (:func:`fit_position_density`).
    """
    distance = np.maximum(np.asarray(distance, dtype=float), POSITION_SCALE_MIN_DISTANCE_M)
    return scale * distance**exponent


def _components(positions, goal_index, weights, state=None):
    """(weights (G,), means (G, 2), the samples' covariances (G, 2, 2), state (G,), goal index (G,)) of
    :func:`goal_mixture`'s components (state 0 without ``state``)."""
    groups = goal_index if state is None else len(WALK_STATES) * np.asarray(goal_index) + np.asarray(state)
    mixture_weights, means, covariances = [], [], []
    unique = np.unique(groups)
    for g in unique:
        rows = groups == g
        w = weights[rows] / weights[rows].sum()
        mean = w @ positions[rows]
        centred = positions[rows] - mean
        mixture_weights.append(weights[rows].sum())
        means.append(mean)
        covariances.append((w[:, None] * centred).T @ centred * (len(w) / max(len(w) - 1, 1)))
    mixture_weights = np.array(mixture_weights)
    states = np.zeros(len(unique), dtype=int) if state is None else unique % len(WALK_STATES)
    goals = unique if state is None else unique // len(WALK_STATES)
    return mixture_weights / mixture_weights.sum(), np.array(means), np.array(covariances), states, goals


#: What a sample does at a step, for :func:`goal_mixture`: walks, stands on the way (it walks
#: again later within the horizon: a pause, or the start), or stands where its walk has ended.
WALK_STATES = ("walking", "standing on the way", "finished")


def walk_state(prediction, lead: int) -> np.ndarray:
    """Each sample's index (S,) into ``WALK_STATES`` at step ``lead``.

    A sample that walks no more after ``lead`` has finished, also when ``lead`` is its arrival point
    (the end of its last step, a walking point of the timeline): it stands there from then on, as
    the patient whose walk ends by then stands where it ended.
    """
    standing = prediction.activities[:, lead] != WALKING
    walks_later = np.any(prediction.activities[:, lead + 1 :] == WALKING, axis=1)
    return np.where(walks_later, np.where(standing, 1, 0), 2)


def mixture_log_pdf(points: np.ndarray, mixture) -> np.ndarray:
    """log p at points (P, 2) of a mixture (weights, means, covariances[, dof]).

    Without ``dof`` (or with ``dof`` infinite) the components are Gaussians; otherwise each is a
    Student t with ``dof`` degrees of freedom and that scale matrix (heavier tails, narrower core).
    """
    weights, means, covariances = mixture[:3]
    dof = float(mixture[3]) if len(mixture) > 3 else np.inf
    inverse = np.linalg.inv(covariances)
    _, log_det = np.linalg.slogdet(covariances)
    centred = points[:, None, :] - means[None]
    mahalanobis = np.einsum("pgi,gij,pgj->pg", centred, inverse, centred)
    if np.isinf(dof):
        log_kernel = -0.5 * mahalanobis - np.log(2 * np.pi)
    else:
        log_kernel = gammaln(0.5 * dof + 1) - gammaln(0.5 * dof) - np.log(dof * np.pi)
        log_kernel = log_kernel - 0.5 * (dof + 2) * np.log1p(mahalanobis / dof)
    return logsumexp(np.log(weights) + log_kernel - 0.5 * log_det, axis=1)


def mixture_region_levels(mixture, rng: np.random.Generator, masses=(0.5, 0.9)) -> np.ndarray:
    """log p thresholds of the highest-density regions of the given masses (Monte Carlo)."""
    weights, means, covariances = mixture[:3]
    dof = float(mixture[3]) if len(mixture) > 3 else np.inf
    component = rng.choice(len(weights), size=_MIXTURE_DRAWS, p=weights)
    factors = np.linalg.cholesky(covariances)
    normal = rng.standard_normal((_MIXTURE_DRAWS, 2))
    if not np.isinf(dof):  # a Student t: a Gaussian over the square root of a chi-square / dof
        normal /= np.sqrt(rng.chisquare(dof, _MIXTURE_DRAWS) / dof)[:, None]
    draws = means[component] + np.einsum("pij,pj->pi", factors[component], normal)
    return np.quantile(mixture_log_pdf(draws, mixture), 1 - np.asarray(masses))


def _isotropic_scores(residual: np.ndarray, variance: float) -> tuple[float, float, float]:
    """(in the 50 % region, in the 90 % region, NLL) of an isotropic 2-D Gaussian residual."""
    r2 = float(residual @ residual) / variance
    nll = 0.5 * r2 + np.log(2 * np.pi * variance)
    return float(r2 <= -2 * np.log(0.5)), float(r2 <= -2 * np.log(0.1)), float(nll)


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
    cv_variance_lead: float | None = None,
    activities=None,
    goal_jitter: float = 0.0,
) -> list[dict]:
    """One row per observed fraction (see ``COLUMNS``), averaged over the trajectories.

    ``cv_variance`` and ``cv_variance_lead`` are the constant-velocity baseline's per-axis
    variances one and ``LEAD_STEPS`` steps ahead (:func:`constant_velocity_noise` on the models'
    training walks; the second defaults to ``LEAD_STEPS**3`` times the first, the growth of an
    integrated random walk in acceleration). ``free_space`` (a :class:`FreeSpace` or Room) is the
    room rule of the sampled futures, ``activities`` (an :class:`ActivityTimeline`) their
    turning and sitting down at sitting goals, ``goal_jitter`` where around a goal they finish.
    """
    if cv_variance_lead is None:
        cv_variance_lead = LEAD_STEPS**3 * cv_variance
    sampler = TrajectorySampler(
        field,
        goal_positions,
        samples_per_goal,
        horizon,
        goal_radius=goal_radius,
        free_space=free_space,
        activities=activities,
        goal_jitter=goal_jitter,
    )
    rng = np.random.default_rng(seed)
    goal_xy = np.array([goal_positions[g] for g in field.goals], dtype=float)
    per_fraction = {f: [] for f in FRACTIONS}
    for trajectory in trajectories:
        walking = np.flatnonzero(trajectory.activity == WALKING)
        walk = trajectory.xy[walking]
        if len(walk) < 4 or trajectory.goal not in field.goals:
            continue
        priors = {g: p for g, p in goal_sets[trajectory.start].items() if g in field.goals}
        estimator = IntentEstimator(priors, forgetting, obs_cov)
        for fraction, n_obs in _observed_fractions(field, estimator, walk, FRACTIONS):
            scores, prediction = _score_one(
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
            velocity_step = walk[n_obs] - walk[n_obs - 1]
            cv_variances = (cv_variance, cv_variance_lead)
            scores |= _calibration_one(
                prediction,
                trajectory.xy,
                walking[n_obs],
                walking[-1],
                velocity_step,
                cv_variances,
                rng,
                _density_of(field),
                goal_xy,
            )
            per_fraction[fraction].append(scores)
    rows = []
    for fraction in FRACTIONS:
        scores = per_fraction[fraction]
        row = {"fraction": fraction, "trajectories": len(scores)}
        for column in COLUMNS[2:]:
            row[column] = float(np.mean([s[column] for s in scores])) if scores else float("nan")
        rows.append(row)
    return rows


def _observed_fractions(field, estimator, walk: np.ndarray, fractions):
    """Yield (fraction, observed points) along ``walk`` (its walking points), the intent updated
    with every observed step first."""
    observed = 0
    for fraction in fractions:
        n_obs = max(1, int(round(fraction * (len(walk) - 1))))
        while observed < n_obs:
            estimator.update_from_field(field, walk[observed], walk[observed + 1])
            observed += 1
        yield fraction, n_obs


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
    prediction = sampler.sample(
        current, probabilities, seed=rng, heading=_heading_of(velocity_step), previous_xy=previous
    )
    samples = prediction.positions[:, 1 : steps + 1]
    sample_errors = np.linalg.norm(samples - future[None], axis=2)
    cv_path = current + velocity_step * np.arange(1, steps + 1)[:, None]

    next_step = (walk[n_obs + 1] - current) if n_obs + 1 < len(walk) else np.zeros(2)
    index = np.array([field.goals.index(g) for g in goals])
    mean, variance = field.lookup(index, np.repeat(current[None], len(goals), axis=0))
    log_mixture = logsumexp(np.log(estimator.probabilities) + _gaussian_log_pdf(next_step[None] - mean, variance))
    cv_log = _gaussian_log_pdf(next_step - velocity_step, np.full(2, cv_variance))
    scores = {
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
    return scores, prediction


def _heading_of(step) -> float | None:
    return float(np.arctan2(step[1], step[0])) if np.linalg.norm(step) > 1e-3 else None


def _density_of(field) -> tuple[np.ndarray, float, float, tuple[float, float] | None, float]:
    """(floor per ``WALK_STATES``, scale, degrees of freedom, (floor_finished, slope) of
    :func:`finished_variance` or None, the scale's exponent of :func:`spread_scale`) of the field's
    density of a position (None: a field from before the slope, whose finished components are their
    samples' spread plus ``floor_finished``; exponent 0: one scale, as in fields from before it)."""
    floor = float(getattr(field, "position_floor", COVARIANCE_FLOOR_M2))
    finished = float(getattr(field, "position_floor_finished", floor))
    slope = getattr(field, "position_floor_finished_slope", None)
    return (
        np.array([floor, floor, finished]),
        float(getattr(field, "position_scale", 1.0)),
        float(getattr(field, "position_dof", np.inf)),
        None if slope is None else (finished, float(slope)),
        float(getattr(field, "position_scale_exponent", 0.0)),
    )


def _calibration_one(
    prediction,
    xy,
    index,
    walk_end,
    velocity_step,
    cv_variances,
    rng,
    density=(COVARIANCE_FLOOR_M2, 1.0, np.inf, None, 0.0),
    goal_xy=None,
):
    """Coverage of the 50 % and 90 % regions and NLL, next step and LEAD_STEPS ahead, model and baseline,
    and whether the walk has ended by LEAD_STEPS (``walk_end``: the index of its last walking point in
    ``xy``) beside the predicted probability of it (the weight of the finished samples, :func:`walk_state`).

    ``density`` is the (floor, or floor per ``WALK_STATES``, scale) of :func:`goal_mixture`, the
    components' degrees of freedom, the (floor_finished, slope) of :func:`finished_variance` (or
    None) and the scale's exponent of :func:`spread_scale` (0: one scale), at the patient's
    distances from ``goal_xy`` (the positions of ``prediction.goals``).
    """
    floor, scale, dof, at_goal, exponent = density
    finished = WALK_STATES.index("finished")
    distance = None if goal_xy is None else np.linalg.norm(goal_xy - xy[index], axis=1)
    variance = None if at_goal is None else finished_variance(distance, *at_goal)
    if exponent and distance is not None:
        scale = spread_scale(distance, scale, exponent)
    scores = {}
    for lead, name, cv_variance in ((1, "next", cv_variances[0]), (LEAD_STEPS, "2s", cv_variances[1])):
        truth = xy[min(index + lead, len(xy) - 1)]
        lead_in_prediction = min(lead, prediction.horizon)
        state = walk_state(prediction, lead_in_prediction)
        mixture = goal_mixture(
            prediction.positions[:, lead_in_prediction],
            prediction.goal_index,
            prediction.weights,
            floor,
            scale,
            state,
            variance,
        ) + (dof,)
        log_p = mixture_log_pdf(truth[None], mixture)[0]
        level50, level90 = mixture_region_levels(mixture, rng)
        cv50, cv90, cv_nll = _isotropic_scores(truth - xy[index] - lead * velocity_step, cv_variance)
        scores[f"coverage50_{name}"] = float(log_p >= level50)
        scores[f"coverage90_{name}"] = float(log_p >= level90)
        scores[f"coverage50_{name}_cv"], scores[f"coverage90_{name}_cv"] = cv50, cv90
        if name == "2s":
            scores["nll_2s"], scores["nll_2s_cv"] = float(-log_p), cv_nll
            scores["arrived_2s"] = float(index + lead >= walk_end)
            scores["arrived_2s_predicted"] = float(np.sum(prediction.weights[state == finished]))
    return scores


#: Fractions of a walk at which :func:`calibrate_position_density` predicts (all the evaluation's).
CALIBRATION_FRACTIONS = FRACTIONS
#: Bounds of the learned density: the scale of the samples' covariance, the floor (m^2), and the
#: components' degrees of freedom (the upper bound is a Gaussian to three decimals of its 90 % region).
POSITION_SCALE_BOUNDS = (0.25, 25.0)
POSITION_FLOOR_BOUNDS_M2 = (COVARIANCE_FLOOR_M2, 1.0)
POSITION_DOF_BOUNDS = (2.1, 1000.0)
#: Bounds of the growth of the finished components' variance with the distance from the goal (m^2 per m).
POSITION_FLOOR_SLOPE_BOUNDS_M2 = (1e-6, 1.0)
#: Bounds of the exponent of the scale's growth with the distance from the goal (:func:`spread_scale`).
POSITION_SCALE_EXPONENT_BOUNDS = (-3.0, 3.0)


def calibrate_position_density(
    folds,
    goal_sets: dict,
    goal_positions: dict,
    free_space=None,
    activities=None,
    goal_jitter: float = 0.0,
    samples_per_goal: int = 20,
    seed: int = 0,
    horizon: int = 20,
) -> tuple[float, float, float, float, float, float] | None:
    """The (scale, floor, dof, floor_finished, floor_finished_slope, scale_exponent) of the density of
    the position 2 s ahead that fits held-out walks best.

    ``folds`` are (field, walks) pairs: the walks (goal -> list of Trajectory) of each are held out
    of its field's motion model (the model's validation walks, and the cross-fitted folds of the rest of
    its training walks, :func:`fallplan.prediction.training.cross_fitted_folds`). They are predicted
    as :func:`evaluate` does, at ``CALIBRATION_FRACTIONS`` of each, with the intent estimated from
    the observed steps. Each goal's Gaussian is the samples' covariance times ``scale`` plus
    ``floor`` (m^2 per axis): the scale is how much wider the patients' positions spread than the
    samples do, the floor what the samples cannot represent (a patient standing where the samples
    have arrived), and each component is a Student t with ``dof`` degrees of freedom (patients'
    deviations from the samples are heavy-tailed: most are small, a few large; a large ``dof`` is
    a Gaussian). All three maximise the mean log-likelihood of the held-out positions (a proper
    score: no coverage target is tuned), within ``POSITION_SCALE_BOUNDS``,
    ``POSITION_FLOOR_BOUNDS_M2`` and ``POSITION_DOF_BOUNDS``. The floor of the components of
    finished samples (:func:`walk_state`) is learned on its own (``floor_finished``): the samples
    that have arrived stand where they stopped, about their goal's position, while the patients stop
    scattered about it by the generator's goal jitter (a walk's goal is drawn within it), which the
    samples' spread does not carry; the samples still walking spread over their own uncertainty.
    One floor for both was the compromise of the two: too wide on the way (where the walks were
    over-covered) and too narrow at the goal. The finished components are not the finished samples'
    spread at all but isotropic, with the variance :func:`finished_variance` (``floor_finished`` at
    the goal, growing by ``floor_finished_slope`` per metre of the patient's distance from it, within
    ``POSITION_FLOOR_SLOPE_BOUNDS_M2``), and the scale of the other components' spread grows with that
    distance to the power ``scale_exponent`` (:func:`spread_scale`, within
    ``POSITION_SCALE_EXPONENT_BOUNDS``): with one floor on top of the samples' spread, the patients
    near the goal stood well inside the finished components (their 50 % region held 0.65-0.73 of
    them at 90 % of the walk, validation and test) and those still far outside them (0.3-0.45 at
    30-60 %, of the few that arrive within 2 s from there). The samples run ``horizon`` steps,
    as :func:`evaluate`'s do, so that a pause is told from an arrival (:func:`walk_state`) alike.
    The fit needs walks: with paper9's validation split alone (56 walks, 371 windows) its variance
    factor moved from 0.66 to 1.0 and the fresh walks' 90 % coverage by up to 0.09 at one fraction
    between resamplings of those walks; ``folds`` with the cross-fitted rest give it five times as
    many. Returns (scale, floor, dof, floor_finished, floor_finished_slope, scale_exponent), or
    None with fewer than 20 predicted positions.
    """
    cases = []
    for (field, walks_by_goal), fold_seed in zip(folds, np.random.SeedSequence(seed).spawn(len(folds))):
        cases += _held_out_cases(
            field,
            walks_by_goal,
            goal_sets,
            goal_positions,
            free_space,
            activities,
            goal_jitter,
            samples_per_goal,
            np.random.default_rng(fold_seed),
            max(horizon, LEAD_STEPS),
        )
    return fit_position_density(cases) if len(cases) >= 20 else None


def fit_position_density(cases) -> tuple[float, float, float, float, float, float]:
    """The maximum-likelihood (scale, floor, dof, floor_finished, floor_finished_slope, scale_exponent)
    of :func:`calibrate_position_density`.

    ``cases`` are (positions (S, 2), goal index (S,), weights (S,), state (S,; :func:`walk_state`),
    true position (2,)[, the patient's distance from each goal (G,)]) of predicted positions and the
    truth; without the distances the patient stands at every goal (the slope and the exponent are
    then not learned).
    """
    from scipy.optimize import minimize

    summaries = []
    for case in cases:
        positions, goal_index, weights, state, truth = case[:5]
        weights_, means, covariances, states, goals = _components(positions, goal_index, weights, state)
        distance = np.asarray(case[5], dtype=float)[goals] if len(case) > 5 else np.zeros(len(goals))
        # without the distances, 1 m from every goal for the spread's scale: its exponent has no effect
        away = distance if len(case) > 5 else np.ones(len(goals))
        done = states == WALK_STATES.index("finished")
        summaries.append((weights_, means, covariances, done, distance, away, truth))

    def negative_log_likelihood(x):
        scale, floor, dof, floor_finished, slope = np.exp(x[:5])
        total = 0.0
        for weights, means, covariances, done, distance, away, truth in summaries:
            spread = np.where(done, 0.0, spread_scale(away, scale, x[5]))[:, None, None] * covariances
            variance = np.where(done, finished_variance(distance, floor_finished, slope), floor)
            mixture = (weights, means, spread + variance[:, None, None] * np.eye(2), dof)
            total -= mixture_log_pdf(truth[None], mixture)[0]
        return total / len(summaries)

    limits = (
        POSITION_SCALE_BOUNDS,
        POSITION_FLOOR_BOUNDS_M2,
        POSITION_DOF_BOUNDS,
        POSITION_FLOOR_BOUNDS_M2,
        POSITION_FLOOR_SLOPE_BOUNDS_M2,
    )
    start = np.append(np.log([1.0, 1e-3, 10.0, 1e-3, 1e-3]), 0.0)
    bounds = [tuple(np.log(b)) for b in limits] + [POSITION_SCALE_EXPONENT_BOUNDS]
    result = minimize(negative_log_likelihood, start, method="L-BFGS-B", bounds=bounds)
    return (*(float(v) for v in np.exp(result.x[:5])), float(result.x[5]))


def _held_out_cases(
    field,
    walks_by_goal,
    goal_sets,
    goal_positions,
    free_space,
    activities,
    goal_jitter,
    samples_per_goal,
    rng,
    horizon,
):
    """(positions 2 s ahead (S, 2), goal index, weights, state, true position, the patient's distance from
    each goal of the field) at the calibration fractions."""
    sampler = TrajectorySampler(
        field,
        goal_positions,
        samples_per_goal,
        horizon,
        free_space=free_space,
        activities=activities,
        goal_jitter=goal_jitter,
    )
    goal_xy = np.array([goal_positions[g] for g in field.goals], dtype=float)
    cases = []
    for goal, walks in walks_by_goal.items():
        for trajectory in walks:
            walking = np.flatnonzero(trajectory.activity == WALKING)
            walk = trajectory.xy[walking]
            if len(walk) < 4 or goal not in field.goals or trajectory.start not in goal_sets:
                continue
            priors = {g: p for g, p in goal_sets[trajectory.start].items() if g in field.goals}
            estimator = IntentEstimator(priors)
            for _, n_obs in _observed_fractions(field, estimator, walk, CALIBRATION_FRACTIONS):
                prediction = sampler.sample(walk[n_obs], estimator.as_dict(), seed=rng, previous_xy=walk[n_obs - 1])
                truth = trajectory.xy[min(walking[n_obs] + LEAD_STEPS, len(trajectory.xy) - 1)]
                state = walk_state(prediction, LEAD_STEPS)
                distance = np.linalg.norm(goal_xy - walk[n_obs], axis=1)
                positions = prediction.positions[:, LEAD_STEPS]
                cases.append((positions, prediction.goal_index, prediction.weights, state, truth, distance))
    return cases
