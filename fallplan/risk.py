"""Risk metrics of a cost Z given as weighted samples (numpy only).

``alpha`` is the tail fraction, as in the paper's formula (Majumdar and Pavone): CVaR_alpha is
the mean of the worst alpha-fraction of the distribution, so alpha = 1 gives the mean and
alpha -> 0 the worst case. (The authors' code wrote 0.7 for the worst 30 %; here that is 0.3.)
Weighted samples are exact: the sample at the VaR is split between the tail and the rest.

Every function takes samples ``z`` with the samples along the last axis (leading axes are
computed independently) and optional weights ``w`` of that last axis (default uniform; they
are normalised).
"""

from __future__ import annotations

import numpy as np

from fallplan.errors import ConfigError

DEFAULT_ALPHA = 0.3


def _prepare(z, w):
    z = np.asarray(z, dtype=float)
    if z.ndim == 0 or z.shape[-1] == 0:
        raise ConfigError("risk: need at least one sample")
    if not np.all(np.isfinite(z)):
        raise ConfigError("risk: samples must be finite (got NaN or inf)")
    n = z.shape[-1]
    if w is None:
        return z, np.full(n, 1.0 / n)
    w = np.asarray(w, dtype=float)
    if w.shape != (n,):
        raise ConfigError(f"risk: weights must have shape ({n},), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ConfigError("risk: weights must be finite and >= 0")
    total = w.sum()
    if not total > 0:
        raise ConfigError("risk: weights must not all be 0")
    return z, w / total


def _check_alpha(alpha) -> float:
    if not 0 < alpha <= 1:
        raise ConfigError(f"risk: alpha is the tail fraction and must be in (0, 1], got {alpha!r}")
    return float(alpha)


def expected(z, w=None):
    """E[Z]."""
    z, w = _prepare(z, w)
    return z @ w


def worst_case(z, w=None):
    """max Z over the samples with positive weight."""
    z, w = _prepare(z, w)
    return np.max(np.where(w > 0, z, -np.inf), axis=-1)


def _sorted_descending(z, w):
    order = np.argsort(-z, axis=-1)  # ties may come in any order: equal values give the same sums
    return np.take_along_axis(z, order, -1), w[order]


def value_at_risk(z, alpha=DEFAULT_ALPHA, w=None):
    """VaR_alpha = min { c : P[Z > c] <= alpha }."""
    z, w = _prepare(z, w)
    alpha = _check_alpha(alpha)
    z_desc, w_desc = _sorted_descending(z, w)
    # P[Z > z_(k)] <= alpha holds down to the first sample whose cumulative weight exceeds alpha
    # (for alpha = 1, down to the smallest sample).
    exceeded = np.cumsum(w_desc, axis=-1) > alpha + 1e-12
    k = np.where(exceeded.any(axis=-1), np.argmax(exceeded, axis=-1), z.shape[-1] - 1)
    return np.take_along_axis(z_desc, k[..., None], -1)[..., 0]


def cvar(z, alpha=DEFAULT_ALPHA, w=None):
    """CVaR_alpha: the mean of the worst alpha-fraction (the atom at the VaR split exactly)."""
    z, w = _prepare(z, w)
    alpha = _check_alpha(alpha)
    z_desc, w_desc = _sorted_descending(z, w)
    cumulative = np.cumsum(w_desc, axis=-1)
    before = cumulative - w_desc
    taken = np.clip(alpha - before, 0.0, w_desc)  # weight of each sample inside the tail
    return np.sum(taken * z_desc, axis=-1) / alpha


def mean_cvar(z, alpha=DEFAULT_ALPHA, beta=10.0, w=None):
    """E[Z] + beta * CVaR_alpha[Z], the paper's combined metric."""
    if beta < 0:
        raise ConfigError(f"risk: beta must be >= 0, got {beta!r}")
    return expected(z, w) + beta * cvar(z, alpha, w)


def entropic(z, theta=1.0, w=None):
    """Entropic risk (1/theta) log E[exp(theta Z)], theta > 0 (computed without overflow)."""
    if not theta > 0:
        raise ConfigError(f"risk: theta must be > 0, got {theta!r}")
    z, w = _prepare(z, w)
    top = np.max(z, axis=-1, keepdims=True)
    with np.errstate(divide="ignore"):
        log_terms = np.log(w) + theta * (z - top)
    return top[..., 0] + np.log(np.sum(np.exp(log_terms), axis=-1)) / theta
