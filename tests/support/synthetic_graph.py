"""A stand-in for the four nodes: the contract's topics, sizes and lockstep, no physics.

For testing what sits beside the graph (recorder, replay, Rerun bridge) without depending
on the physics. Every topic of :mod:`regen_graph.graph` is published with its type and
QoS and realistic sizes (20-sample blocks at 50 blocks per sim second), and the loop runs
the graph's lockstep (:mod:`regen_graph.lockstep`). The nodes have the contract's names, so
that what waits for the loop's consumers by name (the replayer in lockstep) finds them:

    road k and law k → car: state k, IMUs → controller: command k+1 (mode, roughness)
    → converter: law k+1, converter state k, battery at t_k+1 → car ... and the road's ack

The road sends block k+W once law k+1 has arrived and publishes ``/clock`` = (k+1)·T
then. The values are simple deterministic functions of the road and of the controller's
``gain`` (the "preference" of a what-if), so a replayed road reproduces every payload byte
for byte with the same gain and changes the energy with another.

``cd tests && python -m support.synthetic_graph --blocks 1500`` prints the real-time factor;
``--record DIR`` adds the recorder in this process, ``--recorder-process DIR`` runs
``record`` as a separate process, for the recorder's cost on the lockstep.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import String

from regen_graph import graph
from regen_graph.lockstep import BlockGrid, Join, SendWindow
from regen_graph.node_support import publisher, subscription
from support.spin import spin_until_done

PHYSICS_RATE_HZ = 1000.0
EXCHANGE_RATE_HZ = 50.0
DT_NS = round(1e9 / PHYSICS_RATE_HZ)
SAMPLES = round(PHYSICS_RATE_HZ / EXCHANGE_RATE_HZ)
BLOCK_NS = DT_NS * SAMPLES
LOOKAHEAD = 2
GRID = BlockGrid(BLOCK_NS)


class Listener(Node):
    """The serialized bytes of every contract topic as they arrived, by topic."""

    def __init__(self) -> None:
        super().__init__("test_listener")
        self.raw: dict[str, list[bytes]] = {t.name: [] for t in graph.ALL_TOPICS}
        for t in graph.ALL_TOPICS:
            self.create_subscription(
                t.msg_type, t.relative, self.raw[t.name].append, t.qos, raw=True
            )


def assert_recorded_as_received(reader: Any, listener: Listener, n_blocks: int) -> None:
    """The bag (an open ``BagReader``) holds, topic by topic, the bytes ``listener``
    received, in its order: whole, one state a block and one ``/clock`` more."""
    assert reader.complete and reader.problems == []
    for topic, sent in listener.raw.items():
        got = [m.data for m in reader.messages([topic])] if topic in reader.topics else []
        assert got == sent, topic  # same bytes, same order
    assert reader.topics[graph.SUSPENSION_STATE.name].message_count == n_blocks
    assert reader.topics[graph.CLOCK.name].message_count == n_blocks + 1


def road_samples(k: int) -> np.ndarray:
    """Road block k (shape SAMPLES × ROAD_CHANNELS): a deterministic pseudo-random road."""
    i = np.arange(k * SAMPLES + 1, (k + 1) * SAMPLES + 1, dtype=np.float64)
    t = i * DT_NS * 1e-9
    elev = 0.01 * np.sin(2 * math.pi * 1.3 * t) + 0.004 * np.sin(2 * math.pi * 7.1 * t + 0.3)
    rate = np.gradient(elev, DT_NS * 1e-9)
    speed = np.full_like(t, 16.6667)
    return np.column_stack([elev, rate, rate / speed, speed * t, speed])


def _diag(node: Node, stamp_ns: int, counters: dict[str, int]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = graph.to_time_msg(stamp_ns)
    msg.status = [
        DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=node.get_fully_qualified_name(),
            message="ok",
            hardware_id="synthetic",
            values=[KeyValue(key=k, value=str(v)) for k, v in sorted(counters.items())],
        )
    ]
    return msg


class SyntheticRoad(Node):
    """The road: lockstep blocks ``W`` ahead of the loop (acks: the laws), and ``/clock``.

    Args:
        n_blocks: Blocks of the run.
        lookahead: W.
        **kwargs: Passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, n_blocks: int, lookahead: int = LOOKAHEAD, **kwargs: object) -> None:
        super().__init__("road_profile_node", **kwargs)  # type: ignore[arg-type]
        self.n_blocks = n_blocks
        self.window = SendWindow(lookahead, n_blocks)
        self.done: Future = Future()
        self._pub = publisher(self, graph.ROAD_PROFILE)
        self._clock_pub = publisher(self, graph.CLOCK)
        self._diag = publisher(self, graph.DIAGNOSTICS)
        subscription(self, graph.ACTUATOR_LAW, self._on_law, raw=True)
        self.started = False

    def start(self) -> None:
        """Send the first W blocks and /clock = 0."""
        self.started = True
        self._clock_pub.publish(graph.encode_clock(0))
        self._pump()

    def _pump(self) -> None:
        for k in self.window.due():
            self._pub.publish(
                graph.encode_block(k * BLOCK_NS, DT_NS, graph.ROAD_CHANNELS, road_samples(k))
            )
            self.window.mark_sent(k)

    def _on_law(self, raw: bytes) -> None:
        stamp, _ = graph.decode_record(raw, graph.LAW_CHANNELS)
        j = GRID.index(graph.ACTUATOR_LAW.name, stamp)
        if j == 0:
            return
        self.window.ack(graph.ACTUATOR_LAW.name, stamp, j - 1)
        self._clock_pub.publish(graph.encode_clock(stamp))
        if j % round(EXCHANGE_RATE_HZ) == 0:
            self._diag.publish(_diag(self, stamp, {"blocks": j}))
        if self.window.done:
            if not self.done.done():
                self.done.set_result(True)
            return
        self._pump()


class SyntheticCar(Node):
    """The car: state k from road k and law k; body and wheel IMUs; its vehicle."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("quarter_car_node", **kwargs)  # type: ignore[arg-type]
        self._state = publisher(self, graph.SUSPENSION_STATE)
        self._body = publisher(self, graph.BODY_IMU)
        self._wheel = publisher(self, graph.WHEEL_IMU)
        publisher(self, graph.VEHICLE).publish(
            graph.pack_parameters(0, self.get_fully_qualified_name(), {"m1": 300.0, "m2": 40.0})
        )
        subscription(self, graph.ROAD_PROFILE, self._on_road, raw=True)
        subscription(self, graph.ACTUATOR_LAW, self._on_law, raw=True)
        self._join = Join({"road": LOOKAHEAD - 1, "law": 0}, grid=GRID)
        self.blocks_computed = 0

    def _on_road(self, raw: bytes) -> None:
        block = graph.decode_block(raw, graph.ROAD_CHANNELS)
        self._join.put_stamped("road", block.start_ns, block.data.copy())
        self._step()

    def _on_law(self, raw: bytes) -> None:
        stamp, values = graph.decode_record(raw, graph.LAW_CHANNELS)
        self._join.put_stamped("law", stamp, values[graph.LAW_CHANNELS.index("damping_ns_per_m")])
        self._step()

    def _step(self) -> None:
        for k, inputs in self._join.ready():
            road, damping = inputs["road"], inputs["law"]
            elev = road[:, 0]
            c = 1000.0 + damping
            body = elev * 0.5 * 1000.0 / c
            wheel = elev * 0.9
            v_d = np.gradient(wheel - body, DT_NS * 1e-9)
            cols = {name: np.zeros(SAMPLES) for name in graph.STATE_CHANNELS}
            cols["body_position_m"] = body
            cols["wheel_position_m"] = wheel
            cols["road_elevation_m"] = elev
            cols["suspension_travel_m"] = body - wheel
            cols["damper_velocity_mps"] = v_d
            cols["damper_power_w"] = c * v_d * v_d
            cols["actuator_power_w"] = damping * v_d * v_d
            cols["speed_mps"] = road[:, 4]
            data = np.column_stack([cols[n] for n in graph.STATE_CHANNELS])
            self._state.publish(
                graph.encode_block(k * BLOCK_NS, DT_NS, graph.STATE_CHANNELS, data)
            )
            end = (k + 1) * BLOCK_NS
            self._body.publish(graph.encode_imu(end, "body", 9.81 + 100.0 * float(body[-1])))
            self._wheel.publish(graph.encode_imu(end, "wheel", 9.81 + 100.0 * float(wheel[-1])))
            self.blocks_computed += 1


class SyntheticController(Node):
    """The controller: command k+1 from state k (command 0 at start); mode on change;
    roughness every 10 blocks.

    Args:
        gain: Scales the commanded damping (the what-if knob).
        **kwargs: Passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, gain: float = 1.0, **kwargs: object) -> None:
        super().__init__("harvest_controller", **kwargs)  # type: ignore[arg-type]
        self.gain = gain
        self._cmd = publisher(self, graph.HARVEST_COMMAND)
        self._mode = publisher(self, graph.HARVEST_MODE)
        self._rough = publisher(self, graph.ROUGHNESS)
        subscription(self, graph.SUSPENSION_STATE, self._on_state, raw=True)
        self._join = Join({"state": 0}, grid=GRID)
        self._last_mode = ""

    def begin(self) -> None:
        """The command for block 0 (once its readers are matched: the topic is volatile)."""
        self._command(0, 0.0)

    def _command(self, stamp_ns: int, travel: float) -> None:
        mode = graph.Mode.REGENERATIVE if travel < 0.004 else graph.Mode.ACTIVE
        damping = self.gain * (1500.0 + 1e5 * travel)
        values = [float(mode), damping, 0.0, 0.0, 0.0, 0.0, 0.0]
        self._cmd.publish(graph.encode_record(stamp_ns, graph.COMMAND_CHANNELS, values))
        if mode.label != self._last_mode:
            self._last_mode = mode.label
            self._mode.publish(String(data=mode.label))

    def _on_state(self, raw: bytes) -> None:
        block = graph.decode_block(raw, graph.STATE_CHANNELS)
        self._join.put_stamped("state", block.start_ns, block)
        for k, inputs in self._join.ready():
            travel = float(np.sqrt(np.mean(inputs["state"].column("suspension_travel_m") ** 2)))
            self._command(block.end_ns, travel)
            if k % 10 == 9:
                self._rough.publish(
                    graph.encode_record(
                        block.start_ns, graph.ROUGHNESS_CHANNELS, [16e-6 * (1 + travel), 2.0, 1.0]
                    )
                )


class SyntheticConverter(Node):
    """The converter: law j from command j; converter state j−1 and the battery at t_j."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("boost_converter_node", **kwargs)  # type: ignore[arg-type]
        self._law = publisher(self, graph.ACTUATOR_LAW)
        self._conv = publisher(self, graph.CONVERTER_STATE)
        self._batt = publisher(self, graph.BATTERY_STATE)
        publisher(self, graph.CHAIN).publish(
            graph.pack_parameters(
                0, self.get_fully_qualified_name(), {"converter_enabled": True, "max_duty": 0.9}
            )
        )
        subscription(self, graph.HARVEST_COMMAND, self._on_cmd, raw=True)
        self._join = Join({"command": 0}, grid=GRID)
        self._charge_ah = 30.0
        self._last_damping = 0.0
        self._last_mode = 0.0
        self.harvested_j = 0.0

    def begin(self) -> None:
        """The battery at t = 0 (once its readers are matched: the topic is volatile)."""
        self._battery(0)

    def _battery(self, stamp_ns: int) -> None:
        current = 1e-3 * self._last_damping / 12.6
        self._batt.publish(
            graph.encode_battery(
                stamp_ns,
                graph.BatteryReading(
                    12.6, current, self._charge_ah, 60.0, self._charge_ah / 60.0, 1, 0
                ),
            )
        )

    def _on_cmd(self, raw: bytes) -> None:
        stamp, values = graph.decode_record(raw, graph.COMMAND_CHANNELS)
        self._join.put_stamped("command", stamp, values)
        for j, inputs in self._join.ready():
            mode, damping = inputs["command"][0], inputs["command"][1]
            if j > 0:  # block j-1 ran under the last law
                power = 1e-3 * self._last_damping * (1.0 + math.sin((j - 1) * BLOCK_NS * 1e-9))
                current = power / 12.6
                self.harvested_j += power * BLOCK_NS * 1e-9
                self._charge_ah += current * BLOCK_NS * 1e-9 / 3600.0
                conv = [self._last_mode, 0.3 + 1e-5 * self._last_damping, self._last_damping]
                conv += [1.0, 10.0, power * 1.2, 0.01, 0.02, 0.01, 0.03, 0.001, power, current]
                self._conv.publish(
                    graph.encode_record((j - 1) * BLOCK_NS, graph.CONVERTER_CHANNELS, conv)
                )
                self._battery(stamp)
            self._last_damping, self._last_mode = damping, mode
            law = [0.0, 0.0, 0.0, 0.0, damping, 0.05, 0.0]
            self._law.publish(graph.encode_record(stamp, graph.LAW_CHANNELS, law))


def graph_nodes(gain: float = 1.0, **kwargs: object) -> list[Node]:
    """Car, controller and converter (everything but the road)."""
    return [
        SyntheticCar(**kwargs),
        SyntheticController(gain, **kwargs),
        SyntheticConverter(**kwargs),
    ]


def wait_matched(
    executor: Any, nodes: Sequence[Node], outside: Sequence[str] = (), timeout_s: float = 30.0
) -> None:
    """Spin until every publisher of ``nodes`` has matched the subscriptions on its topic.

    The loop's topics are volatile (a message reaches only the readers matched when it is
    written): each publisher waits for the subscriptions of ``nodes`` on its topic, and for
    one more (another process) on the topics ``outside`` names. Matched in DDS (the
    publishers' own counts), not only listed in the ROS graph.
    """
    readers: dict[str, int] = {}
    for n in nodes:
        for sub in n.subscriptions:
            readers[sub.topic_name] = readers.get(sub.topic_name, 0) + 1
    waited = set(outside)
    deadline = time.monotonic() + timeout_s
    for pub in (pub for n in nodes for pub in n.publishers):
        want = readers.get(pub.topic_name, 0) + (pub.topic_name in waited)
        while pub.get_subscription_count() < want and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)


def begin(nodes: Sequence[Node]) -> None:
    """The first messages of the nodes that have them (the controller's, the converter's)."""
    for n in nodes:
        first = getattr(n, "begin", None)
        if callable(first):
            first()


@dataclass(frozen=True)
class RunResult:
    """A synthetic run.

    Attributes:
        blocks: Blocks computed by the car.
        wall_s: Wall time of the loop (s).
        cpu_s: CPU time of this process during the loop, all threads (s).
        real_time_factor: Sim seconds per wall second.
        harvested_j: Energy the converter counted (J).
    """

    blocks: int
    wall_s: float
    cpu_s: float
    real_time_factor: float
    harvested_j: float


def run(
    n_blocks: int,
    extra: Sequence[Node] = (),
    gain: float = 1.0,
    settle_s: float = 0.5,
    timeout_s: float = 300.0,
    wait_for_subscribers: Sequence[str] = (),
) -> RunResult:
    """Run the synthetic graph for ``n_blocks`` on one EventsExecutor (rclpy initialised).

    Args:
        n_blocks: Blocks (of 20 ms sim each).
        extra: Nodes to add to the executor (e.g. a recorder).
        gain: The controller's gain.
        settle_s: Wall time spun before the start (discovery) and after the end.
        timeout_s: Give up after this (wall s).
        wait_for_subscribers: Before starting, wait until these topics have a subscriber
            outside this process as well (for a recorder in another process).
    """
    from rclpy.experimental import EventsExecutor

    road = SyntheticRoad(n_blocks)
    nodes = graph_nodes(gain)
    executor = EventsExecutor()
    for n in [*extra, *nodes, road]:
        executor.add_node(n)
    try:
        end = time.monotonic() + settle_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        wait_matched(executor, [*extra, *nodes, road], wait_for_subscribers)
        begin(nodes)
        t0 = time.monotonic()
        c0 = time.process_time()
        road.start()
        spin_until_done(executor, road, road.done, timeout_s)
        wall = time.monotonic() - t0
        cpu = time.process_time() - c0
        end = time.monotonic() + settle_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        conv = nodes[2]
        assert isinstance(conv, SyntheticConverter)
        car = nodes[0]
        assert isinstance(car, SyntheticCar)
        return RunResult(
            car.blocks_computed, wall, cpu, n_blocks * BLOCK_NS * 1e-9 / wall, conv.harvested_j
        )
    finally:
        executor.shutdown()
        for n in [*nodes, road]:
            n.destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    """Measure the synthetic lockstep, alone or with a recorder."""
    p = argparse.ArgumentParser(
        prog="python -m support.synthetic_graph",
        description="Run the synthetic lockstep graph and print its real-time factor.",
    )
    p.add_argument("--blocks", type=int, default=1500, help="blocks of 20 ms (default 1500)")
    p.add_argument("--record", type=Path, metavar="DIR", help="recorder in this process")
    p.add_argument(
        "--recorder-process", type=Path, metavar="DIR", help="`record` in another process"
    )
    p.add_argument("--repeat", type=int, default=1, help="runs to average")
    args = p.parse_args(argv)
    rclpy.init()
    child: subprocess.Popen[bytes] | None = None
    try:
        rtfs = []
        for i in range(args.repeat):
            extra: list[Node] = []
            wait: list[str] = []
            suffix = f"_{i}" if args.repeat > 1 else ""
            if args.record is not None:
                from regen_suspension.record import Recorder

                extra.append(Recorder(Path(f"{args.record}{suffix}")))
            if args.recorder_process is not None:
                child = subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "regen_suspension.record",
                        "--out",
                        f"{args.recorder_process}{suffix}",
                        "--no-discover",
                    ]
                )
                wait = [graph.SUSPENSION_STATE.name, graph.CLOCK.name]
            res = run(args.blocks, extra, wait_for_subscribers=wait)
            for n in extra:
                close = getattr(n, "close", None)
                if callable(close):
                    close()
                n.destroy_node()
            rec_cpu = None
            if child is not None:
                import resource
                import signal

                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                child.send_signal(signal.SIGINT)
                child.wait(timeout=30)
                child = None
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                rec_cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
            rtfs.append(res.real_time_factor)
            print(
                f"{res.blocks} blocks in {res.wall_s:.2f} s wall: "
                f"{res.real_time_factor:.1f}× real time, {res.cpu_s:.2f} s CPU"
                + (f", recorder process {rec_cpu:.2f} s CPU" if rec_cpu is not None else "")
            )
        if len(rtfs) > 1:
            print(f"median {float(np.median(rtfs)):.1f}× real time")
    finally:
        if child is not None:
            child.kill()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
