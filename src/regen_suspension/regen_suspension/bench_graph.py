"""Graph benchmark: real-time factor of the whole graph at 1 kHz physics, against the reference.

Each configuration runs ``runs`` times (at least five by default) and its row is the
median: ``simulate`` composed (EventsExecutor, and SingleThreadedExecutor), composed with
``--record`` (the recorder in simulate, the default, which takes the per-block topics from
their publishers; in simulate taking every topic through DDS, ``--recorder subscribed``;
and ``--recorder process``), and
multi-process, unrecorded and recorded, in lockstep, each run in a process of its own so that
every run starts from a clean middleware; paced with the Rerun bridge attached, once. In
this process, in the same rounds, the reference closed loop without ROS
(:func:`~regen_suspension.closed_loop.run_closed_loop`) on the same scenario, the nodes'
defaults: each graph row's fraction of its median is what the middleware costs. The
rounds interleave the configurations, so that all of them see the same machine.

The graph's wall time runs from the first state block (start-up and discovery are not
counted); the reference's excludes the realisation of the road (built before the run by
the road node too).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

GRAPH_ROWS: dict[str, tuple[str, list[str]]] = {
    "composed": ("composed, lockstep (EventsExecutor)", ["--processes", "composed"]),
    "composed_single": (
        "composed, lockstep (SingleThreadedExecutor)",
        ["--processes", "composed", "--executor", "single"],
    ),
    "multi_process": ("multi-process, lockstep", ["--processes", "multi"]),
    "composed_record": (
        "composed, lockstep, recording (recorder process)",
        ["--processes", "composed", "--recorder", "process", "--record"],
    ),
    "composed_record_inline": (
        "composed, lockstep, recording in simulate",
        ["--processes", "composed", "--recorder", "inline", "--record"],
    ),
    "composed_record_subscribed": (
        "composed, lockstep, recording in simulate, every topic via DDS",
        ["--processes", "composed", "--recorder", "subscribed", "--record"],
    ),
    "multi_process_record": (
        "multi-process, lockstep, recording in simulate",
        ["--processes", "multi", "--record"],
    ),
}
"""Key → (row label, simulate options); ``--record`` gets a directory per run."""


RECORD_RATIOS: dict[str, tuple[str, str, str]] = {
    "record_ratio": ("composed_record", "composed", "composed, recorder process"),
    "record_inline_ratio": ("composed_record_inline", "composed", "composed, in simulate"),
    "record_subscribed_ratio": (
        "composed_record_subscribed",
        "composed",
        "composed, in simulate, every topic via DDS",
    ),
    "multi_record_ratio": ("multi_process_record", "multi_process", "multi-process"),
}
"""Ratio key → (recorded row, unrecorded row, label): what recording costs (goal >= 0.8)."""


def _simulate(extra: list[str], duration_s: float) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="regen_bench_") as tmp:
        out = Path(tmp) / "summary.json"
        if extra and extra[-1] == "--record":
            extra = [*extra, f"{tmp}/bag"]
        cmd = [
            sys.executable,
            "-m",
            "regen_suspension.simulate",
            "--duration",
            str(duration_s),
            "--quiet",
            "--summary-json",
            str(out),
            "--out",
            tmp,
            *extra,
        ]
        env = dict(os.environ)
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
        if not out.exists():
            raise RuntimeError(f"simulate {' '.join(extra)} failed:\n{res.stderr[-3000:]}")
        data: dict[str, Any] = json.loads(out.read_text())
        return data


def _closed_loop(duration_s: float) -> float:
    """Real-time factor of the reference closed loop on the nodes' default scenario."""
    import dataclasses

    from regen_suspension.closed_loop import run_closed_loop, scenario_from_params

    scenario = dataclasses.replace(scenario_from_params({}), duration_s=duration_s)
    # (warm first: this process loads the compiled kernels and designs the laws once)
    run_closed_loop(dataclasses.replace(scenario, duration_s=min(duration_s, 2.0)))
    t0 = time.perf_counter()
    scenario.road_source()  # what the road node does before the first block
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_closed_loop(scenario)
    return duration_s / (time.perf_counter() - t0 - build_s)


def _median(runs: list[dict[str, Any]], key: str) -> float:
    return float(statistics.median(float(r[key]) for r in runs))


def run(duration_s: float = 60.0, runs: int = 5) -> dict[str, float]:
    """Measure and print; returns the numbers (medians of ``runs`` runs each)."""
    graph: dict[str, list[dict[str, Any]]] = {key: [] for key in GRAPH_ROWS}
    core: list[float] = []
    for _ in range(runs):
        core.append(_closed_loop(duration_s))
        for key, (_, extra) in GRAPH_ROWS.items():
            graph[key].append(_simulate(extra, duration_s))
    with tempfile.TemporaryDirectory(prefix="regen_bench_rrd_") as tmp:
        paced = _simulate(
            ["--processes", "composed", "--time-mode", "paced", "--rerun", f"save:{tmp}/b.rrd"],
            min(duration_s, 20.0),
        )
    core_rtf = float(statistics.median(core))
    out: dict[str, float] = {"closed_loop_rtf": core_rtf, "runs": float(runs)}
    print(
        f"graph benchmark: {duration_s:g} s simulated, 1 kHz physics, the default scenario, "
        f"median of {runs} runs per row"
    )
    print(f"{'configuration':46s} {'RTF':>8s} {'msgs/sim-s':>11s} {'dropped':>8s} {'of ref':>8s}")
    rows = {key: (label, graph[key]) for key, (label, _) in GRAPH_ROWS.items()}
    rows["composed_paced"] = ("composed, paced 1×, Rerun bridge saving (1 run)", [paced])
    for key, (label, results) in rows.items():
        rtf = _median(results, "real_time_factor")
        published = _median(results, "messages_published") / _median(results, "sim_time_s")
        dropped = max(int(r["messages_dropped"]) for r in results)
        print(f"{label:46s} {rtf:8.1f} {published:11.0f} {dropped:8d} {rtf / core_rtf:8.3f}")
        out[f"{key}_rtf"] = rtf
        out[f"{key}_fraction_of_reference"] = rtf / core_rtf
        out[f"{key}_dropped"] = float(dropped)
        out["messages_per_sim_s"] = published
    print(f"{'reference closed loop (no ROS)':46s} {core_rtf:8.1f}")
    for key, results in (*graph.items(), ("closed_loop", [{"real_time_factor": c} for c in core])):
        print(
            f"  {key} runs: " + ", ".join(f"{float(r['real_time_factor']):.1f}" for r in results)
        )
    for key, (recorded, plain, label) in RECORD_RATIOS.items():
        out[key] = out[f"{recorded}_rtf"] / out[f"{plain}_rtf"]
        print(f"recording, {label}: median with / without {out[key]:.3f}")
    print(
        "goals: composed ≥ 25×, multi-process ≥ 8×, paced ≈ 1.0× with the bridge, 0 dropped; "
        "recording ≥ 0.8 of the composed speed"
    )
    return out


HISTORY_DESCRIPTION = (
    "The whole graph at 1 kHz physics on the default scenario: real-time factor of each "
    "configuration (median of the runs, each in a process of its own), its fraction of the "
    "reference closed loop without ROS measured in the same rounds, and the recorded run's "
    "speed against the unrecorded one (goal >= 0.8), composed with the recorder in its own "
    "process and in simulate's, and multi-process."
)
HISTORY_COLUMNS = ("configuration", "runs", "RTF", "of the reference", "dropped")


def history_rows(result: dict[str, float]) -> list[list[str]]:
    """The history's cells of one run, one row per configuration."""
    rows = [
        [
            "reference closed loop (no ROS)",
            f"{result['runs']:.0f}",
            f"{result['closed_loop_rtf']:.1f}",
            "1",
            "-",
        ]
    ]
    for key, (label, _) in GRAPH_ROWS.items():
        rows.append(
            [
                label,
                f"{result['runs']:.0f}",
                f"{result[f'{key}_rtf']:.1f}",
                f"{result[f'{key}_fraction_of_reference']:.3f}",
                f"{result[f'{key}_dropped']:.0f}",
            ]
        )
    for key, (_, _, label) in RECORD_RATIOS.items():
        runs, ratio = f"{result['runs']:.0f}", f"{result[key]:.3f}"
        rows.append([f"recorded / unrecorded, {label}", runs, ratio, "-", "-"])
    return rows
