"""One owner per default: each node's defaults are its core dataclass's, and the reference
loop's defaults are the nodes' (the default scenario), without any params file."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from boost_converter_node import config as chain_config
from boost_converter_node.params import PowerChainParams
from harvest_controller import config as controller_config
from harvest_controller.controller import ControllerParams
from quarter_car_node import config as car_config
from quarter_car_node.vehicle import DEFAULT_MECHANICAL_DAMPING_NS_PER_M, DEFAULT_VEHICLE
from regen_suspension.closed_loop import ClosedLoopScenario, scenario_from_params
from road_profile_node import config as road_config


def test_each_node_defaults_to_its_core() -> None:
    car = car_config.from_params({})
    assert car == car_config.CarConfig()
    assert car.vehicle == DEFAULT_VEHICLE
    assert car.mechanical_damping_ns_per_m == DEFAULT_MECHANICAL_DAMPING_NS_PER_M == 400.0
    assert chain_config.from_params({}) == PowerChainParams()
    assert controller_config.from_params({}) == ControllerParams()
    assert road_config.from_params({}) == road_config.RoadConfig()
    # the declared defaults are those values (docs/parameters.md shows them)
    declared = {s.name: s.default for s in car_config.PARAMS}
    assert declared["mechanical_damping"] == DEFAULT_MECHANICAL_DAMPING_NS_PER_M
    assert declared["c1"] == DEFAULT_VEHICLE.c1


def test_the_reference_loop_defaults_to_the_nodes_defaults() -> None:
    from_nodes = scenario_from_params({})
    default = ClosedLoopScenario()
    road = road_config.RoadConfig()
    assert (default.duration_s, default.dt_s, default.samples_per_block) == (
        road.duration,
        road.timing.dt_s,
        road.timing.samples,
    )
    assert default.lookahead_blocks == road.lookahead_blocks
    assert default.phi0_m3_per_rad == from_nodes.phi0_m3_per_rad
    for field in (
        "seed",
        "duration_s",
        "dt_s",
        "samples_per_block",
        "strategy",
        "preference",
        "vehicle",
        "mechanical_damping_ns_per_m",
        "chain",
        "decision",
        "roughness",
        "active_law",
        "skyhook_damping_ns_per_m",
        "regen_damping_ns_per_m",
    ):
        assert getattr(from_nodes, field) == getattr(default, field), field
    assert from_nodes.speed_profile is not None
    assert float(from_nodes.speed_profile.speed(0.0)) == default.speed_kmh / 3.6


def test_a_node_parameter_reaches_the_reference_loop_and_a_bad_one_is_named() -> None:
    sc = scenario_from_params(
        {
            "quarter_car_node": {"mechanical_damping": 0.0, "m1": 300.0},
            "boost_converter_node": {"converter_enabled": False},
            "harvest_controller": {"preference": "handling"},
            "road_profile_node": {"exchange_rate_hz": 50.0, "road_class": "D"},
        }
    )
    assert sc.mechanical_damping_ns_per_m == 0.0 and sc.vehicle.m1 == 300.0
    assert sc.chain.converter_enabled is False and sc.preference == "handling"
    assert sc.samples_per_block == 20 and sc.phi0_m3_per_rad == pytest.approx(64e-6)
    with pytest.raises(ValueError, match=r"unknown parameter.*mechanical_damping"):
        scenario_from_params({"harvest_controller": {"mechanical_damping": 0.0}})
    with pytest.raises(ValueError, match=r"m1 = -1\.0 is out of range"):
        scenario_from_params({"quarter_car_node": {"m1": -1.0}})
    with pytest.raises(ValueError, match="no node named"):
        scenario_from_params({"car": {}})
    assert dataclasses.replace(sc, duration_s=1.0).blocks == 50


def test_the_reference_loop_does_not_import_rclpy() -> None:
    """The "no ROS" loop, in an interpreter of its own: nothing of it pulls rclpy in."""
    code = (
        "import sys\n"
        "from regen_suspension.closed_loop import ClosedLoopScenario, run_closed_loop\n"
        "res = run_closed_loop(ClosedLoopScenario(duration_s=0.2))\n"
        "assert res.totals.state_blocks == 4, res.totals\n"
        "print('rclpy' in sys.modules, sorted(m for m in sys.modules if m.startswith('rcl')))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    assert out.split()[0] == "False", out
