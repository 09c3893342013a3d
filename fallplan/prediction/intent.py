"""Intent inference with a forgetting factor (paper Eq. 10), in log space.

p(g | zeta_1:t+1)  proportional to  p(zeta_t+1 | zeta_t, g) * p(g | zeta_1:t)^(1 - lambda)
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from fallplan.errors import ConfigError


def _log_sum_exp(values: np.ndarray) -> float:
    """``scipy.special.logsumexp`` of a 1-D array, bit for bit, at a tenth of its cost on a few goals.

    The same steps as scipy's: the largest terms are taken out of the sum and added back by
    ``log1p`` (any other order rounds differently); non-finite input goes to scipy itself.
    """
    top = values.max()
    if not np.isfinite(top) or not np.isfinite(values).all():
        return logsumexp(values)
    at_top = values == top
    count = np.float64(np.count_nonzero(at_top))
    rest = np.sum(np.exp(np.where(at_top, -np.inf, values) - top))
    if rest != 0:
        rest = rest / count
    return np.log1p(rest) + np.log(count) + top


class IntentEstimator:
    """Posterior over goals from observed steps.

    Parameters
    ----------
    priors : dict goal -> prior probability (normalised here)
    forgetting : float in [0, 1), the paper's lambda (0.1)
    obs_cov : float, variance (m^2) added to the GP's step variance per axis (0.01)
    """

    def __init__(self, priors: dict, forgetting: float = 0.1, obs_cov: float = 0.01):
        values = np.array(list(priors.values()), dtype=float)
        if len(values) == 0 or np.any(~np.isfinite(values)) or np.any(values <= 0):
            raise ConfigError(f"intent priors must be positive and finite, got {priors}")
        if not 0 <= forgetting < 1:
            raise ConfigError(f"forgetting must be in [0, 1), got {forgetting}")
        if not obs_cov > 0:
            raise ConfigError(f"obs_cov must be > 0, got {obs_cov}")
        self.goals = list(priors)
        self.forgetting = forgetting
        self.obs_cov = obs_cov
        self.log_prior = np.log(values / values.sum())
        self.reset()

    def reset(self) -> None:
        self.log_posterior = self.log_prior.copy()

    @property
    def probabilities(self) -> np.ndarray:
        return np.exp(self.log_posterior - _log_sum_exp(self.log_posterior))

    def update(self, previous_xy, current_xy, step_mean: np.ndarray, step_variance: np.ndarray) -> np.ndarray:
        """One observed step; ``step_mean`` and ``step_variance`` are (G, 2) per goal at previous_xy."""
        previous_xy, current_xy = np.asarray(previous_xy, float), np.asarray(current_xy, float)
        if not (np.all(np.isfinite(previous_xy)) and np.all(np.isfinite(current_xy))):
            raise ConfigError(f"observation must be finite, got {previous_xy.tolist()} -> {current_xy.tolist()}")
        variance = np.asarray(step_variance) + self.obs_cov
        residual = (current_xy - previous_xy)[None] - np.asarray(step_mean)
        log_likelihood = -0.5 * np.sum(residual**2 / variance + np.log(2 * np.pi * variance), axis=1)
        log_posterior = log_likelihood + (1 - self.forgetting) * self.log_posterior
        self.log_posterior = log_posterior - _log_sum_exp(log_posterior)
        return self.probabilities

    def update_from_field(self, field, previous_xy, current_xy) -> np.ndarray:
        """One observed step, with each goal's step distribution looked up in a CachedField."""
        missing = [g for g in self.goals if g not in field.goals]
        if missing:
            raise ConfigError(f"intent: the motion model has no goals {missing}")
        index = np.array([field.goals.index(g) for g in self.goals])
        previous = np.repeat(np.asarray(previous_xy, float).reshape(1, 2), len(index), axis=0)
        mean, variance = field.lookup(index, previous)
        return self.update(previous_xy, current_xy, mean, variance)

    def as_dict(self) -> dict:
        return dict(zip(self.goals, self.probabilities.tolist()))
