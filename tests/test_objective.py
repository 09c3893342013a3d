"""The intervention objective on small hand-made predictions, against a loop reference."""

from dataclasses import replace

import numpy as np
import pytest

from fallplan import risk
from fallplan.errors import ConfigError
from fallplan.planning.handoff_rule import HandoffRule
from fallplan.planning.objective import (
    HandoffScores,
    ObjectiveConfig,
    evaluate_candidates,
    handoff_steps,
    no_intervention_cost,
)

H = 6
#: Hand-made predictions in an empty plane: no room, so no wall test.
OPEN = HandoffRule(line_of_sight=False)
TIMES = 0.5 * np.arange(H + 1)


def two_futures():
    """Likely sample A (0.8) walks east with moderate scores; rare sample B (0.2) walks north into one spike."""
    east = np.column_stack([1.0 + 0.3 * np.arange(H + 1), np.full(H + 1, 1.0)])
    north = np.column_stack([np.full(H + 1, 1.0), 1.0 + 0.3 * np.arange(H + 1)])
    positions = np.stack([east, north])
    unaided = np.array([[1.2] * (H + 1), [1.0, 1.0, 1.0, 1.0, 20.0, 1.0, 1.0]])
    aided = np.repeat((0.5 * unaided)[:, None, :], H + 1, axis=1)
    return HandoffScores(positions, TIMES, np.array([0.8, 0.2]), unaided, aided)


def loop_reference(scores, candidate, config):
    S = len(scores.weights)
    costs = scores.unaided.copy()
    for k in range(S):
        for i in range(H + 1):
            if (
                scores.times[i] >= candidate[2] - 1e-9
                and np.linalg.norm(scores.positions[k, i] - candidate[:2]) <= config.reach_m
            ):
                costs[k, i:] = scores.aided[k, i, i:]
                break
    per_step = [risk.mean_cvar(costs[:, j], config.alpha, config.beta, scores.weights) for j in range(H + 1)]
    return sum(per_step)


def test_handoff_is_the_first_reachable_step_after_the_time():
    scores = two_futures()
    candidates = np.array([[1.9, 1.0, 0.5], [1.9, 1.0, 2.0], [1.0, 2.2, 0.5], [5.0, 5.0, 0.5]])
    steps = handoff_steps(scores, candidates, HandoffRule(reach_m=0.2, body_radius_m=0.0, line_of_sight=False))
    assert steps[0].tolist() == [3, H + 1]
    assert steps[1].tolist() == [H + 1, H + 1]  # at 2 s sample A is already past the point
    assert steps[2].tolist() == [H + 1, 4]
    assert steps[3].tolist() == [H + 1, H + 1]


def test_matches_the_loop_reference():
    scores = two_futures()
    config = ObjectiveConfig(
        metric="mean_cvar", alpha=0.3, beta=10.0, handoff=HandoffRule(reach_m=0.35, line_of_sight=False)
    )
    rng = np.random.default_rng(0)
    candidates = np.column_stack([rng.uniform(0.8, 3.2, 40), rng.uniform(0.8, 3.2, 40), rng.uniform(0.5, 3.0, 40)])
    values = evaluate_candidates(scores, candidates, config)
    for candidate, value in zip(candidates, values):
        assert value == pytest.approx(loop_reference(scores, candidate, config))


def test_risk_metrics_choose_different_interventions():
    """Expected cost helps the likely sample; CVaR and mean + CVaR the rare one with the spike."""
    scores = two_futures()
    on_a, on_b = [1.3, 1.0, 0.5], [1.0, 1.3, 0.5]
    choices = {}
    for metric in ("expected", "cvar", "mean_cvar"):
        values = evaluate_candidates(
            scores,
            np.array([on_a, on_b]),
            ObjectiveConfig(metric=metric, handoff=HandoffRule(reach_m=0.1, body_radius_m=0.0, line_of_sight=False)),
        )
        choices[metric] = "A" if values[0] < values[1] else "B"
    assert choices == {"expected": "A", "cvar": "B", "mean_cvar": "B"}


def test_infeasible_and_early_candidates_cost_infinity():
    scores = two_futures()
    config = ObjectiveConfig(handoff=OPEN)
    values = evaluate_candidates(
        scores,
        np.array([[1.3, 1.0, 0.2], [1.3, 1.0, 1.0], [1.3, 1.0, 1.0]]),
        config,
        feasible=np.array([True, True, False]),
        robot_cost=np.array([1.0, 2.0, 3.0]),
    )
    assert np.isinf(values[0]) and np.isfinite(values[1]) and np.isinf(values[2])


def test_no_handoff_equals_no_intervention():
    scores = two_futures()
    config = ObjectiveConfig(per_step=False, metric="cvar", handoff=OPEN)
    far = evaluate_candidates(scores, np.array([[9.0, 9.0, 1.0]]), config)[0]
    assert far == pytest.approx(no_intervention_cost(scores, config))


def test_bad_input():
    with pytest.raises(ConfigError, match="alpha"):
        ObjectiveConfig(alpha=1.5)
    with pytest.raises(ConfigError, match="metric"):
        ObjectiveConfig(metric="median")
    good = two_futures()
    with pytest.raises(ConfigError, match="finite"):
        HandoffScores(good.positions, good.times, good.weights, np.full_like(good.unaided, np.nan), good.aided)
    with pytest.raises(ConfigError, match="empty"):
        HandoffScores(np.zeros((0, H + 1, 2)), TIMES, np.zeros(0), np.zeros((0, H + 1)), np.zeros((0, H + 1, H + 1)))


@pytest.mark.parametrize("metric", ["expected", "cvar", "mean_cvar", "worst_case"])
@pytest.mark.parametrize("per_step", [True, False])
def test_fast_objective_equals_the_direct_computation_on_random_predictions(metric, per_step):
    """Ranks, integer keys and prefix sums give exactly the metric of the explicit cost tensor."""
    rng = np.random.default_rng(11)
    S, H1 = 30, 9
    positions = np.cumsum(rng.normal(0, 0.3, (S, H1, 2)), axis=1)
    unaided = rng.gamma(2.0, 2.0, (S, H1)).round(1)  # rounded: ties happen
    aided = 0.8 * unaided[:, None, :] + rng.normal(0, 0.3, (S, H1, H1))
    weights = rng.dirichlet(np.full(S, 0.7))
    scores = HandoffScores(positions, 0.5 * np.arange(H1), weights, unaided, aided)
    config = ObjectiveConfig(metric=metric, per_step=per_step, handoff=OPEN)
    candidates = np.column_stack([rng.normal(0, 1.0, (60, 2)), rng.uniform(0.5, 4.0, 60)])
    candidates = rng.permutation(np.vstack([candidates, candidates[rng.integers(0, 60, 20)]]))  # repeats
    handoff = handoff_steps(scores, candidates, config.handoff)
    rows = aided[np.arange(S)[None], np.minimum(handoff, H1 - 1)]
    costs = np.where(np.arange(H1)[None, None] >= handoff[:, :, None], rows, unaided[None])
    measure = {
        "expected": lambda z: risk.expected(z, weights),
        "cvar": lambda z: risk.cvar(z, 0.3, weights),
        "mean_cvar": lambda z: risk.mean_cvar(z, 0.3, 10.0, weights),
        "worst_case": lambda z: risk.worst_case(z, weights),
    }[metric]
    direct = measure(np.swapaxes(costs, 1, 2)).sum(axis=1) if per_step else measure(costs.sum(axis=2))
    np.testing.assert_allclose(evaluate_candidates(scores, candidates, config), direct, rtol=1e-12, atol=1e-9)


def test_grouped_handoff_search_equals_the_per_candidate_one(room2, monkeypatch):
    """Gathered populations in room2 (walls, furniture, line of sight): grouping candidates changes no step."""
    from fallplan.planning import objective
    from fallplan.planning.handoff_rule import line_of_sight_for

    sight = line_of_sight_for(room2)
    rule = HandoffRule()
    rng = np.random.default_rng(3)
    lower, upper = room2.bounds
    S, H1 = 12, 9
    times = 0.5 * np.arange(H1)
    grouped, surely, blocked = 0, 0, 0
    for _ in range(40):
        start = rng.uniform(lower, upper, (S, 1, 2))
        positions = start + np.cumsum(rng.normal(0, 0.15, (S, H1, 2)), axis=1)
        scores = HandoffScores(positions, times, np.ones(S), np.ones((S, H1)), np.ones((S, H1, H1)))
        centre = positions[rng.integers(S), rng.integers(H1)] + rng.normal(0, 0.3, 2)
        spread = 10.0 ** rng.uniform(-4, -0.5)
        candidates = np.column_stack([centre + rng.normal(0, spread, (50, 2)), rng.normal(2.0, 10 * spread, 50)])
        fast = handoff_steps(scores, candidates, rule, sight)
        possible, group = objective._possible_steps(scores, candidates[:, :2], candidates[:, 2], rule.reach_m)
        grouped += len(possible) < len(candidates)
        at_handle = sight.clearance_at(candidates[:, :2])
        steps, disc = np.argmax(possible, axis=2), objective._disc(candidates[:, :2])
        sure = objective._surely_in_sight(scores, steps, group, disc, scores.clearances(sight), at_handle)
        surely += int(sure.sum())
        with monkeypatch.context() as patch:
            patch.setattr(objective, "GROUP_KEY_BITS", -1)
            patch.setattr(objective, "SIGHT_GROUP_SPREAD_M", -1.0)
            slow = handoff_steps(scores, candidates, rule, sight)
            blocked += int(np.sum(slow != handoff_steps(scores, candidates, replace(rule, line_of_sight=False))))
        np.testing.assert_array_equal(fast, slow)
    assert grouped > 10 and surely > 100 and blocked > 10  # the cases exercise groups, sure sight and walls


@pytest.mark.parametrize("memo_rows", [1024, 5])
def test_remembered_tails_equal_the_tails_of_a_fresh_replan(memo_rows, monkeypatch):
    """A replan's tails are remembered across CEM's populations: each batch costs bit for bit what it costs alone."""
    from fallplan.planning import objective

    monkeypatch.setattr(objective, "TAIL_MEMO_ROWS", memo_rows)
    rng = np.random.default_rng(5)
    S, H1 = 25, 9
    positions = np.cumsum(rng.normal(0, 0.3, (S, H1, 2)), axis=1)
    arrays = (0.5 * np.arange(H1), rng.dirichlet(np.ones(S)), rng.gamma(2.0, 2.0, (S, H1)))
    aided = 0.8 * arrays[2][:, None, :] + rng.normal(0, 0.3, (S, H1, H1))
    shared = HandoffScores(positions, *arrays, aided)
    config = ObjectiveConfig(handoff=OPEN)
    centre, spread = np.zeros(3), np.array([1.5, 1.5, 1.5])
    for _ in range(8):  # a population that gathers, as CEM's does
        candidates = centre + spread * rng.normal(size=(40, 3))
        candidates[:, 2] = np.abs(candidates[:, 2]) + 0.5
        remembered = evaluate_candidates(shared, candidates, config)
        fresh = evaluate_candidates(HandoffScores(positions, *arrays, aided), candidates, config)
        np.testing.assert_array_equal(remembered, fresh)
        centre, spread = candidates[np.argmin(remembered)], 0.4 * spread
    assert len(shared.__dict__["_tails"]) > (5 if memo_rows > 5 else 0)
