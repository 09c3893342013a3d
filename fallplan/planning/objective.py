"""The intervention objective (paper Eq. 1 and 14, in cost form), vectorised over candidates.

J(x_I, y_I, t_I) = sum_t R({c_k,t}_k, w) + rho * c_M        (per-step metric, the default)
J(x_I, y_I, t_I) = R({sum_t c_k,t}_k, w) + rho * c_M        (per-sample totals, an option)

On each predicted sample k the hand-off step is the first step i at which the hand-off rule
(:mod:`fallplan.planning.handoff_rule`: t_i >= t_I, ||zeta_k,i - (x_I, y_I)|| <= reach, no wall or
furniture in between) lets the patient take the walker; the sample's fall scores before it are unaided, from it on
they come from the aided continuation that starts at zeta_k,i (computed once per replan for
every sample and step, :class:`HandoffScores`). A sample the walker never reaches stays unaided.
Candidates in furniture or off the floor, earlier than ``min_time`` or that the robot cannot
reach in time cost +inf.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from fallplan import risk
from fallplan.errors import ConfigError
from fallplan.planning.handoff_rule import HandoffRule, LineOfSight, unobstructed

METRICS = ("expected", "cvar", "mean_cvar", "worst_case")
#: A point this much (m) plus the candidates' spread inside or outside the reach is decided for all of them.
SURE_MARGIN_M = 1e-6
#: Above this share of undecided points the distances are computed for every point.
UNDECIDED_SHARE = 0.5
#: Candidates are grouped by their undecided points' distance tests when there are at most this many.
GROUP_KEY_BITS = 48
#: The wall test is first tried for the whole population at once when its candidates are this close (m).
SIGHT_GROUP_SPREAD_M = 0.05


@dataclass(frozen=True)
class HandoffScores:
    """Fall scores of one replan's prediction, unaided and for every possible hand-off.

    positions : (S, H+1, 2) predicted positions; times : (H+1,) s; weights : (S,)
    unaided : (S, H+1) scores without the walker
    aided : (S, H+1, H+1) aided[k, i, j] = score at step j when sample k takes the walker at
        step i (only j >= i is used)
    goal_index : (S,) optional, the goal of each sample (the deterministic planner needs it)
    """

    positions: np.ndarray
    times: np.ndarray
    weights: np.ndarray
    unaided: np.ndarray
    aided: np.ndarray
    goal_index: np.ndarray | None = None

    def __post_init__(self):
        S, H1 = self.unaided.shape
        if self.positions.shape != (S, H1, 2) or self.aided.shape != (S, H1, H1) or self.weights.shape != (S,):
            raise ConfigError("objective: positions, unaided and aided scores and weights disagree in shape")
        if S == 0:
            raise ConfigError("objective: the prediction is empty")
        if not (np.all(np.isfinite(self.weights)) and np.all(self.weights >= 0) and self.weights.sum() > 0):
            raise ConfigError("objective: sample weights must be finite, >= 0 and not all zero")
        if self.goal_index is not None and np.shape(self.goal_index) != (S,):
            raise ConfigError("objective: goal_index must have one entry per sample")
        if not (
            np.all(np.isfinite(self.unaided))
            and np.all(np.isfinite(self.aided))
            and np.all(np.isfinite(self.positions))
        ):
            raise ConfigError("objective: the prediction's scores and positions must be finite")

    def clearances(self, sight) -> np.ndarray:
        """(S, H+1) :meth:`LineOfSight.clearance_at` of the predicted positions, computed once per grid."""
        cache = self.__dict__.setdefault("_clearances", {})
        if id(sight) not in cache:
            cache[id(sight)] = (sight, sight.clearance_at(self.positions))
        return cache[id(sight)][1]

    @cached_property
    def flat_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions as (S (H+1), 2) and their squared norms, for the hand-off distance test."""
        points = self.positions.reshape(-1, 2)
        return points, np.sum(points**2, axis=1)

    @cached_property
    def prefix_sums(self) -> tuple[np.ndarray, np.ndarray]:
        """unaided_before[k, i] = sum_{j<i} unaided[k, j] and aided_from[k, i] = sum_{j>=i} aided[k, i, j], (S, H+2).

        Index H+1 means "never handed off": all unaided, nothing aided.
        """
        S, H1 = self.unaided.shape
        unaided_before = np.concatenate([np.zeros((S, 1)), np.cumsum(self.unaided, axis=1)], axis=1)
        upper = np.triu(np.ones((H1, H1), dtype=bool))
        aided_from = np.concatenate([np.sum(np.where(upper[None], self.aided, 0.0), axis=2), np.zeros((S, 1))], axis=1)
        return unaided_before, aided_from

    @cached_property
    def totals(self) -> np.ndarray:
        """totals[k, i] = unaided_before[k, i] + aided_from[k, i]: sample k's sum when handed off at step i."""
        unaided_before, aided_from = self.prefix_sums
        return unaided_before + aided_from

    @cached_property
    def total_rows(self) -> np.ndarray:
        """(S,) where each sample's row starts in the flattened :attr:`totals`."""
        return np.arange(self.unaided.shape[0]) * (self.unaided.shape[1] + 1)

    @cached_property
    def ranks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every score a sample can have at each step j (unaided, or aided from a hand-off i <= j), ranked.

        Returns unaided ranks (S, H+1), aided ranks (S, H+1, H+1) and, per step, the scores in
        rank order (H+1, S (H+2)); computed once per replan, so that a candidate's per-step tail
        needs an integer sort only.
        """
        S, H1 = self.unaided.shape
        unaided_rank = np.zeros((S, H1), dtype=np.int32)
        aided_rank = np.zeros((S, H1, H1), dtype=np.int32)
        table = np.full((H1, S * (H1 + 1)), np.inf)
        for j in range(H1):
            values = np.concatenate([self.unaided[:, j], self.aided[:, : j + 1, j].ravel()])
            order = np.argsort(values, kind="stable")
            rank = np.empty(len(values), dtype=np.int32)
            rank[order] = np.arange(len(values))
            table[j, : len(values)] = values[order]
            unaided_rank[:, j] = rank[:S]
            aided_rank[:, : j + 1, j] = rank[S:].reshape(S, j + 1)
        return unaided_rank, aided_rank, table


@dataclass(frozen=True)
class ObjectiveConfig:
    """The objective's settings; ``handoff`` is the rule the scenario executes too."""

    metric: str = "mean_cvar"
    alpha: float = risk.DEFAULT_ALPHA
    beta: float = 10.0
    rho: float = 0.001
    min_time_s: float = 0.5
    per_step: bool = True
    handoff: HandoffRule = field(default_factory=HandoffRule)

    @property
    def reach_m(self) -> float:
        return self.handoff.reach_m

    def __post_init__(self):
        if self.metric not in METRICS:
            raise ConfigError(f"objective: metric must be one of {', '.join(METRICS)}, got {self.metric!r}")
        if not 0 < self.alpha <= 1:
            raise ConfigError(f"objective: alpha is the tail fraction, in (0, 1]; got {self.alpha!r}")
        if self.beta < 0 or self.rho < 0:
            raise ConfigError(f"objective: beta and rho must be >= 0, got {self.beta!r} and {self.rho!r}")
        if not isinstance(self.handoff, HandoffRule):
            raise ConfigError(f"objective: handoff must be a HandoffRule, got {self.handoff!r}")


def _metric(costs: np.ndarray, weights: np.ndarray, config: ObjectiveConfig) -> np.ndarray:
    """Risk metric over the last axis (samples)."""
    if config.metric == "expected":
        return risk.expected(costs, weights)
    if config.metric == "worst_case":
        return risk.worst_case(costs, weights)
    if config.metric == "cvar":
        return risk.cvar(costs, config.alpha, weights)
    return risk.mean_cvar(costs, config.alpha, config.beta, weights)


def handoff_steps(
    scores: HandoffScores,
    candidates: np.ndarray,
    rule: HandoffRule,
    sight: LineOfSight | None = None,
    placed_from=None,
) -> np.ndarray:
    """(N, S) first step at which each sample can take each candidate's walker; H+1 if never.

    Parameters
    ----------
    candidates : (N, 3) walker positions and intervention times t_I
    rule : the hand-off rule; ``sight`` is the room's grid when ``rule.line_of_sight``
    placed_from : (N,) when each candidate's walker is placed (s), optional -- used when the rule
        does not wait for t_I; default t_I
    """
    H1 = scores.unaided.shape[1]
    candidates = np.asarray(candidates, dtype=float).reshape(-1, 3)
    xy = candidates[:, :2]
    start = candidates[:, 2] if rule.wait_for_t_i or placed_from is None else np.asarray(placed_from, dtype=float)
    # Candidates that agree on every point's distance test and on the first step the time rule
    # allows have the same `possible` steps: each such group is searched once.
    disc = _disc(xy)
    possible, group = _possible_steps(scores, xy, start, rule.reach_m, disc)
    steps = np.argmax(possible, axis=2)  # (G, S) each group's first possible step
    G, S = steps.shape
    found = possible.reshape(G * S, H1)[np.arange(G * S), steps.ravel()].reshape(G, S)
    first, found = steps[group], found[group]
    if rule.line_of_sight:
        # Check walls only at each pair's earliest step within reach; where a wall is in the way,
        # drop that step and look at the next one.
        at_patient = scores.clearances(sight) if sight is not None else None
        at_handle = sight.clearance_at(xy) if sight is not None else None
        pending = found
        if sight is not None:
            pending = found & ~_surely_in_sight(scores, steps, group, disc, at_patient, at_handle)
        n, k = np.divmod(np.flatnonzero(pending), pending.shape[1])  # np.nonzero's pairs, in its order
        rows = None  # the possible steps of the pairs still searching, (pairs, H+1)
        while len(n):
            i = first[n, k]
            ends = None if sight is None else (at_patient[k, i], at_handle[n])
            blocked = ~unobstructed(rule, sight, scores.positions[k, i], xy[n], ends)
            n, k, i = n[blocked], k[blocked], i[blocked]
            rows = possible[group[n], k] if rows is None else rows[blocked]
            # Only the pairs whose step was blocked look further.
            pair = np.arange(len(n))
            rows[pair, i] = False
            first[n, k] = np.argmax(rows, axis=1)
            found[n, k] = rows[pair, first[n, k]]
            searching = found[n, k]
            n, k, rows = n[searching], k[searching], rows[searching]
    return np.where(found, first, H1)


def _disc(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """The population's centre and the largest distance of a candidate from it (a disc holding them all)."""
    centre = xy.mean(axis=0)
    offset = xy - centre
    return centre, float(np.sqrt(np.max(np.einsum("ij,ij->i", offset, offset))))


def _surely_in_sight(scores: HandoffScores, steps, group, disc, at_patient, at_handle) -> np.ndarray:
    """(N, S) pairs whose first possible step (``steps``, (G, S) per group) every candidate sees by the clearance discs.

    :meth:`LineOfSight.clear` accepts a segment at once when its length is at most the patient's
    clearance plus the handle's; a segment from a point within ``spread`` of the population's
    centre (``disc``) is at most that much longer than the one from the centre, so a step that
    passes with this allowance (and a margin for rounding) and the smallest handle clearance
    passes for every candidate.
    """
    centre, spread = disc
    S = steps.shape[1]
    if spread > SIGHT_GROUP_SPREAD_M:
        return np.zeros((len(group), S), dtype=bool)
    sample = np.arange(S)[None, :]
    patient = at_patient[sample, steps]
    offset = scores.positions[sample, steps] - centre
    length = np.sqrt(np.einsum("gsi,gsi->gs", offset, offset))
    sure = (patient > 0) & (length + spread + SURE_MARGIN_M <= patient + max(float(np.min(at_handle)), 0.0))
    return sure[group]


def _possible_steps(scores: HandoffScores, xy: np.ndarray, start: np.ndarray, reach: float, disc=None):
    """(G, S, H+1) steps within reach and not before ``start`` for G groups of candidates, and each candidate's group.

    A step is possible for a candidate when its predicted point is within ``reach`` of the
    candidate and its time is at least the candidate's ``start`` (less 1e-9 s). Candidates that
    give every point the same distance test and whose ``start`` leaves the same first step form
    one group; the distance tests are those of :func:`_within_reach` (``disc``: :func:`_disc` of ``xy``).
    """
    S, H1 = scores.unaided.shape
    points, norms = scores.flat_positions
    times = scores.times
    shared, undecided, bits = _within_reach(xy, points, norms, reach, disc or _disc(xy))
    if shared is None or len(undecided) > GROUP_KEY_BITS or not np.all(np.diff(times) > 0):
        allowed = times[None, :] >= start[:, None] - 1e-9
        if shared is not None:
            bits = _scatter(shared, undecided, bits)
        return bits.reshape(-1, S, H1) & allowed[:, None, :], np.arange(len(xy))
    first_allowed = np.searchsorted(times, start - 1e-9, side="left")  # times[j] >= start - 1e-9 from here
    keys = (first_allowed.astype(np.int64) << len(undecided)) + bits @ (np.int64(1) << np.arange(len(undecided)))
    _, index, inverse = np.unique(keys, return_index=True, return_inverse=True)
    possible = _scatter(shared, undecided, bits[index]).reshape(-1, S, H1)
    possible &= np.arange(H1)[None, None, :] >= first_allowed[index][:, None, None]
    return possible, inverse.reshape(-1)


def _scatter(shared: np.ndarray, undecided: np.ndarray, bits: np.ndarray) -> np.ndarray:
    """(N, P) rows that are ``shared`` except at the ``undecided`` points, which take ``bits`` (N, U)."""
    rows = np.broadcast_to(shared, (len(bits), len(shared))).copy()
    rows[:, undecided] = bits
    return rows


def _within_reach(xy: np.ndarray, points: np.ndarray, norms: np.ndarray, reach: float, disc):
    """Whether each point is within ``reach`` of each candidate, as (shared (P,), undecided (U,), bits (N, U)).

    Squared distances by one matrix product, |p|^2 - 2 p.c + |c|^2 <= r^2, for the points that
    are not decided for all candidates at once: once CEM's samples gather in a small disc, most
    points are farther than the reach from all of them, or nearer than it to all. ``shared`` is
    the test of the decided points, the same for every candidate; ``bits`` that of the
    ``undecided`` ones. When most points are undecided, ``shared`` and ``undecided`` are None and
    ``bits`` is the (N, P) test of every point. ``disc`` is :func:`_disc` of ``xy``; the distances
    from its centre only sort the points, with a margin far above their rounding.
    """
    centre, spread = disc
    spread += SURE_MARGIN_M
    squared = norms - 2.0 * (points @ centre) + centre @ centre  # squared distances from the centre
    near, far = reach - spread, reach + spread
    within = squared <= far * far
    if near > 0:
        within &= squared >= near * near
    undecided = np.flatnonzero(within)
    limit = reach**2 - np.sum(xy**2, axis=1)[:, None]
    if len(undecided) > UNDECIDED_SHARE * len(points):
        return None, None, norms[None] - 2.0 * xy @ points.T <= limit
    return squared < reach * reach, undecided, norms[undecided][None] - 2.0 * xy @ points[undecided].T <= limit


def evaluate_candidates(
    scores: HandoffScores,
    candidates,
    config: ObjectiveConfig,
    feasible=None,
    robot_cost=None,
    sight: LineOfSight | None = None,
    placed_from=None,
    min_time_s: float | None = None,
) -> np.ndarray:
    """J for each candidate (x, y, t) (N, 3); +inf for early or infeasible ones (not evaluated).

    Parameters
    ----------
    feasible : (N,) bool, optional -- the robot can place the walker there in time, on free floor
    robot_cost : (N,) float, optional -- c_M of each candidate
    sight : the room's LineOfSight (needed when the hand-off rule checks walls)
    placed_from : (N,) optional, when each walker is placed (see :func:`handoff_steps`)
    min_time_s : the earliest t_I allowed (default ``config.min_time_s``; a committed
        intervention already under way is evaluated with 0)
    """
    candidates = np.asarray(candidates, dtype=float).reshape(-1, 3)
    ok = candidates[:, 2] >= (config.min_time_s if min_time_s is None else min_time_s)
    if feasible is not None:
        ok &= np.asarray(feasible, dtype=bool)
    total = np.full(len(candidates), np.inf)
    if ok.any():
        placed = None if placed_from is None else np.asarray(placed_from, dtype=float)[ok]
        fall = _fall_term(scores, candidates[ok], config, sight, placed)
        cost = 0.0 if robot_cost is None else config.rho * np.asarray(robot_cost, dtype=float)[ok]
        total[ok] = fall + cost
    return total


def _fall_term(
    scores: HandoffScores, candidates: np.ndarray, config: ObjectiveConfig, sight, placed_from
) -> np.ndarray:
    S, H1 = scores.unaided.shape
    handoff = handoff_steps(scores, candidates, config.handoff, sight, placed_from)  # (N, S)
    weights = scores.weights / scores.weights.sum()
    # Each sample's total over the horizon: unaided up to its hand-off, aided from it.
    totals = scores.totals.ravel()[scores.total_rows + handoff]
    if not config.per_step:
        return _metric(totals, weights, config)
    if config.metric == "expected":
        return totals @ weights
    # Steps before every sample's hand-off are the unaided scores for all candidates alike.
    first = int(handoff.min())
    if config.metric == "worst_case":
        after = np.arange(first, H1)[None, None, :] >= handoff[:, :, None]  # (N, S, J)
        shared = float(risk.worst_case(scores.unaided[:, :first].T, weights).sum()) if first > 0 else 0.0
        rows = scores.aided[:, :, first:][np.arange(S)[None, :], np.minimum(handoff, H1 - 1)]
        costs = np.where(after, rows, scores.unaided[None, :, first:])
        return shared + _metric(np.swapaxes(costs, 1, 2), weights, config).sum(axis=1)
    # A candidate's tail depends on its hand-off steps alone (and on the first step any candidate
    # of the batch hands off at, where the sum is split), and candidates that share them are
    # common (CEM's samples crowd into one basin, and stay there from iteration to iteration):
    # the tail is computed once per distinct row and replan.
    distinct, inverse, keys = _distinct_rows(handoff, H1)
    tail = _row_tails(scores, distinct, keys, first, weights, config.alpha)[inverse]
    return tail if config.metric == "cvar" else totals @ weights + config.beta * tail


#: Tails kept per replan's HandoffScores (a CEM run meets about 200 distinct hand-off rows).
TAIL_MEMO_ROWS = 1024


def _row_tails(scores: HandoffScores, rows: np.ndarray, keys: list, first: int, weights, alpha: float) -> np.ndarray:
    """sum_j CVaR_alpha of each distinct hand-off row (M, S) at every step, split at ``first``; remembered per replan.

    A row's tail is the same number whichever batch it comes in: every operation on it is
    elementwise or reduces that row alone.
    """
    memo = scores.__dict__.setdefault("_tails", {})
    missing = [m for m, key in enumerate(keys) if (alpha, first, key) not in memo]
    if missing:
        H1 = scores.unaided.shape[1]
        if (alpha, first) not in memo:
            before = risk.cvar(scores.unaided[:, :first].T, alpha, weights).sum() if first > 0 else 0.0
            memo[alpha, first] = float(before)
        new = rows[missing]
        after = np.arange(first, H1)[None, None, :] >= new[:, :, None]  # (M, S, J)
        values = memo[alpha, first] + _tail_means(scores, new, after, first, weights, alpha).sum(axis=1)
        if len(memo) + len(missing) > TAIL_MEMO_ROWS:
            return _tails_without_memo(memo, keys, missing, values, alpha, first)
        for m, value in zip(missing, values):
            memo[alpha, first, keys[m]] = value
    return np.array([memo[alpha, first, key] for key in keys])


def _tails_without_memo(memo: dict, keys: list, missing: list, values: np.ndarray, alpha: float, first: int):
    """The tails of :func:`_row_tails` when the memo is full: the new ones are not kept."""
    computed = dict(zip(missing, values))
    return np.array([computed[m] if m in computed else memo[alpha, first, key] for m, key in enumerate(keys)])


def _distinct_rows(rows: np.ndarray, largest: int) -> tuple[np.ndarray, np.ndarray, list]:
    """The distinct rows (M, ...) of steps in 0..largest in order of first appearance, their indices and keys.

    A row's key is its bytes, one per step when the steps fit (a remembered tail's key stays small).
    """
    compact = np.ascontiguousarray(rows.astype(np.uint8) if largest < 256 else rows)
    if len(rows) and np.all(rows == rows[0]):  # the common case once CEM's population has gathered
        return rows[:1], np.zeros(len(rows), dtype=np.intp), [compact[0].tobytes()]
    as_bytes = compact.reshape(len(rows), -1).view(np.dtype((np.void, compact.itemsize * compact.shape[1]))).ravel()
    _, firsts, inverse = np.unique(as_bytes, return_index=True, return_inverse=True)
    order = np.argsort(firsts, kind="stable")  # the distinct rows by their first appearance
    renumber = np.empty(len(order), dtype=np.intp)
    renumber[order] = np.arange(len(order))
    firsts = firsts[order]
    return rows[firsts], renumber[inverse.reshape(-1)], [compact[n].tobytes() for n in firsts]


def _tail_means(scores: HandoffScores, handoff, after, first: int, weights, alpha: float) -> np.ndarray:
    """Weighted CVaR_alpha over the samples of every (candidate, step >= first), exactly as :func:`risk.cvar`.

    Sorts integer keys rank * S + sample (ranks from :attr:`HandoffScores.ranks`) and decodes only
    the top entries that can hold the tail's weight.
    """
    S, H1 = scores.unaided.shape
    unaided_rank, aided_rank, table = scores.ranks
    rows = aided_rank[:, :, first:][np.arange(S)[None, :], np.minimum(handoff, H1 - 1)]
    rank = np.where(after, rows, unaided_rank[None, :, first:])
    keys = np.swapaxes(rank * S + np.arange(S, dtype=np.int32)[None, :, None], 1, 2)  # (N, J, S), distinct per row
    needed = int(min(S, np.searchsorted(np.cumsum(np.sort(weights)), alpha - 1e-12) + 1))
    top = np.sort(np.partition(keys, S - needed, axis=2)[:, :, S - needed :], axis=2)[:, :, ::-1]  # the largest first
    sample, rank = top % S, top // S
    value = table[first:][np.arange(H1 - first)[None, :, None], rank]
    w = weights[sample]
    before = np.cumsum(w, axis=2) - w
    return np.sum(np.minimum(np.maximum(alpha - before, 0.0), w) * value, axis=2) / alpha  # np.clip's values


def no_intervention_cost(scores: HandoffScores, config: ObjectiveConfig) -> float:
    """The objective's fall term when the walker never comes."""
    weights = scores.weights / scores.weights.sum()
    if config.per_step:
        return float(_metric(scores.unaided.T, weights, config).sum())
    return float(_metric(scores.unaided.sum(axis=1), weights, config))
