"""Replay: byte-identical round trip, lockstep what-if, damaged bags and bad filters."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.executors import Executor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2

from regen_graph import graph
from regen_suspension.bag import BagError, BagReader
from regen_suspension.record import Recorder
from regen_suspension.replay import Replayer, road_timing
from support import synthetic_graph as sg
from support.spin import spin_until_done
from support.what_if import bag_energy, what_if

pytestmark = pytest.mark.ros

N_BLOCKS = 150


@pytest.fixture()
def recorded_run(tmp_path: Path, ros: None) -> Path:
    """A bag of the synthetic graph, N_BLOCKS blocks (3 s sim), gain 1."""
    rec = Recorder(tmp_path / "run_a")
    res = sg.run(N_BLOCKS, [rec], settle_s=0.3)
    assert res.blocks == N_BLOCKS
    rec.destroy_node()
    return tmp_path / "run_a"


def payloads(bag: Path) -> dict[str, list[bytes]]:
    with BagReader(bag) as r:
        out: dict[str, list[bytes]] = {}
        for m in r.messages():
            out.setdefault(m.topic, []).append(m.data)
    return out


def spin_for(executor: Executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


def test_whole_bag_replay_is_byte_identical(recorded_run: Path, tmp_path: Path) -> None:
    again = Recorder(tmp_path / "run_b", discover=False)
    executor = EventsExecutor()
    executor.add_node(again)
    spin_for(executor, 0.3)
    replayer = Replayer(recorded_run, rate=15.0)
    executor.add_node(replayer)
    t0 = time.monotonic()
    spin_until_done(executor, replayer, replayer.done, 60.0)
    wall = time.monotonic() - t0
    spin_for(executor, 0.3)
    executor.shutdown()
    res = replayer.result
    replayer.destroy_node()
    again.destroy_node()
    assert res.complete and res.lost == []
    assert res.clock_published == 0  # the bag's own /clock was replayed
    a, b = payloads(recorded_run), payloads(tmp_path / "run_b")
    assert set(a) == set(b) and len(a) == len(graph.ALL_TOPICS)
    for topic in a:
        assert a[topic] == b[topic], topic
    # recorded timing at 15x: 3 s of sim in no less than 0.2 s of wall (paced, not dumped);
    # the upper bound only catches a replay that ignores the rate, not a loaded machine
    assert 3.0 / 15.0 * 0.9 < res.wall_s < 3.0
    assert wall >= res.wall_s


def test_road_replay_in_lockstep_reruns_the_graph(recorded_run: Path, tmp_path: Path) -> None:
    assert road_timing(recorded_run) == (N_BLOCKS, sg.BLOCK_NS)
    nodes = sg.graph_nodes(gain=1.0)
    same = what_if(recorded_run, nodes, record_to=tmp_path / "same")
    for n in nodes:
        n.destroy_node()
    nodes = sg.graph_nodes(gain=2.0)
    other = what_if(recorded_run, nodes, record_to=tmp_path / "other")
    for n in nodes:
        n.destroy_node()
    assert same.complete and other.complete
    assert same.acked_blocks == N_BLOCKS == other.acked_blocks
    assert same.published == {graph.ROAD_PROFILE.name: N_BLOCKS}
    assert same.clock_published == N_BLOCKS  # /clock from the car's progress

    a, s, o = payloads(recorded_run), payloads(tmp_path / "same"), payloads(tmp_path / "other")
    assert s[graph.ROAD_PROFILE.name] == a[graph.ROAD_PROFILE.name]  # the recorded road

    def states(p: dict[str, list[bytes]]) -> list[list[float]]:
        return [
            graph.unpack_block(deserialize_message(d, PointCloud2)).data.ravel().tolist()
            for d in p[graph.SUSPENSION_STATE.name]
        ]

    assert states(s) == states(a)  # same controller: the same run again
    assert states(o) != states(a)  # the what-if changes the motion
    clock = [
        graph.from_time_msg(deserialize_message(d, graph.CLOCK.msg_type).clock)
        for d in s[graph.CLOCK.name]
    ]
    assert clock == [(k + 1) * sg.BLOCK_NS for k in range(N_BLOCKS)]

    ea, es, eo = (bag_energy(p) for p in (recorded_run, tmp_path / "same", tmp_path / "other"))
    assert es.harvested_energy_j == pytest.approx(ea.harvested_energy_j, rel=1e-12)
    assert eo.harvested_energy_j > 1.5 * ea.harvested_energy_j
    assert ea.converter_records == N_BLOCKS and ea.state_samples == N_BLOCKS * sg.SAMPLES
    print(
        f"what-if energies: recorded {ea.harvested_energy_j:.3f} J, replayed with the same "
        f"controller {es.harvested_energy_j:.3f} J, with gain 2 {eo.harvested_energy_j:.3f} J"
    )


def test_lockstep_without_a_car_stalls_with_a_reason(recorded_run: Path) -> None:
    replayer = Replayer(
        recorded_run, [graph.ROAD_PROFILE.name], lockstep=True, stall_timeout_s=1.0
    )
    executor = EventsExecutor()
    executor.add_node(replayer)
    spin_until_done(executor, replayer, replayer.done, 30.0)
    executor.shutdown()
    res = replayer.result
    replayer.destroy_node()
    assert not res.complete and res.error is not None and "has not answered" in res.error
    # The road topic is volatile: nothing goes out before the car has subscribed (blocks
    # 0..W-1 sent to nobody were lost), and the wait for it is the stall timeout.
    assert "quarter_car_node has not subscribed to /road/profile" in res.error
    assert res.published == {}


def test_bad_options_and_filters(recorded_run: Path, tmp_path: Path) -> None:
    with pytest.raises(BagError) as exc:
        Replayer(recorded_run, ["/road/profile", "/no/such"])
    assert "/no/such" in str(exc.value) and "/suspension/state" in str(exc.value)
    with pytest.raises(BagError, match="leave /suspension/state out"):
        Replayer(recorded_run, lockstep=True)
    with pytest.raises(BagError, match="must be replayed"):
        Replayer(recorded_run, ["/converter/state"], lockstep=True)
    with pytest.raises(BagError, match="rate"):
        Replayer(recorded_run, rate=0.0)
    with pytest.raises(BagError, match="does not exist"):
        Replayer(tmp_path / "nope")


def replay_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "regen_suspension.replay", *args]


def test_cli_errors_name_the_problem(recorded_run: Path, tmp_path: Path) -> None:
    res = subprocess.run(
        replay_cmd(str(recorded_run), "--topics", "/road/profile,/nope"),
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1
    assert "/nope" in res.stderr and "it has:" in res.stderr and "/battery/state" in res.stderr
    res = subprocess.run(
        replay_cmd(str(tmp_path / "missing")),
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1 and "does not exist" in res.stderr
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"this is no mcap file at all")
    res = subprocess.run(
        replay_cmd(str(junk)), check=False, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 1 and "not an MCAP file" in res.stderr


def test_truncated_bag_replays_what_is_readable(recorded_run: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut"
    shutil.copytree(recorded_run, cut)
    (cut / "metadata.yaml").unlink()
    mcap = next(cut.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 2 // 3])  # as if the recorder had been killed
    with BagReader(cut) as r:
        readable = {t: i.message_count for t, i in r.topics.items()}
    assert 0 < readable[graph.SUSPENSION_STATE.name] < N_BLOCKS

    listener = Recorder(tmp_path / "heard", discover=False)
    executor = EventsExecutor()
    executor.add_node(listener)
    spin_for(executor, 0.3)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen(
        replay_cmd(str(cut), "--rate", "20", "--wait-subscribers", "5"),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    out, err = proc.communicate(timeout=10)
    spin_for(executor, 0.3)
    executor.shutdown()
    listener.destroy_node()
    assert proc.returncode == 0, err
    assert "cut inside" in err and "replaying what is readable" in err  # said before replaying
    assert "lost:" in out
    heard = payloads(tmp_path / "heard")
    for topic, n in readable.items():
        assert len(heard.get(topic, [])) == n, topic


def test_rate_replay_of_a_topic_subset_makes_its_own_clock(recorded_run: Path) -> None:
    got: list[int] = []

    def on_clock(m: Clock) -> None:
        got.append(graph.from_time_msg(m.clock))

    listener = Node("clock_listener")
    listener.create_subscription(Clock, graph.CLOCK.name, on_clock, graph.CLOCK.qos)
    conv: list[bytes] = []
    listener.create_subscription(
        JointState, graph.CONVERTER_STATE.name, conv.append, graph.LOOP_QOS, raw=True
    )
    executor = EventsExecutor()
    executor.add_node(listener)
    spin_for(executor, 0.3)
    replayer = Replayer(recorded_run, [graph.CONVERTER_STATE.name], rate=20.0)
    executor.add_node(replayer)
    spin_until_done(executor, replayer, replayer.done, 60.0)
    spin_for(executor, 0.3)
    executor.shutdown()
    res = replayer.result
    replayer.destroy_node()
    listener.destroy_node()
    assert res.published == {graph.CONVERTER_STATE.name: N_BLOCKS}
    assert len(conv) == N_BLOCKS
    assert got == [k * sg.BLOCK_NS for k in range(N_BLOCKS)]  # one tick per message time
