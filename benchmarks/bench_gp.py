"""Benchmark: ExactGP fit time against scikit-learn at n = 500, 1000, 2000 (same data, same start).

Both fit C * RBF(ARD, 2 inputs) + White from the same initial hyperparameters with L-BFGS-B and
no restarts; the table gives best-of-3 wall times (one run at n = 2000) and the log marginal
likelihood each reached.
Run: ``python benchmarks/bench_gp.py [--sizes 500 1000]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from fallplan.prediction import ExactGP

sys.path.insert(0, str(Path(__file__).resolve().parent))
from figures import Figures, json_argument


def step_data(n, seed=0):
    """Synthetic step data in room coordinates: a smooth field plus noise."""
    rng = np.random.default_rng(seed)
    X = rng.uniform([3.5, 2.0], [6.3, 6.5], size=(n, 2))
    y = 0.25 * np.sin(1.1 * X[:, 0] + 0.4) * np.cos(0.8 * X[:, 1]) + 0.03 * rng.normal(size=n)
    return X, y


def fit_ours(X, y):
    return ExactGP(lengthscale=[1.0, 1.0], signal_variance=0.1, noise_variance=1e-2, n_restarts=0).fit(X, y)


def fit_sklearn(X, y):
    kernel = ConstantKernel(0.1, (1e-6, 1e3)) * RBF([1.0, 1.0], (0.05, 50.0)) + WhiteKernel(1e-2, (1e-6, 1e1))
    return GaussianProcessRegressor(kernel, alpha=0.0, n_restarts_optimizer=0).fit(X, y)


def best_of(repeats, fit, X, y):
    best, model = float("inf"), None
    for _ in range(repeats):
        began = time.perf_counter()
        model = fit(X, y)
        best = min(best, time.perf_counter() - began)
    return best, model


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000])
    json_argument(parser)
    args = parser.parse_args()
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    figures = Figures(f"bench_gp (OpenBLAS threads: {threads})")
    print(f"{'n':>6} {'ExactGP (s)':>12} {'sklearn (s)':>12} {'ratio':>6} {'LML ours':>12} {'LML sklearn':>12}")
    step_data(10)
    ExactGP().fit(*step_data(50))  # warm up BLAS and imports
    for n in args.sizes:
        X, y = step_data(n)
        repeats = 3 if n <= 1000 else 1
        ours_time, ours = best_of(repeats, fit_ours, X, y)
        their_time, theirs = best_of(repeats, fit_sklearn, X, y)
        print(
            f"{n:>6} {ours_time:>12.2f} {their_time:>12.2f} {ours_time / their_time:>6.2f} "
            f"{ours.log_marginal_likelihood_value_:>12.3f} {theirs.log_marginal_likelihood_value_:>12.3f}"
        )
        figures.add(f"ExactGP fit n={n}", ours_time, "s")
        figures.add(f"ExactGP / sklearn n={n}", ours_time / their_time, "")
        figures.add(
            f"LML ours - sklearn n={n}",
            ours.log_marginal_likelihood_value_ - theirs.log_marginal_likelihood_value_,
            lower_is_better=False,
        )
    if args.json and threads != "default":
        args.json = args.json.replace(".json", ".single-thread.json")
    figures.write(args.json)


if __name__ == "__main__":
    import subprocess

    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(f"OpenBLAS threads: {threads}")
    main()
    if threads == "default":  # the same once more with single-threaded BLAS, as in fallplan's workers
        sys.stdout.flush()
        subprocess.run([sys.executable, *sys.argv], env=dict(os.environ, OPENBLAS_NUM_THREADS="1"), check=True)
