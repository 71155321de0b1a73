"""The harvest study: its files, its numbers against the oracle, its options and errors."""

from __future__ import annotations

import argparse
import csv
import math

import numpy as np
import pytest

from quarter_car_node import oracle
from quarter_car_node.vehicle import DEFAULT_VEHICLE
from regen_suspension.study import harvest
from regen_suspension.study.harvest import (
    HARVEST_COLUMNS,
    HarvestStudyError,
    add_harvest_arguments,
    main_harvest,
    run_harvest_study,
)
from road_profile_node.road import RoadSpec

PNGS = (
    "power_vs_phi0.png",
    "power_vs_speed.png",
    "power_spectrum.png",
    "bode.png",
    "time_series.png",
    "road_psd_check.png",
)


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("harvest")
    result = run_harvest_study(
        "B,D", (40, 80), reps=4, length_m=300.0, seed=5, out_dir=out, progress=False, workers=1
    )
    return out, result


def test_writes_the_csv_with_exactly_the_columns(small_study):
    out, result = small_study
    with open(out / "harvest.csv", newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    assert tuple(header) == HARVEST_COLUMNS
    assert [(r[0], float(r[2])) for r in rows] == [("B", 40), ("B", 80), ("D", 40), ("D", 80)]
    for r in rows:
        assert r[3] == "4" and float(r[4]) == 300.0
        assert float(r[1]) == {"B": 4e-6, "D": 64e-6}[r[0]]
    assert len(result.rows) == 4


def test_numbers_agree_with_the_oracle(small_study):
    _, result = small_study
    for row in result.rows:
        spec = RoadSpec(row.phi0)
        expected = oracle.expected_damper_power_w(DEFAULT_VEHICLE, spec, row.speed_kmh / 3.6)
        assert row.analytic_mean_w == pytest.approx(expected, rel=1e-6)
        assert row.analytic_rms_w == pytest.approx(math.sqrt(3) * expected, rel=1e-12)
        # Four runs of 300 m: inside a 99.9 % interval (3.9 × the 95 % half-width for t₃).
        assert abs(row.mean_w - row.analytic_mean_w) < 3.9 * row.mean_ci95_w
        assert row.mean_ci95_w < 0.15 * row.analytic_mean_w
        assert row.rms_w == pytest.approx(math.sqrt(3) * row.mean_w, rel=0.05)
        assert row.mean_w == pytest.approx(np.mean(row.per_run_mean_w))
        assert row.mean_ci95_w == pytest.approx(
            harvest.ci95_half_width(np.asarray(row.per_run_mean_w))
        )


def test_writes_markdown_and_every_figure(small_study):
    out, result = small_study
    md = (out / "harvest.md").read_text(encoding="utf-8")
    assert "| class | Φ0 (m³/rad) | speed (km/h) |" in md
    assert md.count("\n| B |") == 2 and md.count("\n| D |") == 2
    assert "PSD reverse check" in md and "Spectrum of P at 120 km/h" in md
    for name in PNGS:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert {p.name for p in result.files} == {"harvest.csv", "harvest.md", *PNGS}
    assert 0.5 < result.notes["psd_median_ratio"] < 2.0
    assert result.notes["spectrum_60_below_100hz"] > 0.99


def test_parallel_workers_give_the_same_rows(tmp_path):
    def run(workers: int, folder: str):
        return run_harvest_study(
            "A",
            (30, 90),
            reps=2,
            length_m=100.0,
            seed=2,
            out_dir=tmp_path / folder,
            progress=False,
            workers=workers,
            figures=False,
        )

    one, two = run(1, "a"), run(2, "b")
    assert one.rows == two.rows
    csv_a, csv_b = (tmp_path / d / "harvest.csv" for d in ("a", "b"))
    assert csv_a.read_text() == csv_b.read_text()


def test_runs_are_independent_and_reproducible():
    a = harvest.cell_roads("C", 60.0, 2, 50.0, seed=1)
    b = harvest.cell_roads("C", 60.0, 2, 50.0, seed=1)
    other = harvest.cell_roads("C", 50.0, 1, 50.0, seed=1)
    np.testing.assert_array_equal(a.roads, b.roads)
    assert not np.allclose(a.roads[0], a.roads[1])
    assert not np.allclose(a.roads[0, :1000], other.roads[0, :1000])
    assert a.n_lead == math.ceil(harvest.settle_time_s() * 60 / 3.6 * 100)
    assert a.dt_s == pytest.approx(0.01 / (60 / 3.6))
    # No run repeats itself: 2π/ΔΩ covers lead-in and length.
    long = harvest.study_road_spec(16e-6, 1100.0)
    assert 1100.0 <= 2 * math.pi / long.step < 1101.0
    assert harvest.study_road_spec(16e-6, 100.0).step == pytest.approx(0.01, rel=1e-3)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="study harvest")
    add_harvest_arguments(p)
    return p


def test_command_line_defaults():
    args = parser().parse_args([])
    assert args.classes == ("A", "B", "C", "D", "E")
    assert args.speeds == (30.0, 50.0, 60.0, 100.0)
    assert (args.reps, args.length, args.seed) == (10, 1000.0, 1)
    args = parser().parse_args(
        [
            "--classes",
            "c,a",
            "--speeds",
            "45.5",
            "--reps",
            "3",
            "--length",
            "250",
            "--seed",
            "7",
            "--out",
            "x",
        ]
    )
    assert (args.classes, args.speeds, args.reps, args.length, args.seed, args.out) == (
        ("C", "A"),
        (45.5,),
        3,
        250.0,
        7,
        "x",
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--classes", "A,X"], "unknown road class 'X'"),
        (["--classes", ""], "at least one road class"),
        (["--speeds", "30,-5"], "positive finite number (km/h), got -5"),
        (["--speeds", "fast"], "'fast' is not a number"),
        (["--length", "0"], "positive finite number (m), got '0'"),
        (["--reps", "0"], "positive integer, got 0"),
        (["--reps", "2.5"], "positive integer, got '2.5'"),
        (["--seed", "-1"], "non-negative integer, got '-1'"),
    ],
)
def test_bad_options_name_the_value(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        parser().parse_args(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_run_rejects_bad_values_directly(tmp_path):
    for kwargs, message in (
        ({"classes": "Z"}, "unknown road class 'Z'"),
        ({"speeds_kmh": (0.0,)}, "got 0.0"),
        ({"reps": 0}, "reps must be a positive integer, got 0"),
        ({"length_m": -1.0}, "got -1.0"),
        ({"length_m": math.nan}, "got nan"),
        ({"seed": -2}, "seed must be a non-negative integer, got -2"),
        ({"speeds_kmh": (30.0, 30.0)}, "must not repeat"),
    ):
        with pytest.raises(HarvestStudyError, match=message.replace("(", r"\(")):
            run_harvest_study(out_dir=tmp_path, progress=False, **kwargs)


def test_main_harvest_prints_the_table_and_returns_zero(tmp_path, capsys):
    args = parser().parse_args(
        [
            "--classes",
            "A",
            "--speeds",
            "50",
            "--reps",
            "2",
            "--length",
            "80",
            "--out",
            str(tmp_path),
            "--no-figures",
            "--no-progress",
        ]
    )
    assert main_harvest(args) == 0
    out = capsys.readouterr().out
    assert "| A | 1e-06 | 50 | 2 | 80 |" in out
    assert (tmp_path / "harvest.csv").exists()


def test_progress_bar_writes_to_stderr(capsys):
    bar = harvest.Progress(2, "harvest")
    bar.step("A 30 km/h")
    bar.step("A 50 km/h")
    err = capsys.readouterr().err
    assert "harvest: 1/2" in err and "2/2" in err and "A 50 km/h" in err
