"""Run-time parameter changes: a bad value is refused with a reason, the last good set stays."""

from __future__ import annotations

import pytest
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros


@pytest.mark.parametrize(
    ("module", "cls", "param", "bad", "good"),
    [
        ("boost_converter_node.node", "BoostConverterNode", "battery_capacity_ah", -3.0, 40.0),
        ("quarter_car_node.node", "QuarterCarNode", "m1", -5.0, 300.0),
        ("harvest_controller.node", "HarvestControllerNode", "preference", "sporty", "handling"),
        ("harvest_controller.node", "HarvestControllerNode", "soc_floor", 0.99, 0.25),
        ("road_profile_node.node", "RoadProfileNode", "rate_factor", -1.0, 2.0),
    ],
)
def test_bad_runtime_value_is_refused_and_the_node_keeps_its_last_good_set(
    ros_context, module: str, cls: str, param: str, bad: object, good: object
) -> None:
    import importlib

    node = getattr(importlib.import_module(module), cls)(context=ros_context)
    try:
        before = node.get_parameter(param).value
        result = node.set_parameters([Parameter(param, value=bad)])[0]
        assert not result.successful
        assert param in result.reason or str(bad) in result.reason, result.reason
        assert node.get_parameter(param).value == before
        result = node.set_parameters([Parameter(param, value=good)])[0]
        assert result.successful, result.reason
        assert node.get_parameter(param).value == good
    finally:
        node.destroy_node()


def test_read_only_parameter_cannot_change_while_running(ros_context) -> None:
    from road_profile_node.node import RoadProfileNode

    node = RoadProfileNode(context=ros_context)
    try:
        result = node.set_parameters([Parameter("physics_rate_hz", value=2000.0)])[0]
        assert not result.successful
        assert node.get_parameter("physics_rate_hz").value == 1000.0
    finally:
        node.destroy_node()
