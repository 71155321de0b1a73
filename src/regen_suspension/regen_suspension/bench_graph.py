"""Graph benchmark: real-time factor of the whole graph at 1 kHz physics.

Runs ``simulate`` (each configuration in a process of its own, so that every run starts
from a clean middleware) composed and multi-process in lockstep, and paced with the
Rerun bridge attached, and in this process the reference closed loop without ROS: the
ratio graph / closed loop is the cost of the middleware. Prints the real-time factor,
the messages published per simulated second and the messages dropped.

The recorder's cost: composed runs with and without ``--record`` alternate, a few pairs,
so that both see the same machine; the ratio of their median real-time factors is what
recording costs the lockstep graph (goal: at least 0.8). The composed row is the median
of the runs without recording.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any


def _simulate(extra: list[str], duration_s: float) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="regen_bench_") as tmp:
        out = Path(tmp) / "summary.json"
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
    """Real-time factor of the reference closed loop (the same cores, no ROS)."""
    from regen_suspension.closed_loop import ClosedLoopScenario, run_closed_loop
    from regen_suspension.params import effective_params, installed_config
    from regen_suspension.simulate import DEFAULT_PARAMS_FILES

    # The same scenario as the graph runs: the installed defaults' block size and damper.
    files = [installed_config(n) for n in DEFAULT_PARAMS_FILES]
    road = effective_params(files, "road_profile_node")
    car = effective_params(files, "quarter_car_node")
    scenario = ClosedLoopScenario(
        duration_s=duration_s,
        dt_s=1.0 / float(road["physics_rate_hz"]),
        samples_per_block=round(float(road["physics_rate_hz"]) / float(road["exchange_rate_hz"])),
        mechanical_damping_ns_per_m=float(car["mechanical_damping"]),
    )
    # (warm first: this process loads the compiled kernels and designs the laws once)
    run_closed_loop(replace(scenario, duration_s=min(duration_s, 2.0)))
    t0 = time.perf_counter()
    run_closed_loop(scenario)
    return duration_s / (time.perf_counter() - t0)


def _median_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run with the median real-time factor (the lower one of an even count)."""
    return sorted(runs, key=lambda r: float(r["real_time_factor"]))[(len(runs) - 1) // 2]


def run(duration_s: float = 60.0, pairs: int = 3) -> dict[str, float]:
    """Measure and print; returns the numbers.

    Composed runs without and with ``--record`` alternate ``pairs`` times, so that both see
    the same machine; each of the two rows is its median run, and their ratio is what
    recording costs the lockstep graph.
    """
    rows: dict[str, tuple[str, dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory(prefix="regen_bench_rrd_") as tmp:
        plain: list[dict[str, Any]] = []
        recorded: list[dict[str, Any]] = []
        for i in range(pairs):
            plain.append(_simulate(["--processes", "composed"], duration_s))
            recorded.append(
                _simulate(["--processes", "composed", "--record", f"{tmp}/bag_{i}"], duration_s)
            )
        rows["composed"] = (
            f"composed, lockstep (EventsExecutor), median of {pairs}",
            _median_run(plain),
        )
        rows["composed_single"] = (
            "composed, lockstep (SingleThreadedExecutor)",
            _simulate(["--processes", "composed", "--executor", "single"], duration_s),
        )
        rows["multi_process"] = (
            "multi-process, lockstep",
            _simulate(["--processes", "multi"], duration_s),
        )
        rows["composed_paced"] = (
            "composed, paced 1×, Rerun bridge saving",
            _simulate(
                [
                    "--processes",
                    "composed",
                    "--time-mode",
                    "paced",
                    "--rerun",
                    f"save:{tmp}/bench.rrd",
                ],
                min(duration_s, 20.0),
            ),
        )
        rows["composed_record"] = (
            f"composed, lockstep, recording, median of {pairs}",
            _median_run(recorded),
        )
    core_rtf = _closed_loop(duration_s)
    print(f"graph benchmark: {duration_s:g} s simulated, 1 kHz physics, default exchange rates")
    print(f"{'configuration':46s} {'RTF':>8s} {'msgs/sim-s':>11s} {'dropped':>8s} {'vs core':>8s}")
    out: dict[str, float] = {"closed_loop_rtf": core_rtf}
    for key, (name, d) in rows.items():
        rtf = float(d["real_time_factor"])
        mps = float(d.get("messages_published", 0)) / float(d["sim_time_s"])
        print(
            f"{name:46s} {rtf:8.1f} {mps:11.0f} {d['messages_dropped']:8d} {rtf / core_rtf:8.3f}"
        )
        out[f"{key}_rtf"] = rtf
        out[f"{key}_dropped"] = float(d["messages_dropped"])
        out["messages_per_sim_s"] = mps
    print(f"{'reference closed loop (no ROS)':46s} {core_rtf:8.1f}")
    out["record_ratio"] = out["composed_record_rtf"] / out["composed_rtf"]
    print(
        f"recording, {pairs} alternating pairs of composed runs: without "
        + ", ".join(f"{float(r['real_time_factor']):.1f}" for r in plain)
        + "; with "
        + ", ".join(f"{float(r['real_time_factor']):.1f}" for r in recorded)
        + f"; median ratio with/without recording {out['record_ratio']:.3f}"
    )
    print(
        "goals: composed ≥ 20×, multi-process ≥ 5×, paced ≈ 1.0× with the bridge, 0 dropped; "
        "recording ≥ 0.8 of the composed speed"
    )
    return out
