"""Benchmark: the harvest study's simulations under RK45 against the project's integrator.

Both run in one process on the same roads and are compared with the oracle. The baseline
is ``scipy.integrate.solve_ivp(method="RK45", rtol=1e-6)`` (the equivalent of MATLAB's
ode45) with an absolute tolerance of 1e-9 (m, m/s) so that the smoothest roads are resolved
too, driven by the same piecewise-linear road as the project's integrator. To favour the
baseline, all runs of a cell are stacked into one vectorised system, so that one
right-hand-side call advances every run (the step count is that of a single run and numpy's
per-call overhead is shared); run by run, as ode45 is usually called, RK45 would be about
R times slower still.

The whole default study (20 cells × 10 runs of 1000 m) would take RK45 about 13 minutes,
so the benchmark runs a representative subset under both: class C at the study's lowest
and highest speeds (30 and 100 km/h), every run of those cells at full length. RK45's
cost per simulated sample is near-independent of the class (a linear system under relative
tolerances) and falls with speed; the printout extrapolates the full-study time from the
two measured speeds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
import scipy.integrate

from quarter_car_node import oracle
from quarter_car_node.model import state_space
from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParams
from regen_suspension.study import harvest

RK45_RTOL: float = 1e-6
RK45_ATOL: float = 1e-9
SUBSET: tuple[tuple[str, float], ...] = (("C", 30.0), ("C", 100.0))
"""(class, km/h) cells run under both integrators."""


def rk45_cell(
    cell: harvest.CellRoads, vehicle: VehicleParams = DEFAULT_VEHICLE
) -> harvest.CellRuns:
    """The runs of one cell under ``solve_ivp`` RK45, all stacked in one system."""
    roads, dt = cell.roads, cell.dt_s
    reps, n = roads.shape
    ss = state_space(vehicle)
    a_t = ss.A.T
    b_y0, b_rate = ss.B[:, 0], ss.B[:, 1]
    rates = np.diff(roads, axis=1) / dt

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        k = min(max(int(t / dt), 0), n - 2)
        frac = t / dt - k
        y0 = roads[:, k] + (roads[:, k + 1] - roads[:, k]) * frac
        dx = x.reshape(reps, 4) @ a_t + np.outer(y0, b_y0) + np.outer(rates[:, k], b_rate)
        return np.asarray(dx.ravel())

    x0 = np.zeros((reps, 4))
    x0[:, 0] = roads[:, 0]
    x0[:, 1] = roads[:, 0]
    t_eval = dt * np.arange(n)
    sol = scipy.integrate.solve_ivp(
        rhs,
        (0.0, float(t_eval[-1])),
        x0.ravel(),
        method="RK45",
        rtol=RK45_RTOL,
        atol=RK45_ATOL,
        t_eval=t_eval,
    )
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    states = sol.y.reshape(reps, 4, n)
    v_d = states[:, 3, :] - states[:, 2, :]
    return harvest.power_statistics(vehicle.c1 * v_d**2, cell.n_lead)


def _relative_errors(runs: harvest.CellRuns, analytic: float) -> tuple[float, float]:
    """(|mean − oracle|/oracle, |mean − oracle|/CI95) of a cell."""
    mean = float(np.mean(runs.mean_w))
    ci = harvest.ci95_half_width(runs.mean_w)
    return abs(mean / analytic - 1.0), abs(mean - analytic) / ci


def run(
    subset: Sequence[tuple[str, float]] = SUBSET,
    reps: int = harvest.DEFAULT_REPS,
    length_m: float = harvest.DEFAULT_LENGTH_M,
    seed: int = harvest.DEFAULT_SEED,
    vehicle: VehicleParams = DEFAULT_VEHICLE,
) -> dict[str, float]:
    """Run the benchmark; print and return the measured numbers.

    Args:
        subset: (class, km/h) cells of the harvest study to run under both integrators.
        reps: Runs per cell (the study's default 10).
        length_m: Measured road length (m) (the study's default 1000).
        seed: Master seed (the study's default, so the roads are the study's).
        vehicle: The quarter car.

    Returns:
        Times (s), their ratio, the samples simulated and the agreement with the oracle.
    """
    t_rk = t_proj = 0.0
    samples = 0
    worst = {"rk45": 0.0, "project": 0.0}
    worst_z = {"rk45": 0.0, "project": 0.0}
    max_diff = 0.0
    per_sample_rk: dict[float, float] = {}
    lines = []
    for letter, speed in subset:
        cell = harvest.cell_roads(letter, speed, reps, length_m, seed, vehicle)
        analytic = oracle.expected_damper_power_w(vehicle, cell.spec, cell.speed_mps)
        start = time.perf_counter()
        proj = harvest.simulate_cell(cell, vehicle)
        t_p = time.perf_counter() - start
        start = time.perf_counter()
        rk = rk45_cell(cell, vehicle)
        t_r = time.perf_counter() - start
        t_proj += t_p
        t_rk += t_r
        samples += cell.roads.size
        per_sample_rk[speed] = t_r / cell.roads.size
        for name, runs in (("rk45", rk), ("project", proj)):
            rel, z = _relative_errors(runs, analytic)
            worst[name] = max(worst[name], rel)
            worst_z[name] = max(worst_z[name], z)
        diff = float(np.max(np.abs(rk.mean_w / proj.mean_w - 1.0)))
        max_diff = max(max_diff, diff)
        lines.append(
            f"  class {letter} at {speed:g} km/h: oracle {analytic:.4g} W, project "
            f"{np.mean(proj.mean_w):.4g} W in {t_p:.2f} s, RK45 {np.mean(rk.mean_w):.4g} W in "
            f"{t_r:.1f} s; runs differ by at most {diff:.1e} (relative)"
        )
    ratio = t_rk / t_proj
    full_rk = _full_study_estimate(per_sample_rk, reps, length_m, vehicle)
    met = "met" if worst["project"] <= worst["rk45"] * (1 + 1e-9) + 1e-12 else "NOT met"
    cells = ", ".join(f"{c} at {v:g} km/h" for c, v in subset)
    print(
        f"integrator benchmark: harvest-study subset ({cells}; {reps} roads of {length_m:g} m "
        f"each, {samples / 1e6:.2f} M samples)\n"
        f"  the full default study under RK45 would take about {full_rk / 60:.0f} min "
        "(extrapolated from the measured speeds), hence the subset"
    )
    for line in lines:
        print(line)
    print(
        f"  solve_ivp RK45 (rtol {RK45_RTOL:g}, atol {RK45_ATOL:g}; runs of a cell stacked): "
        f"{t_rk:.1f} s\n"
        f"  project integrator (exact FOH discretisation, vectorised): {t_proj:.2f} s\n"
        f"  speed ratio: {ratio:.0f}x (goal >= 50x)\n"
        f"  worst |mean - oracle|/oracle: project {100 * worst['project']:.3f} %, RK45 "
        f"{100 * worst['rk45']:.3f} % (worst |z| vs the 95 % half-width: project "
        f"{worst_z['project']:.2f}, RK45 {worst_z['rk45']:.2f}); equal or better: {met}"
    )
    return {
        "rk45_s": t_rk,
        "project_s": t_proj,
        "speed_ratio": ratio,
        "samples": float(samples),
        "project_us_per_sample": 1e6 * t_proj / samples,
        "rk45_us_per_sample": 1e6 * t_rk / samples,
        "project_worst_rel_error": worst["project"],
        "rk45_worst_rel_error": worst["rk45"],
        "max_rel_difference_between_integrators": max_diff,
        "full_study_rk45_estimate_s": full_rk,
    }


def _full_study_estimate(
    per_sample_s: dict[float, float], reps: int, length_m: float, vehicle: VehicleParams
) -> float:
    """RK45 time (s) for the whole default study, interpolating cost per sample in speed."""
    speeds = sorted(per_sample_s)
    costs = [per_sample_s[s] for s in speeds]
    total = 0.0
    for speed in harvest.DEFAULT_SPEEDS_KMH:
        lead = harvest.settle_time_s(vehicle) * speed * harvest.KMH
        n = math.ceil(lead * harvest.SAMPLES_PER_M) + length_m * harvest.SAMPLES_PER_M + 1
        cost = float(np.interp(speed, speeds, costs)) if len(speeds) > 1 else costs[0]
        total += cost * n * reps * len(harvest.DEFAULT_CLASSES)
    return total


HISTORY_DESCRIPTION = (
    "The harvest study's subset under scipy's solve_ivp RK45 (the baseline) and the project's "
    "exact discretisation, in one process; the worst deviation of a cell's mean power from "
    "the oracle for each."
)
HISTORY_COLUMNS = (
    "samples",
    "RK45 (s)",
    "exact (s)",
    "speed-up",
    "worst error RK45",
    "worst error exact",
)


def history_rows(result: dict[str, float]) -> list[list[str]]:
    """The history's cells of one run."""
    return [
        [
            f"{result['samples']:.0f}",
            f"{result['rk45_s']:.1f}",
            f"{result['project_s']:.2f}",
            f"{result['speed_ratio']:.0f}",
            f"{100 * result['rk45_worst_rel_error']:.2f} %",
            f"{100 * result['project_worst_rel_error']:.2f} %",
        ]
    ]


if __name__ == "__main__":
    run()
