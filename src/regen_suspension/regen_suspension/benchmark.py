"""``ros2 run regen_suspension benchmark {road,integrator,core,graph,bag,all}``.

Every benchmark runs its baseline and the project's method in the same process and prints
their ratio, so the numbers compare like with like on whatever machine runs them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from regen_suspension.cli import os_error_text, positive_count, positive_seconds


def build_parser() -> argparse.ArgumentParser:
    """The benchmark command line."""
    p = argparse.ArgumentParser(
        prog="benchmark",
        description="Speed benchmarks that print ratios against a baseline run in the same "
        "process: road generation (direct sum vs chirp-z), the integrator (solve_ivp RK45 vs "
        "the exact discretisation), the closed-loop core (compiled vs pure-Python kernels), "
        "the graph (real-time factor, composed and multi-process) "
        "and the bag writer (mcap library vs records packed by hand).",
    )
    p.add_argument(
        "which",
        nargs="?",
        default="all",
        choices=("road", "integrator", "core", "graph", "bag", "all"),
    )
    p.add_argument("--json", type=Path, help="write the measured numbers as JSON")
    p.add_argument(
        "--duration",
        type=positive_seconds,
        default=60.0,
        help="graph benchmark: simulated seconds per run",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="core benchmark: runs per kernel and scenario (alternating)",
    )
    p.add_argument(
        "--core-duration",
        type=float,
        default=120.0,
        help="core benchmark: simulated seconds of the default scenario",
    )
    p.add_argument(
        "--history",
        type=Path,
        default=Path("docs/results/benchmarks.md"),
        help="core benchmark: markdown file the run appends its medians to ('-': none)",
    )
    p.add_argument(
        "--runs",
        type=positive_count,
        default=5,
        help="graph benchmark: runs per configuration, each row their median (default 5)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the chosen benchmarks."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.json is not None:  # before the minutes of measuring, not after
        try:
            with args.json.open("a"):
                pass
        except OSError as exc:
            parser.error(f"argument --json: cannot write {os_error_text(exc)}")
    results: dict[str, Any] = {}
    if args.which in ("road", "all"):
        from regen_suspension import bench_road

        results["road"] = bench_road.run()
    if args.which in ("integrator", "all"):
        from regen_suspension import bench_integrator

        results["integrator"] = bench_integrator.run()
    if args.which in ("core", "all"):
        from regen_suspension import bench_core

        if args.repeats < 1 or not args.core_duration > 0.0:
            print("benchmark: --repeats must be >= 1 and --core-duration > 0 s", file=sys.stderr)
            return 2
        history = None if str(args.history) == "-" else args.history
        results["core"] = bench_core.run(args.repeats, args.core_duration, history)
    if args.which in ("graph", "all"):
        from regen_suspension import bench_graph

        try:
            results["graph"] = bench_graph.run(duration_s=args.duration, runs=args.runs)
        except ValueError as exc:  # a duration the scenario refuses (under one block)
            print(f"benchmark: error: graph: {exc}", file=sys.stderr)
            return 2
    if args.which in ("bag", "all"):
        from regen_suspension import bench_bag

        results["bag"] = bench_bag.run()
    if args.json is not None:
        try:
            args.json.write_text(json.dumps(results, indent=2, default=float) + "\n")
        except OSError as exc:
            print(f"benchmark: error: {os_error_text(exc)}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
