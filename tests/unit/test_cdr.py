"""The loop's CDR codecs against rclpy's (de)serialisation (no middleware needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import BatteryState, Imu, JointState, PointCloud2

from regen_graph import cdr, graph
from regen_graph.contract import MessageContentError


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**40),
    st.sampled_from([graph.ROAD_CHANNELS, graph.STATE_CHANNELS, ("a",)]),
    st.integers(1, 60),
    st.integers(1, 10_000_000),
)
def test_block_bytes_decode_to_the_message_and_back(
    start_ns: int, channels: tuple[str, ...], n: int, dt_ns: int
) -> None:
    rng = np.random.default_rng(n)
    samples = rng.normal(size=(n, len(channels))) * 10.0 ** rng.integers(-9, 9)
    raw = cdr.write_block(start_ns, dt_ns, channels, samples)
    msg = deserialize_message(raw, PointCloud2)
    # what rclpy reads from our bytes is what the object codec writes
    reference = graph.unpack_block(msg, channels)
    assert reference.start_ns == start_ns
    assert np.array_equal(reference.data, samples)
    assert np.array_equal(reference.times_ns, start_ns + np.arange(1, n + 1) * dt_ns)
    fast = graph.decode_block(raw, channels)
    assert fast.start_ns == start_ns
    assert np.array_equal(fast.data, samples) and np.array_equal(fast.times_ns, reference.times_ns)
    # and the fast reader takes the same message with the middleware's padding
    assert cdr.read_block(raw + b"\x00\x00\x00", channels) is not None


def test_a_block_of_another_layout_falls_back_to_rclpy_and_is_still_read() -> None:
    samples = np.arange(10.0).reshape(5, 2)
    msg = graph.pack_block(7_000_000, 1_000_000, ("a", "b"), samples)
    msg.header.frame_id = "map"  # another publisher's frame: another layout
    raw = bytes(serialize_message(msg))
    assert cdr.read_block(raw, ("a", "b")) is None
    block = graph.decode_block(raw, ("a", "b"))
    assert block.start_ns == 7_000_000 and np.array_equal(block.data, samples)
    with pytest.raises(MessageContentError, match="differ from the contract"):
        graph.decode_block(raw, ("a", "c"))


def test_non_finite_samples_are_refused_with_their_channels() -> None:
    samples = np.zeros((4, 3))
    samples[2, 1] = math.nan
    samples[0, 2] = math.inf
    raw = cdr.write_block(0, 1_000_000, ("x", "y", "z"), samples)
    with pytest.raises(MessageContentError, match="non-finite values in channels y, z"):
        graph.decode_block(raw, ("x", "y", "z"))


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**40),
    st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=7, max_size=7),
)
def test_record_bytes_decode_to_the_message_and_back(stamp_ns: int, values: list[float]) -> None:
    raw = cdr.write_record(stamp_ns, graph.LAW_CHANNELS, values)
    stamp, by_name = graph.unpack_record(deserialize_message(raw, JointState), graph.LAW_CHANNELS)
    assert stamp == stamp_ns and list(by_name.values()) == values
    assert graph.decode_record(raw, graph.LAW_CHANNELS) == (stamp_ns, tuple(values))
    assert cdr.read_record(raw, graph.COMMAND_CHANNELS) is None  # other channels


def test_a_non_finite_record_is_refused() -> None:
    values = [0.0] * 6 + [math.nan]
    raw = cdr.write_record(0, graph.LAW_CHANNELS, values)
    with pytest.raises(MessageContentError, match="non-finite values in channels force_limit_n"):
        graph.decode_record(raw, graph.LAW_CHANNELS)


def test_imu_battery_and_clock_bytes_are_the_messages() -> None:
    imu = deserialize_message(cdr.write_imu(42_000_000_123, "body", 9.5), Imu)
    assert graph.from_time_msg(imu.header.stamp) == 42_000_000_123
    assert imu.header.frame_id == "body"
    assert imu.linear_acceleration.z == 9.5 and imu.orientation.w == 1.0
    assert imu.orientation_covariance[0] == imu.angular_velocity_covariance[0] == -1.0
    reading = cdr.BatteryReading(12.5, -1.25, 42.0, 60.0, 0.7, cdr.STATUS_DISCHARGING, 2)
    raw = cdr.write_battery(99, reading)
    b = deserialize_message(raw, BatteryState)
    assert (b.voltage, b.current, b.charge, b.capacity, b.design_capacity) == (
        12.5,
        -1.25,
        42.0,
        60.0,
        60.0,
    )
    assert math.isnan(b.temperature) and b.present
    assert b.percentage == np.float32(0.7)
    assert graph.decode_battery(raw) == (99, float(np.float32(0.7)))
    clock = deserialize_message(cdr.write_clock(7_500_000_001), graph.CLOCK.msg_type)
    assert graph.from_time_msg(clock.clock) == 7_500_000_001


def test_the_battery_constants_are_the_message_definitions() -> None:
    assert cdr.STATUS_CHARGING == BatteryState.POWER_SUPPLY_STATUS_CHARGING
    assert cdr.STATUS_DISCHARGING == BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
    assert cdr.STATUS_NOT_CHARGING == BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
    assert cdr.TECHNOLOGY_UNKNOWN == BatteryState.POWER_SUPPLY_TECHNOLOGY_UNKNOWN
    assert cdr.TECHNOLOGY_NIMH == BatteryState.POWER_SUPPLY_TECHNOLOGY_NIMH
    assert cdr.TECHNOLOGY_LION == BatteryState.POWER_SUPPLY_TECHNOLOGY_LION


def test_decoding_a_state_block_costs_a_fraction_of_rclpys() -> None:
    """The reason for the codec: a take of a state block without building message objects.

    Measured as the best of five on the same machine, baseline and codec side by side; it
    asserts only that the codec is cheaper, by a margin a loaded machine keeps (measured
    here: ~5 µs against ~45 µs).
    """
    import timeit

    samples = np.random.default_rng(0).normal(size=(50, len(graph.STATE_CHANNELS)))
    raw = cdr.write_block(0, 1_000_000, graph.STATE_CHANNELS, samples)
    ours = min(
        timeit.repeat(lambda: graph.decode_block(raw, graph.STATE_CHANNELS), number=200, repeat=5)
    )
    rclpy_ = min(
        timeit.repeat(
            lambda: graph.unpack_block(
                deserialize_message(raw, PointCloud2), graph.STATE_CHANNELS
            ),
            number=200,
            repeat=5,
        )
    )
    assert ours < 0.5 * rclpy_, (ours, rclpy_)
