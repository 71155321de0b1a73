"""Component models of the power chain: machine, diodes, rectifier, boost stage, loads, battery.

The chain (docs/model.md §5): a linear electromagnetic machine (EMF e = K·v, force F = K·i, coil
resistance and inductance) feeds a full-bridge rectifier (two diode drops), a filter
capacitor, optionally a PWM boost stage (inductor, switch, diode, output capacitor), and
a battery or a resistor.

Default machine, and why
------------------------
K = 40 N/A (= V·s/m), coil 0.5 Ω and 1 mH, 50 A current limit. The defaults have to
make three things true at once:

* emulating the default damper c1 = 1388 N·s/m must be feasible: the most damping any
  chain can give is the short circuit K²/R_coil = 3200 N·s/m, and the rectifier and
  converter still need some of the loop resistance (the emulated input resistance of
  the boost at c1 is K²/c1 − R_coil − 2·R_on ≈ 0.61 Ω);
* at the damper velocities of a quarter car on ordinary roads (0.1 to 0.5 m/s RMS,
  docs/model.md §3.1) the EMF is 4 to 20 V, so it spans the 12 V battery and shows the dead zone:
  without a converter nothing flows below (12 V + 2·0.7 V)/K = 0.335 m/s;
* the force limit K·50 A = 2 kN covers c1 at 1.4 m/s, about three standard deviations
  of a 0.5 m/s RMS damper velocity.

The coil's electrical time constant L/R = 2 ms (pole near 80 Hz) lies above the
suspension band (body 1.2 Hz, wheel hop 11 Hz), so the averaged model can treat the
machine current as quasi-static at the physics rate; the switched model keeps L.

The boost stage of the damper runs at 20 kHz (inaudible) with 10 µH: in discontinuous
conduction at D_max = 0.95 its input looks like a resistor of about 2·L·f/D² = 0.44 Ω (0.46 Ω
with the switch and inductor resistance), which
allows damping up to c_max ≈ 1600 N·s/m (K²/(0.5 + 0.04 + 0.46)), above c1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from boost_converter_node.errors import (
    PowerChainError,
    require_duty,
    require_non_negative,
    require_positive,
)


@dataclass(frozen=True)
class MachineParams:
    """Linear electromagnetic machine (tubular permanent-magnet damper).

    Attributes:
        machine_constant_n_per_a: K, force per current = EMF per velocity (N/A = V·s/m).
        coil_resistance_ohm: Coil resistance R_coil (Ω).
        coil_inductance_h: Coil inductance L_coil (H).
        current_limit_a: Largest coil current the machine may carry (A).
    """

    machine_constant_n_per_a: float = 40.0
    coil_resistance_ohm: float = 0.5
    coil_inductance_h: float = 1.0e-3
    current_limit_a: float = 50.0

    def __post_init__(self) -> None:
        require_positive("machine_constant_n_per_a", self.machine_constant_n_per_a)
        require_positive("coil_resistance_ohm", self.coil_resistance_ohm)
        require_positive("coil_inductance_h", self.coil_inductance_h)
        require_positive("current_limit_a", self.current_limit_a)

    @property
    def force_limit_n(self) -> float:
        """Largest force K·I_max (N)."""
        return self.machine_constant_n_per_a * self.current_limit_a

    @property
    def short_circuit_damping_ns_per_m(self) -> float:
        """Damping with the terminals shorted, K²/R_coil (N·s/m): an upper bound for any chain."""
        return self.machine_constant_n_per_a**2 / self.coil_resistance_ohm


@dataclass(frozen=True)
class DiodeParams:
    """Piecewise-linear diode: blocks below the forward voltage, then a resistance.

    i = 0 for v < V_f, i = (v − V_f)/R_on above (the ngspice ``sidiode`` model).

    Attributes:
        forward_voltage_v: Knee voltage V_f (V); about 0.7 V for silicon, 0.3-0.45 V Schottky.
        on_resistance_ohm: Slope resistance R_on above the knee (Ω).
    """

    forward_voltage_v: float = 0.7
    on_resistance_ohm: float = 0.02

    def __post_init__(self) -> None:
        require_non_negative("forward_voltage_v", self.forward_voltage_v)
        require_positive("on_resistance_ohm", self.on_resistance_ohm)

    def voltage_v(self, current_a: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Forward voltage at a forward current >= 0 (V)."""
        i = np.asarray(current_a, dtype=np.float64)
        return np.where(i > 0.0, self.forward_voltage_v + self.on_resistance_ohm * i, 0.0)


@dataclass(frozen=True)
class RectifierParams:
    """Full-bridge rectifier with its filter capacitor.

    In regenerative mode the bridge conducts through two diodes (the body diodes of the
    bridge's MOSFETs); in active mode, and whenever the machine must be driven, the
    MOSFETs conduct as an H-bridge, two of them in the current path.

    Attributes:
        diode: Model of each of the four diodes.
        switch_resistance_ohm: On-resistance of each H-bridge MOSFET (Ω).
        filter_capacitance_f: Filter capacitor across the bridge output (F).
    """

    diode: DiodeParams = field(default_factory=DiodeParams)
    switch_resistance_ohm: float = 0.01
    filter_capacitance_f: float = 2.2e-3

    def __post_init__(self) -> None:
        if not isinstance(self.diode, DiodeParams):
            raise PowerChainError(f"rectifier diode must be a DiodeParams, got {self.diode!r}")
        require_positive("rectifier switch_resistance_ohm", self.switch_resistance_ohm)
        require_positive("filter_capacitance_f", self.filter_capacitance_f)

    @property
    def drop_v(self) -> float:
        """Knee voltage of the two conducting diodes, 2·V_f (V)."""
        return 2.0 * self.diode.forward_voltage_v

    @property
    def resistance_ohm(self) -> float:
        """Resistance of the two conducting diodes, 2·R_on (Ω)."""
        return 2.0 * self.diode.on_resistance_ohm


@dataclass(frozen=True)
class BoostParams:
    """PWM boost stage between the filter capacitor and the battery.

    Attributes:
        inductance_h: Boost inductance L (H).
        inductor_resistance_ohm: Winding resistance of the inductor R_L (Ω).
        switch_resistance_ohm: On-resistance of the (otherwise ideal) switch R_sw (Ω).
        diode: Output diode.
        output_capacitance_f: Capacitor across the output (F).
        switching_frequency_hz: PWM frequency f_sw (Hz).
        max_duty: Largest duty cycle the modulator gives, D_max in (0, 1).
    """

    inductance_h: float = 10.0e-6
    inductor_resistance_ohm: float = 0.01
    switch_resistance_ohm: float = 0.01
    diode: DiodeParams = field(default_factory=DiodeParams)
    output_capacitance_f: float = 1.0e-3
    switching_frequency_hz: float = 20.0e3
    max_duty: float = 0.95

    def __post_init__(self) -> None:
        require_positive("boost inductance_h", self.inductance_h)
        require_positive("boost inductor_resistance_ohm", self.inductor_resistance_ohm)
        require_positive("boost switch_resistance_ohm", self.switch_resistance_ohm)
        if not isinstance(self.diode, DiodeParams):
            raise PowerChainError(f"boost diode must be a DiodeParams, got {self.diode!r}")
        require_positive("boost output_capacitance_f", self.output_capacitance_f)
        require_positive("switching_frequency_hz", self.switching_frequency_hz)
        require_duty("max_duty", self.max_duty)
        if self.max_duty <= 0.0:
            raise PowerChainError(f"max_duty must lie in (0, 1), got {self.max_duty!r}")

    @property
    def period_s(self) -> float:
        """Switching period T = 1/f_sw (s)."""
        return 1.0 / self.switching_frequency_hz

    @property
    def on_path_resistance_ohm(self) -> float:
        """Resistance in the current path with the switch closed, R_L + R_sw (Ω)."""
        return self.inductor_resistance_ohm + self.switch_resistance_ohm

    @property
    def off_path_resistance_ohm(self) -> float:
        """Resistance in the current path through the diode, R_L + R_on (Ω)."""
        return self.inductor_resistance_ohm + self.diode.on_resistance_ohm


@dataclass(frozen=True)
class ResistorLoad:
    """A resistive load.

    Attributes:
        resistance_ohm: Load resistance (Ω).
    """

    resistance_ohm: float = 1000.0

    def __post_init__(self) -> None:
        require_positive("load resistance_ohm", self.resistance_ohm)


@dataclass(frozen=True)
class BatteryParams:
    """Battery: open-circuit voltage behind an internal resistance, with a charge capacity.

    The open-circuit voltage is taken as constant over the state of charge (12 V by
    default, docs/model.md §5.7); the state of charge is counted in coulombs against the capacity.

    Attributes:
        open_circuit_voltage_v: OCV (V).
        internal_resistance_ohm: Internal resistance R_b (Ω).
        capacity_ah: Charge capacity (A·h).
        initial_soc: State of charge at the start, in [0, 1].
        current_limit_a: Largest charge or discharge current (A); the active force limit
            follows from it.
        chemistry: Free text for sensor_msgs/BatteryState (``lead_acid``, ``nimh``, ``li_ion``).
    """

    open_circuit_voltage_v: float = 12.0
    internal_resistance_ohm: float = 0.2
    capacity_ah: float = 60.0
    initial_soc: float = 0.7
    current_limit_a: float = 30.0
    chemistry: str = "lead_acid"

    def __post_init__(self) -> None:
        require_positive("battery open_circuit_voltage_v", self.open_circuit_voltage_v)
        require_positive("battery internal_resistance_ohm", self.internal_resistance_ohm)
        require_positive("battery capacity_ah", self.capacity_ah)
        require_positive("battery current_limit_a", self.current_limit_a)
        soc = require_non_negative("battery initial_soc", self.initial_soc)
        if soc > 1.0:
            raise PowerChainError(f"battery initial_soc must lie in [0, 1], got {soc!r}")

    @classmethod
    def lead_acid_12v(cls) -> BatteryParams:
        """The default battery (docs/model.md §5.7): 12 V lead-acid, 0.2 Ω, 60 A·h, 30 A.

        30 A is its max-power current OCV/(2·R_b).
        """
        return cls()

    @classmethod
    def nimh_hybrid_pack(cls) -> BatteryParams:
        """Representative hybrid-car NiMH pack: 201.6 V (168 cells), 6.5 A·h, 0.3 Ω, 100 A."""
        return cls(201.6, 0.3, 6.5, 0.6, 100.0, "nimh")

    @classmethod
    def li_ion_ev_pack(cls) -> BatteryParams:
        """Representative electric-car Li-ion pack: 350 V, 0.1 Ω, 150 A·h, 300 A."""
        return cls(350.0, 0.1, 150.0, 0.8, 300.0, "li_ion")

    @property
    def max_power_w(self) -> float:
        """Most power the battery can deliver, OCV²/(4·R_b) (W)."""
        return self.open_circuit_voltage_v**2 / (4.0 * self.internal_resistance_ohm)

    def current_for_terminal_power(
        self, power_w: npt.ArrayLike, extra_resistance_ohm: float = 0.0
    ) -> npt.NDArray[np.float64]:
        """Battery current (A, > 0 charging) at which power_w reaches the terminals.

        Solves (OCV + (R_b + R_x)·I)·I = P for the root that is continuous through P = 0;
        discharging beyond the maximum power OCV²/(4·(R_b + R_x)) is clipped to it.

        Args:
            power_w: Power delivered towards the battery (W, < 0 drawn from it).
            extra_resistance_ohm: Series resistance R_x between the power and the battery (Ω).

        Returns:
            The battery current (A).
        """
        p = np.asarray(power_w, dtype=np.float64)
        r = self.internal_resistance_ohm + extra_resistance_ohm
        v = self.open_circuit_voltage_v
        disc = np.maximum(v * v + 4.0 * r * p, 0.0)
        return 2.0 * p / (v + np.sqrt(disc))


class Battery:
    """Battery state: charge by coulomb counting, the last current and terminal voltage.

    Args:
        params: The battery.
    """

    def __init__(self, params: BatteryParams) -> None:
        self.params = params
        self._charge_ah = params.initial_soc * params.capacity_ah
        self._current_a = 0.0
        self._stored_j = 0.0

    @property
    def charge_ah(self) -> float:
        """Charge held (A·h)."""
        return self._charge_ah

    @property
    def capacity_ah(self) -> float:
        """Capacity (A·h)."""
        return self.params.capacity_ah

    @property
    def percentage(self) -> float:
        """State of charge in [0, 1] (sensor_msgs/BatteryState.percentage)."""
        return self._charge_ah / self.params.capacity_ah

    @property
    def current_a(self) -> float:
        """Mean current of the last update (A, > 0 charging, < 0 discharging)."""
        return self._current_a

    @property
    def voltage_v(self) -> float:
        """Terminal voltage at the last current, OCV + R_b·I (V)."""
        return self.params.open_circuit_voltage_v + self.params.internal_resistance_ohm * (
            self._current_a
        )

    @property
    def stored_energy_j(self) -> float:
        """Energy put into the OCV since the start, ∫ OCV·I dt (J), clipped charge excluded."""
        return self._stored_j

    def update(self, current_a: npt.ArrayLike, dt_s: float) -> float:
        """Count the charge of current samples, each held for dt_s.

        The charge stays within [0, capacity]: what would overfill or overdrain the
        battery is not counted (and is returned as the clipped charge).

        Args:
            current_a: Battery current samples (A, > 0 charging).
            dt_s: Duration of each sample (s).

        Returns:
            Charge clipped at the limits (A·h, signed).
        """
        dt = require_positive("dt_s", dt_s)
        i = np.atleast_1d(np.asarray(current_a, dtype=np.float64))
        if i.size == 0:
            return 0.0
        if not np.all(np.isfinite(i)):
            raise PowerChainError("battery current samples must be finite")
        return self._count(float(np.sum(i)), i.size, dt)

    def update_from_sum(self, total_current_a: float, samples: int, dt_s: float) -> float:
        """:meth:`update` from the sum of ``samples`` current samples (the same arithmetic).

        For a caller that has checked its arguments: a finite sum, samples > 0, dt_s > 0.
        """
        return self._count(total_current_a, samples, dt_s)

    def _count(self, total_a: float, samples: int, dt: float) -> float:
        # The mean as np.mean takes it: the sum over the count.
        self._current_a = total_a / samples
        delta_ah = total_a * dt / 3600.0
        new = self._charge_ah + delta_ah
        clipped = new - min(max(new, 0.0), self.params.capacity_ah)
        counted = delta_ah - clipped
        self._charge_ah += counted
        self._stored_j += counted * 3600.0 * self.params.open_circuit_voltage_v
        return clipped

    def restore(self, soc: float, current_a: float = 0.0, stored_energy_j: float = 0.0) -> None:
        """Set the state: state of charge in [0, 1], last current (A), stored energy (J)."""
        s = require_non_negative("soc", soc)
        if s > 1.0:
            raise PowerChainError(f"soc must lie in [0, 1], got {soc!r}")
        self._charge_ah = s * self.params.capacity_ah
        self._current_a = float(current_a)
        self._stored_j = float(stored_energy_j)

    def reset(self, soc: float | None = None) -> None:
        """Start again at ``soc`` (default: the initial state of charge)."""
        s = self.params.initial_soc if soc is None else require_non_negative("soc", soc)
        if s > 1.0:
            raise PowerChainError(f"soc must lie in [0, 1], got {soc!r}")
        self._charge_ah = s * self.params.capacity_ah
        self._current_a = 0.0
        self._stored_j = 0.0


def is_battery(load: object) -> bool:
    """True when ``load`` is a battery (else it must be a resistor)."""
    if isinstance(load, BatteryParams):
        return True
    if isinstance(load, ResistorLoad):
        return False
    raise PowerChainError(f"load must be a ResistorLoad or a BatteryParams, got {load!r}")


def periods_per_sample(switching_frequency_hz: float, dt_s: float) -> float:
    """Number of PWM periods in one sample of dt_s."""
    return switching_frequency_hz * dt_s


def check_frequency_for_step(
    switching_frequency_hz: float, dt_s: float, minimum_periods: float, what: str
) -> None:
    """Raise if fewer than ``minimum_periods`` PWM periods fit into one step.

    Args:
        switching_frequency_hz: PWM frequency (Hz).
        dt_s: The time step (s).
        minimum_periods: Periods the model needs per step.
        what: Which model needs it (for the message).

    Raises:
        PowerChainError: If f_sw·dt < minimum_periods.
    """
    require_positive("dt_s", dt_s)
    n = periods_per_sample(switching_frequency_hz, dt_s)
    if not math.isfinite(n) or n < minimum_periods:
        raise PowerChainError(
            f"switching_frequency_hz={switching_frequency_hz:g} is too low for the time step "
            f"dt_s={dt_s:g}: {what} needs f_sw·dt >= {minimum_periods:g} PWM periods per step "
            f"(f_sw >= {minimum_periods / dt_s:g} Hz), got {n:.3g}"
        )
