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
import operator
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, TypeVar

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
from regen_graph.contract import ACTIVE, CONVERTER_CHANNELS, Mode
from regen_graph.kernels import COMPILED, Kernel, check_kernel, flat64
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
        kernel: _KernelValues | None = self.__dict__.get("_kernel")
        if kernel is not None:
            values, mode, emulated = kernel[:3]
            m = chain_kernel.MEANS
            return [
                float(int(mode)),
                values[m + DUTY],
                float(emulated),
                *values[m + MACHINE_CURRENT : m + UNMET],
            ]
        return [float(int(self.mode)), *map(float, _CHANNEL_VALUES(self))]

    if not TYPE_CHECKING:  # (mypy keeps checking the fields by name)

        def __getattr__(self, name: str) -> Any:
            """A field of a block the compiled kernel made, built when first read.

            Such a block keeps the kernel's values (``_kernel``) and builds its fields from
            them, as the eager path would, the first time one is read (its ``as_values``
            needs none of them).
            """
            kernel = self.__dict__.get("_kernel")
            if kernel is None or name not in _BLOCK_FIELD_SET:
                raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
            self.__dict__.update(zip(_BLOCK_FIELDS, _kernel_fields(*kernel), strict=True))
            return self.__dict__[name]


assert CONVERTER_CHANNELS[0] == "mode"
_CHANNEL_VALUES = operator.attrgetter(*CONVERTER_CHANNELS[1:])
"""The fields of ``CONVERTER_CHANNELS`` after the mode, as a tuple."""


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
        self._running = np.zeros(chain_kernel.TOTAL_VALUES)  # the compiled path's totals
        # Derived from self.params (rebuilt whenever it is another object): the flow
        # kernels' constants, emulation ranges by target damping, the last dt checked.
        self._constants = ChainConstants(self.params)
        self._kernel_constants = chain_kernel.chain_constants(self._constants)
        if self.kernel == COMPILED:
            chain_kernel.preload(self._kernel_constants)
        self._ranges: dict[float, EmulationRange] = {}
        self._dt_checked: float | None = None
        # The dt_s whose checks passed with the current params (the compiled path's).
        self._ready_dt: float | None = None
        self._work: dict[int, _KernelWork] = {}
        # The last passive or regenerative law: (command, params, law, emulated damping,
        # idle duty), given again for the same command object.
        self._held_law: tuple[Command, PowerChainParams, ActuatorLaw, float, float] | None = None
        # The active laws by gains (their force limit replaced block by block), and the
        # battery force limit's terms of the params they were computed for.
        self._active_laws: dict[tuple[float, float, float, float], ActuatorLaw] = {}
        self._force_limit_terms: tuple[PowerChainParams | None, float, float] = (None, 0.0, 0.0)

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
        if self.kernel == COMPILED:  # (the kernel keeps them)
            return _from_values(EnergyTotals, _TOTAL_FIELDS, self._running.tolist())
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
        self._running[:] = 0.0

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
        params, a, p_avail = self._force_limit_terms
        if params is not self.params:
            a, p_avail = _force_limit_terms(self.params)
            self._force_limit_terms = (self.params, a, p_avail)
        return (-v + math.sqrt(v * v + 4.0 * a * p_avail)) / (2.0 * a)

    def law_for(self, command: Command) -> ActuatorLaw:
        """The force law for the next exchange period, and the mode it puts the chain in.

        Args:
            command: The controller's command.

        Returns:
            The law the car applies at the physics rate.
        """
        p = self.params
        held = self._held_law
        if held is not None and held[0] is command and held[1] is p:
            # The same passive or regenerative command again: the same law.
            _, _, law, self._emulated, self._idle_duty = held
            self._mode = command.mode
            self._law = law
            return law
        if not isinstance(command, Command):
            raise PowerChainError(f"command must be a Command, got {command!r}")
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
            gains = command.gains
            base = self._active_laws.get(gains)
            if base is None:
                if len(self._active_laws) >= 64:
                    self._active_laws.clear()
                base = self._active_laws[gains] = ActuatorLaw(gains=gains)
            law = base.with_force_limit(min(limit, self.battery_force_limit_n()))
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
            self._ready_dt = None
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
            # (a scratch total and any step: the flows do not depend on them)
            work = self._run_kernel(
                v.reshape(-1), f.reshape(-1), 1.0, np.zeros(chain_kernel.TOTAL_VALUES)
            )
            return flows_from_rows(
                work.rows.copy(), work.synchronous.copy(), work.feasible.copy(), v.shape
            )
        rows, synchronous, feasible = self._rows(c, v.reshape(-1), f.reshape(-1), None)
        return flows_from_rows(rows, synchronous, feasible, v.shape)

    def _run_kernel(self, v: Array, f: Array, dt_s: float, totals: Array) -> _KernelWork:
        """The compiled block step over v and f (1-D, as many); its results in the work.

        ``totals`` (``chain_kernel.TOTAL_VALUES``) is advanced by the block's energies.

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
            self._mode is ACTIVE,
            self.params.converter_enabled,
            self._idle_duty,
            self.params.battery.current_limit_a,
            dt_s,
            work.arrays,
            work.masks,
            work.sums,
            totals,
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
        n = v.size
        if (
            dt_s == self._ready_dt
            and self._constants.params is self.params
            and n
            and f.size == n
            and self.kernel == COMPILED
        ):
            # The compiled path with the checks below passed for these params and dt_s
            # (the kernel checks the samples itself): it computes the flows, their sums
            # and means, the block's energies, the running totals and the RMS velocity
            # in the order the reference path takes them, so that this is only the
            # battery's count and the result.
            values = self._run_kernel(v, f, dt_s, self._running).sums.tolist()
            total_current = values[BATTERY_CURRENT]
            if math.isfinite(total_current):
                self.battery.update_from_sum(total_current, n, dt_s)
            else:
                self.battery.update(self._work[n].rows[BATTERY_CURRENT], dt_s)  # raises
            self._velocity_rms = values[chain_kernel.VELOCITY_RMS]
            # The block's fields are built from the kernel's values when first read.
            block = object.__new__(BlockEnergy)
            block.__dict__["_kernel"] = (values, self._mode, self._emulated, n, dt_s)
            return block
        if v.shape != f.shape:
            raise PowerChainError(
                f"damper_velocity_mps and actuator_force_n must have the same length, "
                f"got {v.size} and {f.size}"
            )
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
        c = self._constants
        if c.params is not self.params:
            c = self._chain_constants()
        p = self.params
        if p.converter_enabled and dt_s != self._dt_checked:
            check_frequency_for_step(
                p.switching_frequency_hz, dt_s, p.min_periods_per_sample, "the averaged model"
            )
            self._dt_checked = dt_s
        if compiled:
            self._ready_dt = dt_s  # (until the params change: _chain_constants resets it)
            return self.process_block(v, f, dt_s)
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


def _force_limit_terms(p: PowerChainParams) -> tuple[float, float]:
    """The terms of :meth:`PowerChain.battery_force_limit_n` that only the chain sets.

    Returns:
        (R_m/K² (Ω per (N/A)²), the power available at the battery's current limit (W)).
    """
    bat = p.battery
    r = bat.internal_resistance_ohm
    if p.converter_enabled:
        r += p.boost.inductor_resistance_ohm + p.boost.switch_resistance_ohm
    i_lim = min(bat.current_limit_a, bat.open_circuit_voltage_v / (2.0 * r))
    p_avail = bat.open_circuit_voltage_v * i_lim - r * i_lim * i_lim
    k = p.machine.machine_constant_n_per_a
    a = (p.machine.coil_resistance_ohm + 2.0 * p.rectifier.switch_resistance_ohm) / (k * k)
    return a, p_avail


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
assert _ENERGY_ROWS == chain_kernel.ENERGY_ROWS and len(_TOTAL_FIELDS) == len(_ENERGY_ROWS) + 1
_BLOCK_FIELDS = tuple(f.name for f in fields(BlockEnergy))
_BLOCK_FIELD_SET = frozenset(_BLOCK_FIELDS)
_KernelValues = tuple[list[float], Mode, float, int, float]
"""What a block of the compiled kernel keeps: the kernel's ``sums`` (a list), the mode,
the emulated damping, the samples and the sample period."""


def _kernel_fields(
    values: list[float], mode: Mode, emulated: float, n: int, dt_s: float
) -> tuple[Any, ...]:
    """BlockEnergy's field values in order from the compiled kernel's ``sums``.

    The mode, the duty, the damping, then the means of the machine current to the battery
    current as ROWS has them; the samples and the period; the block's energies and the
    running totals after it (EnergyTotals); the counts.
    """
    k = chain_kernel
    means = values[k.MEANS : k.ENERGY]
    return (
        mode,
        means[DUTY],
        emulated,
        *means[MACHINE_CURRENT:UNMET],
        n,
        dt_s,
        _from_values(EnergyTotals, _TOTAL_FIELDS, values[k.ENERGY : k.TOTALS]),
        _from_values(EnergyTotals, _TOTAL_FIELDS, values[k.TOTALS : k.VELOCITY_RMS]),
        int(values[k.SYNCHRONOUS]),
        n - int(values[k.FEASIBLE]),
        int(values[k.BATTERY_LIMIT]),
    )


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
