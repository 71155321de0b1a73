"""``road_profile_node``: the road under the wheel, block by block; owns ``/clock`` and the run.

Lockstep (:class:`~road_profile_node.stage.RoadStage`): blocks 0..W−1 go out once the car
(and the ``wait_for`` nodes) subscribe; block k+W goes out once the loop has taken block
k, which the converter's law for block k+1 on ``actuator/law`` says (it exists only once
the controller and the converter have accepted state k); with ``recorder_lag_blocks`` = R
> 0, block j goes out only once a recorder has also reported block j − R on
``record/progress`` (a recorder in a process of its own, outside the lockstep, then slows
the run instead of losing messages). Paced: the same, and no block
before its time on the wall clock at ``rate_factor`` sim seconds per wall second, measured
from the first block or the last change of ``rate_factor`` or ``time_mode``
(:class:`~road_profile_node.stage.Pacer`). ``clock`` carries the sim time through which the
loop has computed.

The road owns the run: it ends it when every block is taken (and exits with
``shutdown_when_done``), and it ends it at once, whatever ``shutdown_when_done`` says, with
the error, when a node of the graph reports a refused block (an ERROR status on
``/diagnostics``) or when an ack does not fit the window; ``main`` then exits with 1.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg

from regen_graph import graph
from regen_graph.lockstep import BlockRefused
from regen_graph.node_support import GraphNode, error_of, run_node, subscription
from road_profile_node import config
from road_profile_node.stage import Pacer, RoadStage

NODE_NAME = "road_profile_node"


class RoadProfileNode(GraphNode[config.RoadConfig, RoadStage]):
    """Publishes ``/road/profile`` blocks in lockstep with the loop, and ``/clock``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, config.PARAMS, config.from_params, RoadStage.of, **kwargs)
        c = self.config
        self.done: Future = Future()
        """Completes when the run ends: its result is None, or the error that ended it."""
        self.finished: Future = Future()
        """Completes when the process should exit: on an error, or at the end of the run
        with ``shutdown_when_done``."""
        self._road_pub = self.output(graph.ROAD_PROFILE)
        self._clock_pub = self.output(graph.CLOCK)
        self.subscribe(graph.ACTUATOR_LAW, self._on_law)
        subscription(self, graph.DIAGNOSTICS, self._on_diagnostics)
        if c.recorder_lag_blocks:
            subscription(self, graph.RECORD_PROGRESS, self._on_record_progress)
        self.pacer = Pacer()
        self._paced = c.time_mode == "paced"
        self._rate = c.rate_factor
        self._publish_clock(0)
        # Wall time: pacing and the first blocks do not follow a sim clock.
        self.create_timer(
            min(0.05, 0.5 / c.exchange_rate_hz),
            self._pump,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        n = self.stage.window.n_blocks
        self.get_logger().info(
            f"road Φ0 = {self.stage.source.spec.phi0:.3g} m³/rad, {self.stage.timing.samples} "
            f"samples per block at {c.physics_rate_hz:g} Hz, {c.time_mode}, "
            f"{'endless' if n is None else f'{n} blocks'}"
        )

    # ------------------------------------------------------------------ lockstep

    def on_config(self, config: config.RoadConfig) -> None:
        """Take a change of ``time_mode`` or ``rate_factor``: paced from now on."""
        super().on_config(config)
        paced, rate = config.time_mode == "paced", config.rate_factor
        if paced and (not self._paced or rate != self._rate) and self.pacer.started:
            self.pacer.change(time.monotonic(), self.stage.next_ns, rate)
        self._paced, self._rate = paced, rate
        self._pump()

    def _pump(self) -> None:
        """Publish every block the lockstep (and in paced mode the wall clock) allows."""
        if self.done.done() or not self._road_pub.open:  # the car is not there yet
            return
        grid, dt_ns = self.stage.grid, self.stage.timing.dt_ns
        for k in self.stage.due():
            if self._paced:
                now = time.monotonic()
                if not self.pacer.started:
                    self.pacer.start(now, grid.start_ns(k), self._rate)
                if now < self.pacer.due_s(grid.start_ns(k)):
                    return
            samples = self.stage.send(k)
            self._road_pub.publish(
                graph.encode_block(grid.start_ns(k), dt_ns, graph.ROAD_CHANNELS, samples)
            )
            self.health.count("blocks_published")
            self.health.published()
        if self.stage.window.held_by_follower:
            self.health.count("waits_for_recorder")  # the recorder is behind: the run waits

    def _on_law(self, raw: bytes) -> None:
        stamp, _ = graph.decode_record(raw, graph.LAW_CHANNELS)
        acked = self.stage.take_law(stamp)
        if acked is None:
            return
        self.progress_ns = stamp
        if (acked + 1) % self.config.clock_every == 0 or self.stage.done:
            self._publish_clock(stamp)
        if self.stage.done:
            self.get_logger().info(f"done: {acked + 1} blocks computed")
            self.health.publish()
            self._end(None)
        elif not self._paced:
            self._pump()

    def _on_record_progress(self, msg: ClockMsg) -> None:
        self.stage.take_progress(graph.from_time_msg(msg.clock))
        if not self._paced:
            self._pump()

    def on_refused(self, exc: BlockRefused) -> None:
        """The road refused an ack: the run ends."""
        self._end(f"{NODE_NAME} refused {exc}")

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            error = error_of(status)
            if error is not None and not self.done.done():
                self.get_logger().error(f"the run ends: {error}")
                self._end(error)

    def _end(self, error: str | None) -> None:
        if not self.done.done():
            self.done.set_result(error)
        if (error is not None or self.config.shutdown_when_done) and not self.finished.done():
            self.finished.set_result(error)

    def _publish_clock(self, t_ns: int) -> None:
        self._clock_pub.publish(graph.encode_clock(t_ns))
        self.health.published()


def main(args: list[str] | None = None) -> int:
    """Run the road node.

    Exits 0 at the end of the run (``shutdown_when_done``) or on SIGINT, 1 when the run
    ended with an error.
    """
    return run_node(RoadProfileNode, args, until=lambda n: n.finished)


if __name__ == "__main__":
    sys.exit(main())
