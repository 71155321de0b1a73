"""Circuit study: `study circuits --out DIR` writes the CSV, figures and report it promises."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import pytest

from boost_converter_node.reference import value_set
from regen_suspension.study.circuits import (
    CIRCUIT_COLUMNS,
    add_circuit_arguments,
    main_circuits,
    study_chain,
)


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("circuits")
    parser = argparse.ArgumentParser()
    add_circuit_arguments(parser)
    assert main_circuits(parser.parse_args(["--out", str(out), "--quick"])) == 0
    return out


def read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], [dict(zip(rows[0], r, strict=True)) for r in rows[1:]]


def test_circuits_csv_has_the_four_circuits_and_exactly_the_columns(study_dir: Path) -> None:
    header, rows = read(study_dir / "circuits.csv")
    assert header == list(CIRCUIT_COLUMNS)
    expected = "circuit,load,v_rect_v,v_out_v,load_power_w,battery_power_w,efficiency"
    assert ",".join(header) == expected
    by = {r["circuit"]: r for r in rows}
    assert list(by) == ["A", "B", "A-battery", "B-battery"]
    a, b, ab, bb = (by[k] for k in ("A", "B", "A-battery", "B-battery"))
    # A: rectified 7 V amplitude less two diode drops, on 1 kΩ
    assert 5.0 < float(a["v_rect_v"]) < 5.6
    # B boosts the same source well above it
    assert float(b["v_out_v"]) > 3.0 * float(a["v_out_v"])
    assert float(b["load_power_w"]) > 10.0 * float(a["load_power_w"])
    # A cannot charge the 12 V battery; B does
    assert float(ab["battery_power_w"]) == 0.0 and float(ab["efficiency"]) == 0.0
    assert float(bb["battery_power_w"]) > 1.0
    assert 0.0 < float(bb["efficiency"]) < 1.0
    assert {r["load"] for r in rows} == {"resistor", "battery"}


def test_dead_zone_sweep_shows_harvesting_only_with_the_converter(study_dir: Path) -> None:
    # The study's chain takes the calibrated diode knee: nothing flows without the
    # converter below (OCV + 2·V_f)/K, the converter harvests above 2·V_f/K.
    chain = study_chain(value_set("calibrated"))
    knee = chain.rectifier.diode.forward_voltage_v
    k = chain.machine.machine_constant_n_per_a
    upper = (chain.battery.open_circuit_voltage_v + 2.0 * knee) / k
    lower = 2.0 * knee / k
    assert 0.3 < upper < 0.34 and lower < 0.04
    _, rows = read(study_dir / "dead_zone.csv")
    for r in rows:
        v = float(r["velocity_mps"])
        if lower + 0.01 < v < upper - 1e-9:  # EMF below 12 V + 2·V_f, above the diode drops
            assert float(r["without_harvested_w"]) == 0.0
            assert float(r["without_force_n"]) == 0.0
            assert float(r["with_harvested_w"]) > 0.0
            assert float(r["with_force_n"]) > 0.0


def test_sensitivity_and_energy_tables_and_figures_are_written(study_dir: Path) -> None:
    header, rows = read(study_dir / "sensitivity.csv")
    assert header[:3] == ["parameter", "value", "unit"]
    assert {r["parameter"] for r in rows} == {
        "source_resistance_ohm",
        "boost_inductance_h",
        "filter_capacitance_f",
        "diode",
    }
    _, energy = read(study_dir / "energy.csv")
    balance = {r["quantity"]: r for r in energy}["balance error"]
    assert abs(float(balance["with converter"])) < 1e-6
    for name in (
        "waveforms_A.png",
        "waveforms_B.png",
        "waveforms_A-battery.png",
        "waveforms_B-battery.png",
        "dead_zone.png",
        "sensitivity.png",
    ):
        data = (study_dir / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    for name in ("A", "B", "A-battery", "B-battery"):
        assert "sidiode" in (study_dir / "netlists" / f"{name}.cir").read_text()
    md = (study_dir / "circuits.md").read_text()
    for needle in (
        "source resistance",
        "boost inductance",
        "filter capacitance",
        "diodes",
        "dead band",
        "Sensitivity",
        "Energy over a quarter-car run",
    ):
        assert needle in md


@pytest.fixture(scope="module")
def calibrated_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # The calibration's plumbing in short: one start (the stored fit), no profiles.
    out = tmp_path_factory.mktemp("calibrate")
    parser = argparse.ArgumentParser()
    add_circuit_arguments(parser)
    args = parser.parse_args(
        [
            "--out",
            str(out),
            "--quick",
            "--no-figures",
            "--calibrate",
            "--calibrate-from",
            "calibrated",
            "--starts",
            "0",
            "--profile-points",
            "0",
        ]
    )
    assert main_circuits(args) == 0
    return out


def test_calibrate_writes_the_fit_its_checks_and_the_comparison(calibrated_dir: Path) -> None:
    header, rows = read(calibrated_dir / "calibration.csv")
    assert header[:5] == ["unknown", "symbol", "unit", "role", "best_fit"]
    roles = {r["unknown"]: r["role"] for r in rows}
    assert [k for k, v in roles.items() if v == "fitted"] == [
        "source_resistance_ohm",
        "diode_forward_voltage_v",
        "boost_inductance_h",
        "filter_capacitance_f",
    ]
    for r in rows:  # the refit from the stored values stays on them
        assert float(r["best_fit"]) == pytest.approx(float(r["stored_default"]), rel=0.02)
    _, starts = read(calibrated_dir / "calibration_starts.csv")
    assert len(starts) == 1 and float(starts[0]["max_abs_residual"]) < 0.01
    _, el = read(calibrated_dir / "elasticities.csv")
    assert [r["figure"] for r in el] == [
        "A v_out_v",
        "A load_power_w",
        "B v_out_v",
        "B load_power_w",
        "B-battery charging_power_w",
    ]
    md = (calibrated_dir / "circuits.md").read_text()
    for needle in (
        "Calibration to the thesis's figures",
        "The figures at the best fit",
        "Conduction at the best fit",
        "Reading the 8.1 W",
        "What the calibrated values change (against uncalibrated)",
    ):
        assert needle in md
    _, thesis = read(calibrated_dir / "thesis.csv")
    for r in thesis[:-1]:
        assert abs(float(r["calibrated_error"].rstrip(" %"))) < 1.0
    assert thesis[-1]["calibrated_error"] == "met"
    _, changes = read(calibrated_dir / "changes.csv")
    by = {r["quantity"]: r for r in changes}
    assert float(by["B v_out_v"]["other"]) > 28.0 > float(by["B v_out_v"]["this"])
    assert by["with converter: dead band"]["change"].endswith("%")


def test_bad_study_options_give_one_line_and_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser()
    add_circuit_arguments(parser)
    for bad in (["--values", "measured"], ["--reading", "peak"], ["--starts", "-1"]):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(["--out", str(tmp_path), *bad])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert "error:" in err[-1] and "Traceback" not in "".join(err)
