"""Hostile inputs to live nodes: run-time parameters, garbage on a topic, odd diagnostics."""

from __future__ import annotations

import time
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.parameter import Parameter

from regen_graph import graph

pytestmark = pytest.mark.ros


@pytest.mark.parametrize(
    ("module", "cls", "param", "value", "named"),
    [
        ("quarter_car_node.node", "QuarterCarNode", "m1", 1.0e-300, "no physics rate"),
        ("quarter_car_node.node", "QuarterCarNode", "m2", 1e-6, "no physics rate"),
        (
            "boost_converter_node.node",
            "BoostConverterNode",
            "machine_constant_n_per_a",
            1e308,
            "the force limit",
        ),
        (
            "boost_converter_node.node",
            "BoostConverterNode",
            "battery_open_circuit_voltage_v",
            1e308,
            "largest power",
        ),
        (
            "boost_converter_node.node",
            "BoostConverterNode",
            "machine_current_limit_a",
            0.0,
            "machine_current_limit_a = 0.0",
        ),
    ],
)
def test_a_meaningless_value_is_refused_at_run_time_with_the_reason(
    ros_context, module: str, cls: str, param: str, value: float, named: str
) -> None:
    import importlib

    node = getattr(importlib.import_module(module), cls)(context=ros_context)
    try:
        before = node.get_parameter(param).value
        result = node.set_parameters([Parameter(param, value=value)])[0]
        assert not result.successful
        assert named in result.reason, result.reason
        assert node.get_parameter(param).value == before
    finally:
        node.destroy_node()


def test_a_meaningless_value_at_start_ends_the_node_with_the_reason(ros_context) -> None:
    import rclpy

    from quarter_car_node.node import QuarterCarNode
    from regen_graph.node_support import StartupParameterError

    with pytest.raises(StartupParameterError, match=r"quarter_car_node: .*m1 = 1e-300 kg"):
        QuarterCarNode(
            context=ros_context,
            parameter_overrides=[rclpy.parameter.Parameter("m1", value=1e-300)],
        )


def test_garbage_bytes_on_a_loop_topic_are_refused_not_a_crash(ros_context) -> None:
    """A publisher may publish serialised data directly: any bytes reach the car."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from quarter_car_node.node import QuarterCarNode

    car = QuarterCarNode(context=ros_context)
    forger = Node("forger", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(car)
    executor.add_node(forger)
    try:
        pub = forger.create_publisher(
            graph.ROAD_PROFILE.msg_type, graph.ROAD_PROFILE.name, graph.ROAD_PROFILE.qos
        )
        end = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        pub.publish(b"\x00\x01\x00\x00" + b"\xff" * 40)  # CDR header, then nonsense
        end = time.monotonic() + 10.0
        while car.health.refused is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        refused = car.health.refused
        assert refused is not None
        assert refused.input == graph.ROAD_PROFILE.name
        assert "not a PointCloud2" in refused.reason
    finally:
        executor.shutdown()
        forger.destroy_node()
        car.destroy_node()


def _status(name: str, values: dict[str, str], stamp_ns: int) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = graph.to_time_msg(stamp_ns)
    msg.status = [
        DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=name,
            message="ok",
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
    ]
    return msg


def test_odd_diagnostics_counters_do_not_break_the_summary(ros_context) -> None:
    from regen_suspension.summary import SummaryCollector

    collector = SummaryCollector(10, 50_000_000, context=ros_context)
    try:
        for value in ("²", "abc", "", "١٢", "-3", "3.5", " 7"):  # "²".isdigit() is True
            collector._on_diag(_status("/quarter_car_node", {"messages_refused": value}, 0))
        collector._on_diag(_status("/quarter_car_node", {"messages_published": "12"}, 0))
        summary = collector.summary()
        assert summary.messages_refused == 0
        assert summary.messages_published == 12
    finally:
        collector.destroy_node()


def test_a_silent_node_and_a_stuck_loop_are_named(ros_context) -> None:
    from regen_suspension.summary import NO_PROGRESS_S, SILENT_NODE_S, SummaryCollector

    collector = SummaryCollector(10, 50_000_000, context=ros_context)
    try:
        t0 = time.monotonic()
        assert collector.stall(t0) is None  # nothing heard yet: nothing to name
        for name, stamp in (("/road_profile_node", 300), ("/quarter_car_node", 200)):
            collector._on_diag(_status(name, {}, stamp * 1_000_000))
        assert collector.stall(t0 + 1.0) is None
        silent = collector.stall(t0 + SILENT_NODE_S + 1.0)
        assert silent is not None and silent.startswith("quarter_car_node has published nothing")
        # Both heard again, neither moving on: the one furthest behind is named.
        now = time.monotonic()
        for name, stamp in (("/road_profile_node", 300), ("/quarter_car_node", 200)):
            collector._heard[name] = (now + NO_PROGRESS_S, stamp * 1_000_000)
        stuck = collector.stall(now + NO_PROGRESS_S + 1.0)
        assert (
            stuck is not None
            and "waits on quarter_car_node, furthest behind at t = 0.200" in stuck
        )
        # Another node's diagnostics (not the graph's) are not watched.
        collector._on_diag(_status("/someone_else", {}, 0))
        assert "someone_else" not in collector._heard
    finally:
        collector.destroy_node()


def _road_block(k: int) -> Any:
    """Road block k of the default timing (1 kHz, 50 samples): what tells the car its step."""
    import numpy as np

    from regen_graph.contract import ROAD_CHANNELS, Block
    from regen_graph.lockstep import Timing

    timing = Timing.from_rates(1000.0, 20.0)
    table = np.zeros((timing.samples, 1 + len(ROAD_CHANNELS)))
    table[:, 0] = np.arange(1, timing.samples + 1) * timing.dt_ns
    table[:, 1 + ROAD_CHANNELS.index("speed_mps")] = 60 / 3.6
    return Block.from_table(k * timing.block_ns, ROAD_CHANNELS, table)


def test_a_change_the_time_step_cannot_take_is_refused_on_set(ros_context) -> None:
    """docs/robustness.md's open row: m1 = 1e-4 kg (2254 Hz) was accepted by the on-set
    callback, which had no time step, and ended the run at the next block. The stage knows
    the step once the road told it: the set is refused with the reason, the car runs on."""
    from quarter_car_node.node import QuarterCarNode

    car = QuarterCarNode(context=ros_context)
    try:
        assert car.set_parameters([Parameter("m1", value=1e-4)])[0].successful  # no step yet
        assert car.set_parameters([Parameter("m1", value=300.0)])[0].successful
        car.stage.put_road(_road_block(0))  # the step: 1 ms
        result = car.set_parameters([Parameter("m1", value=1e-4)])[0]
        assert not result.successful
        assert (
            result.reason.startswith("quarter_car_node: ") and "physics_rate_hz" in result.reason
        )
        assert car.get_parameter("m1").value == 300.0
        assert car.config.vehicle.m1 == 300.0  # the last good set (the stage takes it next)
    finally:
        car.destroy_node()


@pytest.mark.parametrize(
    ("node", "param", "value", "says"),
    [
        ("quarter_car_node", "m1", "abc", "m1 = 'abc' is text; the parameter is double"),
        ("quarter_car_node", "m1", 300, "m1 = 300 is an integer; the parameter is double (write"),
        ("quarter_car_node", "m1", float("inf"), "quarter_car_node: m1 = inf is not finite"),
        ("road_profile_node", "rate_factor", -1.0, "rate_factor = -1.0 is out of range"),
        ("harvest_controller", "preference", 3, "preference = 3 is an integer; the parameter"),
        ("boost_converter_node", "converter_enabled", 1, "converter_enabled = 1 is an integer"),
    ],
)
def test_a_value_of_another_type_or_range_is_refused_naming_node_and_parameter(
    ros_context, node: str, param: str, value: Any, says: str
) -> None:
    """rclpy's own refusal, before any callback, named neither the node nor the parameter
    (``Wrong parameter type, expected 'Type.DOUBLE' got 'Type.INTEGER'``)."""
    import importlib

    cls = {
        "quarter_car_node": "QuarterCarNode",
        "road_profile_node": "RoadProfileNode",
        "harvest_controller": "HarvestControllerNode",
        "boost_converter_node": "BoostConverterNode",
    }[node]
    n = getattr(importlib.import_module(f"{node}.node"), cls)(context=ros_context)
    try:
        before = n.get_parameter(param).value
        result = n.set_parameters([Parameter(param, value=value)])[0]
        assert not result.successful and says in result.reason, result.reason
        assert result.reason.startswith(f"{node}: "), result.reason
        assert n.get_parameter(param).value == before
    finally:
        n.destroy_node()


def test_a_vehicle_the_controller_cannot_design_for_is_refused_and_it_runs_on(
    ros_context,
) -> None:
    """docs/robustness.md's open row: a design that failed raised out of the callback of
    /suspension/vehicle. A wheel hop (319 Hz) above the coil's corner (159 Hz) is refused
    with the reason, the controller keeps the vehicle it had and still takes the next."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from boost_converter_node import config as chain_config
    from harvest_controller.node import HarvestControllerNode
    from quarter_car_node import config as car_config

    ctl = HarvestControllerNode(context=ros_context)
    car = Node("quarter_car_node", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(ctl)
    executor.add_node(car)
    try:
        pub = car.create_publisher(graph.VEHICLE.msg_type, graph.VEHICLE.name, graph.VEHICLE.qos)
        end = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)

        def send(values: dict[str, float]) -> None:
            config = car_config.from_params(values)
            pub.publish(graph.pack_parameters(0, "/quarter_car_node", config.vehicle_params()))

        send({"m1": 350.0})
        end = time.monotonic() + 10.0
        while ctl.stage.car is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert ctl.stage.car is not None and ctl.stage.car.vehicle.m1 == 350.0
        ctl.stage.set_chain(chain_config.from_params({}))
        send({"m2": 1.0, "k2": 4e6})
        end = time.monotonic() + 10.0
        while ctl.health.refused is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        refused = ctl.health.refused
        assert refused is not None and refused.input == graph.VEHICLE.name
        assert "wheel hop at 319.1 Hz" in refused.reason and "/quarter_car_node" in refused.reason
        assert ctl.stage.car.vehicle.m2 == 40.0  # the last good vehicle
        send({"m1": 360.0})  # the node still takes what comes
        end = time.monotonic() + 10.0
        while ctl.stage.car.vehicle.m1 != 360.0 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert ctl.stage.car.vehicle.m1 == 360.0
    finally:
        executor.shutdown()
        car.destroy_node()
        ctl.destroy_node()
