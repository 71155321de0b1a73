"""The quarter car's block step, compiled: its recursion and every output, sample by sample.

This is :meth:`quarter_car_node.integrator.QuarterCar.step_block`'s kernel.

The step is the exact affine map of the regime the law is in at the start of the step
(:mod:`quarter_car_node.integrator`), written as the reference loop writes it, term by
term from the left, so the states are the reference's to the bit. The outputs are the
:class:`~quarter_car_node.integrator.BlockResult` properties, each with the operations of
its numpy expression; the two that numpy leaves to BLAS (the gains' dot product in the
force, the accelerations' matrix products, which OpenBLAS sums with fused multiply-adds in
an order of its own) are sums of four and of three products here, from the left: they
differ from the reference by at most a few units of the last place of their largest term.

Tables: a law needs three exact discretisations (:func:`~quarter_car_node.integrator.
discretise`), each as 28 numbers (Φ row-major, then p, q and the constant-force response):
``INSIDE`` (the law's own gains inside the dead band, its linear gains without one),
``LINEAR`` (the linear gains g + c_e·[0, 0, −1, 1], above or below the band) and ``FREE``
(no gains: the saturated force is a constant).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from regen_graph.kernels import kernel, maximum, minimum, pairwise_sum

FloatArray = npt.NDArray[np.float64]

CHANNELS: tuple[str, ...] = (
    "time_s",
    "road_elevation_m",
    "body_acceleration_mps2",
    "wheel_acceleration_mps2",
    "suspension_travel_m",
    "dynamic_tyre_load_n",
    "damper_velocity_mps",
    "actuator_force_n",
    "damper_power_w",
    "actuator_power_w",
    "body_position_m",
    "wheel_position_m",
    "body_velocity_mps",
    "wheel_velocity_mps",
    "tyre_deflection_m",
    "mechanical_damper_force_n",
    "road_rate_mps",
)
"""The rows of :func:`step_block`'s output (BlockResult fields and properties): first the
``LOOP_SIGNALS`` the reference closed loop keeps, then the states (``STATES``, in order)."""
LOOP_SIGNALS = 10
STATES = 10
ROWS = len(CHANNELS)
WORK_ROWS = ROWS + 1
"""Rows of :func:`step_into`'s work table: :func:`step_block`'s, then room for the sums."""
(
    _TIME,
    _ROAD,
    _BODY_ACC,
    _WHEEL_ACC,
    _TRAVEL,
    _TYRE_LOAD,
    _DAMPER_V,
    _FORCE,
    _DAMPER_P,
    _ACTUATOR_P,
    _Y1,
    _Y2,
    _Y1D,
    _Y2D,
    _DEFLECTION,
    _MECH_FORCE,
    _RATE,
) = range(ROWS)

INSIDE, LINEAR, FREE = 0, 1, 2
"""The three step tables of a law (rows of the ``tables`` argument)."""
TABLE = 28
"""Numbers in a step table."""

LAW_VALUES = 7
"""``law``: the four gains, c_e (N·s/m), v_db (m/s), F_max (N, inf for none)."""
CAR_VALUES = 18
"""``car``: rows 2 and 3 of A (8), rows 2 and 3 of B (6), c_mech, k2, c2 and dt."""

OK, NON_FINITE_ROAD = 0, 1
"""Return codes of :func:`step_block`."""


def car_values(
    a: FloatArray, b: FloatArray, c_mech: float, k2: float, c2: float, dt: float
) -> FloatArray:
    """The ``car`` argument from the state-space matrices and the constants."""
    return np.concatenate((a[2:].reshape(-1), b[2:].reshape(-1), [c_mech, k2, c2, dt]))


@kernel
def _dz_force(
    x0: float, x1: float, x2: float, x3: float, law: FloatArray
) -> float:  # pragma: no cover - compiled
    """ActuatorLaw.force at one state: clip(g·x + c_e·dz(v_d, v_db), ±F_max)."""
    v = x3 - x2
    m = maximum(abs(v) - law[5], 0.0)
    s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else (0.0 if v == 0.0 else v))  # np.sign
    f = law[0] * x0 + law[1] * x1 + law[2] * x2 + law[3] * x3 + law[4] * (s * m)
    return minimum(maximum(f, -law[6]), law[6])  # np.clip


@kernel
def _row(
    t: FloatArray, o: int, x0: float, x1: float, x2: float, x3: float, u: float, un: float, r: int
) -> float:  # pragma: no cover - compiled
    """Row r of a step table at ``t[o:]``: Φ[r]·x + p[r]·y0(t) + q[r]·y0(t + dt), from the left."""
    j = o + 4 * r
    return (t[j] * x0 + t[j + 1] * x1 + t[j + 2] * x2 + t[j + 3] * x3 + t[o + 16 + r] * u) + t[
        o + 20 + r
    ] * un


@kernel
def step_block(
    x: FloatArray,
    y0_start: float,
    road: FloatArray,
    tables: FloatArray,
    law: FloatArray,
    linear: bool,
    car: FloatArray,
    steps_start: int,
    out: FloatArray,
) -> int:  # pragma: no cover - compiled
    """Advance ``x`` (in place) over the road samples and fill ``out``.

    Args:
        x: State [y1, y2, ẏ1, ẏ2] at the block's start; the last state on return.
        y0_start: Road elevation at the block's start (m).
        road: Road elevation at the ends of the steps (m).
        tables: The law's three step tables (3 × 28).
        law: ``LAW_VALUES``.
        linear: The law has neither dead band nor saturation.
        car: ``CAR_VALUES``.
        steps_start: Steps taken before the block (for the sample times).
        out: The outputs (``ROWS`` × n, ``CHANNELS``; rows beyond are left).

    Returns:
        ``OK``, or ``NON_FINITE_ROAD`` (nothing done).
    """
    n = road.size
    for i in range(n):
        if not np.isfinite(road[i]):
            return NON_FINITE_ROAD
    g0, g1, g2, g3 = law[0], law[1], law[2], law[3]
    ce = law[4]
    vdb = law[5]
    fmax = law[6]
    offset = ce * vdb
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    u = y0_start
    # The tables through one flat view, table j at 28·j.
    t = tables.reshape(-1)
    for i in range(n):
        un = road[i]
        if linear:
            o = INSIDE * TABLE
            n0 = _row(t, o, x0, x1, x2, x3, u, un, 0)
            n1 = _row(t, o, x0, x1, x2, x3, u, un, 1)
            n2 = _row(t, o, x0, x1, x2, x3, u, un, 2)
            x3 = _row(t, o, x0, x1, x2, x3, u, un, 3)
        else:
            # The regime at the start of the step, as QuarterCar._run_piecewise decides it.
            vd = x3 - x2
            if vd > vdb:
                which = LINEAR
                force = -offset
                f = ce * (vd - vdb)
            elif vd < -vdb:
                which = LINEAR
                force = offset
                f = ce * (vd + vdb)
            else:
                which = INSIDE
                force = 0.0
                f = 0.0
            f += g0 * x0 + g1 * x1 + g2 * x2 + g3 * x3
            if f > fmax:
                which = FREE
                force = fmax
            elif f < -fmax:
                which = FREE
                force = -fmax
            o = which * TABLE
            h0 = t[o + 24] * force
            h1 = t[o + 25] * force
            h2 = t[o + 26] * force
            h3 = t[o + 27] * force
            n0 = _row(t, o, x0, x1, x2, x3, u, un, 0) + h0
            n1 = _row(t, o, x0, x1, x2, x3, u, un, 1) + h1
            n2 = _row(t, o, x0, x1, x2, x3, u, un, 2) + h2
            x3 = _row(t, o, x0, x1, x2, x3, u, un, 3) + h3
        x0, x1, x2 = n0, n1, n2
        out[_Y1, i] = x0
        out[_Y2, i] = x1
        out[_Y1D, i] = x2
        out[_Y2D, i] = x3
        out[_RATE, i] = (un - u) / car[17]
        u = un
    x[0], x[1], x[2], x[3] = x0, x1, x2, x3

    c_mech, k2, c2, dt = car[14], car[15], car[16], car[17]
    for i in range(n):
        x0, x1, x2, x3 = out[_Y1, i], out[_Y2, i], out[_Y1D, i], out[_Y2D, i]
        y0 = road[i]
        rate = out[_RATE, i]
        f = _dz_force(x0, x1, x2, x3, law)
        vd = x3 - x2
        out[_BODY_ACC, i] = (car[0] * x0 + car[1] * x1 + car[2] * x2 + car[3] * x3) + (
            car[8] * y0 + car[9] * rate + car[10] * f
        )
        out[_WHEEL_ACC, i] = (car[4] * x0 + car[5] * x1 + car[6] * x2 + car[7] * x3) + (
            car[11] * y0 + car[12] * rate + car[13] * f
        )
        out[_ROAD, i] = y0
        out[_TRAVEL, i] = x0 - x1
        deflection = x1 - y0
        out[_DEFLECTION, i] = deflection
        out[_DAMPER_V, i] = vd
        out[_MECH_FORCE, i] = c_mech * vd
        out[_FORCE, i] = f
        out[_TYRE_LOAD, i] = k2 * deflection + c2 * (x3 - rate)
        out[_DAMPER_P, i] = (c_mech * vd + f) * vd
        out[_ACTUATOR_P, i] = f * vd
        out[_TIME, i] = np.float64(steps_start + 1 + i) * dt
    return OK


@kernel
def step_into(
    x: FloatArray,
    y0_start: float,
    road: FloatArray,
    tables: FloatArray,
    law: FloatArray,
    linear: bool,
    car: FloatArray,
    steps_start: int,
    rows: FloatArray,
    columns: npt.NDArray[np.int64],
    out: FloatArray,
    sums: FloatArray,
) -> int:  # pragma: no cover - compiled
    """:func:`step_block` into ``rows``, then its rows into the columns of a sample table.

    With each column's sum, as ``np.add.reduce`` takes it (the samples in order, numpy's
    pairwise summation: :func:`regen_graph.kernels.pairwise_sum`), for a caller that keeps
    totals.

    Args:
        x: As :func:`step_block`.
        y0_start: As :func:`step_block`.
        road: As :func:`step_block`.
        tables: As :func:`step_block`.
        law: As :func:`step_block`.
        linear: As :func:`step_block`.
        car: As :func:`step_block`.
        steps_start: As :func:`step_block`.
        rows: Its work and output rows (``WORK_ROWS`` × n: :func:`step_block`'s rows,
            then the stack of the sums).
        columns: For each row of ``CHANNELS``, the column of ``out`` it goes to (< 0: none).
        out: The samples (n × columns), e.g. a block of a run's state table.
        sums: The sum of each column of ``out`` the rows fill (the others are left).

    Returns:
        ``OK``, or ``NON_FINITE_ROAD`` (nothing done).
    """
    status = step_block(x, y0_start, road, tables, law, linear, car, steps_start, rows)
    if status != OK:
        return status
    n = road.size
    flat = rows.reshape(-1)  # (row r at r·n)
    stack = rows[ROWS]
    for r in range(ROWS):
        c = columns[r]
        if c >= 0:
            for i in range(n):
                out[i, c] = rows[r, i]
            sums[c] = pairwise_sum(flat, r * n, n, stack)
    return OK


_PRELOADED = False


def preload() -> None:
    """Compile or load the block steps for contiguous and strided roads, once a process.

    A core calls it when it is built, so that numba's cache load (or a compilation) happens
    before the loop starts rather than in its first block (a paced run would then catch up).
    """
    global _PRELOADED
    if _PRELOADED:
        return
    tables = np.zeros((3, 28))
    law = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.inf])
    car = np.ones(CAR_VALUES)
    columns = np.full(ROWS, -1, dtype=np.int64)
    for samples in (np.zeros(2), np.zeros((2, 2))[:, 0]):  # contiguous, strided
        rows = np.empty((WORK_ROWS, 2))
        step_block(np.zeros(4), 0.0, samples, tables, law, True, car, 0, rows)
        step_into(
            np.zeros(4), 0.0, samples, tables, law, True, car, 0, rows, columns,
            np.empty((2, 1)), np.empty(1),
        )  # fmt: skip
    _PRELOADED = True
