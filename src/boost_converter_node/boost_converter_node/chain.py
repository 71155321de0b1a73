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

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from boost_converter_node import chain_kernel
from boost_converter_node.averaged import _copyto
from boost_converter_node.averaged import _count as _count_nonzero
from boost_converter_node.components import Battery, check_frequency_for_step
from boost_converter_node.emulation import (
    EmulationRange,
    direct_damping_ns_per_m,
    direct_dead_band_mps,
    emulation_range,
)
from boost_converter_node.errors import PowerChainError
from boost_converter_node.flows import (
    BATTERY_CURRENT,
    BATTERY_INTERNAL,
    COIL,
    CONVERTER,
    DUTY,
    HARVESTED,
    MACHINE_CURRENT,
    MECHANICAL,
    RECTIFIER,
    ROWS,
    SWITCH,
    UNMET,
    ChainConstants,
    SampleFlows,
    Workspace,
    boost_rows,
    direct_rows,
    flows_from_rows,
    idle_column,
    synchronous_rows,
)
from boost_converter_node.params import PowerChainParams
from quarter_car_node.compiled import COMPILED, Kernel, check_kernel, flat64
from regen_graph.contract import CONVERTER_CHANNELS, Mode
from regen_graph.wire import ActuatorLaw, Command

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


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
        return _frozen(
            EnergyTotals,
            duration_s=self.duration_s + other.duration_s,
            mechanical_j=self.mechanical_j + other.mechanical_j,
            coil_j=self.coil_j + other.coil_j,
            rectifier_j=self.rectifier_j + other.rectifier_j,
            switch_j=self.switch_j + other.switch_j,
            converter_j=self.converter_j + other.converter_j,
            battery_internal_j=self.battery_internal_j + other.battery_internal_j,
            stored_j=self.stored_j + other.stored_j,
            unmet_j=self.unmet_j + other.unmet_j,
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
        kernel: ``compiled`` (default: :mod:`boost_converter_node.chain_kernel`) or
            ``reference``, the numpy kernels of :mod:`boost_converter_node.flows` it was
            checked against.
    """

    def __init__(self, params: PowerChainParams | None = None, kernel: Kernel = COMPILED) -> None:
        self.kernel = check_kernel(kernel)
        self.params = params if params is not None else PowerChainParams()
        self.battery = Battery(self.params.battery)
        self._mode = Mode.PASSIVE
        self._law = ActuatorLaw.open_circuit()
        self._emulated = 0.0
        self._idle_duty = 0.0
        self._velocity_rms = 0.0
        self._totals = EnergyTotals()
        # Derived from self.params (rebuilt whenever it is another object): the flow
        # kernels' constants, emulation ranges by target damping, the last dt checked.
        self._constants = ChainConstants(self.params)
        self._kernel_constants = chain_kernel.chain_constants(self._constants)
        if self.kernel == COMPILED:
            chain_kernel.preload(self._kernel_constants)
        self._ranges: dict[float, EmulationRange] = {}
        self._dt_checked: float | None = None
        self._work: dict[int, _KernelWork] = {}
        # The last passive or regenerative law: (command, params, law, emulated damping,
        # idle duty), given again for the same command object.
        self._held_law: tuple[Command, PowerChainParams, ActuatorLaw, float, float] | None = None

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
        held = self._held_law
        if held is not None and held[0] is command and held[1] is p:
            # The same passive or regenerative command again: the same law.
            _, _, law, self._emulated, self._idle_duty = held
            self._mode = command.mode
            self._law = law
            return law
        machine_limit = p.machine.force_limit_n
        limit = min(command.force_limit_n, machine_limit)
        self._idle_duty = 0.0
        if command.mode is Mode.PASSIVE:
            law = ActuatorLaw.open_circuit()
            self._emulated = 0.0
        elif command.mode is Mode.REGENERATIVE:
            if p.converter_enabled:
                rng = self._emulation_range(command.target_damping_ns_per_m)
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
        # (an active law depends on the last block's damper velocity too)
        self._held_law = (
            None
            if command.mode is Mode.ACTIVE
            else (command, p, law, self._emulated, self._idle_duty)
        )
        return law

    def _chain_constants(self) -> ChainConstants:
        """The kernels' constants of ``self.params`` (and the caches that go with them)."""
        c = self._constants
        if c.params is not self.params:
            c = self._constants = ChainConstants(self.params)
            self._kernel_constants = chain_kernel.chain_constants(c)
            self._ranges = {}
            self._dt_checked = None
        return c

    def _emulation_range(self, target_damping_ns_per_m: float) -> EmulationRange:
        """:func:`emulation_range` of ``self.params``, kept by target damping."""
        self._chain_constants()
        rng = self._ranges.get(target_damping_ns_per_m)
        if rng is None:
            if len(self._ranges) >= 1024:
                self._ranges.clear()
            rng = emulation_range(self.params, target_damping_ns_per_m)
            self._ranges[target_damping_ns_per_m] = rng
        return rng

    # ------------------------------------------------------------------ block

    def sample_flows(self, velocity_mps: Array, force_n: Array) -> SampleFlows:
        """Per-sample flows of the averaged model in the current mode (no state change).

        Args:
            velocity_mps: Damper velocity v_d per sample (m/s).
            force_n: Actuator force per sample (N), as the car applied it.

        Returns:
            The flows.
        """
        v, f = np.broadcast_arrays(
            np.asarray(velocity_mps, dtype=np.float64), np.asarray(force_n, dtype=np.float64)
        )
        c = self._chain_constants()
        if self.kernel == COMPILED:
            work = self._run_kernel(v.reshape(-1), f.reshape(-1))
            return flows_from_rows(
                work.rows.copy(), work.synchronous.copy(), work.feasible.copy(), v.shape
            )
        rows, synchronous, feasible = self._rows(c, v.reshape(-1), f.reshape(-1), None)
        return flows_from_rows(rows, synchronous, feasible, v.shape)

    def _run_kernel(self, v: Array, f: Array) -> _KernelWork:
        """The compiled block step over v and f (1-D, as many); its results in the work.

        Raises:
            PowerChainError: on non-finite samples.
        """
        n = v.size
        work = self._work.get(n)
        if work is None:
            if len(self._work) >= 8:
                self._work.clear()
            work = self._work[n] = _KernelWork(n)
        status = chain_kernel.process_block(
            self._kernel_constants,
            v,
            f,
            self._mode is Mode.ACTIVE,
            self.params.converter_enabled,
            self._idle_duty,
            self.params.battery.current_limit_a,
            work.arrays,
            work.masks,
            work.sums,
        )
        if status != chain_kernel.OK:
            raise PowerChainError("damper velocity and actuator force samples must be finite")
        return work

    def _idle_column(self, c: ChainConstants) -> Array:
        return idle_column(
            self._idle_duty, 0.0 if c.converter else c.params.battery.open_circuit_voltage_v
        )

    def _rows(
        self, c: ChainConstants, v: Array, f: Array, ws: Workspace | None
    ) -> tuple[Array, BoolArray | bool, BoolArray | bool]:
        """The flows as rows (``flows.ROWS``) of 1-D samples, and (synchronous, feasible).

        The masks are bools where uniform. Each sample takes the path the mode and the
        hardware allow: idle where no force, in active mode synchronous, else passive where
        the force brakes the motion and the passive hardware realises it, synchronous for
        the rest. With a workspace, the results may live in it (until its next use).
        """
        n = v.size
        zero = c.zero
        moving = np.not_equal(f, zero)
        n_moving = _count_nonzero(moving)
        if not n_moving:
            rows = np.empty((len(ROWS), n)) if ws is None else ws.passive.a
            rows[...] = self._idle_column(c)
            return rows, False, True
        if self._mode == Mode.ACTIVE:
            sync, feasible = synchronous_rows(c, v, f, None, ws)
            if n_moving == n:
                return sync.a, True, feasible
            np.logical_or(feasible, np.logical_not(moving), feasible)
            return np.where(moving, sync.a, self._idle_column(c)), moving, feasible
        speed = np.absolute(v)
        current = np.absolute(f)
        np.multiply(current, c.inv_k, current)
        if c.converter:
            passive, feasible_p = boost_rows(c, speed, current, 2, ws, nonnegative_current=True)
        else:
            passive, feasible_p = direct_rows(c, speed, current, ws)
        power = np.multiply(f, v)
        use_passive = np.greater(power, zero)  # (F·v > 0: moving)
        np.logical_and(use_passive, feasible_p, use_passive)
        n_passive = _count_nonzero(use_passive)
        if n_passive == n:
            return passive.a, False, feasible_p
        if n_passive == n_moving:
            # Only passive and idle samples: the idle ones keep the converter's idle duty.
            np.logical_not(use_passive, use_passive)
            _copyto(passive.duty, self._idle_duty, where=use_passive)
            return passive.a, False, feasible_p
        sync, feasible_s = synchronous_rows(c, v, f, power, ws)
        idle = np.logical_not(moving)
        np.logical_or(feasible_s, idle, feasible_s)
        rows = np.where(use_passive, passive.a, np.where(moving, sync.a, self._idle_column(c)))
        feasible = np.where(use_passive, feasible_p, feasible_s)
        np.logical_not(use_passive, idle)
        np.logical_and(moving, idle, moving)
        return rows, moving, feasible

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
        v = flat64(damper_velocity_mps)
        f = flat64(actuator_force_n)
        if v.shape != f.shape:
            raise PowerChainError(
                f"damper_velocity_mps and actuator_force_n must have the same length, "
                f"got {v.size} and {f.size}"
            )
        n = v.size
        if n == 0:
            raise PowerChainError("a block needs at least one sample")
        compiled = self.kernel == COMPILED
        # (the compiled kernel checks the samples itself, unless dt_s is refused first)
        if (not compiled or not (math.isfinite(dt_s) and dt_s > 0.0)) and (
            _count_nonzero(np.isfinite(v)) != n or _count_nonzero(np.isfinite(f)) != n
        ):
            raise PowerChainError("damper velocity and actuator force samples must be finite")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise PowerChainError(f"dt_s must be a finite number > 0, got {dt_s!r}")
        c = self._chain_constants()
        p = self.params
        if p.converter_enabled and dt_s != self._dt_checked:
            check_frequency_for_step(
                p.switching_frequency_hz, dt_s, p.min_periods_per_sample, "the averaged model"
            )
            self._dt_checked = dt_s
        if compiled:
            work = self._run_kernel(v, f)
            rows = work.rows
            sums = work.sums.tolist()
            means = sums[chain_kernel.MEANS :]
            total_current = sums[BATTERY_CURRENT]
            sum_v2 = sums[chain_kernel.SUM_V2]
            n_sync = int(sums[chain_kernel.SYNCHRONOUS])
            n_feasible = int(sums[chain_kernel.FEASIBLE])
            n_limit = int(sums[chain_kernel.BATTERY_LIMIT])
        else:
            rows, synchronous, feasible = self._rows(c, v, f, c.workspace(n))
            # One reduction for all the means (np.mean is the sum over n, as here).
            row_sums = np.add.reduce(rows, axis=1)
            means = (row_sums / n).tolist()
            total_current = float(row_sums[BATTERY_CURRENT])
            sum_v2 = float(np.add.reduce(np.multiply(v, v)))
            n_sync = _count(synchronous, n)
            n_feasible = _count(feasible, n)
            n_limit = int(
                _count_nonzero(
                    np.greater(np.absolute(rows[BATTERY_CURRENT]), p.battery.current_limit_a)
                )
            )
        duration = n * dt_s
        # EnergyTotals' fields in order: the duration, then the mean powers times it.
        energy_values = (duration, *(means[row] * duration for row in _ENERGY_ROWS))
        energy = _from_values(EnergyTotals, _TOTAL_FIELDS, energy_values)
        if math.isfinite(total_current):
            self.battery.update_from_sum(total_current, n, dt_s)
        else:
            self.battery.update(rows[BATTERY_CURRENT], dt_s)  # raises on non-finite samples
        # EnergyTotals.plus, field by field
        old = self._totals.__dict__
        totals = _from_values(
            EnergyTotals,
            _TOTAL_FIELDS,
            [old[name] + value for name, value in zip(_TOTAL_FIELDS, energy_values, strict=True)],
        )
        self._totals = totals
        self._velocity_rms = math.sqrt(sum_v2 / n)
        # BlockEnergy's fields in order: the mode, the duty, the damping, then the means of
        # the machine current to the battery current as ROWS has them.
        return _from_values(
            BlockEnergy,
            _BLOCK_FIELDS,
            (
                self._mode,
                means[DUTY],
                self._emulated,
                *means[MACHINE_CURRENT:UNMET],
                n,
                dt_s,
                energy,
                totals,
                n_sync,
                n - n_feasible,
                n_limit,
            ),
        )


class _KernelWork:
    """The compiled block step's work and output arrays for blocks of n samples.

    Args:
        n: Samples per block.
    """

    __slots__ = ("arrays", "feasible", "masks", "rows", "sums", "synchronous")

    def __init__(self, n: int) -> None:
        self.arrays = np.empty((chain_kernel.ARRAY_ROWS, n))
        self.rows = self.arrays[: chain_kernel.FLOW_ROWS]
        self.masks = np.empty((2, n), dtype=bool)
        self.synchronous, self.feasible = self.masks
        self.sums = np.empty(chain_kernel.SUMS)


_T = TypeVar("_T")


def _frozen(cls: type[_T], **values: Any) -> _T:
    """An instance of a frozen dataclass from all its field values, without its __init__.

    The generated __init__ of a frozen dataclass sets each field through
    object.__setattr__, which made the BlockEnergy and EnergyTotals of a block a
    noticeable part of its cost. Only for those two: their __init__ does nothing else
    (no __post_init__, no defaults to fill in here).
    """
    obj = object.__new__(cls)
    obj.__dict__.update(values)
    return obj


_TOTAL_FIELDS = tuple(f.name for f in fields(EnergyTotals))
_ENERGY_ROWS = (MECHANICAL, COIL, RECTIFIER, SWITCH, CONVERTER, BATTERY_INTERNAL, HARVESTED, UNMET)
"""The rows (``flows.ROWS``) whose means times the duration are EnergyTotals' energies."""
_BLOCK_FIELDS = tuple(f.name for f in fields(BlockEnergy))


def _from_values(cls: type[_T], names: Sequence[str], values: Sequence[Any]) -> _T:
    """:func:`_frozen` from the field names and values in order (no keyword dict)."""
    obj = object.__new__(cls)
    obj.__dict__.update(zip(names, values, strict=True))
    return obj


def _count(mask: BoolArray | bool, n: int) -> int:
    """True samples of a mask (a bool: uniform over n samples)."""
    if isinstance(mask, bool):
        return n if mask else 0
    return int(_count_nonzero(mask))
