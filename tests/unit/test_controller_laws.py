"""Control laws: LQR on the quarter car, its reduction to the car's law, regen damping."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from harvest_controller import laws
from harvest_controller.decision import Preference
from harvest_controller.laws import (
    COMFORT_WEIGHTS,
    HANDLING_WEIGHTS,
    LawDesignError,
    LqrWeights,
    design_lqr,
    lqr_full_state,
    optimal_passive_damping,
    predict,
    quadratic_cost,
    regen_damping,
    relative_to_gains,
    skyhook_gains,
)
from harvest_controller.plant import LinearLaw
from quarter_car_node.integrator import simulate
from quarter_car_node.iso2631 import weighted_rms
from quarter_car_node.vehicle import DEFAULT_VEHICLE
from regen_graph.wire import ActuatorLaw
from road_profile_node.road import RoadRealisation, RoadSpec

V = DEFAULT_VEHICLE
C_MECH = 400.0
PHI0 = 16e-6
SPEED = 60 / 3.6


def test_full_state_lqr_solves_the_riccati_equation() -> None:
    A, b, _, _, _ = laws._relative_plant(V, C_MECH)
    Q, N, R = laws._cost_matrices(V, C_MECH, COMFORT_WEIGHTS)
    K = lqr_full_state(V, C_MECH, COMFORT_WEIGHTS)
    P = scipy.linalg.solve_continuous_are(A, b, Q, R, s=N)
    residual = A.T @ P + P @ A - (P @ b + N) @ np.linalg.solve(R, (P @ b + N).T) + Q
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(Q))
    assert np.max(np.linalg.eigvals(A - b @ K[None, :]).real) < 0
    # LQR is optimal: any perturbation of the gain costs more.
    base = quadratic_cost(V, C_MECH, COMFORT_WEIGHTS, K)
    rng = np.random.default_rng(0)
    for _ in range(10):
        perturbed = K * (1 + 0.05 * rng.standard_normal(4))
        assert quadratic_cost(V, C_MECH, COMFORT_WEIGHTS, perturbed) > base


@pytest.mark.parametrize("weights", [COMFORT_WEIGHTS, HANDLING_WEIGHTS])
def test_reduced_lqr_is_between_full_state_and_truncation(weights: LqrWeights) -> None:
    d = design_lqr(V, C_MECH, weights)
    assert d.cost_full <= d.cost * (1 + 1e-9)
    assert d.cost <= d.cost_truncated * (1 + 1e-9)
    assert d.cost / d.cost_full < 1.10
    g = d.gains
    assert g[0] == -g[1]  # a spring on the travel, never on the absolute height
    assert LinearLaw(g).row.shape == (4,)


def test_relative_gains_need_no_tyre_deflection() -> None:
    assert relative_to_gains([100.0, 0.0, 10.0, -5.0]) == (-100.0, 100.0, -10.0, 5.0)
    with pytest.raises(LawDesignError, match="tyre deflection"):
        relative_to_gains([1.0, 2.0, 3.0, 4.0])


def test_comfort_and_handling_laws_do_what_they_are_for() -> None:
    design = predict(V, C_MECH, LinearLaw(damping_ns_per_m=V.c1 - C_MECH), PHI0, SPEED)
    comfort = predict(
        V, C_MECH, LinearLaw(design_lqr(V, C_MECH, COMFORT_WEIGHTS).gains), PHI0, SPEED
    )
    handling = predict(
        V, C_MECH, LinearLaw(design_lqr(V, C_MECH, HANDLING_WEIGHTS).gains), PHI0, SPEED
    )
    assert comfort.aw_rms_mps2 < 0.7 * design.aw_rms_mps2
    assert comfort.travel_rms_m < 1.1 * design.travel_rms_m
    assert handling.tyre_load_rms_rel < design.tyre_load_rms_rel
    assert handling.travel_rms_m < 0.7 * design.travel_rms_m
    assert handling.aw_rms_mps2 > comfort.aw_rms_mps2
    # The road gives (π/2)·k2·Φ0·v whatever the linear law (w = 2): the machine absorbs
    # what the mechanical damper does not.
    total = np.pi / 2 * V.k2 * PHI0 * SPEED
    for fig in (design, comfort, handling):
        absorbed = fig.actuator_power_w + C_MECH * fig.damper_velocity_rms_mps**2
        assert absorbed == pytest.approx(total, rel=0.01)


def test_predictions_match_the_integrator() -> None:
    """The model's figures for the comfort LQR against a time-domain run of the car."""
    gains = design_lqr(V, C_MECH, COMFORT_WEIGHTS).gains
    law = ActuatorLaw(gains=gains)
    fig = predict(V, C_MECH, LinearLaw(gains), PHI0, SPEED)
    dt = 1e-3
    n = 60_000
    roads = np.stack(
        [
            RoadRealisation(RoadSpec(PHI0), seed).elevation_uniform(0.0, SPEED * dt, n)
            for seed in range(4)
        ]
    )
    res = simulate(V, roads, dt, C_MECH, law)
    keep = slice(5000, None)
    acc = res.body_acceleration_mps2
    aw = float(np.mean(weighted_rms(acc, 1 / dt, settle_s=5.0)))
    travel = float(np.sqrt(np.mean(res.suspension_travel_m[:, keep] ** 2)))
    tyre = float(np.sqrt(np.mean(res.dynamic_tyre_load_n[:, keep] ** 2)))
    assert aw == pytest.approx(fig.aw_rms_mps2, rel=0.08)
    assert travel == pytest.approx(fig.travel_rms_m, rel=0.15)  # long waves: slow to average
    assert tyre / V.static_tyre_load_n == pytest.approx(fig.tyre_load_rms_rel, rel=0.08)


def test_skyhook_gains() -> None:
    assert skyhook_gains(2500.0) == (0.0, 0.0, -2500.0, -0.0)
    assert skyhook_gains(2500.0, 300.0) == (0.0, 0.0, -2500.0, -300.0)
    sky = predict(V, C_MECH, LinearLaw(skyhook_gains(2500.0), 600.0 - C_MECH), PHI0, SPEED)
    same_damper = predict(V, C_MECH, LinearLaw(damping_ns_per_m=600.0 - C_MECH), PHI0, SPEED)
    assert sky.aw_rms_mps2 < 0.9 * same_damper.aw_rms_mps2
    with pytest.raises(LawDesignError, match="sky damping"):
        skyhook_gains(-1.0)


@pytest.mark.parametrize("objective", ["comfort", "handling"])
def test_optimal_passive_damping_is_a_minimum(objective: str) -> None:
    c = optimal_passive_damping(V, objective, (300.0, 5000.0))

    def figure(c_total: float) -> float:
        f = predict(V, 0.0, LinearLaw(damping_ns_per_m=c_total), PHI0, SPEED)
        return f.aw_rms_mps2 if objective == "comfort" else f.tyre_load_rms_rel

    assert figure(c) < figure(0.85 * c)
    assert figure(c) < figure(1.15 * c)


def test_regen_damping_by_preference() -> None:
    comfort = regen_damping(Preference.COMFORT, V, C_MECH, 5000.0)
    handling = regen_damping(Preference.HANDLING, V, C_MECH, 5000.0)
    assert comfort + C_MECH < V.c1 < handling + C_MECH
    assert 400.0 < comfort + C_MECH < 800.0  # the comfort optimum of the default car
    assert 1800.0 < handling + C_MECH < 2800.0
    assert regen_damping(Preference.BATTERY_SAVING, V, C_MECH, 5000.0) == 5000.0
    assert regen_damping(Preference.BATTERY_SAVING, V, C_MECH, 5000.0, lambda: 1234.0) == 1234.0
    assert regen_damping(Preference.HANDLING, V, C_MECH, 900.0) == 900.0  # machine limit
    assert regen_damping(Preference.COMFORT, V, 2000.0, 5000.0) == 0.0  # damper is too stiff


def test_bad_weights_and_bounds() -> None:
    with pytest.raises(LawDesignError, match="force"):
        LqrWeights(1.0, 1.0, 1.0, 0.0)
    with pytest.raises(LawDesignError, match="tyre_load"):
        LqrWeights(1.0, -1.0, 1.0, 1.0)
    with pytest.raises(LawDesignError, match="objective"):
        optimal_passive_damping(V, "speed", (100.0, 200.0))
    with pytest.raises(LawDesignError, match="bounds"):
        optimal_passive_damping(V, "comfort", (200.0, 100.0))
