"""Design-study specs, their checks, cells, seeds, journal and aggregation (no engine)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

from regen_suspension.study import optimise, results, spec
from regen_suspension.study.evaluate import METRICS, CellOutcome, evaluate, failed_metrics
from regen_suspension.study.progress import Progress
from regen_suspension.study.spec import SpecError, load_sweep

BASE = """
duration_s: 2.0
settle_s: 0.5
seeds: {count: 2, base: 3}
mix:
  - {road_class: B, speed_kmh: 50, weight: 3}
  - {road_class: D, speed_kmh: 30, weight: 1}
controller: {strategy: regen, preference: comfort}
"""


def write(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def sweep(tmp_path: Path, body: str) -> spec.SweepSpec:
    return load_sweep(write(tmp_path, BASE + body))


def test_grid_lists_and_sample_cross_into_cells(tmp_path: Path) -> None:
    sp = sweep(
        tmp_path,
        """
parameters:
  boost_converter_node.machine_constant_n_per_a: [20, 40]
  quarter_car_node.mechanical_damping: {low: 100.0, high: 900.0, num: 3}
sample:
  method: sobol
  n: 2
  seed: 4
  parameters:
    quarter_car_node.k1: {low: 15000.0, high: 30000.0, scale: log}
""",
    )
    designs = sp.designs()
    assert len(designs) == 2 * 3 * 2
    assert sp.varied == (
        "boost_converter_node.machine_constant_n_per_a",
        "quarter_car_node.mechanical_damping",
        "quarter_car_node.k1",
    )
    k = [d[0][1] for d in designs]
    assert k[:6] == [20.0] * 6 and k[6:] == [40.0] * 6  # the first axis varies slowest
    assert all(isinstance(v, float) for v in k)  # YAML's 20 for a double: 20.0
    assert sorted({d[1][1] for d in designs}) == [100.0, 500.0, 900.0]
    ks = {d[2][1] for d in designs}
    assert len(ks) == 2 and all(15000.0 <= x <= 30000.0 for x in ks)
    assert sp.designs() == designs  # the same spec, the same sample
    cells = sp.cells()
    assert len(cells) == 12 * 2 * 2
    assert len({c.cell_id for c in cells}) == len(cells)
    # Weights: shares of the driving time, split over the seeds.
    first = [c for c in cells if c.design_index == 0]
    assert [c.weight for c in first] == [0.375, 0.375, 0.125, 0.125]
    assert math.isclose(sum(c.weight for c in first), 1.0)
    fixed = dict(cells[0].fixed)
    assert fixed == {
        "harvest_controller.strategy": "regen",
        "harvest_controller.preference": "comfort",
    }


def test_cells_are_seeded_from_their_content(tmp_path: Path) -> None:
    body = "parameters:\n  quarter_car_node.mechanical_damping: [100.0, 300.0]\n"
    cells = sweep(tmp_path, body).cells()
    # Common roads: every design drives the same realisations.
    a = [(c.road_class, c.seed_index, c.road_seed) for c in cells if c.design_index == 0]
    b = [(c.road_class, c.seed_index, c.road_seed) for c in cells if c.design_index == 1]
    assert a == b and len({s for *_, s in a}) == 4
    # A cell's id and seed do not depend on where it stands in the study.
    reordered = sweep(
        tmp_path, "parameters:\n  quarter_car_node.mechanical_damping: [300.0, 100.0]\n"
    ).cells()
    assert {c.cell_id: c.road_seed for c in cells} == {c.cell_id: c.road_seed for c in reordered}
    own = load_sweep(
        write(tmp_path, BASE.replace("base: 3}", "base: 3, common_roads: false}") + body)
    ).cells()
    assert [c.road_seed for c in own if c.design_index == 0] != [
        c.road_seed for c in own if c.design_index == 1
    ]
    params = cells[0].node_params()
    assert params["road_profile_node"] == {
        "road_class": "B",
        "phi0": 0.0,
        "speed_kmh": 50.0,
        "seed": cells[0].road_seed,
        "duration": 2.0,
    }
    assert params["quarter_car_node"] == {"mechanical_damping": 100.0}


def test_sample_methods_stay_in_their_ranges(tmp_path: Path) -> None:
    for method in ("halton", "lhs", "random"):
        sp = sweep(
            tmp_path,
            f"""
sample:
  method: {method}
  n: 5
  parameters:
    quarter_car_node.k1: {{low: 15000.0, high: 30000.0}}
    road_profile_node.lookahead_blocks: {{low: 1, high: 4}}
""",
        )
        points = sp.designs()
        assert len(points) == 5
        for (_, k1), (_, w) in points:
            assert 15000.0 <= k1 <= 30000.0
            assert isinstance(w, int) and 1 <= w <= 4


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (
            "parameters:\n  quarter_car_node.k9: [1.0]\n",
            "unknown parameter 'quarter_car_node.k9': quarter_car_node has c1, c2, k1, k2,",
        ),
        (
            "parameters:\n  car.k1: [1.0]\n",
            "unknown parameter 'car.k1': name it NODE.PARAM with NODE one of road_profile_node",
        ),
        (
            "parameters:\n  quarter_car_node.k1: [20000.0, -5.0]\n",
            "quarter_car_node.k1 = -5.0 is out of range: "
            "allowed a finite number in (0, 1e+08] N/m",
        ),
        (
            "parameters:\n  quarter_car_node.mechanical_damping: {low: 0.0, high: 2e6, num: 3}\n",
            "quarter_car_node.mechanical_damping = 2000000.0 is out of range: "
            "allowed a finite number in [0, 1e+06] N·s/m",
        ),
        (
            "parameters:\n  boost_converter_node.max_duty: []\n",
            "parameters: boost_converter_node.max_duty is empty: give at least one value "
            "(allowed a finite number in [0, 1])",
        ),
        (
            "parameters:\n  quarter_car_node.k1: {low: 1.0, high: 2.0, num: 0}\n",
            "quarter_car_node.k1 is empty: give at least one value "
            "(allowed a finite number in (0, 1e+08] N/m)",
        ),
        (
            "sample:\n  n: 0\n  parameters:\n    quarter_car_node.k1: {low: 1.0, high: 2.0}\n",
            "sample: n = 0 must be an integer >= 1 (the sweep is empty)",
        ),
        (
            "sample:\n  n: 6\n  parameters:\n    quarter_car_node.k1: {low: 1.0, high: 2.0}\n",
            "Sobol' points are balanced only in powers of 2 (4 or 8)",
        ),
        (
            "parameters:\n  harvest_controller.active_law: [lqr, sport]\n",
            "harvest_controller.active_law = 'sport' is not allowed: one of 'lqr', 'skyhook'",
        ),
        (
            "parameters:\n  harvest_controller.preference: [comfort, handling]\n",
            "harvest_controller.preference is both fixed and varied",
        ),
        (
            "parameters:\n  road_profile_node.speed_kmh: [50.0]\n",
            "road_profile_node.speed_kmh is set by the spec's mix, seeds and duration_s",
        ),
        (
            "parameters:\n  road_profile_node.segment_starts: [0.0]\n",
            "road_profile_node.segment_starts is set by the spec's mix",
        ),
        (
            "parameters:\n  road_profile_node.lookahead_blocks: [1.5]\n",
            "road_profile_node.lookahead_blocks = 1.5 is not an integer: "
            "allowed an integer in [1,",
        ),
        ("parameters:\n  quarter_car_node.k1: 20000.0\n", "a single value goes under fixed"),
        ("parameters:\n  quarter_car_node.k1: [1.0, 1.0]\n", "repeats a value"),
        ("fixed:\n  quarter_car_node.m1: 0.0\n", "quarter_car_node.m1 = 0.0 is out of range"),
        ("wrong_key: 1\n", "unknown key 'wrong_key' in the spec; allowed are duration_s"),
        (
            "parameters:\n  quarter_car_node.k1: {low: 1.0, high: 2.0, num: 1000000000}\n",
            "quarter_car_node.k1 num = 1000000000 must be an integer in [1, 1000000]",
        ),
        (
            "sample:\n  method: lhs\n  n: 2000000\n  parameters:\n"
            "    quarter_car_node.k1: {low: 1.0, high: 2.0}\n",
            "sample: n = 2000000 is more than a study's 1000000 cells",
        ),
        (
            "parameters:\n  quarter_car_node.k1: {low: 1.0, high: 2.0, num: 1000}\n"
            "  quarter_car_node.m1: {low: 100.0, high: 400.0, num: 300}\n",
            "the sweep has 300000 designs × 2 road(s) × 2 seed(s) = 1200000 cells; at most "
            "1000000 in one study",
        ),
    ],
)
def test_bad_specs_name_the_parameter_and_its_range(
    tmp_path: Path, body: str, message: str
) -> None:
    with pytest.raises(SpecError) as info:
        sweep(tmp_path, body)
    text = str(info.value)
    assert message in text
    assert "\n" not in text


@pytest.mark.parametrize(
    ("replace", "by", "message"),
    [
        ("seeds: {count: 2, base: 3}", "seeds: {count: 0}", "count = 0 must be an integer >= 1"),
        (
            "mix:\n  - {road_class: B, speed_kmh: 50, weight: 3}\n"
            "  - {road_class: D, speed_kmh: 30, weight: 1}",
            "mix: []",
            "mix is empty",
        ),
        ("road_class: B,", "road_class: Q,", "mix[0]: road_class = 'Q': allowed are A, B"),
        (
            "speed_kmh: 50,",
            "speed_kmh: 500,",
            "road_profile_node.speed_kmh = 500.0 is out of range",
        ),
        ("weight: 3}", "weight: 0}", "weight = 0.0 must be > 0"),
        ("duration_s: 2.0", "duration_s: -1.0", "duration_s = -1.0 is out of range"),
        (
            "duration_s: 2.0",
            "duration_s: 0.01",
            "duration_s = 0.01 is out of range: allowed [0.05, 3600] s per cell (at least one "
            "exchange block",
        ),
        ("duration_s: 2.0", "duration_s: 1e6", "duration_s = 1000000.0 is out of range"),
        ("seeds: {count: 2, base: 3}", "seeds: {count: 10000000}", "more than a study's"),
        ("settle_s: 0.5", "settle_s: 2.0", "settle_s = 2.0 must be in [0, duration_s = 2)"),
    ],
)
def test_bad_shared_keys(tmp_path: Path, replace: str, by: str, message: str) -> None:
    assert replace in BASE
    with pytest.raises(SpecError, match=None) as info:
        load_sweep(write(tmp_path, BASE.replace(replace, by)))
    assert message in str(info.value)


def test_unreadable_specs(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match=r"the spec .*missing\.yaml does not exist"):
        load_sweep(tmp_path / "missing.yaml")
    with pytest.raises(SpecError, match="is a directory"):
        load_sweep(tmp_path)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)  # would block a plain read for ever
    with pytest.raises(SpecError, match="is not a regular file"):
        load_sweep(fifo)
    with pytest.raises(SpecError, match="bytes; at most 1048576 are read"):
        load_sweep(write(tmp_path, BASE + "#" * (1 << 20)))
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(BASE.encode() + b"# \xe9\n")
    with pytest.raises(SpecError, match="is not UTF-8 text"):
        load_sweep(latin)
    with pytest.raises(SpecError, match=r"gives 'mix' twice in one mapping \(line \d+\)"):
        load_sweep(write(tmp_path, BASE + "mix: []\n"))
    with pytest.raises(SpecError, match=r"gives 'num' twice"):
        sweep(
            tmp_path, "parameters:\n  quarter_car_node.k1: {low: 1.0, high: 2.0, num: 2, num: 3}\n"
        )
    with pytest.raises(SpecError, match="is not valid YAML"):
        load_sweep(write(tmp_path, "mix: [\n"))
    with pytest.raises(SpecError, match="must be a mapping"):
        load_sweep(write(tmp_path, "- 1\n"))


def test_optimise_spec_and_its_errors(tmp_path: Path) -> None:
    good = BASE + (
        "parameters:\n"
        "  quarter_car_node.mechanical_damping: {low: 0.0, high: 1000.0}\n"
        "  boost_converter_node.battery_open_circuit_voltage_v: [12, 48]\n"
        "constraints: {travel_peak_max_m: 0.1}\n"
        "trials: 5\n"
    )
    sp = optimise.load_optimise(write(tmp_path, good))
    assert sp.varied == (
        "quarter_car_node.mechanical_damping",
        "boost_converter_node.battery_open_circuit_voltage_v",
    )
    assert sp.dimensions[1].choices == (12.0, 48.0)
    assert (sp.trials, sp.batch, sp.sampler, sp.population) == (5, 8, "nsga2", 8)
    for body, message in [
        (good.replace("constraints: {travel_peak_max_m: 0.1}\n", ""), "give travel_peak_max_m"),
        (good.replace("0.1}", "-1}"), "travel_peak_max_m = -1 must be > 0 m"),
        (good.replace("trials: 5", "trials: 0"), "trials = 0 must be an integer >= 1"),
        (
            good.replace("trials: 5", "trials: 300000"),
            "300000 trials × 2 road(s) × 2 seed(s) = 1200000 cells; at most 1000000",
        ),
        (
            good.replace("high: 1000.0", "high: 9e9"),
            "is out of range: allowed a finite number in [0, 1e+06] N·s/m",
        ),
        (good.replace("[12, 48]", "[]"), "is empty: give at least one value"),
        (good + "sampler: {method: grid}\n", "sampler: method = 'grid': allowed are nsga2"),
    ]:
        with pytest.raises(SpecError) as info:
            optimise.load_optimise(write(tmp_path, body, "bad.yaml"))
        assert message in str(info.value)


def outcome(cell_id: str, **metrics: float) -> CellOutcome:
    values = dict.fromkeys(METRICS, 0.0)
    values.update(metrics)
    return CellOutcome(cell_id, "ok", "", values)


def test_a_designs_figures_weight_the_mix(tmp_path: Path) -> None:
    cells = sweep(tmp_path, "").cells()  # weights 0.375, 0.375, 0.125, 0.125
    power = [10.0, 20.0, 100.0, 60.0]
    aw = [1.0, 1.0, 3.0, 3.0]
    peak = [0.02, 0.03, 0.09, 0.05]
    outs = {
        c.cell_id: outcome(c.cell_id, net_power_w=p, aw_rms_mps2=a, travel_peak_m=t)
        for c, p, a, t in zip(cells, power, aw, peak, strict=True)
    }
    fig = results.aggregate(cells, outs)
    assert fig.status == "ok"
    assert fig.metrics["net_power_w"] == pytest.approx(0.375 * 30 + 0.125 * 160)
    assert fig.metrics["aw_rms_mps2"] == pytest.approx(math.sqrt(0.75 * 1 + 0.25 * 9))
    assert fig.metrics["travel_peak_m"] == 0.09
    outs[cells[2].cell_id] = CellOutcome(cells[2].cell_id, "failed", "boom", failed_metrics())
    bad = results.aggregate(cells, outs)
    assert (bad.status, bad.error, bad.failed_cells) == ("failed", "boom", 1)
    assert math.isnan(bad.metrics["net_power_w"])


def test_a_cell_the_configuration_refuses_is_a_failed_outcome(tmp_path: Path) -> None:
    sp = sweep(tmp_path, "parameters:\n  boost_converter_node.machine_constant_n_per_a: [0.0]\n")
    out = evaluate(sp.cells()[0])
    assert out.status == "failed"
    assert out.error.startswith(
        "ClosedLoopError: boost_converter_node: machine_constant_n_per_a must be"
    )
    assert all(math.isnan(v) for v in out.metrics.values())


def test_a_diverging_cell_is_a_failed_outcome(tmp_path: Path, monkeypatch) -> None:
    from regen_suspension.study import evaluate as ev

    cell = sweep(tmp_path, "").cells()[0]
    good = ev.figures

    def diverged(result, settle_s):
        return {**good(result, settle_s), "aw_rms_mps2": math.inf}

    monkeypatch.setattr(ev, "figures", diverged)
    out = ev.evaluate(cell)
    assert (out.status, out.error) == ("failed", "diverged: non-finite aw_rms_mps2")


def test_the_journal_resumes_drops_a_torn_line_and_refuses_other_code(tmp_path: Path) -> None:
    path = tmp_path / "cells.jsonl"
    j = results.Journal(path, "sweep")
    j.add(outcome("a", net_power_w=1.5))
    j.add(outcome("b", net_power_w=math.nan))
    j.close()
    with path.open("a", encoding="utf-8") as fh:
        fh.write('{"cell_id": "c", "stat')  # the line a kill cut off
    again = results.Journal(path, "sweep")
    assert set(again.done) == {"a", "b"}
    assert again.done["a"].metrics["net_power_w"] == 1.5
    assert math.isnan(again.done["b"].metrics["net_power_w"])
    again.add(outcome("c"))
    again.close()
    assert set(results.Journal(path, "sweep").done) == {"a", "b", "c"}
    with pytest.raises(results.JournalError, match="not the journal of an optimise study"):
        results.Journal(path, "optimise")
    lines = path.read_text().splitlines()
    head = json.loads(lines[0])
    head["versions"]["code"] = "0123456789abcdef"
    path.write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    with pytest.raises(results.JournalError, match=r"other code \(code 0123456789abcdef -> "):
        results.Journal(path, "sweep")
    assert results.Journal(path, "sweep", fresh=True).done == {}


def test_rows_round_trip_through_parquet_and_csv(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    rows = [{"a": 0.1 + 0.2, "b": "x", "c": True}, {"a": math.nan, "b": "", "c": False}]
    pq_path, csv_path = results.write_rows(
        tmp_path / "t", ("a", "b", "c"), rows, {"spec": "duration_s: 1\n", "n": [1, 2]}
    )
    table = pq.read_table(pq_path).to_pylist()
    assert table[0] == rows[0] and math.isnan(table[1]["a"])
    assert results.read_metadata(pq_path) == {"spec": "duration_s: 1\n", "n": "[1, 2]"}
    assert csv_path.read_text().splitlines() == [
        "a,b,c",
        "0.30000000000000004,x,true",
        "nan,,false",
    ]


def record(number: int, power: float, aw: float, tyre: float, feasible: bool = True):
    cell = spec.Cell(number, (), f"d{number}", (), 0, "C", 60.0, 1.0, 0, 1, 2.0, 0.5, "c")
    metrics = dict.fromkeys(results.DESIGN_METRICS, 0.0)
    metrics.update(net_power_w=power, aw_rms_mps2=aw, tyre_load_rms_rel=tyre)
    return optimise.TrialRecord(number, (), [cell], "ok", "", metrics, feasible)


def test_the_front_and_the_chosen_designs() -> None:
    recs = [
        record(0, 10.0, 1.0, 0.30),
        record(1, 20.0, 1.2, 0.30),
        record(2, 5.0, 0.8, 0.25),
        record(3, 9.0, 1.1, 0.31),  # dominated by 0
        record(4, 50.0, 0.5, 0.10, feasible=False),  # breaks the constraint
        record(5, 12.0, 1.0, 0.28),  # dominates 0
    ]
    front = optimise.pareto_front(recs)
    assert [r.number for r in front] == [1, 2, 5]
    chosen = optimise.choose(front)
    assert {k: v.number for k, v in chosen.items()} == {
        "best_harvest": 1,
        "best_comfort": 2,
        "best_road_holding": 2,
        "balanced": 5,
    }
    assert optimise.choose([]) == {}


def test_progress_shows_rate_time_left_and_failures(capsys) -> None:
    bar = Progress(4, "sweep", unit="cells", interval_s=0.0)
    bar.step("B@50 km/h")
    bar.drop(1)
    bar.step("C@80 km/h", failed=True)
    bar.step("D@30 km/h")
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("sweep: 1/4 ") and "cells/s" in err[0] and "left" in err[0]
    assert err[-1].startswith("sweep: 3/3 ") and "0:00 left, 1 failed" in err[-1]


def test_chunks_fill_a_second_but_keep_every_thread_busy() -> None:
    from regen_suspension.study.engine import TASK_TARGET_S, chunk_size

    assert TASK_TARGET_S == 1.0
    assert chunk_size([], 100, 2) == 1  # no pace yet: one item per task
    assert chunk_size([0.25, 0.3, 0.2], 100, 2) == 4  # a 60 s cell: four to a second
    assert chunk_size([2.0], 100, 2) == 1  # a long item goes alone
    assert chunk_size([0.001], 100, 2) == 25  # fast ones: a quarter of what is left
    assert chunk_size([0.25], 6, 2) == 1  # the tail: one each for every thread
    assert chunk_size([0.0], 3, 1) == 1
    assert chunk_size([0.25], 0, 2) == 0


def test_the_sweep_benchmark_refuses_what_it_cannot_measure_and_compares_every_figure() -> None:
    from regen_suspension import bench_sweep

    assert bench_sweep.refusal(16, 60.0) is None
    assert "at least 2" in str(bench_sweep.refusal(1, 60.0))
    assert "at least one block (0.05 s)" in str(bench_sweep.refusal(4, 0.01))
    a = [outcome("x", net_power_w=1.0), outcome("y")]
    assert bench_sweep._same(a, list(a))
    assert not bench_sweep._same(a, [a[0], outcome("y", travel_peak_m=1e-300)])
    assert not bench_sweep._same(a, [a[0], CellOutcome("y", "failed", "e", a[1].metrics)])
