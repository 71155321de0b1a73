"""The recorder on a live graph (rclpy over real Fast DDS, the synthetic lockstep graph)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from rclpy.executors import Executor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from regen_graph import graph
from regen_suspension.bag import BagReader, leading_stamp_reader
from regen_suspension.record import Recorder
from support import synthetic_graph as sg

pytestmark = pytest.mark.ros


def spin_for(executor: Executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


def test_records_every_message_as_it_arrived(tmp_path: Path, ros: None) -> None:
    tap = sg.Listener()
    rec = Recorder(tmp_path / "bag")
    res = sg.run(150, [tap, rec])
    assert res.blocks == 150
    rec.close()
    with BagReader(tmp_path / "bag") as r:
        sg.assert_recorded_as_received(r, tap, 150)
        # log time = the message's own sim stamp
        read = leading_stamp_reader("sensor_msgs/msg/PointCloud2")
        assert read is not None
        for m in r.messages([graph.SUSPENSION_STATE.name, graph.ROAD_PROFILE.name]):
            assert m.log_time_ns == read(m.data)
            stamp = deserialize_message(m.data, PointCloud2).header.stamp
            assert m.log_time_ns == graph.from_time_msg(stamp)
        # a stampless message (std_msgs/String) gets the sim time of the last /clock
        modes = [m.log_time_ns for m in r.messages([graph.HARVEST_MODE.name])]
        assert modes and modes == sorted(modes) and modes[-1] <= 150 * sg.BLOCK_NS
        assert r.end_ns == 150 * sg.BLOCK_NS  # the last /clock
        qos = {t: i.offered_qos_profiles[0] for t, i in r.topics.items()}
    # the loop's data is volatile (current data for any reader; issue 11), reliable
    assert qos[graph.SUSPENSION_STATE.name]["durability"] == "volatile"
    assert qos[graph.SUSPENSION_STATE.name]["reliability"] == "reliable"
    assert qos[graph.VEHICLE.name]["durability"] == "transient_local"  # the latched config
    assert qos[graph.CLOCK.name]["durability"] == "volatile"
    # discovered offers carry no history depth (DDS does not tell it), as in rosbag2
    assert qos[graph.SUSPENSION_STATE.name]["history"] == "unknown"
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    counts = {
        t["topic_metadata"]["name"]: t["message_count"]
        for t in info["rosbag2_bagfile_information"]["topics_with_message_count"]
    }
    assert counts == {t: len(v) for t, v in tap.raw.items() if v}
    for n in (tap, rec):
        n.destroy_node()


def test_a_late_recorder_gets_what_is_latched_and_filters(tmp_path: Path, ros: None) -> None:
    """Started late, a recorder gets the latched configuration and any other topic offered
    transient-local (as rosbag2), none of the loop's volatile data from before it came
    (a reader sees current data), and everything from then on."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    pub_node = Node("early_publisher")
    road = pub_node.create_publisher(PointCloud2, graph.ROAD_PROFILE.relative, graph.LOOP_QOS)
    vehicle = pub_node.create_publisher(
        graph.VEHICLE.msg_type, graph.VEHICLE.relative, graph.VEHICLE.qos
    )
    latched = QoSProfile(
        depth=10,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    extra = pub_node.create_publisher(String, "/extra/notes", latched)

    def blocks(ks: range) -> None:
        for k in ks:
            road.publish(
                graph.pack_block(
                    k * sg.BLOCK_NS, sg.DT_NS, graph.ROAD_CHANNELS, sg.road_samples(k)
                )
            )

    blocks(range(10))
    vehicle.publish(graph.pack_parameters(0, "/early_publisher", {"m1": 300.0}))
    extra.publish(String(data="not in the contract"))
    executor = EventsExecutor()
    executor.add_node(pub_node)
    spin_for(executor, 0.2)
    everything = Recorder(tmp_path / "all", node_name="rec_all")
    only_vehicle = Recorder(tmp_path / "vehicle", [graph.VEHICLE.name], node_name="rec_veh")
    for n in (everything, only_vehicle):
        executor.add_node(n)
    deadline = time.monotonic() + 10.0
    while road.get_subscription_count() < 1 and time.monotonic() < deadline:
        spin_for(executor, 0.05)
    blocks(range(10, 40))
    deadline = time.monotonic() + 10.0

    def heard_all() -> bool:  # every message asserted on below, not just the first
        return (
            everything.message_counts.get("/extra/notes", 0) >= 1
            and everything.message_counts.get(graph.ROAD_PROFILE.name, 0) >= 30
            and only_vehicle.message_counts.get(graph.VEHICLE.name, 0) >= 1
        )

    while time.monotonic() < deadline and not heard_all():
        spin_for(executor, 0.1)
    spin_for(executor, 0.3)
    executor.shutdown()
    for n in (everything, only_vehicle):
        n.close()
        n.destroy_node()
    pub_node.destroy_node()
    with BagReader(tmp_path / "all") as r:
        read = leading_stamp_reader("sensor_msgs/msg/PointCloud2")
        assert read is not None
        stamps = [read(m.data) for m in r.messages([graph.ROAD_PROFILE.name])]
        assert stamps == [k * sg.BLOCK_NS for k in range(10, 40)]  # from when it came
        assert r.topics[graph.VEHICLE.name].message_count == 1  # latched, from before
        assert r.topics["/extra/notes"].message_count == 1  # discovered, offered latched
        assert r.topics["/extra/notes"].msg_type == "std_msgs/msg/String"
        assert "/rosout" not in r.topics and "/parameter_events" not in r.topics
    with BagReader(tmp_path / "vehicle") as r:
        assert set(r.topics) == {graph.VEHICLE.name}
        assert r.topics[graph.VEHICLE.name].message_count == 1


def test_recorder_hot_path_cost(tmp_path: Path, ros: None) -> None:
    """The recorder's own work per message (bytes in, chunk on disk), without DDS."""
    rec = Recorder(tmp_path / "bag", [graph.SUSPENSION_STATE.name])
    import numpy as np
    from rclpy.serialization import serialize_message

    state = np.zeros((sg.SAMPLES, len(graph.STATE_CHANNELS)))
    datas = [
        bytes(
            serialize_message(
                graph.pack_block(k * sg.BLOCK_NS, sg.DT_NS, graph.STATE_CHANNELS, state)
            )
        )
        for k in range(3000)
    ]
    callback = rec._callback(rec._topics[graph.SUSPENSION_STATE.name])
    callback(datas[0])  # registers the channel

    def per_message(work: Callable[[bytes], object]) -> float:
        t0 = time.perf_counter()
        for d in datas[1:]:
            work(d)
        return (time.perf_counter() - t0) / (len(datas) - 1)

    # The baseline, in the same process: what any rclpy subscriber pays to take the same
    # message (deserialising it). The recorder keeps raw bytes, so it must cost far less.
    # Alternating rounds, the best of each: a load spike on a shared machine hits one
    # round, not one side.
    rounds = 5
    costs, baselines = [], []
    for _ in range(rounds):
        costs.append(per_message(callback))
        baselines.append(per_message(lambda d: deserialize_message(d, PointCloud2)))
    cost, baseline = min(costs), min(baselines)
    rec.close()
    with BagReader(tmp_path / "bag") as r:
        assert r.topics[graph.SUSPENSION_STATE.name].message_count == 1 + rounds * 2999
    ratio = cost / baseline
    print(
        f"recorder hot path: {cost * 1e6:.2f} us per {len(datas[0])} B message, "
        f"{ratio:.3f} of deserialising it ({baseline * 1e6:.1f} us)"
    )
    assert ratio < 0.5, f"{cost * 1e6:.1f} us per message, {ratio:.2f} x deserialising it"
    rec.destroy_node()


def test_stamps_from_another_clock_are_filed_at_sim_time(tmp_path: Path, ros: None) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock

    rec = Recorder(tmp_path / "bag", [graph.CLOCK.name, graph.DIAGNOSTICS.name])
    pub_node = Node("wall_stamper")
    clock = pub_node.create_publisher(Clock, graph.CLOCK.name, graph.CLOCK.qos)
    diag = pub_node.create_publisher(DiagnosticArray, graph.DIAGNOSTICS.name, graph.LOOP_QOS)
    executor = EventsExecutor()
    for n in (rec, pub_node):
        executor.add_node(n)
    deadline = time.monotonic() + 10.0
    while (
        min(clock.get_subscription_count(), diag.get_subscription_count()) < 1
        and time.monotonic() < deadline
    ):
        spin_for(executor, 0.05)
    clock.publish(Clock(clock=graph.to_time_msg(5 * 10**9)))
    spin_for(executor, 0.3)
    wall = DiagnosticArray()
    wall.header.stamp = pub_node.get_clock().now().to_msg()  # not on sim time
    diag.publish(wall)
    near = DiagnosticArray()
    near.header.stamp = graph.to_time_msg(5 * 10**9 + 40_000_000)
    diag.publish(near)
    spin_for(executor, 0.5)
    executor.shutdown()
    rec.destroy_node()
    pub_node.destroy_node()
    with BagReader(tmp_path / "bag") as r:
        times = [m.log_time_ns for m in r.messages([graph.DIAGNOSTICS.name])]
    assert times == [5 * 10**9, 5 * 10**9 + 40_000_000]
