"""The sampling's fast paths give their plain forms' results bit for bit."""

import numpy as np
from scipy.special import logsumexp

from fallplan.prediction.free_space import _gather_rows, _row_norm, gaussian_steps
from fallplan.prediction.intent import _log_sum_exp
from fallplan.prediction.sampler import _held_for, _hold_last
from fallplan.trajectory import wrap_angle


def _same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_log_sum_exp_is_scipys():
    rng = np.random.default_rng(0)
    for n in (1, 2, 5, 9):
        for k in range(400):
            values = rng.normal(0.0, 10.0 ** rng.uniform(-3, 3), size=n)
            if k % 4 == 0:
                values[rng.integers(n)] = values.max()  # ties at the top
            if k % 5 == 0:
                values = np.round(values)
            assert _same_bits(_log_sum_exp(values), logsumexp(values))
    for special in ([0.0, -np.inf], [np.inf, 1.0], [np.nan, 1.0], [-np.inf, -np.inf]):
        with np.errstate(invalid="ignore"):
            assert _same_bits(_log_sum_exp(np.array(special)), logsumexp(np.array(special)))


def test_wrap_angle_is_the_remainder_formula():
    rng = np.random.default_rng(1)
    edges = [np.pi, -np.pi, 0.0, -0.0, np.nextafter(np.pi, 0), np.nextafter(-np.pi, 0), 5e-324, 3 * np.pi, np.nan]
    for scale in (1.0, 2.0, 1e-9, 30.0):
        angles = rng.uniform(-np.pi, np.pi, size=(40, 21)) * scale
        angles.ravel()[: len(edges)] = edges
        for a in (angles, angles[:3, :5], (angles * 10).round()):
            with np.errstate(invalid="ignore"):
                assert _same_bits(wrap_angle(a), -((-a + np.pi) % (2 * np.pi) - np.pi))


def test_held_for_counts_consecutive_refusals():
    rng = np.random.default_rng(2)
    for steps in (1, 2, 3, 5, 30):
        refused = rng.random((20, 50)) < 0.6
        waiting, expected = np.zeros(50, dtype=int), np.zeros(50, dtype=bool)
        for row in refused:
            waiting = (waiting + 1) * row
            expected |= waiting >= steps
        np.testing.assert_array_equal(_held_for(refused, steps), expected)


def test_hold_last_and_row_gathers_are_their_plain_forms():
    rng = np.random.default_rng(3)
    values, valid, initial = rng.normal(size=(30, 12)), rng.random((30, 12)) < 0.4, rng.normal(size=30)
    held = np.empty_like(values)
    for s in range(30):
        last = initial[s]
        for h in range(12):
            last = values[s, h] if valid[s, h] else last
            held[s, h] = last
    assert _same_bits(np.ascontiguousarray(_hold_last(values, valid, initial)), held)
    rows = rng.normal(size=(50, 2))
    index = rng.integers(0, 50, size=17)
    for array in (rows, np.ascontiguousarray(rng.normal(size=(50, 4))[:, 1:3]), rng.normal(size=(50, 4))[:, :2]):
        assert _same_bits(_gather_rows(array, index), array[index])
    assert _same_bits(_row_norm(rows), np.sqrt(np.einsum("ij,ij->i", rows, rows)))
    # the proposals: all rows at once, then `count` further draws of some rows, as plain N(mean, std^2) draws
    mean, std = rng.normal(size=(50, 4))[:, :2], rng.uniform(0.1, 1.0, size=(50, 2))
    propose = gaussian_steps(mean, std, np.random.default_rng(4))
    first, again = propose(), propose(index, 3)
    draws = np.random.default_rng(4)
    assert _same_bits(first, mean + std * draws.standard_normal((50, 2)))
    plain = mean[index.repeat(3)] + std[index.repeat(3)] * draws.standard_normal((51, 2))
    assert _same_bits(again, plain.reshape(17, 3, 2))
