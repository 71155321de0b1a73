"""Sweep benchmark: the study engine's throughput with 1 and 2 workers, and its overhead.

In one process, on the same cells (the default road, class C at 60 km/h, ``cells``
realisations of ``duration_s`` each, the cells of a sweep), in ``rounds`` rounds whose
order rotates so that a shared machine's load falls on each alike:

* **direct**: :func:`~regen_suspension.study.evaluate.evaluate` called in this process
  one cell after the other (the closed loop and its figures, no engine);
* **1 worker**: the same cells through the engine on an embedded one-worker cluster;
* **2 workers**: the same on a two-worker cluster.

Each cluster is started (and its workers warmed) before its timing and closed after it,
so that only one runs at a time. It prints the
median cells per second of each, the speed-up of two workers over one (goal ≥ 1.8×), the
engine's overhead per cell against the direct calls (goal < 5 % for 60 s cells), whether
every figure of every cell is the same to the bit in all three, and an on-paper
projection of a 10,000-cell study on a 64-core cluster from the measured cell cost.
"""

from __future__ import annotations

import contextlib
import os
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

from regen_suspension.closed_loop import scenario_from_params
from regen_suspension.study.engine import TASK_TARGET_S, Engine
from regen_suspension.study.evaluate import CellOutcome, evaluate, warm
from regen_suspension.study.spec import Cell, MixEntry, Runs

GOAL_SPEEDUP = 1.8
"""Two workers against one."""
GOAL_OVERHEAD = 0.05
"""The engine's time per cell beyond the direct call, relative to it (60 s cells)."""
_WORKERS = {"1 worker": 1, "2 workers": 2}
_NAMES = ("direct", *_WORKERS)
PROJECTION_CELLS = 10_000
PROJECTION_CORES = 64


def bench_cells(cells: int, duration_s: float) -> list[Cell]:
    """``cells`` realisations of the default road (class C, 60 km/h), as sweep cells."""
    runs = Runs(
        mix=(MixEntry("C", 60.0, 1.0),),
        seeds=cells,
        seed_base=7,
        common_roads=True,
        duration_s=duration_s,
        settle_s=min(2.0, 0.5 * duration_s),
        fixed=(),
    )
    return runs.cells(())


def refusal(cells: int, duration_s: float) -> str | None:
    """Why the benchmark cannot run ``cells`` cells of ``duration_s`` (None if it can)."""
    if cells < 2:
        return f"--sweep-cells = {cells}: at least 2 (a cell for each of the two workers)"
    try:
        scenario_from_params(bench_cells(1, duration_s)[0].node_params())
    except ValueError as exc:  # the scenario's own refusal (under one block, too long)
        return f"--sweep-duration = {duration_s:g} s: {exc}"
    return None


Runner = Callable[[Sequence[Cell]], tuple[list[CellOutcome], float]]
"""Runs the cells; returns their outcomes and the CPU time all its processes spent (s)."""


def _direct(jobs: Sequence[Cell]) -> tuple[list[CellOutcome], float]:
    cpu = time.process_time()
    out = [evaluate(c) for c in jobs]
    return out, time.process_time() - cpu


def _engine(engine: Engine) -> Runner:
    def cpu_now() -> float:
        # This process holds the scheduler, the client and the nannies; then the workers.
        return time.process_time() + sum(engine.client.run(time.process_time).values())

    def run(jobs: Sequence[Cell]) -> tuple[list[CellOutcome], float]:
        cpu = cpu_now()
        out: dict[int, Any] = dict(engine.stream(evaluate, jobs, "bench"))
        return [out[i] for i in range(len(jobs))], cpu_now() - cpu

    return run


def _same(a: Sequence[CellOutcome], b: Sequence[CellOutcome]) -> bool:
    return all(x.status == y.status and x.metrics == y.metrics for x, y in zip(a, b, strict=True))


def run(cells: int = 64, duration_s: float = 60.0, rounds: int = 3) -> dict[str, Any]:
    """Run the benchmark, print its table, return the numbers.

    Args:
        cells: Cells per measurement.
        duration_s: Simulated time per cell (s).
        rounds: Rounds of the three measurements (medians are reported).
    """
    jobs = bench_cells(cells, duration_s)
    load = os.getloadavg()[0]
    print(
        f"benchmark sweep: {cells} cells of {duration_s:g} s (class C, 60 km/h), "
        f"{rounds} round(s); load average {load:.2f} on {os.cpu_count()} CPU(s) at the start"
    )
    warm()
    quiet: Callable[[str], None] = lambda _text: None  # noqa: E731
    times: dict[str, list[float]] = {"direct": [], "1 worker": [], "2 workers": []}
    cpu: dict[str, list[float]] = {k: [] for k in times}
    gaps: list[float] = []
    results: dict[str, list[CellOutcome]] = {k: [] for k in times}
    # One cluster at a time: an idle cluster's event loops would take CPU from the other.
    for r in range(rounds):
        for name in _NAMES[r % 3 :] + _NAMES[: r % 3]:
            with contextlib.ExitStack() as stack:
                runner: Runner = _direct
                if name != "direct":
                    engine = Engine(workers=_WORKERS[name], dashboard_port=None, echo=quiet)
                    runner = _engine(stack.enter_context(engine))
                    runner(jobs[: 2 * _WORKERS[name]])  # warm, as this process is
                start = time.perf_counter()
                outcomes, spent = runner(jobs)
                times[name].append(time.perf_counter() - start)
            cpu[name].append((spent - sum(o.cpu_s for o in outcomes)) / cells)
            if name == "1 worker":  # one worker runs the cells one after the other
                gaps.append((times[name][-1] - sum(o.compute_s for o in outcomes)) / cells)
            results[name] += outcomes
    rate = {k: cells / statistics.median(v) for k, v in times.items()}
    direct_cell = 1.0 / rate["direct"]
    one_cell = 1.0 / rate["1 worker"]
    overhead_s = one_cell - direct_cell
    overhead = overhead_s / direct_cell
    speedup = rate["2 workers"] / rate["1 worker"]
    identical = _same(results["direct"], results["1 worker"]) and _same(
        results["direct"], results["2 workers"]
    )
    gap = statistics.median(gaps)
    cell_cpu = {k: statistics.median(o.cpu_s for o in v) for k, v in results.items()}
    around = {k: statistics.median(v) for k, v in cpu.items()}
    print()
    print("| run | cells/s (median) | s per cell | spread of the rounds (s) |")
    print("|---|---|---|---|")
    for k, v in times.items():
        print(
            f"| {k} | {rate[k]:.3f} | {1 / rate[k]:.4f} | "
            f"{min(v) / cells:.4f}-{max(v) / cells:.4f} |"
        )
    print()
    verdict = "met" if speedup >= GOAL_SPEEDUP else "NOT met"
    print(f"2 workers / 1 worker: {speedup:.2f}× (goal ≥ {GOAL_SPEEDUP}×: {verdict})")
    verdict = "met" if overhead < GOAL_OVERHEAD else "NOT met"
    print(
        f"engine overhead per cell against the direct call: {1e3 * overhead_s:+.1f} ms, "
        f"{100 * overhead:+.2f} % (goal < {100 * GOAL_OVERHEAD:g} % for 60 s cells: {verdict})"
    )
    print(
        f"  of which the engine's time between two cells in the worker (task in, result out): "
        f"{1e3 * gap:.1f} ms ({100 * gap / direct_cell:.2f} %); the rest is the cell itself "
        f"running slower or faster there: its thread's CPU time {cell_cpu['1 worker']:.4f} s in "
        f"a worker, {cell_cpu['direct']:.4f} s here (medians over every cell; other load on "
        "a shared machine moves both)"
    )
    cpu_overhead = (
        cell_cpu["1 worker"] + around["1 worker"] - cell_cpu["direct"] - around["direct"]
    ) / (cell_cpu["direct"] + around["direct"])
    print(
        f"  CPU of the engine's processes beyond the cells, per cell: 1 worker "
        f"{1e3 * around['1 worker']:.1f} ms, 2 workers {1e3 * around['2 workers']:.1f} ms "
        f"(direct {1e3 * around['direct']:.1f} ms); in CPU time the engine costs "
        f"{100 * cpu_overhead:+.2f} % per cell"
    )
    print(f"every figure of every cell the same to the bit in all three runs: {identical}")
    eff = min(1.0, speedup / 2.0)
    hours = PROJECTION_CELLS * one_cell / (PROJECTION_CORES * eff) / 3600.0
    print(
        f"projection: {PROJECTION_CELLS} cells of {duration_s:g} s on {PROJECTION_CORES} "
        f"single-threaded workers = {PROJECTION_CELLS} × {one_cell:.3f} s / "
        f"({PROJECTION_CORES} × {eff:.2f} parallel efficiency) = {60 * hours:.1f} min "
        f"({PROJECTION_CORES / one_cell:.0f} cells/s, in tasks of about "
        f"{max(one_cell, TASK_TARGET_S):.1f} s: "
        f"{PROJECTION_CORES / max(one_cell, TASK_TARGET_S):.0f} tasks/s for the scheduler; "
        f"one machine with these 2 workers: {PROJECTION_CELLS / rate['2 workers'] / 3600:.1f} h)"
    )
    return {
        "cells": cells,
        "duration_s": duration_s,
        "rounds": rounds,
        "load_average": load,
        "cells_per_s": rate,
        "seconds": times,
        "speedup_2_over_1": speedup,
        "overhead_s_per_cell": overhead_s,
        "overhead_fraction": overhead,
        "cell_cpu_s": cell_cpu,
        "dispatch_gap_s_per_cell": gap,
        "cpu_around_cells_s_per_cell": around,
        "cpu_overhead_fraction": cpu_overhead,
        "identical": identical,
        "projection_minutes": 60.0 * hours,
    }


HISTORY_DESCRIPTION = (
    "The design-study engine: cells of the closed loop per second called directly, on an "
    "embedded Dask cluster of 1 and of 2 workers (medians of the rounds, one process), the "
    "engine's overhead per cell against the direct call, and the projection of 10^4 cells "
    "on 64 workers."
)
HISTORY_COLUMNS = (
    "cells x duration",
    "direct (cells/s)",
    "1 worker (cells/s)",
    "2 workers (cells/s)",
    "2 / 1",
    "overhead per cell",
    "identical",
    "64-core projection (min)",
)


def history_rows(result: dict[str, Any]) -> list[list[str]]:
    """The history's cells of one run."""
    rate = result["cells_per_s"]
    return [
        [
            f"{result['cells']} x {result['duration_s']:g} s",
            f"{rate['direct']:.2f}",
            f"{rate['1 worker']:.2f}",
            f"{rate['2 workers']:.2f}",
            f"{result['speedup_2_over_1']:.2f}",
            f"{100 * result['overhead_fraction']:+.1f} %",
            "yes" if result["identical"] else "NO",
            f"{result['projection_minutes']:.1f}",
        ]
    ]
