"""Quarter-car model: modes, transfer functions, frequency responses, output matrices."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from quarter_car_node import model
from quarter_car_node.model import ModelError, Output
from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParameterError, VehicleParams

V = DEFAULT_VEHICLE

vehicles = st.builds(
    VehicleParams,
    m1=st.floats(100.0, 1000.0),
    m2=st.floats(15.0, 80.0),
    k1=st.floats(5e3, 8e4),
    k2=st.floats(8e4, 4e5),
    c1=st.floats(200.0, 5000.0),
    c2=st.floats(0.0, 500.0),
)


def test_default_vehicle_modes_match_spec():
    m = model.modes(V)
    # docs/model.md §2.5: about 1.17 Hz (body) and 11.2 Hz (wheel hop); these are |λ|/2π.
    assert m.body.natural_frequency_hz == pytest.approx(1.17, abs=0.005)
    assert m.wheel.natural_frequency_hz == pytest.approx(11.19, abs=0.01)
    # The damped frequencies Im(λ)/2π are lower by sqrt(1 − ζ²).
    assert m.body.damped_frequency_hz == pytest.approx(1.136, abs=0.001)
    assert m.wheel.damped_frequency_hz == pytest.approx(10.83, abs=0.01)
    for mode in (m.body, m.wheel):
        assert mode.damped_frequency_hz == pytest.approx(
            mode.natural_frequency_hz * math.sqrt(1 - mode.damping_ratio**2), rel=1e-12
        )
    assert 0.2 < m.body.damping_ratio < 0.25
    assert 0.24 < m.wheel.damping_ratio < 0.27


def test_modes_of_an_overdamped_and_an_undamped_car():
    # A damper so stiff that it locks body and wheel: one mode is the locked masses on the
    # tyre, sqrt(k2/(m1 + m2)), the other is a pair of real eigenvalues (overdamped).
    stiff = model.modes(V.with_damping(1e6))
    locked = math.sqrt(V.k2 / (V.m1 + V.m2)) / (2 * math.pi)
    over = [m for m in (stiff.body, stiff.wheel) if m.damped_frequency_hz == 0.0]
    osc = [m for m in (stiff.body, stiff.wheel) if m.damped_frequency_hz > 0.0]
    assert len(over) == 1 and len(osc) == 1
    assert over[0].damping_ratio > 1.0
    assert all(z.imag == 0.0 and z.real < 0.0 for z in over[0].eigenvalues)
    assert osc[0].natural_frequency_hz == pytest.approx(locked, rel=1e-3)
    free = model.modes(V.with_damping(0.0))
    assert free.body.damping_ratio == pytest.approx(0.0, abs=1e-9)
    # Undamped: ω² are the roots of m1·m2·ω⁴ − (k1(m1+m2) + k2·m1)·ω² + k1·k2 = 0.
    roots = np.sort(
        np.sqrt(np.roots([V.m1 * V.m2, -(V.k1 * (V.m1 + V.m2) + V.k2 * V.m1), V.k1 * V.k2]))
    ) / (2 * math.pi)
    assert free.body.natural_frequency_hz == pytest.approx(roots[0], rel=1e-9)
    assert free.wheel.natural_frequency_hz == pytest.approx(roots[1], rel=1e-9)


def test_transfer_functions_equal_spec_polynomials_for_c2_zero():
    tf = model.road_transfer_functions(V)
    m1, m2, k1, k2, c1 = V.m1, V.m2, V.k1, V.k2, V.c1
    den = [m1 * m2, c1 * (m1 + m2), k1 * (m1 + m2) + k2 * m1, c1 * k2, k1 * k2]
    for key in ("body", "wheel", "travel"):
        np.testing.assert_allclose(tf[key].den, den, rtol=1e-12)
    np.testing.assert_allclose(tf["body"].num, [c1 * k2, k1 * k2], rtol=1e-12)
    np.testing.assert_allclose(tf["wheel"].num, [m1 * k2, c1 * k2, k1 * k2], rtol=1e-12)
    np.testing.assert_allclose(tf["travel"].num, [-m1 * k2, 0.0, 0.0], rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(vehicle=vehicles)
def test_transfer_functions_equal_state_space_response(vehicle):
    omega = np.logspace(-1, 3.5, 60)
    tf = model.road_transfer_functions(vehicle)
    pairs = {
        "body": Output.BODY_POSITION,
        "wheel": Output.WHEEL_POSITION,
        "travel": Output.SUSPENSION_TRAVEL,
    }
    for key, out in pairs.items():
        expected = tf[key](1j * omega)
        got = model.frequency_response(vehicle, out, omega)
        np.testing.assert_allclose(got, expected, rtol=1e-8)
    # The same from scipy's ss2tf on the road inputs (y0 and ẏ0 = s·y0).
    ss = model.state_space(vehicle)
    num0, den = scipy.signal.ss2tf(ss.A, ss.B, np.eye(4), np.zeros((4, 3)), input=0)
    num1, _ = scipy.signal.ss2tf(ss.A, ss.B, np.eye(4), np.zeros((4, 3)), input=1)
    s = 1j * omega
    body = (np.polyval(num0[0], s) + s * np.polyval(num1[0], s)) / np.polyval(den, s)
    # (ss2tf leaves rounding noise in the high-order numerator terms: a looser check.)
    np.testing.assert_allclose(body, tf["body"](s), rtol=1e-5)


def test_output_responses_are_consistent():
    omega = np.logspace(-1, 3, 50)
    s = 1j * omega
    fr = {o: model.frequency_response(V, o, omega) for o in Output}
    np.testing.assert_allclose(fr[Output.BODY_VELOCITY], s * fr[Output.BODY_POSITION], rtol=1e-9)
    np.testing.assert_allclose(
        fr[Output.BODY_ACCELERATION], s * s * fr[Output.BODY_POSITION], rtol=1e-8
    )
    np.testing.assert_allclose(
        fr[Output.WHEEL_ACCELERATION], s * s * fr[Output.WHEEL_POSITION], rtol=1e-8
    )
    np.testing.assert_allclose(
        fr[Output.DAMPER_VELOCITY], -s * fr[Output.SUSPENSION_TRAVEL], rtol=1e-9
    )
    np.testing.assert_allclose(
        fr[Output.TYRE_DEFLECTION], fr[Output.WHEEL_POSITION] - 1.0, rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(
        fr[Output.DYNAMIC_TYRE_LOAD], V.k2 * fr[Output.TYRE_DEFLECTION], rtol=1e-9
    )


def test_dynamic_tyre_load_includes_tyre_damping():
    car = VehicleParams(c2=300.0)
    omega = np.array([5.0, 50.0, 500.0])
    defl = model.frequency_response(car, Output.TYRE_DEFLECTION, omega)
    load = model.frequency_response(car, Output.DYNAMIC_TYRE_LOAD, omega)
    np.testing.assert_allclose(load, (car.k2 + 1j * omega * car.c2) * defl, rtol=1e-9)


def test_limits_of_the_road_responses():
    lo = model.frequency_response(V, Output.BODY_POSITION, np.array([1e-3]))[0]
    assert abs(lo - 1.0) < 1e-5
    travel_lo = model.frequency_response(V, Output.SUSPENSION_TRAVEL, np.array([1e-3]))[0]
    assert abs(travel_lo) < 1e-6
    # Far above wheel hop the wheel stays still and the travel is −y0 · k2/(m2·ω²) → 0,
    # the tyre deflection → −1.
    hi = model.frequency_response(V, Output.TYRE_DEFLECTION, np.array([1e5]))[0]
    assert abs(hi + 1.0) < 1e-3


def test_force_input_static_compliance():
    # A static force F up on the body and down on the wheel: y2 = 0, y1 − y2 = F/k1.
    travel = model.frequency_response(V, Output.SUSPENSION_TRAVEL, np.array([1e-4]), "force")
    wheel = model.frequency_response(V, Output.WHEEL_POSITION, np.array([1e-4]), "force")
    assert travel[0].real == pytest.approx(1.0 / V.k1, rel=1e-6)
    assert abs(wheel[0]) < 1e-10


def test_mechanical_damping_override_changes_the_model():
    ss0 = model.state_space(V, 0.0)
    ss1 = model.state_space(V)
    assert ss0.damping_ns_per_m == 0.0 and ss1.damping_ns_per_m == V.c1
    assert ss0.A[2, 2] == 0.0 and ss1.A[2, 2] == pytest.approx(-V.c1 / V.m1)
    with pytest.raises(VehicleParameterError, match="-1"):
        model.state_space(V, -1.0)


def test_bode_data():
    data = model.bode(V, np.array([0.1, 1.17, 11.2, 100.0]))
    assert set(data) == {"body", "wheel", "travel"}
    body = data["body"]
    assert body.magnitude[0] == pytest.approx(1.0, abs=0.01)
    assert body.magnitude[1] > 2.0  # body resonance
    assert data["wheel"].magnitude[2] > 1.0  # wheel hop
    assert body.magnitude_db[0] == pytest.approx(20 * np.log10(body.magnitude[0]))
    assert body.phase_deg[-1] < -90.0
    default = model.bode(V)
    assert default["travel"].f_hz.size == 400
    with pytest.raises(ModelError, match="positive"):
        model.bode(V, np.array([0.0, 1.0]))


def test_unknown_output_and_source_are_rejected():
    with pytest.raises(ModelError, match=r"'speed'.*allowed are body_position"):
        model.output_matrices(V, "speed")
    with pytest.raises(ModelError, match=r"'wind'.*road, force"):
        model.frequency_response(V, Output.BODY_POSITION, np.array([1.0]), "wind")
    with pytest.raises(ModelError, match="finite"):
        model.frequency_response(V, Output.BODY_POSITION, np.array([np.nan]))
