"""``road_profile_node``: the road under the wheel, block by block; owns ``/clock``.

Lockstep: blocks 0..W−1 go out at start; block k+W goes out when the car has returned
``/suspension/state`` for block k, so no node runs ahead of the data it needs and
nothing is dropped. Paced: the same, and no block before its start time on the wall
clock (divided by ``rate_factor``). ``/clock`` carries the sim time through which the
car has computed.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2

from road_profile_node import graph
from road_profile_node.drive import (
    RoadBlockSource,
    RoughnessSchedule,
    speed_profile_from_lists,
)
from road_profile_node.iso8608 import CLASS_LETTERS, phi0_for_class
from road_profile_node.node_support import (
    Health,
    ParamSpec,
    declare_parameters,
    publisher,
    run_node,
    subscription,
)
from road_profile_node.road import RoadSpec

NODE_NAME = "road_profile_node"

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "road_class",
        "C",
        "ISO 8608 class of the road (ignored when phi0 > 0)",
        choices=CLASS_LETTERS,
        read_only=True,
    ),
    ParamSpec(
        "phi0",
        0.0,
        "Road roughness Φ0 at Ω0 = 1 rad/m; 0 uses road_class",
        "m³/rad",
        low=0.0,
        high=1.0,
        read_only=True,
    ),
    ParamSpec(
        "waviness", 2.0, "Waviness w of the road PSD", "", low=0.5, high=5.0, read_only=True
    ),
    ParamSpec(
        "omega_min",
        0.01,
        "Lower end of the road band",
        "rad/m",
        low=1e-4,
        high=10.0,
        read_only=True,
    ),
    ParamSpec(
        "omega_max",
        100.0,
        "Upper end of the road band",
        "rad/m",
        low=0.1,
        high=1000.0,
        read_only=True,
    ),
    ParamSpec(
        "d_omega",
        0.01,
        "Wavenumber step of the sum of sinusoids",
        "rad/m",
        low=1e-4,
        high=1.0,
        read_only=True,
    ),
    ParamSpec(
        "seed", 1, "Seed of the road realisation", "", low=0, high=2**31 - 1, read_only=True
    ),
    ParamSpec(
        "speed_kmh",
        60.0,
        "Constant vehicle speed (when no speed profile is given)",
        "km/h",
        low=0.0,
        high=300.0,
        low_exclusive=True,
        read_only=True,
    ),
    ParamSpec(
        "speed_profile_times",
        [],
        "Times of the speed profile breakpoints",
        "s",
        low=0.0,
        array_type="double",
        read_only=True,
    ),
    ParamSpec(
        "speed_profile_kmh",
        [],
        "Speeds at the speed profile breakpoints",
        "km/h",
        low=0.0,
        high=300.0,
        low_exclusive=True,
        array_type="double",
        read_only=True,
    ),
    ParamSpec(
        "segment_starts",
        [],
        "Distances where the road changes class (first 0)",
        "m",
        low=0.0,
        array_type="double",
        read_only=True,
    ),
    ParamSpec(
        "segment_classes",
        [],
        "ISO 8608 class of each road segment",
        "",
        array_type="string",
        read_only=True,
    ),
    ParamSpec(
        "duration",
        120.0,
        "Simulated duration; 0 runs until stopped",
        "s",
        low=0.0,
        high=1e7,
        read_only=True,
    ),
    ParamSpec(
        "physics_rate_hz",
        1000.0,
        "Physics sample rate of the road and the car",
        "Hz",
        low=10.0,
        high=100000.0,
        read_only=True,
    ),
    ParamSpec(
        "exchange_rate_hz",
        20.0,
        "Blocks per simulated second exchanged in the loop",
        "Hz",
        low=0.1,
        high=100000.0,
        read_only=True,
    ),
    ParamSpec(
        "lookahead_blocks",
        2,
        "Road blocks sent ahead of the car's progress",
        "",
        low=1,
        high=100,
        read_only=True,
    ),
    ParamSpec(
        "clock_rate_hz",
        20.0,
        "Rate of /clock in sim time",
        "Hz",
        low=0.1,
        high=100000.0,
        read_only=True,
    ),
    ParamSpec(
        "time_mode",
        "lockstep",
        "lockstep: as fast as possible; paced: wall clock",
        choices=("lockstep", "paced"),
    ),
    ParamSpec(
        "rate_factor", 1.0, "Paced mode: sim seconds per wall second", "", low=0.01, high=1000.0
    ),
    ParamSpec("shutdown_when_done", False, "Exit once the whole duration is computed"),
)


def _road_source(p: dict[str, Any]) -> RoadBlockSource:
    """The road core for a parameter set; raises ValueError naming what is wrong.

    The node checks only the graph's timing (whole nanoseconds per step, whole samples
    per block); the road spec, the speed profile, the schedule and aliasing are the
    core's to check.
    """
    n = p["physics_rate_hz"] / p["exchange_rate_hz"]
    if abs(n - round(n)) > 1e-9 or round(n) < 1:
        raise ValueError(
            f"physics_rate_hz / exchange_rate_hz = {p['physics_rate_hz']:g} / "
            f"{p['exchange_rate_hz']:g} must be a whole number of samples per block"
        )
    dt_ns = 1e9 / p["physics_rate_hz"]
    if abs(dt_ns - round(dt_ns)) > 1e-6:
        raise ValueError(
            f"physics_rate_hz = {p['physics_rate_hz']:g} must give a whole number of ns"
        )
    phi0 = p["phi0"] if p["phi0"] > 0.0 else phi0_for_class(p["road_class"])
    schedule = None
    if p["segment_starts"] or p["segment_classes"]:
        phis = tuple(phi0_for_class(c) for c in p["segment_classes"])
        schedule = RoughnessSchedule(tuple(p["segment_starts"]), phis)
        phi0 = phis[0] if phis else phi0
    spec = RoadSpec(
        phi0=phi0,
        waviness=p["waviness"],
        omega_min=p["omega_min"],
        omega_max=p["omega_max"],
        d_omega=p["d_omega"],
    )
    speed = speed_profile_from_lists(
        p["speed_profile_times"], p["speed_profile_kmh"], p["speed_kmh"]
    )
    return RoadBlockSource(spec, p["seed"], round(dt_ns) * 1e-9, round(n), speed, schedule)


class RoadProfileNode(Node):
    """Publishes ``/road/profile`` blocks in lockstep with the car, and ``/clock``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        # All road parameters are read-only: the source is built once, from checked values.
        self.p = declare_parameters(self, PARAMS, _road_source)
        self.source = _road_source(self.p)
        self.dt_ns = round(1e9 / self.p["physics_rate_hz"])
        self.n = round(self.p["physics_rate_hz"] / self.p["exchange_rate_hz"])
        self.block_ns = self.n * self.dt_ns
        duration_ns = round(self.p["duration"] * 1e9)
        self.n_blocks = -(-duration_ns // self.block_ns) if duration_ns > 0 else None
        self.clock_every = max(1, round(self.p["exchange_rate_hz"] / self.p["clock_rate_hz"]))
        # The road owns sim time: its diagnostics carry the time the car has reached.
        self.health = Health(self, stamp_ns=lambda: (self._acked + 1) * self.block_ns)
        self.done: Future = Future()
        self._road_pub = publisher(self, graph.ROAD_PROFILE)
        self._clock_pub = publisher(self, graph.CLOCK)
        subscription(self, graph.SUSPENSION_STATE, self._on_state)
        self._next = 0  # next block to publish
        self._acked = -1  # last block the car has computed
        self._wall0: float | None = None
        self._publish_clock(0)
        self.create_timer(1.0, self.health.publish)
        period = 0.5 / self.p["exchange_rate_hz"] if self.p["time_mode"] == "paced" else 0.05
        self.create_timer(period, self._pump)
        self.get_logger().info(
            f"road Φ0 = {self.source.spec.phi0:.3g} m³/rad, {self.n} samples per block at "
            f"{self.p['physics_rate_hz']:g} Hz, {self.p['time_mode']}, "
            f"{'endless' if self.n_blocks is None else f'{self.n_blocks} blocks'}"
        )

    # ------------------------------------------------------------------ lockstep

    def _pump(self) -> None:
        """Publish every block the lockstep (and in paced mode the wall clock) allows."""
        if self._wall0 is None:
            self._wall0 = time.monotonic()
        limit = self._acked + 1 + self.p["lookahead_blocks"]
        if self.n_blocks is not None:
            limit = min(limit, self.n_blocks)
        while self._next < limit:
            if self.p["time_mode"] == "paced":
                due = self._next * self.block_ns * 1e-9 / self.p["rate_factor"]
                if time.monotonic() - self._wall0 < due:
                    return
            k = self._next
            msg = graph.pack_block(
                k * self.block_ns, self.dt_ns, graph.ROAD_CHANNELS, self.source.block(k)
            )
            self._road_pub.publish(msg)
            self.health.count("blocks_published")
            self.health.published()
            self._next += 1

    def _on_state(self, msg: PointCloud2) -> None:
        stamp = graph.from_time_msg(msg.header.stamp)
        if stamp % self.block_ns != 0:
            self.health.reject(graph.SUSPENSION_STATE.name, f"stamp {stamp} ns off the block grid")
            return
        k = stamp // self.block_ns
        if k <= self._acked:
            return  # a repeat (e.g. transient-local history of a restarted car)
        if k != self._acked + 1:
            self.health.count("messages_dropped", int(k - self._acked - 1))
        self._acked = int(k)
        if (k + 1) % self.clock_every == 0 or (
            self.n_blocks is not None and k + 1 >= self.n_blocks
        ):
            self._publish_clock((k + 1) * self.block_ns)
        if self.n_blocks is not None and self._acked + 1 >= self.n_blocks:
            if not self.done.done():
                self.get_logger().info(f"done: {self._acked + 1} blocks computed")
                self.health.publish()
                self.done.set_result(True)
            return
        if self.p["time_mode"] == "lockstep":
            self._pump()

    def _publish_clock(self, t_ns: int) -> None:
        self._clock_pub.publish(Clock(clock=graph.to_time_msg(t_ns)))
        self.health.published()


def main(args: list[str] | None = None) -> int:
    """Run the road node; with ``shutdown_when_done`` it exits once the run is complete."""
    return run_node(
        RoadProfileNode, args, until=lambda n: n.done if n.p["shutdown_when_done"] else None
    )


if __name__ == "__main__":
    sys.exit(main())
