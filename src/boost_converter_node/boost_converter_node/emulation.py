"""Damper emulation: the duty-cycle law that makes the machine a damper F = c·v_d.

The converter makes its input look like a resistor R_in, so that the machine current is
proportional to the EMF beyond the bridge's diode drops:

    i = (K·|v| − 2·V_f) / (R_coil + 2·R_on + R_in)      F = K·i = c·dz(v, 2·V_f/K)
    R_in = K²/c − R_coil − 2·R_on

At each operating point the duty cycle is the one at which the boost input draws
i at V_in = R_in·i (the exact averaged model, CCM or DCM). Where that is possible:

* **dead band**: below v_db = 2·V_f/K the EMF cannot pass the two diodes, nothing flows;
* **low end**: just above the dead band V_in → 0 and the boost is in DCM, where at a
  fixed duty its input *is* a resistor, L/(D²·T·g) ≈ 2·L·f/D². The required duty is
  largest there, D_0 = sqrt(2·L·f/R_in); it must not exceed D_max, which bounds the
  damping: c <= c_max = K²/(R_coil + 2·R_on + 2·L·f/D_max²);
* **high end**: the required duty falls with velocity (DCM: D² ∝ 1 − V_in/V_out', then
  CCM: D ≈ 1 − V_in/V_out'); a boost cannot buck, so at the velocity where it reaches
  0 the emulation ends: above v_max the passive chain conducts straight through
  (D = 0), the current follows (K·|v| − 2·V_f − V_D − OCV)/(R_loop + R_L + R_D + R_b)
  and the force rises above c·v. With R_in <= R_L + R_D + R_b this never happens.

Beyond v_max the node's chain keeps the force of the law by running the bridge
synchronously (its MOSFETs chop the machine voltage down); :func:`emulation_curve` shows
what a boost alone would do there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from boost_converter_node.averaged import (
    chain_operating_point,
    low_current_input_resistance_ohm,
)
from boost_converter_node.errors import PowerChainError, require_non_negative
from boost_converter_node.flows import boost_flows, direct_current_a, direct_flows
from boost_converter_node.params import PowerChainParams

Array = npt.NDArray[np.float64]

DEAD_BAND, EMULATED, SATURATED_LOW, SATURATED_HIGH = 0, 1, 2, 3
"""Regimes of :func:`emulation_curve`: no current; F = c·dz(v); D pinned at 0 (the boost
cannot buck, force above c·v); D pinned at D_max (force below c·v)."""


def max_emulated_damping_ns_per_m(params: PowerChainParams) -> float:
    """Largest damping the converter emulates down to the dead band (N·s/m).

    K²/(R_coil + 2·R_on + R_in,min), R_in,min the DCM input resistance at D_max.
    """
    r_min = low_current_input_resistance_ohm(params.boost.max_duty, params.boost)
    k = params.machine.machine_constant_n_per_a
    return k * k / (params.loop_resistance_ohm + r_min)


def direct_damping_ns_per_m(params: PowerChainParams) -> float:
    """Damping of the bridge straight on the battery, K²/(R_coil + 2·R_on + R_b) (N·s/m)."""
    k = params.machine.machine_constant_n_per_a
    return k * k / (params.loop_resistance_ohm + params.battery.internal_resistance_ohm)


def largest_damping_ns_per_m(params: PowerChainParams) -> float:
    """The most damping any law of this chain carries (N·s/m).

    c_max with the converter (a target above is clamped to it), else the damping of the
    bridge straight on the battery.
    """
    if params.converter_enabled:
        return max_emulated_damping_ns_per_m(params)
    return direct_damping_ns_per_m(params)


def direct_dead_band_mps(params: PowerChainParams) -> float:
    """Dead zone of the bridge straight on the battery, (OCV + 2·V_f)/K (m/s)."""
    return (
        params.battery.open_circuit_voltage_v + params.rectifier.drop_v
    ) / params.machine.machine_constant_n_per_a


@dataclass(frozen=True)
class EmulationRange:
    """What the chain can emulate for a target damping.

    Attributes:
        target_damping_ns_per_m: The damping asked for.
        damping_ns_per_m: The damping the chain gives (the target clamped to what
            D in [0, D_max] allows; without the converter, the direct damping).
        max_damping_ns_per_m: c_max, the most the converter emulates to the dead band.
        short_circuit_damping_ns_per_m: K²/(R_coil + 2·R_on), the bound of any chain.
        input_resistance_ohm: R_in the boost input emulates (Ω; inf for c = 0).
        dead_band_mps: Velocity below which no current flows (m/s).
        max_velocity_mps: Above it the boost would need D < 0 (m/s; inf if never).
        low_velocity_duty: Duty just above the dead band (the DCM resistor duty).
        converter: Whether the converter is in the chain.
    """

    target_damping_ns_per_m: float
    damping_ns_per_m: float
    max_damping_ns_per_m: float
    short_circuit_damping_ns_per_m: float
    input_resistance_ohm: float
    dead_band_mps: float
    max_velocity_mps: float
    low_velocity_duty: float
    converter: bool


def resistor_duty(input_resistance_ohm: float, params: PowerChainParams) -> float:
    """Duty at which the DCM boost input is a resistor R_in at low voltage (fixed point)."""
    r_in = input_resistance_ohm
    if not math.isfinite(r_in) or r_in <= 0.0:
        return 0.0
    boost = params.boost
    d = min(math.sqrt(2.0 * boost.inductance_h * boost.switching_frequency_hz / r_in), 0.999)
    for _ in range(6):
        r_d = low_current_input_resistance_ohm(d, boost)
        d = min(d * math.sqrt(r_d / r_in), 0.999)
    return d


def emulation_range(params: PowerChainParams, target_damping_ns_per_m: float) -> EmulationRange:
    """Feasible emulation of a target damping by the chain.

    Args:
        params: The chain.
        target_damping_ns_per_m: Damping to emulate (N·s/m), >= 0.

    Returns:
        The range.
    """
    target = require_non_negative("target_damping_ns_per_m", target_damping_ns_per_m)
    k = params.machine.machine_constant_n_per_a
    short = k * k / params.loop_resistance_ohm
    c_max = max_emulated_damping_ns_per_m(params)
    if not params.converter_enabled:
        c = direct_damping_ns_per_m(params)
        return EmulationRange(
            target,
            c,
            c_max,
            short,
            params.battery.internal_resistance_ohm,
            direct_dead_band_mps(params),
            math.inf,
            0.0,
            False,
        )
    c = min(target, c_max)
    dead = params.rectifier.drop_v / k
    if c <= 0.0:
        return EmulationRange(target, 0.0, c_max, short, math.inf, dead, 0.0, 0.0, True)
    r_in = k * k / c - params.loop_resistance_ohm
    boost, bat = params.boost, params.battery
    r_through = boost.off_path_resistance_ohm + bat.internal_resistance_ohm
    if r_in > r_through:
        i_max = (bat.open_circuit_voltage_v + boost.diode.forward_voltage_v) / (r_in - r_through)
        v_max = dead + k * i_max / c
    else:
        v_max = math.inf
    return EmulationRange(
        target, c, c_max, short, r_in, dead, v_max, resistor_duty(r_in, params), True
    )


@dataclass(frozen=True)
class EmulationCurve:
    """The passive chain (bridge, boost alone) over damper velocities at one damping.

    Attributes:
        velocity_mps: |v_d| (m/s).
        damping_ns_per_m: The emulated damping.
        regime: DEAD_BAND, EMULATED, SATURATED_LOW (D = 0) or SATURATED_HIGH (D = D_max).
        duty: Duty cycle.
        force_n: Force the machine makes (N).
        current_a: Machine current (A).
        rectified_voltage_v: Filter capacitor voltage (V).
        mechanical_power_w: Power taken from the motion (W).
        harvested_power_w: Power into the battery's OCV (W).
    """

    velocity_mps: Array
    damping_ns_per_m: float
    regime: npt.NDArray[np.int8]
    duty: Array
    force_n: Array
    current_a: Array
    rectified_voltage_v: Array
    mechanical_power_w: Array
    harvested_power_w: Array


def emulation_curve(
    velocity_mps: npt.ArrayLike, params: PowerChainParams, damping_ns_per_m: float
) -> EmulationCurve:
    """Steady state of the passive chain at constant velocities, emulating a damping.

    Inside the feasible range the force is c·dz(v); outside it the duty cycle saturates
    and the averaged steady state of the chain at that duty gives the force.

    Args:
        velocity_mps: Damper velocities (m/s); their magnitude is used.
        params: The chain (with the converter: the emulation; without: the direct chain).
        damping_ns_per_m: Damping to emulate (N·s/m), clamped as in :func:`emulation_range`.

    Returns:
        The curve.
    """
    v = np.abs(np.atleast_1d(np.asarray(velocity_mps, dtype=np.float64)))
    rng = emulation_range(params, damping_ns_per_m)
    k = params.machine.machine_constant_n_per_a
    bat = params.battery
    if not params.converter_enabled:
        i = direct_current_a(params, v)
        f = direct_flows(params, v, i)
        regime = np.where(i > 0.0, EMULATED, DEAD_BAND).astype(np.int8)
        return EmulationCurve(
            v,
            rng.damping_ns_per_m,
            regime,
            f.duty,
            k * i,
            i,
            f.rectified_voltage_v,
            f.mechanical_power_w,
            f.harvested_power_w,
        )
    c = rng.damping_ns_per_m
    i = c * np.maximum(v - rng.dead_band_mps, 0.0) / k
    f = boost_flows(params, v, i)
    regime = np.where(i > 0.0, EMULATED, DEAD_BAND).astype(np.int8)
    duty = np.where(i > 0.0, f.duty, rng.low_velocity_duty)
    force = k * i
    current = i.copy()
    v_in = f.rectified_voltage_v.copy()
    mech = f.mechanical_power_w.copy()
    harvested = f.harvested_power_w.copy()
    for j in np.flatnonzero((i > 0.0) & ~f.feasible):
        d_sat = 0.0 if f.duty[j] < params.boost.max_duty else params.boost.max_duty
        op = chain_operating_point(
            k * v[j],
            params.machine.coil_resistance_ohm,
            params.rectifier.drop_v,
            params.rectifier.resistance_ohm,
            bat,
            params.boost,
            d_sat,
        )
        regime[j] = SATURATED_LOW if d_sat == 0.0 else SATURATED_HIGH
        duty[j] = d_sat
        current[j] = op.source_current_a
        force[j] = k * op.source_current_a
        v_in[j] = op.rectified_voltage_v
        mech[j] = op.source_power_w
        harvested[j] = op.battery_power_w
    return EmulationCurve(v, c, regime, duty, force, current, v_in, mech, harvested)


@dataclass(frozen=True)
class DeadZoneSweep:
    """Harvested power and damping force over damper velocity, with and without converter.

    Attributes:
        velocity_mps: Damper velocities (m/s).
        target_damping_ns_per_m: Damping the converter emulates (N·s/m).
        with_converter: The chain with the boost converter emulating the target.
        without_converter: The bridge straight on the battery.
        ideal_force_n: The ideal damper c·v (N).
        ideal_power_w: Its power c·v² (W).
        with_range: The converter's feasible range.
        without_range: The direct chain's damping and dead zone.
    """

    velocity_mps: Array
    target_damping_ns_per_m: float
    with_converter: EmulationCurve
    without_converter: EmulationCurve
    ideal_force_n: Array
    ideal_power_w: Array
    with_range: EmulationRange
    without_range: EmulationRange


def dead_zone_sweep(
    velocity_mps: npt.ArrayLike, params: PowerChainParams, target_damping_ns_per_m: float
) -> DeadZoneSweep:
    """The dead zone over a damper-velocity sweep, with and without the boost converter.

    Args:
        velocity_mps: Damper velocities (m/s), >= 0.
        params: The chain (``converter_enabled`` is overridden both ways).
        target_damping_ns_per_m: Damping the converter emulates (N·s/m).

    Returns:
        The sweep.
    """
    v = np.atleast_1d(np.asarray(velocity_mps, dtype=np.float64))
    if np.any(v < 0.0) or not np.all(np.isfinite(v)):
        raise PowerChainError("sweep velocities must be finite and >= 0 (m/s)")
    on = params.replace(converter_enabled=True)
    off = params.replace(converter_enabled=False)
    c = float(target_damping_ns_per_m)
    return DeadZoneSweep(
        v,
        c,
        emulation_curve(v, on, c),
        emulation_curve(v, off, c),
        c * v,
        c * v * v,
        emulation_range(on, c),
        emulation_range(off, c),
    )


class EmulationDutyController:
    """Duty law for the switched model that emulates F = c·dz(v): feed-forward and feedback.

    At the start of every PWM period: the target current i* = c·dz(|v|)/K at the velocity
    of the period's middle, the duty at which the averaged boost draws i* at
    V_in = R_in·i* (feed-forward), plus a proportional correction on the measured machine
    current (the switched model's first state, the coil current).

    Args:
        params: The chain (with the converter).
        damping_ns_per_m: Damping to emulate (clamped as in :func:`emulation_range`).
        velocity: Damper velocity as a function of time, v_d(t_s) (m/s).
        feedback_per_a: Duty change per ampere of current error.
    """

    def __init__(
        self,
        params: PowerChainParams,
        damping_ns_per_m: float,
        velocity: Callable[[float], float],
        feedback_per_a: float = 0.05,
    ) -> None:
        if not params.converter_enabled:
            raise PowerChainError("the duty controller needs the converter (converter_enabled)")
        self.params = params
        self.range = emulation_range(params, damping_ns_per_m)
        self.velocity = velocity
        self.feedback_per_a = require_non_negative("feedback_per_a", feedback_per_a)

    def target_current_a(self, velocity_mps: float) -> float:
        """The machine current the law asks for at a velocity (A)."""
        rng = self.range
        k = self.params.machine.machine_constant_n_per_a
        return rng.damping_ns_per_m * max(abs(velocity_mps) - rng.dead_band_mps, 0.0) / k

    def __call__(self, t_s: float, state: Array) -> float:
        """Duty for the PWM period that starts at t_s, given the circuit state then."""
        p = self.params
        boost = p.boost
        speed = self.velocity(t_s + 0.5 * boost.period_s)
        i_t = self.target_current_a(speed)
        if i_t <= 0.0:
            return self.range.low_velocity_duty
        flows = boost_flows(p, np.array([abs(speed)]), np.array([i_t]))
        d = float(flows.duty[0]) if bool(flows.feasible[0]) else 0.0
        d += self.feedback_per_a * (i_t - abs(float(state[0])))
        return min(max(d, 0.0), boost.max_duty)
