"""Averaged model of the boost stage and of the chain, in continuous and discontinuous conduction.

Over one PWM period the filter and output capacitors hold the input voltage V_in and the
output voltage V_out nearly constant, so the inductor current is piecewise exponential:

    on  (0 < t < D·T):        L·di/dt = V_in − (R_L + R_sw)·i
    off (D·T < t < T):        L·di/dt = V_in − V_D − V_out − (R_L + R_D)·i   (diode on)
    idle (DCM, i = 0):        the diode blocks until the next period

:func:`boost_average` solves that periodic steady state *exactly* (closed form, no
small-ripple approximation), in continuous conduction (the current never reaches zero) or
discontinuous conduction (it does, within the off interval), and integrates the current and
its square over the period. The averages therefore satisfy the energy identity

    V_in·I_in = R_L·⟨i²⟩ + R_sw·⟨i_sw²⟩ + V_D·⟨i_D⟩ + R_D·⟨i_D²⟩ + V_out·⟨i_D⟩

exactly, which is what lets the chain's energy balance close. Everything is vectorised
over numpy arrays (one element per physics sample), so that a block costs a few hundred
microseconds.

:func:`duty_for_input_current` inverts it: the duty cycle at which the boost input draws
a given mean current at a given input voltage (the resistor emulation of the damper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq

from boost_converter_node.components import (
    BatteryParams,
    BoostParams,
    ResistorLoad,
    is_battery,
)
from boost_converter_node.errors import PowerChainError, require_duty

Array = npt.NDArray[np.float64]

_SERIES_X = 1.0e-2


def _g1(x: Array) -> Array:
    """(1 − e^−x)/x, stable at small x."""
    xs = np.where(x < _SERIES_X, 1.0, x)
    direct = -np.expm1(-xs) / xs
    series = 1.0 - x / 2.0 + x * x / 6.0 - x**3 / 24.0
    return np.where(x < _SERIES_X, series, direct)


def _g2(x: Array) -> Array:
    """(x − 1 + e^−x)/x², stable at small x."""
    xs = np.where(x < _SERIES_X, 1.0, x)
    direct = (xs + np.expm1(-xs)) / (xs * xs)
    series = 0.5 - x / 6.0 + x * x / 24.0 - x**3 / 120.0
    return np.where(x < _SERIES_X, series, direct)


def _h3(x: Array) -> Array:
    """3·(x − 2(1 − e^−x) + (1 − e^−2x)/2)/x³, stable at small x (→ 1)."""
    xs = np.where(x < _SERIES_X, 1.0, x)
    direct = 3.0 * (xs + 2.0 * np.expm1(-xs) - 0.5 * np.expm1(-2.0 * xs)) / xs**3
    series = 1.0 - 0.75 * x + 0.35 * x * x - x**3 / 8.0
    return np.where(x < _SERIES_X, series, direct)


@dataclass(frozen=True)
class BoostAverage:
    """Period averages of the boost stage (arrays, one element per operating point).

    Attributes:
        duty: Duty cycle D.
        input_current_a: Mean inductor (= input) current (A).
        switch_current_a: Mean switch current (A).
        diode_current_a: Mean diode (= output) current (A).
        peak_current_a: Largest inductor current (A).
        valley_current_a: Smallest inductor current (A), 0 in DCM.
        ccm: True in continuous conduction.
        inductor_loss_w: R_L·⟨i²⟩ (W).
        switch_loss_w: R_sw·⟨i_sw²⟩ (W).
        diode_loss_w: V_D·⟨i_D⟩ + R_D·⟨i_D²⟩ (W).
        input_voltage_v: V_in (V).
        output_voltage_v: V_out (V).
    """

    duty: Array
    input_current_a: Array
    switch_current_a: Array
    diode_current_a: Array
    peak_current_a: Array
    valley_current_a: Array
    ccm: npt.NDArray[np.bool_]
    inductor_loss_w: Array
    switch_loss_w: Array
    diode_loss_w: Array
    input_voltage_v: Array
    output_voltage_v: Array

    @property
    def input_power_w(self) -> Array:
        """V_in·I_in (W)."""
        return self.input_voltage_v * self.input_current_a

    @property
    def output_power_w(self) -> Array:
        """V_out·⟨i_D⟩ (W)."""
        return self.output_voltage_v * self.diode_current_a

    @property
    def loss_w(self) -> Array:
        """All conduction losses of the stage (W)."""
        return self.inductor_loss_w + self.switch_loss_w + self.diode_loss_w


def _conduction(
    d: Array, v_in: Array, v2: Array, boost: BoostParams
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """Valley and peak current, on and off time, ∫i dt on and off (the cheap part)."""
    period = boost.period_s
    ind = boost.inductance_h
    r1 = boost.on_path_resistance_ohm
    r2 = boost.off_path_resistance_ohm
    t1 = d * period
    t2 = period - t1
    x1n = t1 * (-r1 / ind)
    x2n = t2 * (-r2 / ind)
    em1 = np.expm1(x1n)
    em2 = np.expm1(x2n)
    c1 = v_in * (-em1 / r1)
    c2 = v2 * (-em2 / r2)
    lead = c1 * (1.0 + em2) + c2
    # Periodic CCM valley; a negative one means the current reaches zero: DCM, valley 0.
    i0 = np.maximum(lead / -np.expm1(x1n + x2n), 0.0)
    i1 = i0 * (1.0 + em1) + c1
    # Off interval: until the current would cross zero (DCM), at most the whole off time.
    y = i1 * (r2 / np.maximum(-v2, 1e-300))
    t_off = np.minimum(np.log1p(y) * (ind / r2), t2)
    q1 = (v_in * t1 - ind * (i1 - i0)) / r1
    q2 = (v2 * t_off - ind * (i0 - i1)) / r2
    return i0, i1, t1, t_off, q1, q2


def _square_integral(
    i_start: Array, i_end: Array, q: Array, drive_v: Array, r: float, ind: float
) -> Array:
    """∫i² dt of L·di/dt = V − R·i over an interval, from its charge and end currents.

    Multiplying the equation by i and integrating: V·∫i dt = R·∫i² dt + L·(i_end² − i_start²)/2.
    """
    return (drive_v * q - 0.5 * ind * (i_end * i_end - i_start * i_start)) / r


def boost_average(
    duty: npt.ArrayLike,
    input_voltage_v: npt.ArrayLike,
    output_voltage_v: npt.ArrayLike,
    boost: BoostParams,
) -> BoostAverage:
    """Exact periodic steady state of the boost stage at constant V_in and V_out.

    Args:
        duty: Duty cycle(s) in [0, 1).
        input_voltage_v: Input (filter capacitor) voltage(s) >= 0 (V).
        output_voltage_v: Output voltage(s) (V).
        boost: The boost stage.

    Returns:
        The period averages, broadcast over the inputs.
    """
    d, v_in, v_out = np.broadcast_arrays(
        np.asarray(duty, dtype=np.float64),
        np.maximum(np.asarray(input_voltage_v, dtype=np.float64), 0.0),
        np.asarray(output_voltage_v, dtype=np.float64),
    )
    vd = boost.diode.forward_voltage_v
    v2 = v_in - vd - v_out
    i0, i1, _, _, q1, q2 = _conduction(d, v_in, v2, boost)
    ind = boost.inductance_h
    s1 = np.maximum(_square_integral(i0, i1, q1, v_in, boost.on_path_resistance_ohm, ind), 0.0)
    s2 = np.maximum(_square_integral(i1, i0, q2, v2, boost.off_path_resistance_ohm, ind), 0.0)
    period = boost.period_s
    return BoostAverage(
        duty=d,
        input_current_a=(q1 + q2) / period,
        switch_current_a=q1 / period,
        diode_current_a=q2 / period,
        peak_current_a=i1,
        valley_current_a=i0,
        ccm=i0 > 0.0,
        inductor_loss_w=boost.inductor_resistance_ohm * (s1 + s2) / period,
        switch_loss_w=boost.switch_resistance_ohm * s1 / period,
        diode_loss_w=(vd * q2 + boost.diode.on_resistance_ohm * s2) / period,
        input_voltage_v=v_in,
        output_voltage_v=v_out,
    )


def direct_current_a(
    input_voltage_v: npt.ArrayLike, output_voltage_v: npt.ArrayLike, boost: BoostParams
) -> Array:
    """Current through inductor and diode with the switch never closed (D = 0) (A)."""
    v2 = (
        np.asarray(input_voltage_v, dtype=np.float64)
        - boost.diode.forward_voltage_v
        - np.asarray(output_voltage_v, dtype=np.float64)
    )
    return np.maximum(v2, 0.0) / boost.off_path_resistance_ohm


def duty_for_input_current(
    input_current_a: npt.ArrayLike,
    input_voltage_v: npt.ArrayLike,
    output_voltage_v: npt.ArrayLike,
    boost: BoostParams,
    iterations: int = 4,
) -> tuple[Array, npt.NDArray[np.bool_]]:
    """Duty cycle at which the boost input draws a given mean current (inverse of the model).

    Started from the closed forms of the lossless DCM (D² = 2·L·I·(V_o' − V_in)/(V_in·T·V_o'),
    V_o' = V_out + V_D) and of the resistive CCM, then a fixed-point iteration on the exact
    model that uses, at each iterate, the update of the mode it is in: in CCM the
    period's volt-second balance V_in − (1 − D)·V_o' = (R_L + R_sw·(1 − σ) + R_D·σ)·I
    (σ = ⟨i_D⟩/⟨i⟩ from the iterate; nearly linear in D), in DCM the power law I ∝ D^p
    (p = 2 without losses; estimated from the iterates).

    Args:
        input_current_a: Target mean input current(s) >= 0 (A).
        input_voltage_v: Input voltage(s) >= 0 (V).
        output_voltage_v: Output voltage(s) (V).
        boost: The boost stage.
        iterations: Fixed-point steps.

    Returns:
        (duty, needs_negative): the duty in [0, 1) (not limited to D_max: compare it with
        ``boost.max_duty``), and a mask of the points where even D = 0 lets more current
        through than asked (a boost cannot buck; D is 0 there).
    """
    i_t, v_in, v_out = np.broadcast_arrays(
        np.maximum(np.asarray(input_current_a, dtype=np.float64), 0.0),
        np.maximum(np.asarray(input_voltage_v, dtype=np.float64), 0.0),
        np.asarray(output_voltage_v, dtype=np.float64),
    )
    period = boost.period_s
    ind = boost.inductance_h
    r_l = boost.inductor_resistance_ohm
    r_sw = boost.switch_resistance_ohm
    r_d = boost.diode.on_resistance_ohm
    v_oe = np.maximum(v_out + boost.diode.forward_voltage_v, 1e-12)
    v2 = v_in - v_oe
    d_hi = 1.0 - 1e-9
    # Closed-form starts: lossless DCM, and CCM with the resistances (σ = 1 − D).
    frac = np.clip(-v2 / v_oe, 0.0, 1.0)
    d_dcm = np.sqrt(2.0 * ind * i_t * frac / (np.maximum(v_in, 1e-12) * period))
    denom = np.maximum(v_oe - i_t * (r_sw - r_d), 1e-12)
    d_ccm = (i_t * (r_l + r_d) - v2) / denom
    d = np.clip(np.where(d_ccm > 0.0, np.minimum(d_dcm, d_ccm), d_dcm), 0.0, d_hi)
    i_safe = np.maximum(i_t, 1e-300)
    p = np.full_like(d, 2.0)
    prev_d = np.zeros_like(d)
    prev_i = np.zeros_like(d)
    for k in range(iterations):
        i0, _, _, _, q1, q2 = _conduction(d, v_in, v2, boost)
        q = np.maximum(q1 + q2, 1e-300)
        i_in = q * (1.0 / period)
        sigma = q2 / q
        d_ccm = 1.0 - (v_in - (r_l + r_sw * (1.0 - sigma) + r_d * sigma) * i_t) / v_oe
        if k > 0:
            log_d = np.log(np.maximum(d, 1e-300) / np.maximum(prev_d, 1e-300))
            ok = np.abs(log_d) > 1e-9
            slope = np.log(i_in / np.maximum(prev_i, 1e-300)) / np.where(ok, log_d, 1.0)
            p = np.where(ok & (slope > 1.0) & (slope < 3.0), slope, p)
        d_dcm = d * (i_safe / i_in) ** (1.0 / p)
        prev_d, prev_i = d, i_in
        d = np.clip(np.where(i0 > 0.0, d_ccm, d_dcm), 0.0, d_hi)
    direct = direct_current_a(v_in, v_out, boost)
    needs_negative = direct > i_t
    active = (i_t > 0.0) & (v_in > 0.0)
    duty = np.where(active & ~needs_negative, d, 0.0)
    return duty, needs_negative & active


def low_current_input_resistance_ohm(duty: float, boost: BoostParams) -> float:
    """Input resistance V_in/I_in of the boost in DCM as V_in → 0 (Ω).

    The limit of the exact model: L/(D²·T·g2(x)), x = (R_L + R_sw)·D·T/L, which is the
    familiar 2·L·f/D² for a lossless inductor. At a fixed duty cycle the DCM boost input
    is a resistor at low voltage; at the highest duty cycle this is the smallest input
    resistance, and so the largest damping, the converter can emulate down to the dead band.

    Args:
        duty: Duty cycle in (0, 1).
        boost: The boost stage.

    Returns:
        The input resistance (Ω).
    """
    d = require_duty("duty", duty)
    if d <= 0.0:
        raise PowerChainError(f"duty must be > 0 for a finite input resistance, got {duty!r}")
    t1 = d * boost.period_s
    x = boost.on_path_resistance_ohm * t1 / boost.inductance_h
    g2 = float(_g2(np.asarray(x)))
    return boost.inductance_h / (d * d * boost.period_s * g2)


@dataclass(frozen=True)
class ChainOperatingPoint:
    """Averaged steady state of source, rectifier, filter, boost and load at a constant EMF.

    Attributes:
        emf_v: Source EMF magnitude (V).
        duty: Duty cycle (0 without a boost stage).
        source_current_a: Mean rectified source current (A).
        rectified_voltage_v: Filter capacitor voltage (V).
        output_voltage_v: Load (battery terminal) voltage (V).
        output_current_a: Mean load current (A).
        source_power_w: EMF·current (W).
        source_loss_w: Source (coil) resistance loss (W).
        rectifier_loss_w: Bridge diode loss (W).
        switch_loss_w: Boost switch loss (W).
        converter_loss_w: Boost inductor and diode loss (W).
        load_power_w: Power into the load terminals (W).
        battery_internal_loss_w: Battery internal loss (W), 0 for a resistor.
        battery_power_w: Power into the battery's OCV (W), 0 for a resistor.
        ccm: Continuous conduction of the boost stage.
    """

    emf_v: float
    duty: float
    source_current_a: float
    rectified_voltage_v: float
    output_voltage_v: float
    output_current_a: float
    source_power_w: float
    source_loss_w: float
    rectifier_loss_w: float
    switch_loss_w: float
    converter_loss_w: float
    load_power_w: float
    battery_internal_loss_w: float
    battery_power_w: float
    ccm: bool


def chain_operating_point(
    emf_v: float,
    source_resistance_ohm: float,
    bridge_drop_v: float,
    bridge_resistance_ohm: float,
    load: BatteryParams | ResistorLoad,
    boost: BoostParams | None = None,
    duty: float = 0.0,
) -> ChainOperatingPoint:
    """Averaged steady state of the chain at a constant EMF (and duty cycle).

    Solves the filter-capacitor voltage V_in at which the source current
    (|e| − 2·V_f − V_in)/(R_s + 2·R_on) equals what the boost (or the load) draws, with
    the output voltage consistent with the load.

    Args:
        emf_v: Source EMF (V); its magnitude is used (the bridge rectifies).
        source_resistance_ohm: Source (coil) resistance (Ω).
        bridge_drop_v: Knee voltage of the two conducting diodes (V).
        bridge_resistance_ohm: Resistance of the two conducting diodes (Ω).
        load: Battery or resistor.
        boost: Boost stage, or None for the load straight across the filter capacitor.
        duty: Duty cycle of the boost stage in [0, 1).

    Returns:
        The operating point.
    """
    e = abs(float(emf_v))
    r_src = source_resistance_ohm + bridge_resistance_ohm
    battery = is_battery(load)
    v_max = max(e - bridge_drop_v, 0.0)

    def source_current(v_in: float) -> float:
        return max(e - bridge_drop_v - v_in, 0.0) / r_src

    if boost is None:
        if battery:
            assert isinstance(load, BatteryParams)
            i = max(v_max - load.open_circuit_voltage_v, 0.0) / (
                r_src + load.internal_resistance_ohm
            )
            v_o = load.open_circuit_voltage_v + load.internal_resistance_ohm * i
            internal = load.internal_resistance_ohm * i * i
            stored = load.open_circuit_voltage_v * i
        else:
            assert isinstance(load, ResistorLoad)
            i = v_max / (r_src + load.resistance_ohm)
            v_o = load.resistance_ohm * i
            internal = stored = 0.0
        return ChainOperatingPoint(
            e,
            0.0,
            i,
            v_o,
            v_o,
            i,
            e * i,
            source_resistance_ohm * i * i,
            bridge_drop_v * i + bridge_resistance_ohm * i * i,
            0.0,
            0.0,
            v_o * i,
            internal,
            stored,
            False,
        )

    d = require_duty("duty", duty)

    def output_voltage(v_in: float) -> float:
        # The load voltage at which the diode current feeds the load.
        if battery:
            assert isinstance(load, BatteryParams)
            v_oc, r_b = load.open_circuit_voltage_v, load.internal_resistance_ohm

            def g(v_o: float) -> float:
                i_d = float(boost_average(d, v_in, v_o, boost).diode_current_a)
                return v_oc + r_b * i_d - v_o

            hi = v_oc + r_b * float(boost_average(d, v_in, v_oc, boost).diode_current_a)
            if g(hi) >= 0.0 or hi <= v_oc:
                return hi
            return float(brentq(g, v_oc, hi, xtol=1e-12, rtol=1e-12))
        assert isinstance(load, ResistorLoad)
        r_l = load.resistance_ohm

        def g_r(v_o: float) -> float:
            return r_l * float(boost_average(d, v_in, v_o, boost).diode_current_a) - v_o

        hi = max(v_in / max(1.0 - d, 1e-6), v_in) * 10.0 + 10.0
        while g_r(hi) > 0.0:
            hi *= 2.0
        return float(brentq(g_r, 0.0, hi, xtol=1e-12, rtol=1e-12))

    def mismatch(v_in: float) -> float:
        v_o = output_voltage(v_in)
        return source_current(v_in) - float(boost_average(d, v_in, v_o, boost).input_current_a)

    if v_max <= 0.0 or mismatch(v_max * (1.0 - 1e-12)) >= 0.0:
        v_in = v_max
    else:
        v_in = float(brentq(mismatch, 0.0, v_max, xtol=1e-13, rtol=1e-13))
    v_o = output_voltage(v_in)
    avg = boost_average(d, v_in, v_o, boost)
    i = source_current(v_in)
    i_d = float(avg.diode_current_a)
    if battery:
        assert isinstance(load, BatteryParams)
        internal = load.internal_resistance_ohm * i_d * i_d
        stored = load.open_circuit_voltage_v * i_d
    else:
        internal = stored = 0.0
    return ChainOperatingPoint(
        e,
        d,
        i,
        v_in,
        v_o,
        i_d,
        e * i,
        source_resistance_ohm * i * i,
        bridge_drop_v * i + bridge_resistance_ohm * i * i,
        float(avg.switch_loss_w),
        float(avg.inductor_loss_w + avg.diode_loss_w),
        v_o * i_d,
        internal,
        stored,
        bool(avg.ccm),
    )
