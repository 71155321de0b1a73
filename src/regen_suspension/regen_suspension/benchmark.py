"""``ros2 run regen_suspension benchmark {road,integrator,core,graph,bag,sweep,all}``.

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

from regen_suspension import bench_history
from regen_suspension.cli import os_error_text, positive_count, positive_seconds


def build_parser() -> argparse.ArgumentParser:
    """The benchmark command line."""
    p = argparse.ArgumentParser(
        prog="benchmark",
        description="Speed benchmarks that print ratios against a baseline run in the same "
        "process: road generation (direct sum vs chirp-z), the integrator (solve_ivp RK45 vs "
        "the exact discretisation), the closed-loop core (compiled vs pure-Python kernels), "
        "the graph (real-time factor, composed and multi-process), "
        "the bag writer (mcap library vs records packed by hand) "
        "and the study engine (cells per second with 1 and 2 workers, overhead per cell "
        "against calling the closed loop directly).",
    )
    p.add_argument(
        "which",
        nargs="?",
        default="all",
        choices=("road", "integrator", "core", "graph", "bag", "sweep", "all"),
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
        help="markdown file each benchmark appends its medians to, in its own section "
        "(default docs/results/benchmarks.md; '-': none)",
    )
    p.add_argument(
        "--runs",
        type=positive_count,
        default=5,
        help="graph benchmark: runs per configuration, each row their median (default 5)",
    )
    p.add_argument(
        "--sweep-cells",
        type=positive_count,
        default=64,
        help=(
            "sweep benchmark: cells per measurement (at least 2, default 64: a 60 s cell "
            "takes some 50 ms, and 16 were less than one of the engine's 1 s tasks)"
        ),
    )
    p.add_argument(
        "--sweep-duration",
        type=positive_seconds,
        default=60.0,
        help="sweep benchmark: simulated seconds per cell (default 60)",
    )
    p.add_argument(
        "--sweep-rounds",
        type=positive_count,
        default=3,
        help="sweep benchmark: rounds, the medians reported (default 3)",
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
    if args.which in ("sweep", "all"):  # before the other benchmarks' minutes
        from regen_suspension import bench_sweep

        reason = bench_sweep.refusal(args.sweep_cells, args.sweep_duration)
        if reason is not None:
            print(f"benchmark: error: sweep: {reason}", file=sys.stderr)
            return 2
    results: dict[str, Any] = {}
    history = None if str(args.history) == "-" else args.history

    def keep(name: str, module: Any, result: Any) -> None:
        results[name] = result
        if history is not None:
            rows = module.history_rows(result)
            bench_history.append(
                history, name, module.HISTORY_DESCRIPTION, module.HISTORY_COLUMNS, rows, load
            )
            print(f"history: {history} ({name})")

    load = bench_history.load()
    if args.which in ("road", "all"):
        from regen_suspension import bench_road

        keep("road", bench_road, bench_road.run())
    if args.which in ("integrator", "all"):
        from regen_suspension import bench_integrator

        keep("integrator", bench_integrator, bench_integrator.run())
    if args.which in ("core", "all"):
        from regen_suspension import bench_core

        if args.repeats < 1 or not args.core_duration > 0.0:
            print("benchmark: --repeats must be >= 1 and --core-duration > 0 s", file=sys.stderr)
            return 2
        results["core"] = bench_core.run(args.repeats, args.core_duration, history)
    if args.which in ("graph", "all"):
        from regen_suspension import bench_graph

        try:
            graph = bench_graph.run(duration_s=args.duration, runs=args.runs)
        except ValueError as exc:  # a duration the scenario refuses (under one block)
            print(f"benchmark: error: graph: {exc}", file=sys.stderr)
            return 2
        keep("graph", bench_graph, graph)
    if args.which in ("bag", "all"):
        from regen_suspension import bench_bag

        keep("bag", bench_bag, bench_bag.run())
    if args.which in ("sweep", "all"):
        from regen_suspension import bench_sweep

        sweep = bench_sweep.run(args.sweep_cells, args.sweep_duration, args.sweep_rounds)
        keep("sweep", bench_sweep, sweep)
    if args.json is not None:
        try:
            args.json.write_text(json.dumps(results, indent=2, default=float) + "\n")
        except OSError as exc:
            print(f"benchmark: error: {os_error_text(exc)}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
