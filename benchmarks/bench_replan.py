"""Benchmark: one replan at the paper's settings, stage by stage, and the per-candidate loop it replaces.

Toilet start (5 goals) x 20 samples x 20 steps, CEM with N = 100 (the paper's settings, and the
robust variant for comparison), the robot's MathematicalProgram plan to the chosen intervention.
The patient is replayed from held-out test walks of the dataset the models were trained on; the
robot stays at its start, so that every replan plans a full motion.

The comparison evaluates one CEM population of 100 candidates the way the authors' code did:
for each candidate, for each sample, find the hand-off step in a Python loop and roll out a fresh
aided prediction from it, then score it; against one call of the vectorised objective on the
replan's shared hand-off scores.

Run: ``python benchmarks/bench_replan.py MODEL_DIR`` (from ``fallplan train``; the dataset it
names must have Toilet walks). Prints p50/p95 per stage in milliseconds.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from fallplan import risk
from fallplan.fallrisk import STANDING, WALKING, FallRiskModel
from fallplan.patient.dataset import load_dataset
from fallplan.planning import PAPER, ROBUST
from fallplan.planning.handoff_rule import HandoffRule
from fallplan.planning.objective import ObjectiveConfig, evaluate_candidates
from fallplan.planning.planners import CEMPlanner
from fallplan.prediction.sampler import step_kinematics
from fallplan.prediction.training import load_fields, load_models
from fallplan.robot import RobotMotionPlanner
from fallplan.room import load_room
from fallplan.sim.replan import STAGES, ReplanConfig, Replanner

sys.path.insert(0, str(Path(__file__).resolve().parent))
from figures import Figures, json_argument

START = "Toilet"
#: No commitment: every replan turns to the planner's choice and plans the robot's motion to it.
EVERY_REPLAN_PLANS = ReplanConfig(commit_margin=None, keep_tolerance_m=0.0)


def replay(replanner: Replanner, walks, robot_pose, replans: int):
    """Latencies (ms) per stage over ``replans`` replans along the walks."""
    rows, records = [], []
    seed = 0
    for walk in walks:
        state = replanner.initial_state()
        for xy in walk.xy[:12]:
            state = replanner.observe(state, xy)
            state, record = replanner.replan(state, robot_pose, seed=seed)
            seed += 1
            rows.append([1000 * record.latency_s[s] for s in STAGES])
            records.append(record)
            if len(rows) == replans:
                return np.array(rows), records
    return np.array(rows), records


def naive_population_cost(record, candidates, fall_model, aided_field, goal_xy, config: ObjectiveConfig, dt, rng):
    """J of each candidate by a fresh aided prediction per (candidate, sample), in Python loops."""
    prediction = record.prediction
    S, H1 = prediction.positions.shape[:2]
    weights = prediction.weights / prediction.weights.sum()
    costs = []
    for x, y, t in candidates:
        per_sample = np.empty((S, H1))
        for k in range(S):
            path = prediction.positions[k]
            handoff = H1
            for i in range(H1):
                if prediction.times[i] >= t and np.hypot(*(path[i] - (x, y))) <= config.reach_m:
                    handoff = i
                    break
            per_sample[k] = record.scores.unaided[k]
            if handoff == H1:
                continue
            goal = prediction.goals[prediction.goal_index[k]]
            g, target = aided_field.goals.index(goal), goal_xy[goal]
            rollout = [path[handoff]]
            arrived = [np.hypot(*(rollout[0] - target)) < 0.2]
            for _ in range(H1 - handoff - 1):
                mean, variance = aided_field.lookup(np.array([g]), rollout[-1][None])
                step = (mean + np.sqrt(variance) * rng.standard_normal((1, 2)))[0] * (not arrived[-1])
                rollout.append(rollout[-1] + step)
                arrived.append(arrived[-1] or np.hypot(*(rollout[-1] - target)) < 0.2)
            rollout = np.array(rollout)
            turn = step_kinematics(rollout[None], dt, heading=None)[2] if len(rollout) > 1 else np.zeros((1, 1))
            activity = np.where(arrived, STANDING, WALKING)
            per_sample[k, handoff:] = fall_model.score_points(rollout, aided=True, activity=activity, turn_rate=turn[0])
        costs.append(sum(risk.mean_cvar(per_sample[:, j], config.alpha, config.beta, weights) for j in range(H1)))
    return np.array(costs)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("models")
    parser.add_argument("--replans", type=int, default=40)
    json_argument(parser)
    args = parser.parse_args()
    figures = Figures("bench_replan")
    description, models = load_models(args.models)
    dataset = load_dataset(description["dataset"])
    room = load_room(dataset.manifest["room_file"])
    lower, upper = room.bounds
    fields = load_fields(args.models, models, lower, upper)
    walks = [w for w in dataset.trajectories(split="test", aided=False, start=START)]
    robot = RobotMotionPlanner(room)
    robot_pose = room.robot_starts[0].robot
    fall_model = FallRiskModel(room)

    print(f"room2, start {START}: {len(room.goals_of(START))} goals x 20 samples x 20 steps; {args.replans} replans")
    header = " ".join(f"{s:>14}" for s in (*STAGES, "total"))
    for name, cem in (("paper CEM (N = 100)", PAPER), ("robust CEM (2,000 evaluations)", ROBUST)):
        replanner = Replanner(
            room,
            fields,
            CEMPlanner("mean_cvar", cem=cem),
            START,
            robot=robot,
            fall_model=fall_model,
            space=robot.space,
            config=EVERY_REPLAN_PLANS,
        )
        rows, records = replay(replanner, walks, robot_pose, args.replans)
        rows = np.column_stack([rows, rows.sum(axis=1)])
        failures = sum(r.robot_plan_error is not None for r in records)
        evaluations = np.median([r.intervention.evaluations for r in records if r.intervention is not None])
        print(
            f"\n{name}: median {evaluations:.0f} evaluations; robot plan failed on {failures} of {len(records)} replans"
        )
        for index, r in enumerate(records):
            if r.robot_plan_error is not None:
                print(f"  replan {index}: {r.robot_plan_error}")
        print(f"{'ms':>4} {header}")
        for q in (50, 95):
            print(f"p{q:<3} " + " ".join(f"{v:14.2f}" for v in np.percentile(rows, q, axis=0)))
        tag = name.split(" (")[0]
        figures.add(f"{tag}: failed robot plans", failures, f"of {len(records)}")
        for column, stage in enumerate((*STAGES, "total")):
            for q in (50, 95):
                figures.add(f"{tag}: {stage} p{q}", np.percentile(rows[:, column], q), "ms")

    record = records[len(records) // 2]
    config = ObjectiveConfig(handoff=HandoffRule(line_of_sight=False))  # the loop version has no wall test
    rng = np.random.default_rng(0)
    candidates = np.column_stack([rng.uniform(lower, upper, (100, 2)), rng.uniform(0.5, 10.0, 100)])
    began = time.perf_counter()
    for _ in range(20):
        evaluate_candidates(record.scores, candidates, config)
    vectorised = (time.perf_counter() - began) / 20
    began = time.perf_counter()
    naive_population_cost(record, candidates, fall_model, fields["aided"], replanner.goal_xy, config, 0.5, rng)
    naive = time.perf_counter() - began
    print(
        f"\none population of 100 candidates: vectorised on shared hand-off scores {1000 * vectorised:.2f} ms; "
        f"per-candidate loop with fresh aided predictions {1000 * naive:.0f} ms; ratio {naive / vectorised:.0f}x"
    )
    figures.add("population of 100, vectorised", 1000 * vectorised, "ms")
    figures.add("population of 100, per-candidate loop", 1000 * naive, "ms")
    figures.write(args.json)


if __name__ == "__main__":
    main()
