"""The publishers' tap (``simulate --recorder inline`` in a composed run): a recorder in the
publishing process takes the bytes from the publishers, not through a DDS take, and its bag
holds exactly what a subscriber received."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
import rclpy

from regen_graph import graph
from regen_graph.node_support import TappedPublisher, install_tap, publisher
from regen_suspension.bag import BagReader
from regen_suspension.record import Recorder
from support import synthetic_graph as sg

pytestmark = pytest.mark.ros


def test_a_tapped_recorder_records_what_a_subscriber_receives(tmp_path: Path, ros: None) -> None:
    """Every contract topic tapped, messages and serialised bytes alike: the bag holds, topic
    by topic, the bytes a DDS subscriber received, in its order; the recorder subscribed to
    none of them."""
    names = frozenset(t.name for t in graph.ALL_TOPICS)
    rec = Recorder(tmp_path / "bag", tapped=names)
    install_tap(rec.tap())
    try:
        dds = sg.Listener()
        res = sg.run(150, [dds, rec])
    finally:
        install_tap(None)
    assert res.blocks == 150
    assert not {s.topic_name for s in rec.subscriptions} & names
    rec.close()
    with BagReader(tmp_path / "bag") as r:
        sg.assert_recorded_as_received(r, dds, 150)
        qos = r.topics[graph.SUSPENSION_STATE.name].offered_qos_profiles[0]
    assert qos["reliability"] == "reliable" and qos["durability"] == "volatile"


def test_only_the_tapped_topics_publishers_are_tapped(tmp_path: Path, ros: None) -> None:
    rec = Recorder(tmp_path / "bag", tapped={graph.ROAD_PROFILE.name})
    node = rclpy.create_node("a_publisher")
    install_tap(rec.tap())
    try:
        road = publisher(node, graph.ROAD_PROFILE)
        state = publisher(node, graph.SUSPENSION_STATE)
    finally:
        install_tap(None)
    later = publisher(node, graph.ROAD_PROFILE)  # made after the tap was removed
    assert isinstance(road, TappedPublisher) and road.topic_name == "/road/profile"
    assert not isinstance(state, TappedPublisher) and not isinstance(later, TappedPublisher)
    data = graph.encode_block(
        0, 1_000_000, graph.ROAD_CHANNELS, np.zeros((50, len(graph.ROAD_CHANNELS)))
    )
    road.publish(data)  # recorded at once: nothing spins
    assert rec.message_counts == {graph.ROAD_PROFILE.name: 1}
    rec.close()
    node.destroy_node()


def _bag_topics(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    with BagReader(bag) as r:
        assert r.complete and r.problems == []
        return {
            name: [(m.log_time_ns, m.data) for m in r.messages([name])]
            for name in sorted(r.topics)
            if name != graph.DIAGNOSTICS.name  # (wall-time counters)
        }


def test_simulate_inline_bags_equal_the_subscribed_recorders(
    install_dir: Path, tmp_path: Path
) -> None:
    """The installed simulate, composed: ``--recorder inline`` (tapped) and ``subscribed``
    (every topic through DDS) record the same messages at the same stamps."""
    exe = install_dir / "regen_suspension" / "lib" / "regen_suspension" / "simulate"
    bags = {}
    for place in ("inline", "subscribed"):
        bags[place] = tmp_path / place
        cmd = [str(exe), "--quiet", "--duration", "10", "--recorder", place]
        cmd += ["--namespace", "/tap_check"]  # (the frame ids name it)
        cmd += ["--record", str(bags[place]), "--out", str(tmp_path / f"out_{place}")]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
        assert res.returncode == 0, res.stderr[-3000:]
    inline, subscribed = _bag_topics(bags["inline"]), _bag_topics(bags["subscribed"])
    assert inline.keys() == subscribed.keys()
    for name in inline:
        assert inline[name] == subscribed[name], name
    assert len(inline[graph.ROAD_PROFILE.name]) == 200
