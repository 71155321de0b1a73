"""Power flows of the chain sample by sample (the averaged model at the physics rate).

Each physics sample carries the damper velocity v_d and the force F the car applied; the
machine current is i = F/K (the converter's current loop makes it so) and the mechanical
power F·v_d = e·i enters the machine. The flows below split it, per sample and vectorised,
along one of three paths:

* **passive boost** (regenerative, converter on): the bridge diodes rectify, the filter
  capacitor sits at V_in = K·|v| − (R_coil + 2·R_on)·|i| − 2·V_f, and the boost stage runs
  at the duty cycle that makes its input draw |i| (:func:`~boost_converter_node.averaged.
  duty_for_input_current`, exact periodic steady state in CCM or DCM). Possible while
  V_in > 0, D <= D_max, and the current is not above what the boost passes at D = 0;
* **passive direct** (regenerative, converter off): the bridge straight on the battery;
  the current is what the circuit gives, max(K·|v| − 2·V_f − OCV, 0)/(R_coil + 2·R_on + R_b)
  (the dead zone);
* **synchronous** (active mode, and any sample the passive hardware cannot realise): the
  bridge's MOSFETs conduct as an H-bridge (2·R_sw in the path) and the converter runs
  bidirectionally between the DC link and the battery (conduction losses R_L and R_sw on
  the battery current); power may flow either way.

On every path the battery current follows from the power that reaches the battery,
(OCV + R_b·I)·I = P, so the split closes: F·v = coil + rectifier + switch + converter +
battery internal + stored (+ what a battery at its power limit could not give).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from boost_converter_node.averaged import DutySolver, DutySolverConstants, _copyto, _count
from boost_converter_node.components import BatteryParams
from boost_converter_node.params import PowerChainParams

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class SampleFlows:
    """Per-sample power flows (arrays of the block's length; W unless stated).

    Attributes:
        duty: Duty cycle of the boost stage.
        machine_current_a: |i| (A).
        rectified_voltage_v: Filter capacitor (DC link) voltage (V).
        mechanical_power_w: F·v_d, > 0 absorbed from the motion.
        coil_loss_w: R_coil·i².
        rectifier_loss_w: Bridge loss (diodes, or MOSFETs when synchronous).
        switch_loss_w: Converter switch loss.
        converter_loss_w: Converter inductor and diode loss.
        battery_internal_loss_w: R_b·I_b².
        harvested_power_w: OCV·I_b, into the battery's EMF (< 0 when driving).
        battery_current_a: I_b (A, > 0 charging).
        unmet_power_w: Power a battery at its power limit could not give (<= 0).
        synchronous: Sample on the synchronous (H-bridge) path.
        feasible: Sample realisable by the path it is on (see the path functions).
    """

    duty: Array
    machine_current_a: Array
    rectified_voltage_v: Array
    mechanical_power_w: Array
    coil_loss_w: Array
    rectifier_loss_w: Array
    switch_loss_w: Array
    converter_loss_w: Array
    battery_internal_loss_w: Array
    harvested_power_w: Array
    battery_current_a: Array
    unmet_power_w: Array
    synchronous: BoolArray
    feasible: BoolArray

    @property
    def balance_error_w(self) -> Array:
        """F·v minus everything it went into (W); zero up to rounding."""
        return self.mechanical_power_w - (
            self.coil_loss_w
            + self.rectifier_loss_w
            + self.switch_loss_w
            + self.converter_loss_w
            + self.battery_internal_loss_w
            + self.harvested_power_w
            + self.unmet_power_w
        )


ROWS = (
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
"""The per-sample arrays of :class:`SampleFlows`, in order: the rows of the kernels below."""
(
    DUTY,
    MACHINE_CURRENT,
    RECTIFIED_VOLTAGE,
    MECHANICAL,
    COIL,
    RECTIFIER,
    SWITCH,
    CONVERTER,
    BATTERY_INTERNAL,
    HARVESTED,
    BATTERY_CURRENT,
    UNMET,
) = range(len(ROWS))

# The node runs these once per exchange block on ~20-50 samples, where numpy's cost is per
# call (~0.3 µs), not per element. The kernels (``*_rows``) therefore write the flows
# straight into the rows of one (12, n) array and evaluate exactly the operations of the
# physics above (same operands in the same order: the same floating-point results) in
# cheap calls: constants are 0-d arrays precomputed per chain (:class:`ChainConstants`),
# every ufunc writes into a preallocated row (a positional ``out``: an augmented
# assignment ``a *= b`` costs twice as much), and np.where is skipped where its mask is
# uniform (see the duty solve in :mod:`boost_converter_node.averaged`).

_mul = np.multiply
_add = np.add
_sub = np.subtract
_div = np.divide
_max = np.maximum  # out= by keyword: numpy deprecates a positional one for these two
_min = np.minimum
_gt = np.greater
_and = np.logical_and
_not = np.logical_not


def _c(x: float) -> Array:
    return np.array(x, dtype=np.float64)


class _BatterySide:
    """The battery seen through an extra series resistance: its current for a power."""

    def __init__(self, battery: BatteryParams, extra_resistance_ohm: float = 0.0) -> None:
        v = battery.open_circuit_voltage_v
        r = battery.internal_resistance_ohm + extra_resistance_ohm
        self.v = _c(v)
        self.v_sq = _c(v * v)
        self.four_r = _c(4.0 * r)
        self.two = _c(2.0)
        self.zero = _c(0.0)
        self.limited_current = _c(-v / (2.0 * r))
        self.max_power = _c(v * v / (4.0 * r))

    def current_for_power(
        self, power_w: Array, out: Array, tmp: Array, p_in_nonnegative: bool = False
    ) -> None:
        """:meth:`BatteryParams.current_for_terminal_power` (with this extra resistance)."""
        _mul(power_w, self.four_r, tmp)
        _add(tmp, self.v_sq, tmp)
        if not p_in_nonnegative:
            _max(tmp, self.zero, out=tmp)
        np.sqrt(tmp, tmp)
        _add(tmp, self.v, tmp)
        _mul(power_w, self.two, out)
        _div(out, tmp, out)

    def solve_into(
        self, power_w: Array, current_out: Array, unmet_out: Array, ws: Workspace
    ) -> None:
        """Battery current and unmet power (<= 0) for power P towards the OCV.

        Solves (OCV + R·I)·I = P; beyond the battery's power limit the current is its
        max-power current and the shortfall is the unmet power.
        """
        disc, limited = ws.disc, ws.limited
        _mul(power_w, self.four_r, disc)
        _add(disc, self.v_sq, disc)
        np.less(disc, self.zero, limited)
        if not _count(limited):
            # sqrt(max(disc, 0)) may differ from sqrt(disc) only in the sign of a zero,
            # which adding the OCV (> 0) removes.
            np.sqrt(disc, disc)
            _add(disc, self.v, disc)
            _mul(power_w, self.two, current_out)
            _div(current_out, disc, current_out)
            unmet_out.fill(0.0)
            return
        # Beyond the power limit (no real root) the battery gives its most, V²/(4·R), at V/(2·R).
        _max(disc, self.zero, out=disc)
        np.sqrt(disc, disc)
        _add(disc, self.v, disc)
        _mul(power_w, self.two, current_out)
        _div(current_out, disc, current_out)
        _copyto(current_out, self.limited_current, where=limited)
        unmet_out.fill(0.0)
        _copyto(unmet_out, power_w + self.max_power, where=limited)


class Rows:
    """The (12, n) array of a kernel's flows and views of its rows (``ROWS``), made once.

    Args:
        n: Samples.
    """

    __slots__ = (
        "a",
        "battery_current",
        "battery_internal",
        "coil",
        "converter",
        "current_voltage",
        "duty",
        "harvested",
        "machine_current",
        "mechanical",
        "rectified_voltage",
        "rectifier",
        "switch",
        "switch_converter",
        "unmet",
    )

    def __init__(self, n: int) -> None:
        self.a = np.empty((len(ROWS), n))
        (
            self.duty,
            self.machine_current,
            self.rectified_voltage,
            self.mechanical,
            self.coil,
            self.rectifier,
            self.switch,
            self.converter,
            self.battery_internal,
            self.harvested,
            self.battery_current,
            self.unmet,
        ) = self.a
        self.switch_converter = self.a[SWITCH : CONVERTER + 1]
        self.current_voltage = self.a[MACHINE_CURRENT : RECTIFIED_VOLTAGE + 1]


class Workspace:
    """Work arrays of the kernels for blocks of n samples (reused from call to call).

    Args:
        c: The chain's constants.
        n: Samples per block.
    """

    def __init__(self, c: ChainConstants, n: int) -> None:
        self.n = n
        f = np.empty((13, n))
        (
            self.ks,
            self.v_in,
            self.p_in,
            self.v_o,
            self.i_t,
            self.loss,
            self.drawn,
            self.scale,
            self.p_out,
            self.disc,
            self.tmp,
            self.tmp2,
            self.tmp3,
        ) = f
        b = np.empty((5, n), dtype=bool)
        self.limited, self.feasible, self.feasible_sync, self.bt, self.bt2 = b
        # for a caller that consumes them at once
        self.passive = Rows(n)
        self.sync = Rows(n)
        self.duty = DutySolver(c.duty, n)


class ChainConstants:
    """What the flow kernels need of a chain, computed once per PowerChainParams.

    Args:
        params: The chain.
    """

    def __init__(self, params: PowerChainParams) -> None:
        m, rect, boost, bat = params.machine, params.rectifier, params.boost, params.battery
        k = m.machine_constant_n_per_a
        r_c = m.coil_resistance_ohm
        r_on = rect.diode.on_resistance_ohm
        v_oc, r_b = bat.open_circuit_voltage_v, bat.internal_resistance_ohm
        self.params = params
        self.converter = params.converter_enabled
        self.zero = _c(0.0)
        self.one = _c(1.0)
        self.k = _c(k)
        self.inv_k = _c(1.0 / k)
        self.r_c = _c(r_c)
        self.r_front = _c(r_c + 2.0 * r_on)
        self.drop = _c(rect.drop_v)
        self.two_r_sw = _c(2.0 * rect.switch_resistance_ohm)
        self.v_oc = _c(v_oc)
        self.r_b = _c(r_b)
        self.direct_resistance = _c(params.loop_resistance_ohm + r_b)
        self.direct_tolerance = _c(1e-6)
        self.max_duty = _c(boost.max_duty)
        self.inv_t = _c(1.0 / boost.period_s)
        self.r_rect = _c(rect.resistance_ohm)
        self.r_sw_boost = _c(boost.switch_resistance_ohm)
        self.r_l_boost = _c(boost.inductor_resistance_ohm)
        self.battery = _BatterySide(bat)
        r_x = boost.inductor_resistance_ohm + boost.switch_resistance_ohm
        self.battery_through_converter = _BatterySide(bat, r_x)
        self.duty = DutySolverConstants(boost)
        self._workspaces: dict[int, Workspace] = {}

    def workspace(self, n: int) -> Workspace:
        """Work arrays for n samples, kept for reuse: for one caller at a time."""
        ws = self._workspaces.get(n)
        if ws is None:
            if len(self._workspaces) >= 8:
                self._workspaces.clear()
            ws = self._workspaces[n] = Workspace(self, n)
        return ws


def _battery_rows(
    c: ChainConstants, rows: Rows, power_w: Array, side: _BatterySide, ws: Workspace
) -> None:
    """Battery current, unmet power, internal loss and power into the OCV, into ``rows``."""
    i_b = rows.battery_current
    side.solve_into(power_w, i_b, rows.unmet, ws)
    loss = rows.battery_internal
    _mul(c.r_b, i_b, loss)
    _mul(loss, i_b, loss)
    _mul(c.v_oc, i_b, rows.harvested)


def _coil_rectifier_rows(c: ChainConstants, rows: Rows, current_a: Array, tmp: Array) -> None:
    """R_coil·i² and the bridge's 2·V_f·i + 2·R_on·i², into ``rows``."""
    coil, rect = rows.coil, rows.rectifier
    _mul(c.r_c, current_a, coil)
    _mul(coil, current_a, coil)
    _mul(c.r_rect, current_a, rect)
    _mul(rect, current_a, rect)
    _mul(c.drop, current_a, tmp)
    _add(rect, tmp, rect)


def boost_rows(
    c: ChainConstants,
    speed_mps: Array,
    current_a: Array,
    iterations: int = 2,
    ws: Workspace | None = None,
    nonnegative_current: bool = False,
) -> tuple[Rows, BoolArray]:
    """:func:`boost_flows` as rows (``ROWS``) of 1-D samples, and ``feasible``.

    With ``ws`` given, the results live in it (``ws.passive``, ``ws.feasible``) until its
    next use; else they are new arrays. ``nonnegative_current`` tells that the currents
    are known >= 0 (as |F|/K), which the inversion would otherwise clip to.
    """
    n = speed_mps.size
    fresh = ws is None
    if ws is None:
        ws = Workspace(c, n)
    rows = Rows(n) if fresh else ws.passive
    ks, v_in, p_in, v_o, tmp = ws.ks, ws.v_in, ws.p_in, ws.v_o, ws.tmp
    zero = c.zero
    _mul(c.k, speed_mps, ks)
    _mul(c.r_front, current_a, v_in)
    _sub(ks, v_in, v_in)
    _sub(v_in, c.drop, v_in)
    v_in_pos = rows.rectified_voltage
    _max(v_in, zero, out=v_in_pos)
    rows.machine_current[...] = current_a
    _mul(v_in_pos, current_a, p_in)
    # The output voltage depends on what reaches the battery, which depends on the duty's
    # losses: solve at the lossless output voltage, then again (warm) at the corrected one.
    bat = c.battery
    # (OCV² + 4·R·P with P >= 0 needs no floor at 0 before its square root)
    bat.current_for_power(p_in, v_o, tmp, p_in_nonnegative=True)
    _mul(v_o, c.r_b, v_o)
    _add(v_o, c.v_oc, v_o)
    solver = ws.duty
    if nonnegative_current:
        i_t = current_a  # max(i, 0) is i, bit for bit
    else:
        i_t = ws.i_t
        _max(current_a, zero, out=i_t)
    # (i_t > 0 is current > 0, also where it was clipped)
    solver.set_points(v_in_pos, i_t, rows.current_voltage)
    loss = ws.loss
    with np.errstate(divide="ignore", invalid="ignore"):
        solver.solve(0, v_o, iterations)
        inductor, switch, diode = solver.losses(0)
        _add(inductor, switch, loss)
        _add(loss, diode, loss)
        _sub(p_in, loss, loss)
        bat.current_for_power(loss, v_o, tmp)
        _mul(v_o, c.r_b, v_o)
        _add(v_o, c.v_oc, v_o)
        solver.solve(1, v_o, 2, start=solver.d[0], start_slot=0)
        # Scale the converter's losses to the asked current (the inversion leaves ~1e-7);
        # 0 where nothing is drawn.
        drawn, scale, bt = ws.drawn, ws.scale, ws.bt
        _add(solver.q1[1], solver.q2[1], drawn)
        _mul(drawn, c.inv_t, drawn)
        _div(current_a, drawn, scale)
        _gt(drawn, zero, bt)
        if _count(bt) != n:
            _not(bt, bt)
            _copyto(scale, zero, where=bt)
    duty = rows.duty
    duty[...] = solver.d[1]
    inductor, switch, diode = solver.losses(1)
    sw, conv, p_out = rows.switch, rows.converter, ws.p_out
    _mul(switch, scale, sw)
    _add(inductor, diode, inductor)
    _mul(inductor, scale, conv)
    _sub(p_in, sw, p_out)
    _sub(p_out, conv, p_out)
    _battery_rows(c, rows, p_out, bat, ws)
    _coil_rectifier_rows(c, rows, current_a, tmp)
    _mul(ks, current_a, rows.mechanical)
    feasible = ws.feasible
    _gt(v_in, zero, feasible)
    _gt(feasible, solver.needs_negative[1], feasible)  # and not needs_negative
    np.less_equal(duty, c.max_duty, bt)
    _and(feasible, bt, feasible)
    return rows, (feasible.copy() if fresh else feasible)


def direct_rows(
    c: ChainConstants, speed_mps: Array, current_a: Array, ws: Workspace | None = None
) -> tuple[Rows, BoolArray]:
    """:func:`direct_flows` as rows (``ROWS``) of 1-D samples, and ``feasible``.

    With ``ws`` given, the results live in it (``ws.passive``, ``ws.feasible``).
    """
    n = speed_mps.size
    fresh = ws is None
    if ws is None:
        ws = Workspace(c, n)
    rows = Rows(n) if fresh else ws.passive
    ks, i_own, p, tmp = ws.ks, ws.v_in, ws.p_in, ws.tmp
    _mul(c.k, speed_mps, ks)
    _sub(ks, c.drop, i_own)
    _sub(i_own, c.v_oc, i_own)
    _max(i_own, c.zero, out=i_own)
    _div(i_own, c.direct_resistance, i_own)
    _coil_rectifier_rows(c, rows, current_a, tmp)
    mech = rows.mechanical
    _mul(ks, current_a, mech)
    _sub(mech, rows.coil, p)
    _sub(p, rows.rectifier, p)
    _battery_rows(c, rows, p, c.battery, ws)
    v_rect = rows.rectified_voltage
    _mul(rows.battery_current, c.r_b, v_rect)
    _add(v_rect, c.v_oc, v_rect)
    rows.duty.fill(0.0)
    rows.switch_converter.fill(0.0)
    rows.machine_current[...] = current_a
    err = tmp
    _sub(current_a, i_own, err)
    np.absolute(err, err)
    _add(i_own, c.one, i_own)
    _mul(i_own, c.direct_tolerance, i_own)
    feasible = np.empty(n, dtype=bool) if fresh else ws.feasible
    np.less_equal(err, i_own, feasible)
    return rows, feasible


def synchronous_rows(
    c: ChainConstants,
    velocity_mps: Array,
    force_n: Array,
    power_w: Array | None = None,
    ws: Workspace | None = None,
) -> tuple[Rows, BoolArray]:
    """:func:`synchronous_flows` as rows (``ROWS``) of 1-D samples, and ``feasible``.

    ``power_w``, if given, is F·v (as the caller has it already). With ``ws`` given, the
    results live in it (``ws.sync``, ``ws.feasible_sync``).
    """
    n = velocity_mps.size
    fresh = ws is None
    if ws is None:
        ws = Workspace(c, n)
    rows = Rows(n) if fresh else ws.sync
    i, r_i, v_t, p_link = ws.tmp2, ws.tmp3, ws.disc, ws.p_out
    _div(force_n, c.k, i)
    _mul(c.r_c, i, r_i)
    coil = rows.coil
    _mul(r_i, i, coil)
    _mul(c.k, velocity_mps, v_t)
    _sub(v_t, r_i, v_t)
    abs_i = rows.machine_current
    np.absolute(i, abs_i)
    bridge = rows.rectifier
    _mul(c.two_r_sw, i, bridge)
    _mul(bridge, i, bridge)
    mech = rows.mechanical
    if power_w is None:
        _mul(force_n, velocity_mps, mech)
    else:
        mech[...] = power_w
    _sub(mech, coil, p_link)
    _sub(p_link, bridge, p_link)
    need_v = ws.tmp  # |v_t| + 2·R_sw·|i|
    np.absolute(v_t, need_v)
    _mul(c.two_r_sw, abs_i, r_i)
    _add(need_v, r_i, need_v)
    i_b = rows.battery_current
    v_link = rows.rectified_voltage
    feasible = np.empty(n, dtype=bool) if fresh else ws.feasible_sync
    if c.converter:
        c.battery_through_converter.solve_into(p_link, i_b, rows.unmet, ws)
        v_bt = v_t
        _mul(i_b, c.r_b, v_bt)
        _add(v_bt, c.v_oc, v_bt)
        _max(v_bt, need_v, out=v_link)
        duty = rows.duty
        _div(v_bt, v_link, duty)
        _sub(c.one, duty, duty)
        sw, conv = rows.switch, rows.converter
        _mul(c.r_sw_boost, i_b, sw)
        _mul(sw, i_b, sw)
        _mul(c.r_l_boost, i_b, conv)
        _mul(conv, i_b, conv)
        np.less_equal(duty, c.max_duty, feasible)
    else:
        c.battery.solve_into(p_link, i_b, rows.unmet, ws)
        _mul(i_b, c.r_b, v_link)
        _add(v_link, c.v_oc, v_link)
        rows.duty.fill(0.0)
        rows.switch_converter.fill(0.0)
        np.less_equal(need_v, v_link, feasible)
    loss = rows.battery_internal
    _mul(c.r_b, i_b, loss)
    _mul(loss, i_b, loss)
    _mul(c.v_oc, i_b, rows.harvested)
    np.equal(rows.unmet, c.zero, ws.bt)
    _and(feasible, ws.bt, feasible)
    return rows, feasible


def idle_column(duty: float, rectified_voltage_v: float) -> Array:
    """The rows of :func:`zero_flows` as a (12, 1) column."""
    col = np.zeros((len(ROWS), 1))
    col[DUTY] = duty
    col[RECTIFIED_VOLTAGE] = rectified_voltage_v
    return col


_CONSTANTS: dict[int, ChainConstants] = {}


def chain_constants(params: PowerChainParams) -> ChainConstants:
    """The constants of a chain (kept for the last few parameter objects)."""
    c = _CONSTANTS.get(id(params))
    if c is None or c.params is not params:
        if len(_CONSTANTS) >= 16:
            _CONSTANTS.clear()
        c = _CONSTANTS[id(params)] = ChainConstants(params)
    return c


def _flat(*arrays: npt.ArrayLike) -> tuple[tuple[int, ...], list[Array]]:
    b = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    return b[0].shape, [a.reshape(-1) for a in b]


def flows_from_rows(
    rows: Array,
    synchronous: BoolArray | bool,
    feasible: BoolArray | bool,
    shape: tuple[int, ...] | None = None,
) -> SampleFlows:
    """SampleFlows from kernel rows and masks (a bool for a uniform mask)."""
    shape = rows.shape[1:] if shape is None else shape
    arrays = {name: row.reshape(shape) for name, row in zip(ROWS, rows, strict=True)}
    return SampleFlows(
        **arrays,
        synchronous=np.full(shape, synchronous, dtype=bool)
        if isinstance(synchronous, bool)
        else synchronous.reshape(shape),
        feasible=np.full(shape, feasible, dtype=bool)
        if isinstance(feasible, bool)
        else feasible.reshape(shape),
    )


def boost_flows(
    params: PowerChainParams, speed_mps: Array, current_a: Array, iterations: int = 2
) -> SampleFlows:
    """Passive bridge and boost stage carrying |i| at |v| (regenerative, converter on).

    Args:
        params: The chain.
        speed_mps: |v_d| per sample (m/s).
        current_a: |i| per sample (A), the current the force asks for.
        iterations: Steps of the first duty-cycle inversion (the second, warm, takes 2).

    Returns:
        The flows; ``feasible`` marks samples with V_in > 0, 0 <= D <= D_max.
    """
    shape, (speed, current) = _flat(speed_mps, current_a)
    rows, feasible = boost_rows(chain_constants(params), speed, current, iterations)
    return flows_from_rows(rows.a, False, feasible, shape)


def direct_current_a(params: PowerChainParams, speed_mps: Array) -> Array:
    """Current of the bridge straight on the battery at |v| (A): zero in the dead zone."""
    m, rect, bat = params.machine, params.rectifier, params.battery
    emf = m.machine_constant_n_per_a * speed_mps
    return np.maximum(emf - rect.drop_v - bat.open_circuit_voltage_v, 0.0) / (
        params.loop_resistance_ohm + bat.internal_resistance_ohm
    )


def direct_flows(params: PowerChainParams, speed_mps: Array, current_a: Array) -> SampleFlows:
    """Passive bridge straight on the battery carrying |i| (regenerative, converter off).

    Args:
        params: The chain.
        speed_mps: |v_d| per sample (m/s).
        current_a: |i| per sample (A).

    Returns:
        The flows; ``feasible`` marks samples whose current is the circuit's own.
    """
    shape, (speed, current) = _flat(speed_mps, current_a)
    rows, feasible = direct_rows(chain_constants(params), speed, current)
    return flows_from_rows(rows.a, False, feasible, shape)


def synchronous_flows(
    params: PowerChainParams, velocity_mps: Array, force_n: Array
) -> SampleFlows:
    """H-bridge and bidirectional converter making force F at velocity v (either direction).

    The DC link sits at the battery's terminal voltage, or higher when the bridge needs
    more (the converter boosts from the battery, duty 1 − V_batt/V_link). Without the
    converter the link is the battery and ``feasible`` is False where the bridge would
    need more voltage than the battery gives.

    Args:
        params: The chain.
        velocity_mps: v_d per sample (m/s).
        force_n: F per sample (N).

    Returns:
        The flows.
    """
    shape, (v, f) = _flat(velocity_mps, force_n)
    rows, feasible = synchronous_rows(chain_constants(params), v, f)
    return flows_from_rows(rows.a, True, feasible, shape)


def select(mask: BoolArray, a: SampleFlows, b: SampleFlows) -> SampleFlows:
    """Per sample: ``a`` where mask, else ``b``."""
    return SampleFlows(
        **{
            name: np.where(mask, getattr(a, name), getattr(b, name))
            for name in SampleFlows.__dataclass_fields__
        }
    )


def zero_flows(shape: tuple[int, ...], duty: float, rectified_voltage_v: float) -> SampleFlows:
    """No current: the machine is open or in its dead band."""
    z = np.zeros(shape)
    return SampleFlows(
        duty=np.full(shape, duty),
        machine_current_a=z,
        rectified_voltage_v=np.full(shape, rectified_voltage_v),
        mechanical_power_w=z,
        coil_loss_w=z,
        rectifier_loss_w=z,
        switch_loss_w=z,
        converter_loss_w=z,
        battery_internal_loss_w=z,
        harvested_power_w=z,
        battery_current_a=z,
        unmet_power_w=z,
        synchronous=np.zeros(shape, dtype=bool),
        feasible=np.ones(shape, dtype=bool),
    )
