"""The exact FOH integrator: against a tight ODE solve, block invariance, the regimes of a
nonlinear law, the vectorised simulator and the outputs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.integrate
from hypothesis import given, settings
from hypothesis import strategies as st

from quarter_car_node.integrator import IntegratorError, QuarterCar, discretise, simulate
from quarter_car_node.model import state_space
from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParameterError, VehicleParams
from regen_graph.wire import ActuatorLaw

V = DEFAULT_VEHICLE


def sine_road(n: int, dt: float, seed: int = 0, rms: float = 0.01) -> np.ndarray:
    """Road samples at t = dt, ..., n·dt: a direct sum of sinusoids, zero at t = 0."""
    rng = np.random.default_rng(seed)
    omega = rng.uniform(1.0, 400.0, 40)
    phase = rng.uniform(0, 2 * np.pi, 40)
    amp = rms * np.sqrt(2.0 / 40) * (10.0 / omega)
    t = dt * np.arange(1, n + 1)
    z = (amp[:, None] * np.sin(omega[:, None] * t[None, :] - phase[:, None])).sum(0)
    return z + (amp * np.sin(phase)).sum()


def reference(vehicle, road, dt, c_mech, law, max_step=None, x0=None):
    """solve_ivp (DOP853, tight) of the continuous system under the interpolated road."""
    ss = state_space(vehicle, c_mech)
    t_samples = dt * np.arange(0, road.size + 1)
    y_samples = np.concatenate([[0.0], road])
    slopes = np.diff(y_samples) / dt

    def rhs(t, x):
        k = min(int(t / dt), road.size - 1)
        y0 = y_samples[k] + slopes[k] * (t - t_samples[k])
        f = float(law.force(x))
        return ss.A @ x + ss.B @ np.array([y0, slopes[k], f])

    sol = scipy.integrate.solve_ivp(
        rhs,
        (0.0, t_samples[-1]),
        np.zeros(4) if x0 is None else x0,
        method="DOP853",
        t_eval=t_samples[1:],
        rtol=1e-11,
        atol=1e-13,
        max_step=max_step or dt / 2,
    )
    return sol.y.T


def reference_per_step(vehicle, road, dt, c_mech, law):
    """The linear system solved interval by interval (no kink inside a solver step)."""
    ss = state_space(vehicle, c_mech)
    a_cl = ss.A + np.outer(ss.B[:, 2], law.force(np.eye(4)))
    y = np.concatenate([[0.0], road])
    x = np.zeros(4)
    out = []
    for k in range(road.size):
        slope = (y[k + 1] - y[k]) / dt

        def rhs(t, x, k=k, slope=slope):
            return a_cl @ x + ss.B[:, 0] * (y[k] + slope * t) + ss.B[:, 1] * slope

        sol = scipy.integrate.solve_ivp(rhs, (0.0, dt), x, method="DOP853", rtol=1e-13, atol=1e-16)
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def test_linear_steps_are_exact():
    dt = 2e-3
    road = sine_road(200, dt)
    for law, c in ((ActuatorLaw.open_circuit(), None), (ActuatorLaw(gains=(0, 0, -2500, 0)), 0.0)):
        car = QuarterCar(V, dt, c)
        got = car.step_block(road, law).states
        ref = reference_per_step(V, road, dt, car.mechanical_damping_ns_per_m, law)
        scale = np.max(np.abs(ref), axis=0)
        # DOP853 keeps each interval's error within rtol = 1e-13 of the state, 200 intervals
        # add at most 2e-11 of the scale; its steps (and so its rounding) may differ from
        # CPU to CPU, the bound does not. 1e-10 is five times that.
        assert np.max(np.abs(got - ref) / scale) < 1e-10


@settings(max_examples=20, deadline=None)
@given(
    m1=st.floats(150.0, 600.0),
    m2=st.floats(20.0, 60.0),
    c1=st.floats(300.0, 4000.0),
    c2=st.floats(0.0, 300.0),
    dt=st.sampled_from([1e-4, 5e-4, 1e-3, 4e-3]),
    seed=st.integers(0, 1000),
    cuts=st.lists(st.integers(0, 400), max_size=4),
)
def test_passive_damper_equals_ideal_electric_damper(m1, m2, c1, c2, dt, seed, cuts):
    """c_mech = c1 with the machine open == c_mech = 0 with the machine as a c1 damper."""
    vehicle = VehicleParams(m1=m1, m2=m2, c1=c1, c2=c2)
    road = sine_road(400, dt, seed)
    passive = QuarterCar(vehicle, dt).step_block(road, ActuatorLaw.open_circuit())
    machine = QuarterCar(vehicle, dt, mechanical_damping_ns_per_m=0.0)
    blocks = np.split(road, sorted(set(cuts)))
    parts = [machine.step_block(b, ActuatorLaw.ideal_damper(c1)) for b in blocks]
    states = np.concatenate([p.states for p in parts])
    scale = np.max(np.abs(passive.states), axis=0)
    assert np.max(np.abs(states - passive.states) / scale) < 1e-9
    power = np.concatenate([p.damper_power_w for p in parts])
    np.testing.assert_allclose(power, passive.damper_power_w, rtol=1e-7, atol=1e-9 * power.max())
    np.testing.assert_allclose(
        np.concatenate([p.actuator_power_w for p in parts]),
        passive.damper_power_w,
        rtol=1e-7,
        atol=1e-9 * power.max(),
    )
    assert np.all(passive.actuator_power_w == 0.0)


def test_blocks_continue_exactly():
    dt = 1e-3
    road = sine_road(1000, dt, 5)
    law = ActuatorLaw(
        gains=(0.0, 0.0, -800.0, 0.0),
        damping_ns_per_m=600.0,
        dead_band_mps=0.02,
        force_limit_n=400.0,
    )
    whole = QuarterCar(V, dt, 200.0).step_block(road, law)
    car = QuarterCar(V, dt, 200.0)
    parts = [car.step_block(b, law) for b in np.array_split(road, 7)]
    np.testing.assert_array_equal(np.concatenate([p.states for p in parts]), whole.states)
    np.testing.assert_allclose(np.concatenate([p.time_s for p in parts]), whole.time_s)
    assert whole.time_s[0] == pytest.approx(dt) and car.time_s == pytest.approx(1000 * dt)
    assert car.steps == 1000 and car.road_y0_m == road[-1]


def test_first_order_switching_error_of_a_nonlinear_law():
    # Dead band and saturation are both crossed many times: the regime is decided at the
    # start of each step. One piecewise-linear road (knots 4 ms apart), integrated at
    # 4, 2, 1 and 0.5 ms: the error against a tight ODE solve falls at least linearly.
    law = ActuatorLaw(damping_ns_per_m=2500.0, dead_band_mps=0.05, force_limit_n=250.0)
    coarse = 4e-3
    t_knots = coarse * np.arange(0, 151)
    knots = 0.02 * np.sin(2 * np.pi * 3.0 * t_knots) + 0.005 * np.sin(2 * np.pi * 13.0 * t_knots)
    knots -= knots[0]
    ref = reference(V, knots[1:], coarse, 0.0, law, max_step=2e-4)
    errors = []
    for sub in (1, 2, 4, 8):
        dt = coarse / sub
        t = dt * np.arange(1, 150 * sub + 1)
        got = QuarterCar(V, dt, 0.0).step_block(np.interp(t, t_knots, knots), law)
        vd = got.damper_velocity_mps
        assert np.any(np.abs(vd) < law.dead_band_mps) and np.any(np.abs(vd) > 0.1)
        assert np.any(np.abs(got.actuator_force_n) == law.force_limit_n)
        at_knots = got.states[sub - 1 :: sub]
        errors.append(float(np.max(np.abs(at_knots[:, 2:] - ref[:, 2:]))))
    ratios = [a / b for a, b in itertools.pairwise(errors)]
    assert min(ratios) > 2.0, (errors, ratios)  # first order at least (measured ≈ 3)
    assert errors[-1] < 2e-3 * float(np.max(np.abs(ref[:, 2:])))


def test_nonlinear_path_equals_linear_path_when_no_regime_is_left():
    dt = 1e-3
    road = sine_road(500, dt, 9, rms=0.001)
    linear = ActuatorLaw(gains=(0.0, 0.0, -300.0, 0.0), damping_ns_per_m=1000.0)
    capped = ActuatorLaw(gains=linear.gains, damping_ns_per_m=1000.0, force_limit_n=1e9)
    a = QuarterCar(V, dt, 100.0).step_block(road, linear)
    b = QuarterCar(V, dt, 100.0).step_block(road, capped)
    np.testing.assert_allclose(b.states, a.states, rtol=0, atol=1e-15)


def test_outputs_are_consistent():
    dt = 5e-4
    car = VehicleParams(c2=150.0)
    law = ActuatorLaw(damping_ns_per_m=400.0, dead_band_mps=0.01)
    road = sine_road(4000, dt, 2)
    r = QuarterCar(car, dt, 500.0).step_block(road, law)
    # Accelerations are the derivatives of the velocities.
    acc_fd = np.gradient(r.body_velocity_mps, dt)[5:-5]
    assert np.max(np.abs(acc_fd - r.body_acceleration_mps2[5:-5])) < 0.02 * np.max(
        np.abs(r.body_acceleration_mps2)
    )
    np.testing.assert_allclose(r.suspension_travel_m, r.body_position_m - r.wheel_position_m)
    np.testing.assert_allclose(r.tyre_deflection_m, r.wheel_position_m - road)
    np.testing.assert_allclose(
        r.dynamic_tyre_load_n,
        car.k2 * r.tyre_deflection_m + car.c2 * (r.wheel_velocity_mps - r.road_rate_mps),
    )
    np.testing.assert_allclose(r.mechanical_damper_force_n, 500.0 * r.damper_velocity_mps)
    np.testing.assert_allclose(r.actuator_force_n, law.force(r.states))
    assert np.all(r.actuator_power_w >= 0.0)  # a pure damper only absorbs
    total_force = r.mechanical_damper_force_n + r.actuator_force_n
    np.testing.assert_allclose(r.damper_power_w, total_force * r.damper_velocity_mps)
    # Newton on the wheel: m2·ÿ2 = k1·travel + c·(ẏ1 − ẏ2) − load − F.
    m2_acc = (
        car.k1 * r.suspension_travel_m
        - r.mechanical_damper_force_n
        - r.dynamic_tyre_load_n
        - r.actuator_force_n
    )
    np.testing.assert_allclose(car.m2 * r.wheel_acceleration_mps2, m2_acc, atol=1e-9 * 1e4)
    channels = ("body_position_m", "damper_power_w", "speed_mps")
    with pytest.raises(IntegratorError, match="'speed_mps'"):
        r.as_array(channels)
    packed = r.as_array(channels[:2])
    assert packed.shape == (4000, 2)
    np.testing.assert_array_equal(packed[:, 1], r.damper_power_w)


def test_simulate_equals_step_block_and_both_methods_agree():
    dt = 1e-3
    roads = np.stack([np.concatenate([[0.0], sine_road(2000, dt, s)]) for s in range(3)])
    law = ActuatorLaw(gains=(0.0, 0.0, -1000.0, 0.0), damping_ns_per_m=300.0)
    modal = simulate(
        V,
        roads,
        dt,
        mechanical_damping_ns_per_m=800.0,
        law=law,
        initial_state=np.zeros(4),
        method="modal",
    )
    recursion = simulate(V, roads, dt, 800.0, law, np.zeros(4), method="recursion")
    assert modal.states.shape == (3, 2001, 4) and modal.damper_power_w.shape == (3, 2001)
    scale = np.max(np.abs(recursion.states))
    assert np.max(np.abs(modal.states - recursion.states)) < 1e-10 * scale
    for i in range(3):
        block = QuarterCar(V, dt, 800.0).step_block(roads[i, 1:], law)
        assert np.max(np.abs(modal.states[i, 1:] - block.states)) < 1e-10 * scale
        np.testing.assert_allclose(
            modal.actuator_force_n[i, 1:],
            block.actuator_force_n,
            rtol=1e-7,
            atol=1e-8 * np.max(np.abs(block.actuator_force_n)),
        )
    single = simulate(V, roads[1], dt, 800.0, law, np.zeros(4))
    np.testing.assert_allclose(single.states, modal.states[1], rtol=0, atol=1e-12 * scale)


def test_simulate_starts_at_rest_on_the_road():
    road = np.full(100, 0.05)
    r = simulate(V, road, 1e-3)
    np.testing.assert_allclose(r.states[:, :2], 0.05, atol=1e-15)
    np.testing.assert_allclose(r.states[:, 2:], 0.0, atol=1e-12)
    np.testing.assert_allclose(r.time_s[:2], [0.0, 1e-3])


def test_a_long_step_is_still_exact():
    # The discretisation is exact for any dt: a ramp road held far longer than the modes.
    dt = 0.5
    road = np.array([0.1, 0.1, 0.1])
    car = QuarterCar(V, dt)
    r = car.step_block(road, ActuatorLaw.open_circuit())
    ref = reference(V, road, dt, V.c1, ActuatorLaw.open_circuit(), max_step=1e-3)
    # DOP853 at rtol 1e-11, atol 1e-13 over 1000 steps of 1 ms: at most ~1e-10 of the
    # 0.1 m states whatever steps it takes on a given CPU; 1e-9 m is ten times that.
    np.testing.assert_allclose(r.states, ref, atol=1e-9)


def test_discretisation_is_cached_and_validates():
    a = discretise(V, V.c1, 1e-3)
    assert discretise(V, V.c1, 1e-3) is a
    np.testing.assert_allclose(a.phi[:2, 2:], np.eye(2) * 1e-3, atol=2e-5)
    for bad in (0.0, -1e-3, math.inf, math.nan):
        with pytest.raises(IntegratorError, match="dt_s"):
            QuarterCar(V, bad)
    with pytest.raises(VehicleParameterError, match="mechanical_damping"):
        QuarterCar(V, 1e-3, -5.0)


def test_bad_inputs_are_rejected():
    car = QuarterCar(V, 1e-3)
    with pytest.raises(IntegratorError, match="1-D"):
        car.step_block(np.zeros((2, 3)), ActuatorLaw())
    with pytest.raises(IntegratorError, match="finite"):
        car.step_block(np.array([0.0, np.inf]), ActuatorLaw())
    with pytest.raises(IntegratorError, match="state"):
        car.reset([0.0, 1.0])
    with pytest.raises(IntegratorError, match=r"linear laws only.*dead_band_mps=0\.01"):
        simulate(V, np.zeros(10), 1e-3, law=ActuatorLaw(dead_band_mps=0.01))
    with pytest.raises(IntegratorError, match="'rk4'"):
        simulate(V, np.zeros(10), 1e-3, method="rk4")
    with pytest.raises(IntegratorError, match=r"\(N,\) or \(R, N\)"):
        simulate(V, np.zeros((2, 2, 2)), 1e-3)
    empty = car.step_block(np.zeros(0), ActuatorLaw())
    assert len(empty) == 0 and car.steps == 0


def test_reset_restores_a_state():
    car = QuarterCar(V, 1e-3)
    car.step_block(sine_road(50, 1e-3), ActuatorLaw())
    x = car.state
    other = QuarterCar(V, 1e-3)
    other.reset(x, car.road_y0_m)
    road = sine_road(100, 1e-3, 4)
    np.testing.assert_array_equal(
        other.step_block(road, ActuatorLaw()).states, car.step_block(road, ActuatorLaw()).states
    )
