"""Benchmark: prediction on the room2 dataset.

Trains the unaided motion models (zero and goal-directed prior means) on the training split of a
dataset folder, measures the cached field's error against the exact GP on 10,000 random free
points, times one intent update plus a full sample set (5 goals x 20 samples x 20 steps), and
evaluates intent accuracy, ADE/FDE and NLL on the test split beside the constant-velocity
baseline.

Run: ``python benchmarks/bench_prediction.py DATASET_DIR`` (a dataset from
``fallplan generate --room models/rooms/room2.yaml --pairs all --per-pair 20 --mode both``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fallplan.patient.dataset import load_dataset
from fallplan.prediction import (
    CachedField,
    IntentEstimator,
    MotionModel,
    TrajectorySampler,
)
from fallplan.prediction.evaluation import COLUMNS, constant_velocity_noise, evaluate
from fallplan.room import RoomGeometry, load_room


def field_accuracy(model, field, room, steps, rng):
    geometry = RoomGeometry(room)
    lower, upper = room.bounds
    points = rng.uniform(lower, upper, size=(40_000, 2))
    points = points[geometry.in_free_space(points)][:10_000]
    goal_index = rng.integers(0, len(field.goals), size=len(points))
    mean_error, variance_error = field.error_against(model, points, goal_index)
    return mean_error, mean_error / np.median(steps), variance_error, len(points)


def replan_prediction_time(field, room, goal_xy, rng, repeats=200, free_space=None):
    priors = room.goals_of("Toilet")  # five goals
    sampler = TrajectorySampler(field, goal_xy, samples_per_goal=20, horizon=20, free_space=free_space)
    estimator = IntentEstimator(priors)
    start = room.place("Toilet").start.pose.xy + np.array([0.0, 0.3])
    times = []
    for k in range(repeats):
        began = time.perf_counter()
        probabilities = estimator.update_from_field(field, start, start + np.array([0.02, 0.05]))
        prediction = sampler.sample(start, dict(zip(estimator.goals, probabilities)), seed=k)
        times.append(time.perf_counter() - began)
    assert prediction.positions.shape == (100, 21, 2)
    return np.percentile(times, 50) * 1000, np.percentile(times, 95) * 1000


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset")
    args = parser.parse_args()
    dataset = load_dataset(args.dataset)
    room = load_room(dataset.manifest["room_file"])
    goal_xy = {p.name: p.goal.pose.xy for p in room.places if p.goal is not None}
    train = dataset.trajectories(split="train", aided=False)
    test = dataset.trajectories(split="test", aided=False)
    goals = sorted({t.goal for t in train})
    steps = np.concatenate([np.linalg.norm(np.diff(t.xy[t.activity == 0], axis=0), axis=1) for t in train])
    steps = steps[steps > 0.01]
    cv_variance = constant_velocity_noise(train)
    rng = np.random.default_rng(0)
    lower, upper = room.bounds
    print(f"dataset {args.dataset}: {len(train)} train / {len(test)} test unaided trajectories, goals {goals}")
    for prior_mean in ("zero", "goal_directed"):
        began = time.perf_counter()
        model = MotionModel(prior_mean=prior_mean, seed=0).fit(
            {g: [t for t in train if t.goal == g] for g in goals}, goal_xy
        )
        fit_time = time.perf_counter() - began
        began = time.perf_counter()
        field = CachedField(model, lower, upper, resolution=0.05)
        field_time = time.perf_counter() - began
        error, relative, variance_error, n = field_accuracy(model, field, room, steps, rng)
        p50, p95 = replan_prediction_time(field, room, goal_xy, rng)
        print(
            f"\nprior mean {prior_mean}: fit {fit_time:.1f} s ({len(goals)} goals x 2 GPs), "
            f"field {field.shape} at 0.05 m in {field_time:.2f} s"
        )
        print(
            f"  field vs exact GP on {n} free points: mean error {error * 1000:.2f} mm = {100 * relative:.2f} % of the "
            f"median step ({np.median(steps):.3f} m); variance error {100 * variance_error:.2f} % relative"
        )
        print(f"  intent update + 5 goals x 20 samples x 20 steps: p50 {p50:.2f} ms, p95 {p95:.2f} ms")
        rows = evaluate(field, test, room.goal_sets, goal_xy, cv_variance)
        print("  " + " ".join(f"{c[:13]:>13}" for c in COLUMNS))
        for row in rows:
            print(
                "  " + " ".join(f"{row[c]:>13.3f}" if isinstance(row[c], float) else f"{row[c]:>13}" for c in COLUMNS)
            )


if __name__ == "__main__":
    main()
