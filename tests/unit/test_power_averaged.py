"""Averaged boost model: exact periodic steady state against brute force, limits, inversion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from boost_converter_node.averaged import (
    boost_at_input_current,
    boost_average,
    chain_operating_point,
    duty_for_input_current,
    low_current_input_resistance_ohm,
)
from boost_converter_node.components import BatteryParams, BoostParams, DiodeParams

DAMPER = BoostParams()
REFERENCE = BoostParams(
    inductance_h=10e-3,
    inductor_resistance_ohm=0.1,
    switch_resistance_ohm=0.05,
    diode=DiodeParams(0.7, 0.05),
    switching_frequency_hz=1000.0,
)


def brute_force(
    boost: BoostParams, d: float, v_in: float, v_out: float, n: int = 1000
) -> tuple[float, float, float]:
    """Inductor current by small exact steps of the scalar ODE; zero crossings interpolated.

    Runs eight of the slowest time constants, then integrates the last period.
    """
    period = boost.period_s
    h = period / n
    ind = boost.inductance_h
    tau = ind / min(boost.on_path_resistance_ohm, boost.off_path_resistance_ohm)
    periods = math.ceil(8.0 * tau / period) + 1
    n_on = round(d * n)
    decay_on = math.exp(-boost.on_path_resistance_ohm * h / ind)
    decay_off = math.exp(-boost.off_path_resistance_ohm * h / ind)
    a_on = v_in / boost.on_path_resistance_ohm
    v_off = v_in - boost.diode.forward_voltage_v - v_out
    a_off = v_off / boost.off_path_resistance_ohm
    i = 0.0
    q_in = q_d = s_l = 0.0
    for p in range(periods):
        last = p == periods - 1
        for k in range(n):
            if k < n_on:
                new = a_on + (i - a_on) * decay_on
                frac = 1.0
            else:
                if i <= 0.0 and v_off <= 0.0:
                    i = 0.0
                    continue
                new = a_off + (i - a_off) * decay_off
                frac = 1.0
                if new < 0.0:
                    frac = i / (i - new)
                    new = 0.0
            if last:
                q = 0.5 * (i + new) * h * frac
                q_in += q
                s_l += (i * i + i * new + new * new) / 3.0 * h * frac
                if k >= n_on:
                    q_d += q
            i = new
    return q_in / period, q_d / period, boost.inductor_resistance_ohm * s_l / period


@pytest.mark.parametrize(
    ("boost", "d", "v_in", "v_out"),
    [
        (DAMPER, 0.3, 5.0, 13.0),  # DCM
        (DAMPER, 0.6, 5.0, 13.0),  # DCM near the boundary
        (DAMPER, 0.8, 5.0, 13.0),  # CCM
        (DAMPER, 0.2, 11.0, 13.0),  # CCM at high input
        (REFERENCE, 0.8, 4.6, 28.0),  # the reference circuit B on 1 kΩ: DCM
        (REFERENCE, 0.8, 2.7, 12.0),  # B-battery: CCM
    ],
)
def test_exact_periodic_state_matches_brute_force(
    boost: BoostParams, d: float, v_in: float, v_out: float
) -> None:
    avg = boost_average(d, v_in, v_out, boost)
    i_in, i_d, p_l = brute_force(boost, d, v_in, v_out)
    assert float(avg.input_current_a) == pytest.approx(i_in, rel=2e-3)
    assert float(avg.diode_current_a) == pytest.approx(i_d, rel=2e-3)
    assert float(avg.inductor_loss_w) == pytest.approx(p_l, rel=5e-3)


def test_energy_identity_holds_in_both_modes() -> None:
    d = np.linspace(0.0, 0.95, 40)
    for v_in in (0.5, 3.0, 8.0, 12.0):
        avg = boost_average(d, v_in, 13.0, DAMPER)
        assert np.any(avg.ccm) or v_in < 1.0
        err = avg.input_power_w - avg.loss_w - avg.output_power_w
        assert np.max(np.abs(err)) <= 1e-9 * max(1.0, float(np.max(avg.input_power_w)))


def test_lossless_limits() -> None:
    ideal = BoostParams(
        inductor_resistance_ohm=1e-9, switch_resistance_ohm=1e-9, diode=DiodeParams(0.0, 1e-9)
    )
    # DCM: I_in = V_in·D²·T·V_o/(2·L·(V_o − V_in)).
    d, v_in, v_out = 0.3, 4.0, 12.0
    avg = boost_average(d, v_in, v_out, ideal)
    assert not bool(avg.ccm)
    expected = v_in * d * d * ideal.period_s * v_out / (2 * ideal.inductance_h * (v_out - v_in))
    assert float(avg.input_current_a) == pytest.approx(expected, rel=1e-6)
    # CCM: the volt-second balance fixes M = 1/(1 − D); at V_out = V_in/(1 − D) exactly
    # the current is undetermined, a hair above it runs backwards, below it runs forwards.
    d = 0.6
    above = boost_average(d, 4.0, 4.0 / (1 - d) * 0.999, ideal)
    assert bool(above.ccm) and float(above.input_current_a) > 100.0
    # the low-current input resistance of DCM is 2·L·f/D²
    r = low_current_input_resistance_ohm(0.8, ideal)
    assert r == pytest.approx(
        2 * ideal.inductance_h * ideal.switching_frequency_hz / 0.64, rel=1e-6
    )


def test_inversion_finds_the_duty_that_draws_the_current() -> None:
    rng = np.random.default_rng(4)
    v_out = rng.uniform(12.0, 25.0, 2000)
    v_in = rng.uniform(0.02, 0.9, 2000) * v_out
    i_t = rng.uniform(0.05, 60.0, 2000)
    duty, neg = duty_for_input_current(i_t, v_in, v_out, DAMPER)
    reachable = ~neg & (duty < 0.99)
    assert reachable.mean() > 0.9
    got = boost_average(duty, v_in, v_out, DAMPER).input_current_a
    err = np.abs(got - i_t) / i_t
    assert np.max(err[reachable]) < 1e-5
    # a boost cannot buck: above V_out + V_D the direct current exceeds small targets
    avg, neg = boost_at_input_current(1.0, 15.0, 12.0, DAMPER)
    assert bool(neg) and float(avg.duty) == 0.0


def test_chain_operating_point_balances_source_and_converter() -> None:
    for duty in (0.2, 0.6, 0.9):
        op = chain_operating_point(12.0, 0.5, 1.4, 0.04, BatteryParams(), DAMPER, duty)
        assert op.source_current_a == pytest.approx((12.0 - 1.4 - op.rectified_voltage_v) / 0.54)
        avg = boost_average(duty, op.rectified_voltage_v, op.output_voltage_v, DAMPER)
        assert float(avg.input_current_a) == pytest.approx(op.source_current_a, rel=1e-9)
        assert op.output_voltage_v == pytest.approx(12.0 + 0.2 * op.output_current_a, rel=1e-9)
        total = (
            op.source_loss_w
            + op.rectifier_loss_w
            + op.switch_loss_w
            + op.converter_loss_w
            + op.battery_internal_loss_w
            + op.battery_power_w
        )
        assert total == pytest.approx(op.source_power_w, rel=1e-9)
    # without a converter below OCV + 2·V_f: nothing (the dead zone)
    op = chain_operating_point(13.0, 0.5, 1.4, 0.04, BatteryParams())
    assert op.source_current_a == 0.0 and op.battery_power_w == 0.0
