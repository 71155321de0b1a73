"""Parameter sets that make the integration meaningless are refused, with the reason.

Each rule is derived beside its check (the cores' ``config`` modules); the tests here
hold the refusals and, where a rule claims what would go wrong, show that it does.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest

from boost_converter_node import config as chain_config
from harvest_controller import config as controller_config
from harvest_controller.roughness import RoughnessError, RoughnessParams
from quarter_car_node import config as car_config
from quarter_car_node.integrator import QuarterCar
from quarter_car_node.stage import CarStage
from quarter_car_node.vehicle import VehicleParams
from regen_graph.contract import LAW_TOPIC, ROAD_CHANNELS, ROAD_TOPIC, Block
from regen_graph.lockstep import BlockRefused, Timing
from regen_graph.parameters import ParameterError
from regen_graph.wire import ActuatorLaw
from regen_suspension.closed_loop import ClosedLoopScenario, node_configs, scenario_from_params

DEFAULT_TIMING = Timing.from_rates(1000.0, 20.0)


def _road_block(k: int, timing: Timing = DEFAULT_TIMING) -> Block:
    n = timing.samples
    table = np.zeros((n, 1 + len(ROAD_CHANNELS)))
    table[:, 0] = np.arange(1, n + 1) * timing.dt_ns
    table[:, 1 + ROAD_CHANNELS.index("speed_mps")] = 60 / 3.6
    return Block.from_table(k * timing.block_ns, ROAD_CHANNELS, table)


# --------------------------------------------------------------------------- the car


def test_natural_frequencies_closed_form_agree_with_the_eigenvalues() -> None:
    from quarter_car_node.model import modes

    for v in (VehicleParams(), VehicleParams(m1=10.0, m2=100.0, k1=1e6, k2=1e3)):
        m = modes(v, 0.0)
        body, wheel = v.natural_frequencies_hz
        assert body == pytest.approx(m.body.natural_frequency_hz, rel=1e-12)
        assert wheel == pytest.approx(m.wheel.natural_frequency_hz, rel=1e-12)
    assert VehicleParams(m1=1e-300).natural_frequencies_hz[1] > 1e150  # no overflow to nan


def test_a_car_no_physics_rate_can_simulate_is_refused_at_start() -> None:
    with pytest.raises(ParameterError, match=r"m1 = 1e-300 kg.*no physics rate"):
        car_config.from_params({"m1": 1.0e-300})
    with pytest.raises(ParameterError, match=r"k2 = 1e\+09 N/m.*no physics rate"):
        car_config.from_params({"m2": 1e-6, "k2": 1e9})


def test_a_car_faster_than_the_step_is_refused_and_named_with_the_rate_it_needs() -> None:
    car = car_config.from_params({"m1": 1e-4})  # 2254 Hz body bounce: no car, but valid math
    with pytest.raises(ParameterError, match=r"raise physics_rate_hz above 4508 Hz"):
        car_config.check_timing(car, DEFAULT_TIMING)
    car_config.check_timing(car, Timing.from_rates(5000.0, 20.0))


@pytest.mark.parametrize("decimation", [7, 1000, 3])
def test_a_decimation_that_does_not_divide_the_block_is_refused(decimation: int) -> None:
    car = car_config.from_params({"state_decimation": decimation})
    with pytest.raises(ParameterError, match=rf"state_decimation = {decimation} .* 1, 2, 5, 10"):
        car_config.check_timing(car, DEFAULT_TIMING)


def test_the_car_stage_refuses_its_first_road_block_when_it_cannot_simulate_it() -> None:
    stage = CarStage(car_config.from_params({"state_decimation": 7}))
    with pytest.raises(BlockRefused, match="state_decimation = 7") as err:
        stage.put_road(_road_block(0))
    assert err.value.input == ROAD_TOPIC
    assert stage.timing is None  # nothing taken


def test_a_change_the_timing_cannot_take_ends_the_run_with_its_reason() -> None:
    stage = CarStage(car_config.from_params({}))
    law = ActuatorLaw(damping_ns_per_m=1000.0, force_limit_n=2000.0)
    stage.put_road(_road_block(0))
    assert len(stage.put_law(0, law)) == 1
    bad = car_config.from_params({"m1": 1e-4})
    with pytest.raises(ParameterError, match="physics_rate_hz"):
        stage.check(bad)
    stage.reconfigure(bad)
    stage.put_road(_road_block(1))
    with pytest.raises(BlockRefused, match=r"new parameters block 1 .*m1 = 0.0001 kg"):
        stage.put_law(DEFAULT_TIMING.block_ns, law)


def _chatter_law(gain: float, force_limit_n: float = 100.0) -> ActuatorLaw:
    v = car_config.from_params({}).vehicle
    c = gain / (1e-3 * (1.0 / v.m1 + 1.0 / v.m2))
    return ActuatorLaw(damping_ns_per_m=c, force_limit_n=force_limit_n)


def test_the_saturated_step_gain_is_the_damper_on_the_reduced_mass() -> None:
    car = car_config.from_params({})
    law = ActuatorLaw(damping_ns_per_m=1000.0, force_limit_n=2000.0)
    expected = 1000.0 * 1e-3 * (1.0 / car.vehicle.m1 + 1.0 / car.vehicle.m2)
    # The exact step includes the springs and the mechanical damper: within 1 %.
    assert car_config.saturated_step_gain(car, 1e-3, law) == pytest.approx(expected, rel=0.01)


def _wheel_acceleration_rms(law: ActuatorLaw, dt_s: float, road: np.ndarray) -> float:
    car = car_config.from_params({})
    q = QuarterCar(car.vehicle, dt_s, car.mechanical_damping_ns_per_m)
    return float(np.std(q.step_block(road, law).wheel_acceleration_mps2))


@pytest.mark.parametrize(("gain", "accurate"), [(1.5, True), (6.0, False)])
def test_above_the_saturated_step_limit_the_result_is_wrong(gain: float, accurate: bool) -> None:
    """What check_law refuses is where the step-start regime stops being accurate."""
    from road_profile_node.config import RoadConfig

    src = RoadConfig(duration=5.0).source()
    road = np.concatenate([src.block(k)[:, 0] for k in range(100)])  # class C, 60 km/h
    law = _chatter_law(gain, force_limit_n=2000.0)
    n = 20  # the reference: the same law at a 20 times shorter step, the road interpolated
    t = np.arange(len(road) + 1) * 1e-3
    fine = np.interp(np.arange(1, n * len(road) + 1) * (1e-3 / n), t, np.r_[0.0, road])
    error = _wheel_acceleration_rms(law, 1e-3, road) / _wheel_acceleration_rms(law, 1e-3 / n, fine)
    assert (abs(error - 1.0) < 0.01) is accurate, error
    car = car_config.from_params({})
    assert (car_config.check_law(car, 1e-3, law) is None) is accurate


def test_the_car_stage_refuses_a_law_it_cannot_apply_at_its_step() -> None:
    stage = CarStage(car_config.from_params({}))
    stage.put_road(_road_block(0))
    with pytest.raises(BlockRefused, match="wrong for most of it") as err:
        stage.put_law(0, _chatter_law(2.5))
    assert err.value.input == LAW_TOPIC
    assert err.value.block == 0
    # Without a force limit nothing saturates: the law is exact at any gain.
    no_limit = ActuatorLaw(damping_ns_per_m=1e9)
    assert car_config.check_law(car_config.from_params({}), 1e-3, no_limit) is None


# --------------------------------------------------------------------------- the chain


@pytest.mark.parametrize(
    ("values", "named"),
    [
        ({"machine_constant_n_per_a": 1e308}, "machine_constant_n_per_a = 1e+308"),
        ({"machine_constant_n_per_a": 1e154}, "coil_resistance_ohm = 0.5"),
        ({"battery_open_circuit_voltage_v": 1e308}, "battery_open_circuit_voltage_v = 1e+308"),
        ({"battery_capacity_ah": 1e300}, "float32"),
        (
            {
                "battery_open_circuit_voltage_v": 3e38,
                "battery_current_limit_a": 1e38,
                "battery_internal_resistance_ohm": 1.0,
            },
            "highest voltage",
        ),
    ],
)
def test_a_chain_whose_derived_values_overflow_is_refused(values: dict, named: str) -> None:
    with pytest.raises(ValueError, match=re.escape(named)):
        chain_config.from_params(values)


def test_the_default_chain_and_car_make_a_plant() -> None:
    car, chain = car_config.from_params({}), chain_config.from_params({})
    controller_config.check_plant(car, chain, RoughnessParams(), DEFAULT_TIMING)


@pytest.mark.parametrize(
    ("car", "chain", "match"),
    [
        ({}, {"coil_inductance_h": 0.1}, r"allowed coil_inductance_h < 0.014 H"),
        ({"state_decimation": 5}, {}, r"state_decimation = 5\): band_hz high edge"),
        ({}, {"switching_frequency_hz": 1000.0}, r"switching_frequency_hz=1000"),
        ({}, {"machine_constant_n_per_a": 400.0}, r"most damping law.*wrong for most"),
    ],
)
def test_a_car_and_a_chain_that_cannot_run_together_are_refused(
    car: dict, chain: dict, match: str
) -> None:
    with pytest.raises(controller_config.PlantError, match=match):
        controller_config.check_plant(
            car_config.from_params(car), chain_config.from_params(chain), None, DEFAULT_TIMING
        )


def test_without_the_converter_the_direct_damping_is_the_strongest_law() -> None:
    from boost_converter_node.emulation import direct_damping_ns_per_m, largest_damping_ns_per_m

    chain = chain_config.from_params({"converter_enabled": False})
    assert largest_damping_ns_per_m(chain) == direct_damping_ns_per_m(chain)


def test_the_roughness_band_check_is_one_rule() -> None:
    RoughnessParams().check_sample_interval(1e-3)
    with pytest.raises(RoughnessError, match="Nyquist"):
        RoughnessParams().check_sample_interval(5e-3)
    with pytest.raises(RoughnessError, match="dt_s must be > 0"):
        RoughnessParams().check_sample_interval(math.nan)


# --------------------------------------------------------------------------- all together


def test_the_graph_check_names_the_node() -> None:
    with pytest.raises(ValueError, match=r"^quarter_car_node: state_decimation = 7"):
        node_configs({"quarter_car_node": {"state_decimation": 7}})
    with pytest.raises(ValueError, match=r"^boost_converter_node: machine_constant"):
        node_configs({"boost_converter_node": {"machine_constant_n_per_a": 1e308}})
    with pytest.raises(ValueError, match=r"^quarter_car_node and boost_converter_node: coil"):
        node_configs({"boost_converter_node": {"coil_inductance_h": 0.1}})
    with pytest.raises(ValueError, match=r"^road_profile_node: "):
        node_configs({"road_profile_node": {"duration": "2020-01-01"}})  # a string
    assert node_configs({}).car == car_config.from_params({})


def test_the_reference_loop_refuses_what_the_nodes_refuse() -> None:
    with pytest.raises(ValueError, match="state_decimation"):
        scenario_from_params({"quarter_car_node": {"state_decimation": 7}})
    with pytest.raises(ValueError, match="physics_rate_hz"):
        ClosedLoopScenario(vehicle=VehicleParams(m1=1e-4))
    with pytest.raises(ValueError, match="coil_inductance_h"):
        ClosedLoopScenario(chain=chain_config.from_params({"coil_inductance_h": 0.1}))


# --------------------------------------------------------------------------- the controller


def _controller_stage() -> Any:
    from harvest_controller.stage import ControllerStage

    return ControllerStage(
        controller_config.from_params({}),
        car_config.from_params({}),
        chain_config.from_params({}),
    )


def test_the_controller_stage_refuses_a_car_it_cannot_design_for_and_keeps_its_own() -> None:
    stage = _controller_stage()
    assert stage.start() is not None
    bad = car_config.from_params({"m2": 1.0, "k2": 4e6})  # wheel hop 319 Hz, coil corner 159
    with pytest.raises(ValueError, match=r"wheel hop at 319\.1 Hz"):
        stage.set_car(bad)
    assert stage.car is not None and stage.car.vehicle.m2 == 40.0
    assert not stage._rebuild  # the design in force stays


def test_a_design_that_diverges_is_a_design_error_not_a_crash(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A failure inside the design (not a ValueError) raised out of the node's callback."""
    import harvest_controller.stage as stage_module
    from harvest_controller.stage import DesignError

    stage = _controller_stage()
    stage.start()

    def diverges(*args: object, **kwargs: object) -> None:
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(stage_module, "HarvestController", diverges)
    params = controller_config.from_params({"preference": "comfort"})
    with pytest.raises(DesignError, match=r"cannot be designed .* LinAlgError: Singular matrix"):
        stage.check(params)
    with pytest.raises(DesignError):
        stage.set_chain(chain_config.from_params({"machine_current_limit_a": 5.0}))
    assert stage.chain == chain_config.from_params({})
