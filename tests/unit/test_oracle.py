"""The analytic oracle against the closed form, a Lyapunov solution, adaptive quadrature, the
discrete realisation's own spectrum and time-domain Monte-Carlo runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from quarter_car_node import iso2631, oracle
from quarter_car_node.integrator import simulate
from quarter_car_node.model import Output, frequency_response
from quarter_car_node.oracle import OracleError
from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParams
from road_profile_node.road import RoadRealisation, RoadSpec

V = DEFAULT_VEHICLE
CLASS_C = RoadSpec.from_class("C")
KMH = 1.0 / 3.6


def wide(phi0: float, waviness: float = 2.0) -> RoadSpec:
    """A band wide enough to stand for the unbounded one (to ~1e-7 for these cars)."""
    return RoadSpec(phi0, waviness=waviness, omega_min=1e-4, omega_max=1e4, d_omega=1.0)


vehicles = st.builds(
    VehicleParams,
    m1=st.floats(150.0, 800.0),
    m2=st.floats(20.0, 70.0),
    k1=st.floats(8e3, 6e4),
    k2=st.floats(1e5, 3e5),
    c1=st.floats(300.0, 4000.0),
)


def test_class_c_at_60_kmh_gives_spec_figure():
    p = oracle.expected_damper_power_w(V, CLASS_C, 60 * KMH)
    assert round(p, 1) == 76.3
    closed = oracle.white_noise_mean_power_w(V, CLASS_C.phi0, 60 * KMH)
    assert closed == pytest.approx(76.27, abs=0.01)
    assert abs(p / closed - 1.0) < 0.01  # the 0.01-100 rad/m band: well under 1 %
    assert oracle.expected_damper_power_w(V, wide(CLASS_C.phi0), 60 * KMH) == pytest.approx(
        closed, rel=1e-6
    )


@settings(max_examples=15, deadline=None)
@given(vehicle=vehicles, speed=st.floats(3.0, 40.0))
def test_closed_form_and_lyapunov_for_any_vehicle(vehicle, speed):
    phi0 = 16e-6
    closed = oracle.white_noise_mean_power_w(vehicle, phi0, speed)
    assert oracle.lyapunov_mean_power_w(vehicle, phi0, speed) == pytest.approx(closed, rel=1e-9)
    assert oracle.expected_damper_power_w(vehicle, wide(phi0), speed) == pytest.approx(
        closed, rel=1e-4
    )


@settings(max_examples=10, deadline=None)
@given(vehicle=vehicles, c2=st.floats(0.0, 400.0), speed=st.floats(3.0, 40.0))
def test_every_output_equals_the_lyapunov_covariance(vehicle, c2, speed):
    vehicle = VehicleParams(**{**vehicle.as_dict(), "c2": c2})
    phi0 = 64e-6
    road = wide(phi0)
    cov = oracle.lyapunov_covariance(vehicle, phi0, speed)
    e_vd = np.array([0.0, 0.0, -1.0, 1.0])
    e_travel = np.array([1.0, -1.0, 0.0, 0.0])
    # What the finite band leaves out of the unbounded one: far above wheel hop the tyre
    # deflection is −y0, a tail ∫ Φ dΩ above Ω_max = Φ0/Ω_max (w = 2); far below the body
    # mode the body velocity is the white road velocity, Φ0·v per rad/s below v·Ω_min.
    tail = phi0 / road.omega_max
    below = phi0 * speed**2 * road.omega_min
    expected = {
        Output.DAMPER_VELOCITY: e_vd @ cov @ e_vd,
        Output.SUSPENSION_TRAVEL: e_travel @ cov @ e_travel,
        Output.TYRE_DEFLECTION: cov[1, 1] - tail,
        Output.BODY_VELOCITY: cov[2, 2] - below,
    }
    if c2 == 0.0:  # with tyre damping the road velocity feeds these through (white)
        a_row = np.array([-vehicle.k1, vehicle.k1, -vehicle.c1, vehicle.c1]) / vehicle.m1
        expected[Output.BODY_ACCELERATION] = a_row @ cov @ a_row
        expected[Output.DYNAMIC_TYRE_LOAD] = vehicle.k2**2 * (cov[1, 1] - tail)
    for output, value in expected.items():
        got = oracle.output_variance(vehicle, output, road, speed)
        assert got == pytest.approx(value, rel=1e-4), output


def test_quadrature_equals_adaptive_quad_for_any_waviness_and_light_damping():
    car = VehicleParams(c1=150.0)  # ζ ≈ 0.03: sharp resonances
    road = RoadSpec(30e-6, waviness=2.6, omega_min=0.05, omega_max=40.0)
    v = 22.0
    got = oracle.output_variance(car, Output.DAMPER_VELOCITY, road, v)

    def f(ln_w: float) -> float:
        w = math.exp(ln_w)
        h = frequency_response(car, Output.DAMPER_VELOCITY, np.array([w]))[0]
        return float(abs(h) ** 2 * road.psd(w / v) / v * w)

    lo, hi = math.log(road.omega_min * v), math.log(road.omega_max * v)
    points = [math.log(7.35), math.log(70.3)]
    ref, _err = scipy.integrate.quad(
        f, lo, hi, points=points, limit=1000, epsrel=1e-11, epsabs=0.0
    )
    # quad's error is within its requested 1e-11; the oracle's fixed Gauss-Legendre rule
    # (16 points on panels refined at the modes) is a discretisation error of the same
    # integral, independent of the CPU; rounding adds ~1e-14. 1e-8 bounds the rule's error.
    assert got == pytest.approx(ref, rel=1e-8)


def test_the_oracle_equals_the_realisations_own_line_spectrum():
    # E[P] of one realisation: Σ c·|jω_i·H_rel|²·A_i²/2 over its sinusoids; the oracle's
    # integral must equal it to the cell rule's discretisation error.
    v = 50 * KMH
    spec = RoadSpec.from_class("B")
    omega_t = spec.wavenumbers() * v
    h = frequency_response(V, Output.DAMPER_VELOCITY, omega_t)
    discrete = V.c1 * float(np.sum(np.abs(h) ** 2 * spec.amplitudes() ** 2 / 2.0))
    assert oracle.expected_damper_power_w(V, spec, v) == pytest.approx(discrete, rel=1e-4)


def test_ride_statistics_fields():
    stats = oracle.ride_statistics(V, CLASS_C, 60 * KMH)
    assert stats.rms_power_w == pytest.approx(math.sqrt(3) * stats.mean_power_w, rel=1e-12)
    assert stats.mean_power_w == pytest.approx(V.c1 * stats.rms_damper_velocity_mps**2)
    assert stats.relative_tyre_load == pytest.approx(
        stats.rms_dynamic_tyre_load_n / V.static_tyre_load_n
    )
    # W_k ≤ 1.06 everywhere and well below 1 at the body mode: weighted < raw.
    assert 0.5 * stats.rms_body_acceleration_mps2 < stats.rms_weighted_body_acceleration_mps2
    assert stats.rms_weighted_body_acceleration_mps2 < stats.rms_body_acceleration_mps2
    # Everything scales with sqrt(Φ0) (power with Φ0) and power with v for w = 2.
    rougher = oracle.ride_statistics(V, RoadSpec.from_class("D"), 60 * KMH)
    assert rougher.mean_power_w == pytest.approx(4 * stats.mean_power_w, rel=1e-12)
    assert rougher.rms_travel_m == pytest.approx(2 * stats.rms_travel_m, rel=1e-12)
    faster = oracle.expected_damper_power_w(V, CLASS_C, 120 * KMH)
    assert faster == pytest.approx(2 * stats.mean_power_w, rel=2e-3)


def test_output_psd_integrates_to_the_variance():
    v = 15.0
    omega = np.logspace(np.log10(CLASS_C.omega_min * v), np.log10(CLASS_C.omega_max * v), 20001)
    psd = oracle.output_psd(V, Output.SUSPENSION_TRAVEL, CLASS_C, v, omega)
    var = scipy.integrate.trapezoid(psd, omega)
    assert var == pytest.approx(
        oracle.output_variance(V, Output.SUSPENSION_TRAVEL, CLASS_C, v), rel=1e-4
    )


def test_spectrum_of_the_power_integrates_to_its_variance():
    # P = c·v_d² with v_d Gaussian: Var(P) = 2·E[P]², and the spectrum holds it.
    for kmh in (10.0, 120.0):
        f, g = oracle.damper_power_psd(V, CLASS_C, kmh * KMH, df_hz=0.02)
        mean = oracle.expected_damper_power_w(V, CLASS_C, kmh * KMH)
        assert scipy.integrate.trapezoid(g, f) == pytest.approx(2 * mean**2, rel=1e-3)
        top = kmh * KMH * CLASS_C.omega_max / (2 * np.pi)
        assert f[-1] == pytest.approx(2 * top, abs=0.05) and np.all(g >= 0.0)
    with pytest.raises(OracleError, match="df_hz"):
        oracle.damper_power_psd(V, CLASS_C, 10.0, df_hz=0.0)


def _ci(x: np.ndarray, confidence: float) -> tuple[float, float]:
    """Mean and half-width of the Student-t interval of the mean of independent runs."""
    t = scipy.stats.t.ppf(0.5 + confidence / 2, x.size - 1)
    return float(np.mean(x)), float(t * np.std(x, ddof=1) / math.sqrt(x.size))


def test_monte_carlo_runs_land_inside_their_95_percent_interval():
    """Time-domain simulation of independent roads against the oracle.

    8 roads of 600 m (within one 2π/ΔΩ = 628 m period, so each is free of repetition) at
    60 km/h after a 50 m lead-in, sampled at 100 /m (dt = 0.6 ms). The mean power is held to
    its 95 % interval; the four other statistics to 99 % each (a family of five at ≈ 95 %).
    """
    v = 60 * KMH
    samples_per_m = 100.0
    lead_m, length_m, reps = 50.0, 600.0, 8
    n_lead, n = int(lead_m * samples_per_m), int((lead_m + length_m) * samples_per_m)
    roads = np.stack(
        [
            RoadRealisation(CLASS_C, seed=100 + r).elevation_uniform(0.0, 0.01, n)
            for r in range(reps)
        ]
    )
    dt = 1.0 / (samples_per_m * v)
    result = simulate(V, roads, dt)
    power = result.damper_power_w[:, n_lead:]
    stats = oracle.ride_statistics(V, CLASS_C, v)

    mean, half = _ci(power.mean(axis=1), 0.95)
    assert abs(mean - stats.mean_power_w) < half, (mean, half, stats.mean_power_w)
    assert half < 0.08 * stats.mean_power_w  # and the test has power to see an error

    aw = iso2631.weight_signal(result.body_acceleration_mps2, 1.0 / dt)[:, n_lead:]
    checks = {
        "rms_power_w": np.sqrt(np.mean(power**2, axis=1)),
        "rms_travel_m": np.std(result.suspension_travel_m[:, n_lead:], axis=1),
        "rms_dynamic_tyre_load_n": np.sqrt(
            np.mean(result.dynamic_tyre_load_n[:, n_lead:] ** 2, axis=1)
        ),
        "rms_weighted_body_acceleration_mps2": np.sqrt(np.mean(aw**2, axis=1)),
    }
    for name, per_run in checks.items():
        mean, half = _ci(per_run, 0.99)
        assert abs(mean - getattr(stats, name)) < half, (name, mean, half, getattr(stats, name))


def test_a_wrong_damping_is_caught_by_the_monte_carlo_interval():
    # The same runs against the oracle of a car with 15 % less damping: the interval must
    # exclude it, or the Monte-Carlo test above could not fail.
    v = 60 * KMH
    n = 40000
    roads = np.stack(
        [RoadRealisation(CLASS_C, seed=200 + r).elevation_uniform(0.0, 0.01, n) for r in range(6)]
    )
    result = simulate(V, roads, 1.0 / (100.0 * v))
    mean, half = _ci(result.suspension_travel_m[:, 3000:].std(axis=1), 0.95)
    wrong = math.sqrt(
        oracle.output_variance(
            V, Output.SUSPENSION_TRAVEL, CLASS_C, v, damping_ns_per_m=0.85 * V.c1
        )
    )
    assert abs(mean - wrong) > half


def test_bad_arguments_are_rejected():
    for bad in (0.0, -3.0, math.nan, math.inf):
        with pytest.raises(OracleError, match=f"speed_mps.*{bad!r}"):
            oracle.expected_damper_power_w(V, CLASS_C, bad)
    with pytest.raises(OracleError, match="c2 = 0 only"):
        oracle.white_noise_mean_power_w(VehicleParams(c2=10.0), 1e-6, 10.0)
    with pytest.raises(OracleError, match="phi0"):
        oracle.lyapunov_covariance(V, -1e-6, 10.0)
