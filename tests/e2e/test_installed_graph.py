"""The installed executables as separate processes, as ``ros2 run`` starts them (issue 5)."""

from __future__ import annotations

import itertools
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from regen_graph import graph

pytestmark = [pytest.mark.e2e, pytest.mark.ros]

NODES = ("boost_converter_node", "harvest_controller", "quarter_car_node", "road_profile_node")


def _type_name(msg_type: type) -> str:
    module = msg_type.__module__.split(".")[0]
    return f"{module}/msg/{msg_type.__name__}"


def test_installed_nodes_as_processes(install_dir: Path, tmp_path: Path) -> None:
    from road_profile_node.config import RoadConfig

    rate = RoadConfig().exchange_rate_hz  # the nodes' defaults: no params file but this one
    block_ns = round(1e9 / rate)
    want = int(5 * rate)  # five simulated seconds of blocks
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    params = tmp_path / "run.yaml"
    params.write_text("road_profile_node:\n  ros__parameters:\n    duration: 0.0\n")
    procs = [
        subprocess.Popen(
            [str(install_dir / n / "lib" / n / n), "--ros-args", "--params-file", str(params)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for n in NODES
    ]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("e2e_probe", context=context)
    counts: dict[str, int] = {}
    stamps: dict[str, list[int]] = {}
    for t in (graph.SUSPENSION_STATE, graph.ROAD_PROFILE, graph.BATTERY_STATE, graph.CLOCK):

        def cb(msg, name=t.name) -> None:
            counts[name] = counts.get(name, 0) + 1
            stamp = msg.clock if name == graph.CLOCK.name else msg.header.stamp
            stamps.setdefault(name, []).append(graph.from_time_msg(stamp))

        node.create_subscription(t.msg_type, t.name, cb, t.qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 60.0

        # State blocks also arrive from the transient-local history at once; /clock is
        # volatile, so wait for live ones too. The battery state of block N is published
        # only after the converter has taken state block N, so it lags: wait for every
        # stream asserted on below, not just the first.
        def enough() -> bool:
            return (
                counts.get(graph.SUSPENSION_STATE.name, 0) >= want
                and counts.get(graph.BATTERY_STATE.name, 0) >= want
                and counts.get(graph.CLOCK.name, 0) >= 5
            )

        # Discovery may list a publisher after its messages arrived (a loaded machine):
        # wait for every topic of the contract too before asserting on them.
        def discovered() -> bool:
            found = dict(node.get_topic_names_and_types())
            return all(t.name in found for t in graph.ALL_TOPICS)

        while time.monotonic() < deadline and not (enough() and discovered()):
            executor.spin_once(timeout_sec=0.1)
        assert all(p.poll() is None for p in procs), [p.communicate()[1] for p in procs]
        # Topics and types as the contract says.
        found = dict(node.get_topic_names_and_types())
        for t in graph.ALL_TOPICS:
            assert t.name in found, t.name
            assert _type_name(t.msg_type) in found[t.name], (t.name, found[t.name])
        # Rates, in sim time: one state block per exchange period, evenly stamped.
        state = stamps[graph.SUSPENSION_STATE.name]
        assert len(state) >= want
        steps = {b - a for a, b in itertools.pairwise(state)}
        assert steps == {block_ns}
        assert stamps[graph.CLOCK.name][-1] >= state[0]
        assert counts[graph.BATTERY_STATE.name] >= want
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        errors = []
        for p in procs:
            _, err = p.communicate(timeout=30)
            if p.returncode != 0 or "Traceback" in err:
                errors.append((p.args[0], p.returncode, err[-2000:]))
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert errors == []


def test_simulate_multiprocess_summary_json(install_dir: Path, tmp_path: Path) -> None:
    import json

    exe = install_dir / "regen_suspension" / "lib" / "regen_suspension" / "simulate"
    out = tmp_path / "summary.json"
    res = subprocess.run(
        [
            str(exe),
            "--processes",
            "multi",
            "--duration",
            "5",
            "--quiet",
            "--summary-json",
            str(out),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["messages_dropped"] == 0
    assert data["sim_time_s"] == pytest.approx(5.0)
    assert data["processes"] == "multi"
    assert "mean damper power" in res.stdout


def test_simulate_rejects_a_bad_parameter_with_its_name(install_dir: Path, tmp_path: Path) -> None:
    exe = install_dir / "regen_suspension" / "lib" / "regen_suspension" / "simulate"
    res = subprocess.run(
        [
            str(exe),
            "--duration",
            "2",
            "--quiet",
            "--out",
            str(tmp_path),
            "--set",
            "boost_converter_node.battery_capacity_ah=-3.0",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode != 0
    assert "battery_capacity_ah" in res.stderr and "-3" in res.stderr


@pytest.mark.parametrize("processes", ["composed", "multi"])
def test_ctrl_c_ends_simulate_with_the_summary_so_far_and_a_whole_bag(
    install_dir: Path, tmp_path: Path, processes: str
) -> None:
    """Ctrl-C in the middle of a long run: exit 130, no traceback in any process, the
    summary of what was simulated, and a bag that holds every state block of it."""
    import os
    import re
    import threading

    from regen_suspension.bag import BagReader

    exe = install_dir / "regen_suspension" / "lib" / "regen_suspension" / "simulate"
    bag = tmp_path / "bag"
    proc = subprocess.Popen(
        [str(exe), "--processes", processes, "--duration", "600", "--record", str(bag)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # a process group of its own, as a terminal gives it
    )
    err: list[str] = []
    running = threading.Event()

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            err.append(line)
            if "[simulate]" in line and "%" in line:  # progress: the loop runs
                running.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    try:
        assert running.wait(120), "".join(err)[-3000:]
        os.killpg(proc.pid, signal.SIGINT)  # the terminal signals the whole group
        proc.wait(timeout=60)
        assert proc.stdout is not None
        out = proc.stdout.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    reader.join(timeout=10)
    stderr = "".join(err)
    assert proc.returncode == 130, stderr[-3000:]
    assert "Traceback" not in stderr, stderr[-3000:]
    assert "interrupted after" in stderr
    sim_s = float(re.search(r"sim time\s+([0-9.]+) s", out).group(1))
    assert 0.0 < sim_s < 600.0
    with BagReader(bag) as r:
        r.verify()
        assert r.problems == []
        n_state = r.topics[graph.SUSPENSION_STATE.name].message_count
    # The recorder lives in the simulate process beside the summary: it kept every block
    # the summary counted (it may have taken one more or one fewer at the stop).
    assert abs(n_state - round(sim_s * 20.0)) <= 2, (n_state, sim_s)


def test_a_refused_block_ends_the_road_process_with_its_error(
    install_dir: Path, tmp_path: Path
) -> None:
    """The four installed nodes as processes (as ``ros2 run`` starts them), a 600 s run: a
    second publisher on the car's state from block 20 on (it injects a NaN block 40) is
    refused by the controller and the converter, which say so on /diagnostics, and the
    road, which owns the run, ends at once with exit code 1 and that error (not at the end
    of the run, and not stalled)."""
    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from regen_graph.cdr import read_stamp
    from regen_graph.node_support import UNNAMED, missing_subscribers
    from road_profile_node.config import RoadConfig

    timing = RoadConfig().timing
    procs = {
        n: subprocess.Popen(
            [str(install_dir / n / "lib" / n / n), "--ros-args", "-p", "duration:=600.0"]
            if n == "road_profile_node"
            else [str(install_dir / n / "lib" / n / n)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for n in NODES
    }
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("e2e_poison", context=context)
    seen: list[int] = []
    node.create_subscription(
        graph.SUSPENSION_STATE.msg_type,
        graph.SUSPENSION_STATE.name,
        lambda raw: seen.append(read_stamp(raw)),  # the poison too: only the stamps
        graph.SUSPENSION_STATE.qos,
        raw=True,
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    road = procs["road_profile_node"]
    try:
        deadline = time.monotonic() + 120.0
        while (not seen or max(seen) < 20 * timing.block_ns) and time.monotonic() < deadline:
            assert road.poll() is None, road.communicate()[1]
            executor.spin_once(timeout_sec=0.1)
        # A second publisher on the car's topic, from block 20 on (one there from the start
        # is refused at the first block): matched, it sends one NaN block.
        pub = node.create_publisher(
            graph.SUSPENSION_STATE.msg_type,
            graph.SUSPENSION_STATE.name,
            graph.SUSPENSION_STATE.qos,
        )
        readers = ["harvest_controller", "boost_converter_node"]
        while missing_subscribers(node, pub, readers) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        bad = np.full((timing.samples, len(graph.STATE_CHANNELS)), np.nan)
        pub.publish(
            graph.pack_block(40 * timing.block_ns, timing.dt_ns, graph.STATE_CHANNELS, bad)
        )
        while road.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        _, err = road.communicate(timeout=30)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            p.communicate(timeout=30)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert road.returncode == 1, err[-3000:]
    # Refused at the first state block after the second publisher appeared (block 20 on),
    # named with the first (one publisher per input); a NaN block from the car's own
    # publisher: tests/integration/test_lockstep_live.py. Which block that is depends on
    # how soon the controller hears of the publisher: the graph runs at some 40x real time
    # (800 blocks a wall second), and discovery takes from milliseconds to a second on a
    # loaded machine; so the bound is the run's first half, not its 600 s end.
    found = re.search(r"refused /suspension/state block (\d+) ", err)
    assert found is not None and 20 <= int(found.group(1)) < 6000, err[-3000:]
    assert "2 publishers on /suspension/state: " in err, err[-3000:]
    # the stranger by name, or as not named yet when it is refused at its first block
    assert "/e2e_poison, /quarter_car_node" in err or f"/quarter_car_node, {UNNAMED}" in err
    assert "Traceback" not in err
    # It ended then, not at the end of the run.
    last_block = 600 * round(RoadConfig().exchange_rate_hz) - 1
    assert "done:" not in err and max(seen) < last_block * timing.block_ns
