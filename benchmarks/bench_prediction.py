"""Benchmark: prediction on the room2 dataset (and on a dataset of another walking style).

Trains the unaided motion model (zero prior mean, as the paper; ``--prior-means`` adds others) on
the training split of a dataset folder, or loads it from ``--models``, and measures

- the cached field's error against the exact GP on 10,000 random free points;
- one intent update plus a full sample set (5 goals x 20 samples x 20 steps), with and without
  the room rule, interleaved in one run (p50 and p95);
- the room rule: sampled futures from points of the held-out walks that put a position inside
  furniture, a wall or off the floor, or touch or cross one along a step, with and without the
  rule; and 10,000 futures of a step model that ignores the room (straight at every goal, 0.35 m
  steps, 0.12 m noise) on room2 and on the second shipped room;
- turning: from points a third of the way along the held-out walks, the share of walking points
  above 0.2 and 0.4 rad/s in the walks (over the prediction horizon) and in the predicted samples
  of the same start and goal, per start, beside every goal's samples, a decomposition (the
  fraction of walking points that move, the shares among those) and the walks' own bootstrap
  spread; and the same from the training walks (four times as many) and from the walks of ``--fresh``;
- the evaluation table (intent, ADE/FDE, NLL, coverage of the 50 % and 90 % regions of the next
  step and of the position 2 s ahead, NLL 2 s ahead, the share of walks ended 2 s ahead beside the
  predicted probability of it) on the held-out split, beside the constant-velocity baseline, and
  the same on ``--fresh`` (all walks of another dataset of the training style, generated with another
  seed: more walks per fraction, so that a miss of the held-out split can be told from chance) and on
  ``--other`` (all its walks: a style not trained on).

Run: ``python benchmarks/bench_prediction.py DATASET_DIR [--models MODELS] [--fresh DATASET] [--other DATASET]``
(``--timing`` with ``--models``: the two timings only; ``--json FILE`` also writes the figures, see
``benchmarks/figures.py``: the timings, the room rule's counts, each start's turn-share gaps and, per
table and fraction, the 90 % coverage's distance from 0.9 and the NLL 2 s ahead).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from fallplan import room_path
from fallplan.fallrisk import WALKING, FallRiskModel
from fallplan.patient.activities import MIN_STEP_M, assemble_trajectory
from fallplan.patient.config import GeneratorConfig
from fallplan.patient.dataset import load_dataset
from fallplan.planning.handoff import handoff_scores
from fallplan.prediction import CachedField, IntentEstimator, MotionModel, TrajectorySampler
from fallplan.prediction.evaluation import COLUMNS, LEAD_STEPS, constant_velocity_noise, evaluate
from fallplan.prediction.free_space import FreeSpace
from fallplan.prediction.sampler import ActivityTimeline
from fallplan.prediction.training import load_models
from fallplan.room import RoomGeometry, load_room

sys.path.insert(0, str(Path(__file__).resolve().parent))
from figures import Figures, json_argument


def field_accuracy(model, field, room, steps, rng):
    geometry = RoomGeometry(room)
    lower, upper = room.bounds
    points = rng.uniform(lower, upper, size=(40_000, 2))
    points = points[geometry.in_free_space(points)][:10_000]
    goal_index = rng.integers(0, len(field.goals), size=len(points))
    mean_error, variance_error = field.error_against(model, points, goal_index)
    return mean_error, mean_error / np.median(steps), variance_error, len(points)


def replan_prediction_times(field, room, goal_xy, free_space, timeline=None, goal_jitter=0.0, repeats=300):
    """p50 and p95 (ms) of intent update + sampling, interleaved: without and with the room rule and,
    given the activity ``timeline``, as the Replanner samples (the rule, the field's step correlation by
    the distance from the goal, the timeline and the previous observed position); the first two with
    independent steps, as the issue states its budget."""
    priors = room.goals_of("Toilet")  # five goals
    samplers = [
        TrajectorySampler(field, goal_xy, samples_per_goal=20, horizon=20, step_correlation=0.0),
        TrajectorySampler(field, goal_xy, samples_per_goal=20, horizon=20, free_space=free_space, step_correlation=0.0),
    ]
    if timeline is not None:
        samplers.append(
            TrajectorySampler(
                field,
                goal_xy,
                samples_per_goal=20,
                horizon=20,
                free_space=free_space,
                activities=timeline,
                goal_jitter=goal_jitter,
            )
        )
    estimator = IntentEstimator(priors)
    start = room.place("Toilet").start.pose.xy + np.array([0.0, 0.3])
    previous = start + np.array([-0.02, -0.05])
    times = [[] for _ in samplers]
    for k in range(repeats):
        for which, sampler in enumerate(samplers):
            began = time.perf_counter()
            probabilities = estimator.update_from_field(field, previous, start)
            as_replanner = which == 2
            prediction = sampler.sample(
                start,
                dict(zip(estimator.goals, probabilities)),
                seed=k,
                previous_xy=previous if as_replanner else None,
            )
            times[which].append(time.perf_counter() - began)
    assert prediction.positions.shape == (100, 21, 2)
    return [(np.percentile(t, 50) * 1000, np.percentile(t, 95) * 1000) for t in times]


def continuation_times(field, aided_field, room, goal_xy, free_space, repeats=40):
    """p50 (ms) of a replan's hand-off scores (continuations from every sample and step), without and with the rule."""
    priors = room.goals_of("Toilet")
    start = room.place("Toilet").start.pose.xy + np.array([0.0, 0.3])
    sampler = TrajectorySampler(field, goal_xy, 20, 20, free_space=free_space, step_correlation=0.0)
    prediction = sampler.sample(start, {g: p for g, p in priors.items() if g in field.goals}, seed=0)
    fall_model = FallRiskModel(room).tabulated()
    times = [[], []]
    for k in range(repeats):
        for which, rule in enumerate((None, free_space)):
            began = time.perf_counter()
            handoff_scores(prediction, fall_model, aided_field, goal_xy, 0.5, seed=k, free_space=rule)
            times[which].append(time.perf_counter() - began)
    return [np.percentile(t, 50) * 1000 for t in times]


def held_out_points(test, stride=3):
    """(walk, index into its walking points) pairs along the held-out walks."""
    for trajectory in test:
        walking = np.flatnonzero(trajectory.activity == WALKING)
        for k in range(1, len(walking) - 1, stride):
            yield trajectory, walking, k


def room_rule_on_held_out(field, room, goal_xy, test, free_space, target=10_000):
    counts = {}
    for name, rule in (("without the rule", None), ("with the rule", free_space)):
        sampler = TrajectorySampler(field, goal_xy, 20, 20, free_space=rule)
        positions = []
        for n, (trajectory, walking, k) in enumerate(held_out_points(test)):
            priors = {g: p for g, p in room.goals_of(trajectory.start).items() if g in field.goals}
            xy = trajectory.xy[walking]
            prediction = sampler.sample(xy[k], priors, seed=n, previous_xy=xy[k - 1])
            positions.append(prediction.positions)
            if sum(len(p) for p in positions) >= target:
                break
        positions = np.concatenate(positions)
        counts[name] = (len(positions), *free_space.violations(positions))
    return counts


class StraightToGoal:
    """A step model that ignores the room (the one of tests/test_prediction.py)."""

    def __init__(self, goal_xy):
        self.goals_ = sorted(goal_xy)
        self.goal_xy = goal_xy

    def predict_step(self, goal, xy):
        offset = self.goal_xy[goal] - xy
        distance = np.linalg.norm(offset, axis=1, keepdims=True)
        return offset / np.maximum(distance, 1e-9) * np.minimum(0.35, distance), np.full_like(xy, 0.12)


def room_rule_adversarial(room, target=10_000, seed=0):
    free_space = FreeSpace(room)
    goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
    field = CachedField(StraightToGoal(goal_xy), *room.bounds, 0.05)
    rng = np.random.default_rng(seed)
    starts = rng.uniform(*room.bounds, size=(20_000, 2))
    starts = starts[free_space.exact_clearance(starts) > 0.02]
    result = {}
    for name, rule in (("without the rule", None), ("with the rule", free_space)):
        sampler = TrajectorySampler(field, goal_xy, 20, 20, free_space=rule)
        positions, stuck, k = [], 0, 0
        while sum(len(p) for p in positions) < target:
            prediction = sampler.sample(starts[k], {g: 1.0 for g in goal_xy}, seed=k)
            positions.append(prediction.positions)
            stuck += int(prediction.stuck.sum())
            k += 1
        positions = np.concatenate(positions)
        result[name] = (len(positions), *free_space.violations(positions), stuck)
    return result


def walk_turn_rates(trajectory, room, generator):
    """The walk's turn rates and activities by the generator's current rules (the walk re-assembled
    from its waypoints, its pauses included).

    Datasets made before the heading rule ignored millimetre steps carry turn rates of up to
    2 pi rad/s; the measure of the truth is the rules', whatever the dataset holds.
    """
    walking = np.flatnonzero(trajectory.activity == WALKING)
    waypoints = trajectory.xy[max(walking[0] - 1, 0) : walking[-1] + 1]
    start, goal = room.place(trajectory.start), room.place(trajectory.goal)
    arrays = assemble_trajectory(
        waypoints,
        generator.dt,
        start.start.pose.heading,
        goal.goal.pose.heading,
        start.is_sitting_start,
        goal.is_sitting_goal,
        generator.sit_to_stand_duration,
        generator.stand_to_sit_duration,
        generator.turn_in_place_rate,
        t0=float(trajectory.t[0]),
    )
    if len(arrays["t"]) != len(trajectory.t):
        return trajectory.turn_rate, trajectory.activity  # not a walk this generator assembled; keep its own
    return arrays["turn_rate"], arrays["activity"]


def _moving(xy: np.ndarray) -> np.ndarray:
    """Points (..., n) whose steps to and from are both longer than ``MIN_STEP_M`` (their heading is measured)."""
    step = np.linalg.norm(np.diff(xy, axis=-2), axis=-1)
    pad = np.zeros(step.shape[:-1] + (1,))
    return (np.concatenate([pad, step], axis=-1) > MIN_STEP_M) & (np.concatenate([step, pad], axis=-1) > MIN_STEP_M)


def _share(rates, weights, threshold):
    return 100 * np.sum(weights * (rates > threshold)) / max(weights.sum(), 1e-12)


def turn_shares(field, room, goal_xy, test, free_space, timeline, generator, horizon=20, seed=0, bootstraps=1000):
    """Per start: shares of walking points above 0.2 and 0.4 rad/s, walks vs predictions.

    The issue's measure compares the walks with the predicted samples of the same start and goal
    (``pred_goal``: the samples of the walk's true goal); ``pred`` counts every goal's samples by
    the intent's weights (samples of a goal the walk does not take turn where it does not). Each
    walk counts by its number of walking points on both sides: its predicted shares are weighted
    by that number, as its own points are (before, every walk's prediction counted once, however
    few points the walk had left). Walk n's samples are drawn with seed ``seed * len(test) + n``.

    Beside them, the decomposition of a difference: the fraction of walking points that move
    (both adjacent steps longer than ``MIN_STEP_M``; the others keep their heading, turn rate 0,
    by the heading rule) and the shares among those moving points; and how well the walks pin
    their own shares down: the standard deviation of the walks' shares over ``bootstraps``
    resamplings of the start's walks (``walk>0.2_sd``, ``walk>0.4_sd``), the walking points per walk
    and per sample of the walk's goal (``walk_points``, ``pred_points``).
    """
    sampler = TrajectorySampler(
        field,
        goal_xy,
        20,
        horizon,
        free_space=free_space,
        activities=timeline,
        goal_jitter=generator.jitter,
    )
    by_start = {}
    for n, trajectory in enumerate(test):
        walking = np.flatnonzero(trajectory.activity == WALKING)
        k = len(walking) // 3
        if k < 1 or trajectory.goal not in field.goals:
            continue
        index = walking[k]
        future = np.arange(index + 1, min(index + 1 + horizon, len(trajectory.t)))
        true_rates, true_activity = walk_turn_rates(trajectory, room, generator)
        walks = true_activity[future] == WALKING
        true_rates = np.abs(true_rates[future])
        true_moving = _moving(trajectory.xy)[future] & walks
        priors = {g: p for g, p in room.goals_of(trajectory.start).items() if g in field.goals}
        estimator = IntentEstimator(priors)
        for m in range(k):
            estimator.update_from_field(field, trajectory.xy[walking[m]], trajectory.xy[walking[m + 1]])
        prediction = sampler.sample(
            trajectory.xy[index],
            estimator.as_dict(),
            seed=seed * len(test) + n,
            previous_xy=trajectory.xy[walking[k - 1]],
        )
        walking_points = prediction.activities[:, 1:] == WALKING
        moving = _moving(prediction.positions)[:, 1:] & walking_points
        rates = np.abs(prediction.turn_rates[:, 1:])
        weights = np.broadcast_to(prediction.weights[:, None], walking_points.shape)
        true_goal = prediction.goal_index == prediction.goals.index(trajectory.goal)
        entry = by_start.setdefault(trajectory.start, {key: [] for key in ("walks", "walks_moving", "rows")})
        entry["walks"].append(true_rates[walks])
        entry["walks_moving"].append(true_rates[true_moving])
        entry["rows"].append(
            (walks.sum(), true_moving.sum(), (weights * walking_points).sum(), (weights * moving).sum())
        )
        entry.setdefault("goal_points", []).append(walking_points[true_goal].sum(axis=1).mean())
        for key, mask, count in (
            ("pred", walking_points, walks.sum()),
            ("pred_moving", moving, true_moving.sum()),
            ("pred_goal", walking_points & true_goal[:, None], walks.sum()),
        ):
            w = weights[mask]
            entry.setdefault(key, []).append((rates[mask], w * count / max(w.sum(), 1e-12)))
    rows = []
    for start, entry in sorted(by_start.items()):
        walks, walks_moving = np.concatenate(entry["walks"]), np.concatenate(entry["walks_moving"])
        counts = np.sum(entry["rows"], axis=0)
        row = {"start": start, "walks": len(entry["walks"])}
        for key, values in (("walk", walks), ("walk_moving", walks_moving)):
            for threshold in (0.2, 0.4):
                row[f"{key}>{threshold}"] = _share(values, np.ones(len(values)), threshold)
        for key in ("pred", "pred_moving", "pred_goal"):
            values, weights = (np.concatenate(part) for part in zip(*entry[key]))
            for threshold in (0.2, 0.4):
                row[f"{key}>{threshold}"] = _share(values, weights, threshold)
        row["walk_moving_fraction"] = counts[1] / max(counts[0], 1)
        row["pred_moving_fraction"] = counts[3] / max(counts[2], 1e-12)
        row["walk_points"] = counts[0] / len(entry["walks"])
        row["pred_points"] = float(np.mean(entry["goal_points"]))
        for threshold, spread in zip((0.2, 0.4), _bootstrap_shares(entry["walks"], bootstraps).std(axis=0)):
            row[f"walk>{threshold}_sd"] = spread
        rows.append(row)
    return rows


def _bootstrap_shares(walks, draws, thresholds=(0.2, 0.4), seed=0) -> np.ndarray:
    """(draws, len(thresholds)) shares (%) of the walking points above each threshold in ``draws``
    resamplings, with replacement, of the walks (a list of each walk's turn rates)."""
    rng = np.random.default_rng(seed)
    counts = np.array([len(rates) for rates in walks])
    above = np.array([[np.sum(rates > t) for t in thresholds] for rates in walks]).reshape(len(walks), -1)
    picks = rng.integers(0, len(walks), size=(draws, len(walks)))
    return 100 * above[picks].sum(axis=1) / np.maximum(counts[picks].sum(axis=1), 1)[:, None]


def print_turn_shares(rows):
    """The rows of :func:`turn_shares`, one line per start."""
    for r in rows:
        pairs = (
            f"{r['pred>0.2']:.1f}/{r['pred>0.4']:.1f}",
            f"{r['walk_moving_fraction']:.2f}/{r['pred_moving_fraction']:.2f}",
            f"{r['walk_moving>0.2']:.1f}/{r['walk_moving>0.4']:.1f}",
            f"{r['pred_moving>0.2']:.1f}/{r['pred_moving>0.4']:.1f}",
            f"{r['walk>0.2_sd']:.1f}/{r['walk>0.4_sd']:.1f}",
            f"{r['walk_points']:.1f}/{r['pred_points']:.1f}",
        )
        shares = " ".join(f"{r[k]:>9.1f}" for k in ("walk>0.2", "walk>0.4", "pred_goal>0.2", "pred_goal>0.4"))
        print(f"  {r['start']:>14} {r['walks']:>5} {shares} " + " ".join(f"{p:>11}" for p in pairs))


def print_table(rows):
    print("  " + " ".join(f"{c[:13]:>13}" for c in COLUMNS))
    for row in rows:
        print("  " + " ".join(f"{row[c]:>13.3f}" if isinstance(row[c], float) else f"{row[c]:>13}" for c in COLUMNS))


def timings_only(dataset_dir, models_dir, figures: Figures):
    """The sampling and hand-off timings of ``main`` alone, from a model folder."""
    dataset = load_dataset(dataset_dir)
    room = load_room(dataset.manifest["room_file"])
    free_space, lower, upper = FreeSpace(room), *room.bounds
    goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
    models = load_models(models_dir)[1]
    field, aided_field = (CachedField(models[mode], lower, upper, resolution=0.05) for mode in ("unaided", "aided"))
    timeline = ActivityTimeline.from_generator(dataset.manifest["generator"], room)
    jitter = float(dataset.manifest["generator"].get("jitter", 0.0))
    times = replan_prediction_times(field, room, goal_xy, free_space, timeline, jitter)
    print_sampling_times(times, indent="")
    plain, ruled = continuation_times(field, aided_field, room, goal_xy, free_space)
    print(f"one replan's hand-off scores: p50 {plain:.2f} ms without the room rule, {ruled:.2f} ms with it")
    record_times(figures, times, (plain, ruled))


def record_times(figures: Figures, sampling, continuations=None) -> None:
    """The timings of :func:`replan_prediction_times` (and :func:`continuation_times`) as figures."""
    for name, (p50, p95) in zip(("without the room rule", "with the room rule", "as the Replanner samples"), sampling):
        figures.add(f"intent + 5 x 20 x 20 samples, {name}, p50", p50, "ms")
        figures.add(f"intent + 5 x 20 x 20 samples, {name}, p95", p95, "ms")
    if continuations is not None:
        figures.add("hand-off scores of one replan, without the room rule, p50", continuations[0], "ms")
        figures.add("hand-off scores of one replan, with the room rule, p50", continuations[1], "ms")


def record_turn_shares(figures: Figures, rows, walks: str) -> None:
    """Each start's gap (points) between the predicted and the walks' shares above 0.2 and 0.4 rad/s."""
    for r in rows:
        for threshold in ("0.2", "0.4"):
            gap = abs(r[f"pred_goal>{threshold}"] - r[f"walk>{threshold}"])
            figures.add(f"turn share gap > {threshold} rad/s, {r['start']}, {walks}", gap, "points")


def record_table(figures: Figures, rows, table: str) -> None:
    """Per fraction: the 90 % coverage's distance from 0.9 and the NLL of the position 2 s ahead."""
    for row in rows:
        fraction = f"{row['fraction']:.1f}"
        figures.add(
            f"{table}, fraction {fraction}: 90 % coverage 2 s ahead, distance from 0.9", abs(row["coverage90_2s"] - 0.9)
        )
        figures.add(f"{table}, fraction {fraction}: NLL 2 s ahead", row["nll_2s"], "nats")


def print_sampling_times(times, indent="  "):
    """The lines of :func:`replan_prediction_times`' figures."""
    (p50, p95), (p50_rule, p95_rule), *replanner = times
    print(
        f"{indent}intent update + 5 goals x 20 samples x 20 steps: p50 {p50:.2f} ms, p95 {p95:.2f} ms without the "
        f"room rule; p50 {p50_rule:.2f} ms, p95 {p95_rule:.2f} ms with it"
    )
    for p50_full, p95_full in replanner:
        print(
            f"{indent}  as the Replanner samples (the rule, correlated steps, the activity timeline): "
            f"p50 {p50_full:.2f} ms, p95 {p95_full:.2f} ms"
        )


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset")
    parser.add_argument("--models", help="a model folder (fallplan train) instead of training here")
    parser.add_argument("--other", help="a dataset of the same room in another walking style")
    parser.add_argument(
        "--fresh",
        help="another dataset of the training style (another seed): all its walks, never seen by the models, give a"
        " table with more walks per fraction than the held-out split, to tell chance from a miss",
    )
    parser.add_argument("--prior-means", nargs="+", default=["zero"], choices=("zero", "goal_directed"))
    parser.add_argument("--timing", action="store_true", help="only the two timings (needs --models)")
    json_argument(parser)
    args = parser.parse_args()
    figures = Figures("bench_prediction")
    if args.timing:
        timings_only(args.dataset, args.models, figures)
        figures.write(args.json)
        return
    dataset = load_dataset(args.dataset)
    room = load_room(dataset.manifest["room_file"])
    free_space = FreeSpace(room)
    goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
    train = dataset.trajectories(split="train", aided=False)
    test = dataset.trajectories(split="test", aided=False)
    goals = sorted({t.goal for t in train})
    steps = np.concatenate([np.linalg.norm(np.diff(t.xy[t.activity == 0], axis=0), axis=1) for t in train])
    steps = steps[steps > 0.01]
    cv = constant_velocity_noise(train), constant_velocity_noise(train, LEAD_STEPS)
    timeline = ActivityTimeline.from_generator(dataset.manifest["generator"], room)
    generator = GeneratorConfig.from_dict(dataset.manifest["generator"])
    rng = np.random.default_rng(0)
    lower, upper = room.bounds
    print(f"dataset {args.dataset}: {len(train)} train / {len(test)} test unaided trajectories, goals {goals}")

    print("\nroom rule, a step model that ignores the room (futures, inside, crossing, stuck samples):")
    for name in ("room2", "outboard"):
        by_rule = room_rule_adversarial(load_room(room_path(name)))
        for rule, counts in by_rule.items():
            print(
                f"  {name:>9} {rule:>17}: {counts[0]} futures, {counts[1]} inside, {counts[2]} crossing"
                f", {counts[3]} stuck"
            )
        futures, inside, crossing, _ = by_rule["with the rule"]
        figures.add(f"{name}, a step model ignoring the room, with the rule: futures inside", inside, f"of {futures}")
        figures.add(
            f"{name}, a step model ignoring the room, with the rule: futures crossing", crossing, f"of {futures}"
        )

    for prior_mean in args.prior_means:
        if args.models and prior_mean == "zero":
            model = load_models(args.models)[1]["unaided"]
            fit_time = float("nan")
        else:
            began = time.perf_counter()
            model = MotionModel(prior_mean=prior_mean, seed=0).fit(
                {g: [t for t in train if t.goal == g] for g in goals}, goal_xy
            )
            fit_time = time.perf_counter() - began
        began = time.perf_counter()
        field = CachedField(model, lower, upper, resolution=0.05)
        field_time = time.perf_counter() - began
        error, relative, variance_error, n = field_accuracy(model, field, room, steps, rng)
        print(
            f"\nprior mean {prior_mean}: fit {fit_time:.1f} s ({len(goals)} goals x 2 GPs), field {field.shape} at"
            f" 0.05 m in {field_time:.2f} s; variance scale {model.variance_scale_:.3f}, step correlation"
            f" {model.step_correlation_:.3f} (held-out walks)"
        )
        scales = getattr(model, "variance_scales_", np.ones(1))
        if len(scales) > 1:
            pairs = ", ".join(f"{s:.2f} at {d:.2f} m" for d, s in zip(model.variance_distances_, scales))
            print(f"  variance scales by distance from the goal: {pairs}")
        rhos = getattr(model, "step_correlations_", np.zeros(1))
        if len(rhos) > 1:
            pairs = ", ".join(f"{r:.2f} at {d:.2f} m" for d, r in zip(model.variance_distances_, rhos))
            print(f"  step correlation by distance from the goal: {pairs}")
        slope = field.position_floor_finished_slope
        finished = (
            f"{field.position_floor_finished:.5f} m^2 + {slope:.5f} m^2 per m of the distance from the goal"
            " instead of their spread"
            if slope is not None
            else f"their spread + {field.position_floor_finished:.5f} m^2"
        )
        print(
            f"  density of a position: samples' covariance x {field.position_scale:.3f}"
            f" x (distance from the goal, m)^{getattr(field, 'position_scale_exponent', 0.0):.2f}"
            f" + {field.position_floor:.5f} m^2 (finished samples: {finished})"
            f", Student t with {field.position_dof:.1f} degrees of freedom"
        )
        print(
            f"  field vs exact GP on {n} free points: mean error {error * 1000:.2f} mm = {100 * relative:.2f} % of the "
            f"median step ({np.median(steps):.3f} m); variance error {100 * variance_error:.2f} % relative"
        )
        jitter = float(dataset.manifest["generator"].get("jitter", 0.0))
        times = replan_prediction_times(field, room, goal_xy, free_space, timeline, jitter)
        print_sampling_times(times)
        continuations = None
        if args.models and prior_mean == "zero" and "aided" in load_models(args.models)[1]:
            aided_field = CachedField(load_models(args.models)[1]["aided"], lower, upper, resolution=0.05)
            continuations = plain, ruled = continuation_times(field, aided_field, room, goal_xy, free_space)
            print(
                f"  one replan's hand-off scores (continuations from 100 samples x 21 steps): p50 {plain:.2f} ms "
                f"without the room rule, {ruled:.2f} ms with it"
            )
        recorded = figures if prior_mean == args.prior_means[0] else Figures("unrecorded")  # one model's figures
        record_times(recorded, times, continuations)
        by_rule = room_rule_on_held_out(field, room, goal_xy, test, free_space)
        for rule, counts in by_rule.items():
            print(
                f"  from held-out points, {rule}: {counts[0]} futures, {counts[1]} with a position inside "
                f"furniture/a wall/off the floor, {counts[2]} touching or crossing one along a step"
            )
        futures, inside, crossing = by_rule["with the rule"][:3]
        recorded.add("held-out points, with the rule: futures inside", inside, f"of {futures}")
        recorded.add("held-out points, with the rule: futures crossing", crossing, f"of {futures}")
        print(
            "  turn rates, walking points from a third of the way along the held-out walks (% above 0.2 / 0.4 rad/s):"
        )
        print(
            "  (pred: the samples of the walk's goal, the issue's measure; beside them: every goal's samples by the"
            " intent; the fraction of walking points that move, both adjacent steps > MIN_STEP_M, walks / predicted;"
            " the shares among those moving points, every goal's samples)"
        )
        print(
            "  (walks sd: the spread of the walks' own shares over resamplings of the start's walks; points:"
            " walking points per walk / per sample of its goal)"
        )
        header = ("start", "walks", "walk>0.2", "walk>0.4", "pred>0.2", "pred>0.4", "all goals", "moving", "mov.walk")
        print(f"  {header[0]:>14} {header[1]:>5} " + " ".join(f"{h:>9}" for h in header[2:6]), end="")
        print(" " + " ".join(f"{h:>11}" for h in header[6:]) + f" {'mov.pred':>11} {'walks sd':>11} {'points':>11}")
        shares = turn_shares(field, room, goal_xy, test, free_space, timeline, generator)
        print_turn_shares(shares)
        record_turn_shares(recorded, shares, "held-out split")
        print(
            "  the same from the training walks (their steps taught the motion model; four times the walks pin"
            " the walks' own shares down more closely):"
        )
        print_turn_shares(turn_shares(field, room, goal_xy, train, free_space, timeline, generator))
        fresh = load_dataset(args.fresh).trajectories(aided=False) if args.fresh else []
        if fresh:
            print(f"  the same from {args.fresh} (the training style, {len(fresh)} walks the model never saw):")
            shares = turn_shares(field, room, goal_xy, fresh, free_space, timeline, generator)
            print_turn_shares(shares)
            record_turn_shares(recorded, shares, "fresh walks")
        settings = {"free_space": free_space, "cv_variance_lead": cv[1], "activities": timeline}
        settings["goal_jitter"] = generator.jitter
        tables = [("held-out split", "  held-out split of the training style:", test)]
        if fresh:
            title = f"  {args.fresh} (all {len(fresh)} unaided walks; the training style, walks the model never saw):"
            tables.append(("fresh walks", title, fresh))
        if args.other:
            walks = load_dataset(args.other).trajectories(aided=False)
            title = f"  {args.other} (all {len(walks)} unaided walks; a style the model was not trained on):"
            tables.append(("other style", title, walks))
        for table, title, walks in tables:
            print(title)
            rows = evaluate(field, walks, room.goal_sets, goal_xy, cv[0], **settings)
            print_table(rows)
            record_table(recorded, rows, table)
    figures.write(args.json)


if __name__ == "__main__":
    main()
