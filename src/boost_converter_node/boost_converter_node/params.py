"""Configuration of the whole power chain, and its flat form for node parameters."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from boost_converter_node.components import (
    BatteryParams,
    BoostParams,
    DiodeParams,
    MachineParams,
    RectifierParams,
    check_frequency_for_step,
)
from boost_converter_node.errors import PowerChainError, require_positive
from boost_converter_node.switched import ChainCircuit

MIN_PERIODS_PER_SAMPLE = 2.0
"""The averaged model needs at least this many PWM periods per physics sample."""

FLOAT32_MAX = 3.4028234663852886e38
"""The largest float32: ``sensor_msgs/BatteryState`` carries voltage, current, charge and
capacity as float32, so the battery's must be below it."""


@dataclass(frozen=True)
class PowerChainParams:
    """Machine, rectifier, converter (on or off) and battery of one corner's damper.

    Attributes:
        machine: The linear electromagnetic machine.
        rectifier: Full bridge and filter capacitor.
        converter_enabled: With the boost converter (True) or the bridge straight on the
            battery (False: the dead zone).
        boost: The boost stage (switching frequency, D_max), used when enabled.
        battery: The battery.
        min_periods_per_sample: PWM periods the averaged model needs per physics sample.
    """

    machine: MachineParams = field(default_factory=MachineParams)
    rectifier: RectifierParams = field(default_factory=RectifierParams)
    converter_enabled: bool = True
    boost: BoostParams = field(default_factory=BoostParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    min_periods_per_sample: float = MIN_PERIODS_PER_SAMPLE

    def __post_init__(self) -> None:
        for name, kind in (
            ("machine", MachineParams),
            ("rectifier", RectifierParams),
            ("boost", BoostParams),
            ("battery", BatteryParams),
        ):
            if not isinstance(getattr(self, name), kind):
                raise PowerChainError(
                    f"{name} must be a {kind.__name__}, got {getattr(self, name)!r}"
                )
        if not isinstance(self.converter_enabled, bool):
            raise PowerChainError(
                f"converter_enabled must be true or false, got {self.converter_enabled!r}"
            )
        require_positive("min_periods_per_sample", self.min_periods_per_sample)
        self._check_derived()

    def _check_derived(self) -> None:
        """Refuse a chain whose derived quantities overflow (each is computed every block).

        Every value is in range on its own, but the model multiplies them: the force
        limit K·I_max, the short-circuit damping K²/R_coil (the bound of every emulated
        damping), the dead band (OCV + 2·V_f)/K of the bridge on the battery, the
        battery's largest power OCV²/(4·R_b) and the energy it holds, OCV·capacity. If
        one of them is not a finite double the averaged model computes inf and NaN (seen:
        ``machine_constant_n_per_a = 1e308`` ended the run at block 1 on non-finite
        battery currents). The battery's voltage range OCV ± R_b·I_max, its current
        limit and capacity go out on ``/battery/state`` as float32.
        """
        m, b = self.machine, self.battery
        k, ocv = m.machine_constant_n_per_a, b.open_circuit_voltage_v
        derived = (
            (
                "the force limit K·I_max",
                k * m.current_limit_a,
                math.inf,
                ("machine_constant_n_per_a", "machine_current_limit_a"),
            ),
            (
                "the short-circuit damping K²/R_coil",
                k * k / m.coil_resistance_ohm,
                math.inf,
                ("machine_constant_n_per_a", "coil_resistance_ohm"),
            ),
            (
                "the dead band (OCV + 2·V_f)/K",
                (ocv + self.rectifier.drop_v) / k,
                math.inf,
                (
                    "battery_open_circuit_voltage_v",
                    "diode_forward_voltage_v",
                    "machine_constant_n_per_a",
                ),
            ),
            (
                "the battery's largest power OCV²/(4·R_b)",
                ocv * ocv / (4.0 * b.internal_resistance_ohm),
                math.inf,
                ("battery_open_circuit_voltage_v", "battery_internal_resistance_ohm"),
            ),
            (
                "the battery's energy OCV·capacity",
                ocv * b.capacity_ah * 3600.0,
                math.inf,
                ("battery_open_circuit_voltage_v", "battery_capacity_ah"),
            ),
            (
                "the battery's highest voltage OCV + R_b·I_max",
                ocv + b.internal_resistance_ohm * b.current_limit_a,
                FLOAT32_MAX,
                (
                    "battery_open_circuit_voltage_v",
                    "battery_internal_resistance_ohm",
                    "battery_current_limit_a",
                ),
            ),
            (
                "the battery's current limit",
                b.current_limit_a,
                FLOAT32_MAX,
                ("battery_current_limit_a",),
            ),
            ("the battery's capacity", b.capacity_ah, FLOAT32_MAX, ("battery_capacity_ah",)),
        )
        for what, value, limit, names in derived:
            if not (math.isfinite(value) and abs(value) < limit):
                flat = self.as_flat()
                given = ", ".join(f"{n} = {flat[n]:g}" for n in names)
                bound = (
                    "a finite double"
                    if math.isinf(limit)
                    else f"below {limit:.4g} (a float32 on /battery/state)"
                )
                raise PowerChainError(
                    f"{given} make {what} {value:g}; it must be {bound}: give a machine "
                    "and a battery of a car"
                )

    def check_time_step(self, dt_s: float) -> None:
        """Refuse a sample period the averaged model cannot use (the state blocks' spacing).

        Raises:
            PowerChainError: with the converter, fewer than ``min_periods_per_sample``
                PWM periods in one sample (the model averages over whole periods).
        """
        if self.converter_enabled:
            check_frequency_for_step(
                self.switching_frequency_hz,
                dt_s,
                self.min_periods_per_sample,
                "the averaged model",
            )

    @property
    def switching_frequency_hz(self) -> float:
        """PWM frequency of the boost stage (Hz)."""
        return self.boost.switching_frequency_hz

    @property
    def loop_resistance_ohm(self) -> float:
        """Coil plus the two conducting bridge diodes' resistance (Ω)."""
        return self.machine.coil_resistance_ohm + self.rectifier.resistance_ohm

    def circuit(self, converter: bool | None = None) -> ChainCircuit:
        """The chain as a circuit for the switched model (the machine coil as the source).

        Args:
            converter: Override ``converter_enabled``.

        Returns:
            The circuit, with the battery as load.
        """
        with_boost = self.converter_enabled if converter is None else converter
        return ChainCircuit(
            source_resistance_ohm=self.machine.coil_resistance_ohm,
            source_inductance_h=self.machine.coil_inductance_h,
            bridge_diode=self.rectifier.diode,
            filter_capacitance_f=self.rectifier.filter_capacitance_f,
            load=self.battery,
            boost=self.boost if with_boost else None,
        )

    def replace(self, **changes: Any) -> PowerChainParams:
        """A copy with some fields replaced (dataclasses.replace)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ flat form

    def as_flat(self) -> dict[str, float | bool | str]:
        """The parameters as a flat mapping (the node's ROS parameter names)."""
        out: dict[str, float | bool | str] = {}
        for spec in FLAT_PARAMETERS:
            out[spec.name] = _get_path(self, spec.path)
        return out

    @classmethod
    def from_flat(cls, values: Mapping[str, Any]) -> PowerChainParams:
        """Build from a flat mapping; missing names keep their defaults.

        Args:
            values: {flat name: value}, names as in :data:`FLAT_PARAMETERS`.

        Returns:
            The parameters.

        Raises:
            PowerChainError: On an unknown name or a bad value.
        """
        known = {s.name: s for s in FLAT_PARAMETERS}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise PowerChainError(
                f"unknown power chain parameter(s) {', '.join(unknown)}; "
                f"known are {', '.join(known)}"
            )
        base = cls()
        groups: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        for name, value in values.items():
            path = known[name].path
            if len(path) == 1:
                top[path[0]] = value
            else:
                groups.setdefault(path[0], {})
                if len(path) == 3:
                    groups[path[0]].setdefault(path[1], {})[path[2]] = value
                else:
                    groups[path[0]][path[1]] = value
        built: dict[str, Any] = dict(top)
        for group, changes in groups.items():
            obj = getattr(base, group)
            nested = {}
            for key, val in list(changes.items()):
                if isinstance(val, dict):
                    nested[key] = dataclasses.replace(getattr(obj, key), **val)
                    del changes[key]
            built[group] = dataclasses.replace(obj, **changes, **nested)
        return dataclasses.replace(base, **built)


@dataclass(frozen=True)
class ParameterSpec:
    """One flat parameter: name, where it lives, unit, description and allowed range.

    Attributes:
        name: Flat (ROS parameter) name.
        path: Attribute path inside :class:`PowerChainParams`.
        unit: SI unit (empty for dimensionless, booleans and text).
        description: What it is.
        minimum: Smallest allowed value (None: no bound or not a number).
        maximum: Largest allowed value (None: no bound or not a number).
    """

    name: str
    path: tuple[str, ...]
    unit: str
    description: str
    minimum: float | None = 0.0
    maximum: float | None = None


FLAT_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "machine_constant_n_per_a",
        ("machine", "machine_constant_n_per_a"),
        "N/A",
        "machine constant K: force per current and EMF per velocity (V·s/m)",
    ),
    ParameterSpec(
        "coil_resistance_ohm", ("machine", "coil_resistance_ohm"), "Ω", "coil resistance"
    ),
    ParameterSpec("coil_inductance_h", ("machine", "coil_inductance_h"), "H", "coil inductance"),
    ParameterSpec(
        "machine_current_limit_a",
        ("machine", "current_limit_a"),
        "A",
        "largest machine current (force limit K·I)",
    ),
    ParameterSpec(
        "diode_forward_voltage_v",
        ("rectifier", "diode", "forward_voltage_v"),
        "V",
        "forward voltage of each bridge diode (0.7 silicon, 0.3-0.45 Schottky)",
    ),
    ParameterSpec(
        "diode_on_resistance_ohm",
        ("rectifier", "diode", "on_resistance_ohm"),
        "Ω",
        "on-resistance of each bridge diode",
    ),
    ParameterSpec(
        "bridge_switch_resistance_ohm",
        ("rectifier", "switch_resistance_ohm"),
        "Ω",
        "on-resistance of each H-bridge MOSFET (active mode)",
    ),
    ParameterSpec(
        "filter_capacitance_f",
        ("rectifier", "filter_capacitance_f"),
        "F",
        "filter capacitor after the bridge",
    ),
    ParameterSpec(
        "converter_enabled",
        ("converter_enabled",),
        "",
        "boost converter between bridge and battery (false: the dead zone)",
        None,
        None,
    ),
    ParameterSpec("boost_inductance_h", ("boost", "inductance_h"), "H", "boost inductance"),
    ParameterSpec(
        "boost_inductor_resistance_ohm",
        ("boost", "inductor_resistance_ohm"),
        "Ω",
        "boost inductor winding resistance",
    ),
    ParameterSpec(
        "boost_switch_resistance_ohm",
        ("boost", "switch_resistance_ohm"),
        "Ω",
        "boost switch on-resistance",
    ),
    ParameterSpec(
        "boost_diode_forward_voltage_v",
        ("boost", "diode", "forward_voltage_v"),
        "V",
        "boost diode forward voltage",
    ),
    ParameterSpec(
        "boost_diode_on_resistance_ohm",
        ("boost", "diode", "on_resistance_ohm"),
        "Ω",
        "boost diode on-resistance",
    ),
    ParameterSpec(
        "output_capacitance_f",
        ("boost", "output_capacitance_f"),
        "F",
        "boost output capacitor",
    ),
    ParameterSpec(
        "switching_frequency_hz",
        ("boost", "switching_frequency_hz"),
        "Hz",
        "PWM switching frequency",
    ),
    ParameterSpec("max_duty", ("boost", "max_duty"), "", "largest duty cycle D_max", 0.0, 1.0),
    ParameterSpec(
        "battery_open_circuit_voltage_v",
        ("battery", "open_circuit_voltage_v"),
        "V",
        "battery open-circuit voltage (12 lead-acid; hundreds for HV packs)",
    ),
    ParameterSpec(
        "battery_internal_resistance_ohm",
        ("battery", "internal_resistance_ohm"),
        "Ω",
        "battery internal resistance",
    ),
    ParameterSpec("battery_capacity_ah", ("battery", "capacity_ah"), "A·h", "battery capacity"),
    ParameterSpec(
        "battery_initial_soc",
        ("battery", "initial_soc"),
        "",
        "state of charge at the start",
        0.0,
        1.0,
    ),
    ParameterSpec(
        "battery_current_limit_a",
        ("battery", "current_limit_a"),
        "A",
        "largest battery current, charge or discharge",
    ),
    ParameterSpec(
        "battery_chemistry",
        ("battery", "chemistry"),
        "",
        "battery chemistry label (lead_acid, nimh, li_ion)",
        None,
        None,
    ),
)
"""Every configurable value of the chain under its flat (node parameter) name."""


def _get_path(obj: object, path: tuple[str, ...]) -> Any:
    for key in path:
        obj = getattr(obj, key)
    if isinstance(obj, float) and math.isnan(obj):
        raise PowerChainError(f"parameter {'.'.join(path)} is NaN")
    return obj


__all__ = [
    "FLAT_PARAMETERS",
    "MIN_PERIODS_PER_SAMPLE",
    "BatteryParams",
    "BoostParams",
    "DiodeParams",
    "MachineParams",
    "ParameterSpec",
    "PowerChainParams",
    "RectifierParams",
]
