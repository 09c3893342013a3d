"""Benchmark: the room2 baseline grid at 0.2 m and 0.05 m, vectorised vs a per-cell Python loop.

Run: ``python benchmarks/bench_fallrisk.py`` (or ``make bench``). Prints a table of best-of-N
wall times and the speed-up; the targets are >= 20x and < 1 s at 0.05 m.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from figures import Figures, json_argument
from loop_fallrisk import baseline_grid_loop

from fallplan import room_path
from fallplan.fallrisk import FallRiskModel
from fallplan.room import load_room


def best_time(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def main():
    parser = argparse.ArgumentParser()
    json_argument(parser)
    args = parser.parse_args()
    figures = Figures("bench_fallrisk")
    room = load_room(room_path("room2"))
    print(f"{'resolution':>10} {'cells':>8} {'vectorised (s)':>15} {'loop (s)':>10} {'speed-up':>9} {'max |diff|':>11}")
    for resolution in (0.2, 0.05):
        fast_time, fast = best_time(lambda r=resolution: FallRiskModel(room, r).baseline_grid(), repeats=5)
        loop_time, slow = best_time(lambda r=resolution: np.array(baseline_grid_loop(room, r)), repeats=1)
        print(
            f"{resolution:>10g} {fast.size:>8d} {fast_time:>15.4f} {loop_time:>10.2f} "
            f"{loop_time / fast_time:>8.0f}x {np.abs(fast - slow).max():>11.2e}"
        )
        figures.add(f"grid at {resolution:g} m", fast_time, "s")
        figures.add(f"speed-up at {resolution:g} m", loop_time / fast_time, "x", lower_is_better=False)
        figures.add(f"max |diff| at {resolution:g} m", np.abs(fast - slow).max())
    figures.write(args.json)


if __name__ == "__main__":
    main()
