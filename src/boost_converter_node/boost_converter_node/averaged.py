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

import dataclasses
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


# ---------------------------------------------------------------------------- duty solve
#
# The inversion below runs twice per exchange block of the node, on ~20-50 points, where
# numpy's cost is per call (~0.3 µs), not per element. It evaluates exactly the operations
# of the model above (same operands in the same order, hence the same floating-point
# results), in fewer and cheaper calls:
#
# * constants are 0-d arrays, computed once per stage (ufuncs take those faster than
#   Python floats or numpy scalars); no (k, 1) columns either: broadcasting one over rows
#   costs more than a call per row;
# * results go to preallocated rows (``out=``), the three expm1 share one call;
# * what depends on the duty and V_in only (not V_out) is kept: the chain's second solve
#   starts at the first one's duties and reuses it;
# * np.where becomes np.copyto(..., where=), or nothing when its mask is uniform.
#
# Transcendental functions stay numpy's: its SIMD results differ from libm's (``math``) by
# an ulp at times, but not with an element's position in an array, so stacking is safe.


def _c(x: float) -> Array:
    """A constant as a 0-d array."""
    return np.array(x, dtype=np.float64)


class DutySolverConstants:
    """Per-stage constants of the duty inversion, computed once per BoostParams.

    Args:
        boost: The boost stage.
    """

    def __init__(self, boost: BoostParams) -> None:
        period = boost.period_s
        ind = boost.inductance_h
        r1 = boost.on_path_resistance_ohm
        r2 = boost.off_path_resistance_ohm
        r_l = boost.inductor_resistance_ohm
        r_sw = boost.switch_resistance_ohm
        r_d = boost.diode.on_resistance_ohm
        vf = boost.diode.forward_voltage_v
        k1 = -period * r1 / ind
        k2 = -period * r2 / ind
        inv_t = 1.0 / period
        self.boost = boost
        self.zero = _c(0.0)
        self.one = _c(1.0)
        self.half = 0.5  # a Python float: ``x ** 0.5`` is numpy's sqrt fast path, as it was
        self.third = _c(1.0 / 3.0)
        self.tiny_log = _c(1e-9)
        self.d_hi = _c(1.0 - 1e-9)
        self.tiny_v2 = _c(1e-300)
        self.tiny_voe = _c(1e-12)
        self.vf = _c(vf)
        self.r1 = _c(r1)
        self.r2 = _c(r2)
        self.r_d = _c(r_d)
        self.k1 = _c(k1)
        self.k2 = _c(k2)
        self.k2_over_k1 = _c(k2 / k1)
        self.period = _c(period)
        self.ind = _c(ind)
        self.l_over_r2 = _c(ind / r2)
        self.neg_inv_r1 = _c(-1.0 / r1)
        self.neg_inv_r2 = _c(-1.0 / r2)
        self.two_l_over_t = _c(2.0 * ind / period)
        self.r_l_plus_r_d = _c(r_l + r_d)
        self.r_sw_minus_r_d = _c(r_sw - r_d)
        self.r_l_plus_r_sw = _c(r_l + r_sw)
        self.r_d_minus_r_sw = _c(r_d - r_sw)
        self.inv_t = _c(inv_t)
        self.half_l = _c(0.5 * ind)
        self.r_l_inv_t = _c(r_l * inv_t)
        self.r_sw_inv_t = _c(r_sw * inv_t)


_mul = np.multiply
_add = np.add
_sub = np.subtract
_div = np.divide
_max = np.maximum  # out= by keyword: numpy deprecates a positional one for these two
_min = np.minimum
try:  # the C functions behind np.copyto and np.count_nonzero, without their Python wrappers
    from numpy._core.multiarray import copyto as _copyto
    from numpy._core.multiarray import count_nonzero as _count
except ImportError:  # pragma: no cover - another numpy layout
    _copyto = np.copyto
    _count = np.count_nonzero
_expm1 = np.expm1
_log1p = np.log1p
_neg = np.negative
_gt = np.greater
_and = np.logical_and
_not = np.logical_not
_isfinite = np.isfinite
_fmax = np.fmax


class _Terms:
    """Rows of what a conduction period needs that depends on the duty and V_in only.

    All views are made once: indexing an array costs about as much as a small ufunc call.
    """

    __slots__ = (
        "all",
        "c1_vt1",
        "em1",
        "em2",
        "expm1_in",
        "lead0",
        "ne3",
        "x1",
        "x1_t1",
        "x2",
        "x3",
    )

    def __init__(self, n: int) -> None:
        x = np.empty((4, n))  # x2, x1 + x2, x1, t1; then e^x − 1 of the first three in place
        self.expm1_in = x[0:3]
        self.x1_t1 = x[2:4]
        self.x2, self.x3, self.x1 = x[0], x[1], x[2]
        self.em2, self.ne3, self.em1 = x[0], x[1], x[2]  # ne3: −(e^(x1 + x2) − 1)
        c1_vt1 = np.empty((2, n))  # c1, V_in·t1
        self.c1_vt1 = c1_vt1
        w = np.empty((3, n))  # x2, T − t1 (then x2 moves to x[0]), lead0
        self.lead0 = w[2]
        # (toff_max, em1, em2, ne3, c1, lead0, vt1, and [x2, T − t1])
        self.all = (w[1], x[2], x[0], x[1], c1_vt1[0], w[2], c1_vt1[1], w[0:2], w[0])


class _Pair:
    """A (k, n) array and its rows (made once)."""

    __slots__ = ("a", "r0", "r1", "r2", "r12")

    def __init__(self, n: int, k: int = 2) -> None:
        self.a = np.empty((k, n))
        self.r0, self.r1 = self.a[0], self.a[1]
        self.r2 = self.a[2] if k > 2 else self.a[1]
        self.r12 = self.a[1:3]


class DutySolver:
    """The duty inversion on n points (1-D arrays), with its work arrays.

    The work arrays are reused from call to call: what a solve gives is valid until the
    next :meth:`set_points` or solve into the same slot. Two slots hold two solutions of
    the same points (the chain's solve at the lossless output voltage, and its warm
    restart at the corrected one, which reuses the first one's duty terms).

    Args:
        c: The stage's constants.
        n: Number of points.
    """

    def __init__(self, c: DutySolverConstants, n: int) -> None:
        self.c = c
        self.n = n
        e = np.empty
        b = e((10, n), dtype=bool)
        # points (shared by the solves): i_t times [R2, T, 2·L/T, R_L + R_D, R_sw − R_D];
        # [c1 per e^x1 − 1, V_in]; [i_t > 0, V_in > 0]
        self._by_i = e((5, n))
        self._i_r2, self._target_q, self._dcm_a, self._ccm_n, self._ccm_d = self._by_i
        self._k_by_i = np.array(
            [[k] * n for k in (c.r2, c.period, c.two_l_over_t, c.r_l_plus_r_d, c.r_sw_minus_r_d)]
        )
        self._cv = _Pair(n)
        self._c1_per = self._cv.r0
        self._v_minus_vf = e(n)
        self._ccm_pre = e(n)
        self._positive = e((2, n), dtype=bool)
        self.active = b[0]
        self.v_in: Array = self._ccm_pre
        self.i_t: Array = self._ccm_pre
        self._ccm_pre_done = False
        # per slot: [V_in, v2], the duty (twice: as the duty terms take it), [i0, i1, di],
        # [q1, q2], needs_negative, duty terms
        self._vv = (_Pair(n), _Pair(n))
        self.v2 = (self._vv[0].r1, self._vv[1].r1)
        self._dd = (_Pair(n), _Pair(n))
        self.d = (self._dd[0].r0, self._dd[1].r0)
        self._vp = (_Pair(n, 3), _Pair(n, 3))
        self.valley_peak = (self._vp[0].a[0:2], self._vp[1].a[0:2])
        self._q = (_Pair(n), _Pair(n))
        self.q = (self._q[0].a, self._q[1].a)
        self.q1 = (self._q[0].r0, self._q[1].r0)
        self.q2 = (self._q[0].r1, self._q[1].r1)
        self.needs_negative = (b[1], b[2])
        self.terms = (_Terms(n), _Terms(n))
        # per solve: [V_out + V_D, −v2], their floors, [1/V_o', y, L] = [1, R2]/floors (L:
        # a constant row, so that [y, L] multiplies [i1, di] in one call)
        self._pv = _Pair(n)
        self._pm = e((2, n))
        yl = e((3, n))
        yl[2] = c.ind
        self._yl = yl
        self._inv_y = yl[0:2]
        self._inv_v_oe, self._y_per = yl[0], yl[1]
        self._y_l = yl[1:3]
        self._c2_per = e(n)
        self._ccm0, self._ccm1 = e((2, n))
        self._keep = b[3]
        # an iterate: its terms, [i0, i1, di], [q1, q2, target q] with [q2, target q], and
        # [d, d, q1 + q2, q1 + q2] (and the one before) with [d, d], [d, q] and [q, q];
        # [σ = q2/q, target q/q]; the DCM exponent's logs and test rows
        self._it_terms = _Terms(n)
        self._it_vp = _Pair(n, 3)
        q3 = e((3, n))
        self._it_q = (q3[0:2], q3[0], q3[1], q3[1:3])
        self._it_target_q = q3[2]
        self._iters = tuple(
            (a[0], a[1], a[2], a[3], a[0:2], a[1:3], a[2:4]) for a in (e((4, n)), e((4, n)))
        )
        self._ratios = _Pair(n)
        self._logs = _Pair(n)
        x = e((3, n))  # [slope, 1, |log d|] > [1/3, slope, 1e-9]
        y = e((3, n))
        x[1] = 1.0
        y[0] = c.third
        y[2] = c.tiny_log
        self._x, self._y = x, y
        self._slope, self._abs_log_d = x[0], x[2]
        self._y_slope = y[1]
        self._tests = e((3, n), dtype=bool)
        self._test_rows = tuple(self._tests)
        self._p_inv = e(n)
        self._d_new = e(n)
        self._d_ccm_it = e(n)
        self._in_ccm, self._good, self._bt = b[4], b[5], b[6]
        self._frac = e(n)
        self._start_num = _Pair(n)
        self._start_den = _Pair(n)
        # conduction scratch
        self._lead = e(n)
        self._toff_ldi = _Pair(n)
        self._num = _Pair(n)
        # squares and losses
        self._sq = _Pair(n)
        self._h = e(n)
        self._vq = _Pair(n)
        self._s12 = _Pair(n)
        self.s12 = self._s12.a
        self._sw_rd = _Pair(n)
        self.inductor_loss = e(n)
        self.diode_loss = e(n)
        self.switch_loss = self._sw_rd.r0
        # rows of constants, for two rows in one call without broadcasting a column
        self._k_k1_t = np.array([[k] * n for k in (c.k1, c.period)])
        self._k_k21_one = np.array([[k] * n for k in (c.k2_over_k1, 1.0)])
        self._k_k2_t = np.array([[k] * n for k in (c.k2, c.period)])
        self._r12 = np.array([[k] * n for k in (c.r1, c.r2)])
        self._tiny2 = np.array([[k] * n for k in (c.tiny_voe, c.tiny_v2)])
        self._one_r2 = np.array([[k] * n for k in (1.0, c.r2)])
        self._rsw_t_rd = np.array([[k] * n for k in (c.r_sw_inv_t, c.r_d)])

    def set_points(self, v_in: Array, i_t: Array, i_v: Array | None = None) -> None:
        """The points: input voltages >= 0 (V) and target input currents >= 0 (A).

        ``i_v``, if given, is [i_t, v_in] as one (2, n) array (the two tests in one call).
        """
        c = self.c
        self.v_in = v_in
        self.i_t = i_t
        active = self.active
        if i_v is None:
            _gt(i_t, c.zero, active)
            _gt(v_in, c.zero, self._bt)
            _and(active, self._bt, active)
        else:
            positive = self._positive
            _gt(i_v, c.zero, positive)
            _and(positive[0], positive[1], active)
        _mul(self._k_by_i, i_t, self._by_i)
        self._it_target_q[...] = self._target_q
        _sub(v_in, c.vf, self._v_minus_vf)
        cv = self._cv
        _mul(v_in, c.neg_inv_r1, cv.r0)
        cv.r1[...] = v_in
        self._vv[0].r0[...] = v_in
        self._vv[1].r0[...] = v_in
        self._start_den.r0[...] = v_in
        self._ccm_pre_done = False

    def _start(self, v2: Array, start: Array | None, out: Array) -> None:
        """Closed-form starts: lossless DCM, and CCM with the resistances (σ = 1 − D)."""
        c = self.c
        frac, bt = self._frac, self._bt
        num, den = self._start_num, self._start_den  # [DCM, CCM] numerators, denominators
        d, d_ccm = num.r0, num.r1
        v_oe, neg_v2 = self._pv.r0, self._pv.r1
        _mul(neg_v2, self._inv_v_oe, frac)  # −v2/V_o'
        _max(frac, c.zero, out=frac)
        _min(frac, c.one, out=frac)
        _mul(self._dcm_a, frac, d)
        _sub(self._ccm_n, v2, d_ccm)
        den_ccm = den.r1  # (den.r0 holds V_in)
        _sub(v_oe, self._ccm_d, den_ccm)
        _max(den_ccm, c.tiny_voe, out=den_ccm)
        _div(num.a, den.a, num.a)
        np.sqrt(d, d)  # DCM
        _gt(d_ccm, c.zero, bt)
        _min(d, d_ccm, out=frac)
        _copyto(d, frac, where=bt)
        if start is not None:
            _gt(start, c.zero, bt)
            _copyto(d, start, where=bt)
            _isfinite(d, bt)
            if _count(bt) != self.n:
                _not(bt, bt)
                _copyto(d, c.zero, where=bt)
        # (Without a start the closed forms are finite at every point that counts: V_in > 0
        # and the CCM denominator >= 1e-12; elsewhere the iterates are discarded.)
        _min(d, c.d_hi, out=out)

    def solve(
        self,
        slot: int,
        v_out: Array,
        iterations: int,
        start: Array | None = None,
        start_slot: int | None = None,
    ) -> None:
        """The duty at which the inputs draw i_t at output voltages v_out, into ``slot``.

        Sets ``d[slot]`` (0 where inactive or where D < 0 would be needed), and the
        period's integrals there (``valley_peak``, ``q``, ``needs_negative``, ``v2``).
        Call within np.errstate(divide="ignore", invalid="ignore").

        Args:
            slot: 0 or 1.
            v_out: Output voltages (V).
            iterations: Fixed-point steps.
            start: Duties to start from where > 0 (else the closed forms).
            start_slot: The other slot, if ``start`` is its solution's duty (whose terms
                are then reused).
        """
        c = self.c
        n = self.n
        zero = c.zero
        v2 = self.v2[slot]
        keep, bt = self._keep, self._bt
        needs_negative = self.needs_negative[slot]
        pv = self._pv
        _sub(self._v_minus_vf, v_out, v2)
        _add(v_out, c.vf, pv.r0)
        _neg(v2, pv.r1)
        _max(pv.a, self._tiny2, out=self._pm)
        _div(self._one_r2, self._pm, self._inv_y)  # [1/max(V_out + V_D, ε), R2/max(−v2, ε)]
        _mul(v2, c.neg_inv_r2, self._c2_per)
        # max(v2, 0) > i_t·R2, which is v2 > i_t·R2 as i_t·R2 >= 0
        _gt(v2, self._i_r2, needs_negative)
        _gt(self.active, needs_negative, keep)  # active and not needs_negative
        n_keep = _count(keep)
        cur, prev = self._iters
        d, d2 = cur[0], cur[1]
        terms: _Terms | None = None
        reuse = False
        if start is not None and start_slot is not None:
            _gt(start, zero, bt)
            _and(keep, bt, bt)
            reuse = n_keep == _count(bt)
        if reuse:
            # Every point that counts starts from ``start`` (finite, in [0, D_hi]); the others'
            # iterates are discarded, so they may start there too, and share its duty terms.
            assert start is not None and start_slot is not None
            d[...] = start
            terms = self.terms[start_slot]
        else:
            self._start(v2, start, d)
        d2[...] = d
        _and(needs_negative, self.active, needs_negative)
        # The steps, then the period at the solution. One loop body for both, with all its
        # arrays bound here once: the step's arithmetic is cheap, its bookkeeping is not.
        d_hi, l_over_r2 = c.d_hi, c.l_over_r2
        k_k1_t, k_k21_one, k_k2_t, cv, r12 = (
            self._k_k1_t,
            self._k_k21_one,
            self._k_k2_t,
            self._cv.a,
            self._r12,
        )
        c2_per, y_l, lead = self._c2_per, self._y_l, self._lead
        toff_ldi = self._toff_ldi
        toff_ldi_a, t_off, l_di = toff_ldi.a, toff_ldi.r0, toff_ldi.r1
        num = self._num
        num_a, num1, num2 = num.a, num.r0, num.r1
        ratios = self._ratios
        ratios_a, sigma, ratio = ratios.a, ratios.r0, ratios.r1
        d_new, d_ccm, in_ccm = self._d_new, self._d_ccm_it, self._in_ccm
        ccm0, ccm1 = self._ccm0, self._ccm1
        it_q, it_q1, it_q2, q2_tq = self._it_q
        ccm_done = False
        p_inv: Array | None = None  # 0.5 until estimated (p = 2 without losses)
        out = self._dd[slot]
        for k in range(iterations + 1):
            final = k == iterations
            if final:
                # The solution: the last step's duty (or the start), 0 where it does not count.
                if not iterations:
                    out.r0[...] = d
                if n_keep != n:
                    _not(keep, bt)
                    _copyto(out.r0, zero, where=bt)
                out.r1[...] = out.r0
                dd = out.a
                terms = self.terms[slot]
                vp, q = self._vp[slot], self.q[slot]
                q1, q2 = self.q1[slot], self.q2[slot]
            else:
                d, _, q_sum, q_sum2, dd, d_q, q_q = cur
                vp, q, q1, q2 = self._it_vp, it_q, it_q1, it_q2
            if terms is None or final:
                if terms is None:
                    terms = self._it_terms
                # The duty terms: x1 = D·k1, x2 = k2 − x1·(k2/k1), the three e^x − 1 (one
                # call), c1 = c1_per·(e^x1 − 1), lead0 = c1 + c1·(e^x2 − 1), V_in·t1, T − t1.
                toff_max, em1, em2, ne3, c1, lead0, _, x2_toff, x2 = terms.all
                x1_t1 = terms.x1_t1
                _mul(dd, k_k1_t, x1_t1)  # x1 = d·k1, t1 = d·T
                _mul(x1_t1, k_k21_one, x2_toff)
                _sub(k_k2_t, x2_toff, x2_toff)  # x2 = k2 − x1·(k2/k1), T − t1
                terms.x2[...] = x2
                _add(terms.x1, terms.x2, terms.x3)
                _expm1(terms.expm1_in, terms.expm1_in)
                _neg(ne3, ne3)
                _mul(cv, x1_t1, terms.c1_vt1)  # c1 = c1_per·(e^x1 − 1), V_in·t1
                _mul(c1, em2, lead0)
                _add(lead0, c1, lead0)
            # The period (:meth:`_Stage.conduction`): valley i0, peak i1, off time, ∫i dt.
            toff_max, em1, em2, ne3, c1, lead0, vt1, _, _ = terms.all
            i0, i1, di = vp.r0, vp.r1, vp.r2
            _mul(c2_per, em2, lead)
            _add(lead, lead0, lead)
            _div(lead, ne3, i0)
            _max(i0, zero, out=i0)
            _mul(i0, em1, i1)
            _add(i1, i0, i1)
            _add(i1, c1, i1)
            _sub(i1, i0, di)
            _mul(vp.r12, y_l, toff_ldi_a)  # i1·y, L·(i1 − i0)
            _log1p(t_off, t_off)
            _mul(t_off, l_over_r2, t_off)
            _min(t_off, toff_max, out=t_off)
            _sub(vt1, l_di, num1)
            _mul(v2, t_off, num2)
            _add(num2, l_di, num2)
            _div(num_a, r12, q)
            if final:
                break
            terms = None
            # the step
            _add(q1, q2, q_sum)
            q_sum2[...] = q_sum
            _div(q2_tq, q_q, ratios_a)  # [σ = q2/q, target q/q]
            if k:
                # DCM: I ∝ D^p; p from the last two iterates (both logs in one call).
                logs = self._logs
                log_d = logs.r0
                _div(d_q, prev[5], logs.a)
                np.log(logs.a, logs.a)
                slope = self._slope
                _div(log_d, logs.r1, slope)
                self._y_slope[...] = slope
                np.absolute(log_d, self._abs_log_d)
                _gt(self._x, self._y, self._tests)  # 1/3 < slope < 1, |log d| > 1e-9
                t0, t1, t2 = self._test_rows
                good = self._good
                _and(t0, t1, good)
                _and(good, t2, good)
                if p_inv is None:
                    p_inv = self._p_inv
                    p_inv.fill(c.half)
                _copyto(p_inv, slope, where=good)
            _gt(vp.r0, zero, in_ccm)
            n_ccm = _count(in_ccm)
            new = d_new
            if n_ccm < n:
                if p_inv is None:
                    np.sqrt(ratio, d_new)  # what ``x ** 0.5`` is
                else:
                    np.power(ratio, p_inv, d_new)
                _mul(d, d_new, d_new)
            if n_ccm:
                # V_in − (1 − D)·V_o' = (R_L + R_sw·(1 − σ) + R_D·σ)·I, σ = ⟨i_D⟩/⟨i⟩.
                if not ccm_done:
                    self._ccm_terms(ccm0, ccm1)
                    ccm_done = True
                _mul(sigma, ccm1, d_ccm)
                _add(d_ccm, ccm0, d_ccm)
                if n_ccm == n:
                    new = d_ccm
                else:
                    _copyto(d_new, d_ccm, where=in_ccm)
            # A step is non-finite only where q = 0, i.e. at D = 0 for every point that counts
            # (elsewhere the iterates are discarded): keeping D there, as the model does,
            # is what fmax(NaN, 0) = 0 gives.
            _fmax(new, zero, out=new)
            if k + 1 == iterations:
                _min(new, d_hi, out=out.r0)
            else:
                cur, prev = prev, cur
                d_next = cur[0]
                _min(new, d_hi, out=d_next)
                cur[1][...] = d_next

    def _ccm_terms(self, ccm0: Array, ccm1: Array) -> None:
        c = self.c
        inv_v_oe = self._inv_v_oe
        if not self._ccm_pre_done:
            _mul(c.r_l_plus_r_sw, self.i_t, self._ccm_pre)
            _sub(self.v_in, self._ccm_pre, self._ccm_pre)
            self._ccm_pre_done = True
        _mul(self._ccm_pre, inv_v_oe, ccm0)
        _sub(c.one, ccm0, ccm0)
        _mul(c.r_d_minus_r_sw, inv_v_oe, ccm1)
        _mul(ccm1, self.i_t, ccm1)

    def squares(self, slot: int) -> Array:
        """[s1, s2] = [∫i² dt on, ∫i² dt off] of a solution, from the energy identity."""
        c = self.c
        sq, h, vq, s12 = self._sq, self._h, self._vq, self.s12
        vp = self.valley_peak[slot]
        _mul(vp, vp, sq.a)  # [i0², i1²]
        _sub(sq.r1, sq.r0, h)
        _mul(h, c.half_l, h)
        _mul(self._vv[slot].a, self.q[slot], vq.a)  # [V_in·q1, v2·q2]
        vq1, vq2 = vq.r0, vq.r1
        _sub(vq1, h, vq1)
        _add(vq2, h, vq2)
        _div(vq.a, self._r12, s12)
        _max(s12, c.zero, out=s12)
        return s12

    def losses(self, slot: int) -> tuple[Array, Array, Array]:
        """(inductor, switch, diode) losses (W) of a solution."""
        c = self.c
        s12 = self.squares(slot)
        s = self._s12
        inductor, diode, sw_rd = self.inductor_loss, self.diode_loss, self._sw_rd
        _mul(s12, self._rsw_t_rd, sw_rd.a)  # [R_sw/T·s1, R_D·s2]
        _add(s.r0, s.r1, inductor)
        _mul(inductor, c.r_l_inv_t, inductor)
        _mul(c.vf, self.q2[slot], diode)
        _add(diode, sw_rd.r1, diode)
        _mul(diode, c.inv_t, diode)
        return inductor, sw_rd.r0, diode

    def average(self, slot: int, v_out: Array) -> BoostAverage:
        """The period averages of a solution (copies, as :meth:`_Stage.average` gives them)."""
        c = self.c
        q = self.q[slot]
        i0, i1 = self.valley_peak[slot]
        inductor, switch, diode = (a.copy() for a in self.losses(slot))
        return BoostAverage(
            duty=self.d[slot].copy(),
            input_current_a=(q[0] + q[1]) * c.inv_t,
            switch_current_a=q[0] * c.inv_t,
            diode_current_a=q[1] * c.inv_t,
            peak_current_a=i1.copy(),
            valley_current_a=i0.copy(),
            ccm=i0 > c.zero,
            inductor_loss_w=inductor,
            switch_loss_w=switch,
            diode_loss_w=diode,
            input_voltage_v=self.v_in,
            output_voltage_v=v_out,
        )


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
    v_in, v_out, i_t = np.broadcast_arrays(
        np.maximum(np.asarray(input_voltage_v, dtype=np.float64), 0.0),
        np.asarray(output_voltage_v, dtype=np.float64),
        np.asarray(input_current_a, dtype=np.float64),
    )
    shape = v_in.shape
    d0 = None
    if start is not None:
        d0 = np.broadcast_to(np.asarray(start, dtype=np.float64), shape).reshape(-1)
    solver = DutySolver(DutySolverConstants(boost), v_in.size)
    solver.set_points(v_in.reshape(-1), np.maximum(i_t.reshape(-1), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        solver.solve(0, v_out.reshape(-1), iterations, d0)
    avg = solver.average(0, v_out)
    out = {f.name: getattr(avg, f.name).reshape(shape) for f in dataclasses.fields(avg)}
    out["input_voltage_v"] = v_in
    out["output_voltage_v"] = v_out
    return BoostAverage(**out), solver.needs_negative[0].reshape(shape).copy()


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
    if x < _SERIES_X:
        return boost.inductance_h / (d * d * boost.period_s * float(_g2(np.asarray(x))))
    # _g2's direct branch on a scalar (law_for computes this per new target damping): the
    # same operations, numpy's expm1 included, without the array round trip.
    g2 = (x + float(np.expm1(-x))) / (x * x)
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
