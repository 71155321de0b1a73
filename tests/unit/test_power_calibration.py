"""Calibration of the reference circuits to the thesis's PSpice figures (docs/model.md §6).

The stored calibrated values must reproduce the thesis's four results within 1 %; a fit
started far from them must land in the family that meets the figures within 2 %; the
pieces of the identification (profile ranges, elasticities, conduction modes, the bridge
power bound) are checked against what they must be.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from boost_converter_node.components import DiodeParams
from boost_converter_node.errors import PowerChainError
from boost_converter_node.reference import (
    THESIS_FIGURES,
    UNCALIBRATED_VALUES,
    VALUE_SETS,
    ReferenceValues,
    simulate_reference,
    value_set,
)
from regen_suspension.study.calibration import (
    FITTED,
    UNKNOWNS,
    CalibrationError,
    Profile,
    ProfilePoint,
    bridge_power_bound_w,
    conduction_mode,
    elasticities,
    evaluate,
    fit,
    latin_hypercube_starts,
    profile,
    unknown,
)


@pytest.fixture(scope="module")
def stored() -> Any:
    return evaluate(ReferenceValues(), "stored", steps_per_period=100)


def test_the_calibrated_defaults_meet_every_thesis_figure_within_1_percent(stored: Any) -> None:
    assert VALUE_SETS["calibrated"] == ReferenceValues()
    for f, model, r in zip(THESIS_FIGURES, stored.model, stored.residuals, strict=True):
        assert abs(r) <= 0.01, f"{f.label}: model {model:.6g}, thesis {f.printed}"
    # A on the 12 V battery cannot charge it: its peak 7 V − 2·V_f is below 12 V
    assert not stored.charges_where_the_thesis_does_not
    assert stored.results["A-battery"].battery_power_w == pytest.approx(0.0, abs=1e-9)
    assert stored.meets(0.01)


def test_the_uncalibrated_values_miss_the_thesis_as_the_issue_says() -> None:
    # B 16 % high in voltage, 34 % in power; B-battery's charging power 72 % low
    ev = evaluate(UNCALIBRATED_VALUES, "stored", steps_per_period=100)
    by = {f.label: r for f, r in zip(THESIS_FIGURES, ev.residuals, strict=True)}
    assert by["B v_out_v"] == pytest.approx(0.158, abs=0.005)
    assert by["B load_power_w"] == pytest.approx(0.341, abs=0.01)
    assert by["B-battery charging_power_w"] == pytest.approx(-0.72, abs=0.01)
    assert not ev.meets(0.02)


def test_a_fit_from_another_start_lands_in_the_family() -> None:
    # Far from the stored values in every fitted unknown (7x, 1.3x, 1.6x, 4.5x).
    start = ReferenceValues().replace(
        source_resistance_ohm=0.3,
        diode=DiodeParams(0.6, 0.05),
        boost_inductance_h=20e-3,
        filter_capacitance_f=100e-6,
    )
    assert not evaluate(start).meets(0.1)
    result = fit(start, max_iterations=30)
    assert result.evaluation.meets(0.02), result.evaluation.residuals
    assert result.max_abs_residual < 0.005
    v = result.values
    # what the figures pin: L tightly, the knee to the Schottky class, a small filter
    assert 11.5e-3 < v.boost_inductance_h < 14e-3
    assert 0.3 < v.diode.forward_voltage_v < 0.53
    assert 8e-6 < v.filter_capacitance_f < 45e-6
    assert v.source_resistance_ohm < 0.25
    # the unknowns not fitted are the start's
    assert v.diode.on_resistance_ohm == start.diode.on_resistance_ohm
    assert v.switch_resistance_ohm == start.switch_resistance_ohm


def test_a_profile_point_off_the_family_misses_and_one_on_it_meets() -> None:
    best = fit(ReferenceValues(), max_iterations=4)
    prof = profile(best, "boost_inductance_h", grid=[8e-3, 12.5e-3], max_iterations=10)
    by = {round(p.value * 1e4): p.max_abs_residual for p in prof.points}
    assert by[round(12.5e-3 * 1e4)] < 0.02  # near the best L: refitted, meets
    assert by[80] > 0.02  # 8 mH: B's gain too high whatever the rest
    lo, hi = prof.family_range(0.02)
    assert 8e-3 < lo < ReferenceValues().boost_inductance_h < hi


def _fake_profile(values: list[float], residuals: list[float], best: float) -> Profile:
    prof = Profile(name="boost_inductance_h", best_value=best)
    fake: Any = SimpleNamespace
    prof.points = [
        ProfilePoint(x, fake(max_abs_residual=r)) for x, r in zip(values, residuals, strict=True)
    ]
    return prof


def test_family_range_interpolates_the_crossings_in_the_logarithm() -> None:
    prof = _fake_profile([1.0, 2.0, 4.0, 8.0, 16.0], [0.05, 0.01, 0.0, 0.01, 0.03], 4.0)
    lo, hi = prof.family_range(0.02)
    # between 1 (5 %) and 2 (1 %): a quarter of the way in log from 2 towards 1
    assert lo == pytest.approx(2.0 * 2.0**-0.25)
    assert hi == pytest.approx(8.0 * 2.0**0.5)
    # a grid that does not cross ends the family at its end
    assert _fake_profile([1.0, 2.0], [0.0, 0.01], 1.0).family_range(0.02) == (1.0, 2.0)
    # a best fit that misses: no family
    assert math.isnan(_fake_profile([1.0], [0.05], 1.0).family_range(0.02)[0])


def test_elasticities_say_which_figure_moves_with_which_value(stored: Any) -> None:
    el = elasticities(ReferenceValues(), steps_per_period=40)
    names = [u.name for u in UNKNOWNS]
    rows = {
        f.label: dict(zip(names, line, strict=True))
        for f, line in zip(THESIS_FIGURES, el, strict=True)
    }
    # A has no boost stage: its figures do not move with L, R_L, R_sw at all
    for name in ("boost_inductance_h", "boost_inductor_resistance_ohm", "switch_resistance_ohm"):
        assert rows["A v_out_v"][name] == 0.0
    # A's voltage falls with the knee, rises with the filter (less ripple)
    assert rows["A v_out_v"]["diode_forward_voltage_v"] < -0.1
    assert rows["A v_out_v"]["filter_capacitance_f"] > 0.01
    # B's voltage falls with L (the stage runs partly discontinuous)
    assert rows["B v_out_v"]["boost_inductance_h"] < -0.1
    # B-battery's charging power falls with every series resistance
    for name in ("source_resistance_ohm", "diode_on_resistance_ohm", "switch_resistance_ohm"):
        assert rows["B-battery charging_power_w"][name] < -0.05
    # power ~ voltage² on a resistor
    assert rows["B load_power_w"]["boost_inductance_h"] == pytest.approx(
        2.0 * rows["B v_out_v"]["boost_inductance_h"], rel=0.05
    )


def test_conduction_modes_at_the_fit_and_before_it() -> None:
    cal = ReferenceValues()
    b = conduction_mode(simulate_reference("B", cal), cal)
    bb = conduction_mode(simulate_reference("B-battery", cal), cal)
    a = conduction_mode(simulate_reference("A", cal), cal)
    assert b.boost_mode == "DCM in part of the period" and 0.0 < b.dcm_period_fraction < 1.0
    assert bb.boost_mode == "CCM" and bb.dcm_period_fraction == 0.0
    # the 22 µF filter in front of a 12 mH inductance on the battery: the bridge freewheels
    assert bb.bridge_freewheeling_fraction > 0.0
    assert a.boost_mode == "no boost stage" and 0.0 < a.bridge_conducting_fraction < 0.5
    # uncalibrated: 10 mH is below the 16 mH critical inductance at 1 kΩ
    unc = UNCALIBRATED_VALUES
    assert conduction_mode(simulate_reference("B", unc), unc).boost_mode == "DCM"
    assert conduction_mode(simulate_reference("B-battery", unc), unc).boost_mode == "CCM"


def test_bridge_power_bound() -> None:
    # no diode drop: the matched-load power of a sine source, (A/√2)²/(4·R)
    assert bridge_power_bound_w(7.0, 1.0, 0.0) == pytest.approx(49.0 / 8.0)
    assert bridge_power_bound_w(7.0, 1.0, 7.5) == 0.0
    # a brute-force instantaneous optimum: v = (|e| − d)/2 wherever |e| > d
    theta = np.linspace(0.0, math.pi, 200_001)
    e = 7.0 * np.sin(theta)
    p = np.where(e > 1.4, (e - 1.4) ** 2 / (4.0 * 1.1), 0.0)
    assert bridge_power_bound_w(7.0, 1.1, 1.4) == pytest.approx(float(np.mean(p)), rel=1e-4)
    # the issue's point: 1 Ω and silicon diodes cannot deliver 8.1 W into anything
    assert bridge_power_bound_w(7.0, 1.1, 1.4) < 8.1
    with pytest.raises(CalibrationError):
        bridge_power_bound_w(7.0, 0.0, 1.4)


def test_latin_hypercube_starts_are_deterministic_and_inside_the_bounds() -> None:
    a = latin_hypercube_starts(6, seed=3)
    assert a == latin_hypercube_starts(6, seed=3) and a != latin_hypercube_starts(6, seed=4)
    for name in FITTED:
        u = unknown(name)
        xs = sorted(u.get(s) for s in a)
        assert u.lower < xs[0] and xs[-1] < u.upper
        # one start per stratum of the logarithmic span
        strata = [
            int(6 * (math.log(x / u.lower) / math.log(u.upper / u.lower) - 0.1) / 0.8) for x in xs
        ]
        assert strata == list(range(6))
    assert latin_hypercube_starts(0) == []


def test_bad_names_and_readings_are_refused_with_the_allowed_ones() -> None:
    with pytest.raises(CalibrationError, match="allowed are"):
        evaluate(ReferenceValues(), "peak")
    with pytest.raises(CalibrationError, match="allowed are"):
        unknown("gate_charge_c")
    with pytest.raises(CalibrationError, match="nothing to fit"):
        fit(ReferenceValues(), fitted=())
    with pytest.raises(PowerChainError, match="calibrated, uncalibrated"):
        value_set("measured")
    a = simulate_reference("A", ReferenceValues())
    with pytest.raises(PowerChainError, match="no battery"):
        a.charging_power_w()
    bb = simulate_reference("B-battery", ReferenceValues())
    assert bb.charging_power_w("stored") == bb.battery_power_w
    assert bb.charging_power_w("terminal") == bb.load_power_w
    assert bb.charging_power_w("source") == bb.source_power_w
    with pytest.raises(PowerChainError, match="allowed are"):
        bb.charging_power_w("peak")


def test_unknowns_read_and_write_the_reference_values() -> None:
    v = ReferenceValues()
    for u in UNKNOWNS:
        x = u.get(v)
        w = u.set(v, 2.0 * x)
        assert u.get(w) == pytest.approx(2.0 * x)
        others = [o for o in UNKNOWNS if o.name != u.name]
        assert all(o.get(w) == o.get(v) for o in others)
        assert u.lower < x < u.upper
    assert [u.name for u in UNKNOWNS if u.fitted] == list(FITTED)
