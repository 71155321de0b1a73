"""The codec's bytes are the bytes rclpy publishes for the same message (over Fast DDS)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu

from regen_graph import cdr, graph

pytestmark = pytest.mark.ros


def _on_the_wire(ros_context, msg_type: type, msg: object) -> bytes:
    """What a raw subscriber receives when rclpy publishes ``msg`` (an object)."""
    import rclpy

    node = rclpy.create_node("cdr_wire", context=ros_context)
    got: list[bytes] = []
    topic = f"/cdr_wire/{msg_type.__name__.lower()}"
    node.create_subscription(msg_type, topic, got.append, graph.LOOP_QOS, raw=True)
    pub = node.create_publisher(msg_type, topic, graph.LOOP_QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        pub.publish(msg)
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        node.destroy_node()
    assert got, "nothing arrived"
    return got[0]


def _imu() -> Imu:
    m = Imu()
    m.header.stamp = graph.to_time_msg(42_000_000_000)
    m.header.frame_id = "wheel"
    m.orientation_covariance[0] = -1.0
    m.angular_velocity_covariance[0] = -1.0
    m.linear_acceleration.z = 9.75
    return m


def _battery() -> BatteryState:
    b = BatteryState()
    b.header.stamp = graph.to_time_msg(99)
    b.voltage, b.current, b.charge = 12.5, 1.25, 42.0
    b.capacity = b.design_capacity = 60.0
    b.percentage, b.temperature = 0.7, float("nan")
    b.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_CHARGING
    b.present = True
    return b


SAMPLES = np.random.default_rng(3).normal(size=(50, len(graph.STATE_CHANNELS)))
CASES: dict[str, tuple[type, Callable[[], object], Callable[[], bytes]]] = {
    "block": (
        graph.SUSPENSION_STATE.msg_type,
        lambda: graph.pack_block(123_456_789_012, 1_000_000, graph.STATE_CHANNELS, SAMPLES),
        lambda: cdr.write_block(123_456_789_012, 1_000_000, graph.STATE_CHANNELS, SAMPLES),
    ),
    "record": (
        graph.ACTUATOR_LAW.msg_type,
        lambda: graph.pack_record(5_000_000_000, graph.LAW_CHANNELS, [1.5, 2, 3, 4, 5, 6, 7]),
        lambda: cdr.write_record(5_000_000_000, graph.LAW_CHANNELS, [1.5, 2, 3, 4, 5, 6, 7]),
    ),
    "clock": (
        Clock,
        lambda: Clock(clock=graph.to_time_msg(7_500_000_001)),
        lambda: cdr.write_clock(7_500_000_001),
    ),
    "imu": (Imu, _imu, lambda: cdr.write_imu(42_000_000_000, "wheel", 9.75)),
    "battery": (
        BatteryState,
        _battery,
        lambda: cdr.write_battery(
            99, cdr.BatteryReading(12.5, 1.25, 42.0, 60.0, 0.7, cdr.STATUS_CHARGING, 0)
        ),
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_codec_writes_what_rclpy_publishes(ros_context, case: str) -> None:
    msg_type, message, ours = CASES[case]
    assert _on_the_wire(ros_context, msg_type, message()) == ours()
