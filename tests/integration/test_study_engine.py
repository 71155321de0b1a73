"""The study engine on embedded 1- and 2-worker Dask clusters, all on 127.0.0.1.

A small sweep against the same cells computed directly, 1 worker against 2 (identical
rows), resuming, a failing cell, a dying worker, and a short optimisation whose chosen
designs' params files reproduce their cells.
"""

from __future__ import annotations

import json
import os
import sys
import time
import urllib.request
from pathlib import Path

import dask
import numpy as np
import psutil
import pyarrow.parquet as pq
import pytest

from regen_suspension.closed_loop import run_closed_loop, scenario_from_params
from regen_suspension.params import read_params_file
from regen_suspension.study import results
from regen_suspension.study.engine import Engine, EngineError, TaskLost
from regen_suspension.study.evaluate import METRICS, evaluate, figures
from regen_suspension.study.optimise import CHOSEN, run_optimise
from regen_suspension.study.spec import load_sweep
from regen_suspension.study.sweep import run_sweep

SWEEP = """
duration_s: 2.0
settle_s: 0.5
seeds: {count: 2, base: 5}
mix:
  - {road_class: B, speed_kmh: 50, weight: 0.3}
  - {road_class: D, speed_kmh: 30, weight: 0.7}
controller: {strategy: regen, preference: comfort}
parameters:
  boost_converter_node.machine_constant_n_per_a: [20.0, 50.0]
  quarter_car_node.mechanical_damping: [100.0, 600.0]
"""

OPTIMISE = """
duration_s: 2.0
settle_s: 0.5
mix:
  - {road_class: C, speed_kmh: 60}
  - {road_class: D, speed_kmh: 30}
controller: {strategy: regen}
fixed:
  boost_converter_node.battery_open_circuit_voltage_v: 48.0
parameters:
  boost_converter_node.machine_constant_n_per_a: {low: 15.0, high: 70.0}
  quarter_car_node.mechanical_damping: {low: 0.0, high: 1000.0}
  boost_converter_node.converter_enabled: [true, false]
constraints: {travel_peak_max_m: 0.2}
trials: 6
batch: 3
sampler: {method: nsga2, seed: 3, population: 3}
"""


def quiet(_text: str) -> None:
    """Engine messages off in the tests."""


@pytest.fixture(scope="module")
def two_workers():
    import rclpy  # in this process only: spawned workers must not have it

    assert rclpy
    with Engine(workers=2, echo=quiet) as engine:
        yield engine


@pytest.fixture(scope="module")
def one_worker():
    with Engine(workers=1, dashboard_port=None, echo=quiet) as engine:
        yield engine


def listening(pid: int) -> list[str]:
    return [
        f"{c.laddr.ip}:{c.laddr.port}"
        for c in psutil.Process(pid).net_connections(kind="tcp")
        if c.status == psutil.CONN_LISTEN
    ]


def test_the_cluster_listens_on_loopback_only_and_serves_its_dashboard() -> None:
    before = set(listening(os.getpid()))
    with Engine(workers=2, echo=quiet) as engine:
        ours = set(listening(os.getpid())) - before  # scheduler, dashboard, nannies
        workers = engine.worker_pids()
        assert len(workers) == 2
        theirs = [a for pid in workers.values() for a in listening(pid)]
        assert len(ours) >= 3 and len(theirs) >= 2
        for address in [*ours, *theirs]:
            assert address.startswith("127.0.0.1:"), address
        link = engine.dashboard_link
        assert link is not None and link.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(link, timeout=10) as page:
            assert page.status == 200
        assert engine.client.scheduler.address.startswith("tcp://127.0.0.1:")


def test_workers_run_without_rclpy(two_workers: Engine, tmp_path: Path) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text(SWEEP.replace("[100.0, 600.0]", "[100.0]"))
    run_sweep(spec, tmp_path / "out", engine=two_workers, progress=False, echo=False)
    assert "rclpy" in sys.modules
    in_workers = two_workers.client.run(lambda: [m for m in sys.modules if "rclpy" in m])
    assert list(in_workers.values()) == [[], []]


def test_sweep_rows_are_the_cells_computed_directly(two_workers: Engine, tmp_path: Path) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text(SWEEP)
    out = tmp_path / "out"
    res = run_sweep(spec, out, engine=two_workers, progress=False, echo=False)
    sp = load_sweep(spec)
    cells = sp.cells()
    assert len(res.cell_rows) == len(cells) == 4 * 2 * 2
    assert res.stats.computed == 16 and res.failed_cells == 0
    for cell, row in zip(cells, res.cell_rows, strict=True):
        direct = evaluate(cell)
        assert row["cell_id"] == cell.cell_id and row["status"] == "ok"
        assert {k: row[k] for k in METRICS} == direct.metrics
        # ... which is the closed loop of the cell's own node parameters.
        loop = run_closed_loop(scenario_from_params(cell.node_params()))
        assert figures(loop, cell.settle_s) == direct.metrics
    # Files: rows in the study's order, the spec and versions in the Parquet metadata.
    table = pq.read_table(out / "cells.parquet")
    assert table.column("cell_id").to_pylist() == [c.cell_id for c in cells]
    meta = results.read_metadata(out / "cells.parquet")
    assert meta["spec"] == SWEEP and meta["study"] == "sweep"
    versions = json.loads(meta["versions"])
    assert versions == results.versions() and versions["numpy"] == np.__version__
    designs = pq.read_table(out / "designs.parquet").to_pylist()
    assert len(designs) == 4 and all(d["status"] == "ok" for d in designs)
    summary = (out / "summary.md").read_text()
    assert "## Best designs by net harvested power" in summary
    assert "![harvest against comfort](designs_harvest_vs_comfort.png)" in summary
    for png in ("designs_harvest_vs_comfort.png", "parameter_effects.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_one_worker_and_two_give_identical_rows(
    one_worker: Engine, two_workers: Engine, tmp_path: Path
) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text(SWEEP)
    for name, engine in (("one", one_worker), ("two", two_workers)):
        run_sweep(spec, tmp_path / name, engine=engine, progress=False, echo=False)
    for stem in ("cells", "designs"):
        a = pq.read_table(tmp_path / "one" / f"{stem}.parquet")
        b = pq.read_table(tmp_path / "two" / f"{stem}.parquet")
        assert a.equals(b)
        assert (tmp_path / "one" / f"{stem}.csv").read_bytes() == (
            tmp_path / "two" / f"{stem}.csv"
        ).read_bytes()
    # Both workers of the two-worker cluster took cells.
    journal = (tmp_path / "two" / "cells.jsonl").read_text().splitlines()[1:]
    assert len({json.loads(line)["worker"] for line in journal}) == 2


def test_a_rerun_skips_finished_cells_and_runs_only_new_ones(
    two_workers: Engine, tmp_path: Path
) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text(SWEEP)
    out = tmp_path / "out"
    first = run_sweep(spec, out, engine=two_workers, progress=False, echo=False)
    again = run_sweep(spec, out, progress=False, echo=False)  # no engine needed
    assert (again.stats.computed, again.reused, again.stats.engine) == (0, 16, "")
    assert again.cell_rows == first.cell_rows
    spec.write_text(SWEEP.replace("[20.0, 50.0]", "[20.0, 50.0, 80.0]"))
    more = run_sweep(spec, out, engine=two_workers, progress=False, echo=False)
    assert (more.stats.computed, more.reused) == (8, 16)
    assert more.cell_rows[:8] == first.cell_rows[:8]


def test_a_failing_cell_is_recorded_and_the_study_goes_on(
    two_workers: Engine, tmp_path: Path
) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text(SWEEP.replace("[20.0, 50.0]", "[0.0, 50.0]"))
    res = run_sweep(spec, tmp_path / "out", engine=two_workers, progress=False, echo=False)
    failed = [r for r in res.cell_rows if r["status"] == "failed"]
    assert len(failed) == 8 and res.failed_cells == 8
    assert all(r["boost_converter_node.machine_constant_n_per_a"] == 0.0 for r in failed)
    assert failed[0]["error"].startswith(
        "ClosedLoopError: boost_converter_node: machine_constant_n_per_a must be"
    )
    ok = [d for d in res.design_rows if d["status"] == "ok"]
    assert len(ok) == 2 and all(d["net_power_w"] >= 0.0 for d in ok)
    assert max(d["net_power_w"] for d in ok) > 0.0
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "## Failed cells" in summary and "machine_constant_n_per_a must be" in summary


def square(x: int) -> int:
    return x * x


def test_short_items_go_several_to_a_task(two_workers: Engine) -> None:
    first = next(two_workers._keys)
    out = list(two_workers.stream(square, list(range(200)), "square"))
    tasks = next(two_workers._keys) - first - 1
    assert sorted(out) == [(i, i * i) for i in range(200)]  # each once, its own result
    assert 4 < tasks < 60  # not one task per item


def die(_item: int) -> int:
    os._exit(3)


def test_a_dying_worker_is_a_lost_task_not_a_hang(tmp_path: Path) -> None:
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        engine = Engine(workers=1, dashboard_port=None, echo=quiet)
        engine.start()
    with engine:
        out = list(engine.stream(die, [1], "die"))
        assert len(out) == 1 and isinstance(out[0][1], TaskLost)
        assert "worker lost" in out[0][1].error
        with pytest.raises(EngineError, match="worker lost"):
            engine.map(die, [1], "die")


def test_unreachable_scheduler_is_one_clear_error() -> None:
    engine = Engine(scheduler="tcp://127.0.0.1:9", echo=quiet, connect_timeout_s=1.0)
    with pytest.raises(
        EngineError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9"
    ):
        engine.start()


def test_a_short_optimisation_and_its_chosen_designs(two_workers: Engine, tmp_path: Path) -> None:
    spec = tmp_path / "o.yaml"
    spec.write_text(OPTIMISE)
    out = tmp_path / "out"
    res = run_optimise(spec, out, engine=two_workers, progress=False, echo=False)
    assert len(res.records) == 6 and all(r.status == "ok" for r in res.records)
    assert res.front and set(res.chosen) == set(CHOSEN)
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert [t["trial"] for t in trials] == list(range(6))
    front = pq.read_table(out / "pareto.parquet").to_pylist()
    assert {t["trial"] for t in front} == {r.number for r in res.front}
    assert all(t["feasible"] and t["pareto"] for t in front)
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    best = max(res.front, key=lambda r: r.metrics["net_power_w"])
    assert res.chosen["best_harvest"].number == best.number
    # A chosen design's params file holds its overrides only, and its cells rerun from it.
    rec = res.chosen["balanced"]
    params = read_params_file(out / "designs" / "balanced.yaml")
    assert params == {
        "boost_converter_node": {
            "battery_open_circuit_voltage_v": 48.0,
            "machine_constant_n_per_a": dict(rec.design)[
                "boost_converter_node.machine_constant_n_per_a"
            ],
            "converter_enabled": dict(rec.design)["boost_converter_node.converter_enabled"],
        },
        "quarter_car_node": {
            "mechanical_damping": dict(rec.design)["quarter_car_node.mechanical_damping"]
        },
        "harvest_controller": {"strategy": "regen"},
    }
    cell = rec.cells[0]
    road = cell.node_params()["road_profile_node"]
    loop = run_closed_loop(scenario_from_params({**params, "road_profile_node": road}))
    stored = pq.read_table(out / "cells.parquet").to_pylist()
    row = next(r for r in stored if r["cell_id"] == cell.cell_id)
    assert figures(loop, cell.settle_s) == {k: row[k] for k in METRICS}
    # The same spec replays the same trials from the journal.
    before = pq.read_table(out / "trials.parquet")
    again = run_optimise(spec, out, progress=False, echo=False)
    assert again.stats.computed == 0 and again.reused == len(stored)
    assert [(r.number, r.design) for r in again.records] == [
        (r.number, r.design) for r in res.records
    ]
    assert pq.read_table(out / "trials.parquet").equals(before)


@pytest.fixture()
def external_cluster(tmp_path: Path):
    """``dask scheduler`` and ``dask worker`` as the engine's docs start them, on loopback."""
    import subprocess

    file = tmp_path / "scheduler.json"
    common = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    sched = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dask",
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(file),
        ],
        **common,
    )
    worker = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dask",
            "worker",
            "--scheduler-file",
            str(file),
            "--host",
            "127.0.0.1",
            "--nworkers",
            "2",
            "--nthreads",
            "1",
            "--no-dashboard",
        ],
        **common,
    )
    try:
        deadline = time.monotonic() + 60.0
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(file.read_text())["address"]
        yield address
    finally:
        for proc in (worker, sched):
            proc.terminate()
        for proc in (worker, sched):
            proc.wait(timeout=30)


def test_a_sweep_on_an_existing_cluster_gives_the_same_rows(
    external_cluster: str, two_workers: Engine, tmp_path: Path
) -> None:
    assert external_cluster.startswith("tcp://127.0.0.1:")
    spec = tmp_path / "s.yaml"
    spec.write_text(SWEEP)
    with Engine(scheduler=external_cluster, echo=quiet) as engine:
        engine.client.wait_for_workers(2, timeout=60)
        assert "cluster at tcp://127.0.0.1:" in engine.describe()
        remote = run_sweep(spec, tmp_path / "remote", engine=engine, progress=False, echo=False)
    local = run_sweep(spec, tmp_path / "local", engine=two_workers, progress=False, echo=False)
    assert remote.cell_rows == local.cell_rows
    with pytest.raises(EngineError, match="--workers sizes the embedded cluster"):
        Engine(scheduler=external_cluster, workers=2)


def test_the_sweep_benchmark_runs_all_three_on_the_same_cells(capsys) -> None:
    from regen_suspension import bench_sweep

    res = bench_sweep.run(cells=4, duration_s=1.0, rounds=1)
    out = capsys.readouterr().out
    rate = res["cells_per_s"]
    assert set(rate) == {"direct", "1 worker", "2 workers"} and min(rate.values()) > 0.0
    assert res["identical"] is True
    speedup = rate["2 workers"] / rate["1 worker"]
    assert res["speedup_2_over_1"] == pytest.approx(speedup)
    assert res["overhead_fraction"] == pytest.approx(rate["direct"] / rate["1 worker"] - 1.0)
    minutes = 10_000 / rate["1 worker"] / (64 * min(1.0, speedup / 2.0)) / 60.0
    assert res["projection_minutes"] == pytest.approx(minutes)
    assert "2 workers / 1 worker:" in out and "projection: 10000 cells of 1 s on 64" in out
