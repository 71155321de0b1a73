"""Circuit study: the four reference circuits of SPEC 3, the dead zone, and the sensitivity.

``study circuits --out DIR`` writes:

* ``circuits.csv`` — one row per reference circuit (A, B, A-battery, B-battery) with the
  columns of :data:`CIRCUIT_COLUMNS`, from the switched model in periodic steady state;
* ``waveforms_<circuit>.png`` — two source periods of EMF, voltages and currents;
* ``dead_zone.csv`` and ``dead_zone.png`` — damping force, harvested power and duty cycle
  over the damper velocity, with and without the boost converter (the chain of the
  simulator: K = 40 N/A machine, 12 V battery), the converter emulating c1 = 1388 N·s/m,
  with switched-model spot checks;
* ``sensitivity.csv`` and ``sensitivity.png`` — the results as the values SPEC 3 does not
  give (source resistance, boost inductance, filter capacitance, diode model) move,
  one at a time;
* ``energy.csv`` — where the mechanical energy of a quarter-car run goes (class C road at
  60 km/h), with and without the converter;
* ``netlists/<circuit>.cir`` — the same circuits as ngspice netlists;
* ``circuits.md`` — the values chosen and why, and every table above; with ``--ngspice``
  also the comparison with ngspice.

Values chosen for what SPEC 3 leaves open (see :mod:`boost_converter_node.reference`):
source resistance 1 Ω (a small generator's winding), boost inductor 10 mH with 0.1 Ω
(continuous conduction on the battery, discontinuous on 1 kΩ, whose critical inductance
is 16 mH), filter capacitor 1 mF (as the output capacitor), silicon diodes modelled
piecewise-linear with a 0.7 V knee and 0.05 Ω, switch on-resistance 0.05 Ω.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from boost_converter_node.components import DiodeParams
from boost_converter_node.emulation import SATURATED_LOW, DeadZoneSweep, dead_zone_sweep
from boost_converter_node.energy import EnergyAccount, account_energy
from boost_converter_node.errors import PowerChainError
from boost_converter_node.ngspice import NgspiceError
from boost_converter_node.params import PowerChainParams
from boost_converter_node.reference import (
    CIRCUIT_NAMES,
    CircuitResult,
    ReferenceValues,
    ngspice_reference,
    reference_netlist,
    simulate_reference,
)
from boost_converter_node.switched import SwitchedSimulator, constant_emf
from regen_graph.contract import Mode
from regen_graph.wire import Command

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
"""The damping the converter emulates in the dead-zone sweep (SPEC 2's c1)."""

DIODE_MODELS: dict[str, DiodeParams] = {
    "schottky": DiodeParams(0.35, 0.03),
    "silicon": DiodeParams(0.7, 0.05),
    "silicon-slow": DiodeParams(0.9, 0.15),
}
"""Diode models of the sensitivity: knee (V) and slope resistance (Ω)."""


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


def variations(quick: bool = False) -> tuple[Variation, ...]:
    """The one-at-a-time variations of the sensitivity study."""
    if quick:
        return (
            Variation("source_resistance_ohm", "ohm", (0.5, 1.0, 2.0)),
            Variation("boost_inductance_h", "H", (4.7e-3, 10e-3, 22e-3), ("B", "B-battery")),
            Variation("filter_capacitance_f", "F", (3.3e-4, 1e-3, 3.3e-3)),
            Variation("diode", "", ("schottky", "silicon")),
        )
    return (
        Variation("source_resistance_ohm", "ohm", (0.2, 0.5, 1.0, 2.0, 5.0)),
        Variation(
            "boost_inductance_h",
            "H",
            (1e-3, 2.2e-3, 4.7e-3, 10e-3, 22e-3, 47e-3),
            ("B", "B-battery"),
        ),
        Variation("filter_capacitance_f", "F", (1e-4, 3.3e-4, 1e-3, 3.3e-3, 1e-2)),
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
class CircuitStudyResult:
    """Everything the circuit study computed and wrote."""

    out_dir: Path
    values: ReferenceValues
    circuits: list[CircuitResult]
    sensitivity: list[SensitivityRow]
    sweep: DeadZoneSweep
    spot_checks: list[dict[str, float]]
    energy: dict[str, EnergyAccount]
    ngspice: list[CircuitResult] | None
    files: list[Path] = field(default_factory=list)
    wall_time_s: float = 0.0


# ---------------------------------------------------------------------------- computing


def run_circuits(values: ReferenceValues | None = None) -> list[CircuitResult]:
    """The four reference circuits by the switched model (two source periods recorded)."""
    vals = values if values is not None else ReferenceValues()
    return [simulate_reference(name, vals, record_periods=2) for name in CIRCUIT_NAMES]


def run_sensitivity(
    values: ReferenceValues | None = None, quick: bool = False
) -> list[SensitivityRow]:
    """The reference circuits as each unknown value moves, one at a time."""
    base = values if values is not None else ReferenceValues()
    rows: list[SensitivityRow] = []
    for var in variations(quick):
        for value in var.values:
            vals = var.apply(base, value)
            for name in var.circuits:
                rows.append(
                    SensitivityRow(var.parameter, value, var.unit, simulate_reference(name, vals))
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


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path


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
    return _save(fig, path)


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
    return _save(fig, path)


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
    return _save(fig, path)


# ---------------------------------------------------------------------------- writing


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        # Rounding noise of a circuit that carries nothing (A-battery) prints as 0.
        return "0" if abs(x) < 1e-9 else f"{x:.6g}"
    return str(x)


def _write_csv(path: Path, columns: Sequence[str], rows: list[dict[str, Any]]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([_fmt(r[c]) for c in columns])
    return path


def _md_table(columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(x) for x in r) + " |")
    return "\n".join(lines)


def markdown_report(result: CircuitStudyResult, params: PowerChainParams) -> str:
    """The study as markdown: values and why, results, dead zone, sensitivity, energy."""
    vals = result.values
    out = [
        "# Power chain: reference circuits, dead zone, sensitivity",
        "",
        "## Values",
        "",
        "SPEC 3 gives the source (100 Hz, 7 V amplitude), the 1 kΩ load, the boost stage's "
        "timing (t_on 0.8 ms of 1 ms) and its 1 mF output capacitor, and the 12 V / 0.2 Ω "
        "battery. The values it leaves open were chosen as follows.",
        "",
        _md_table(
            ("value", "chosen", "why"),
            [
                (
                    "source resistance",
                    f"{vals.source_resistance_ohm:g} Ω",
                    "winding of a small PM generator whose EMF peaks at 12 V",
                ),
                (
                    "boost inductance",
                    f"{vals.boost_inductance_h * 1e3:g} mH, "
                    f"{vals.boost_inductor_resistance_ohm:g} Ω",
                    "CCM on the battery (ripple ≈ 0.2 A), DCM on 1 kΩ (critical L = 16 mH)",
                ),
                (
                    "filter capacitance",
                    f"{vals.filter_capacitance_f * 1e3:g} mF",
                    "as the output capacitor; 2.5 % ripple at 1 kΩ",
                ),
                (
                    "diodes",
                    f"{vals.diode.forward_voltage_v:g} V knee, {vals.diode.on_resistance_ohm:g} Ω",
                    "silicon (SPEC: about 0.7 V), piecewise-linear (ngspice sidiode)",
                ),
                ("switch", f"{vals.switch_resistance_ohm:g} Ω on", "ideal otherwise"),
            ],
        ),
        "",
        "## Reference circuits (switched model, periodic steady state)",
        "",
        "Efficiency: power into the resistor, or into the battery's OCV, over the power of "
        "the source EMF (0 where nothing flows).",
        "",
        _md_table(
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
            _md_table(("circuit", "quantity", "model", "ngspice", "difference"), rows),
            "",
        ]
    sw = result.sweep
    rng = sw.with_range
    mach, d, b, bat = params.machine, params.rectifier.diode, params.boost, params.battery
    out += [
        "## Dead zone and damper emulation (the simulator's chain)",
        "",
        f"Machine K = {mach.machine_constant_n_per_a:g} N/A, coil {mach.coil_resistance_ohm:g} Ω; "
        f"bridge diodes {d.forward_voltage_v:g} V / {d.on_resistance_ohm:g} Ω; "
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
        rows = []
        for c in result.spot_checks:
            rows.append(
                (
                    c["velocity_mps"],
                    c["with_harvested_w"],
                    c["with_averaged_harvested_w"],
                    c["without_harvested_w"],
                    c["without_averaged_harvested_w"],
                )
            )
        out += [
            "Switched model against the averaged sweep (harvested power, W):",
            "",
            _md_table(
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
    out += [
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
        out += [_md_table(("", *names), table_rows), ""]
    out += [
        "## Sensitivity (one value at a time)",
        "",
        _md_table(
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
    return "\n".join(out)


def run_circuit_study(
    out_dir: str | os.PathLike[str] = DEFAULT_OUT_DIR,
    values: ReferenceValues | None = None,
    params: PowerChainParams | None = None,
    quick: bool = False,
    ngspice: bool = False,
    figures: bool = True,
    damping_ns_per_m: float = DEFAULT_DAMPING_NS_PER_M,
) -> CircuitStudyResult:
    """Run the circuit study and write its files.

    Args:
        out_dir: Study directory (created).
        values: Reference circuit values (default :class:`ReferenceValues`).
        params: The simulator's chain for the dead zone and the energy account.
        quick: Fewer sensitivity points and a shorter quarter-car run.
        ngspice: Also run the reference circuits in ngspice and compare.
        figures: Draw the PNG figures.
        damping_ns_per_m: Damping the converter emulates (N·s/m).

    Returns:
        The results and the files written.

    Raises:
        CircuitStudyError: If ngspice is asked for but fails, or a value is bad.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    vals = values if values is not None else ReferenceValues()
    chain = params if params is not None else PowerChainParams()
    circuits = run_circuits(vals)
    sensitivity = run_sensitivity(vals, quick)
    sweep = dead_zone_sweep(np.linspace(0.0, 1.5, 151), chain, damping_ns_per_m)
    checks = spot_checks(chain, sweep, (0.2, 0.5) if quick else (0.1, 0.2, 0.4, 0.6, 0.9))
    energy = run_energy_accounts(chain, 100.0 if quick else 500.0, damping_ns_per_m)
    spice: list[CircuitResult] | None = None
    if ngspice:
        try:
            spice = [ngspice_reference(name, vals) for name in CIRCUIT_NAMES]
        except NgspiceError as exc:
            raise CircuitStudyError(str(exc)) from None
    result = CircuitStudyResult(out, vals, circuits, sensitivity, sweep, checks, energy, spice)
    files = result.files
    files.append(_write_csv(out / "circuits.csv", CIRCUIT_COLUMNS, [r.row() for r in circuits]))
    files.append(
        _write_csv(out / "sensitivity.csv", SENSITIVITY_COLUMNS, [r.row() for r in sensitivity])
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
    files.append(_write_csv(out / "dead_zone.csv", sweep_cols, sweep_rows))
    energy_cols = ("quantity", *energy)
    energy_rows = []
    labels = [label for label, _ in next(iter(energy.values())).as_rows()]
    for i, label in enumerate(labels):
        energy_rows.append(
            {"quantity": label, **{k: a.as_rows()[i][1] for k, a in energy.items()}}
        )
    files.append(_write_csv(out / "energy.csv", energy_cols, energy_rows))
    net_dir = out / "netlists"
    net_dir.mkdir(exist_ok=True)
    for name in CIRCUIT_NAMES:
        p = net_dir / f"{name}.cir"
        p.write_text(reference_netlist(name, vals), encoding="utf-8")
        files.append(p)
    if figures:
        for r in circuits:
            files.append(plot_waveforms(r, out / f"waveforms_{r.circuit}.png"))
        files.append(plot_dead_zone(sweep, checks, chain, out / "dead_zone.png"))
        files.append(plot_sensitivity(sensitivity, out / "sensitivity.png"))
    md = out / "circuits.md"
    md.write_text(markdown_report(result, chain), encoding="utf-8")
    files.append(md)
    result.wall_time_s = time.perf_counter() - t0
    return result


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
        "--quick",
        action="store_true",
        help="three values per sensitivity parameter and a 100 m quarter-car run",
    )
    parser.add_argument(
        "--ngspice",
        action="store_true",
        help="also run the reference circuits in ngspice and compare (needs ngspice)",
    )
    parser.add_argument(
        "--damping",
        type=float,
        default=DEFAULT_DAMPING_NS_PER_M,
        metavar="NS_PER_M",
        help=f"damping the converter emulates (default: {DEFAULT_DAMPING_NS_PER_M:g} N·s/m)",
    )
    parser.add_argument("--no-figures", action="store_true", help="CSV and markdown only")


def main_circuits(args: argparse.Namespace) -> int:
    """Run the study from parsed options; print the table; return the exit code."""
    try:
        result = run_circuit_study(
            out_dir=args.out,
            quick=bool(getattr(args, "quick", False)),
            ngspice=bool(getattr(args, "ngspice", False)),
            figures=not getattr(args, "no_figures", False),
            damping_ns_per_m=float(getattr(args, "damping", DEFAULT_DAMPING_NS_PER_M)),
        )
    except (CircuitStudyError, PowerChainError) as exc:
        print(f"study circuits: error: {exc}", file=sys.stderr)
        return 2
    print(
        _md_table(
            CIRCUIT_COLUMNS, [[r.row()[c] for c in CIRCUIT_COLUMNS] for r in result.circuits]
        )
    )
    print(f"\nwrote {len(result.files)} files to {result.out_dir} in {result.wall_time_s:.1f} s")
    return 0
