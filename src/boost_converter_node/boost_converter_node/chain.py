"""The node-facing core: the controller's command in, the actuator law and the energy flows out.

Each exchange period the node asks :meth:`PowerChain.law_for` for the force law the car
applies at the physics rate over the next period, and hands :meth:`PowerChain.process_block`
the damper velocity and the force the car applied at each physics sample of the last one;
the chain runs the averaged model over those samples (:mod:`boost_converter_node.flows`),
updates the battery by coulomb counting and returns the block's means and energies, in the
order of ``graph.CONVERTER_CHANNELS``, plus running totals whose balance closes.

Laws by mode:

* PASSIVE: the machine is open (no force).
* REGENERATIVE with the converter: a damper c_e·dz(v, 2·V_f/K) with c_e the target clamped
  to [0, c_max] (what D <= D_max allows down to the dead band), force limit
  min(command, K·I_max).
* REGENERATIVE without the converter: the bridge straight on the battery; damping
  K²/(R_coil + 2·R_on + R_b), dead band (OCV + 2·V_f)/K: the dead zone.
* ACTIVE: the command's state-feedback gains, force limit min(command, K·I_max, what the
  battery's current limit allows at the damper velocity of the last block).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import numpy.typing as npt

from boost_converter_node.components import Battery, check_frequency_for_step
from boost_converter_node.emulation import (
    direct_damping_ns_per_m,
    direct_dead_band_mps,
    emulation_range,
)
from boost_converter_node.errors import PowerChainError
from boost_converter_node.flows import (
    SampleFlows,
    boost_flows,
    direct_flows,
    select,
    synchronous_flows,
    zero_flows,
)
from boost_converter_node.params import PowerChainParams
from quarter_car_node.actuator import ActuatorLaw
from road_profile_node.graph import COMMAND_CHANNELS, CONVERTER_CHANNELS, Mode

Array = npt.NDArray[np.float64]


def mode_from_code(code: float) -> Mode:
    """The operating mode from its float code in a command record."""
    if not math.isfinite(code) or abs(code - round(code)) > 1e-6:
        raise PowerChainError(f"mode code must be one of {[int(m) for m in Mode]}, got {code!r}")
    try:
        return Mode(round(code))
    except ValueError:
        raise PowerChainError(
            f"mode code must be one of {[int(m) for m in Mode]} "
            f"({', '.join(m.label for m in Mode)}), got {code!r}"
        ) from None


@dataclass(frozen=True)
class Command:
    """The controller's command for the next exchange period (``graph.COMMAND_CHANNELS``).

    Attributes:
        mode: Operating mode.
        target_damping_ns_per_m: Regenerative mode: damping to emulate (N·s/m), >= 0.
        gain_body_position_n_per_m: Active mode: gain on y1 (N/m).
        gain_wheel_position_n_per_m: Active mode: gain on y2 (N/m).
        gain_body_velocity_ns_per_m: Active mode: gain on ẏ1 (N·s/m).
        gain_wheel_velocity_ns_per_m: Active mode: gain on ẏ2 (N·s/m).
        force_limit_n: The controller's own force limit (N), > 0 (inf for none).
    """

    mode: Mode = Mode.PASSIVE
    target_damping_ns_per_m: float = 0.0
    gain_body_position_n_per_m: float = 0.0
    gain_wheel_position_n_per_m: float = 0.0
    gain_body_velocity_ns_per_m: float = 0.0
    gain_wheel_velocity_ns_per_m: float = 0.0
    force_limit_n: float = math.inf

    def __post_init__(self) -> None:
        if not isinstance(self.mode, Mode):
            object.__setattr__(self, "mode", mode_from_code(float(self.mode)))
        c = self.target_damping_ns_per_m
        if not (math.isfinite(c) and c >= 0.0):
            raise PowerChainError(f"target_damping_ns_per_m must be finite and >= 0, got {c!r}")
        if not all(math.isfinite(g) for g in self.gains):
            raise PowerChainError(f"state-feedback gains must be finite, got {self.gains!r}")
        if not (self.force_limit_n > 0.0) or math.isnan(self.force_limit_n):
            raise PowerChainError(
                f"force_limit_n must be > 0 (inf for none), got {self.force_limit_n!r}"
            )

    @property
    def gains(self) -> tuple[float, float, float, float]:
        """Gains on [y1, y2, ẏ1, ẏ2]."""
        return (
            self.gain_body_position_n_per_m,
            self.gain_wheel_position_n_per_m,
            self.gain_body_velocity_ns_per_m,
            self.gain_wheel_velocity_ns_per_m,
        )

    def as_values(self) -> list[float]:
        """Values in the order of ``graph.COMMAND_CHANNELS`` (the mode as its code)."""
        # Messages carry finite numbers only: no force limit travels as 0.
        limit = 0.0 if math.isinf(self.force_limit_n) else self.force_limit_n
        return [float(int(self.mode)), self.target_damping_ns_per_m, *self.gains, limit]

    @classmethod
    def from_values(cls, values: Sequence[float]) -> Command:
        """Inverse of :meth:`as_values`."""
        if len(values) != len(COMMAND_CHANNELS):
            raise PowerChainError(
                f"a command has {len(COMMAND_CHANNELS)} values ({', '.join(COMMAND_CHANNELS)}), "
                f"got {len(values)}"
            )
        v = [float(x) for x in values]
        limit = math.inf if v[6] == 0.0 else v[6]
        return cls(mode_from_code(v[0]), v[1], v[2], v[3], v[4], v[5], limit)


@dataclass(frozen=True)
class EnergyTotals:
    """Running energy totals since the start (J).

    Attributes:
        duration_s: Time covered (s).
        mechanical_j: ∫F·v_d dt, taken from the motion (negative when driving).
        coil_j: Coil resistance loss.
        rectifier_j: Bridge loss.
        switch_j: Converter switch loss.
        converter_j: Converter inductor and diode loss.
        battery_internal_j: Battery internal loss.
        stored_j: Into the battery's OCV (negative: drawn).
        unmet_j: What a battery at its power limit could not give (<= 0).
    """

    duration_s: float = 0.0
    mechanical_j: float = 0.0
    coil_j: float = 0.0
    rectifier_j: float = 0.0
    switch_j: float = 0.0
    converter_j: float = 0.0
    battery_internal_j: float = 0.0
    stored_j: float = 0.0
    unmet_j: float = 0.0

    @property
    def losses_j(self) -> float:
        """All losses (J)."""
        return (
            self.coil_j
            + self.rectifier_j
            + self.switch_j
            + self.converter_j
            + self.battery_internal_j
        )

    @property
    def balance_error_j(self) -> float:
        """Mechanical − (losses + stored + unmet) (J); zero up to rounding."""
        return self.mechanical_j - (self.losses_j + self.stored_j + self.unmet_j)

    def plus(self, other: EnergyTotals) -> EnergyTotals:
        """Field-wise sum."""
        return EnergyTotals(
            **{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)}
        )


@dataclass(frozen=True)
class BlockEnergy:
    """Block means (one per ``graph.CONVERTER_CHANNELS`` entry), energies and totals.

    Attributes:
        mode: Operating mode of the block.
        duty_cycle: Mean duty cycle of the boost stage.
        emulated_damping_ns_per_m: Damping of the law in force.
        machine_current_a: Mean |i| (A).
        rectified_voltage_v: Mean filter capacitor (DC link) voltage (V).
        mechanical_power_w: Mean F·v_d (W).
        coil_loss_w: Mean coil loss (W).
        rectifier_loss_w: Mean bridge loss (W).
        switch_loss_w: Mean converter switch loss (W).
        converter_loss_w: Mean converter inductor and diode loss (W).
        battery_internal_loss_w: Mean battery internal loss (W).
        harvested_power_w: Mean power into the battery's OCV (W, < 0 when driving).
        battery_current_a: Mean battery current (A, > 0 charging).
        samples: Samples in the block.
        dt_s: Sample period (s).
        energy: The block's energies (J).
        totals: Running totals including this block (J).
        synchronous_samples: Samples the passive hardware could not realise (driven
            synchronously by the H-bridge): active mode, or beyond the emulation range.
        infeasible_samples: Samples beyond what the hardware can do at all (battery at
            its power limit, link voltage or duty beyond their limits).
        battery_limit_samples: Samples with |battery current| above its limit.
    """

    mode: Mode
    duty_cycle: float
    emulated_damping_ns_per_m: float
    machine_current_a: float
    rectified_voltage_v: float
    mechanical_power_w: float
    coil_loss_w: float
    rectifier_loss_w: float
    switch_loss_w: float
    converter_loss_w: float
    battery_internal_loss_w: float
    harvested_power_w: float
    battery_current_a: float
    samples: int
    dt_s: float
    energy: EnergyTotals
    totals: EnergyTotals
    synchronous_samples: int
    infeasible_samples: int
    battery_limit_samples: int

    def as_values(self) -> list[float]:
        """Values in the order of ``graph.CONVERTER_CHANNELS`` (the mode as its code)."""
        return [
            float(int(self.mode)) if name == "mode" else float(getattr(self, name))
            for name in CONVERTER_CHANNELS
        ]


class PowerChain:
    """Machine, rectifier, converter and battery of one damper, stepped block by block.

    Args:
        params: The chain (default: the documented defaults, converter on).
    """

    def __init__(self, params: PowerChainParams | None = None) -> None:
        self.params = params if params is not None else PowerChainParams()
        self.battery = Battery(self.params.battery)
        self._mode = Mode.PASSIVE
        self._law = ActuatorLaw.open_circuit()
        self._emulated = 0.0
        self._idle_duty = 0.0
        self._velocity_rms = 0.0
        self._totals = EnergyTotals()

    # ------------------------------------------------------------------ state

    @property
    def mode(self) -> Mode:
        """Mode of the law in force."""
        return self._mode

    @property
    def law(self) -> ActuatorLaw:
        """The law in force (the last one :meth:`law_for` returned)."""
        return self._law

    @property
    def totals(self) -> EnergyTotals:
        """Running energy totals (J)."""
        return self._totals

    @property
    def battery_voltage_v(self) -> float:
        """Battery terminal voltage at the last block's mean current (V)."""
        return self.battery.voltage_v

    @property
    def battery_current_a(self) -> float:
        """Battery current, the last block's mean (A, > 0 charging; BatteryState sign)."""
        return self.battery.current_a

    @property
    def battery_charge_ah(self) -> float:
        """Charge in the battery (A·h)."""
        return self.battery.charge_ah

    @property
    def battery_capacity_ah(self) -> float:
        """Battery capacity (A·h)."""
        return self.battery.capacity_ah

    @property
    def battery_percentage(self) -> float:
        """State of charge in [0, 1]."""
        return self.battery.percentage

    def reconfigure(self, params: PowerChainParams) -> None:
        """Take new parameters, keeping the battery's state of charge and the totals.

        The law in force stays until the next :meth:`law_for`, which uses the new values.

        Args:
            params: The new chain.
        """
        if not isinstance(params, PowerChainParams):
            raise PowerChainError(f"params must be a PowerChainParams, got {params!r}")
        soc = self.battery.percentage
        stored = self.battery.stored_energy_j
        current = self.battery.current_a
        self.params = params
        self.battery = Battery(params.battery)
        self.battery.restore(soc, current, stored)

    def reset(self) -> None:
        """Back to the start: battery at its initial charge, totals zero, machine open."""
        self.battery.reset()
        self._mode = Mode.PASSIVE
        self._law = ActuatorLaw.open_circuit()
        self._emulated = 0.0
        self._idle_duty = 0.0
        self._velocity_rms = 0.0
        self._totals = EnergyTotals()

    # ------------------------------------------------------------------ law

    def battery_force_limit_n(self, velocity_mps: float | None = None) -> float:
        """Largest active force the battery's current limit allows at a damper velocity (N).

        The battery delivers at most P = OCV·I − R·I² at its current limit I (or at its
        max-power current, whichever is smaller; R = R_b plus the converter's conduction
        path); driving a force F against the motion at velocity v costs
        |F|·v + R_m·(F/K)², R_m = R_coil + 2·R_sw,bridge.

        Args:
            velocity_mps: Damper velocity (m/s); default the RMS of the last block.

        Returns:
            The force limit (N).
        """
        v = self._velocity_rms if velocity_mps is None else abs(float(velocity_mps))
        p = self.params
        bat = p.battery
        r = bat.internal_resistance_ohm
        if p.converter_enabled:
            r += p.boost.inductor_resistance_ohm + p.boost.switch_resistance_ohm
        i_lim = min(bat.current_limit_a, bat.open_circuit_voltage_v / (2.0 * r))
        p_avail = bat.open_circuit_voltage_v * i_lim - r * i_lim * i_lim
        k = p.machine.machine_constant_n_per_a
        a = (p.machine.coil_resistance_ohm + 2.0 * p.rectifier.switch_resistance_ohm) / (k * k)
        return (-v + math.sqrt(v * v + 4.0 * a * p_avail)) / (2.0 * a)

    def law_for(self, command: Command) -> ActuatorLaw:
        """The force law for the next exchange period, and the mode it puts the chain in.

        Args:
            command: The controller's command.

        Returns:
            The law the car applies at the physics rate.
        """
        if not isinstance(command, Command):
            raise PowerChainError(f"command must be a Command, got {command!r}")
        p = self.params
        machine_limit = p.machine.force_limit_n
        limit = min(command.force_limit_n, machine_limit)
        self._idle_duty = 0.0
        if command.mode == Mode.PASSIVE:
            law = ActuatorLaw.open_circuit()
            self._emulated = 0.0
        elif command.mode == Mode.REGENERATIVE:
            if p.converter_enabled:
                rng = emulation_range(p, command.target_damping_ns_per_m)
                self._emulated = rng.damping_ns_per_m
                self._idle_duty = rng.low_velocity_duty
                if self._emulated <= 0.0:
                    law = ActuatorLaw.open_circuit()
                else:
                    law = ActuatorLaw(
                        damping_ns_per_m=self._emulated,
                        dead_band_mps=rng.dead_band_mps,
                        force_limit_n=limit,
                    )
            else:
                self._emulated = direct_damping_ns_per_m(p)
                law = ActuatorLaw(
                    damping_ns_per_m=self._emulated,
                    dead_band_mps=direct_dead_band_mps(p),
                    force_limit_n=limit,
                )
        else:
            self._emulated = 0.0
            law = ActuatorLaw(
                gains=command.gains,
                force_limit_n=min(limit, self.battery_force_limit_n()),
            )
        self._mode = command.mode
        self._law = law
        return law

    # ------------------------------------------------------------------ block

    def sample_flows(self, velocity_mps: Array, force_n: Array) -> SampleFlows:
        """Per-sample flows of the averaged model in the current mode (no state change).

        Args:
            velocity_mps: Damper velocity v_d per sample (m/s).
            force_n: Actuator force per sample (N), as the car applied it.

        Returns:
            The flows.
        """
        p = self.params
        k = p.machine.machine_constant_n_per_a
        moving = force_n != 0.0
        if not bool(moving.any()):
            return self._idle(velocity_mps)
        if self._mode == Mode.ACTIVE:
            sync = synchronous_flows(p, velocity_mps, force_n)
            return sync if bool(moving.all()) else select(moving, sync, self._idle(velocity_mps))
        speed = np.abs(velocity_mps)
        current = np.abs(force_n) * (1.0 / k)
        if p.converter_enabled:
            passive = boost_flows(p, speed, current)
        else:
            passive = direct_flows(p, speed, current)
        use_passive = moving & (force_n * velocity_mps > 0.0) & passive.feasible
        if bool(use_passive.all()):
            return passive
        if not bool((moving & ~use_passive).any()):
            # Only passive and idle samples: the idle ones keep the converter's idle duty.
            return dataclasses.replace(
                passive, duty=np.where(use_passive, passive.duty, self._idle_duty)
            )
        sync = synchronous_flows(p, velocity_mps, force_n)
        return select(use_passive, passive, select(moving, sync, self._idle(velocity_mps)))

    def _idle(self, velocity_mps: Array) -> SampleFlows:
        p = self.params
        v_rect = 0.0 if p.converter_enabled else p.battery.open_circuit_voltage_v
        return zero_flows(velocity_mps.shape, self._idle_duty, v_rect)

    def process_block(
        self, damper_velocity_mps: npt.ArrayLike, actuator_force_n: npt.ArrayLike, dt_s: float
    ) -> BlockEnergy:
        """Run the averaged model over one block of physics samples and update the battery.

        Args:
            damper_velocity_mps: v_d = ẏ2 − ẏ1 at each sample (m/s).
            actuator_force_n: F_act the car applied at each sample (N).
            dt_s: Sample period (s); each sample stands for dt_s.

        Returns:
            The block's means, energies and running totals.

        Raises:
            PowerChainError: On mismatched or non-finite samples, dt_s <= 0, or a switching
                frequency too low for dt_s.
        """
        v = np.asarray(damper_velocity_mps, dtype=np.float64).reshape(-1)
        f = np.asarray(actuator_force_n, dtype=np.float64).reshape(-1)
        if v.shape != f.shape:
            raise PowerChainError(
                f"damper_velocity_mps and actuator_force_n must have the same length, "
                f"got {v.size} and {f.size}"
            )
        if v.size == 0:
            raise PowerChainError("a block needs at least one sample")
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(f))):
            raise PowerChainError("damper velocity and actuator force samples must be finite")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise PowerChainError(f"dt_s must be a finite number > 0, got {dt_s!r}")
        p = self.params
        if p.converter_enabled:
            check_frequency_for_step(
                p.switching_frequency_hz, dt_s, p.min_periods_per_sample, "the averaged model"
            )
        flows = self.sample_flows(v, f)
        n = v.size
        duration = n * dt_s
        stacked = np.stack([getattr(flows, name) for name in _MEAN_FIELDS]).mean(axis=1)
        means = dict(zip(_MEAN_FIELDS, stacked.tolist(), strict=True))
        energy = EnergyTotals(
            duration_s=duration,
            mechanical_j=means["mechanical_power_w"] * duration,
            coil_j=means["coil_loss_w"] * duration,
            rectifier_j=means["rectifier_loss_w"] * duration,
            switch_j=means["switch_loss_w"] * duration,
            converter_j=means["converter_loss_w"] * duration,
            battery_internal_j=means["battery_internal_loss_w"] * duration,
            stored_j=means["harvested_power_w"] * duration,
            unmet_j=means["unmet_power_w"] * duration,
        )
        self.battery.update(flows.battery_current_a, dt_s)
        self._totals = self._totals.plus(energy)
        self._velocity_rms = float(np.sqrt(np.mean(v * v)))
        limit = p.battery.current_limit_a
        return BlockEnergy(
            mode=self._mode,
            duty_cycle=means["duty"],
            emulated_damping_ns_per_m=self._emulated,
            machine_current_a=means["machine_current_a"],
            rectified_voltage_v=means["rectified_voltage_v"],
            mechanical_power_w=means["mechanical_power_w"],
            coil_loss_w=means["coil_loss_w"],
            rectifier_loss_w=means["rectifier_loss_w"],
            switch_loss_w=means["switch_loss_w"],
            converter_loss_w=means["converter_loss_w"],
            battery_internal_loss_w=means["battery_internal_loss_w"],
            harvested_power_w=means["harvested_power_w"],
            battery_current_a=means["battery_current_a"],
            samples=n,
            dt_s=dt_s,
            energy=energy,
            totals=self._totals,
            synchronous_samples=int(np.count_nonzero(flows.synchronous)),
            infeasible_samples=int(np.count_nonzero(~flows.feasible)),
            battery_limit_samples=int(np.count_nonzero(np.abs(flows.battery_current_a) > limit)),
        )


_MEAN_FIELDS = (
    "duty",
    "machine_current_a",
    "rectified_voltage_v",
    "mechanical_power_w",
    "coil_loss_w",
    "rectifier_loss_w",
    "switch_loss_w",
    "converter_loss_w",
    "battery_internal_loss_w",
    "harvested_power_w",
    "battery_current_a",
    "unmet_power_w",
)
