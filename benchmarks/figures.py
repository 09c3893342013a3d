"""Benchmark figures as JSON, so that a run can be set beside the previous one.

Each benchmark collects its figures in a :class:`Figures` and, given ``--json FILE``, writes them
with the machine's load; ``python benchmarks/figures.py NEW.json [OLD.json]`` prints a table of
both runs (``make bench`` does this after every benchmark, against the file the run replaced).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path


class Figures:
    """Named figures of one benchmark run: value, unit and whether lower is better."""

    def __init__(self, benchmark: str):
        self.benchmark = benchmark
        self.figures: dict[str, dict] = {}

    def add(self, name: str, value: float, unit: str = "", lower_is_better: bool = True) -> float:
        self.figures[name] = {"value": float(value), "unit": unit, "lower_is_better": lower_is_better}
        return value

    def write(self, path: str | Path | None) -> None:
        """Write the figures to ``path`` (nothing when it is None), with the command and the load."""
        if path is None:
            return
        load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
        record = {
            "benchmark": self.benchmark,
            "command": " ".join(sys.argv),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "load_average": list(load)},
            "figures": self.figures,
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(path.suffix + ".tmp")
        temporary.write_text(json.dumps(record, indent=2) + "\n")
        temporary.replace(path)


def json_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", metavar="FILE", help="also write the figures to FILE (JSON)")


def compare(new: dict, old: dict | None) -> str:
    """A table of the figures of ``new`` beside ``old`` (when given), with the relative change."""
    lines = [f"{new['benchmark']}: load {_load(new)}" + (f" (previous run: load {_load(old)})" if old else "")]
    width = max((len(name) for name in new["figures"]), default=10)
    lines.append(f"{'figure':<{width}} {'previous':>12} {'now':>12} {'change':>9}")
    for name, figure in new["figures"].items():
        value, unit = figure["value"], figure["unit"]
        before = (old or {}).get("figures", {}).get(name)
        if before is None:
            lines.append(f"{name:<{width}} {'':>12} {value:>12.4g} {'':>9} {unit}")
            continue
        change = (value - before["value"]) / abs(before["value"]) if before["value"] else float("nan")
        worse = change > 0.1 if figure["lower_is_better"] else change < -0.1
        flag = "  <-- worse" if worse else ""
        lines.append(f"{name:<{width}} {before['value']:>12.4g} {value:>12.4g} {100 * change:>+8.0f}% {unit}{flag}")
    return "\n".join(lines)


def _load(record: dict) -> str:
    return ", ".join(f"{v:.2f}" for v in record["machine"]["load_average"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="print a benchmark's figures beside a previous run's")
    parser.add_argument("new")
    parser.add_argument("old", nargs="?")
    args = parser.parse_args(argv)
    new = json.loads(Path(args.new).read_text())
    old = json.loads(Path(args.old).read_text()) if args.old and Path(args.old).is_file() else None
    print(compare(new, old))
    return 0


if __name__ == "__main__":
    sys.exit(main())
