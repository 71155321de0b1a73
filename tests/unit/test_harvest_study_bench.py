"""The integrator benchmark's baseline (RK45 on the stacked runs) and its report."""

from __future__ import annotations

import numpy as np

from regen_suspension import bench_integrator
from regen_suspension.study import harvest


def test_rk45_baseline_agrees_with_the_exact_integrator():
    cell = harvest.cell_roads("C", 60.0, 2, 10.0, seed=3)
    exact = harvest.simulate_cell(cell)
    rk = bench_integrator.rk45_cell(cell)
    np.testing.assert_allclose(rk.mean_w, exact.mean_w, rtol=1e-4)
    np.testing.assert_allclose(rk.mean_square_w2, exact.mean_square_w2, rtol=2e-4)


def test_run_reports_times_ratio_and_agreement(capsys):
    numbers = bench_integrator.run(subset=(("B", 80.0),), reps=2, length_m=10.0, seed=4)
    out = capsys.readouterr().out
    assert "speed ratio" in out and "equal or better" in out
    assert numbers["speed_ratio"] == numbers["rk45_s"] / numbers["project_s"]
    assert numbers["speed_ratio"] > 1.0
    assert numbers["max_rel_difference_between_integrators"] < 1e-3
    assert numbers["samples"] == 2 * harvest.cell_roads("B", 80.0, 1, 10.0, 4).roads.size
