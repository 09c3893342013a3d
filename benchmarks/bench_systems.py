"""Benchmark: one scenario through a Drake Diagram and ``Simulator`` against the plain loop.

The same scenario (the same patient, method and seeds) runs alternately as ``ScenarioRunner.run``
(the loop) and as a Diagram (``fallplan.sim.systems``): once with the Diagram built for each run
(what ``fallplan simulate --engine drake`` does), once with one Diagram and its Simulator reset
to a fresh Context for each run. Every run's result is checked against the loop's (everything
but the stage timings). Prints the median and spread of the wall times and the Diagram's extra
cost in per cent, and the machine's load (``os.getloadavg``) before and after.

Run: ``python benchmarks/bench_systems.py MODEL_DIR [--start Bed_R --method mean_cvar --repeat 5] [--json FILE]``
(MODEL_DIR from ``fallplan train``; the dataset it names supplies the patient; ``--json``: the
medians and the Diagrams' extra costs as figures, see ``benchmarks/figures.py``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from fallplan.sim.experiment import make_runner
from fallplan.sim.scenario import ScenarioConfig
from fallplan.sim.systems import build_closed_loop, run_scenario, simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from figures import Figures, json_argument


def _same(a, b) -> bool:
    arrays = all(
        np.array_equal(a.arrays[k], b.arrays[k], equal_nan=a.arrays[k].dtype.kind == "f")
        for k in a.arrays
        if k != "latency_ms"
    )
    summary = {k: v for k, v in a.summary.items() if k != "latency_ms"} == {
        k: v for k, v in b.summary.items() if k != "latency_ms"
    }
    return arrays and summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models")
    parser.add_argument("--room", default=None, help="room YAML (default: the bundled room of the models)")
    parser.add_argument("--start", default="Bed_R")
    parser.add_argument("--method", default="mean_cvar")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cem", default="robust")
    parser.add_argument("--repeat", type=int, default=5)
    json_argument(parser)
    args = parser.parse_args()
    figures = Figures("bench_systems")

    import yaml

    from fallplan import room_path

    description = yaml.safe_load((Path(args.models) / "models.yaml").read_text())
    room_file = args.room or str(room_path("room2"))
    runner = make_runner(room_file, str(description["dataset"]), args.models)
    config = ScenarioConfig(args.start, args.method, seed=args.seed, cem=args.cem)
    reference = runner.run(config)  # warm-up (reach lattice, caches), and the reference result

    builder = DiagramBuilder()
    loop = build_closed_loop(builder, runner, config)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(0.0)

    load_before = os.getloadavg()
    times = {"loop": [], "diagram (built per run)": [], "diagram (reset Context)": []}
    for _ in range(args.repeat):
        started = time.perf_counter()
        result = runner.run(config)
        times["loop"].append(time.perf_counter() - started)
        assert _same(result, reference)

        started = time.perf_counter()
        result = run_scenario(runner, config)
        times["diagram (built per run)"].append(time.perf_counter() - started)
        assert _same(result, reference), "the Diagram differs from the loop"

        started = time.perf_counter()
        simulator.reset_context(diagram.CreateDefaultContext())
        result = simulate(loop, simulator)
        times["diagram (reset Context)"].append(time.perf_counter() - started)
        assert _same(result, reference), "the reset Diagram differs from the loop"
    load_after = os.getloadavg()

    s = reference.summary
    print(
        f"scenario {args.start} -> {s['patient']['goal']}, {args.method}, seed {args.seed}, cem {args.cem}: "
        f"{s['replans']} replans, hand-off {s['handoff'] is not None}; {args.repeat} repetitions each"
    )
    base = np.median(times["loop"])
    for name, values in times.items():
        values = np.array(values)
        extra = 100 * (np.median(values) / base - 1)
        print(
            f"  {name:26s} median {np.median(values):7.3f} s  (min {values.min():.3f}, max {values.max():.3f})"
            + ("" if name == "loop" else f"  {extra:+.1f} % against the loop")
        )
        figures.add(f"{name}: median", np.median(values), "s")
        if name != "loop":
            figures.add(f"{name}: extra against the loop", extra, "%")
    print(f"  identical results in every run; load average before {load_before}, after {load_after}")
    figures.write(args.json)


if __name__ == "__main__":
    main()
