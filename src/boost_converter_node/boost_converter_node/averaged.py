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


def _g2(x: Array) -> Array:
    """(x − 1 + e^−x)/x², stable at small x."""
    xs = np.where(x < _SERIES_X, 1.0, x)
    direct = (xs + np.expm1(-xs)) / (xs * xs)
    series = 0.5 - x / 6.0 + x * x / 24.0 - x**3 / 120.0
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


class _Stage:
    """The boost stage at fixed V_in and V_out, with the per-point constants precomputed."""

    def __init__(self, v_in: Array, v_out: Array, boost: BoostParams) -> None:
        self.boost = boost
        self.period = boost.period_s
        self.ind = boost.inductance_h
        self.r1 = boost.on_path_resistance_ohm
        self.r2 = boost.off_path_resistance_ohm
        self.v_in = v_in
        self.v_out = v_out
        self.v2 = v_in - boost.diode.forward_voltage_v - v_out
        self.k1 = -self.period * self.r1 / self.ind
        self.k2 = -self.period * self.r2 / self.ind
        self.c1_per = v_in * (-1.0 / self.r1)
        self.c2_per = self.v2 * (-1.0 / self.r2)
        self.y_per = self.r2 / np.maximum(-self.v2, 1e-300)

    def conduction(self, d: Array) -> tuple[Array, Array, Array, Array, Array]:
        """Valley and peak current, off time, ∫i dt on and off, over one period at duty d.

        On:  i = i0·e^−x + (V_in/R1)·(1 − e^−x);  off: from the peak towards (V2/R2) < 0.
        The valley i0 is the periodic (CCM) one, or 0 when that would be negative (DCM:
        the current reaches zero within the off interval, which then ends early).
        """
        x1n = d * self.k1
        x2n = self.k2 - x1n * (self.k2 / self.k1)
        em1 = np.expm1(x1n)
        em2 = np.expm1(x2n)
        c1 = self.c1_per * em1
        lead = c1 + c1 * em2 + self.c2_per * em2
        i0 = np.maximum(lead / -np.expm1(x1n + x2n), 0.0)
        i1 = i0 + i0 * em1 + c1
        di = i1 - i0
        t1 = d * self.period
        t_off = np.minimum(np.log1p(i1 * self.y_per) * (self.ind / self.r2), self.period - t1)
        q1 = (self.v_in * t1 - self.ind * di) / self.r1
        q2 = (self.v2 * t_off + self.ind * di) / self.r2
        return i0, i1, t_off, q1, q2

    def average(self, d: Array) -> BoostAverage:
        """Period averages at duty d (the losses from ∫i² by the period's energy identity)."""
        i0, i1, _, q1, q2 = self.conduction(d)
        return self._average(d, i0, i1, q1, q2)

    def _average(self, d: Array, i0: Array, i1: Array, q1: Array, q2: Array) -> BoostAverage:
        # Multiplying L·di/dt = V − R·i by i and integrating over an interval:
        # V·∫i dt = R·∫i² dt + L·(i_end² − i_start²)/2.
        half_l_dsq = 0.5 * self.ind * (i1 * i1 - i0 * i0)
        s1 = np.maximum((self.v_in * q1 - half_l_dsq) / self.r1, 0.0)
        s2 = np.maximum((self.v2 * q2 + half_l_dsq) / self.r2, 0.0)
        b = self.boost
        inv_t = 1.0 / self.period
        return BoostAverage(
            duty=d,
            input_current_a=(q1 + q2) * inv_t,
            switch_current_a=q1 * inv_t,
            diode_current_a=q2 * inv_t,
            peak_current_a=i1,
            valley_current_a=i0,
            ccm=i0 > 0.0,
            inductor_loss_w=b.inductor_resistance_ohm * inv_t * (s1 + s2),
            switch_loss_w=b.switch_resistance_ohm * inv_t * s1,
            diode_loss_w=(b.diode.forward_voltage_v * q2 + b.diode.on_resistance_ohm * s2) * inv_t,
            input_voltage_v=self.v_in,
            output_voltage_v=self.v_out,
        )

    def solve(
        self, i_t: Array, iterations: int, start: Array | None = None
    ) -> tuple[BoostAverage, npt.NDArray[np.bool_]]:
        """The duty at which the input draws i_t; the averages there; where D < 0 is needed."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self._solve(i_t, iterations, start)

    def _solve(
        self, i_t: Array, iterations: int, start: Array | None
    ) -> tuple[BoostAverage, npt.NDArray[np.bool_]]:
        b = self.boost
        r_l = b.inductor_resistance_ohm
        r_sw = b.switch_resistance_ohm
        r_d = b.diode.on_resistance_ohm
        inv_v_oe = 1.0 / np.maximum(self.v_out + b.diode.forward_voltage_v, 1e-12)
        v2 = self.v2
        d_hi = 1.0 - 1e-9
        # Closed-form starts: lossless DCM, and CCM with the resistances (σ = 1 − D).
        frac = np.minimum(np.maximum(-v2 * inv_v_oe, 0.0), 1.0)
        d_dcm = np.sqrt((2.0 * self.ind / self.period) * i_t * frac / self.v_in)
        d_ccm = (i_t * (r_l + r_d) - v2) / np.maximum(
            self.v_out + b.diode.forward_voltage_v - i_t * (r_sw - r_d), 1e-12
        )
        d = np.where(d_ccm > 0.0, np.minimum(d_dcm, d_ccm), d_dcm)
        if start is not None:
            d = np.where(start > 0.0, start, d)
        d = np.minimum(np.where(np.isfinite(d), d, 0.0), d_hi)
        # CCM update: V_in − (1 − D)·V_o' = (R_L + R_sw·(1 − σ) + R_D·σ)·I, σ = ⟨i_D⟩/⟨i⟩.
        ccm0 = 1.0 - (self.v_in - (r_l + r_sw) * i_t) * inv_v_oe
        ccm1 = (r_d - r_sw) * inv_v_oe * i_t
        target_q = i_t * self.period
        p_inv: Array | float = 0.5
        prev_d = prev_q = None
        for _ in range(iterations):
            i0, _, _, q1, q2 = self.conduction(d)
            q = q1 + q2
            if prev_d is not None and prev_q is not None:
                # DCM: I ∝ D^p (p = 2 without losses); p from the last two iterates.
                log_d = np.log(d / prev_d)
                slope_inv = log_d / np.log(q / prev_q)
                good = (slope_inv > 1.0 / 3.0) & (slope_inv < 1.0) & (np.abs(log_d) > 1e-9)
                p_inv = np.where(good, slope_inv, p_inv)
            prev_d, prev_q = d, q
            d_new = np.where(i0 > 0.0, ccm0 + ccm1 * (q2 / q), d * (target_q / q) ** p_inv)
            d = np.minimum(np.maximum(np.where(np.isfinite(d_new), d_new, d), 0.0), d_hi)
        needs_negative = np.maximum(v2, 0.0) > i_t * self.r2
        active = (i_t > 0.0) & (self.v_in > 0.0)
        d = np.where(active & ~needs_negative, d, 0.0)
        i0, i1, _, q1, q2 = self.conduction(d)
        return self._average(d, i0, i1, q1, q2), needs_negative & active


def _stage(
    input_voltage_v: npt.ArrayLike,
    output_voltage_v: npt.ArrayLike,
    boost: BoostParams,
    *more: npt.ArrayLike,
) -> tuple[_Stage, list[Array]]:
    arrays = np.broadcast_arrays(
        np.maximum(np.asarray(input_voltage_v, dtype=np.float64), 0.0),
        np.asarray(output_voltage_v, dtype=np.float64),
        *(np.asarray(m, dtype=np.float64) for m in more),
    )
    return _Stage(arrays[0], arrays[1], boost), list(arrays[2:])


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

    Raises:
        PowerChainError: If a duty cycle lies outside [0, 1).
    """
    stage, (d,) = _stage(input_voltage_v, output_voltage_v, boost, duty)
    if not np.all((d >= 0.0) & (d < 1.0)):
        bad = d[~((d >= 0.0) & (d < 1.0))].reshape(-1)[0]
        raise PowerChainError(f"duty must lie in [0, 1), got {float(bad)!r}")
    return stage.average(d)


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


def boost_at_input_current(
    input_current_a: npt.ArrayLike,
    input_voltage_v: npt.ArrayLike,
    output_voltage_v: npt.ArrayLike,
    boost: BoostParams,
    iterations: int = 4,
    start: npt.ArrayLike | None = None,
) -> tuple[BoostAverage, npt.NDArray[np.bool_]]:
    """The boost stage at the duty cycle where its input draws a given mean current.

    The inversion of :func:`boost_average`: started from the closed forms of the lossless
    DCM (D² = 2·L·I·(V_o' − V_in)/(V_in·T·V_o'), V_o' = V_out + V_D) and of the resistive
    CCM, then a fixed-point iteration on the exact model with, at each iterate, the update
    of the mode it is in: in CCM the period's volt-second balance
    V_in − (1 − D)·V_o' = (R_L + R_sw·(1 − σ) + R_D·σ)·I (σ = ⟨i_D⟩/⟨i⟩ from the iterate,
    nearly linear in D), in DCM the power law I ∝ D^p (p = 2 without losses, estimated
    from the iterates). Four steps reach ~1e-7 relative for practical stages.

    Args:
        input_current_a: Target mean input current(s) >= 0 (A).
        input_voltage_v: Input voltage(s) >= 0 (V).
        output_voltage_v: Output voltage(s) (V).
        boost: The boost stage.
        iterations: Fixed-point steps.
        start: Duty cycle(s) to start from (e.g. a previous solution), instead of the
            closed forms.

    Returns:
        (averages, needs_negative): the averages at the duty found (``duty`` in [0, 1),
        not limited to D_max: compare with ``boost.max_duty``), and a mask of the points
        where even D = 0 lets more current through than asked (a boost cannot buck; D is
        0 there).
    """
    stage, (i_t,) = _stage(input_voltage_v, output_voltage_v, boost, input_current_a)
    d0 = None if start is None else np.broadcast_to(np.asarray(start, dtype=np.float64), i_t.shape)
    return stage.solve(np.maximum(i_t, 0.0), iterations, d0)


def duty_for_input_current(
    input_current_a: npt.ArrayLike,
    input_voltage_v: npt.ArrayLike,
    output_voltage_v: npt.ArrayLike,
    boost: BoostParams,
    iterations: int = 4,
) -> tuple[Array, npt.NDArray[np.bool_]]:
    """Duty cycle at which the boost input draws a given mean current.

    See :func:`boost_at_input_current`.

    Returns:
        (duty, needs_negative).
    """
    avg, neg = boost_at_input_current(
        input_current_a, input_voltage_v, output_voltage_v, boost, iterations
    )
    return avg.duty, neg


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
