"""The installed ``study sweep`` / ``study optimise``: bad specs, a killed study, a design run.

Everything runs as ``ros2 run regen_suspension study`` would start it: the installed
executable, its embedded Dask cluster on 127.0.0.1.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest

pytestmark = pytest.mark.e2e

KILL_SPEC = """
duration_s: 30.0
settle_s: 1.0
seeds: {count: 3, base: 2}
mix:
  - {road_class: C, speed_kmh: 60, weight: 2}
  - {road_class: D, speed_kmh: 40, weight: 1}
controller: {strategy: regen}
parameters:
  boost_converter_node.machine_constant_n_per_a: [20.0, 35.0, 50.0, 65.0]
"""

OPTIMISE_SPEC = """
duration_s: 2.0
settle_s: 0.5
mix:
  - {road_class: C, speed_kmh: 60}
controller: {strategy: regen, preference: comfort}
parameters:
  boost_converter_node.machine_constant_n_per_a: {low: 15.0, high: 70.0}
  quarter_car_node.mechanical_damping: {low: 0.0, high: 600.0}
constraints: {travel_peak_max_m: 0.2}
trials: 4
batch: 4
sampler: {method: random, seed: 2}
"""


def study_exe(install_dir: Path) -> str:
    return str(install_dir / "regen_suspension" / "lib" / "regen_suspension" / "study")


def run(cmd: list[str], timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)


@pytest.mark.parametrize(
    ("entry", "expected"),
    [
        (
            "quarter_car_node.k1: [20000.0, -1.0]",
            "study sweep: error: quarter_car_node.k1 = -1.0 is out of range: "
            "allowed a finite number in (0, 1e+08] N/m",
        ),
        (
            "quarter_car_node.spring: [1.0]",
            "study sweep: error: unknown parameter 'quarter_car_node.spring': "
            "quarter_car_node has c1, c2, k1, k2, m1, m2, mechanical_damping, state_decimation",
        ),
        (
            "boost_converter_node.machine_constant_n_per_a: []",
            "study sweep: error: parameters: boost_converter_node.machine_constant_n_per_a is "
            "empty: give at least one value (allowed a finite number >= 0 N/A)",
        ),
    ],
)
def test_a_bad_spec_fails_before_any_work(
    install_dir: Path, tmp_path: Path, entry: str, expected: str
) -> None:
    spec = tmp_path / "bad.yaml"
    spec.write_text(
        KILL_SPEC.replace(
            "boost_converter_node.machine_constant_n_per_a: [20.0, 35.0, 50.0, 65.0]", entry
        )
    )
    out = tmp_path / "out"
    res = run([study_exe(install_dir), "sweep", "--spec", str(spec), "--out", str(out)])
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [expected]
    assert res.stdout == ""
    assert not out.exists()  # nothing started, nothing written


def _cell_lines(journal: Path) -> int:
    try:
        return max(0, len(journal.read_text(encoding="utf-8").splitlines()) - 1)
    except FileNotFoundError:
        return 0


@pytest.mark.slow  # three sweeps of 24 cells of 30 s: about 20 s on 2 cores
def test_a_killed_sweep_loses_only_its_cells_in_flight(install_dir: Path, tmp_path: Path) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text(KILL_SPEC)
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    cmd = [study_exe(install_dir), "sweep", "--spec", str(spec), "--no-progress"]
    proc = subprocess.Popen(
        [*cmd, "--out", str(killed), "--workers", "2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    journal = killed / "cells.jsonl"
    deadline = time.monotonic() + 240.0
    while _cell_lines(journal) < 5 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[1]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    done = _cell_lines(journal)
    assert 5 <= done < 24
    # Its workers go with it (they lose their nanny), leaving nothing running.
    pids = {
        int(json.loads(x)["worker"].rsplit(":", 1)[1])
        for x in journal.read_text().splitlines()[1:]
    }
    assert len(pids) == 2
    deadline = time.monotonic() + 30.0
    while any(psutil.pid_exists(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(psutil.pid_exists(p) for p in pids)
    # The same command resumes: only the missing cells run.
    resumed = run([*cmd, "--out", str(killed), "--workers", "2"])
    assert resumed.returncode == 0, resumed.stderr
    assert f"= 24 cells of 30 s; {done} done before, {24 - done} to run" in resumed.stderr
    assert _cell_lines(journal) == 24
    # Against a run that was never killed, on one worker: the same rows.
    uninterrupted = run([*cmd, "--out", str(whole), "--workers", "1"])
    assert uninterrupted.returncode == 0, uninterrupted.stderr
    assert "0 done before, 24 to run" in uninterrupted.stderr
    assert "engine: dashboard at http://127.0.0.1:" in uninterrupted.stderr
    for stem in ("cells", "designs"):
        a, b = (pq.read_table(d / f"{stem}.parquet") for d in (killed, whole))
        assert a.equals(b), stem
        assert (killed / f"{stem}.csv").read_bytes() == (whole / f"{stem}.csv").read_bytes()
    summary = (whole / "summary.md").read_text()
    assert "| C | 60 | 66.7 % |" in summary and "| D | 40 | 33.3 % |" in summary


@pytest.mark.ros
def test_a_chosen_design_runs_in_simulate(install_dir: Path, tmp_path: Path) -> None:
    spec = tmp_path / "o.yaml"
    spec.write_text(OPTIMISE_SPEC)
    out = tmp_path / "out"
    res = run([study_exe(install_dir), "optimise", "--spec", str(spec), "--out", str(out)])
    assert res.returncode == 0, res.stderr
    assert "`designs/balanced.yaml`" in res.stdout
    design = out / "designs" / "balanced.yaml"
    trial = json.loads((out / "study.json").read_text())["chosen"]["balanced"]
    cells = pq.read_table(out / "cells.parquet").to_pylist()
    cell = next(c for c in cells if c["design_index"] == trial)
    road = tmp_path / "road.yaml"
    road.write_text(
        "road_profile_node:\n  ros__parameters:\n"
        f"    road_class: C\n    speed_kmh: 60.0\n    seed: {cell['road_seed']}\n"
        "    duration: 2.0\n"
    )
    simulate = install_dir / "regen_suspension" / "lib" / "regen_suspension" / "simulate"
    summary = tmp_path / "summary.json"
    sim = run(
        [
            str(simulate),
            "--params-file",
            str(design),
            "--params-file",
            str(road),
            "--quiet",
            "--summary-json",
            str(summary),
        ],
        timeout=180.0,
    )
    assert sim.returncode == 0, sim.stderr
    got = json.loads(summary.read_text())
    # The graph computes what the study's cell computed.
    assert math.isclose(got["mean_harvested_power_w"], cell["net_power_w"], rel_tol=1e-9)
    assert got["mean_damper_power_w"] == pytest.approx(cell["damper_power_w"], rel=1e-9)


def test_the_example_specs_are_installed_and_valid(install_dir: Path) -> None:
    from regen_suspension.study.optimise import load_optimise
    from regen_suspension.study.spec import load_sweep

    share = install_dir / "regen_suspension" / "share" / "regen_suspension" / "config"
    sweep = load_sweep(share / "sweep_example.yaml")
    assert len(sweep.designs()) == 48 and len(sweep.cells()) == 288
    assert [m.label for m in sweep.runs.mix] == ["B@50", "C@80", "D@30"]
    assert [round(m.weight, 6) for m in sweep.runs.mix] == [0.3, 0.5, 0.2]
    opt = load_optimise(share / "optimise_example.yaml")
    assert (opt.trials, opt.batch, opt.travel_peak_max_m) == (64, 16, 0.08)
