"""Hostile inputs to live nodes: run-time parameters, garbage on a topic, odd diagnostics."""

from __future__ import annotations

import time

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
