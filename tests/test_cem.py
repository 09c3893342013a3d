"""The cross-entropy method: convergence, budgets, infeasible regions, and the right basin."""

import numpy as np
import pytest

from fallplan.errors import ConfigError
from fallplan.planning.cem import (
    PAPER,
    ROBUST,
    CEMConfig,
    CrossEntropyMethod,
    gaussian_kl,
)

LOWER, UPPER = np.zeros(3), np.array([10.0, 10.0, 10.0])
WIDE, NARROW = np.array([3.0, 3.0, 3.0]), np.array([7.5, 7.0, 6.0])


def bimodal(X):
    """A wide shallow basin and a narrow, deeper one (the right one) in a 10 m x 10 m x 10 s box."""
    wide = np.exp(-np.sum((X - WIDE) ** 2, axis=1) / (2 * 2.0**2))
    narrow = 1.3 * np.exp(-np.sum((X - NARROW) ** 2, axis=1) / (2 * 1.0**2))
    return -wide - narrow


def right_basin_rate(config, seeds):
    hits = 0
    for seed in seeds:
        result = CrossEntropyMethod(LOWER, UPPER, config).minimize(bimodal, seed=seed)
        hits += np.linalg.norm(result.x - NARROW) < 1.0
        assert result.evaluations <= (config.max_evaluations or np.inf)
    return hits / len(seeds)


def test_robust_cem_finds_the_right_basin():
    seeds = range(60)
    robust = right_basin_rate(ROBUST, seeds)
    paper = right_basin_rate(PAPER, seeds)
    assert robust >= 0.95
    assert paper < robust  # the paper's plain CEM often settles in the wide basin


def test_quadratic_converges_and_is_deterministic():
    target = np.array([2.0, 7.0, 4.0])

    def objective(X):
        return np.sum((X - target) ** 2, axis=1)

    a = CrossEntropyMethod(LOWER, UPPER, PAPER).minimize(objective, seed=3)
    b = CrossEntropyMethod(LOWER, UPPER, PAPER).minimize(objective, seed=3)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.linalg.norm(a.x - target) < 0.2
    assert a.history and a.history[-1][3] < PAPER.kl_stop  # stopped by the KL test


def test_infeasible_points_and_bounds():
    def objective(X):
        values = np.sum((X - 9.5) ** 2, axis=1)
        return np.where(X[:, 0] < 5.0, np.inf, values)  # half of the box is infeasible

    result = CrossEntropyMethod(LOWER, UPPER, ROBUST).minimize(objective, seed=0)
    assert np.isfinite(result.value) and result.x[0] >= 5.0
    assert np.all(result.x >= LOWER) and np.all(result.x <= UPPER)


def test_kl_of_equal_gaussians_is_zero():
    cov = np.diag([1.0, 2.0, 3.0])
    assert gaussian_kl(np.ones(3), cov, np.ones(3), cov) == pytest.approx(0.0, abs=1e-12)


def test_bad_settings():
    with pytest.raises(ConfigError):
        CEMConfig(population=1)
    with pytest.raises(ConfigError):
        CEMConfig(elite_fraction=0.0)
    with pytest.raises(ConfigError, match="lower < upper"):
        CrossEntropyMethod([0, 0], [1, 0])
