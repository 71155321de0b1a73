"""A stand-in for the four nodes: the contract's topics, sizes and lockstep, no physics.

For measuring and testing what sits beside the graph (recorder, replay, Rerun bridge)
without depending on the physics. Every topic of :mod:`road_profile_node.graph` is
published with its type and QoS and realistic sizes (20-sample blocks at 50 blocks per sim
second), and the loop is serialized like the real one:

    road k (+ law k−1) → car: state k, IMUs → controller: command k (mode, roughness)
    → converter: law k, converter state k, battery → car ...

The road sends block k+W once the car's state k has arrived and publishes ``/clock`` =
(k+1)·T after it. The values are simple deterministic functions of the road and of the
controller's ``gain`` (the "preference" of a what-if), so a replayed road reproduces every
payload byte for byte with the same gain and changes the energy with another.

``python -m regen_suspension.synthetic_graph --blocks 1500`` prints the real-time factor;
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

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState, PointCloud2
from std_msgs.msg import String

from road_profile_node import graph, stop

PHYSICS_RATE_HZ = 1000.0
EXCHANGE_RATE_HZ = 50.0
DT_NS = round(1e9 / PHYSICS_RATE_HZ)
SAMPLES = round(PHYSICS_RATE_HZ / EXCHANGE_RATE_HZ)
BLOCK_NS = DT_NS * SAMPLES
LOOKAHEAD = 2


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
    """The road: lockstep blocks ``W`` ahead of the car's state, and ``/clock``.

    Args:
        n_blocks: Blocks of the run.
        lookahead: W.
        **kwargs: Passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, n_blocks: int, lookahead: int = LOOKAHEAD, **kwargs: object) -> None:
        super().__init__("synthetic_road", **kwargs)  # type: ignore[arg-type]
        self.n_blocks = n_blocks
        self.lookahead = lookahead
        self.done: Future = Future()
        self._pub = self.create_publisher(PointCloud2, graph.ROAD_PROFILE.name, graph.LOOP_QOS)
        self._clock_pub = self.create_publisher(Clock, graph.CLOCK.name, graph.CLOCK_QOS)
        self._diag = self.create_publisher(DiagnosticArray, graph.DIAGNOSTICS.name, graph.LOOP_QOS)
        self.create_subscription(
            PointCloud2, graph.SUSPENSION_STATE.name, self._on_state, graph.LOOP_QOS
        )
        self._next = 0
        self._acked = -1
        self.started = False

    def start(self) -> None:
        """Send the first W blocks and /clock = 0."""
        self.started = True
        self._clock_pub.publish(Clock(clock=graph.to_time_msg(0)))
        self._pump()

    def _pump(self) -> None:
        limit = min(self._acked + 1 + self.lookahead, self.n_blocks)
        while self._next < limit:
            k = self._next
            self._pub.publish(
                graph.pack_block(k * BLOCK_NS, DT_NS, graph.ROAD_CHANNELS, road_samples(k))
            )
            self._next += 1

    def _on_state(self, msg: PointCloud2) -> None:
        k = graph.from_time_msg(msg.header.stamp) // BLOCK_NS
        if k <= self._acked:
            return
        self._acked = int(k)
        self._clock_pub.publish(Clock(clock=graph.to_time_msg((k + 1) * BLOCK_NS)))
        if (k + 1) % round(EXCHANGE_RATE_HZ) == 0:
            self._diag.publish(_diag(self, (k + 1) * BLOCK_NS, {"blocks": int(k + 1)}))
        if self._acked + 1 >= self.n_blocks:
            if not self.done.done():
                self.done.set_result(True)
            return
        self._pump()


class SyntheticCar(Node):
    """The car: state k from road k and law k−1; body and wheel IMUs."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("synthetic_car", **kwargs)  # type: ignore[arg-type]
        q = graph.LOOP_QOS
        self._state = self.create_publisher(PointCloud2, graph.SUSPENSION_STATE.name, q)
        self._body = self.create_publisher(Imu, graph.BODY_IMU.name, q)
        self._wheel = self.create_publisher(Imu, graph.WHEEL_IMU.name, q)
        self.create_subscription(PointCloud2, graph.ROAD_PROFILE.name, self._on_road, q)
        self.create_subscription(JointState, graph.ACTUATOR_LAW.name, self._on_law, q)
        self._roads: dict[int, np.ndarray] = {}
        self._law_k = -1
        self._damping = 0.0
        self._next = 0
        self.blocks_computed = 0

    def _on_road(self, msg: PointCloud2) -> None:
        block = graph.unpack_block(msg, graph.ROAD_CHANNELS)
        self._roads[block.start_ns // BLOCK_NS] = block.data
        self._step()

    def _on_law(self, msg: JointState) -> None:
        stamp, values = graph.unpack_record(msg, graph.LAW_CHANNELS)
        self._law_k = max(self._law_k, stamp // BLOCK_NS)
        self._damping = values["damping_ns_per_m"]
        self._step()

    def _step(self) -> None:
        while self._next in self._roads and self._law_k >= self._next - 1:
            k = self._next
            road = self._roads.pop(k)
            elev = road[:, 0]
            c = 1000.0 + self._damping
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
            cols["actuator_power_w"] = self._damping * v_d * v_d
            if "speed_mps" in cols:
                cols["speed_mps"] = road[:, 4]
            data = np.column_stack([cols[n] for n in graph.STATE_CHANNELS])
            self._state.publish(graph.pack_block(k * BLOCK_NS, DT_NS, graph.STATE_CHANNELS, data))
            stamp = graph.to_time_msg((k + 1) * BLOCK_NS)
            for pub, a in ((self._body, body[-1]), (self._wheel, wheel[-1])):
                imu = Imu()
                imu.header.stamp = stamp
                imu.linear_acceleration.z = 9.81 + 100.0 * float(a)
                pub.publish(imu)
            self._next += 1
            self.blocks_computed += 1


class SyntheticController(Node):
    """The controller: command k from state k; mode on change; roughness every 10 blocks.

    Args:
        gain: Scales the commanded damping (the what-if knob).
        **kwargs: Passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, gain: float = 1.0, **kwargs: object) -> None:
        super().__init__("synthetic_controller", **kwargs)  # type: ignore[arg-type]
        self.gain = gain
        q = graph.LOOP_QOS
        self._cmd = self.create_publisher(JointState, graph.HARVEST_COMMAND.name, q)
        self._mode = self.create_publisher(String, graph.HARVEST_MODE.name, q)
        self._rough = self.create_publisher(JointState, graph.ROUGHNESS.name, q)
        self.create_subscription(PointCloud2, graph.SUSPENSION_STATE.name, self._on_state, q)
        self._last_mode = ""

    def _on_state(self, msg: PointCloud2) -> None:
        block = graph.unpack_block(msg, graph.STATE_CHANNELS)
        k = block.start_ns // BLOCK_NS
        travel = float(np.sqrt(np.mean(block.column("suspension_travel_m") ** 2)))
        mode = graph.Mode.REGENERATIVE if travel < 0.004 else graph.Mode.ACTIVE
        damping = self.gain * (1500.0 + 1e5 * travel)
        values = [float(mode), damping, 0.0, 0.0, 0.0, 0.0, 0.0]
        self._cmd.publish(graph.pack_record(block.start_ns, graph.COMMAND_CHANNELS, values))
        if mode.label != self._last_mode:
            self._last_mode = mode.label
            self._mode.publish(String(data=mode.label))
        if k % 10 == 9:
            self._rough.publish(
                graph.pack_record(
                    block.start_ns, graph.ROUGHNESS_CHANNELS, [16e-6 * (1 + travel), 2.0, 1.0]
                )
            )


class SyntheticConverter(Node):
    """The converter: law k, converter state k and battery from command k."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("synthetic_converter", **kwargs)  # type: ignore[arg-type]
        q = graph.LOOP_QOS
        self._law = self.create_publisher(JointState, graph.ACTUATOR_LAW.name, q)
        self._conv = self.create_publisher(JointState, graph.CONVERTER_STATE.name, q)
        self._batt = self.create_publisher(BatteryState, graph.BATTERY_STATE.name, q)
        self.create_subscription(JointState, graph.HARVEST_COMMAND.name, self._on_cmd, q)
        self._charge_ah = 30.0
        self.harvested_j = 0.0

    def _on_cmd(self, msg: JointState) -> None:
        stamp, v = graph.unpack_record(msg, graph.COMMAND_CHANNELS)
        damping = v["target_damping_ns_per_m"]
        law = [0.0, 0.0, 0.0, 0.0, damping, 0.05, 0.0]
        self._law.publish(graph.pack_record(stamp, graph.LAW_CHANNELS, law))
        power = 1e-3 * damping * (1.0 + math.sin(stamp * 1e-9))
        current = power / 12.6
        self.harvested_j += power * BLOCK_NS * 1e-9
        self._charge_ah += current * BLOCK_NS * 1e-9 / 3600.0
        conv = [v["mode"], 0.3 + 1e-5 * damping, damping, 1.0, 10.0, power * 1.2]
        conv += [0.01, 0.02, 0.01, 0.03, 0.001, power, current]
        self._conv.publish(graph.pack_record(stamp, graph.CONVERTER_CHANNELS, conv))
        batt = BatteryState()
        batt.header.stamp = graph.to_time_msg(stamp)
        batt.voltage = 12.6
        batt.current = current
        batt.charge = self._charge_ah
        batt.capacity = 60.0
        batt.percentage = self._charge_ah / 60.0
        self._batt.publish(batt)


def graph_nodes(gain: float = 1.0, **kwargs: object) -> list[Node]:
    """Car, controller and converter (everything but the road)."""
    return [
        SyntheticCar(**kwargs),
        SyntheticController(gain, **kwargs),
        SyntheticConverter(**kwargs),
    ]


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
        deadline = time.monotonic() + 30.0
        # Matched in DDS (the publishers' own counts), not only listed in the ROS graph.
        waited = set(wait_for_subscribers)
        pubs = [
            pub for n in [*extra, *nodes, road] for pub in n.publishers if pub.topic_name in waited
        ]
        for pub in pubs:
            while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
        t0 = time.monotonic()
        c0 = time.process_time()
        road.start()
        stop.spin_until_done(executor, road, road.done, timeout_s)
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
        prog="python -m regen_suspension.synthetic_graph",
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
