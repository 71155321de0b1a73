"""``study circuits --calibrate``: the calibration run, its files and its part of the report.

:func:`run_calibration` fits the unknowns of :mod:`regen_suspension.study.calibration`
from several starts, evaluates the best fit at the study's resolution and in ngspice,
profiles each fitted unknown, takes the elasticities of every figure to every unknown,
refits the other readings of the thesis's 8.1 W, and finds the conduction mode of each
circuit. :func:`write_calibration_files` writes ``calibration.csv``,
``calibration_starts.csv``, ``profile.csv``, ``elasticities.csv`` and ``profile.png``;
:func:`calibration_markdown` is the report's section.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from boost_converter_node.ngspice import NgspiceError
from boost_converter_node.reference import (
    CHARGING_POWER_READINGS,
    CIRCUIT_NAMES,
    THESIS_FIGURES,
    THESIS_NO_CHARGE,
    UNCALIBRATED_VALUES,
    CircuitResult,
    ReferenceValues,
    ngspice_reference,
)
from regen_suspension.study.calibration import (
    FIT_STEPS_PER_PERIOD,
    FITTED,
    UNKNOWNS,
    Calibration,
    CalibrationError,
    ConductionMode,
    Evaluation,
    Fit,
    Profile,
    bridge_power_bound_w,
    calibrate,
    conduction_mode,
    distinct_basins,
    elasticities,
    evaluate,
    fit,
    profile,
    profile_grid,
    unknown,
)
from regen_suspension.study.report import md_table, save_figure, write_csv

FloatArray = npt.NDArray[np.float64]

STUDY_STEPS_PER_PERIOD = 100
"""Steps per PWM period of the final evaluation (the circuit study's resolution)."""

GOAL = 0.01
"""Each figure within 1 % (the goal of the fit)."""

FAMILY_TOLERANCE = 0.02
"""The family: the values that meet every figure within 2 %."""

SILICON_KNEE_V = 0.6
"""A knee at or above this is a silicon diode's (V)."""

_PREFIXES = ((1e-6, "µ"), (1e-3, "m"), (1.0, ""))


def engineering(value: float, unit: str, digits: int = 4) -> str:
    """A value with an SI prefix (µ, m) for H and F, plain for Ω and V."""
    if not math.isfinite(value):
        return "–"
    if unit in ("H", "F"):
        for scale, prefix in reversed(_PREFIXES):
            if abs(value) >= scale * (1.0 - 1e-6) or scale == 1e-6:
                return f"{value / scale:.{digits}g} {prefix}{unit}"
    return f"{value:.{digits}g} {unit}"


@dataclass
class CalibrationStudy:
    """Everything ``--calibrate`` computed.

    Attributes:
        calibration: The multi-start fit.
        final: The best fit evaluated at the study's resolution.
        stored: The stored calibrated defaults evaluated the same way.
        ngspice: The four circuits at the best fit, by ngspice.
        profiles: The profile of each fitted unknown.
        elasticities: d ln(figure)/d ln(unknown), figures × :data:`UNKNOWNS`.
        singular_values: Of the elasticities of the fitted unknowns (largest first).
        weakest_direction: The right singular vector of the smallest (unit length).
        readings: The best fit of each other reading of the 8.1 W.
        modes: The conduction mode of each circuit at the best fit.
        wall_time_s: Time taken (s).
    """

    calibration: Calibration
    final: Evaluation
    stored: Evaluation
    ngspice: dict[str, CircuitResult]
    profiles: dict[str, Profile]
    elasticities: FloatArray
    singular_values: FloatArray
    weakest_direction: FloatArray
    readings: dict[str, Fit]
    modes: list[ConductionMode]
    start_name: str = "uncalibrated"
    wall_time_s: float = 0.0

    @property
    def best(self) -> Fit:
        """The best fit."""
        return self.calibration.best


def run_calibration(
    start: ReferenceValues = UNCALIBRATED_VALUES,
    start_name: str = "uncalibrated",
    reading: str = "stored",
    extra_starts: int = 7,
    profile_points: int = 9,
    fine_points: int = 6,
    refit_readings: bool = True,
    progress: Callable[[str], None] | None = None,
) -> CalibrationStudy:
    """Calibrate, confirm, profile and analyse (the work of ``--calibrate``).

    Args:
        start: The first start (the Latin-hypercube starts are added to it).
        start_name: What the first start is (for the report).
        reading: How B-battery's 8.1 W is read.
        extra_starts: Latin-hypercube starts.
        profile_points: Profile points over each unknown's bounds (0: no profiles).
        fine_points: Profile points around the best value.
        refit_readings: Also fit the other readings of the 8.1 W.
        progress: Called with a line for each step.

    Returns:
        The results.

    Raises:
        CalibrationError: If ngspice is missing or fails, or an option is bad.
    """
    t0 = time.perf_counter()

    def say(line: str) -> None:
        if progress is not None:
            progress(f"[calibrate {time.perf_counter() - t0:5.0f} s] {line}")

    cal = calibrate([start], reading, extra_starts, progress=say)
    best = cal.best
    final = evaluate(best.values, reading, STUDY_STEPS_PER_PERIOD)
    stored = evaluate(ReferenceValues(), reading, STUDY_STEPS_PER_PERIOD)
    try:
        spice = {name: ngspice_reference(name, best.values) for name in CIRCUIT_NAMES}
    except NgspiceError as exc:
        raise CalibrationError(f"the calibration is confirmed in ngspice: {exc}") from None
    say("ngspice run at the best fit")
    basins = distinct_basins(cal)
    profiles: dict[str, Profile] = {}
    if profile_points > 0:
        for name in FITTED:
            grid = profile_grid(name, unknown(name).get(best.values), profile_points, fine_points)
            profiles[name] = profile(best, name, grid, basins, reading)
            say(f"profile of {name} ({grid.size} points)")
    el = elasticities(best.values, reading=reading)
    fitted_cols = [k for k, u in enumerate(UNKNOWNS) if u.fitted]
    _, sv, vt = np.linalg.svd(el[:, fitted_cols], full_matrices=False)
    weakest = vt[-1] * (1.0 if vt[-1][np.argmax(np.abs(vt[-1]))] > 0 else -1.0)
    say("elasticities")
    readings: dict[str, Fit] = {}
    for other in CHARGING_POWER_READINGS if refit_readings else ():
        if other == reading:
            continue
        refit = fit(best.values, FITTED, other)
        if refit.max_abs_residual > GOAL:
            refit = min(refit, fit(start, FITTED, other), key=lambda f: f.cost)
        readings[other] = refit
        say(f"refit for the '{other}' reading")
    modes = [conduction_mode(final.results[name], best.values) for name in CIRCUIT_NAMES]
    return CalibrationStudy(
        calibration=cal,
        final=final,
        stored=stored,
        ngspice=spice,
        profiles=profiles,
        elasticities=el,
        singular_values=sv,
        weakest_direction=weakest,
        readings=readings,
        modes=modes,
        start_name=start_name,
        wall_time_s=time.perf_counter() - t0,
    )


# ---------------------------------------------------------------------------- numbers


def family_ranges(study: CalibrationStudy, tolerance: float) -> dict[str, tuple[float, float]]:
    """The range of each profiled unknown within which every figure is met within tolerance."""
    return {name: p.family_range(tolerance) for name, p in study.profiles.items()}


def profile_residual_at(prof: Profile, value: float) -> float:
    """The profile's largest residual at a value (interpolated in the logarithms)."""
    x = np.log(prof.values)
    y = np.log(np.maximum(prof.max_abs_residuals, 1e-12))
    return float(np.exp(np.interp(math.log(value), x, y)))


def at_bound(name: str, value: float) -> bool:
    """True if a value lies on (within 0.1 % of) an unknown's search bound."""
    u = unknown(name)
    return abs(math.log(value / u.lower)) < 1e-3 or abs(math.log(value / u.upper)) < 1e-3


def _range_text(name: str, lo: float, hi: float) -> str:
    u = unknown(name)
    if not math.isfinite(lo):
        return "–"
    lo_s = engineering(lo, u.unit) + (" (search bound)" if at_bound(name, lo) else "")
    hi_s = engineering(hi, u.unit) + (" (search bound)" if at_bound(name, hi) else "")
    return f"{lo_s} – {hi_s}"


def _figure_rows(study: CalibrationStudy) -> list[tuple[Any, ...]]:
    rows: list[tuple[Any, ...]] = []
    reading = study.calibration.reading
    for k, f in enumerate(THESIS_FIGURES):
        model = float(study.final.model[k])
        spice = f.model_value(study.ngspice[f.circuit], reading)
        rows.append(
            (
                f.label,
                f.printed,
                model,
                f"{100 * study.final.residuals[k]:+.3f} %",
                spice,
                f"{100 * (spice / f.value - 1):+.3f} %",
                f"{100 * (model / spice - 1):+.3f} %",
            )
        )
    spice_nc = max(study.ngspice[THESIS_NO_CHARGE].battery_power_w, 0.0)
    rows.append(
        (
            f"{THESIS_NO_CHARGE} charging power",
            "does not charge",
            study.final.no_charge_w,
            "met" if not study.final.charges_where_the_thesis_does_not else "MISSED",
            spice_nc,
            "met" if spice_nc <= 1e-6 else "MISSED",
            "",
        )
    )
    return rows


MODE_COLUMNS: tuple[str, ...] = (
    "circuit",
    "boost stage",
    "PWM periods with i_L = 0",
    "bridge conducts",
    "all four diodes conduct",
)
"""Columns of the conduction tables."""


def mode_rows(modes: list[ConductionMode]) -> list[tuple[str, ...]]:
    """Rows of a conduction table (:data:`MODE_COLUMNS`)."""
    rows: list[tuple[str, ...]] = []
    for m in modes:
        boost = m.boost_mode != "no boost stage"
        rows.append(
            (
                m.circuit,
                m.boost_mode,
                f"{100 * m.dcm_period_fraction:.0f} %" if boost else "",
                f"{100 * m.bridge_conducting_fraction:.1f} % of the time",
                f"{100 * m.bridge_freewheeling_fraction:.1f} %",
            )
        )
    return rows


# ---------------------------------------------------------------------------- files


def plot_profiles(study: CalibrationStudy, path: Path) -> Path:
    """The profiles: largest residual left, and how the other unknowns follow, per unknown."""
    names = list(study.profiles)
    fig = Figure(figsize=(3.3 * max(len(names), 1), 7.0))
    axes = fig.subplots(2, max(len(names), 1), squeeze=False)
    for j, name in enumerate(names):
        prof = study.profiles[name]
        u = unknown(name)
        x = prof.values
        top, bottom = axes[0][j], axes[1][j]
        top.plot(x, 100 * prof.max_abs_residuals, "o-", ms=3, color="k")
        top.axhline(100 * GOAL, color="C2", ls="--", lw=1.0, label="1 %")
        top.axhline(100 * FAMILY_TOLERANCE, color="C3", ls="--", lw=1.0, label="2 %")
        lo, hi = prof.family_range(FAMILY_TOLERANCE)
        if math.isfinite(lo):
            top.axvspan(lo, hi, color="C3", alpha=0.1)
            bottom.axvspan(lo, hi, color="C3", alpha=0.1)
        top.plot([prof.best_value], [100 * study.best.max_abs_residual], "r*", ms=10)
        top.set_yscale("log")
        top.set_title(f"profile of {u.symbol}", fontsize=10)
        top.set_ylabel("largest |model/thesis − 1| (%)")
        for k, other in enumerate(n for n in study.best.fitted if n != name):
            uo = unknown(other)
            y = np.array([uo.get(p.fit.values) for p in prof.points]) / uo.get(study.best.values)
            bottom.plot(x, y, "o-", ms=3, color=f"C{k}", label=uo.symbol)
        bottom.set_yscale("log")
        bottom.set_ylabel("refitted value / best fit")
        bottom.set_xlabel(f"{u.symbol} ({u.unit})")
        for ax in (top, bottom):
            if u.unit != "V":
                ax.set_xscale("log")
                ax.xaxis.set_minor_formatter(NullFormatter())
            ax.grid(True, alpha=0.3, which="both")
            ax.axvline(prof.best_value, color="r", lw=0.8, alpha=0.6)
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(
        "what the thesis's figures identify: each unknown fixed on a grid, the others refitted "
        "(shaded: every figure within 2 %)",
        fontsize=10,
    )
    fig.tight_layout()
    return save_figure(fig, path)


def write_calibration_files(study: CalibrationStudy, out: Path, figures: bool) -> list[Path]:
    """Write the calibration's CSV files (and the profile figure); returns the paths."""
    files: list[Path] = []
    best = study.best.values
    r2 = family_ranges(study, FAMILY_TOLERANCE)
    r1 = family_ranges(study, GOAL)
    rows = []
    for u in UNKNOWNS:
        lo2, hi2 = r2.get(u.name, (math.nan, math.nan))
        lo1, hi1 = r1.get(u.name, (math.nan, math.nan))
        rows.append(
            {
                "unknown": u.name,
                "symbol": u.symbol,
                "unit": u.unit,
                "role": "fitted" if u.fitted else "fixed",
                "best_fit": u.get(best),
                "stored_default": u.get(ReferenceValues()),
                "uncalibrated": u.get(UNCALIBRATED_VALUES),
                "family_2pct_low": lo2,
                "family_2pct_high": hi2,
                "family_1pct_low": lo1,
                "family_1pct_high": hi1,
                "why": u.why,
            }
        )
    files.append(write_csv(out / "calibration.csv", list(rows[0]), rows))
    start_rows = []
    for k, one in enumerate(study.calibration.fits):
        row: dict[str, Any] = {"start": k + 1}
        for name in FITTED:
            row[f"start_{name}"] = unknown(name).get(one.start)
        for name in FITTED:
            row[f"fit_{name}"] = unknown(name).get(one.values)
        row["max_abs_residual"] = one.max_abs_residual
        row["cost"] = one.cost
        row["evaluations"] = one.evaluations
        start_rows.append(row)
    files.append(write_csv(out / "calibration_starts.csv", list(start_rows[0]), start_rows))
    if study.profiles:
        prof_rows = []
        for name, prof in study.profiles.items():
            for p in prof.points:
                row = {"parameter": name, "value": p.value, "max_abs_residual": p.max_abs_residual}
                for other in FITTED:
                    row[other] = unknown(other).get(p.fit.values)
                for f, r in zip(THESIS_FIGURES, p.fit.evaluation.residuals, strict=True):
                    row[f"residual {f.label}"] = float(r)
                prof_rows.append(row)
        files.append(write_csv(out / "profile.csv", list(prof_rows[0]), prof_rows))
        if figures:
            files.append(plot_profiles(study, out / "profile.png"))
    el_rows = []
    for f, line in zip(THESIS_FIGURES, study.elasticities, strict=True):
        cells = {u.name: float(v) for u, v in zip(UNKNOWNS, line, strict=True)}
        el_rows.append({"figure": f.label, **cells})
    files.append(write_csv(out / "elasticities.csv", list(el_rows[0]), el_rows))
    return files


# ---------------------------------------------------------------------------- report


def calibration_markdown(study: CalibrationStudy) -> list[str]:
    """The calibration's section of ``circuits.md`` (lines)."""
    cal = study.calibration
    best = cal.best
    reading = cal.reading
    r2 = family_ranges(study, FAMILY_TOLERANCE)
    r1 = family_ranges(study, GOAL)
    out = [
        "## Calibration to the thesis's figures",
        "",
        "``study circuits --calibrate``: the four fitted "
        "unknowns by least squares on the relative residuals of the five figures, over the "
        "logarithms of the values within physical bounds, from "
        f"{len(cal.fits)} starts (the {study.start_name} values and "
        f"{len(cal.fits) - 1} of a Latin hypercube over the bounds); the switched model at "
        f"{FIT_STEPS_PER_PERIOD} steps per PWM period during the fit, the best fit then at "
        f"{STUDY_STEPS_PER_PERIOD} and in ngspice. B-battery's 8.1 W is read as the "
        f"'{reading}' power: {CHARGING_POWER_READINGS[reading]}.",
        "",
        md_table(
            (
                "unknown",
                "role",
                "best fit",
                "stored default",
                "uncalibrated",
                "family: all figures within 2 %",
                "within 1 %",
                "what pins it / why fixed",
            ),
            [
                (
                    f"{u.label} {u.symbol}",
                    "fitted" if u.fitted else "fixed",
                    engineering(u.get(best.values), u.unit),
                    engineering(u.get(ReferenceValues()), u.unit),
                    engineering(u.get(UNCALIBRATED_VALUES), u.unit),
                    _range_text(u.name, *r2[u.name]) if u.name in r2 else "",
                    _range_text(u.name, *r1[u.name]) if u.name in r1 else "",
                    u.why,
                )
                for u in UNKNOWNS
            ],
        ),
        "",
        "### The figures at the best fit",
        "",
        md_table(
            (
                "figure",
                "thesis",
                "switched model",
                "error",
                "ngspice",
                "error",
                "model vs ngspice",
            ),
            _figure_rows(study),
        ),
        "",
        f"Largest error {100 * study.final.max_abs_residual:.3f} % (goal: each within "
        f"{100 * GOAL:g} %); the stored defaults (rounded to four digits) give "
        f"{100 * study.stored.max_abs_residual:.3f} %.",
        "",
        "### Conduction at the best fit",
        "",
        md_table(MODE_COLUMNS, mode_rows(study.modes)),
        "",
    ]
    b = study.final.results["B"]
    out += [
        f"B's own gain at the fit is v_out/v_rect = {b.v_out_v:.2f}/{b.v_rect_v:.3f} = "
        f"{b.v_out_v / b.v_rect_v:.2f}, against the ideal continuous 1/(1 − D) = "
        f"{1 / (1 - best.values.duty):g}: the thesis's 24.41/5.58 = 4.37 divides by A's "
        "rectified voltage, but B loads the source harder and its own rectified voltage is lower.",
        "",
    ]
    out += _identification_lines(study, r2)
    out += _starts_lines(study)
    out += _reading_lines(study)
    return out


def _identification_lines(
    study: CalibrationStudy, r2: dict[str, tuple[float, float]]
) -> list[str]:
    out: list[str] = []
    if study.profiles:
        out += [
            "### What the figures identify",
            "",
            "![profiles](profile.png)",
            "",
            "Each fitted unknown fixed on a grid, the other three refitted (continued from the "
            "neighbouring point, and from the multi-start's other local minima where that "
            "misses by more than 2 %); top: the largest error left, bottom: how the refitted "
            "values follow. Away from the family the curve is an upper bound (a local refit).",
            "",
        ]
        vf = study.profiles.get("diode_forward_voltage_v")
        if vf is not None:
            silicon = profile_residual_at(vf, 0.7)
            line = (
                f"* a silicon knee of 0.7 V: the profile leaves {100 * silicon:.1f} % on some "
                "figure there"
            )
            knees = [
                f
                for f in study.calibration.fits
                if f.values.diode.forward_voltage_v >= SILICON_KNEE_V
            ]
            if knees:
                least = min(knees, key=lambda f: f.max_abs_residual)
                line += (
                    f", and the best start that ended on a knee of {SILICON_KNEE_V:g} V or more "
                    f"({least.values.diode.forward_voltage_v:.3f} V) leaves "
                    f"{100 * least.max_abs_residual:.1f} %"
                )
            out.append(line + ";")
        for name, (lo, hi) in r2.items():
            u = unknown(name)
            out.append(f"* {u.symbol}: {_range_text(name, lo, hi)} meets every figure within 2 %;")
        out += _family_curve_lines(study)
        out.append("")
    symbols = [u.symbol for u in UNKNOWNS]
    out += [
        "Elasticities d ln(figure) / d ln(value) at the best fit (±1 %): which figure moves "
        "with which value.",
        "",
        md_table(
            ("figure", *symbols),
            [
                (f.label, *[f"{v:+.3f}" for v in line])
                for f, line in zip(THESIS_FIGURES, study.elasticities, strict=True)
            ],
        ),
        "",
    ]
    fitted_symbols = [u.symbol for u in UNKNOWNS if u.fitted]
    direction = ", ".join(
        f"{s} {v:+.2f}" for s, v in zip(fitted_symbols, study.weakest_direction, strict=True)
    )
    sv = study.singular_values
    out += [
        "Singular values of the fitted columns: "
        + ", ".join(f"{v:.3g}" for v in sv)
        + f". The weakest combination (d ln of each value: {direction}) moves the figures "
        f"{sv[0] / sv[-1]:.0f} times less than the strongest: along it the values trade "
        "against each other and the figures hardly change; that is the family.",
        "",
    ]
    return out


def _values_text(values: ReferenceValues, digits: int) -> str:
    return ", ".join(engineering(unknown(n).get(values), unknown(n).unit, digits) for n in FITTED)


def _family_curve_lines(study: CalibrationStudy) -> list[str]:
    """How the other values follow along the weakest unknown's profile, within the family."""
    name = FITTED[int(np.argmax(np.abs(study.weakest_direction)))]
    prof = study.profiles.get(name)
    if prof is None:
        return []
    inside = [p for p in prof.points if p.max_abs_residual <= FAMILY_TOLERANCE]
    if len(inside) < 2:
        return []
    u = unknown(name)
    ends = (inside[0], inside[-1])
    parts = []
    for other in FITTED:
        if other == name:
            continue
        uo = unknown(other)
        a, b = (uo.get(p.fit.values) for p in ends)
        parts.append(f"{uo.symbol} from {engineering(a, uo.unit)} to {engineering(b, uo.unit)}")
    return [
        f"* the family is a curve along {u.symbol} (the weakest combination below): from "
        f"{engineering(ends[0].value, u.unit)} to {engineering(ends[1].value, u.unit)} "
        f"the refit takes {', '.join(parts)}."
    ]


def _starts_lines(study: CalibrationStudy) -> list[str]:
    rows = []
    for k, f in enumerate(study.calibration.fits):
        rows.append(
            (
                k + 1,
                _values_text(f.start, 3),
                _values_text(f.values, 4),
                f"{100 * f.max_abs_residual:.3f} %",
                f.evaluations,
            )
        )
    symbols = ", ".join(unknown(n).symbol for n in FITTED)
    return [
        "### The starts",
        "",
        "Local fits from each start; the ones that stop elsewhere sit in other local minima "
        "(a large filter capacitor with a silicon knee, or a bound), which is why the fit "
        "starts from several.",
        "",
        md_table(
            ("start", f"from ({symbols})", "to", "largest error", "circuit-set evaluations"),
            rows,
        ),
        "",
    ]


def _reading_lines(study: CalibrationStudy) -> list[str]:
    best = study.best
    rows: list[tuple[Any, ...]] = [
        (
            study.calibration.reading + " (fitted)",
            f"{100 * best.max_abs_residual:.3f} %",
            *[engineering(unknown(n).get(best.values), unknown(n).unit) for n in FITTED],
        )
    ]
    for name, f in study.readings.items():
        rows.append(
            (
                name,
                f"{100 * f.max_abs_residual:.3f} %",
                *[engineering(unknown(n).get(f.values), unknown(n).unit) for n in FITTED],
            )
        )
    v = UNCALIBRATED_VALUES
    loop_uncal = v.source_resistance_ohm + 2 * v.diode.on_resistance_ohm
    bound_uncal = bridge_power_bound_w(
        v.source_amplitude_v, loop_uncal, 2 * v.diode.forward_voltage_v
    )
    bv = best.values
    loop_fit = bv.source_resistance_ohm + 2 * bv.diode.on_resistance_ohm
    bound_fit = bridge_power_bound_w(
        bv.source_amplitude_v, loop_fit, 2 * bv.diode.forward_voltage_v
    )
    r_max = bridge_power_bound_w(v.source_amplitude_v, 1.0, 2 * v.diode.forward_voltage_v) / 8.1
    bb = study.final.results["B-battery"]
    return [
        "### Reading the 8.1 W",
        "",
        f"A {v.source_amplitude_v:g} V amplitude source through R_s + 2·R_on = {loop_uncal:g} Ω "
        f"and two {v.diode.forward_voltage_v:g} V knees can deliver at most "
        f"{bound_uncal:.2f} W into any load (matched at every instant), so the uncalibrated "
        f"circuit cannot charge at 8.1 W whatever the converter; with those knees 8.1 W needs "
        f"a loop below {r_max:.2f} Ω even without any other loss. At the fit the loop is "
        f"{loop_fit:.3f} Ω with {bv.diode.forward_voltage_v:.3f} V knees (bound "
        f"{bound_fit:.1f} W); B-battery then takes {bb.source_power_w:.2f} W from the source "
        f"and puts {bb.battery_power_w:.2f} W into the OCV ({bb.load_power_w:.2f} W at the "
        "terminals).",
        "",
        "Each reading of the 8.1 W fitted (the other readings refitted from the best fit, "
        "and from the first start too where that misses 1 %; the better kept; not with "
        "``--quick``):",
        "",
        md_table(
            ("reading", "largest error", *[unknown(n).symbol for n in FITTED]),
            rows,
        ),
        "",
        *_reading_verdict(study),
    ]


def _reading_verdict(study: CalibrationStudy) -> list[str]:
    met = [study.calibration.reading] if study.best.max_abs_residual <= GOAL else []
    met += [name for name, f in study.readings.items() if f.max_abs_residual <= GOAL]
    missed = [name for name, f in study.readings.items() if f.max_abs_residual > GOAL]
    if not study.readings:
        return ["The other readings were not refitted (``--quick``).", ""]
    if not met:
        return ["No reading meets every figure within 1 %.", ""]
    text = (
        f"{len(met)} of the {len(study.readings) + 1} readings meet every figure within 1 % "
        f"({', '.join(met)})"
    )
    if len(met) > 1:
        text += (
            ": the figures cannot tell which power the thesis meant; the fit reads it as "
            f"'{study.calibration.reading}'"
        )
    if missed:
        text += f"; {', '.join(missed)} does not"
    return [text + ".", ""]
