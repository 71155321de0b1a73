"""Core benchmark: the closed loop on its compiled kernels against the Python reference.

Runs :func:`~regen_suspension.closed_loop.run_closed_loop` with ``kernel="reference"`` (the
pure-Python and numpy cores the compiled ones were checked against: today's speed) and
``kernel="compiled"`` alternately, several times each, on

* the default scenario (the installed params files: class C at 60 km/h, 1 kHz physics,
  20 blocks of 50 samples per simulated second; 120 s);
* an adaptive run whose mode switches, B → D → B at 60 km/h (70 s);
* a cell of ``study control`` at its defaults (60 s, the nodes' timing, adaptive, class C
  at 60 km/h);

and prints the median real-time factor of each (CPU time of this process, so that other
load on a shared machine counts less; wall time beside it), the spread (min-max), their
ratio, and the largest relative difference between the two kernels' summary figures. Each
run appends its medians to a markdown history (``--history``), with the machine, the date
and the load.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from regen_graph.contract import Mode
from regen_graph.kernels import COMPILED, REFERENCE, Kernel
from regen_suspension import bench_history
from regen_suspension.closed_loop import (
    ClosedLoopResult,
    ClosedLoopScenario,
    run_closed_loop,
    scenario_from_params,
)
from regen_suspension.study import control
from road_profile_node.drive import RoughnessSchedule
from road_profile_node.iso8608 import phi0_for_class

BEFORE_RTF = 26.0
"""The closed loop's real-time factor on the default scenario before its cores were
compiled (its pure-Python cores of the time, in one run of ``benchmark graph`` on the 2-core
machine; those cores are gone: the reference kernels here are the oracle they were
checked against, inside today's faster loop)."""
GOAL_RTF = max(1000.0, 40.0 * BEFORE_RTF)
"""The compiled default scenario's goal (real-time factor): 1000×, and 40× the speed
before the compiled cores."""


@dataclass(frozen=True)
class Case:
    """A scenario of the benchmark.

    Attributes:
        key: Short name (JSON key).
        label: What the row says.
        scenario: The run.
    """

    key: str
    label: str
    scenario: ClosedLoopScenario


def default_scenario(duration_s: float = 120.0) -> ClosedLoopScenario:
    """The default scenario of ``simulate``: the nodes' own defaults, ``duration_s`` long."""
    return replace(scenario_from_params({}), duration_s=duration_s)


def switching_scenario() -> ClosedLoopScenario:
    """B → D → B at 60 km/h: regenerative, active, regenerative (tests/unit/test_closed_loop)."""
    v = 60.0 / 3.6
    schedule = RoughnessSchedule(
        (0.0, 20.0 * v, 45.0 * v),
        (phi0_for_class("B"), phi0_for_class("D"), phi0_for_class("B")),
    )
    return ClosedLoopScenario(road_class="B", duration_s=70.0, schedule=schedule, seed=2)


def cases(duration_s: float = 120.0) -> list[Case]:
    """The benchmark's scenarios."""
    default = default_scenario(duration_s)
    cell = ClosedLoopScenario(duration_s=control.DEFAULT_DURATION_S)
    return [
        Case("default", f"default scenario ({_shape(default)})", default),
        Case("switching", "adaptive B -> D -> B (70 s)", switching_scenario()),
        Case("control_cell", f"study control cell ({_shape(cell)})", cell),
    ]


def _shape(sc: ClosedLoopScenario) -> str:
    return f"{sc.duration_s:g} s, {sc.samples_per_block}-sample blocks"


def summary_figures(result: ClosedLoopResult) -> dict[str, float]:
    """Every summary figure of a run: its totals and the figures of merit."""
    numbers = {k: float(v) for k, v in result.summary().items() if not isinstance(v, str)}
    return {
        **numbers,
        "final_mode_code": float(Mode.from_label(result.summary()["final_mode"])),
        "aw_rms_mps2": result.aw_rms_mps2(),
        "tyre_load_rms_rel": result.tyre_load_rms_rel(),
        "travel_rms_m": result.travel_rms_m(),
        "travel_peak_m": result.travel_peak_m(),
    }


def largest_relative_difference(a: dict[str, float], b: dict[str, float]) -> float:
    """The largest |a − b| / |b| over the figures (|a − b| where b = 0)."""
    worst = 0.0
    for key, ref in b.items():
        diff = abs(a[key] - ref)
        worst = max(worst, diff / abs(ref) if ref != 0.0 else diff)
    return worst


def _timed(run: Callable[[], ClosedLoopResult]) -> tuple[float, float, ClosedLoopResult]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = run()
    return time.perf_counter() - wall, time.process_time() - cpu, result


def measure(case: Case, repeats: int) -> dict[str, Any]:
    """Alternate reference and compiled runs of a case; medians, spreads and agreement."""
    sc = case.scenario
    kernels: tuple[Kernel, Kernel] = (REFERENCE, COMPILED)
    for kernel in kernels:  # warm: compiled kernels, designs, road plans
        run_closed_loop(replace(sc, duration_s=2.0), kernel)
    cpu: dict[str, list[float]] = {k: [] for k in kernels}
    wall: dict[str, list[float]] = {k: [] for k in kernels}
    figures: dict[str, dict[str, float]] = {}
    for _ in range(repeats):
        for kernel in kernels:
            w, c, result = _timed(lambda k=kernel: run_closed_loop(sc, k))  # type: ignore[misc]
            wall[kernel].append(w)
            cpu[kernel].append(c)
            figures[kernel] = summary_figures(result)
    sim = sc.blocks * sc.samples_per_block * sc.dt_s
    out: dict[str, Any] = {"sim_time_s": sim}
    for kernel in kernels:
        rtf = sorted(sim / c for c in cpu[kernel])
        out[f"{kernel}_rtf"] = statistics.median(rtf)
        out[f"{kernel}_rtf_min"] = rtf[0]
        out[f"{kernel}_rtf_max"] = rtf[-1]
        out[f"{kernel}_wall_rtf"] = statistics.median(sim / w for w in wall[kernel])
        out[f"{kernel}_us_per_block"] = 1e6 * statistics.median(cpu[kernel]) / sc.blocks
    out["ratio"] = out["compiled_rtf"] / out["reference_rtf"]
    out["max_rel_difference"] = largest_relative_difference(figures[COMPILED], figures[REFERENCE])
    return out


def _stage_steps() -> list[tuple[str, type, str]]:
    """(what, class, method) of each stage's per-block step in the reference loop."""
    from boost_converter_node.stage import ConverterStage
    from harvest_controller.stage import ControllerStage
    from quarter_car_node.stage import CarStage
    from road_profile_node.drive import RoadBlockSource

    return [
        ("road (its chirp-z transforms)", RoadBlockSource, "block"),
        ("car", CarStage, "step"),
        ("controller", ControllerStage, "step"),
        ("converter (power chain)", ConverterStage, "step"),
    ]


def _kernels() -> dict[str, tuple[Any, str]]:
    """The compiled kernel of each stage: (its module, its name), by the stage's label."""
    from boost_converter_node import chain_kernel
    from harvest_controller import roughness_kernel
    from quarter_car_node import car_kernel

    return {
        "car": (car_kernel, "step_into"),
        "controller": (roughness_kernel, "update_speeds"),
        "converter (power chain)": (chain_kernel, "process_block"),
    }


def stage_split(scenario: ClosedLoopScenario, repeats: int = 5) -> list[dict[str, Any]]:
    """Where a block's time goes: each stage's step, and its kernel, in the compiled loop.

    A stage's cost is the loop's CPU time less the loop's with that stage's step replaced
    by a replay of what it returned in a recorded run (so its memory traffic and the
    processor's caches count, as they do in the loop); its kernel's is the time inside
    the kernel's calls, timed around each in one more run. Medians of ``repeats`` runs.
    """

    def loop_time() -> float:
        times = []
        for _ in range(repeats):
            start = time.process_time()
            run_closed_loop(scenario)
            times.append(time.process_time() - start)
        return statistics.median(times) / scenario.blocks

    run_closed_loop(scenario)  # warm
    base = loop_time()
    rows = []
    kernels = _kernels()
    for label, cls, name in _stage_steps():
        original = getattr(cls, name)
        returned: list[Any] = []

        def record(self: Any, *args: Any, _f: Any = original, _out: Any = returned) -> Any:
            value = _f(self, *args)
            _out.append(value)
            return value

        kernel_s = 0.0
        try:
            setattr(cls, name, record)
            if label in kernels:
                module, kname = kernels[label]
                compiled = getattr(module, kname)

                def timed(*args: Any, _k: Any = compiled) -> Any:
                    nonlocal kernel_s
                    start = time.perf_counter()
                    value = _k(*args)
                    kernel_s += time.perf_counter() - start
                    return value

                setattr(module, kname, timed)
                try:
                    run_closed_loop(scenario)
                finally:
                    setattr(module, kname, compiled)
            else:
                run_closed_loop(scenario)
            replay: list[Any] = []

            def replayed(self: Any, *args: Any, _r: Any = replay) -> Any:
                return next(_r[0])

            setattr(cls, name, replayed)
            times = []
            for _ in range(repeats):
                replay[:] = [iter(returned)]
                start = time.process_time()
                run_closed_loop(scenario)
                times.append(time.process_time() - start)
        finally:
            setattr(cls, name, original)
        step = base - statistics.median(times) / scenario.blocks
        rows.append(
            {
                "stage": label,
                "step_us": 1e6 * step,
                "kernel_us": 1e6 * kernel_s / scenario.blocks if label in kernels else None,
            }
        )
    rows.append(
        {"stage": "the loop's block (all of it)", "step_us": 1e6 * base, "kernel_us": None}
    )
    return rows


HISTORY_DESCRIPTION = (
    "The closed loop without ROS: real-time factors from the CPU time of the benchmark's "
    "process, median [min-max] over the repeats, the pure-Python reference kernels and the "
    "compiled ones alternating in one process; the largest relative difference of the run's "
    "figures between them."
)
HISTORY_COLUMNS = (
    "case",
    "reference RTF",
    "compiled RTF",
    "ratio",
    "compiled us/block",
    "max rel. difference",
)


def history_rows(rows: dict[str, dict[str, Any]], labels: dict[str, str]) -> list[list[str]]:
    """The history's cells of one run, one row per case."""
    out = []
    for key, r in rows.items():
        ref = (
            f"{r['reference_rtf']:.0f} [{r['reference_rtf_min']:.0f}-{r['reference_rtf_max']:.0f}]"
        )
        com = f"{r['compiled_rtf']:.0f} [{r['compiled_rtf_min']:.0f}-{r['compiled_rtf_max']:.0f}]"
        out.append(
            [
                labels[key],
                ref,
                com,
                f"{r['ratio']:.1f}",
                f"{r['compiled_us_per_block']:.1f}",
                f"{r['max_rel_difference']:.1e}",
            ]
        )
    return out


def run(
    repeats: int = 5,
    duration_s: float = 120.0,
    history: Path | None = bench_history.DEFAULT_HISTORY,
) -> dict[str, Any]:
    """Measure, print and record; returns the numbers by case."""
    load = bench_history.load()
    chosen = cases(duration_s)
    rows = {case.key: measure(case, repeats) for case in chosen}
    labels = {case.key: case.label for case in chosen}
    print(
        f"core benchmark: {bench_history.machine()}, load {load}, {repeats} runs per kernel, "
        "alternating"
    )
    print(
        f"{'case':46s} {'reference RTF':>16s} {'compiled RTF':>18s} {'ratio':>7s} "
        f"{'us/block':>9s} {'max rel diff':>12s}"
    )
    for key, r in rows.items():
        print(
            f"{labels[key]:46s} {r['reference_rtf']:7.0f} [{r['reference_rtf_min']:.0f}-"
            f"{r['reference_rtf_max']:.0f}] {r['compiled_rtf']:7.0f} [{r['compiled_rtf_min']:.0f}-"
            f"{r['compiled_rtf_max']:.0f}] {r['ratio']:7.1f} {r['compiled_us_per_block']:9.1f} "
            f"{r['max_rel_difference']:12.1e}"
        )
    d = rows["default"]
    met = d["compiled_rtf"] >= GOAL_RTF
    print(
        f"RTF from CPU time (wall time: reference {d['reference_wall_rtf']:.0f}, compiled "
        f"{d['compiled_wall_rtf']:.0f} on the default scenario). Goal on the default "
        f"scenario: >= {GOAL_RTF:.0f}x real time (1000x, and 40x the {BEFORE_RTF:.0f}x "
        f"before the compiled cores): {'met' if met else 'not met'}, "
        f"{d['compiled_rtf'] / BEFORE_RTF:.0f}x that speed"
    )
    split = stage_split(chosen[0].scenario, repeats)
    print(f"where a block of the compiled {labels['default']} goes (CPU µs, by replay):")
    for r in split:
        kernel = "" if r["kernel_us"] is None else f", its kernel {r['kernel_us']:.1f}"
        print(f"  {r['stage']:40s} {r['step_us']:6.1f}{kernel}")
    if history is not None:
        bench_history.append(
            history, "core", HISTORY_DESCRIPTION, HISTORY_COLUMNS, history_rows(rows, labels), load
        )
        print(f"history: {history}")
    return {
        **rows,
        "stages": split,
        "load": load,
        "machine": bench_history.machine(),
        "goals_met": float(met),
    }


if __name__ == "__main__":
    run(history=None)
