"""Calibration of the reference circuits to the thesis's PSpice figures (docs/model.md §6).

The thesis gives five numbers and one condition for the four reference circuits
(:data:`~boost_converter_node.reference.THESIS_FIGURES`): A 5.58 V and 31.23 mW on 1 kΩ,
B 24.41 V and 595.99 mW on 1 kΩ, B on the 12 V / 0.2 Ω battery charging it at 8.1 W, and
A on that battery not charging it. The circuits leave seven values open (:data:`UNKNOWNS`;
docs/model.md §6.3).

What is fitted, and why (the elasticities of :func:`elasticities` and the profiles of
:func:`profile` show it):

* the **diode knee V_f**: A's voltage is the source amplitude less two knees less the
  ripple; nothing else moves it as much;
* the **filter capacitance C_f**: A's power exceeds 5.58²/1 kΩ = 31.14 mW by 0.3 %; for a
  load voltage with mean V and ripple σ the power is (V² + σ²)/R, so the pair gives the
  ripple, and the ripple of a 5.6 mA load gives C_f;
* the **boost inductance L**: B's gain depends on L where the stage runs discontinuous;
* the **source resistance R_s**: B-battery's current flows through it at amperes; it sets
  the 8.1 W.

Fixed, because each is in series with one of the fitted values and the figures cannot
tell them apart: the diodes' slope resistance R_on (in the bridge it is in series with
R_s: only R_s + 2·R_on is identified), the inductor's resistance R_L and the switch's R_sw
(they matter only in B-battery, as a resistance next to R_s). The boost diode is the
bridge's part. The source inductance is 0 (the reference circuits' source has a
resistance only, docs/model.md §6.1).

Method. Residuals r_i = model_i / thesis_i − 1, least squares over the logarithms of the
fitted values within physical bounds (:data:`UNKNOWNS`), scipy's trust-region-reflective
with forward differences of 0.1 %; several starts (the uncalibrated values and a Latin
hypercube over the bounds), the lowest cost wins. The switched model runs each circuit
to its periodic steady state at 40 steps per PWM period during the fit (0.03 % from the
study's 100); the result is evaluated at 100 and confirmed in ngspice.

What the data identify: :func:`profile` fixes one fitted value on a grid and refits the
others (warm-started along the grid): the largest residual left is the profile, and
where it stays within a tolerance is the family of values that meet the figures. A's
two figures are nearly one (P ≈ V²/R but for the ripple), B's two are one, so the five
numbers pin three combinations firmly and a fourth only through A's 0.3 % ripple: the
family is a curve, along which mostly R_s moves against C_f and V_f.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from boost_converter_node.components import DiodeParams
from boost_converter_node.errors import PowerChainError
from boost_converter_node.reference import (
    CHARGING_POWER_READINGS,
    CIRCUIT_NAMES,
    THESIS_FIGURES,
    THESIS_NO_CHARGE,
    UNCALIBRATED_VALUES,
    CircuitResult,
    ReferenceValues,
    simulate_reference,
)
from boost_converter_node.switched import BLOCKED, FREEWHEEL, IDLE, NO_BOOST

FloatArray = npt.NDArray[np.float64]

FIT_STEPS_PER_PERIOD = 40
"""Steps per PWM period of the switched model during a fit."""

NO_CHARGE_LIMIT_W = 1e-6
"""Largest charging power (W) that still counts as "does not charge"."""

_LOG_STEP = 1e-3
"""Forward-difference step in the logarithm of a fitted value (0.1 %)."""


class CalibrationError(ValueError):
    """The calibration cannot run with the options given."""


@dataclass(frozen=True)
class Unknown:
    """One value the reference circuits leave open (docs/model.md §6.3).

    Attributes:
        name: Its name (a :class:`ReferenceValues` field, or ``diode_*`` for the diode's).
        label: Its name in words.
        symbol: Its symbol in the report.
        unit: SI unit.
        lower: Smallest physical value of the fit's search.
        upper: Largest physical value of the fit's search.
        fitted: Fitted (True) or fixed (False).
        why: What pins it, or why it is fixed.
    """

    name: str
    label: str
    symbol: str
    unit: str
    lower: float
    upper: float
    fitted: bool
    why: str

    def get(self, values: ReferenceValues) -> float:
        """Its value in a set of reference values."""
        if self.name == "diode_forward_voltage_v":
            return values.diode.forward_voltage_v
        if self.name == "diode_on_resistance_ohm":
            return values.diode.on_resistance_ohm
        return float(getattr(values, self.name))

    def set(self, values: ReferenceValues, value: float) -> ReferenceValues:
        """A copy of the reference values with this one set to ``value``."""
        v = float(value)
        d = values.diode
        if self.name == "diode_forward_voltage_v":
            return values.replace(diode=DiodeParams(v, d.on_resistance_ohm))
        if self.name == "diode_on_resistance_ohm":
            return values.replace(diode=DiodeParams(d.forward_voltage_v, v))
        return values.replace(**{self.name: v})


UNKNOWNS: tuple[Unknown, ...] = (
    Unknown(
        "source_resistance_ohm",
        "source resistance",
        "R_s",
        "Ω",
        0.005,
        10.0,
        True,
        "B-battery's 8.1 W: the amperes it carries flow through it",
    ),
    Unknown(
        "diode_forward_voltage_v",
        "diode knee",
        "V_f",
        "V",
        0.2,
        1.0,
        True,
        "A's 5.58 V: the amplitude less two knees less the ripple",
    ),
    Unknown(
        "boost_inductance_h",
        "boost inductance",
        "L",
        "H",
        1e-4,
        1.0,
        True,
        "B's 24.41 V: the gain of a stage that runs discontinuous depends on L",
    ),
    Unknown(
        "filter_capacitance_f",
        "filter capacitance",
        "C_f",
        "F",
        5e-6,
        1e-2,
        True,
        "A's 31.23 mW against 5.58²/1 kΩ: the 0.3 % excess is the ripple",
    ),
    Unknown(
        "diode_on_resistance_ohm",
        "diode slope",
        "R_on",
        "Ω",
        1e-3,
        0.5,
        False,
        "in series with R_s in the bridge: only R_s + 2·R_on is identified",
    ),
    Unknown(
        "boost_inductor_resistance_ohm",
        "boost inductor resistance",
        "R_L",
        "Ω",
        1e-3,
        2.0,
        False,
        "matters only in B-battery, in series with R_s (a typical choke's winding)",
    ),
    Unknown(
        "switch_resistance_ohm",
        "switch on-resistance",
        "R_sw",
        "Ω",
        1e-3,
        2.0,
        False,
        "matters only in B-battery, in series with R_s (a typical MOSFET's)",
    ),
)
"""The unknowns of the reference circuits (docs/model.md §6.3): four fitted, three fixed."""

FITTED: tuple[str, ...] = tuple(u.name for u in UNKNOWNS if u.fitted)
"""Names of the fitted unknowns."""


def unknown(name: str) -> Unknown:
    """An unknown by name.

    Raises:
        CalibrationError: If there is none of that name.
    """
    for u in UNKNOWNS:
        if u.name == name:
            return u
    raise CalibrationError(
        f"unknown value {name!r}: allowed are {', '.join(u.name for u in UNKNOWNS)}"
    )


def _check_reading(reading: str) -> str:
    if reading not in CHARGING_POWER_READINGS:
        raise CalibrationError(
            f"unknown charging-power reading {reading!r}: allowed are "
            f"{', '.join(CHARGING_POWER_READINGS)}"
        )
    return reading


# ---------------------------------------------------------------------------- evaluation


@dataclass
class Evaluation:
    """The reference circuits at one set of values, against the thesis's figures.

    Attributes:
        values: The values.
        reading: How B-battery's charging power is read.
        results: The four circuits' results, by name.
        model: The model's value of each of :data:`THESIS_FIGURES`.
        residuals: model / thesis − 1 for each figure.
        no_charge_w: A-battery's charging power into the OCV (W); the thesis: none.
    """

    values: ReferenceValues
    reading: str
    results: dict[str, CircuitResult]
    model: FloatArray
    residuals: FloatArray
    no_charge_w: float

    @property
    def max_abs_residual(self) -> float:
        """The largest |model / thesis − 1| over the five figures."""
        return float(np.max(np.abs(self.residuals)))

    @property
    def charges_where_the_thesis_does_not(self) -> bool:
        """True if A-battery charges the battery (the thesis: it cannot)."""
        return self.no_charge_w > NO_CHARGE_LIMIT_W

    def meets(self, tolerance: float) -> bool:
        """All five figures within ``tolerance`` (relative) and A-battery not charging."""
        return self.max_abs_residual <= tolerance and not self.charges_where_the_thesis_does_not


def evaluate(
    values: ReferenceValues,
    reading: str = "stored",
    steps_per_period: int = FIT_STEPS_PER_PERIOD,
) -> Evaluation:
    """Run the four circuits at ``values`` and compare them with the thesis's figures.

    Args:
        values: The reference values.
        reading: How B-battery's charging power is read (``stored``, ``terminal``,
            ``source``).
        steps_per_period: Steps per PWM period of the switched model.

    Returns:
        The evaluation.

    Raises:
        PowerChainError: If a circuit has no periodic steady state.
    """
    _check_reading(reading)
    results = {
        name: simulate_reference(name, values, steps_per_period=steps_per_period)
        for name in CIRCUIT_NAMES
    }
    model = np.array([f.model_value(results[f.circuit], reading) for f in THESIS_FIGURES])
    target = np.array([f.value for f in THESIS_FIGURES])
    return Evaluation(
        values=values,
        reading=reading,
        results=results,
        model=model,
        residuals=model / target - 1.0,
        no_charge_w=max(results[THESIS_NO_CHARGE].battery_power_w, 0.0),
    )


# ---------------------------------------------------------------------------- the fit


@dataclass
class Fit:
    """One least-squares fit of some unknowns to the thesis's figures.

    Attributes:
        start: The values it started from.
        values: The fitted values.
        evaluation: The evaluation at the fitted values (fit resolution).
        fitted: Names of the fitted unknowns.
        evaluations: Circuit-set evaluations it took (each: the four circuits).
        cost: Half the sum of squared residuals.
        message: The optimiser's reason to stop.
    """

    start: ReferenceValues
    values: ReferenceValues
    evaluation: Evaluation
    fitted: tuple[str, ...]
    evaluations: int
    cost: float
    message: str

    @property
    def max_abs_residual(self) -> float:
        """The largest |model / thesis − 1| at the fit."""
        return self.evaluation.max_abs_residual


class _Problem:
    """Residuals of the fitted unknowns (as logarithms), with a one-entry cache.

    The optimiser evaluates the residuals at a point and then asks for the Jacobian at
    the same point: the cache spares that second evaluation.
    """

    def __init__(
        self,
        base: ReferenceValues,
        names: Sequence[str],
        reading: str,
        steps_per_period: int,
    ) -> None:
        self.base = base
        self.unknowns = [unknown(n) for n in names]
        self.reading = reading
        self.steps_per_period = steps_per_period
        self.count = 0
        self._last: tuple[bytes, FloatArray] | None = None

    def values(self, p: FloatArray) -> ReferenceValues:
        v = self.base
        for u, x in zip(self.unknowns, np.exp(p), strict=True):
            v = u.set(v, float(x))
        return v

    def residuals(self, p: FloatArray) -> FloatArray:
        key = np.asarray(p, dtype=np.float64).tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        self.count += 1
        try:
            r = evaluate(self.values(p), self.reading, self.steps_per_period).residuals
        except PowerChainError:
            # No periodic steady state (a limit cycle): a point the fit must leave.
            r = np.ones(len(THESIS_FIGURES))
        self._last = (key, r)
        return r

    def jacobian(self, p: FloatArray) -> FloatArray:
        r0 = self.residuals(p)
        jac = np.empty((r0.size, p.size))
        for j in range(p.size):
            q = np.array(p, dtype=np.float64)
            q[j] += _LOG_STEP
            jac[:, j] = (self.residuals(q) - r0) / _LOG_STEP
        return jac


def fit(
    start: ReferenceValues,
    fitted: Sequence[str] = FITTED,
    reading: str = "stored",
    steps_per_period: int = FIT_STEPS_PER_PERIOD,
    max_iterations: int = 40,
) -> Fit:
    """Fit some unknowns to the thesis's figures from one start (a local fit).

    Args:
        start: Values to start from; the unknowns not fitted stay as they are there.
        fitted: Names of the unknowns to fit (default: :data:`FITTED`).
        reading: How B-battery's charging power is read.
        steps_per_period: Steps per PWM period of the switched model.
        max_iterations: Largest number of optimiser iterations (each: one evaluation and a
            forward-difference Jacobian).

    Returns:
        The fit.

    Raises:
        CalibrationError: If an unknown name or the reading is bad, or nothing is fitted.
    """
    _check_reading(reading)
    names = tuple(fitted)
    if not names:
        raise CalibrationError("nothing to fit: name at least one unknown")
    problem = _Problem(start, names, reading, steps_per_period)
    lower = np.log([u.lower for u in problem.unknowns])
    upper = np.log([u.upper for u in problem.unknowns])
    p0 = np.clip(
        np.log([max(u.get(start), 1e-300) for u in problem.unknowns]),
        lower + 1e-9,
        upper - 1e-9,
    )
    sol = least_squares(
        problem.residuals,
        p0,
        jac=problem.jacobian,
        bounds=(lower, upper),
        method="trf",
        x_scale=1.0,
        max_nfev=max_iterations,
        xtol=1e-8,
        ftol=1e-10,
        gtol=1e-10,
    )
    values = problem.values(sol.x)
    evaluation = evaluate(values, reading, steps_per_period)
    return Fit(
        start=start,
        values=values,
        evaluation=evaluation,
        fitted=names,
        evaluations=problem.count,
        cost=0.5 * float(np.sum(evaluation.residuals**2)),
        message=str(sol.message),
    )


def latin_hypercube_starts(
    count: int, base: ReferenceValues = UNCALIBRATED_VALUES, seed: int = 16
) -> list[ReferenceValues]:
    """Starts spread over the fitted unknowns' bounds (a Latin hypercube in their logarithms).

    Each start keeps the middle 80 % of each bound's logarithmic span, so none starts on a
    bound. Deterministic for a seed.

    Args:
        count: Number of starts.
        base: Values of everything not fitted.
        seed: Random seed.
    """
    if count <= 0:
        return []
    rng = np.random.default_rng(seed)
    fitted = [unknown(n) for n in FITTED]
    starts = [base for _ in range(count)]
    for u in fitted:
        lo, hi = math.log(u.lower), math.log(u.upper)
        strata = (rng.permutation(count) + rng.uniform(size=count)) / count
        for k in range(count):
            x = math.exp(lo + (0.1 + 0.8 * strata[k]) * (hi - lo))
            starts[k] = u.set(starts[k], x)
    return starts


@dataclass
class Calibration:
    """The multi-start fit: the best fit and every local fit.

    Attributes:
        best: The fit of lowest cost.
        fits: Every local fit, in the order of their starts.
        reading: How B-battery's charging power was read.
    """

    best: Fit
    fits: list[Fit]
    reading: str


def calibrate(
    starts: Sequence[ReferenceValues] | None = None,
    reading: str = "stored",
    extra_starts: int = 5,
    seed: int = 16,
    steps_per_period: int = FIT_STEPS_PER_PERIOD,
    max_iterations: int = 40,
    progress: Callable[[str], None] | None = None,
) -> Calibration:
    """Fit the unknowns of :data:`FITTED` from several starts and keep the best.

    Args:
        starts: Starts (default: the uncalibrated values), to which ``extra_starts``
            Latin-hypercube starts are added.
        reading: How B-battery's charging power is read.
        extra_starts: Latin-hypercube starts added (0: only ``starts``).
        seed: Seed of the Latin hypercube.
        steps_per_period: Steps per PWM period of the switched model.
        max_iterations: Iterations of each local fit.
        progress: Called with one line per finished local fit.

    Returns:
        The calibration.
    """
    first = list(starts) if starts is not None else [UNCALIBRATED_VALUES]
    all_starts = first + latin_hypercube_starts(extra_starts, first[0], seed)
    fits: list[Fit] = []
    for k, s in enumerate(all_starts):
        f = fit(s, FITTED, reading, steps_per_period, max_iterations)
        fits.append(f)
        if progress is not None:
            progress(
                f"start {k + 1}/{len(all_starts)}: largest residual "
                f"{100 * f.max_abs_residual:.3f} % after {f.evaluations} evaluations"
            )
    best = min(fits, key=lambda f: f.cost)
    return Calibration(best=best, fits=fits, reading=reading)


# ---------------------------------------------------------------------------- identification


@dataclass
class ProfilePoint:
    """One point of a profile: the profiled value fixed, the others refitted."""

    value: float
    fit: Fit

    @property
    def max_abs_residual(self) -> float:
        """The largest residual left at this point."""
        return self.fit.max_abs_residual


@dataclass
class Profile:
    """The profile of one fitted unknown.

    Attributes:
        name: The profiled unknown.
        best_value: Its value at the best fit.
        points: The points, in increasing value (the best fit among them).
    """

    name: str
    best_value: float
    points: list[ProfilePoint] = field(default_factory=list)

    @property
    def values(self) -> FloatArray:
        """The profiled values."""
        return np.array([p.value for p in self.points])

    @property
    def max_abs_residuals(self) -> FloatArray:
        """The largest residual left at each profiled value."""
        return np.array([p.max_abs_residual for p in self.points])

    def family_range(self, tolerance: float) -> tuple[float, float]:
        """The range of values around the best fit that meet every figure within tolerance.

        The edges are interpolated (in the logarithm of the value) where the profile
        crosses the tolerance; an edge that the grid does not cross is the grid's end.

        Returns:
            (lowest, highest) value; (nan, nan) if the best fit itself misses.
        """
        x = np.log(self.values)
        y = self.max_abs_residuals
        k = int(np.argmin(np.abs(x - math.log(self.best_value))))
        if y[k] > tolerance:
            return (math.nan, math.nan)

        def edge(step: int) -> float:
            j = k
            while 0 <= j + step < x.size and y[j + step] <= tolerance:
                j += step
            if not 0 <= j + step < x.size:
                return math.exp(x[j])
            i = j + step
            t = (tolerance - y[j]) / (y[i] - y[j])
            return math.exp(x[j] + t * (x[i] - x[j]))

        return (edge(-1), edge(1))


def profile_grid(
    name: str, best_value: float, points: int = 9, fine_points: int = 6, fine_span: float = 1.5
) -> FloatArray:
    """A grid for a profile: logarithmic over the bounds, finer around the best value.

    Args:
        name: The unknown.
        best_value: Its value at the best fit (in the grid).
        points: Points over the bounds.
        fine_points: Points over best/fine_span .. best·fine_span (within the bounds).
        fine_span: Factor of the fine part.
    """
    u = unknown(name)
    coarse = np.geomspace(u.lower, u.upper, points) if points > 1 else np.zeros(0)
    fine = (
        best_value * np.geomspace(1.0 / fine_span, fine_span, fine_points)
        if fine_points > 1
        else np.zeros(0)
    )
    grid = np.concatenate([coarse, fine[(fine >= u.lower) & (fine <= u.upper)], [best_value]])
    return np.unique(grid)


RETRY_RESIDUAL = 0.02
"""A profile point refitted from its neighbour that misses by more is refitted from the basins."""


def distinct_basins(calibration: Calibration, count: int = 2) -> list[ReferenceValues]:
    """The local minima of a multi-start fit other than the best one's family.

    Fits that miss some figure by more than :data:`RETRY_RESIDUAL`, one per distinct cost
    (relative difference > 1e-3), lowest cost first.
    """
    out: list[ReferenceValues] = []
    costs: list[float] = []
    for f in sorted(calibration.fits, key=lambda f: f.cost):
        if f.max_abs_residual <= RETRY_RESIDUAL:
            continue
        if any(abs(f.cost - c) <= 1e-3 * max(c, 1e-12) for c in costs):
            continue
        out.append(f.values)
        costs.append(f.cost)
        if len(out) == count:
            break
    return out


def profile(
    best: Fit,
    name: str,
    grid: Sequence[float] | FloatArray | None = None,
    basins: Sequence[ReferenceValues] = (),
    reading: str = "stored",
    steps_per_period: int = FIT_STEPS_PER_PERIOD,
    max_iterations: int = 25,
) -> Profile:
    """Profile one fitted unknown: fix it on a grid, refit the others.

    The grid is walked outwards from the best fit in both directions; each point starts
    from its neighbour's fit (a continuation along the family). A point that then misses
    some figure by more than :data:`RETRY_RESIDUAL` is refitted from each of ``basins``
    too (the multi-start's other local minima, :func:`distinct_basins`), and the lowest
    cost is kept: a local refit finds the least residual near its start, so away from the
    family the profile is an upper bound of the least residual any values give.

    Args:
        best: The best fit.
        name: The unknown to profile (one of ``best.fitted``).
        grid: Its values (default :func:`profile_grid`).
        basins: Other starts for points far from the family.
        reading: How B-battery's charging power is read.
        steps_per_period: Steps per PWM period.
        max_iterations: Iterations of each refit.

    Returns:
        The profile.
    """
    if name not in best.fitted:
        raise CalibrationError(f"{name!r} was not fitted; the fitted are {', '.join(best.fitted)}")
    u = unknown(name)
    best_value = u.get(best.values)
    base_grid = grid if grid is not None else profile_grid(name, best_value)
    values = np.unique(np.concatenate([np.asarray(base_grid, dtype=np.float64), [best_value]]))
    others = tuple(n for n in best.fitted if n != name)
    k0 = int(np.argmin(np.abs(np.log(values) - math.log(best_value))))
    result: dict[int, ProfilePoint] = {k0: ProfilePoint(best_value, best)}
    for step in (1, -1):
        previous = best.values
        k = k0 + step
        while 0 <= k < values.size:
            x = float(values[k])
            f = fit(u.set(previous, x), others, reading, steps_per_period, max_iterations)
            if f.max_abs_residual > RETRY_RESIDUAL:
                for b in basins:
                    g = fit(u.set(b, x), others, reading, steps_per_period, max_iterations)
                    if g.cost < f.cost:
                        f = g
            result[k] = ProfilePoint(x, f)
            previous = f.values
            k += step
    prof = Profile(name=name, best_value=best_value)
    prof.points = [result[k] for k in sorted(result)]
    return prof


def elasticities(
    values: ReferenceValues,
    names: Sequence[str] | None = None,
    reading: str = "stored",
    steps_per_period: int = FIT_STEPS_PER_PERIOD,
    relative_step: float = 0.01,
) -> FloatArray:
    """D ln(figure) / d ln(value) for each thesis figure and each unknown (central differences).

    Args:
        values: Where (the best fit).
        names: The unknowns (default: all of :data:`UNKNOWNS`).
        reading: How B-battery's charging power is read.
        steps_per_period: Steps per PWM period.
        relative_step: The relative change of each value.

    Returns:
        Matrix of shape (figures, unknowns).
    """
    us = [unknown(n) for n in (names if names is not None else [u.name for u in UNKNOWNS])]
    out = np.empty((len(THESIS_FIGURES), len(us)))
    h = math.log1p(relative_step)
    for j, u in enumerate(us):
        x = u.get(values)
        up = evaluate(u.set(values, x * math.exp(h)), reading, steps_per_period).model
        down = evaluate(u.set(values, x * math.exp(-h)), reading, steps_per_period).model
        out[:, j] = (np.log(np.abs(up)) - np.log(np.abs(down))) / (2.0 * h)
    return out


@dataclass(frozen=True)
class ConductionMode:
    """How a reference circuit conducts in its periodic steady state.

    Attributes:
        circuit: Its name.
        boost_mode: ``CCM``, ``DCM``, ``DCM in part of the period`` (the inductor current
            reaches zero in some PWM periods of the source period), or ``no boost stage``.
        dcm_period_fraction: PWM periods with an idle interval (inductor current 0) / all.
        bridge_conducting_fraction: Share of the time the bridge conducts.
        bridge_freewheeling_fraction: Share of the time all four diodes conduct.
    """

    circuit: str
    boost_mode: str
    dcm_period_fraction: float
    bridge_conducting_fraction: float
    bridge_freewheeling_fraction: float


def conduction_mode(result: CircuitResult, values: ReferenceValues) -> ConductionMode:
    """The conduction mode of one recorded circuit result.

    Args:
        result: A switched-model result with its run.
        values: The values it ran with (for the PWM period).
    """
    run = result.run
    if run is None:
        raise CalibrationError(f"circuit {result.circuit} has no recorded run")
    t = run.time_s
    dt = np.diff(t)
    span = float(t[-1] - t[0])
    conducting = float(np.sum(dt[run.bridge != BLOCKED]) / span)
    freewheel = float(np.sum(dt[run.bridge == FREEWHEEL]) / span)
    if run.circuit.boost is None or np.all(run.boost_state == NO_BOOST):
        return ConductionMode(result.circuit, "no boost stage", 0.0, conducting, freewheel)
    period = 1.0 / values.switching_frequency_hz
    middle = 0.5 * (t[1:] + t[:-1]) - t[0]
    index = np.floor(middle / period + 1e-9).astype(int)
    n = max(1, round(span / period))
    idle = np.zeros(n, dtype=bool)
    sel = (run.boost_state == IDLE) & (dt > 1e-12 * period)
    idle[np.clip(index[sel], 0, n - 1)] = True
    fraction = float(np.mean(idle))
    if fraction == 0.0:
        mode = "CCM"
    elif fraction == 1.0:
        mode = "DCM"
    else:
        mode = "DCM in part of the period"
    return ConductionMode(result.circuit, mode, fraction, conducting, freewheel)


def bridge_power_bound_w(amplitude_v: float, loop_resistance_ohm: float, drop_v: float) -> float:
    """The most mean power a sine EMF can push through a diode bridge into any load (W).

    The load that takes the most is matched at every instant, v = (|e| − drop)/2 while
    |e| > drop: P = (1/π)·∫ (A·sin θ − d)² / (4·R) dθ over the conduction angle.

    Args:
        amplitude_v: EMF amplitude A (V).
        loop_resistance_ohm: Source resistance plus two diode slopes R (Ω).
        drop_v: Two diode knees d (V).
    """
    a, r, d = float(amplitude_v), float(loop_resistance_ohm), float(drop_v)
    if r <= 0.0:
        raise CalibrationError(f"loop_resistance_ohm must be > 0, got {loop_resistance_ohm!r}")
    if d >= a:
        return 0.0
    theta0 = math.asin(d / a)
    span = math.pi - 2.0 * theta0
    integral = (
        a * a * (0.5 * span + 0.5 * math.sin(2.0 * theta0))
        - 4.0 * a * d * math.cos(theta0)
        + d * d * span
    )
    return integral / (math.pi * 4.0 * r)
