"""Roughness estimation: accuracy per class and speed, tracking of a class change, law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harvest_controller.plant import TOTAL_FORCE, ClosedLoop, LinearLaw, PlantError
from harvest_controller.roughness import (
    RoughnessError,
    RoughnessEstimate,
    RoughnessEstimator,
    RoughnessParams,
    class_index_of,
)
from quarter_car_node.integrator import QuarterCar
from quarter_car_node.model import Output, frequency_response
from quarter_car_node.vehicle import DEFAULT_VEHICLE
from regen_graph.wire import ActuatorLaw
from road_profile_node.drive import RoadBlockSource, RoughnessSchedule, SpeedProfile
from road_profile_node.iso8608 import CLASS_LETTERS, phi0_for_class
from road_profile_node.road import RoadSpec

DT = 1e-3
N = 20
C_MECH = 400.0

# Laws of the three modes, with the machine's dead band and saturation (nonlinear).
LAWS = {
    "passive": ActuatorLaw.open_circuit(),
    "regen": ActuatorLaw(damping_ns_per_m=1000.0, dead_band_mps=0.02, force_limit_n=2000.0),
    "active": ActuatorLaw(gains=(2590.0, -2590.0, -2679.0, 97.0), force_limit_n=1500.0),
}


def drive(
    phi0: float,
    speed_kmh: float,
    duration_s: float,
    law: ActuatorLaw,
    seed: int = 3,
    schedule: RoughnessSchedule | None = None,
) -> list[tuple[float, RoughnessEstimate]]:
    """Run the car block by block and feed its accelerometers to the estimator."""
    v = speed_kmh / 3.6
    source = RoadBlockSource(
        RoadSpec(phi0), seed, DT, N, SpeedProfile.constant(v), schedule=schedule
    )
    car = QuarterCar(DEFAULT_VEHICLE, DT, C_MECH)
    est = RoughnessEstimator(DEFAULT_VEHICLE, C_MECH, DT)
    linear = LinearLaw.of(law)
    out = []
    for k in range(round(duration_s / (N * DT))):
        r = car.step_block(source.block(k)[:, 0], law)
        e = est.update(r.body_acceleration_mps2, r.wheel_acceleration_mps2, v, linear)
        out.append((float(r.time_s[-1]), e))
    return out


CASES = [
    (letter, kmh, list(LAWS)[(i + j) % 3])
    for i, letter in enumerate("ABCDE")
    for j, kmh in enumerate((30, 60, 100))
]


@pytest.mark.parametrize(("letter", "kmh", "law"), CASES)
def test_within_one_class_after_10_s(letter: str, kmh: float, law: str) -> None:
    phi0 = phi0_for_class(letter)
    history = drive(phi0, kmh, 10.0, LAWS[law], seed=11 + CLASS_LETTERS.index(letter))
    t, est = history[-1]
    assert t == pytest.approx(10.0)
    assert est.valid
    assert est.class_letter == letter  # within a factor 2 of the class mean
    # Much better than that: the 5 s window's scatter is about 5 %.
    assert abs(math.log(est.phi0_m3_per_rad / phi0)) < math.log(1.25)


def test_follows_b_to_d_and_back_within_the_window() -> None:
    v_kmh = 60.0
    v = v_kmh / 3.6
    change_s = (20.0, 40.0)
    schedule = RoughnessSchedule(
        (0.0, change_s[0] * v, change_s[1] * v),
        (phi0_for_class("B"), phi0_for_class("D"), phi0_for_class("B")),
    )
    window = RoughnessParams().window_s
    history = drive(phi0_for_class("B"), v_kmh, 60.0, LAWS["regen"], schedule=schedule)

    def letter_at(t_s: float) -> str:
        return next(e for t, e in history if t >= t_s - 1e-9).class_letter

    # Half the transition (2.5 m) plus the window after each change: the new class.
    lag = window + 2.5 / v + N * DT
    assert letter_at(change_s[0] - 0.5) == "B"
    assert letter_at(change_s[0] + lag) == "D"
    assert letter_at(change_s[1] - 0.5) == "D"
    assert letter_at(change_s[1] + lag) == "B"
    # Moves monotonically-ish through C in between, never beyond the two classes.
    during = {e.class_letter for t, e in history if t > 6.0}
    assert during <= {"B", "C", "D"}


def test_estimate_hardly_depends_on_the_law() -> None:
    """Same road, three laws: the model with the law in force brings them together."""
    results = [
        drive(16e-6, 60.0, 6.0, law, seed=5)[-1][1].phi0_m3_per_rad for law in LAWS.values()
    ]
    assert max(results) / min(results) < 1.03


def test_model_variance_scales_with_phi0_and_speed() -> None:
    est = RoughnessEstimator(DEFAULT_VEHICLE, C_MECH, DT)
    law = LinearLaw()
    u30, u60 = est.unit_variance(30 / 3.6, law), est.unit_variance(60 / 3.6, law)
    # w = 2: white road rate of intensity Φ0·v, band edges far from the pass band.
    assert u60 / u30 == pytest.approx(2.0, rel=1e-3)


def test_total_force_is_the_tyre_load() -> None:
    """m1·ÿ1 + m2·ÿ2 = −(dynamic tyre load) for any law (the internal forces cancel)."""
    omega = np.linspace(1.0, 600.0, 50)
    for law in (LinearLaw(), LinearLaw((100.0, -100.0, -2000.0, 300.0), 800.0)):
        loop = ClosedLoop(DEFAULT_VEHICLE, C_MECH, law)
        np.testing.assert_allclose(
            loop.road_response(TOTAL_FORCE, omega),
            -loop.road_response(Output.DYNAMIC_TYRE_LOAD.value, omega),
            rtol=1e-9,
        )
    # With no law the closed loop is the model's open loop.
    np.testing.assert_allclose(
        ClosedLoop(DEFAULT_VEHICLE, C_MECH, LinearLaw()).road_response("body_position", omega),
        frequency_response(DEFAULT_VEHICLE, Output.BODY_POSITION, omega, "road", C_MECH),
        rtol=1e-12,
    )


def test_validity_window_and_reset() -> None:
    history = drive(16e-6, 60.0, 6.0, LAWS["passive"])
    params = RoughnessParams()
    for t, e in history:
        counted = max(0.0, min(t - params.settle_s, params.window_s))
        assert e.window_s == pytest.approx(counted, abs=N * DT)
        assert e.valid == (t >= params.settle_s + params.window_s - 1e-9)
    assert history[0][1].as_values()[2] == 0.0 and history[-1][1].as_values()[2] == 1.0
    est = RoughnessEstimator(DEFAULT_VEHICLE, C_MECH, DT)
    est.update(np.ones(400), np.ones(400), 10.0, LinearLaw())
    assert est.estimate.window_s > 0.0
    est.reset()
    assert est.estimate == RoughnessEstimate(0.0, 0, False, 0.0)


def test_class_index() -> None:
    assert class_index_of(1e-6) == 0
    assert class_index_of(64e-6) == 3
    assert class_index_of(0.0) == 0
    assert class_index_of(1.0) == 7


def test_bad_inputs_are_rejected() -> None:
    est = RoughnessEstimator(DEFAULT_VEHICLE, C_MECH, DT)
    with pytest.raises(RoughnessError, match="same length"):
        est.update(np.zeros(3), np.zeros(4), 10.0, LinearLaw())
    with pytest.raises(RoughnessError, match="finite"):
        est.update(np.array([np.nan]), np.zeros(1), 10.0, LinearLaw())
    with pytest.raises(RoughnessError, match="speed"):
        est.update(np.zeros(2), np.zeros(2), 0.0, LinearLaw())
    with pytest.raises(RoughnessError, match="Nyquist"):
        RoughnessEstimator(DEFAULT_VEHICLE, C_MECH, 1 / 200.0)
    with pytest.raises(RoughnessError, match="band_hz"):
        RoughnessParams(band_hz=(50.0, 20.0))
    with pytest.raises(RoughnessError, match="window_s"):
        RoughnessParams(window_s=0.0)
    with pytest.raises(PlantError, match="unstable"):
        ClosedLoop(DEFAULT_VEHICLE, 0.0, LinearLaw())
