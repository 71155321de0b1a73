"""The four reference circuits (A, B, A-battery, B-battery), by model and by ngspice.

The reference thesis gives (docs/model.md §6): a 100 Hz sine source of 7 V amplitude with
an internal resistance, a full bridge, a filter capacitor, and a 1 kΩ load (A); the same
with a boost stage switched at 1 kHz, D = 0.8, and 1 mF across the load (B); both again on
a 12 V battery of 0.2 Ω (A-battery, B-battery), and its PSpice results for them
(:data:`THESIS_FIGURES`).
It leaves open the source resistance, the inductance, the filter capacitance and the
diode model. Two sets of values for them (:data:`VALUE_SETS`):

* ``calibrated`` (the defaults of :class:`ReferenceValues`): the four unknowns that the
  thesis's figures pin, fitted to all of them at once with the switched model and
  confirmed in ngspice (``study circuits --calibrate``; the fit is
  :mod:`regen_suspension.study.calibration`, its report ``docs/results/circuits/``).
  Every figure is met within 0.04 %; the values that meet them all within 2 % form a
  one-parameter family along which R_s, V_f and C_f trade (its range in brackets):

  - **diode knee 0.4658 V** (0.2-0.51 V: a Schottky-class knee; a silicon 0.7 V misses
    A and B by several percent whatever the rest): A's 5.58 V is the amplitude less two
    knees less the ripple;
  - **filter capacitance 22.24 µF** (11-39 µF): A's power/voltage pair, 31.23 mW against
    5.58²/1 kΩ = 31.14 mW: the 0.3 % excess is the ripple of the load voltage;
  - **boost inductance 12.21 mH** (11.2-19.5 mH): B's 24.41 V; B runs discontinuous in
    part of each source period, so its gain (6.9 over its own rectified voltage) depends
    on L;
  - **source resistance 0.04187 Ω** (up to 0.23 Ω): B-battery's 8.1 W into the OCV; only
    the loop R_s + 2·R_on ≈ 0.14 Ω is identified (R_s and the bridge diodes' slope are in
    series);

  fixed (not separately identified, each is in series with R_s in B-battery and hardly
  matters elsewhere), at the choices below: the diodes' slope 0.05 Ω, the inductor's
  0.1 Ω, the switch's 0.05 Ω; the boost diode is the bridge's part; no source inductance.

* ``uncalibrated`` (:data:`UNCALIBRATED_VALUES`), the values chosen before the fit, and why:

  - **source resistance 1 Ω**: a small permanent-magnet generator whose EMF peaks at 12 V
    (the 7 V source is below the machine maximum) has a winding of the order of an ohm; the
    damper machine of the chain has 0.5 Ω;
  - **boost inductance 10 mH with 0.1 Ω**: at 1 kHz the on-time is 0.8 ms; 10 mH keeps the
    current ripple on the battery (V_in·D·T/L ≈ 0.2 A) well below the mean current, i.e.
    the stage is in continuous conduction there (where its input sits at
    (1 − D)·(12 V + V_D)), while the light 1 kΩ load leaves it in discontinuous conduction
    (the critical inductance for CCM at 1 kΩ is D·(1 − D)²·R·T/2 = 16 mH); 0.1 Ω is a
    typical winding resistance for a 10 mH, few-ampere choke;
  - **filter capacitance 1 mF**: the same as the given output capacitor; with the
    1 kΩ load the 200 Hz ripple is then 2.5 %;
  - **diodes**: silicon (about 0.7 V), modelled piecewise-linear, 0.7 V knee and
    0.05 Ω slope (a 1N540x-class rectifier at a few amperes); the switch is ideal with
    0.05 Ω on-resistance.

:func:`simulate_reference` runs one circuit to its periodic steady state with the switched
model; :func:`ngspice_reference` runs the same netlist in ngspice. Both report the window
averages in the circuit study's columns.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from boost_converter_node.components import (
    BatteryParams,
    BoostParams,
    DiodeParams,
    ResistorLoad,
)
from boost_converter_node.errors import PowerChainError, require_duty, require_positive
from boost_converter_node.ngspice import chain_netlist, ngspice_averages, run_ngspice
from boost_converter_node.switched import ChainCircuit, SwitchedRun, SwitchedSimulator, sine_emf

CIRCUIT_NAMES: tuple[str, ...] = ("A", "B", "A-battery", "B-battery")
"""The reference circuits of docs/model.md §6.1, in order."""

MAX_RECORD_SUBSTEPS = 16
"""Most sub-steps per step of the recorded period (:func:`simulate_reference`)."""


@dataclass(frozen=True)
class ReferenceValues:
    """Component values of the reference circuits (given, and the calibrated unknowns).

    The circuits and the values are docs/model.md §6.1 and §6.3.

    The defaults are the ``calibrated`` set (see the module docstring for where each
    value comes from); :data:`UNCALIBRATED_VALUES` is the set chosen before the fit.

    Attributes:
        source_amplitude_v: Source amplitude (V) (given: 7 V).
        source_frequency_hz: Source frequency (Hz) (given: 100 Hz).
        source_resistance_ohm: Source internal resistance (Ω) (fitted: 0.04187 Ω).
        source_inductance_h: Source inductance (H) (given: a source with a resistance; none).
        filter_capacitance_f: Filter capacitor (F) (fitted: 22.24 µF).
        diode: Rectifier and boost diodes (knee fitted: 0.4658 V; slope fixed: 0.05 Ω).
        boost_inductance_h: Boost inductance (H) (fitted: 12.21 mH).
        boost_inductor_resistance_ohm: Its resistance (Ω) (fixed: 0.1 Ω).
        switch_resistance_ohm: Switch on-resistance (Ω) (fixed: 0.05 Ω).
        switching_frequency_hz: PWM frequency (Hz) (given: 1 kHz).
        duty: Duty cycle (given: t_on 0.8 ms of 1 ms).
        output_capacitance_f: Capacitor across the load in B (F) (given: 1 mF).
        load_resistance_ohm: Resistive load (Ω) (given: 1 kΩ).
        battery: Battery load (given: 12 V, 0.2 Ω).
    """

    source_amplitude_v: float = 7.0
    source_frequency_hz: float = 100.0
    source_resistance_ohm: float = 0.04187
    source_inductance_h: float = 0.0
    filter_capacitance_f: float = 22.24e-6
    diode: DiodeParams = field(default_factory=lambda: DiodeParams(0.4658, 0.05))
    boost_inductance_h: float = 12.21e-3
    boost_inductor_resistance_ohm: float = 0.1
    switch_resistance_ohm: float = 0.05
    switching_frequency_hz: float = 1000.0
    duty: float = 0.8
    output_capacitance_f: float = 1.0e-3
    load_resistance_ohm: float = 1000.0
    battery: BatteryParams = field(default_factory=lambda: BatteryParams(12.0, 0.2))

    def __post_init__(self) -> None:
        require_positive("source_amplitude_v", self.source_amplitude_v)
        require_positive("source_frequency_hz", self.source_frequency_hz)
        require_duty("duty", self.duty)
        ratio = self.switching_frequency_hz / self.source_frequency_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise PowerChainError(
                "switching_frequency_hz must be a whole multiple of source_frequency_hz "
                f"(for a common period), got {self.switching_frequency_hz!r} and "
                f"{self.source_frequency_hz!r}"
            )

    def replace(self, **changes: Any) -> ReferenceValues:
        """A copy with some values replaced."""
        return dataclasses.replace(self, **changes)

    @property
    def boost(self) -> BoostParams:
        """The boost stage of B."""
        return BoostParams(
            inductance_h=self.boost_inductance_h,
            inductor_resistance_ohm=self.boost_inductor_resistance_ohm,
            switch_resistance_ohm=self.switch_resistance_ohm,
            diode=self.diode,
            output_capacitance_f=self.output_capacitance_f,
            switching_frequency_hz=self.switching_frequency_hz,
            max_duty=max(0.95, self.duty),
        )

    def circuit(self, name: str) -> ChainCircuit:
        """One reference circuit by name (A, B, A-battery, B-battery)."""
        if name not in CIRCUIT_NAMES:
            raise PowerChainError(
                f"unknown circuit {name!r}: allowed are {', '.join(CIRCUIT_NAMES)}"
            )
        load: BatteryParams | ResistorLoad = (
            self.battery if name.endswith("battery") else ResistorLoad(self.load_resistance_ohm)
        )
        return ChainCircuit(
            source_resistance_ohm=self.source_resistance_ohm,
            source_inductance_h=self.source_inductance_h,
            bridge_diode=self.diode,
            filter_capacitance_f=self.filter_capacitance_f,
            load=load,
            boost=self.boost if name.startswith("B") else None,
        )

    @property
    def source_period_s(self) -> float:
        """Period of the source, also a whole number of PWM periods (s)."""
        return 1.0 / self.source_frequency_hz


UNCALIBRATED_VALUES = ReferenceValues(
    source_resistance_ohm=1.0,
    filter_capacitance_f=1.0e-3,
    diode=DiodeParams(0.7, 0.05),
    boost_inductance_h=10.0e-3,
)
"""The values chosen before the calibration (module docstring: why each)."""

VALUE_SETS: dict[str, ReferenceValues] = {
    "calibrated": ReferenceValues(),
    "uncalibrated": UNCALIBRATED_VALUES,
}
"""The named value sets of the reference circuits; ``calibrated`` is the default."""


def value_set(name: str) -> ReferenceValues:
    """One named value set (``calibrated`` or ``uncalibrated``).

    Raises:
        PowerChainError: If there is no set of that name.
    """
    try:
        return VALUE_SETS[name]
    except KeyError:
        raise PowerChainError(
            f"unknown value set {name!r}: allowed are {', '.join(VALUE_SETS)}"
        ) from None


CHARGING_POWER_READINGS: dict[str, str] = {
    "stored": "mean power into the battery's OCV (what charges it, ∫OCV·i dt over time)",
    "terminal": "mean power into the battery's terminals (OCV and its 0.2 Ω)",
    "source": "mean power the source EMF delivers while B charges the battery",
}
"""Readings of the thesis's "B charges the battery at 8.1 W"; ``stored`` is the literal one."""


@dataclass(frozen=True)
class ThesisFigure:
    """One PSpice result of the reference thesis for a reference circuit.

    Attributes:
        circuit: A, B, A-battery or B-battery.
        quantity: ``v_out_v`` (mean load voltage), ``load_power_w`` (mean load power) or
            ``charging_power_w`` (the battery's charging power, read as one of
            :data:`CHARGING_POWER_READINGS`).
        value: The thesis's value (V or W).
        printed: The value as the thesis prints it (its digits).
    """

    circuit: str
    quantity: str
    value: float
    printed: str

    @property
    def label(self) -> str:
        """Short name, e.g. ``A v_out_v``."""
        return f"{self.circuit} {self.quantity}"

    @property
    def rounding(self) -> float:
        """Half a unit of the last printed digit, relative to the value (the printed precision)."""
        number = self.printed.split()[0]
        decimals = len(number.split(".")[1]) if "." in number else 0
        return 0.5 * 10.0**-decimals / abs(float(number))

    def model_value(self, result: CircuitResult, reading: str = "stored") -> float:
        """The model's value of this figure in a circuit result.

        Args:
            result: The circuit's result (the same circuit).
            reading: How a charging power is read (:data:`CHARGING_POWER_READINGS`).
        """
        if result.circuit != self.circuit:
            raise PowerChainError(f"figure {self.label} needs circuit {self.circuit}")
        if self.quantity == "charging_power_w":
            return result.charging_power_w(reading)
        return float(getattr(result, self.quantity))


THESIS_FIGURES: tuple[ThesisFigure, ...] = (
    ThesisFigure("A", "v_out_v", 5.58, "5.58 V"),
    ThesisFigure("A", "load_power_w", 31.23e-3, "31.23 mW"),
    ThesisFigure("B", "v_out_v", 24.41, "24.41 V"),
    ThesisFigure("B", "load_power_w", 595.99e-3, "595.99 mW"),
    ThesisFigure("B-battery", "charging_power_w", 8.1, "8.1 W"),
)
"""The thesis's PSpice results (docs/model.md §6.2): A and B on 1 kΩ, B on the battery.

The fourth result, "A on the battery does not charge it", is :data:`THESIS_NO_CHARGE`.
"""

THESIS_NO_CHARGE = "A-battery"
"""The circuit the thesis finds cannot charge the battery (charging power 0)."""


@dataclass
class CircuitResult:
    """Steady-state averages of one reference circuit (the circuit study's row).

    Attributes:
        circuit: Name (A, B, A-battery, B-battery).
        load: ``resistor`` or ``battery``.
        v_rect_v: Mean rectified (filter capacitor) voltage (V).
        v_out_v: Mean load voltage (V).
        load_power_w: Mean power into the load terminals (W).
        battery_power_w: Mean power into the battery's OCV (W); 0 for the resistor.
        source_power_w: Mean power of the source EMF (W).
        run: The switched run (None for ngspice results).
    """

    circuit: str
    load: str
    v_rect_v: float
    v_out_v: float
    load_power_w: float
    battery_power_w: float
    source_power_w: float
    run: SwitchedRun | None = None

    def charging_power_w(self, reading: str = "stored") -> float:
        """The battery's charging power read one of the ways of :data:`CHARGING_POWER_READINGS`.

        Raises:
            PowerChainError: If the reading is unknown or the load is not a battery.
        """
        if self.load != "battery":
            raise PowerChainError(f"circuit {self.circuit} has no battery to charge")
        if reading == "stored":
            return self.battery_power_w
        if reading == "terminal":
            return self.load_power_w
        if reading == "source":
            return self.source_power_w
        raise PowerChainError(
            f"unknown charging-power reading {reading!r}: allowed are "
            f"{', '.join(CHARGING_POWER_READINGS)}"
        )

    @property
    def efficiency(self) -> float:
        """Useful power (into the OCV, or the resistor) / source EMF power; 0 if none flows."""
        useful = self.battery_power_w if self.load == "battery" else self.load_power_w
        if self.source_power_w <= 1e-9:
            return 0.0
        return useful / self.source_power_w

    def row(self) -> dict[str, str | float]:
        """The row of ``circuits.csv`` (keys in its column order)."""
        return {
            "circuit": self.circuit,
            "load": self.load,
            "v_rect_v": self.v_rect_v,
            "v_out_v": self.v_out_v,
            "load_power_w": self.load_power_w,
            "battery_power_w": self.battery_power_w,
            "efficiency": self.efficiency,
        }


def simulate_reference(
    name: str,
    values: ReferenceValues | None = None,
    steps_per_period: int = 100,
    record_periods: int = 1,
) -> CircuitResult:
    """One reference circuit in its periodic steady state, by the switched model.

    Args:
        name: A, B, A-battery or B-battery.
        values: Component values (default :class:`ReferenceValues`).
        steps_per_period: Steps per PWM period (B) (A: the same step).
        record_periods: Source periods averaged.

    Returns:
        The averages, with the recorded run.
    """
    vals = values if values is not None else ReferenceValues()
    circuit = vals.circuit(name)
    step = 1.0 / (vals.switching_frequency_hz * steps_per_period)
    # The bridge charges the filter capacitor with the time constant C_f·(R_s + 2·R_on):
    # record at a third of it so that the energies (trapezoidal) are right too.
    tau = vals.filter_capacitance_f * (
        vals.source_resistance_ohm + 2.0 * vals.diode.on_resistance_ohm
    )
    substeps = min(MAX_RECORD_SUBSTEPS, max(1, math.ceil(3.0 * step / tau)))
    sim = SwitchedSimulator(
        circuit,
        sine_emf(vals.source_amplitude_v, vals.source_frequency_hz),
        vals.duty,
        steps_per_period=steps_per_period,
        step_s=step,
    )
    run = sim.periodic_steady_state(
        vals.source_period_s,
        warmup_periods=3,
        record_periods=record_periods,
        record_substeps=substeps,
    )
    energy = run.energies()
    duration = energy.duration_s
    v_load = (
        run.state("output_voltage_v")
        if circuit.boost is not None
        else run.state("rectified_voltage_v")
    )
    battery = isinstance(circuit.load, BatteryParams)
    return CircuitResult(
        circuit=name,
        load="battery" if battery else "resistor",
        v_rect_v=run.mean(run.state("rectified_voltage_v")),
        v_out_v=run.mean(v_load),
        load_power_w=energy.load_j / duration,
        battery_power_w=energy.battery_stored_j / duration if battery else 0.0,
        source_power_w=energy.source_j / duration,
        run=run,
    )


def reference_netlist(name: str, values: ReferenceValues | None = None) -> str:
    """The ngspice netlist of one reference circuit, with its transient run.

    B with the resistor settles slowly (its 1 mF across 1 kΩ; time constant about 0.5 s):
    it runs 3 s and averages the last 0.1 s; the others run 0.5 s.
    """
    vals = values if values is not None else ReferenceValues()
    circuit = vals.circuit(name)
    slow = name == "B"
    stop = 3.0 if slow else 0.5
    record = stop - 10.0 * vals.source_period_s
    step = (
        1.0 / (200.0 * vals.switching_frequency_hz)
        if circuit.boost is not None
        else vals.source_period_s / 500.0
    )
    return chain_netlist(
        circuit,
        vals.source_amplitude_v,
        vals.source_frequency_hz,
        vals.duty,
        stop,
        record,
        step,
    )


def ngspice_reference(name: str, values: ReferenceValues | None = None) -> CircuitResult:
    """One reference circuit run by ngspice (batch mode), averaged over its last 10 periods.

    Raises:
        NgspiceError: If ngspice is missing or fails.
    """
    vals = values if values is not None else ReferenceValues()
    circuit = vals.circuit(name)
    table = run_ngspice(reference_netlist(name, vals))
    avg = ngspice_averages(table, circuit, vals.source_amplitude_v, vals.source_frequency_hz)
    battery = isinstance(circuit.load, BatteryParams)
    return CircuitResult(
        circuit=name,
        load="battery" if battery else "resistor",
        v_rect_v=avg.v_rect_v,
        v_out_v=avg.v_out_v,
        load_power_w=avg.load_power_w,
        battery_power_w=avg.battery_power_w,
        source_power_w=avg.source_power_w,
    )


def relative_difference(a: float, b: float, floor: float) -> float:
    """|a − b| / max(|b|, floor)."""
    return abs(a - b) / max(abs(b), floor)
