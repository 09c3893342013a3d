"""Risk metrics: against direct references, and their properties (hypothesis)."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fallplan import risk
from fallplan.errors import ConfigError

values = st.lists(st.floats(-100, 100, allow_nan=False, width=32), min_size=1, max_size=30)


@st.composite
def weighted(draw):
    z = np.array(draw(values), dtype=float)
    w = np.array(draw(st.lists(st.floats(0.01, 10), min_size=len(z), max_size=len(z))))
    return z, w / w.sum()


alphas = st.floats(0.01, 1.0)


def rockafellar_uryasev(z, w, alpha):
    """min_c { c + E[(z - c)+] / alpha }; the minimum is attained at a sample value."""
    return min(c + np.sum(w * np.maximum(z - c, 0)) / alpha for c in z)


def test_uniform_cvar_is_the_mean_of_the_worst_fraction():
    z = np.arange(10.0)
    assert risk.cvar(z, 0.3) == pytest.approx(np.mean([7, 8, 9]))
    assert risk.cvar(z, 1.0) == pytest.approx(z.mean())
    assert risk.cvar(z, 0.05) == pytest.approx(9.0)
    assert risk.cvar(z, 0.25) == pytest.approx((9 + 8 + 0.5 * 7) / 2.5)  # the atom at the VaR split
    assert risk.value_at_risk(z, 0.3) == 6.0  # P[Z > 6] = 0.3
    assert risk.value_at_risk(z, 0.25) == 7.0
    assert risk.expected(z) == pytest.approx(4.5) and risk.worst_case(z) == 9.0
    assert risk.mean_cvar(z, 0.3, 10.0) == pytest.approx(4.5 + 10 * 8.0)


def test_weighted_against_a_direct_reference():
    rng = np.random.default_rng(0)
    for _ in range(50):
        z, w = rng.normal(size=12), rng.uniform(0.1, 1, size=12)
        w /= w.sum()
        alpha = rng.uniform(0.05, 1)
        assert risk.cvar(z, alpha, w) == pytest.approx(rockafellar_uryasev(z, w, alpha), abs=1e-9)
        theta = rng.uniform(0.1, 3)
        assert risk.entropic(z, theta, w) == pytest.approx(np.log(np.sum(w * np.exp(theta * z))) / theta)


def test_leading_axes_are_independent():
    rng = np.random.default_rng(1)
    z = rng.normal(size=(4, 7, 9))
    w = rng.uniform(0.1, 1, size=9)
    batched = risk.cvar(z, 0.3, w)
    assert batched.shape == (4, 7)
    assert batched[2, 5] == pytest.approx(risk.cvar(z[2, 5], 0.3, w))


@settings(max_examples=200, deadline=None)
@given(weighted(), alphas)
def test_cvar_between_mean_and_max_and_equal_to_rockafellar_uryasev(sample, alpha):
    z, w = sample
    value = risk.cvar(z, alpha, w)
    assert risk.expected(z, w) - 1e-9 <= value <= risk.worst_case(z, w) + 1e-9
    assert value == pytest.approx(rockafellar_uryasev(z, w, alpha), rel=1e-9, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(weighted(), alphas, alphas)
def test_cvar_is_monotone_in_alpha(sample, a, b):
    z, w = sample
    low, high = sorted((a, b))
    assert risk.cvar(z, low, w) >= risk.cvar(z, high, w) - 1e-9


@settings(max_examples=200, deadline=None)
@given(weighted(), alphas, st.floats(-50, 50), st.floats(0.01, 20))
def test_translation_and_scale_equivariance(sample, alpha, shift, scale):
    z, w = sample
    assert risk.cvar(z + shift, alpha, w) == pytest.approx(risk.cvar(z, alpha, w) + shift, abs=1e-7)
    assert risk.cvar(scale * z, alpha, w) == pytest.approx(scale * risk.cvar(z, alpha, w), rel=1e-9, abs=1e-7)


@settings(max_examples=200, deadline=None)
@given(weighted(), alphas, st.integers(0, 29), st.floats(0.1, 0.9))
def test_duplicating_a_sample_with_split_weight_changes_nothing(sample, alpha, index, share):
    z, w = sample
    assume(index < len(z))
    z2 = np.append(z, z[index])
    w2 = np.append(w, w[index] * share)
    w2[index] *= 1 - share
    assert risk.cvar(z2, alpha, w2) == pytest.approx(risk.cvar(z, alpha, w), rel=1e-9, abs=1e-9)
    assert risk.value_at_risk(z2, alpha, w2) == pytest.approx(risk.value_at_risk(z, alpha, w))


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: risk.cvar([1, 2], 0.0), "alpha"),
        (lambda: risk.cvar([1, 2], 1.5), "alpha"),
        (lambda: risk.cvar([1, 2], 0.3, [1, -1]), ">= 0"),
        (lambda: risk.cvar([1, np.nan], 0.3), "finite"),
        (lambda: risk.expected([]), "at least one"),
        (lambda: risk.cvar([1, 2], 0.3, [0, 0]), "all be 0"),
        (lambda: risk.entropic([1, 2], 0.0), "theta"),
    ],
)
def test_bad_input(call, words):
    with pytest.raises(ConfigError, match=words):
        call()
