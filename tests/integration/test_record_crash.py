"""Crash safety: SIGKILL the ``record`` process mid-run, then ``record --recover``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.duration import Duration
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

from regen_graph import graph
from regen_suspension.bag import NS_PER_S, BagReader
from support import synthetic_graph as sg

pytestmark = pytest.mark.ros

TOPICS = (graph.ROAD_PROFILE, graph.CONVERTER_STATE, graph.CLOCK)


def same_cdr(a: bytes, b: bytes) -> bool:
    """Equal CDR messages. Fast DDS pads a payload that crosses processes to a multiple of
    4 bytes, which one delivered in-process (the tap here) is not."""
    short, long = sorted((a, b), key=len)
    pad = len(long) - len(short)
    return long.startswith(short) and pad < 4 and long[len(short) :] == bytes(pad)


def record_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "regen_suspension.record", *args]


def test_sigkill_then_recover_keeps_all_but_the_last_second(tmp_path: Path, ros: None) -> None:
    bag = tmp_path / "crash"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    topics = ",".join(t.name for t in TOPICS)
    proc = subprocess.Popen(
        record_cmd("--out", str(bag), "--topics", topics),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    node = Node("crash_publisher")
    pubs = {t.name: node.create_publisher(t.msg_type, t.name, t.qos) for t in TOPICS}
    tap: dict[str, list[bytes]] = {t.name: [] for t in TOPICS}
    for t in TOPICS:  # what DDS delivered, to compare the recovered bytes with
        deep = QoSProfile(depth=10_000, reliability=t.qos.reliability, durability=t.qos.durability)
        node.create_subscription(t.msg_type, t.name, tap[t.name].append, deep, raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        # Matched in DDS on our side: the tap here and the recorder there.
        while any(pubs[t.name].get_subscription_count() < 2 for t in TOPICS):
            assert proc.poll() is None, proc.communicate()[1].decode()
            assert time.monotonic() < deadline, "the recorder never subscribed"
            executor.spin_once(timeout_sec=0.05)
        # 10x real time: one 20 ms block every 2 ms, so a second of sim time is 0.1 s wall
        # (the recorder's wall-clock flush, every 1 s, cannot be what saves the data)
        n_blocks = 300
        killed_after = 230
        t0 = time.monotonic()
        for k in range(n_blocks):
            stamp = k * sg.BLOCK_NS
            pubs[graph.ROAD_PROFILE.name].publish(
                graph.pack_block(stamp, sg.DT_NS, graph.ROAD_CHANNELS, sg.road_samples(k))
            )
            pubs[graph.CONVERTER_STATE.name].publish(
                graph.pack_record(
                    stamp, graph.CONVERTER_CHANNELS, [float(k)] * len(graph.CONVERTER_CHANNELS)
                )
            )
            pubs[graph.CLOCK.name].publish(Clock(clock=graph.to_time_msg(stamp + sg.BLOCK_NS)))
            for _ in range(3):
                executor.spin_once(timeout_sec=0)
            if k == 0:
                # ... and on the recorder's: its readers acknowledge only once they have
                # matched our writers, which can come later than our side's match.
                for t in TOPICS:
                    assert pubs[t.name].wait_for_all_acked(Duration(seconds=30)), t.name
                t0 = time.monotonic() - 0.002
            if k == killed_after:
                proc.send_signal(signal.SIGKILL)
                kill_sim_ns = stamp
            delay = t0 + (k + 1) * 0.002 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        proc.wait(timeout=10)
        assert proc.returncode == -signal.SIGKILL
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.shutdown()
        node.destroy_node()

    # the killed recorder left an .mcap without summary and no metadata.yaml
    assert not (bag / "metadata.yaml").exists()
    with BagReader(bag) as r:
        assert not r.complete
        readable = r.message_count
    assert readable > 0

    res = subprocess.run(
        record_cmd("--recover", str(bag)),
        env=env,
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert "recovered" in res.stdout and "lost:" in res.stdout

    limit = kill_sim_ns - 1 * NS_PER_S  # everything up to one second of sim before the kill
    with BagReader(bag) as r:
        assert r.complete and r.problems == []
        assert (bag / "metadata.yaml").exists()
        for t in TOPICS:
            msgs = list(r.messages([t.name]))
            sent = tap[t.name][: len(msgs)]
            assert len(sent) == len(msgs)
            for m, s in zip(msgs, sent, strict=True):
                assert same_cdr(m.data, s), f"{t.name}: not the bytes that were published"
            if t is graph.CLOCK:
                stamps = [m.log_time_ns - sg.BLOCK_NS for m in msgs]
            else:
                stamps = [m.log_time_ns for m in msgs]
            assert stamps == [k * sg.BLOCK_NS for k in range(len(msgs))], t.name
            kept_ns = stamps[-1]
            assert kept_ns >= limit, (
                f"{t.name}: kept up to {kept_ns / 1e9:.2f} s, killed at {kill_sim_ns / 1e9:.2f} s"
            )
            assert len(msgs) < n_blocks  # what came after the kill is not there
            print(
                f"{t.name}: {len(msgs)} messages kept, up to {kept_ns / 1e9:.2f} s sim; "
                f"killed at {kill_sim_ns / 1e9:.2f} s (lost {(kill_sim_ns - kept_ns) / 1e9:.2f} s)"
            )
        assert r.topics[graph.ROAD_PROFILE.name].msg_type == "sensor_msgs/msg/PointCloud2"
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as ar:
        assert {c.topic for c in ar.connections} == {t.name for t in TOPICS}
        for conn, _t, raw in ar.messages():
            ar.deserialize(raw, conn.msgtype)


def test_record_cli_refuses_an_existing_bag(tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "file").write_text("x")
    res = subprocess.run(
        record_cmd("--out", str(tmp_path / "taken")),
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1
    assert "not empty" in res.stderr
    res = subprocess.run(
        record_cmd("--recover", str(tmp_path / "missing")),
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1 and "does not exist" in res.stderr
    res = subprocess.run(
        record_cmd("--flush-period", "3"),
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and "flush_period_s" in res.stderr
