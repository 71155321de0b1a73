"""Circuit study: the four reference circuits, the dead zone, and the sensitivity.

The circuits are docs/model.md §6, the dead zone and the emulation §5.3 and §5.5.

``study circuits --out DIR`` writes:

* ``circuits.csv`` — one row per reference circuit (A, B, A-battery, B-battery) with the
  columns of :data:`CIRCUIT_COLUMNS`, from the switched model in periodic steady state;
* ``thesis.csv`` — the thesis's PSpice figures against both value sets (calibrated and
  uncalibrated), each figure's error;
* ``waveforms_<circuit>.png`` — two source periods of EMF, voltages and currents;
* ``dead_zone.csv`` and ``dead_zone.png`` — damping force, harvested power and duty cycle
  over the damper velocity, with and without the boost converter (the chain of the
  simulator: K = 40 N/A machine, 12 V battery, with the value set's diodes), the converter
  emulating c1 = 1388 N·s/m, with switched-model spot checks;
* ``sensitivity.csv`` and ``sensitivity.png`` — the results as the values the circuits
  leave open (docs/model.md §6.3: source resistance, boost inductance, filter capacitance,
  diode model) move, one at a time;
* ``energy.csv`` — where the mechanical energy of a quarter-car run goes (class C road at
  60 km/h), with and without the converter;
* ``changes.csv`` — every result of the study with the other value set and the change;
* ``netlists/<circuit>.cir`` — the same circuits as ngspice netlists;
* ``circuits.md`` — the values and where they come from, and every table above; with
  ``--ngspice`` also the comparison with ngspice; with ``--calibrate`` the calibration
  (:mod:`regen_suspension.study.calibration_report`: its files, the fit, the profiles).

The values (``--values``): ``calibrated`` (the default) are the unknowns fitted to the
thesis's figures (:data:`boost_converter_node.reference.VALUE_SETS`); ``uncalibrated``
are the values chosen before the fit (source resistance 1 Ω, boost inductor 10 mH,
filter capacitor 1 mF, silicon diodes 0.7 V / 0.05 Ω). The simulator's chain of the dead
zone and the energy account takes the calibrated diode (knee and slope, bridge and
boost) with the calibrated set, and keeps its own defaults (0.7 V / 0.02 Ω) with the
uncalibrated one; nothing else of the thesis's bench circuit describes the damper (its
machine, its 20 kHz converter and its filter are the damper's design).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from boost_converter_node.components import DiodeParams
from boost_converter_node.emulation import (
    SATURATED_LOW,
    DeadZoneSweep,
    EmulationRange,
    dead_zone_sweep,
)
from boost_converter_node.energy import EnergyAccount, account_energy
from boost_converter_node.errors import PowerChainError
from boost_converter_node.ngspice import NgspiceError
from boost_converter_node.params import PowerChainParams
from boost_converter_node.reference import (
    CHARGING_POWER_READINGS,
    CIRCUIT_NAMES,
    THESIS_FIGURES,
    THESIS_NO_CHARGE,
    VALUE_SETS,
    CircuitResult,
    ReferenceValues,
    ngspice_reference,
    reference_netlist,
    simulate_reference,
    value_set,
)
from boost_converter_node.switched import SwitchedSimulator, constant_emf
from regen_graph.contract import Mode
from regen_graph.wire import Command
from regen_suspension.study.calibration import (
    UNKNOWNS,
    CalibrationError,
    ConductionMode,
    Evaluation,
    conduction_mode,
    evaluate,
)
from regen_suspension.study.calibration_report import (
    MODE_COLUMNS,
    CalibrationStudy,
    calibration_markdown,
    engineering,
    mode_rows,
    run_calibration,
    write_calibration_files,
)
from regen_suspension.study.report import md_table, save_figure, write_csv

FloatArray = npt.NDArray[np.float64]

CIRCUIT_COLUMNS: tuple[str, ...] = (
    "circuit",
    "load",
    "v_rect_v",
    "v_out_v",
    "load_power_w",
    "battery_power_w",
    "efficiency",
)
"""Columns of ``circuits.csv``, in order."""

SENSITIVITY_COLUMNS: tuple[str, ...] = ("parameter", "value", "unit", *CIRCUIT_COLUMNS)
"""Columns of ``sensitivity.csv``, in order."""

DEFAULT_OUT_DIR = "results/circuits"
DEFAULT_DAMPING_NS_PER_M = 1388.0
"""The damping the converter emulates in the dead-zone sweep (c1, docs/model.md §2.2)."""

DIODE_MODELS: dict[str, DiodeParams] = {
    "schottky": DiodeParams(0.35, 0.03),
    "calibrated": ReferenceValues().diode,
    "silicon": DiodeParams(0.7, 0.05),
    "silicon-slow": DiodeParams(0.9, 0.15),
}
"""Diode models of the sensitivity: knee (V) and slope resistance (Ω)."""

CHANGES_COLUMNS: tuple[str, ...] = ("section", "quantity", "unit", "other", "this", "change")
"""Columns of ``changes.csv``: a result with the other value set, with this one, the change."""

THESIS_COLUMNS: tuple[str, ...] = (
    "figure",
    "thesis",
    "value",
    "calibrated",
    "calibrated_error",
    "uncalibrated",
    "uncalibrated_error",
)
"""Columns of ``thesis.csv``."""


class CircuitStudyError(ValueError):
    """The circuit study cannot run with the options given."""


@dataclass(frozen=True)
class Variation:
    """One parameter of the sensitivity: its name, unit and values."""

    parameter: str
    unit: str
    values: tuple[Any, ...]
    circuits: tuple[str, ...] = CIRCUIT_NAMES

    def apply(self, base: ReferenceValues, value: Any) -> ReferenceValues:
        """The reference values with this parameter set to value."""
        if self.parameter == "diode":
            return base.replace(diode=DIODE_MODELS[str(value)])
        return base.replace(**{self.parameter: value})


def _with(values: Sequence[float], base: float) -> tuple[float, ...]:
    """A grid with the base value in it, sorted."""
    return tuple(sorted({*values, float(base)}))


def variations(quick: bool = False, base: ReferenceValues | None = None) -> tuple[Variation, ...]:
    """The one-at-a-time variations of the sensitivity study, each through the base value."""
    b = base if base is not None else ReferenceValues()
    boost_only = ("B", "B-battery")
    if quick:
        return (
            Variation("source_resistance_ohm", "ohm", _with((0.1, 1.0), b.source_resistance_ohm)),
            Variation(
                "boost_inductance_h", "H", _with((4.7e-3, 22e-3), b.boost_inductance_h), boost_only
            ),
            Variation("filter_capacitance_f", "F", _with((1e-4, 1e-3), b.filter_capacitance_f)),
            Variation("diode", "", ("calibrated", "silicon")),
        )
    return (
        Variation(
            "source_resistance_ohm",
            "ohm",
            _with((0.01, 0.1, 0.2, 0.5, 1.0, 2.0), b.source_resistance_ohm),
        ),
        Variation(
            "boost_inductance_h",
            "H",
            _with((1e-3, 4.7e-3, 10e-3, 22e-3, 47e-3), b.boost_inductance_h),
            boost_only,
        ),
        Variation(
            "filter_capacitance_f",
            "F",
            _with((1e-5, 4.7e-5, 1e-4, 1e-3, 1e-2), b.filter_capacitance_f),
        ),
        Variation("diode", "", tuple(DIODE_MODELS)),
    )


@dataclass
class SensitivityRow:
    """One circuit at one varied value."""

    parameter: str
    value: Any
    unit: str
    result: CircuitResult

    def row(self) -> dict[str, Any]:
        """The CSV row."""
        return {
            "parameter": self.parameter,
            "value": self.value,
            "unit": self.unit,
            **self.result.row(),
        }


@dataclass
class SetResults:
    """The study's results with one value set (what ``changes.csv`` compares).

    Attributes:
        name: The value set's name (``calibrated``, ``uncalibrated``).
        values: Its reference values.
        chain: The simulator's chain of the dead zone and the energy account.
        circuits: The four reference circuits (switched model, two periods recorded).
        thesis: The circuits against the thesis's figures.
        modes: The conduction mode of each circuit.
        sweep: The dead-zone sweep of the chain.
        energy: The energy accounts of the quarter-car run, with and without the converter.
    """

    name: str
    values: ReferenceValues
    chain: PowerChainParams
    circuits: list[CircuitResult]
    thesis: Evaluation
    modes: list[ConductionMode]
    sweep: DeadZoneSweep
    energy: dict[str, EnergyAccount]


@dataclass
class CircuitStudyResult:
    """Everything the circuit study computed and wrote.

    Attributes:
        out_dir: The study directory.
        this: The results with the study's value set.
        other: The same results with the other value set (for ``changes.csv``).
        sensitivity: The one-at-a-time sensitivity around the study's values.
        spot_checks: Switched-model checks of the dead-zone sweep.
        ngspice: The four circuits by ngspice (with ``--ngspice``).
        calibration: The calibration (with ``--calibrate``).
        files: The files written.
        wall_time_s: Time taken (s).
    """

    out_dir: Path
    this: SetResults
    other: SetResults
    sensitivity: list[SensitivityRow]
    spot_checks: list[dict[str, float]]
    ngspice: list[CircuitResult] | None
    calibration: Any = None
    files: list[Path] = field(default_factory=list)
    wall_time_s: float = 0.0

    @property
    def values(self) -> ReferenceValues:
        """The study's reference values."""
        return self.this.values

    @property
    def circuits(self) -> list[CircuitResult]:
        """The four reference circuits with the study's values."""
        return self.this.circuits

    @property
    def sweep(self) -> DeadZoneSweep:
        """The dead-zone sweep with the study's chain."""
        return self.this.sweep

    @property
    def energy(self) -> dict[str, EnergyAccount]:
        """The energy accounts with the study's chain."""
        return self.this.energy


# ---------------------------------------------------------------------------- computing


def other_set_name(name: str) -> str:
    """The value set compared with ``name`` (calibrated ↔ uncalibrated)."""
    value_set(name)
    return next(n for n in VALUE_SETS if n != name)


def study_chain(values: ReferenceValues, base: PowerChainParams | None = None) -> PowerChainParams:
    """The simulator's chain for the dead zone and the energy account with a value set.

    The set's diode knee becomes the chain's bridge and boost diode knee: the thesis's
    figures identify the knee (A's voltage, at currents where the slope hardly matters);
    the slope is not identified (fixed in the fit), so the chain keeps its own. With the
    uncalibrated set (a 0.7 V knee) this is the simulator's default chain.

    Args:
        values: The reference values.
        base: The chain (default: the simulator's default :class:`PowerChainParams`).
    """
    chain = base if base is not None else PowerChainParams()
    knee = values.diode.forward_voltage_v

    def with_knee(d: DiodeParams) -> DiodeParams:
        return DiodeParams(knee, d.on_resistance_ohm)

    return chain.replace(
        rectifier=dataclasses.replace(chain.rectifier, diode=with_knee(chain.rectifier.diode)),
        boost=dataclasses.replace(chain.boost, diode=with_knee(chain.boost.diode)),
    )


def run_circuits(values: ReferenceValues | None = None) -> list[CircuitResult]:
    """The four reference circuits by the switched model (two source periods recorded)."""
    vals = values if values is not None else ReferenceValues()
    return [simulate_reference(name, vals, record_periods=2) for name in CIRCUIT_NAMES]


def run_set(
    name: str,
    values: ReferenceValues,
    chain: PowerChainParams,
    quick: bool,
    damping_ns_per_m: float,
    reading: str = "stored",
) -> SetResults:
    """The circuits, the thesis check, the dead zone and the energy account of one set."""
    circuits = run_circuits(values)
    return SetResults(
        name=name,
        values=values,
        chain=chain,
        circuits=circuits,
        thesis=evaluate(values, reading, steps_per_period=100),
        modes=[conduction_mode(r, values) for r in circuits],
        sweep=dead_zone_sweep(np.linspace(0.0, 1.5, 151), chain, damping_ns_per_m),
        energy=run_energy_accounts(chain, 100.0 if quick else 500.0, damping_ns_per_m),
    )


def run_sensitivity(
    values: ReferenceValues | None = None, quick: bool = False
) -> list[SensitivityRow]:
    """The reference circuits as each unknown value moves, one at a time."""
    base = values if values is not None else ReferenceValues()
    rows: list[SensitivityRow] = []
    for var in variations(quick, base):
        for value in var.values:
            vals = var.apply(base, value)
            for name in var.circuits:
                rows.append(
                    SensitivityRow(var.parameter, value, var.unit, simulate_reference(name, vals))
                )
    return rows


def _range_rows(rng: EmulationRange, converter: bool | None) -> list[tuple[str, str, float]]:
    if not converter:
        return [
            ("without converter: dead band", "m/s", rng.dead_band_mps),
            ("without converter: damping", "N·s/m", rng.damping_ns_per_m),
        ]
    return [
        ("with converter: dead band", "m/s", rng.dead_band_mps),
        ("with converter: c_max", "N·s/m", rng.max_damping_ns_per_m),
        ("with converter: emulated R_in", "ohm", rng.input_resistance_ohm),
        ("with converter: duty above the dead band", "", rng.low_velocity_duty),
        ("with converter: v_max", "m/s", rng.max_velocity_mps),
    ]


def _set_quantities(r: SetResults) -> list[tuple[str, str, str, float]]:
    """(section, quantity, unit, value) of everything ``changes.csv`` compares."""
    out: list[tuple[str, str, str, float]] = []
    for c in r.circuits:
        for key, unit in (
            ("v_rect_v", "V"),
            ("v_out_v", "V"),
            ("load_power_w", "W"),
            ("battery_power_w", "W"),
            ("source_power_w", "W"),
        ):
            out.append(("reference circuits", f"{c.circuit} {key}", unit, float(getattr(c, key))))
        out.append(("reference circuits", f"{c.circuit} efficiency", "", c.efficiency))
    for f, res in zip(THESIS_FIGURES, r.thesis.residuals, strict=True):
        out.append(("thesis figures", f"{f.label} error", "%", 100.0 * float(res)))
    out += [("dead zone", q, u, v) for q, u, v in _range_rows(r.sweep.without_range, None)]
    out += [("dead zone", q, u, v) for q, u, v in _range_rows(r.sweep.with_range, True)]
    for name, acc in r.energy.items():
        for q, v in acc.as_rows():
            out.append((f"energy ({name})", q, "J", v))
        out.append((f"energy ({name})", "efficiency (stored/mechanical)", "", acc.efficiency))
    return out


def changes(this: SetResults, other: SetResults) -> list[dict[str, Any]]:
    """Every compared result with the other set, with this one, and the relative change.

    The change is (this − other)/|other|, or empty where the other is 0 or not finite;
    for a quantity in % (a figure's error) it is the difference in percentage points.
    """
    rows = []
    for (sec, q, unit, b), (_, _, _, a) in zip(
        _set_quantities(other), _set_quantities(this), strict=True
    ):
        finite = math.isfinite(a) and math.isfinite(b)
        if unit == "%":
            change = f"{a - b:+.2f} points"
        elif finite and abs(b) > 1e-9:
            change = f"{100 * (a - b) / abs(b):+.2f} %"
        else:
            change = ""
        rows.append(
            {"section": sec, "quantity": q, "unit": unit, "other": b, "this": a, "change": change}
        )
    return rows


def spot_checks(
    params: PowerChainParams, sweep: DeadZoneSweep, velocities_mps: Sequence[float]
) -> list[dict[str, float]]:
    """Switched-model steady states at a few velocities of the dead-zone sweep.

    With the converter at the duty the averaged emulation law gives for that velocity, and
    without it; the harvested power is compared with the averaged sweep.
    """
    k = params.machine.machine_constant_n_per_a
    out: list[dict[str, float]] = []
    for v in velocities_mps:
        j = int(np.argmin(np.abs(sweep.velocity_mps - v)))
        vv = float(sweep.velocity_mps[j])
        row: dict[str, float] = {"velocity_mps": vv}
        for label, converter, curve in (
            ("with", True, sweep.with_converter),
            ("without", False, sweep.without_converter),
        ):
            circuit = params.circuit(converter=converter)
            if converter:
                sim = SwitchedSimulator(
                    circuit, constant_emf(k * vv), float(curve.duty[j]), steps_per_period=50
                )
                period = params.boost.period_s
            else:
                sim = SwitchedSimulator(circuit, constant_emf(k * vv), step_s=1e-5)
                period = 1e-3
            run = sim.periodic_steady_state(period, warmup_periods=20)
            energy = run.energies()
            row[f"{label}_force_n"] = k * run.mean(np.abs(run.source_current_a()))
            row[f"{label}_harvested_w"] = energy.battery_stored_j / energy.duration_s
            row[f"{label}_averaged_force_n"] = float(curve.force_n[j])
            row[f"{label}_averaged_harvested_w"] = float(curve.harvested_power_w[j])
        out.append(row)
    return out


def quarter_car_damper_velocity(
    length_m: float, speed_kmh: float = 60.0, road_class: str = "C", seed: int = 1
) -> tuple[FloatArray, float]:
    """Damper velocity of the passive quarter car on an ISO 8608 road (and its dt).

    Returns:
        (v_d samples after a 3 s lead-in, dt in s).
    """
    from quarter_car_node.integrator import simulate
    from quarter_car_node.vehicle import VehicleParams
    from road_profile_node.road import RoadSpec, generate_profile

    v = speed_kmh / 3.6
    lead_m = 3.0 * v
    _, y0 = generate_profile(RoadSpec.from_class(road_class), length_m + lead_m, 100.0, seed)
    dt = 0.01 / v
    result = simulate(VehicleParams(), y0, dt)
    n_lead = math.ceil(lead_m * 100.0)
    return np.asarray(result.damper_velocity_mps[n_lead:], dtype=np.float64), dt


def run_energy_accounts(
    params: PowerChainParams, length_m: float, damping_ns_per_m: float
) -> dict[str, EnergyAccount]:
    """Energy accounts of a quarter-car run, with and without the converter."""
    v, dt = quarter_car_damper_velocity(length_m)
    command = Command(Mode.REGENERATIVE, damping_ns_per_m)
    return {
        "with converter": account_energy(v, dt, params.replace(converter_enabled=True), command),
        "without converter": account_energy(
            v, dt, params.replace(converter_enabled=False), command
        ),
    }


# ---------------------------------------------------------------------------- figures


def plot_waveforms(result: CircuitResult, path: Path) -> Path:
    """EMF, rectified and load voltage, source and inductor current over two periods."""
    run = result.run
    if run is None:
        raise CircuitStudyError(f"circuit {result.circuit} has no recorded run")
    t_ms = (run.time_s - run.time_s[0]) * 1e3
    fig = Figure(figsize=(8.0, 5.6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t_ms, run.emf_v, label="EMF e(t)", color="0.5", lw=1.0)
    ax1.plot(t_ms, run.state("rectified_voltage_v"), label="rectified v_rect", lw=1.2)
    if run.circuit.boost is not None:
        ax1.plot(t_ms, run.state("output_voltage_v"), label="output v_out", lw=1.2)
    ax1.set_ylabel("voltage (V)")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(True, alpha=0.3)
    ax1.set_title(
        f"circuit {result.circuit}: v_rect {result.v_rect_v:.2f} V, v_out {result.v_out_v:.2f} V, "
        f"load {result.load_power_w:.3g} W"
    )
    ax2.plot(t_ms, run.source_current_a(), label="source current", lw=1.0)
    if run.circuit.boost is not None:
        ax2.plot(t_ms, run.state("inductor_current_a"), label="boost inductor current", lw=1.0)
    ax2.plot(t_ms, run.load_current_a(), label="load current", lw=1.0)
    ax2.set_xlabel("time (ms)")
    ax2.set_ylabel("current (A)")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_dead_zone(
    sweep: DeadZoneSweep, checks: list[dict[str, float]], params: PowerChainParams, path: Path
) -> Path:
    """Force, harvested power and duty over damper velocity, with and without converter."""
    v = sweep.velocity_mps
    on, off = sweep.with_converter, sweep.without_converter
    fig = Figure(figsize=(8.0, 9.0))
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    ax1.plot(
        v,
        sweep.ideal_force_n,
        "k:",
        lw=1.0,
        label=f"ideal damper c = {sweep.target_damping_ns_per_m:g} N·s/m",
    )
    ax1.plot(v, on.force_n, lw=1.6, label="with boost converter")
    ax1.plot(v, off.force_n, lw=1.6, label="without converter (bridge on battery)")
    sat = on.regime == SATURATED_LOW
    if np.any(sat):
        ax1.plot(v[sat], on.force_n[sat], "r.", ms=3, label="boost alone at D = 0 (cannot buck)")
    ax2.plot(v, sweep.ideal_power_w, "k:", lw=1.0, label="ideal damper c·v²")
    ax2.plot(v, on.harvested_power_w, lw=1.6, label="with converter: into the battery")
    ax2.plot(v, off.harvested_power_w, lw=1.6, label="without converter: into the battery")
    for c in checks:
        ax1.plot(c["velocity_mps"], c["with_force_n"], "o", mfc="none", color="C0")
        ax1.plot(c["velocity_mps"], c["without_force_n"], "s", mfc="none", color="C1")
        ax2.plot(c["velocity_mps"], c["with_harvested_w"], "o", mfc="none", color="C0")
        ax2.plot(c["velocity_mps"], c["without_harvested_w"], "s", mfc="none", color="C1")
    dz = sweep.without_range.dead_band_mps
    for ax in (ax1, ax2):
        ax.axvspan(0.0, dz, color="C1", alpha=0.08)
        ax.axvspan(0.0, sweep.with_range.dead_band_mps, color="C0", alpha=0.15)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    ax1.set_ylabel("damping force (N)")
    ax1.set_title(
        f"dead band {dz:.3f} m/s without converter, {sweep.with_range.dead_band_mps:.3f} m/s "
        "with it (markers: switched model)",
        fontsize=10,
    )
    ax2.set_ylabel("harvested power (W)")
    ax3.plot(v, on.duty, lw=1.6, label="duty cycle of the emulation")
    ax3.axhline(params.boost.max_duty, color="r", ls="--", lw=1.0, label="D_max")
    if math.isfinite(sweep.with_range.max_velocity_mps):
        ax3.axvline(
            sweep.with_range.max_velocity_mps, color="0.4", ls=":", lw=1.0, label="v_max (D → 0)"
        )
    ax3.set_xlabel("damper velocity (m/s)")
    ax3.set_ylabel("duty cycle")
    ax3.set_ylim(-0.02, 1.0)
    ax3.grid(True, alpha=0.3)
    ax3.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_sensitivity(rows: list[SensitivityRow], path: Path) -> Path:
    """Load/battery power of each circuit against each varied value."""
    params = list(dict.fromkeys(r.parameter for r in rows))
    fig = Figure(figsize=(10.0, 7.5))
    axes = fig.subplots(2, 2).ravel()
    for ax, name in zip(axes, params, strict=False):
        sel = [r for r in rows if r.parameter == name]
        labels = list(dict.fromkeys(str(r.value) for r in sel))
        for circuit in CIRCUIT_NAMES:
            pts = [r for r in sel if r.result.circuit == circuit]
            if not pts:
                continue
            y = [
                r.result.battery_power_w if r.result.load == "battery" else r.result.load_power_w
                for r in pts
            ]
            if max(y) <= 1e-9:
                continue  # A-battery: nothing flows whatever the values
            if name == "diode":
                x: list[float] = [labels.index(str(r.value)) for r in pts]
            else:
                x = [float(r.value) for r in pts]
            ax.plot(x, y, "o-", label=circuit)
        if name == "diode":
            ax.set_xticks(range(len(labels)))
            ax.set_xticklabels(labels)
        else:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_yscale("log")
        ax.set_xlabel(name)
        ax.set_ylabel("useful power (W)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        "sensitivity: power into the load (A, B) or the battery (B-battery); "
        "A-battery carries nothing"
    )
    fig.tight_layout()
    return save_figure(fig, path)


# ---------------------------------------------------------------------------- writing


UNCALIBRATED_WHY: dict[str, str] = {
    "source_resistance_ohm": "a small PM generator's winding",
    "diode_forward_voltage_v": "silicon (about 0.7 V)",
    "diode_on_resistance_ohm": "a 1N540x-class rectifier at a few amperes",
    "boost_inductance_h": "CCM on the battery, DCM on 1 kΩ (critical L = 16 mH)",
    "filter_capacitance_f": "as the output capacitor; 2.5 % ripple at 1 kΩ",
    "boost_inductor_resistance_ohm": "a 10 mH, few-ampere choke",
    "switch_resistance_ohm": "ideal otherwise",
}
"""Why each uncalibrated value was chosen (the module docstring of the reference circuits)."""


def _value_rows() -> list[tuple[Any, ...]]:
    cal, unc = VALUE_SETS["calibrated"], VALUE_SETS["uncalibrated"]
    return [
        (
            f"{u.label} {u.symbol}",
            engineering(u.get(cal), u.unit),
            engineering(u.get(unc), u.unit),
            f"{'fitted' if u.fitted else 'fixed'}: {u.why}",
            UNCALIBRATED_WHY[u.name],
        )
        for u in UNKNOWNS
    ]


def thesis_rows(this: SetResults, other: SetResults) -> list[dict[str, Any]]:
    """Rows of ``thesis.csv``: each figure, the thesis's value, both sets' values and errors."""
    sets = {this.name: this, other.name: other}
    cal, unc = sets["calibrated"], sets["uncalibrated"]
    rows: list[dict[str, Any]] = []
    for k, f in enumerate(THESIS_FIGURES):
        rows.append(
            {
                "figure": f.label,
                "thesis": f.printed,
                "value": f.value,
                "calibrated": float(cal.thesis.model[k]),
                "calibrated_error": f"{100 * cal.thesis.residuals[k]:+.3f} %",
                "uncalibrated": float(unc.thesis.model[k]),
                "uncalibrated_error": f"{100 * unc.thesis.residuals[k]:+.3f} %",
            }
        )

    def no_charge(r: SetResults) -> str:
        return "charges" if r.thesis.charges_where_the_thesis_does_not else "met"

    rows.append(
        {
            "figure": f"{THESIS_NO_CHARGE} charging_power_w",
            "thesis": "does not charge",
            "value": 0.0,
            "calibrated": cal.thesis.no_charge_w,
            "calibrated_error": no_charge(cal),
            "uncalibrated": unc.thesis.no_charge_w,
            "uncalibrated_error": no_charge(unc),
        }
    )
    return rows


def markdown_report(result: CircuitStudyResult, params: PowerChainParams | None = None) -> str:
    """The study as markdown: values, thesis, results, dead zone, energy, changes, sensitivity."""
    this, other = result.this, result.other
    chain = params if params is not None else this.chain
    out = [
        "# Power chain: reference circuits, dead zone, sensitivity",
        "",
        f"Value set of this study: **{this.name}** (``study circuits --values {this.name}``); "
        f"every result with the **{other.name}** set is in ``changes.csv`` and the last "
        "sections.",
        "",
        "## Values",
        "",
        "The reference circuits (docs/model.md §6.1) give the source (100 Hz, 7 V "
        "amplitude), the 1 kΩ load, the boost stage's timing (t_on 0.8 ms of 1 ms) and its "
        "1 mF output capacitor, and the 12 V / 0.2 Ω battery. The values they leave open, "
        "in the two sets:",
        "",
        md_table(
            ("value", "calibrated", "uncalibrated", "calibrated: from", "uncalibrated: why"),
            _value_rows(),
        ),
        "",
        "## Against the thesis's figures",
        "",
        "The thesis's PSpice results against the switched model with each set (100 steps per "
        f"PWM period); B-battery's 8.1 W read as the '{this.thesis.reading}' power: "
        f"{CHARGING_POWER_READINGS[this.thesis.reading]}.",
        "",
        md_table(
            THESIS_COLUMNS[:2] + THESIS_COLUMNS[3:],
            [[r[c] for c in THESIS_COLUMNS if c != "value"] for r in thesis_rows(this, other)],
        ),
        "",
        "Conduction of each circuit with the study's values:",
        "",
        md_table(MODE_COLUMNS, mode_rows(this.modes)),
        "",
    ]
    if result.calibration is not None:
        out += calibration_markdown(result.calibration)
    out += [
        "## Reference circuits (switched model, periodic steady state)",
        "",
        "Efficiency: power into the resistor, or into the battery's OCV, over the power of "
        "the source EMF (0 where nothing flows).",
        "",
        md_table(
            CIRCUIT_COLUMNS, [[r.row()[c] for c in CIRCUIT_COLUMNS] for r in result.circuits]
        ),
        "",
    ]
    if result.ngspice is not None:
        rows: list[tuple[Any, ...]] = []
        for m, n in zip(result.circuits, result.ngspice, strict=True):
            for key in ("v_rect_v", "v_out_v", "load_power_w", "battery_power_w"):
                a, b = getattr(m, key), getattr(n, key)
                rel = abs(a - b) / abs(b) if abs(b) > 1e-6 else 0.0
                rows.append((m.circuit, key, a, b, f"{100 * rel:.3f} %"))
        out += [
            "## Against ngspice",
            "",
            "The same netlists (``netlists/``) run by ngspice in batch mode, averaged over "
            "their last 10 source periods.",
            "",
            md_table(("circuit", "quantity", "model", "ngspice", "difference"), rows),
            "",
        ]
    out += _dead_zone_lines(result, chain)
    out += _energy_lines(result)
    out += _changes_lines(result)
    out += _sensitivity_lines(result)
    return "\n".join(out)


def _dead_zone_lines(result: CircuitStudyResult, params: PowerChainParams) -> list[str]:
    sw = result.sweep
    rng = sw.with_range
    mach, d, b, bat = params.machine, params.rectifier.diode, params.boost, params.battery
    diode_source = (
        f"the {result.this.name} knee, the simulator's slope"
        if abs(d.forward_voltage_v - PowerChainParams().rectifier.diode.forward_voltage_v) > 1e-12
        else "the simulator's default"
    )
    out = [
        "## Dead zone and damper emulation (the simulator's chain)",
        "",
        f"Machine K = {mach.machine_constant_n_per_a:g} N/A, coil {mach.coil_resistance_ohm:g} Ω; "
        f"bridge and boost diodes {d.forward_voltage_v:g} V / {d.on_resistance_ohm:g} Ω "
        f"({diode_source}); "
        f"boost {b.inductance_h * 1e6:g} µH at {b.switching_frequency_hz / 1e3:g} kHz, "
        f"D_max {b.max_duty:g}; battery {bat.open_circuit_voltage_v:g} V / "
        f"{bat.internal_resistance_ohm:g} Ω.",
        "",
        f"* without the converter nothing flows below (OCV + 2·V_f)/K = "
        f"{sw.without_range.dead_band_mps:.3f} m/s; above it the damping is "
        f"K²/(R_coil + 2·R_on + R_b) = {sw.without_range.damping_ns_per_m:.0f} N·s/m;",
        f"* with the converter the dead band is 2·V_f/K = {rng.dead_band_mps:.3f} m/s; the boost "
        f"input emulates R_in = {rng.input_resistance_ohm:.3f} Ω so that the machine makes "
        f"c = {rng.damping_ns_per_m:.0f} N·s/m (asked: {rng.target_damping_ns_per_m:.0f}); the "
        f"most it can emulate down to the dead band is c_max = {rng.max_damping_ns_per_m:.0f} "
        f"N·s/m (DCM resistor at D_max), at duty {rng.low_velocity_duty:.3f} just above the "
        "dead band;",
        f"* the emulation holds up to v_max = {rng.max_velocity_mps:.3f} m/s, where the duty "
        "reaches 0; "
        "beyond it a boost alone conducts straight through and the force rises above c·v "
        "(red in the figure); the simulator's chain then chops the machine voltage with the "
        "H-bridge (synchronous operation) to keep the law.",
        "",
    ]
    if result.spot_checks:
        rows = [
            (
                c["velocity_mps"],
                c["with_harvested_w"],
                c["with_averaged_harvested_w"],
                c["without_harvested_w"],
                c["without_averaged_harvested_w"],
            )
            for c in result.spot_checks
        ]
        out += [
            "Switched model against the averaged sweep (harvested power, W):",
            "",
            md_table(
                (
                    "v (m/s)",
                    "with: switched",
                    "with: averaged",
                    "without: switched",
                    "without: averaged",
                ),
                rows,
            ),
            "",
        ]
    return out


def _energy_lines(result: CircuitStudyResult) -> list[str]:
    out = [
        "## Energy over a quarter-car run",
        "",
        "Damper velocity of the passive quarter car (mechanical c1) on a class C road at "
        "60 km/h, fed open-loop to each chain: with the converter emulating "
        f"c = {result.sweep.target_damping_ns_per_m:g} N·s/m, and without it (the bridge "
        "straight on the battery, which takes less from the same motion). Energies in J; "
        "the stored energy is also recomputed from the battery's charge change.",
        "",
    ]
    names = list(result.energy)
    if names:
        first = result.energy[names[0]].as_rows()
        table_rows: list[list[Any]] = []
        for i, (label, _) in enumerate(first):
            table_rows.append([label, *[result.energy[n].as_rows()[i][1] for n in names]])
        table_rows.append(
            ["efficiency (stored/mechanical)", *[result.energy[n].efficiency for n in names]]
        )
        table_rows.append(
            [
                "stored from the charge change (ΔQ·OCV)",
                *[result.energy[n].stored_from_charge_j for n in names],
            ]
        )
        out += [md_table(("", *names), table_rows), ""]
    return out


def _changes_lines(result: CircuitStudyResult) -> list[str]:
    this, other = result.this, result.other
    keep = (
        "v_out_v",
        "battery_power_w",
        "load_power_w",
        "error",
        "dead band",
        "damping",
        "c_max",
        "v_max",
        "energy stored",
        "rectifier loss",
        "coil loss",
        "mechanical power in",
        "efficiency (stored",
    )
    rows = [
        (r["section"], r["quantity"], r["other"], r["this"], r["change"])
        for r in changes(this, other)
        if any(k in r["quantity"] for k in keep) and not r["quantity"].startswith("A-battery")
    ]
    return [
        f"## What the {this.name} values change (against {other.name})",
        "",
        f"The same study with the {other.name} set (``study circuits --values {other.name}``): "
        "the reference circuits, the thesis figures' errors, the dead zone and the energy "
        "account of the class C run. The dead zone and the energy account move only through "
        "the diode knee the chain takes from the set; every compared number is in "
        "``changes.csv``.",
        "",
        md_table(("section", "quantity", other.name, this.name, "change"), rows),
        "",
    ]


def _sensitivity_lines(result: CircuitStudyResult) -> list[str]:
    return [
        "## Sensitivity (one value at a time)",
        "",
        f"Each unknown moved alone around the {result.this.name} values.",
        "",
        md_table(
            (
                "parameter",
                "value",
                "circuit",
                "v_rect_v",
                "v_out_v",
                "useful power (W)",
                "efficiency",
            ),
            [
                (
                    r.parameter,
                    r.value,
                    r.result.circuit,
                    r.result.v_rect_v,
                    r.result.v_out_v,
                    r.result.battery_power_w
                    if r.result.load == "battery"
                    else r.result.load_power_w,
                    r.result.efficiency,
                )
                for r in result.sensitivity
            ],
        ),
        "",
    ]


def run_circuit_study(
    out_dir: str | os.PathLike[str] = DEFAULT_OUT_DIR,
    values_name: str = "calibrated",
    values: ReferenceValues | None = None,
    params: PowerChainParams | None = None,
    quick: bool = False,
    ngspice: bool = False,
    figures: bool = True,
    damping_ns_per_m: float = DEFAULT_DAMPING_NS_PER_M,
    reading: str = "stored",
    calibrate: bool = False,
    calibrate_from: str = "uncalibrated",
    starts: int | None = None,
    profile_points: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> CircuitStudyResult:
    """Run the circuit study and write its files.

    Args:
        out_dir: Study directory (created).
        values_name: The value set (``calibrated`` or ``uncalibrated``).
        values: Reference values to use instead of the set's (its name still picks the
            chain's diode and the set compared with).
        params: The simulator's chain before the set's diode goes in (default: the
            simulator's default).
        quick: Fewer sensitivity points, a shorter quarter-car run, a smaller calibration.
        ngspice: Also run the reference circuits in ngspice and compare.
        figures: Draw the PNG figures.
        damping_ns_per_m: Damping the converter emulates (N·s/m).
        reading: How B-battery's 8.1 W is read (``stored``, ``terminal``, ``source``).
        calibrate: Fit the unknowns to the thesis's figures, profile them, confirm in ngspice.
        calibrate_from: The value set the calibration's first start is.
        starts: Latin-hypercube starts of the calibration (default 7, quick 3).
        profile_points: Profile points over each bound (default 9, quick 5; 0: none).
        progress: Called with progress lines of the calibration.

    Returns:
        The results and the files written.

    Raises:
        CircuitStudyError: If ngspice is asked for but fails, or a value is bad.
    """
    t0 = time.perf_counter()
    try:
        base = value_set(values_name)
        other_name = other_set_name(values_name)
        start = value_set(calibrate_from)
    except PowerChainError as exc:
        raise CircuitStudyError(str(exc)) from None
    if reading not in CHARGING_POWER_READINGS:
        raise CircuitStudyError(
            f"unknown reading {reading!r}: allowed are {', '.join(CHARGING_POWER_READINGS)}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    vals = values if values is not None else base
    chain = study_chain(vals, params)
    other_vals = value_set(other_name)
    this = run_set(values_name, vals, chain, quick, damping_ns_per_m, reading)
    other = run_set(
        other_name,
        other_vals,
        study_chain(other_vals, params),
        quick,
        damping_ns_per_m,
        reading,
    )
    sensitivity = run_sensitivity(vals, quick)
    checks = spot_checks(chain, this.sweep, (0.2, 0.5) if quick else (0.1, 0.2, 0.4, 0.6, 0.9))
    spice: list[CircuitResult] | None = None
    if ngspice:
        try:
            spice = [ngspice_reference(name, vals) for name in CIRCUIT_NAMES]
        except NgspiceError as exc:
            raise CircuitStudyError(str(exc)) from None
    calibration: CalibrationStudy | None = None
    if calibrate:
        try:
            calibration = run_calibration(
                start,
                calibrate_from,
                reading,
                extra_starts=starts if starts is not None else (3 if quick else 7),
                profile_points=profile_points
                if profile_points is not None
                else (5 if quick else 9),
                fine_points=3 if quick else 8,
                refit_readings=not quick,
                progress=progress,
            )
        except CalibrationError as exc:
            raise CircuitStudyError(str(exc)) from None
    result = CircuitStudyResult(out, this, other, sensitivity, checks, spice, calibration)
    _write_files(result, figures)
    md = out / "circuits.md"
    md.write_text(markdown_report(result), encoding="utf-8")
    result.files.append(md)
    result.wall_time_s = time.perf_counter() - t0
    return result


def _write_files(result: CircuitStudyResult, figures: bool) -> None:
    out = result.out_dir
    files = result.files
    this, sweep, energy = result.this, result.sweep, result.energy
    files.append(
        write_csv(out / "circuits.csv", CIRCUIT_COLUMNS, [r.row() for r in result.circuits])
    )
    files.append(write_csv(out / "thesis.csv", THESIS_COLUMNS, thesis_rows(this, result.other)))
    files.append(write_csv(out / "changes.csv", CHANGES_COLUMNS, changes(this, result.other)))
    files.append(
        write_csv(
            out / "sensitivity.csv", SENSITIVITY_COLUMNS, [r.row() for r in result.sensitivity]
        )
    )
    sweep_cols = (
        "velocity_mps",
        "ideal_force_n",
        "with_force_n",
        "with_harvested_w",
        "with_duty",
        "with_regime",
        "without_force_n",
        "without_harvested_w",
    )
    sweep_rows = [
        dict(
            zip(
                sweep_cols,
                (
                    float(sweep.velocity_mps[i]),
                    float(sweep.ideal_force_n[i]),
                    float(sweep.with_converter.force_n[i]),
                    float(sweep.with_converter.harvested_power_w[i]),
                    float(sweep.with_converter.duty[i]),
                    int(sweep.with_converter.regime[i]),
                    float(sweep.without_converter.force_n[i]),
                    float(sweep.without_converter.harvested_power_w[i]),
                ),
                strict=True,
            )
        )
        for i in range(sweep.velocity_mps.size)
    ]
    files.append(write_csv(out / "dead_zone.csv", sweep_cols, sweep_rows))
    energy_cols = ("quantity", *energy)
    energy_rows = []
    labels = [label for label, _ in next(iter(energy.values())).as_rows()]
    for i, label in enumerate(labels):
        energy_rows.append(
            {"quantity": label, **{k: a.as_rows()[i][1] for k, a in energy.items()}}
        )
    files.append(write_csv(out / "energy.csv", energy_cols, energy_rows))
    net_dir = out / "netlists"
    net_dir.mkdir(exist_ok=True)
    for name in CIRCUIT_NAMES:
        p = net_dir / f"{name}.cir"
        p.write_text(reference_netlist(name, result.values), encoding="utf-8")
        files.append(p)
    if result.calibration is not None:
        files += write_calibration_files(result.calibration, out, figures)
    if figures:
        for r in result.circuits:
            files.append(plot_waveforms(r, out / f"waveforms_{r.circuit}.png"))
        files.append(plot_dead_zone(sweep, result.spot_checks, this.chain, out / "dead_zone.png"))
        files.append(plot_sensitivity(result.sensitivity, out / "sensitivity.png"))


# ---------------------------------------------------------------------------- command line


def add_circuit_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the circuit study's options to a (sub)parser."""
    parser.add_argument(
        "--out",
        default=DEFAULT_OUT_DIR,
        metavar="DIR",
        help=f"output directory (default: {DEFAULT_OUT_DIR})",
    )
    parser.add_argument(
        "--values",
        default="calibrated",
        choices=tuple(VALUE_SETS),
        help="the reference circuits' unknown values: fitted to the thesis (calibrated, the "
        "default) or as chosen before the fit (uncalibrated)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="fewer sensitivity points, a 100 m quarter-car run, a smaller calibration",
    )
    parser.add_argument(
        "--ngspice",
        action="store_true",
        help="also run the reference circuits in ngspice and compare (needs ngspice)",
    )
    parser.add_argument(
        "--calibrate",
        action="store_true",
        help="fit the unknowns to the thesis's four results, profile what they identify, "
        "confirm in ngspice (minutes; needs ngspice)",
    )
    parser.add_argument(
        "--reading",
        default="stored",
        choices=tuple(CHARGING_POWER_READINGS),
        help="how B-battery's 8.1 W is read: power into the OCV (stored, the default), at "
        "the terminals, or the source's",
    )
    parser.add_argument(
        "--calibrate-from",
        default="uncalibrated",
        choices=tuple(VALUE_SETS),
        help="the value set the calibration's first start is (default: uncalibrated)",
    )
    parser.add_argument(
        "--starts",
        type=_count_arg,
        default=None,
        metavar="N",
        help="Latin-hypercube starts of the calibration added to the first (default 7, quick 3)",
    )
    parser.add_argument(
        "--profile-points",
        type=_count_arg,
        default=None,
        metavar="N",
        help="profile points over each unknown's bounds (default 9, quick 5; 0: no profiles)",
    )
    parser.add_argument(
        "--damping",
        type=float,
        default=DEFAULT_DAMPING_NS_PER_M,
        metavar="NS_PER_M",
        help=f"damping the converter emulates (default: {DEFAULT_DAMPING_NS_PER_M:g} N·s/m)",
    )
    parser.add_argument("--no-figures", action="store_true", help="CSV and markdown only")


def _count_arg(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return n


def main_circuits(args: argparse.Namespace) -> int:
    """Run the study from parsed options; print the tables; return the exit code."""

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    try:
        result = run_circuit_study(
            out_dir=args.out,
            values_name=str(getattr(args, "values", "calibrated")),
            quick=bool(getattr(args, "quick", False)),
            ngspice=bool(getattr(args, "ngspice", False)),
            figures=not getattr(args, "no_figures", False),
            damping_ns_per_m=float(getattr(args, "damping", DEFAULT_DAMPING_NS_PER_M)),
            reading=str(getattr(args, "reading", "stored")),
            calibrate=bool(getattr(args, "calibrate", False)),
            calibrate_from=str(getattr(args, "calibrate_from", "uncalibrated")),
            starts=getattr(args, "starts", None),
            profile_points=getattr(args, "profile_points", None),
            progress=progress,
        )
    except (CircuitStudyError, PowerChainError) as exc:
        print(f"study circuits: error: {exc}", file=sys.stderr)
        return 2
    print(f"values: {result.this.name}")
    print(
        md_table(CIRCUIT_COLUMNS, [[r.row()[c] for c in CIRCUIT_COLUMNS] for r in result.circuits])
    )
    print()
    cols = [c for c in THESIS_COLUMNS if c != "value"]
    print(md_table(cols, [[r[c] for c in cols] for r in thesis_rows(result.this, result.other)]))
    if result.calibration is not None:
        best = result.calibration.best
        print(
            f"\ncalibration: largest error {100 * result.calibration.final.max_abs_residual:.3f} %"
            f" at {best.values.source_resistance_ohm:.4g} Ω, "
            f"{best.values.diode.forward_voltage_v:.4g} V, "
            f"{best.values.boost_inductance_h * 1e3:.4g} mH, "
            f"{best.values.filter_capacitance_f * 1e6:.4g} µF"
        )
    print(f"\nwrote {len(result.files)} files to {result.out_dir} in {result.wall_time_s:.1f} s")
    return 0
