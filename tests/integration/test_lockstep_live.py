"""The lockstep validates what it accepts, in a live graph (issue 15's reproductions).

The four nodes in one context, over real DDS. A forged message goes out through a node's
own publisher (one publisher on the topic: only the lockstep can refuse it) or through a
second one (refused for that, naming both). Each ends the run at once with an error that
names the node, the topic and the block, is counted in /diagnostics, and is never an ack.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from rclpy.qos import QoSCompatibility, QoSProfile, qos_check_compatible

from regen_graph import graph

pytestmark = pytest.mark.ros


@pytest.fixture()
def start(ros_context: Any) -> Iterator[Callable[..., dict[str, Any]]]:
    """Builds the graph (road parameters as keywords) and spins it on a thread."""
    from rclpy.executors import SingleThreadedExecutor

    from boost_converter_node.node import BoostConverterNode
    from harvest_controller.node import HarvestControllerNode
    from quarter_car_node.node import QuarterCarNode
    from road_profile_node.node import RoadProfileNode

    made: list[Any] = []
    executor = SingleThreadedExecutor(context=ros_context)

    def build(**road: Any) -> dict[str, Any]:
        overrides = [Parameter(k, value=v) for k, v in road.items()]
        nodes = {
            "converter": BoostConverterNode(context=ros_context),
            "controller": HarvestControllerNode(context=ros_context),
            "car": QuarterCarNode(context=ros_context),
            "road": RoadProfileNode(context=ros_context, parameter_overrides=overrides),
        }
        for n in nodes.values():
            made.append(n)
            executor.add_node(n)
        nodes["executor"] = executor
        return nodes

    yield build
    executor.shutdown()
    for n in made:
        n.destroy_node()


def spin_until(executor: Any, done: Callable[[], bool], timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < end, "timed out"
        executor.spin_once(timeout_sec=0.05)


def ended(road: Any) -> str:
    assert road.done.done()
    error = road.done.result()
    assert error is not None, "the run completed"
    return str(error)


def state_block(k: int, value: float = 0.0, samples: int = 50) -> bytes:
    data = np.full((samples, len(graph.STATE_CHANNELS)), value)
    return graph.encode_block(k * 50_000_000, 1_000_000, graph.STATE_CHANNELS, data)


def test_a_state_block_with_a_future_stamp_is_refused_and_never_acked(start: Any) -> None:
    """Issue 15: one forged /suspension/state block with a future stamp stopped a 120 s
    run at 95.9 % (it was taken as the ack of a block the loop had not computed)."""
    g = start(duration=600.0)
    road, ex = g["road"], g["executor"]
    spin_until(ex, lambda: g["car"].stage.next_block >= 20)
    g["car"]._state_pub.pub.publish(state_block(2000))  # the car's own publisher
    spin_until(ex, road.done.done)
    error = ended(road)
    assert "refused /suspension/state block 2000 (t = 100.000 s): ahead of the loop" in error
    assert road.stage.window.acked < 2000 and road.stage.window.sent < 200
    for node in (g["controller"], g["converter"]):
        assert node.health.counters["messages_refused"] == 1
        assert node.health.status().level == DiagnosticStatus.ERROR  # on /diagnostics


def test_a_nan_state_block_is_refused_and_no_ack_follows_it(start: Any) -> None:
    """Issue 15: a NaN state block was rejected by its consumers, but the road still took
    its stamp as an ack. The ack is the converter's law, which a refused block never gets."""
    g = start(duration=600.0)
    road, ex = g["road"], g["executor"]
    spin_until(ex, lambda: g["car"].stage.next_block >= 20)
    acked = road.stage.window.acked
    k = g["car"].stage.next_block + 5
    g["car"]._state_pub.pub.publish(state_block(k, np.nan))
    spin_until(ex, road.done.done)
    assert "non-finite values in channels" in ended(road)
    assert road.stage.window.acked < k  # only blocks the consumers took were acked
    assert road.stage.window.acked >= acked
    assert g["converter"].health.counters["messages_refused"] == 1


def test_a_short_road_block_at_a_future_stamp_is_refused_in_a_paced_run(start: Any) -> None:
    """Issue 15: one 10-sample road block at a future stamp stalled a paced run."""
    g = start(duration=600.0, time_mode="paced", rate_factor=20.0)
    road, ex = g["road"], g["executor"]
    spin_until(ex, lambda: g["car"].stage.next_block >= 5)
    samples = np.zeros((10, len(graph.ROAD_CHANNELS)))
    g["road"]._road_pub.pub.publish(
        graph.encode_block(300 * 50_000_000, 1_000_000, graph.ROAD_CHANNELS, samples)
    )
    spin_until(ex, road.done.done)
    error = ended(road)
    assert "quarter_car_node refused /road/profile" in error
    assert "10 samples of 1000000 ns, the run's blocks have 50 of 1000000 ns" in error


def test_a_second_road_publisher_is_refused_naming_both(start: Any, ros_context: Any) -> None:
    """Issue 15: a second road publisher gave 24.55 s simulated for a 20 s run."""
    from rclpy.node import Node

    g = start(duration=600.0)
    road, ex = g["road"], g["executor"]
    spin_until(ex, lambda: g["car"].stage.next_block >= 10)
    stray = Node("stray_road", context=ros_context)
    ex.add_node(stray)
    pub = stray.create_publisher(graph.ROAD_PROFILE.msg_type, graph.ROAD_PROFILE.name, 10)
    spin_until(ex, lambda: pub.get_subscription_count() > 0)
    k = road.stage.window.sent  # the next block the car takes: a valid one
    samples = np.zeros((50, len(graph.ROAD_CHANNELS)))
    pub.publish(graph.encode_block(k * 50_000_000, 1_000_000, graph.ROAD_CHANNELS, samples))
    try:
        spin_until(ex, road.done.done)
    finally:
        ex.remove_node(stray)
        stray.destroy_node()
    error = ended(road)
    assert "quarter_car_node refused /road/profile" in error
    assert "2 publishers on /road/profile: /road_profile_node, /stray_road" in error


@pytest.mark.parametrize(
    "topic",
    [t for t in graph.ALL_TOPICS if t.held and t.subscribers],
    ids=lambda t: t.name,
)
def test_a_publisher_with_the_default_qos_matches_every_input(topic: graph.Topic) -> None:
    """Issue 11: ``ros2 topic pub`` (reliable, volatile, depth 10) matched no input."""
    compatible, reason = qos_check_compatible(QoSProfile(depth=10), topic.qos)
    # ERROR before (a transient-local reader takes no volatile writer); WARNING only for
    # the system-default liveliness both sides leave to the middleware
    assert compatible != QoSCompatibility.ERROR, reason


def test_a_recorder_in_the_flow_control_holds_the_road_until_it_reports(
    start: Any, ros_context: Any
) -> None:
    """A recorder outside the lockstep that falls behind slows the run instead of losing
    messages: with recorder_lag_blocks = R the road sends no block more than R beyond the
    progress reported on record/progress; a released recorder (a full disk) holds it no
    longer."""
    from rclpy.node import Node

    lag = 5
    g = start(duration=600.0, recorder_lag_blocks=lag)
    road, ex = g["road"], g["executor"]
    reporter = Node(graph.RECORDER, context=ros_context)
    topic = graph.RECORD_PROGRESS
    pub = reporter.create_publisher(topic.msg_type, topic.relative, topic.qos)
    ex.add_node(reporter)
    window = road.stage.window
    # Nothing reported: the road sends R blocks, the loop takes them, then it waits.
    spin_until(ex, lambda: window.acked + 1 == lag)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert window.sent == lag and window.held_by_follower
    assert road.health.counters.get("waits_for_recorder", 0) >= 1
    pub.publish(graph.encode_clock(9 * 50_000_000))  # it has recorded through block 9
    spin_until(ex, lambda: window.acked + 1 == 10 + lag)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert window.sent == 10 + lag and not road.done.done()
    pub.publish(graph.encode_clock(graph.RECORD_RELEASED_NS))  # it stopped recording
    spin_until(ex, lambda: window.sent > 100)
    assert not window.held_by_follower
    ex.remove_node(reporter)
    reporter.destroy_node()
