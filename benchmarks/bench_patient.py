"""Benchmark: patient-motion generation on room2.

1. Per-solve time for 20 waypoints (a fixed horizon of 20 steps), SNOPT and IPOPT, and the same
   MathematicalProgram handed to scipy's SLSQP as the reference.
2. The full dataset: all 18 start-goal pairs x 20 trajectories x {unaided, aided}, on 2 workers:
   solve rate, and an independent dense re-check of the stored trajectories against SceneGraph
   (collisions) and of their speed, acceleration and turn-rate limits.
3. The speed-up of 2 workers over 1 on the same tasks.

Run: ``python benchmarks/bench_patient.py [--quick] [--solves-only] [--json FILE]`` (or ``make bench``).
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import BoundingBoxConstraint
from scipy.optimize import minimize

from fallplan import room_path
from fallplan.fallrisk import WALKING
from fallplan.patient import GeneratorConfig, PatientMotionGenerator, optimization
from fallplan.patient.dataset import load_dataset
from fallplan.patient.generate import generate_dataset
from fallplan.patient.generator import SceneGraphClearance
from fallplan.room import load_room
from fallplan.trajectory import densify

sys.path.insert(0, str(Path(__file__).resolve().parent))
from figures import Figures, json_argument


def capture_problems(generator, pairs, seeds):
    """The WalkProblems the generator builds (horizon 20), without solving them."""
    captured = []
    original = optimization.solve_walk

    def capture(problem, start_clearance, goal_clearance):
        captured.append((problem, start_clearance, goal_clearance))
        raise StopIteration

    import fallplan.patient.generator as generator_module

    generator_module.solve_walk = capture
    try:
        for start, goal in pairs:
            for seed in seeds:
                rng = np.random.default_rng(seed)
                sample = generator.draw_sample(start, goal, False, rng)
                with contextlib.suppress(StopIteration):
                    generator.walk(sample.start_xy, sample.goal_xy, sample.max_speed, sample.support_weight, False)
    finally:
        generator_module.solve_walk = original
    return captured


def solve_with_slsqp(program, z):
    """Hand a MathematicalProgram to scipy's SLSQP (costs, constraints and bounds as Drake evaluates them)."""
    index = {program.FindDecisionVariableIndex(v): k for k, v in enumerate(z)}
    n = len(z)

    def evaluate(binding, x, with_gradient):
        columns = [index[program.FindDecisionVariableIndex(v)] for v in binding.variables()]
        if not with_gradient:
            return binding.evaluator().Eval(x[columns]), None
        value = binding.evaluator().Eval(InitializeAutoDiff(x[columns]))
        jacobian = np.zeros((len(value), n))
        jacobian[:, columns] = ExtractGradient(value)
        return ExtractValue(value).ravel(), jacobian

    costs = program.GetAllCosts()

    def objective(x):
        total, gradient = 0.0, np.zeros(n)
        for binding in costs:
            value, jacobian = evaluate(binding, x, True)
            total += value[0]
            gradient += jacobian[0]
        return total, gradient

    lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
    constraints = []
    for binding in program.GetAllConstraints():
        evaluator = binding.evaluator()
        if isinstance(evaluator, BoundingBoxConstraint):
            for v, lo, hi in zip(binding.variables(), evaluator.lower_bound(), evaluator.upper_bound()):
                k = index[program.FindDecisionVariableIndex(v)]
                lower[k], upper[k] = max(lower[k], lo), min(upper[k], hi)
            continue
        for side in ("lower", "upper"):
            bound = evaluator.lower_bound() if side == "lower" else evaluator.upper_bound()
            rows = np.flatnonzero(np.isfinite(bound))
            if len(rows) == 0:
                continue
            sign = 1.0 if side == "lower" else -1.0
            constraints.append(
                {
                    "type": "ineq",
                    "fun": lambda x, b=binding, r=rows, bd=bound, s=sign: s * (evaluate(b, x, False)[0][r] - bd[r]),
                    "jac": lambda x, b=binding, r=rows, s=sign: s * evaluate(b, x, True)[1][r],
                }
            )
    fixed = lower == upper
    x0 = np.clip(program.GetInitialGuess(z), lower, upper)
    bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None) for lo, hi in zip(lower, upper)]
    bounds = [(lo, hi + 1e-12) if f else (lo, hi) for (lo, hi), f in zip(bounds, fixed)]
    result = minimize(
        objective,
        x0,
        jac=True,
        method="SLSQP",
        bounds=bounds,
        constraints=constraints,
        options={"maxiter": 300, "ftol": 1e-8},
    )
    violation = 0.0
    for c in constraints:
        violation = max(violation, float(-np.min(c["fun"](result.x), initial=0.0)))
    return bool(result.success and violation < 1e-5)


def time_solvers(room, n_seeds, figures):
    generator = PatientMotionGenerator(room, GeneratorConfig(horizon=20, jitter=0.0), check_with_scenegraph=False)
    pairs = [(s, g) for s, goals in room.goal_sets.items() for g in goals]
    problems = capture_problems(generator, pairs, range(n_seeds))
    print(f"\n1. per-solve time, 20 waypoints, {len(problems)} unaided problems on room2 (single attempt, no retries)")
    print(f"{'solver':>8} {'solved':>8} {'p50 (s)':>9} {'p95 (s)':>9}")
    for solver in ("snopt", "ipopt", "slsqp"):
        times, solved = [], 0
        for problem, start_clearance, goal_clearance in problems:
            began = time.perf_counter()
            if solver == "slsqp":
                program, z = optimization.build_program(problem, start_clearance, goal_clearance)
                ok = solve_with_slsqp(program, z)
            else:
                try:
                    optimization.solve_walk(replace(problem, solver=solver), start_clearance, goal_clearance)
                    ok = True
                except Exception:
                    ok = False
            times.append(time.perf_counter() - began)
            solved += ok
        print(
            f"{solver:>8} {solved:>4}/{len(problems):<3} "
            f"{np.percentile(times, 50):>9.3f} {np.percentile(times, 95):>9.3f}"
        )
        figures.add(f"{solver} solved at the first attempt", solved, f"of {len(problems)}", lower_is_better=False)
        figures.add(f"{solver} solve p50", np.percentile(times, 50), "s")
        figures.add(f"{solver} solve p95", np.percentile(times, 95), "s")


def recheck(dataset, room, config):
    """Independent dense checks of stored trajectories: collisions and motion limits.

    Returns the trajectories with a collision, those over the speed or acceleration limit on the
    way, those whose stop at the end is harder than the acceleration limit (the generator ends a
    walk where it can stop, see :func:`fallplan.patient.activities.arrive`), and the smallest clearance.
    """
    checker = SceneGraphClearance(room)
    collisions = limit_violations = hard_stops = 0
    worst_clearance = np.inf
    limit = config.max_acceleration * (1 + 1e-4) + 1e-6
    for k in range(len(dataset)):
        trajectory = dataset.trajectory(k)
        walking = trajectory.activity == WALKING
        xy = trajectory.xy
        steps = np.diff(xy, axis=0)
        distance = checker.min_distance(densify(xy))
        worst_clearance = min(worst_clearance, distance.min())
        collisions += bool(np.any(distance <= 0))
        speed = np.linalg.norm(steps, axis=1) / config.dt
        velocity = np.vstack([np.zeros((1, 2)), steps / config.dt])
        acceleration = np.linalg.norm(np.diff(velocity, axis=0), axis=1) / config.dt  # at waypoints 0..n-2
        stop = np.flatnonzero(walking)[-1] if walking.any() else len(xy) - 1  # the last walking waypoint
        over_speed = speed[walking[1:]].max(initial=0) > trajectory.metadata["max_speed"] * (1 + 1e-4) + 1e-6
        on_the_way = np.arange(len(acceleration)) != stop
        limit_violations += bool(over_speed or acceleration[on_the_way].max(initial=0) > limit)
        hard_stops += bool(stop + 1 < len(xy) and acceleration[stop] > limit)
    return collisions, limit_violations, hard_stops, worst_clearance


def full_dataset(room_file, per_pair, workers, out):
    began = time.perf_counter()
    manifest = generate_dataset(
        room_file, out, pairs="all", per_pair=per_pair, mode="both", seed=2021, workers=workers, progress=False
    )
    return manifest, time.perf_counter() - began


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="fewer problems (a smoke run)")
    parser.add_argument("--solves-only", action="store_true", help="only part 1, the per-solve times")
    json_argument(parser)
    args = parser.parse_args()
    figures = Figures("bench_patient" + (" --quick" if args.quick else ""))
    room_file = room_path("room2")
    room = load_room(room_file)
    time_solvers(room, 1 if args.quick else 3, figures)
    if args.solves_only:
        figures.write(args.json)
        return

    per_pair = 3 if args.quick else 20
    work = Path(tempfile.mkdtemp(prefix="fallplan-bench-"))
    try:
        manifest, seconds = full_dataset(room_file, per_pair, 2, work / "full")
        counts = manifest["counts"]
        print(f"\n2. full dataset: 18 pairs x {per_pair} x (unaided, aided) on 2 workers, {seconds:.0f} s")
        for mode in ("unaided", "aided"):
            c = counts[mode]
            print(f"   {mode:>8}: {c['solved']}/{c['requested']} solved ({100 * c['solved'] / c['requested']:.1f} %)")
        print(
            f"   all: {counts['solved']}/{counts['requested']} ({100 * counts['solved'] / counts['requested']:.1f} %)"
        )
        collisions, violations, hard_stops, worst = recheck(load_dataset(work / "full"), room, GeneratorConfig())
        figures.add("dataset time on 2 workers", seconds, "s")
        figures.add("dataset solved", 100 * counts["solved"] / counts["requested"], "%", lower_is_better=False)
        figures.add("dataset trajectories with a collision", collisions)
        figures.add("dataset trajectories over a limit", violations)
        figures.add("dataset trajectories stopping harder than the acceleration limit", hard_stops)
        print(
            f"   dense re-check against SceneGraph: {collisions} trajectories with a collision, "
            f"{violations} over a speed or acceleration limit on the way, {hard_stops} stopping at the end harder "
            f"than the acceleration limit; smallest clearance {worst:.3f} m"
        )
        for failure in manifest["failures"][:10]:
            print(
                f"   failed: {failure['start']} -> {failure['goal']} aided={failure['aided']}: "
                f"{failure['reason'][:100]}"
            )

        n = 2 if args.quick else 4
        timings = {}
        for workers in (1, 2):
            began = time.perf_counter()
            generate_dataset(
                room_file,
                work / f"speedup{workers}",
                pairs="all",
                per_pair=n,
                mode="unaided",
                seed=7,
                workers=workers,
                progress=False,
            )
            timings[workers] = time.perf_counter() - began
        print(
            f"\n3. {18 * n} unaided trajectories: 1 worker {timings[1]:.1f} s, 2 workers {timings[2]:.1f} s, "
            f"speed-up {timings[1] / timings[2]:.2f}x"
        )
        figures.add("2-worker speed-up", timings[1] / timings[2], "x", lower_is_better=False)
        figures.write(args.json)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
