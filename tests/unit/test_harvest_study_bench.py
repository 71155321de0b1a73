"""The integrator benchmark's baseline (RK45 on the stacked runs) and its report."""

from __future__ import annotations

import numpy as np

from regen_suspension import bench_integrator
from regen_suspension.study import harvest

# RK45's own error bounds the agreement, not the exact integrator's (which is exact to
# rounding for the piecewise-linear road). solve_ivp keeps each step's local error within
# rtol·|x| (rtol = 1e-6; atol = 1e-9 m is below 1e-6 of the states here). A stable linear
# system forgets an error at the rate of its slowest mode, the body's (1.17 Hz, ω = 7.35
# rad/s, ζ = c1/(2·√(k1·m1)) = 0.264 for the default car), so the errors of the last
# 1/(ζ·ω·h) steps add up: 1030 steps at RK45's median step here, h = 0.5 ms (measured:
# 7411 steps over the 3.6 s of this cell, 0.05 to 1.9 ms). The states' relative error is
# then at most 1030·rtol ≈ 1e-3, the mean of P ∝ v_d² twice that and its mean square
# (∝ v_d⁴) four times. Which steps RK45 takes depends on rounding in its error estimate, so
# its result moves within that bound from one CPU to another (measured: 2.4e-5 to 1.5e-4
# relative in the mean square under the CPU settings the suite is run with, 2.7e-4 on an
# AMD EPYC, which failed the 2e-4 this test used to ask).
RK45_STATE_RTOL = 1030 * bench_integrator.RK45_RTOL


def test_rk45_baseline_agrees_with_the_exact_integrator():
    cell = harvest.cell_roads("C", 60.0, 2, 10.0, seed=3)
    exact = harvest.simulate_cell(cell)
    rk = bench_integrator.rk45_cell(cell)
    np.testing.assert_allclose(rk.mean_w, exact.mean_w, rtol=2 * RK45_STATE_RTOL)
    np.testing.assert_allclose(rk.mean_square_w2, exact.mean_square_w2, rtol=4 * RK45_STATE_RTOL)


def test_run_reports_times_ratio_and_agreement(capsys):
    numbers = bench_integrator.run(subset=(("B", 80.0),), reps=2, length_m=10.0, seed=4)
    out = capsys.readouterr().out
    assert "speed ratio" in out and "equal or better" in out
    assert numbers["speed_ratio"] == numbers["rk45_s"] / numbers["project_s"]
    assert numbers["speed_ratio"] > 1.0
    assert numbers["max_rel_difference_between_integrators"] < 1e-3
    assert numbers["samples"] == 2 * harvest.cell_roads("B", 80.0, 1, 10.0, 4).roads.size
