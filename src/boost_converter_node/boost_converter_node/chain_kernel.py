"""The power chain's block step, compiled: the flows of every physics sample and their sums.

One call does for a block what :meth:`PowerChain._rows` and the sums of
:meth:`PowerChain.process_block` do with numpy (:mod:`boost_converter_node.flows`,
:mod:`boost_converter_node.averaged`): the path of each sample (idle, passive boost or
direct, synchronous), its twelve flows (``flows.ROWS``), the block's masks, and the sums,
sample by sample in scalar code.

Same arithmetic in the same order: each flow is written with the operands and the order of
the numpy kernels (which are themselves the physics of ``averaged._Stage`` and
``flows.*_flows`` in cheap calls), the duty inversion takes the same steps from the same
starts, the per-block choices of the numpy code that depend on counts over the block (all
samples passive, only passive and idle ones, ...) are made on the same counts, and the
sums are numpy's pairwise summation (blocks of eight, ``np.add.reduce``). The sums, the
duty cycles and the losses are therefore the reference's bit for bit, except where numpy
computes a transcendental function with its own SIMD code (``expm1``, ``log1p``, ``log``,
``power`` on AVX-512: a few ulp from libm, which this kernel calls): there the kernel's
values differ from the reference's by that much, times the fixed-point iteration's
sensitivity (measured: ≤ 1e-15 relative on the block means of the golden series).

Layout: ``constants`` (:func:`chain_constants`, named by the ``_I`` indices below), the
block's velocities and forces, the mode, and work arrays that the chain keeps; the outputs
are the (12, n) rows, the masks and ``SUMS`` (the twelve row sums, Σv², and the counts).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from boost_converter_node.averaged import DutySolverConstants
from regen_graph.kernels import kernel
from regen_graph.kernels import maximum as _max
from regen_graph.kernels import minimum as _min
from regen_graph.kernels import pairwise_sum as _pairwise

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

# Indices into the constants array (the 0-d arrays of flows.ChainConstants and
# averaged.DutySolverConstants, as floats).
(
    _K,
    _INV_K,
    _R_C,
    _R_FRONT,
    _DROP,
    _TWO_R_SW,
    _V_OC,
    _R_B,
    _DIRECT_R,
    _DIRECT_TOL,
    _MAX_DUTY,
    _INV_T,
    _R_RECT,
    _R_SW_BOOST,
    _R_L_BOOST,
    # the battery seen directly, then through the converter's conduction path
    _B_V,
    _B_V_SQ,
    _B_FOUR_R,
    _B_LIMITED_I,
    _B_MAX_P,
    _X_V,
    _X_V_SQ,
    _X_FOUR_R,
    _X_LIMITED_I,
    _X_MAX_P,
    # the duty inversion
    _VF,
    _R1,
    _R2,
    _R_D,
    _K1,
    _K2,
    _K2_OVER_K1,
    _PERIOD,
    _IND,
    _L_OVER_R2,
    _NEG_INV_R1,
    _NEG_INV_R2,
    _TWO_L_OVER_T,
    _R_L_PLUS_R_D,
    _R_SW_MINUS_R_D,
    _R_L_PLUS_R_SW,
    _R_D_MINUS_R_SW,
    _HALF_L,
    _R_L_INV_T,
    _R_SW_INV_T,
    _THIRD,
    _TINY_LOG,
    _D_HI,
    _TINY_V2,
    _TINY_VOE,
    _CONSTANTS,
) = range(51)

# Rows of the flows (flows.ROWS).
(
    _DUTY,
    _MACHINE_CURRENT,
    _RECTIFIED_VOLTAGE,
    _MECHANICAL,
    _COIL,
    _RECTIFIER,
    _SWITCH,
    _CONVERTER,
    _BATTERY_INTERNAL,
    _HARVESTED,
    _BATTERY_CURRENT,
    _UNMET,
) = range(12)
FLOW_ROWS = 12

SUM_V2, SYNCHRONOUS, FEASIBLE, BATTERY_LIMIT, MEANS = range(FLOW_ROWS, FLOW_ROWS + 5)
ENERGY_ROWS = (
    _MECHANICAL,
    _COIL,
    _RECTIFIER,
    _SWITCH,
    _CONVERTER,
    _BATTERY_INTERNAL,
    _HARVESTED,
    _UNMET,
)
"""The rows whose block means times the block's duration are its energies (J): the
fields of ``chain.EnergyTotals`` after the duration, in order."""
TOTAL_VALUES = 1 + len(ENERGY_ROWS)
"""An ``EnergyTotals``' values: the duration, then the energies."""
ENERGY = MEANS + FLOW_ROWS
TOTALS = ENERGY + TOTAL_VALUES
VELOCITY_RMS = TOTALS + TOTAL_VALUES
SUMS = VELOCITY_RMS + 1
"""Entries of the ``sums`` output after the twelve row sums: Σv², the counts (as floats),
the twelve means (each sum over n, as ``np.mean`` takes it), the block's energies
(``TOTAL_VALUES``: its duration n·dt, then each mean times it), the running totals after
the block (the same layout), the RMS damper velocity; and its size."""

OK, NON_FINITE = 0, 1
"""Return codes of :func:`process_block`."""

DUTY_ITERATIONS = 2
"""Fixed-point steps of each of the boost path's two duty solves (``flows.boost_rows``)."""


def chain_constants(c: object) -> FloatArray:
    """The constants array of a ``flows.ChainConstants``."""
    d: DutySolverConstants = c.duty  # type: ignore[attr-defined]
    values = [0.0] * _CONSTANTS

    def put(index: int, value: object) -> None:
        values[index] = float(value)  # type: ignore[arg-type]

    g = c.__dict__
    for index, name in (
        (_K, "k"),
        (_INV_K, "inv_k"),
        (_R_C, "r_c"),
        (_R_FRONT, "r_front"),
        (_DROP, "drop"),
        (_TWO_R_SW, "two_r_sw"),
        (_V_OC, "v_oc"),
        (_R_B, "r_b"),
        (_DIRECT_R, "direct_resistance"),
        (_DIRECT_TOL, "direct_tolerance"),
        (_MAX_DUTY, "max_duty"),
        (_INV_T, "inv_t"),
        (_R_RECT, "r_rect"),
        (_R_SW_BOOST, "r_sw_boost"),
        (_R_L_BOOST, "r_l_boost"),
    ):
        put(index, g[name])
    for base, side in ((_B_V, g["battery"]), (_X_V, g["battery_through_converter"])):
        put(base, side.v)
        put(base + 1, side.v_sq)
        put(base + 2, side.four_r)
        put(base + 3, side.limited_current)
        put(base + 4, side.max_power)
    for index, name in (
        (_VF, "vf"),
        (_R1, "r1"),
        (_R2, "r2"),
        (_R_D, "r_d"),
        (_K1, "k1"),
        (_K2, "k2"),
        (_K2_OVER_K1, "k2_over_k1"),
        (_PERIOD, "period"),
        (_IND, "ind"),
        (_L_OVER_R2, "l_over_r2"),
        (_NEG_INV_R1, "neg_inv_r1"),
        (_NEG_INV_R2, "neg_inv_r2"),
        (_TWO_L_OVER_T, "two_l_over_t"),
        (_R_L_PLUS_R_D, "r_l_plus_r_d"),
        (_R_SW_MINUS_R_D, "r_sw_minus_r_d"),
        (_R_L_PLUS_R_SW, "r_l_plus_r_sw"),
        (_R_D_MINUS_R_SW, "r_d_minus_r_sw"),
        (_HALF_L, "half_l"),
        (_R_L_INV_T, "r_l_inv_t"),
        (_R_SW_INV_T, "r_sw_inv_t"),
        (_THIRD, "third"),
        (_TINY_LOG, "tiny_log"),
        (_D_HI, "d_hi"),
        (_TINY_V2, "tiny_v2"),
        (_TINY_VOE, "tiny_voe"),
    ):
        put(index, getattr(d, name))
    if d.half != 0.5:  # pragma: no cover - a constant of the model
        raise ValueError("the duty inversion's first DCM step is a square root")
    return np.array(values)


# ----------------------------------------------------------------------------- scalars


@kernel
def _battery(
    c: FloatArray, side: int, p: float
) -> tuple[float, float]:  # pragma: no cover - compiled
    """flows._BatterySide.solve_into at one sample: (current (A), unmet power (W))."""
    disc = p * c[side + 2] + c[side + 1]
    if disc < 0.0:
        return c[side + 3], p + c[side + 4]
    return p * 2.0 / (np.sqrt(disc) + c[side]), 0.0


# ----------------------------------------------------------------------------- the boost


# Rows of the boost path's work array (``WORK_ROWS`` × n).
(
    _W_KS,
    _W_V_IN,
    _W_P_IN,
    _W_V_O,
    _W_D0,
    # a solve's per-point values
    _W_C1_PER,
    _W_V2,
    _W_C2_PER,
    _W_Y_PER,
    _W_KEEP,
    _W_TARGET_Q,
    _W_CCM0,
    _W_CCM1,
    _W_P_INV,
    _W_D,
    _W_D_PREV,
    _W_Q_PREV,
    _W_NN,
    # a period's duty terms, then its currents and charges
    _W_EM1,
    _W_EM2,
    _W_NE3,
    _W_T1,
    _W_TOFF_MAX,
    _W_I0,
    _W_I1,
    _W_Q1,
    _W_Q2,
    WORK_ROWS,
) = range(28)
ARRAY_ROWS = 2 * FLOW_ROWS + WORK_ROWS + 1
"""Rows of :func:`process_block`'s ``arrays``."""


@kernel
def _put(
    c: FloatArray,
    rows: FloatArray,
    i: int,
    duty: float,
    machine_current: float,
    rectified_voltage: float,
    mechanical: float,
    coil: float,
    rectifier: float,
    switch: float,
    converter: float,
    i_b: float,
    unmet: float,
) -> None:  # pragma: no cover - compiled
    """A sample's twelve flows into rows[:, i]; the battery's loss and stored power from I_b."""
    rows[_DUTY, i] = duty
    rows[_MACHINE_CURRENT, i] = machine_current
    rows[_RECTIFIED_VOLTAGE, i] = rectified_voltage
    rows[_MECHANICAL, i] = mechanical
    rows[_COIL, i] = coil
    rows[_RECTIFIER, i] = rectifier
    rows[_SWITCH, i] = switch
    rows[_CONVERTER, i] = converter
    rows[_BATTERY_INTERNAL, i] = c[_R_B] * i_b * i_b
    rows[_HARVESTED, i] = c[_V_OC] * i_b
    rows[_BATTERY_CURRENT, i] = i_b
    rows[_UNMET, i] = unmet


@kernel
def _terms(
    c: FloatArray, w: FloatArray, n: int, kept_only: bool, em2_at_0: float
) -> None:  # pragma: no cover - compiled
    """The duty terms of the points at their duty ``_W_D`` (DutySolver.solve's first part).

    x1 = D·k1, t1 = D·T, x2 = k2 − x1·(k2/k1), the three e^x − 1, T − t1; ``kept_only``:
    only for the points that count (``_W_KEEP``; an iteration's). At D = 0 (every point
    that does not count, at the solution) x1 = ±0, x2 = x1 + x2 = k2 exactly, so the terms
    are e^±0 − 1 = ±0 and ``em2_at_0`` = e^k2 − 1: the same numbers without the calls.
    """
    for i in range(n):
        if kept_only and w[_W_KEEP, i] == 0.0:
            continue
        d = w[_W_D, i]
        x1 = d * c[_K1]
        t1 = d * c[_PERIOD]
        x2 = c[_K2] - x1 * c[_K2_OVER_K1]
        w[_W_T1, i] = t1
        w[_W_TOFF_MAX, i] = c[_PERIOD] - t1 * 1.0
        if d == 0.0:
            w[_W_EM2, i] = em2_at_0
            w[_W_NE3, i] = -em2_at_0
            w[_W_EM1, i] = x1
        else:
            w[_W_EM2, i] = np.expm1(x2)
            w[_W_NE3, i] = -np.expm1(x1 + x2)
            w[_W_EM1, i] = np.expm1(x1)


@kernel
def _period(
    c: FloatArray, w: FloatArray, n: int, kept_only: bool
) -> None:  # pragma: no cover - compiled
    """Valley and peak current and ∫i dt on and off over one period at every point.

    From the duty terms (:func:`_terms`); as ``averaged._Stage.conduction`` computes them.
    In three passes over the points (the currents, the logarithm, the charges), so that
    the processor overlaps the points' chains of divisions and calls.
    """
    for i in range(n):
        if kept_only and w[_W_KEEP, i] == 0.0:
            continue
        em1 = w[_W_EM1, i]
        em2 = w[_W_EM2, i]
        c1 = w[_W_C1_PER, i] * em1
        lead0 = c1 * em2 + c1
        i0 = _max((w[_W_C2_PER, i] * em2 + lead0) / w[_W_NE3, i], 0.0)
        w[_W_I0, i] = i0
        i1 = i0 * em1 + i0 + c1
        w[_W_I1, i] = i1
        w[_W_Q2, i] = i1 * w[_W_Y_PER, i]  # (the logarithm's argument, for now)
    for i in range(n):
        if kept_only and w[_W_KEEP, i] == 0.0:
            continue
        w[_W_Q2, i] = np.log1p(w[_W_Q2, i])
    for i in range(n):
        if kept_only and w[_W_KEEP, i] == 0.0:
            continue
        l_di = (w[_W_I1, i] - w[_W_I0, i]) * c[_IND]
        t_off = _min(w[_W_Q2, i] * c[_L_OVER_R2], w[_W_TOFF_MAX, i])
        w[_W_Q1, i] = (v_in_at(w, i) * w[_W_T1, i] - l_di) / c[_R1]
        w[_W_Q2, i] = (w[_W_V2, i] * t_off + l_di) / c[_R2]


@kernel
def v_in_at(w: FloatArray, i: int) -> float:  # pragma: no cover - compiled
    """The input voltage a solve's points have (the rectified voltage, ≥ 0)."""
    return _max(w[_W_V_IN, i], 0.0)


@kernel
def _losses(
    c: FloatArray, w: FloatArray, i: int
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """DutySolver.losses at one point of the last period: (inductor, switch, diode) (W)."""
    i0 = w[_W_I0, i]
    i1 = w[_W_I1, i]
    h = (i1 * i1 - i0 * i0) * c[_HALF_L]
    s1 = _max((v_in_at(w, i) * w[_W_Q1, i] - h) / c[_R1], 0.0)
    s2 = _max((w[_W_V2, i] * w[_W_Q2, i] + h) / c[_R2], 0.0)
    inductor = (s1 + s2) * c[_R_L_INV_T]
    diode = (c[_VF] * w[_W_Q2, i] + s2 * c[_R_D]) * c[_INV_T]
    return inductor, s1 * c[_R_SW_INV_T], diode


@kernel
def _solve(
    c: FloatArray, w: FloatArray, current: FloatArray, n: int, warm: bool
) -> None:  # pragma: no cover - compiled
    """DutySolver.set_points and solve over a block's points, ``DUTY_ITERATIONS`` steps.

    The points: input voltage max(``_W_V_IN``, 0), target current ``current``, output
    voltage ``_W_V_O``; ``warm``: start from ``_W_D0`` where it is > 0 (the first solve's
    duty, whose terms are still in the work array), else the closed forms. On return the
    solution's duty is ``_W_D`` (0 where the point does not count) and its period
    (``_terms``, ``_period``) and ``_W_NN`` (needs a negative duty) are in the work array.

    Loops run over the points stage by stage: the points are independent, and a long
    serial chain per point (four transcendental functions a period) would leave the
    processor waiting.
    """
    reused = True  # every point that counts starts from the first solve's duty
    for i in range(n):
        v_in = v_in_at(w, i)
        i_t = current[i]
        v_out = w[_W_V_O, i]
        active = i_t > 0.0 and v_in > 0.0
        v2 = (v_in - c[_VF]) - v_out
        v_oe = v_out + c[_VF]
        neg_v2 = -v2
        inv_v_oe = 1.0 / _max(v_oe, c[_TINY_VOE])
        w[_W_C1_PER, i] = v_in * c[_NEG_INV_R1]
        w[_W_V2, i] = v2
        w[_W_C2_PER, i] = v2 * c[_NEG_INV_R2]
        w[_W_Y_PER, i] = c[_R2] / _max(neg_v2, c[_TINY_V2])
        needs_negative = v2 > c[_R2] * i_t
        keep = active and not needs_negative
        w[_W_NN, i] = 1.0 if (needs_negative and active) else 0.0
        w[_W_KEEP, i] = 1.0 if keep else 0.0
        d = 0.0
        if keep:
            start = w[_W_D0, i] if warm else 0.0
            if start > 0.0:
                d = start
            else:
                reused = False
                frac = _min(_max(neg_v2 * inv_v_oe, 0.0), 1.0)
                d_ccm = (c[_R_L_PLUS_R_D] * i_t - v2) / _max(
                    v_oe - c[_R_SW_MINUS_R_D] * i_t, c[_TINY_VOE]
                )
                d = np.sqrt(c[_TWO_L_OVER_T] * i_t * frac / v_in)
                if d_ccm > 0.0:
                    d = _min(d, d_ccm)
                if warm and not np.isfinite(d):
                    d = 0.0
                d = _min(d, c[_D_HI])
        w[_W_D, i] = d
        w[_W_TARGET_Q, i] = c[_PERIOD] * i_t
        w[_W_CCM0, i] = 1.0 - (v_in - c[_R_L_PLUS_R_SW] * i_t) * inv_v_oe
        w[_W_CCM1, i] = c[_R_D_MINUS_R_SW] * inv_v_oe * i_t
        w[_W_P_INV, i] = 0.5
    em2_at_0 = np.expm1(c[_K2])
    for k in range(DUTY_ITERATIONS):
        if not (k == 0 and warm and reused):
            _terms(c, w, n, True, em2_at_0)
        _period(c, w, n, True)
        for i in range(n):
            if w[_W_KEEP, i] == 0.0:
                continue
            d = w[_W_D, i]
            q_sum = w[_W_Q1, i] + w[_W_Q2, i]
            sigma = w[_W_Q2, i] / q_sum
            ratio = w[_W_TARGET_Q, i] / q_sum
            if k:
                # DCM: I ∝ D^p; p from the last two iterates.
                log_d = np.log(d / w[_W_D_PREV, i])
                slope = log_d / np.log(q_sum / w[_W_Q_PREV, i])
                if c[_THIRD] < slope < 1.0 and abs(log_d) > c[_TINY_LOG]:
                    w[_W_P_INV, i] = slope
            if w[_W_I0, i] > 0.0:
                new = sigma * w[_W_CCM1, i] + w[_W_CCM0, i]
            elif k:
                new = d * ratio ** w[_W_P_INV, i]
            else:
                new = d * np.sqrt(ratio)
            new = 0.0 if np.isnan(new) else _max(new, 0.0)  # np.fmax(new, 0)
            w[_W_D_PREV, i] = d
            w[_W_Q_PREV, i] = q_sum
            w[_W_D, i] = _min(new, c[_D_HI])
    _terms(c, w, n, False, em2_at_0)
    _period(c, w, n, False)


@kernel
def _boost(
    c: FloatArray,
    v: FloatArray,
    current: FloatArray,
    rows: FloatArray,
    feasible: BoolArray,
    w: FloatArray,
) -> None:  # pragma: no cover - compiled
    """flows.boost_rows over a block (|v|, |i| = ``current``) into ``rows`` and ``feasible``."""
    n = v.size
    for i in range(n):
        ks = c[_K] * abs(v[i])
        v_in = ks - c[_R_FRONT] * current[i] - c[_DROP]
        p_in = _max(v_in, 0.0) * current[i]
        w[_W_KS, i] = ks
        w[_W_V_IN, i] = v_in
        w[_W_P_IN, i] = p_in
        # The output voltage at the lossless power, then at what is left after the losses.
        v_o = p_in * 2.0 / (np.sqrt(p_in * c[_B_FOUR_R] + c[_B_V_SQ]) + c[_B_V])
        w[_W_V_O, i] = v_o * c[_R_B] + c[_V_OC]
    _solve(c, w, current, n, False)
    for i in range(n):
        inductor, switch, diode = _losses(c, w, i)
        p_left = w[_W_P_IN, i] - (inductor + switch + diode)
        v_o = p_left * 2.0 / (np.sqrt(_max(p_left * c[_B_FOUR_R] + c[_B_V_SQ], 0.0)) + c[_B_V])
        w[_W_V_O, i] = v_o * c[_R_B] + c[_V_OC]
        w[_W_D0, i] = w[_W_D, i]
    _solve(c, w, current, n, True)
    for i in range(n):
        # The converter's losses scaled to the asked current (0 where nothing is drawn).
        drawn = (w[_W_Q1, i] + w[_W_Q2, i]) * c[_INV_T]
        scale = current[i] / drawn if drawn > 0.0 else 0.0
        inductor, switch, diode = _losses(c, w, i)
        sw = switch * scale
        conv = (inductor + diode) * scale
        p_out = w[_W_P_IN, i] - sw - conv
        i_b, unmet = _battery(c, _B_V, p_out)
        cur = current[i]
        duty = w[_W_D, i]
        _put(
            c, rows, i, duty, cur, v_in_at(w, i), w[_W_KS, i] * cur, c[_R_C] * cur * cur,
            c[_R_RECT] * cur * cur + c[_DROP] * cur, sw, conv, i_b, unmet,
        )  # fmt: skip
        feasible[i] = w[_W_V_IN, i] > 0.0 and w[_W_NN, i] == 0.0 and duty <= c[_MAX_DUTY]


@kernel
def _direct(
    c: FloatArray, speed: float, current: float, rows: FloatArray, i: int
) -> bool:  # pragma: no cover - compiled
    """flows.direct_rows at one sample into rows[:, i]; returns ``feasible``."""
    ks = c[_K] * speed
    i_own = _max(ks - c[_DROP] - c[_V_OC], 0.0) / c[_DIRECT_R]
    coil = c[_R_C] * current * current
    rect = c[_R_RECT] * current * current + c[_DROP] * current
    mech = ks * current
    i_b, unmet = _battery(c, _B_V, mech - coil - rect)
    _put(
        c, rows, i, 0.0, current, i_b * c[_R_B] + c[_V_OC], mech, coil, rect, 0.0, 0.0, i_b, unmet
    )
    return abs(current - i_own) <= (i_own + 1.0) * c[_DIRECT_TOL]


@kernel
def _synchronous(
    c: FloatArray, converter: bool, v: float, f: float, rows: FloatArray, i: int
) -> bool:  # pragma: no cover - compiled
    """flows.synchronous_rows at one sample into rows[:, i]; returns ``feasible``."""
    cur = f / c[_K]
    r_i = c[_R_C] * cur
    coil = r_i * cur
    v_t = c[_K] * v - r_i
    abs_i = abs(cur)
    bridge = c[_TWO_R_SW] * cur * cur
    mech = f * v
    p_link = mech - coil - bridge
    need_v = abs(v_t) + c[_TWO_R_SW] * abs_i
    if converter:
        i_b, unmet = _battery(c, _X_V, p_link)
        v_bt = i_b * c[_R_B] + c[_V_OC]
        v_link = _max(v_bt, need_v)
        duty = 1.0 - v_bt / v_link
        switch = c[_R_SW_BOOST] * i_b * i_b
        conv = c[_R_L_BOOST] * i_b * i_b
        feasible = duty <= c[_MAX_DUTY]
    else:
        i_b, unmet = _battery(c, _B_V, p_link)
        v_link = i_b * c[_R_B] + c[_V_OC]
        duty = switch = conv = 0.0
        feasible = need_v <= v_link
    _put(c, rows, i, duty, abs_i, v_link, mech, coil, bridge, switch, conv, i_b, unmet)
    return feasible and unmet == 0.0


@kernel
def _idle(
    rows: FloatArray, i: int, duty: float, rectified_voltage: float
) -> None:  # pragma: no cover - compiled
    """flows.idle_column at one sample."""
    for r in range(FLOW_ROWS):
        rows[r, i] = 0.0
    rows[_DUTY, i] = duty
    rows[_RECTIFIED_VOLTAGE, i] = rectified_voltage


@kernel
def _synchronous_or_idle(
    c: FloatArray,
    converter: bool,
    v: FloatArray,
    f: FloatArray,
    rows: FloatArray,
    masks: BoolArray,
    i: int,
    idle_duty: float,
    idle_voltage: float,
) -> None:  # pragma: no cover - compiled
    """Sample i on the synchronous path where it makes a force, else idle (and feasible)."""
    moving = f[i] != 0.0
    if moving:
        masks[1, i] = _synchronous(c, converter, v[i], f[i], rows, i)
    else:
        _idle(rows, i, idle_duty, idle_voltage)
        masks[1, i] = True
    masks[0, i] = moving


# ----------------------------------------------------------------------------- the block


@kernel
def process_block(
    c: FloatArray,
    v: FloatArray,
    f: FloatArray,
    active_mode: bool,
    converter: bool,
    idle_duty: float,
    current_limit_a: float,
    dt_s: float,
    arrays: FloatArray,
    masks: BoolArray,
    sums: FloatArray,
    totals: FloatArray,
) -> int:  # pragma: no cover - compiled
    """The flows of one block (PowerChain._rows), their sums, energies and running totals.

    (Few arguments: each array costs the call about 0.04 µs to hand over.) The energies,
    the totals and the RMS velocity are ``PowerChain.process_block``'s Python arithmetic
    (n·dt, mean × duration, total + energy, √(Σv²/n)), in its order.

    Args:
        c: The chain's constants (:func:`chain_constants`).
        v: Damper velocity per sample (m/s).
        f: Actuator force per sample (N).
        active_mode: The chain is in active mode.
        converter: The boost converter is on.
        idle_duty: The converter's duty where no force is made.
        current_limit_a: The battery's current limit (A).
        dt_s: Sample period (s).
        arrays: ``ARRAY_ROWS`` × n: the flows (``FLOW_ROWS`` rows, on return), then work
            rows (``FLOW_ROWS``, then ``WORK_ROWS`` + 1).
        masks: 2 × n: the samples on the synchronous path, and those their path realises
            (feasible), on return.
        sums: ``SUMS`` values, on return.
        totals: The running totals (``TOTAL_VALUES``), advanced by the block in place
            unless a battery current is not finite (the battery refuses such a block).

    Returns:
        ``OK``, or ``NON_FINITE`` (a non-finite sample: nothing done).
    """
    n = v.size
    for i in range(n):
        if not (np.isfinite(v[i]) and np.isfinite(f[i])):
            return NON_FINITE
    rows = arrays[:FLOW_ROWS]
    spare = arrays[FLOW_ROWS : 2 * FLOW_ROWS]
    work = arrays[2 * FLOW_ROWS :]
    synchronous = masks[0]
    feasible = masks[1]
    idle_voltage = 0.0 if converter else c[_V_OC]
    n_moving = 0
    for i in range(n):
        if f[i] != 0.0:
            n_moving += 1
    if n_moving == 0:
        for i in range(n):
            _idle(rows, i, idle_duty, idle_voltage)
            synchronous[i] = False
            feasible[i] = True
    elif active_mode:
        for i in range(n):
            _synchronous_or_idle(c, converter, v, f, rows, masks, i, idle_duty, idle_voltage)
    else:
        # The passive path for every sample, then the synchronous one where the passive
        # hardware cannot brake the motion as asked (spare holds the passive rows).
        current = work[WORK_ROWS]  # |i| = |F|/K
        for i in range(n):
            current[i] = abs(f[i]) * c[_INV_K]
        if converter:
            _boost(c, v, current, spare, feasible, work)
        else:
            for i in range(n):
                feasible[i] = _direct(c, abs(v[i]), current[i], spare, i)
        n_passive = 0
        for i in range(n):
            use = f[i] * v[i] > 0.0 and feasible[i]
            synchronous[i] = use  # (for now: the passive samples)
            if use:
                n_passive += 1
        for i in range(n):
            use = synchronous[i]
            if n_passive in (n, n_moving) or use:
                for r in range(FLOW_ROWS):
                    rows[r, i] = spare[r, i]
                if not use:  # an idle sample among passive ones keeps the idle duty
                    rows[_DUTY, i] = idle_duty
                synchronous[i] = False
            else:
                _synchronous_or_idle(c, converter, v, f, rows, masks, i, idle_duty, idle_voltage)
    flat = arrays.reshape(-1)  # (row r at r·n)
    stack = spare[1]  # (the sums' stack: the passive rows are no longer needed)
    for r in range(FLOW_ROWS):
        sums[r] = _pairwise(flat, r * n, n, stack)
        sums[MEANS + r] = sums[r] / n
    for i in range(n):
        spare[0, i] = v[i] * v[i]
    sums[SUM_V2] = _pairwise(flat, FLOW_ROWS * n, n, stack)
    n_sync = 0
    n_feasible = 0
    n_limit = 0
    finite_current = True
    for i in range(n):
        if synchronous[i]:
            n_sync += 1
        if feasible[i]:
            n_feasible += 1
        if abs(rows[_BATTERY_CURRENT, i]) > current_limit_a:
            n_limit += 1
        if not np.isfinite(rows[_BATTERY_CURRENT, i]):
            finite_current = False
    sums[SYNCHRONOUS] = n_sync
    sums[FEASIBLE] = n_feasible
    sums[BATTERY_LIMIT] = n_limit
    duration = n * dt_s
    sums[ENERGY] = duration
    for j in range(len(ENERGY_ROWS)):
        sums[ENERGY + 1 + j] = sums[MEANS + ENERGY_ROWS[j]] * duration
    for j in range(TOTAL_VALUES):
        sums[TOTALS + j] = totals[j] + sums[ENERGY + j]
        if finite_current:  # (else the battery refuses the block: the totals stay)
            totals[j] = sums[TOTALS + j]
    sums[VELOCITY_RMS] = np.sqrt(sums[SUM_V2] / n)
    return OK


_PRELOADED = False


def preload(c: FloatArray) -> None:
    """Compile or load :func:`process_block` for contiguous and strided blocks, once a process.

    (See ``quarter_car_node.car_kernel.preload``: before the loop, not in its first block.)

    Args:
        c: A chain's constants (:func:`chain_constants`).
    """
    global _PRELOADED
    if _PRELOADED:
        return
    for samples in (np.zeros(2), np.zeros((2, 2))[:, 0]):  # contiguous, strided
        process_block(
            c, samples, samples, False, True, 0.0, 1.0, 1e-3, np.empty((ARRAY_ROWS, 2)),
            np.empty((2, 2), dtype=np.bool_), np.empty(SUMS), np.zeros(TOTAL_VALUES),
        )  # fmt: skip
    _PRELOADED = True
