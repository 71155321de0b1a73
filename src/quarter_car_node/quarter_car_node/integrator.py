"""Exact discrete-time integration of the quarter car under a piecewise-linear road.

Over one step of length dt the road elevation is the straight line between two samples
(first-order hold: y0(t_k + τ) = y0_k + (y0_{k+1} − y0_k)·τ/dt, so ẏ0 is constant) and the
actuator force is affine in the state, F = K·x + f. The state then obeys the linear
system ẋ = (A + b_F·K)·x + b_y0·y0 + b_v·ẏ0 + b_F·f, whose solution over the step is
exact through the matrix exponential of the augmented system

    d/dt [x, y0, ẏ0, f] = [[A + b_F·K, b_y0, b_v, b_F], [0, 0, 1, 0], [0, 0, 0, 0], [0, 0, 0, 0]]

    x_{k+1} = Φ·x_k + e_y0·y0_k + e_v·(y0_{k+1} − y0_k)/dt + e_F·f

No truncation error is made for a linear law (no dead band, no saturation): the result is
the exact solution of the continuous system for the interpolated road, for any dt.

With a dead band or a saturation the law of :mod:`regen_graph.wire` is piecewise
affine in the state. Its regime (inside the band; linear above or below it; saturated at
+F_max or −F_max) is decided from the state at the start of each step, and the step uses
that regime's exact affine discretisation. The law is continuous, so the only error is in
the steps where the true trajectory crosses a regime boundary: there the force is wrong by
at most |dF/dt|·dt during part of the step, an impulse of O(dt²) per crossing, and none
is made between crossings. The scheme is therefore first order at worst in dt; in the unit
test (a 2500 N·s/m damper with a 0.05 m/s dead band and a 250 N limit, crossed many times a
second) halving dt divides the velocity error by about 3, and at dt = 1 ms it is 0.4 % of the
velocity range (0.12 % at 0.5 ms). A dead band of 0 is no regime boundary (dz(v, 0) = v).

Two entry points:

* :class:`QuarterCar`, the core of the ROS node: advances a block of steps from its own
  state under an :class:`~regen_graph.wire.ActuatorLaw`, in a compiled loop over
  cached discretisations (:mod:`quarter_car_node.car_kernel`, tens of ns per step; the
  pure-Python loop it was checked against, a few µs per step, is ``kernel="reference"``);
* :func:`simulate`, vectorised over many road realisations at once for the studies
  (linear laws only): modal decomposition of the exact discrete system into first-order
  complex recursions run by ``scipy.signal.lfilter``.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.signal

from quarter_car_node import car_kernel
from quarter_car_node.model import state_space
from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParameterError, VehicleParams
from regen_graph.kernels import COMPILED, Kernel, check_kernel
from regen_graph.wire import ActuatorLaw

FloatArray = npt.NDArray[np.float64]

DAMPER_VELOCITY_GAINS: tuple[float, float, float, float] = (0.0, 0.0, -1.0, 1.0)
"""v_d = ẏ2 − ẏ1 as gains on the state."""


class IntegratorError(ValueError):
    """A bad argument to the integrator (time step, road samples, state, law)."""


# --------------------------------------------------------------------------- discretisation


@dataclass(frozen=True)
class AffineStep:
    """Exact one-step map of the quarter car under F = K·x + f and a first-order-hold road.

    x_{k+1} = phi·x_k + e_y0·y0_k + e_rate·(y0_{k+1} − y0_k)/dt + e_force·f

    Attributes:
        gains: K, the force gains on the state.
        dt_s: Time step (s).
        phi: State transition matrix (4 × 4).
        e_y0: Response to the road elevation at the step start (4,).
        e_rate: Response to the road elevation rate over the step (4,), per m/s.
        e_force: Response to a constant force f (4,), per N.
    """

    gains: tuple[float, float, float, float]
    dt_s: float
    phi: FloatArray
    e_y0: FloatArray
    e_rate: FloatArray
    e_force: FloatArray

    @property
    def from_samples(self) -> tuple[FloatArray, FloatArray]:
        """(p, q) with x_{k+1} = phi·x_k + p·y0_k + q·y0_{k+1} + e_force·f."""
        q = self.e_rate / self.dt_s
        return self.e_y0 - q, q

    def flat(self, force_n: float) -> tuple[float, ...]:
        """Row-major phi, then p, q and the constant-force term, as 28 Python floats."""
        p, q = self.from_samples
        h = self.e_force * force_n
        return tuple(float(v) for v in (*self.phi.reshape(-1), *p, *q, *h))

    @functools.cached_property
    def table(self) -> FloatArray:
        """Row-major phi, then p, q and e_force: the 28 numbers of a compiled step table."""
        p, q = self.from_samples
        return np.concatenate((self.phi.reshape(-1), p, q, self.e_force))


@functools.lru_cache(maxsize=256)
def discretise(
    vehicle: VehicleParams,
    mechanical_damping_ns_per_m: float,
    dt_s: float,
    gains: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
) -> AffineStep:
    """Exact discretisation of the quarter car under the force law F = K·x + f (cached).

    Args:
        vehicle: Vehicle parameters.
        mechanical_damping_ns_per_m: Mechanical suspension damping c (N·s/m).
        dt_s: Time step (s), > 0.
        gains: K, the force gains on [y1, y2, ẏ1, ẏ2] (N/m, N·s/m).

    Raises:
        IntegratorError: if dt is not positive and finite.
    """
    _check_dt(dt_s)
    ss = state_space(vehicle, mechanical_damping_ns_per_m)
    b_force = ss.B[:, 2]
    a_cl = ss.A + np.outer(b_force, np.asarray(gains, dtype=np.float64))
    m = np.zeros((7, 7))
    m[:4, :4] = a_cl
    m[:4, 4] = ss.B[:, 0]
    m[:4, 5] = ss.B[:, 1]
    m[:4, 6] = b_force
    m[4, 5] = 1.0
    e = scipy.linalg.expm(m * dt_s)
    return AffineStep(
        gains=gains,
        dt_s=dt_s,
        phi=e[:4, :4].copy(),
        e_y0=e[:4, 4].copy(),
        e_rate=e[:4, 5].copy(),
        e_force=e[:4, 6].copy(),
    )


def _check_dt(dt_s: float) -> None:
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
        raise IntegratorError(f"time step dt_s must be a positive finite number (s), got {dt_s!r}")


def _mechanical_damping(vehicle: VehicleParams, value: float | None) -> float:
    if value is None:
        return vehicle.c1
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
        raise VehicleParameterError(
            f"mechanical_damping_ns_per_m must be finite and >= 0 (N·s/m), got {value!r}"
        )
    return float(value)


def linear_gains(law: ActuatorLaw) -> tuple[float, float, float, float]:
    """Gains K of the law's linear part: g + c_e·[0, 0, −1, 1]."""
    c = law.damping_ns_per_m
    g = law.gains
    return (g[0], g[1], g[2] - c, g[3] + c)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class BlockResult:
    """Samples of a quarter-car run, one realisation (shape (N,)) or many (shape (R, N)).

    The channel properties carry the names of ``graph.STATE_CHANNELS`` so that a node can
    pack them with :meth:`as_array` without restating the layout. A compiled block step
    hands its channels over computed (the kernel's rows, in ``_cache``); the properties
    then return those rows, which are what their expressions give (see
    :mod:`quarter_car_node.car_kernel`).

    Attributes:
        vehicle: The vehicle.
        mechanical_damping_ns_per_m: Mechanical suspension damping c_mech (N·s/m).
        time_s: Sample times (s), shape (N,).
        states: [y1, y2, ẏ1, ẏ2] at the samples, shape (..., N, 4).
        road_y0: Road elevation y0 at the samples (m), shape (..., N).
        road_rate_mps: Road elevation rate ẏ0 (m/s) over the step ending at each sample.
        force_n: Actuator force F_act at the samples (N), by the law at the sample state.
    """

    vehicle: VehicleParams
    mechanical_damping_ns_per_m: float
    time_s: FloatArray
    states: FloatArray
    road_y0: FloatArray
    road_rate_mps: FloatArray
    force_n: FloatArray
    _cache: dict[str, FloatArray] = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.states.shape[-2])

    @property
    def body_position_m(self) -> FloatArray:
        """y1 (m)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["body_position_m"]]
        return self.states[..., 0]

    @property
    def wheel_position_m(self) -> FloatArray:
        """y2 (m)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["wheel_position_m"]]
        return self.states[..., 1]

    @property
    def body_velocity_mps(self) -> FloatArray:
        """ẏ1 (m/s)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["body_velocity_mps"]]
        return self.states[..., 2]

    @property
    def wheel_velocity_mps(self) -> FloatArray:
        """ẏ2 (m/s)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["wheel_velocity_mps"]]
        return self.states[..., 3]

    @property
    def body_acceleration_mps2(self) -> FloatArray:
        """ÿ1 (m/s²), dynamic (gravity not included)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["body_acceleration_mps2"]]
        return self._accelerations()[0]

    @property
    def wheel_acceleration_mps2(self) -> FloatArray:
        """ÿ2 (m/s²)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["wheel_acceleration_mps2"]]
        return self._accelerations()[1]

    @property
    def road_elevation_m(self) -> FloatArray:
        """y0 (m)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["road_elevation_m"]]
        return self.road_y0

    @property
    def suspension_travel_m(self) -> FloatArray:
        """y1 − y2 (m)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["suspension_travel_m"]]
        return self.states[..., 0] - self.states[..., 1]

    @property
    def tyre_deflection_m(self) -> FloatArray:
        """y2 − y0 (m)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["tyre_deflection_m"]]
        return self.states[..., 1] - self.road_y0

    @property
    def damper_velocity_mps(self) -> FloatArray:
        """v_d = ẏ2 − ẏ1 (m/s), compression positive."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["damper_velocity_mps"]]
        return self.states[..., 3] - self.states[..., 2]

    @property
    def mechanical_damper_force_n(self) -> FloatArray:
        """c_mech·v_d (N), on the body."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["mechanical_damper_force_n"]]
        return self.mechanical_damping_ns_per_m * self.damper_velocity_mps

    @property
    def actuator_force_n(self) -> FloatArray:
        """F_act (N), on the body (+), on the wheel (−)."""
        return self.force_n

    @property
    def dynamic_tyre_load_n(self) -> FloatArray:
        """k2·(y2 − y0) + c2·(ẏ2 − ẏ0) (N)."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["dynamic_tyre_load_n"]]
        v = self.vehicle
        return v.k2 * self.tyre_deflection_m + v.c2 * (self.states[..., 3] - self.road_rate_mps)

    @property
    def damper_power_w(self) -> FloatArray:
        """(c_mech·v_d + F_act)·v_d (W): absorbed from the motion by damper and machine."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["damper_power_w"]]
        v_d = self.damper_velocity_mps
        return (self.mechanical_damping_ns_per_m * v_d + self.force_n) * v_d

    @property
    def actuator_power_w(self) -> FloatArray:
        """F_act·v_d (W): > 0 the machine absorbs (harvests), < 0 it drives."""
        rows = self._cache.get("rows")
        if rows is not None:
            return rows[_ROW["actuator_power_w"]]
        return self.force_n * self.damper_velocity_mps

    def channel_rows(self) -> FloatArray | None:
        """The compiled step's output rows (``car_kernel.CHANNELS``), if any.

        A view, for a caller that copies what it keeps (the reference loop's glue).
        """
        return self._cache.get("rows")

    def _accelerations(self) -> tuple[FloatArray, FloatArray]:
        if "acc" not in self._cache:
            ss = state_space(self.vehicle, self.mechanical_damping_ns_per_m)
            x = self.states
            u = np.stack([self.road_y0, self.road_rate_mps, self.force_n], axis=-1)
            acc = x @ ss.A[2:].T + u @ ss.B[2:].T
            self._cache["acc"] = acc
        acc = self._cache["acc"]
        return acc[..., 0], acc[..., 1]

    def channel(self, name: str) -> FloatArray:
        """One channel by its ``graph.STATE_CHANNELS`` name.

        Raises:
            IntegratorError: if there is no such channel.
        """
        if name.startswith("_") or not isinstance(getattr(type(self), name, None), property):
            raise IntegratorError(f"a quarter-car result has no channel {name!r}")
        return np.asarray(getattr(self, name), dtype=np.float64)

    def as_array(self, channels: Sequence[str]) -> FloatArray:
        """Channels stacked on the last axis, shape (..., N, len(channels))."""
        rows = self._cache.get("rows")
        if rows is not None and all(c in _PROPERTY_ROW for c in channels):
            return np.ascontiguousarray(rows[[_PROPERTY_ROW[c] for c in channels]].T)
        return np.stack([self.channel(c) for c in channels], axis=-1)


_ROW: dict[str, int] = {name: i for i, name in enumerate(car_kernel.CHANNELS)}
_PROPERTY_ROW = {
    name: i for name, i in _ROW.items() if isinstance(getattr(BlockResult, name, None), property)
}
"""The rows that are channels (properties) of a BlockResult, for :meth:`BlockResult.as_array`."""


def _channel_columns(channels: Sequence[str]) -> npt.NDArray[np.int64]:
    """The column of each row of the compiled step in a table of ``channels`` (−1: none).

    The rows are ``car_kernel.CHANNELS``.

    Raises:
        IntegratorError: a channel that is not a :class:`BlockResult` property.
    """
    columns = np.full(car_kernel.ROWS, -1, dtype=np.int64)
    for j, name in enumerate(channels):
        if name not in _PROPERTY_ROW:
            raise IntegratorError(f"a quarter-car result has no channel {name!r}")
        columns[_PROPERTY_ROW[name]] = j
    return columns


def _block_result(**values: Any) -> BlockResult:
    """A BlockResult from all its field values, without the frozen dataclass's __init__.

    Its generated __init__ sets each field through object.__setattr__, which is a
    noticeable part of a compiled block step; it does nothing else (no __post_init__).
    """
    obj = object.__new__(BlockResult)
    obj.__dict__.update(values)
    return obj


# --------------------------------------------------------------------------- the node's core

# Regimes of a piecewise-affine law, decided at the start of each step.
_INSIDE, _ABOVE, _BELOW, _SAT_POS, _SAT_NEG = range(5)


class QuarterCar:
    """The quarter car advanced block by block under an actuator law (the node's core).

    The state starts at rest, with the road at y0(0) = 0. Each call to :meth:`step_block`
    takes the road samples at t + dt, ..., t + N·dt and keeps the last one as the start of
    the next step (the road between samples is a straight line).

    Args:
        vehicle: Vehicle parameters.
        dt_s: Physics time step (s), > 0.
        mechanical_damping_ns_per_m: Mechanical damping c_mech in parallel with the machine
            (N·s/m); the vehicle's c1 if None. The graph uses 0 or a small residual and lets
            the machine emulate the rest.
        kernel: ``compiled`` (default) or ``reference``, the pure-Python loop the compiled
            one was checked against (its states to the bit; see :mod:`.car_kernel`).

    Raises:
        IntegratorError: if dt is not positive and finite.
        VehicleParameterError: if the mechanical damping is negative.
        KernelError: for an unknown kernel.
    """

    _LAW_CACHE_SIZE = 64

    def __init__(
        self,
        vehicle: VehicleParams = DEFAULT_VEHICLE,
        dt_s: float = 1e-3,
        mechanical_damping_ns_per_m: float | None = None,
        kernel: Kernel = COMPILED,
    ) -> None:
        _check_dt(dt_s)
        self.vehicle = vehicle
        self.dt_s = float(dt_s)
        self.mechanical_damping_ns_per_m = _mechanical_damping(
            vehicle, mechanical_damping_ns_per_m
        )
        self.kernel = check_kernel(kernel)
        if self.kernel == COMPILED:
            car_kernel.preload()
        self._laws: OrderedDict[ActuatorLaw, list[tuple[float, ...] | None]] = OrderedDict()
        # The compiled step: its tables by (gains, c_e, dead band > 0), the car's constants.
        self._tables: dict[tuple[tuple[float, ...], float, bool], FloatArray] = {}
        ss = state_space(vehicle, self.mechanical_damping_ns_per_m)
        self._car = car_kernel.car_values(
            ss.A, ss.B, self.mechanical_damping_ns_per_m, vehicle.k2, vehicle.c2, self.dt_s
        )
        self._last_law: tuple[ActuatorLaw | None, FloatArray, FloatArray, bool] = (
            None,
            np.empty(0),
            np.empty(0),
            False,
        )
        self._x = np.zeros(4)
        self._y0 = 0.0
        self._steps = 0
        # step_into: its work rows, and the last channel layout with each kernel row's column
        self._rows = np.empty((car_kernel.WORK_ROWS, 0))
        self._sums = np.empty(car_kernel.ROWS)  # (the sums nobody asked for)
        self._columns: tuple[Sequence[str] | None, npt.NDArray[np.int64]] = (
            None,
            np.empty(0, dtype=np.int64),
        )

    # ---------------------------------------------------------------- state

    @property
    def state(self) -> FloatArray:
        """Current state [y1, y2, ẏ1, ẏ2] (m, m/s)."""
        return self._x.copy()

    @property
    def road_y0_m(self) -> float:
        """The last road sample (m), the start of the next step."""
        return self._y0

    @property
    def steps(self) -> int:
        """Steps taken since the start (or the last reset)."""
        return self._steps

    @property
    def time_s(self) -> float:
        """Time of the current state (s)."""
        return self._steps * self.dt_s

    def reset(self, state: npt.ArrayLike | None = None, road_y0_m: float = 0.0) -> None:
        """Return to t = 0 with the given state (at rest if None) and road sample.

        Raises:
            IntegratorError: if the state is not 4 finite numbers or the road not finite.
        """
        x = np.zeros(4) if state is None else np.asarray(state, dtype=np.float64)
        if x.shape != (4,) or not np.all(np.isfinite(x)):
            raise IntegratorError(f"state must be 4 finite numbers [y1, y2, ẏ1, ẏ2], got {x!r}")
        if not math.isfinite(road_y0_m):
            raise IntegratorError(f"road_y0_m must be finite (m), got {road_y0_m!r}")
        self._x = np.array(x, dtype=np.float64)
        self._y0 = float(road_y0_m)
        self._steps = 0

    # ---------------------------------------------------------------- laws

    def _regimes(self, law: ActuatorLaw) -> list[tuple[float, ...] | None]:
        regimes = self._laws.get(law)
        if regimes is None:
            regimes = [None] * 5
            self._laws[law] = regimes
            if len(self._laws) > self._LAW_CACHE_SIZE:
                self._laws.popitem(last=False)
        else:
            self._laws.move_to_end(law)
        return regimes

    def _regime(self, law: ActuatorLaw, regime: int) -> tuple[float, ...]:
        c = self.mechanical_damping_ns_per_m
        if regime == _INSIDE and law.dead_band_mps > 0.0:
            return discretise(self.vehicle, c, self.dt_s, law.gains).flat(0.0)
        if regime == _INSIDE:  # no dead band: v_d = 0 exactly is the linear regime too
            return discretise(self.vehicle, c, self.dt_s, linear_gains(law)).flat(0.0)
        if regime in (_ABOVE, _BELOW):
            offset = law.damping_ns_per_m * law.dead_band_mps
            step = discretise(self.vehicle, c, self.dt_s, linear_gains(law))
            return step.flat(-offset if regime == _ABOVE else offset)
        limit = law.force_limit_n if regime == _SAT_POS else -law.force_limit_n
        return discretise(self.vehicle, c, self.dt_s).flat(limit)

    def _step_tables(self, law: ActuatorLaw) -> FloatArray:
        """The compiled step's three tables for a law (the regimes of :meth:`_regime`)."""
        banded = law.dead_band_mps > 0.0
        key = (law.gains, law.damping_ns_per_m, banded)
        tables = self._tables.get(key)
        if tables is None:
            c = self.mechanical_damping_ns_per_m
            lin = discretise(self.vehicle, c, self.dt_s, linear_gains(law))
            inside = discretise(self.vehicle, c, self.dt_s, law.gains) if banded else lin
            free = discretise(self.vehicle, c, self.dt_s)
            tables = np.stack((inside.table, lin.table, free.table))
            if len(self._tables) >= self._LAW_CACHE_SIZE:
                self._tables.clear()
            self._tables[key] = tables
        return tables

    # ---------------------------------------------------------------- stepping

    def step_block(self, road_y0: npt.ArrayLike, law: ActuatorLaw) -> BlockResult:
        """Advance N steps under ``law``; the road samples are at t + dt, ..., t + N·dt.

        Args:
            road_y0: Road elevation samples (m), shape (N,).
            law: The actuator force law for this block.

        Returns:
            The N samples (at the ends of the steps) of every output.

        Raises:
            IntegratorError: if the road samples are not a finite 1-D array.
        """
        road = np.asarray(road_y0, dtype=np.float64)
        if self.kernel == COMPILED and road.ndim == 1:
            return self._step_compiled(road, law)
        if road.ndim != 1 or not np.all(np.isfinite(road)):
            raise IntegratorError(
                f"road_y0 must be a 1-D array of finite elevations (m), got shape {road.shape}"
            )
        y0_start = self._y0
        steps_start = self._steps
        samples = road.tolist()
        if law.is_linear:
            rows = self._run_linear(samples, law)
        else:
            rows = self._run_piecewise(samples, law)
        n = len(samples)
        states = np.array(rows, dtype=np.float64).reshape(n, 4)
        if n:
            self._x = np.array(rows[-1], dtype=np.float64)
            self._y0 = samples[-1]
        self._steps += n
        previous = np.concatenate([[y0_start], road[:-1]])
        return BlockResult(
            vehicle=self.vehicle,
            mechanical_damping_ns_per_m=self.mechanical_damping_ns_per_m,
            time_s=np.arange(steps_start + 1, steps_start + n + 1, dtype=np.float64) * self.dt_s,
            states=states,
            road_y0=road.copy(),
            road_rate_mps=(road - previous) / self.dt_s,
            force_n=law.force(states) if n else np.zeros(0),
        )

    def step_into(
        self,
        road_y0: npt.ArrayLike,
        law: ActuatorLaw,
        out: FloatArray,
        channels: Sequence[str],
        sums: FloatArray | None = None,
    ) -> None:
        """:meth:`step_block`, its channels written into the columns of a sample table.

        The same samples as :meth:`step_block`'s channels, to the bit, without a result
        object: the compiled step writes them straight into ``out`` (a caller's buffer,
        e.g. a block of a run's preallocated table), and each channel's sum over the block
        into ``sums``, as ``np.add.reduce`` takes it, to the bit.

        Args:
            road_y0: Road elevation samples (m), shape (N,).
            law: The actuator force law for this block.
            out: The table to fill, shape (N, C), C >= len(channels); columns beyond the
                channels are left as they are.
            channels: The channel (a :class:`BlockResult` property) of each of the first
                columns.
            sums: Where the channels' sums go (len(channels) or more), if given.

        Raises:
            IntegratorError: if the road samples are not a finite 1-D array, ``out`` has
                another shape, or a channel does not exist.
        """
        road = np.asarray(road_y0, dtype=np.float64)
        known, columns = self._columns
        if channels is not known:  # (a caller hands the same layout block after block)
            columns = _channel_columns(channels)
            self._columns = (channels, columns)
        shape = out.shape
        n = road.size
        if (
            road.ndim != 1
            or len(shape) != 2
            or shape[0] != n
            or shape[1] < len(channels)
            or (sums is not None and sums.shape[0] < len(channels))
        ):
            raise IntegratorError(
                f"road_y0 must be 1-D (got shape {road.shape}), out of shape (N, >= "
                f"{len(channels)}) for its N samples (got {shape}) and sums as long"
            )
        if self.kernel != COMPILED:
            result = self.step_block(road, law)
            for j, name in enumerate(channels):
                out[:, j] = result.channel(name)
                if sums is not None:
                    sums[j] = np.add.reduce(out[:, j])
            return
        last, tables, values, linear = self._last_law
        if law is not last:
            tables, values, linear = self._law_tables(law)
        rows = self._rows
        if rows.shape[1] != n:
            rows = self._work(n)
        status = car_kernel.step_into(
            self._x,
            self._y0,
            road,
            tables,
            values,
            linear,
            self._car,
            self._steps,
            rows,
            columns,
            out,
            self._sums if sums is None else sums,
        )
        self._stepped(road, status)

    def _law_tables(self, law: ActuatorLaw) -> tuple[FloatArray, FloatArray, bool]:
        """The compiled step's tables and values of a law (kept while the law holds)."""
        last, tables, values, linear = self._last_law
        if law is not last:  # (the converter hands over the same law while it holds)
            if (
                last is not None
                and law.gains is last.gains
                and law.damping_ns_per_m == last.damping_ns_per_m
                and law.dead_band_mps == last.dead_band_mps
            ):
                # Only the force limit changed (an active law, block by block): the same
                # tables, which do not depend on it.
                values = values.copy()
                values[6] = law.force_limit_n
            else:
                tables = self._step_tables(law)
                values = np.array(
                    (*law.gains, law.damping_ns_per_m, law.dead_band_mps, law.force_limit_n)
                )
            linear = law.is_linear
            self._last_law = (law, tables, values, linear)
        return tables, values, linear

    def _work(self, n: int) -> FloatArray:
        """The compiled step's rows for blocks of n samples (reused from block to block)."""
        if self._rows.shape[1] != n:
            self._rows = np.empty((car_kernel.WORK_ROWS, n))
        return self._rows

    def _stepped(self, road: FloatArray, status: int) -> None:
        """After a compiled step: refuse a non-finite road, else advance the clock."""
        if status != car_kernel.OK:
            raise IntegratorError(
                f"road_y0 must be a 1-D array of finite elevations (m), got shape {road.shape}"
            )
        n = road.size
        if n:
            self._y0 = road.item(n - 1)
        self._steps += n

    def _step_compiled(self, road: FloatArray, law: ActuatorLaw) -> BlockResult:
        rows = np.empty((car_kernel.ROWS, road.size))
        tables, values, linear = self._law_tables(law)
        status = car_kernel.step_block(
            self._x, self._y0, road, tables, values, linear, self._car, self._steps, rows
        )
        self._stepped(road, status)
        return _block_result(
            vehicle=self.vehicle,
            mechanical_damping_ns_per_m=self.mechanical_damping_ns_per_m,
            time_s=rows[_ROW["time_s"]],
            states=rows[car_kernel.STATES : car_kernel.STATES + 4].T,
            road_y0=rows[_ROW["road_elevation_m"]],
            road_rate_mps=rows[_ROW["road_rate_mps"]],
            force_n=rows[_ROW["actuator_force_n"]],
            _cache={"rows": rows},
        )

    def _run_linear(
        self, samples: list[float], law: ActuatorLaw
    ) -> list[tuple[float, float, float, float]]:
        regimes = self._regimes(law)
        flat = regimes[_INSIDE]
        if flat is None:
            c = self.mechanical_damping_ns_per_m
            flat = discretise(self.vehicle, c, self.dt_s, linear_gains(law)).flat(0.0)
            regimes[_INSIDE] = flat
        (a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33,
         p0, p1, p2, p3, q0, q1, q2, q3, _h0, _h1, _h2, _h3) = flat  # fmt: skip
        x0, x1, x2, x3 = self._x.tolist()
        u = self._y0
        rows: list[tuple[float, float, float, float]] = []
        append = rows.append
        for un in samples:
            n0 = a00 * x0 + a01 * x1 + a02 * x2 + a03 * x3 + p0 * u + q0 * un
            n1 = a10 * x0 + a11 * x1 + a12 * x2 + a13 * x3 + p1 * u + q1 * un
            n2 = a20 * x0 + a21 * x1 + a22 * x2 + a23 * x3 + p2 * u + q2 * un
            x3 = a30 * x0 + a31 * x1 + a32 * x2 + a33 * x3 + p3 * u + q3 * un
            x0, x1, x2 = n0, n1, n2
            u = un
            append((x0, x1, x2, x3))
        return rows

    def _run_piecewise(
        self, samples: list[float], law: ActuatorLaw
    ) -> list[tuple[float, float, float, float]]:
        regimes = self._regimes(law)
        g0, g1, g2, g3 = law.gains
        ce = law.damping_ns_per_m
        vdb = law.dead_band_mps
        fmax = law.force_limit_n
        x0, x1, x2, x3 = self._x.tolist()
        u = self._y0
        rows: list[tuple[float, float, float, float]] = []
        append = rows.append
        for un in samples:
            vd = x3 - x2
            if vd > vdb:
                regime = _ABOVE
                f = ce * (vd - vdb)
            elif vd < -vdb:
                regime = _BELOW
                f = ce * (vd + vdb)
            else:
                regime = _INSIDE
                f = 0.0
            f += g0 * x0 + g1 * x1 + g2 * x2 + g3 * x3
            if f > fmax:
                regime = _SAT_POS
            elif f < -fmax:
                regime = _SAT_NEG
            flat = regimes[regime]
            if flat is None:
                flat = self._regime(law, regime)
                regimes[regime] = flat
            (a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33,
             p0, p1, p2, p3, q0, q1, q2, q3, h0, h1, h2, h3) = flat  # fmt: skip
            n0 = a00 * x0 + a01 * x1 + a02 * x2 + a03 * x3 + p0 * u + q0 * un + h0
            n1 = a10 * x0 + a11 * x1 + a12 * x2 + a13 * x3 + p1 * u + q1 * un + h1
            n2 = a20 * x0 + a21 * x1 + a22 * x2 + a23 * x3 + p2 * u + q2 * un + h2
            x3 = a30 * x0 + a31 * x1 + a32 * x2 + a33 * x3 + p3 * u + q3 * un + h3
            x0, x1, x2 = n0, n1, n2
            u = un
            append((x0, x1, x2, x3))
        return rows


# --------------------------------------------------------------------------- vectorised


def simulate(
    vehicle: VehicleParams,
    road_y0: npt.ArrayLike,
    dt_s: float,
    mechanical_damping_ns_per_m: float | None = None,
    law: ActuatorLaw | None = None,
    initial_state: npt.ArrayLike | None = None,
    method: str = "auto",
) -> BlockResult:
    """Simulate many road realisations at once (linear laws; the passive car by default).

    The road samples are at t = 0, dt, ..., (N − 1)·dt and the outputs at the same times;
    the road between samples is a straight line, and the discretisation is exact. Unless
    ``initial_state`` is given, the car starts at rest on the first road sample
    (y1 = y2 = y0(0), velocities 0: the static equilibrium relative to the road).

    Args:
        vehicle: Vehicle parameters.
        road_y0: Road elevation (m), shape (N,) or (R, N).
        dt_s: Time step (s), > 0.
        mechanical_damping_ns_per_m: Mechanical damping (N·s/m); the vehicle's c1 if None.
        law: A linear actuator law (open circuit if None).
        initial_state: [y1, y2, ẏ1, ẏ2], shape (4,) or (R, 4).
        method: ``"modal"`` (first-order complex recursions in the eigenbasis of the
            discrete system, run by ``lfilter``), ``"recursion"`` (the state recursion,
            vectorised over realisations) or ``"auto"`` (modal unless the eigenbasis is
            ill-conditioned).

    Returns:
        The outputs with shape (N,) or (R, N) like the road.

    Raises:
        IntegratorError: on a non-finite road, a nonlinear law, a bad state or method.
    """
    _check_dt(dt_s)
    c_mech = _mechanical_damping(vehicle, mechanical_damping_ns_per_m)
    law = ActuatorLaw.open_circuit() if law is None else law
    if not law.is_linear:
        raise IntegratorError(
            "simulate() takes linear laws only (dead_band_mps = 0, force_limit_n = inf), got "
            f"dead_band_mps={law.dead_band_mps!r}, force_limit_n={law.force_limit_n!r}; "
            "use QuarterCar.step_block for a dead band or a saturation"
        )
    if method not in ("auto", "modal", "recursion"):
        raise IntegratorError(f"unknown method {method!r}: allowed are auto, modal, recursion")
    road = np.asarray(road_y0, dtype=np.float64)
    if road.ndim not in (1, 2) or road.shape[-1] < 1 or not np.all(np.isfinite(road)):
        raise IntegratorError(
            f"road_y0 must be a finite array of shape (N,) or (R, N), got shape {road.shape}"
        )
    single = road.ndim == 1
    u = np.atleast_2d(road)
    r_count, n = u.shape
    if initial_state is None:
        x_init = np.zeros((r_count, 4))
        x_init[:, 0] = u[:, 0]
        x_init[:, 1] = u[:, 0]
    else:
        x_init = np.broadcast_to(np.asarray(initial_state, dtype=np.float64), (r_count, 4))
        if not np.all(np.isfinite(x_init)):
            raise IntegratorError("initial_state must be finite")
    step = discretise(vehicle, c_mech, float(dt_s), linear_gains(law))
    p, q = step.from_samples
    # ξ_k = x_k − q·y0_k obeys ξ_{k+1} = Φ·ξ_k + (Φ·q + p)·y0_k.
    b = step.phi @ q + p
    xi0 = x_init - np.outer(u[:, 0], q)
    states = None
    if method in ("auto", "modal"):
        states = _modal(step.phi, b, xi0, u, require=method == "modal")
    if states is None:
        states = _recursion(step.phi, b, xi0, u)
    states += u[:, :, None] * q[None, None, :]
    rate = np.empty_like(u)
    if n > 1:
        rate[:, 1:] = np.diff(u, axis=1) / dt_s
        rate[:, 0] = rate[:, 1]
    else:
        rate[:, 0] = 0.0
    force = law.force(states)
    if single:
        states, u, rate, force = states[0], u[0], rate[0], force[0]
    return BlockResult(
        vehicle=vehicle,
        mechanical_damping_ns_per_m=c_mech,
        time_s=np.arange(n, dtype=np.float64) * float(dt_s),
        states=states,
        road_y0=u.copy(),
        road_rate_mps=rate,
        force_n=force,
    )


_MAX_EIGENBASIS_CONDITION = 1e6


def _modal(
    phi: FloatArray, b: FloatArray, xi0: FloatArray, u: FloatArray, require: bool
) -> FloatArray | None:
    """ξ by first-order recursions η_{k+1} = λ·η_k + β·u_k in the eigenbasis of Φ."""
    lam, vec = np.linalg.eig(phi)
    cond = float(np.linalg.cond(vec))
    if not math.isfinite(cond) or cond > _MAX_EIGENBASIS_CONDITION:
        if require:
            raise IntegratorError(
                f"the discrete system's eigenbasis is ill-conditioned (cond {cond:.3g} > "
                f"{_MAX_EIGENBASIS_CONDITION:.0e}); use method='recursion'"
            )
        return None
    inv = np.linalg.inv(vec)
    beta = inv @ b
    eta0 = xi0 @ inv.T  # (R, 4)
    tol = 1e-12 * float(np.max(np.abs(lam)))
    u_complex = u.astype(np.complex128)
    xi = np.zeros((4, *u.shape))  # component-major: contiguous accumulation
    for i, lam_i in enumerate(lam):
        if lam_i.imag < -tol:
            continue  # the conjugate of a mode already taken
        weight = 2.0 if lam_i.imag > tol else 1.0
        eta, _ = scipy.signal.lfilter(
            [0.0, beta[i]], [1.0, -lam_i], u_complex, axis=-1, zi=eta0[:, i : i + 1]
        )
        re, im = eta.real, eta.imag
        for j in range(4):
            v = weight * vec[j, i]
            xi[j] += v.real * re
            if v.imag != 0.0:
                xi[j] -= v.imag * im
    return np.moveaxis(xi, 0, -1)


def _recursion(phi: FloatArray, b: FloatArray, xi0: FloatArray, u: FloatArray) -> FloatArray:
    """ξ by the plain state recursion, vectorised over realisations."""
    r_count, n = u.shape
    xi = np.empty((r_count, n, 4))
    current = xi0.copy()
    phi_t = phi.T
    for k in range(n):
        xi[:, k] = current
        current = current @ phi_t + np.outer(u[:, k], b)
    return xi
