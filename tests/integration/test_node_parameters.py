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


def test_an_accepted_change_reaches_the_typed_configuration_and_the_stage(ros_context) -> None:
    """Validated on-set, applied post-set: the typed configuration and the stage change
    only for a set the on-set callback accepted."""
    from boost_converter_node.node import BoostConverterNode
    from harvest_controller.decision import Preference
    from harvest_controller.node import HarvestControllerNode

    converter = BoostConverterNode(context=ros_context)
    controller = HarvestControllerNode(context=ros_context)
    try:
        assert converter.config.battery.capacity_ah == 60.0
        ok = converter.set_parameters([Parameter("battery_capacity_ah", value=40.0)])[0]
        assert ok.successful
        assert converter.config.battery.capacity_ah == 40.0
        assert converter.stage.params.battery.capacity_ah == 40.0  # from the next block on
        bad = converter.set_parameters([Parameter("max_duty", value=1.5)])[0]
        assert not bad.successful and converter.config.boost.max_duty == 0.95
        ok = controller.set_parameters([Parameter("preference", value="handling")])[0]
        assert ok.successful and controller.config.preference is Preference.HANDLING
        assert controller.stage.params.preference is Preference.HANDLING
        # the SOC floor above the ceiling: the whole set is refused with the core's reason
        bad = controller.set_parameters([Parameter("soc_floor", value=0.99)])[0]
        assert not bad.successful and "soc" in bad.reason
        assert controller.config.decision.soc_floor == 0.20
    finally:
        converter.destroy_node()
        controller.destroy_node()
