"""The run summary, computed from what the graph published (the same in every mode).

:class:`SummaryCollector` listens to the car's state blocks, the converter's records, the
battery, the mode and the diagnostics, feeds :class:`~regen_graph.totals.RunTotals` (the
one place where a run's totals are computed), counts missing blocks, and knows when the
run is over: complete (the last block of the car and of the converter have arrived), or
ended by a refused block (an ERROR status on ``/diagnostics``, which names the node, the
topic and the block).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import String

from regen_graph import graph
from regen_graph.node_support import error_of, subscription
from regen_graph.totals import RunTotals

_HARVESTED = graph.CONVERTER_CHANNELS.index("harvested_power_w")

SILENT_NODE_S = 10.0
"""A graph node heard on ``/diagnostics`` (every node publishes there each second of wall
time, from a steady-clock timer in its executor) and then silent this long is stopped
or frozen: its executor no longer runs."""

NO_PROGRESS_S = 30.0
"""The loop has stalled when no node has reported a later sim time for this long (or ten
times the wall time a block has taken so far, when that is longer: a paced run)."""


@dataclass
class Summary:
    """What a run gives (SI units)."""

    mean_damper_power_w: float
    rms_damper_power_w: float
    mean_actuator_power_w: float
    mean_harvested_power_w: float
    battery_energy_j: float
    final_soc: float
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    messages_dropped: int
    messages_refused: int
    messages_published: int
    blocks: int
    state_samples: int
    mode_changes: int
    final_mode: str

    def as_dict(self) -> dict[str, Any]:
        """Plain dict for JSON."""
        return asdict(self)

    def text(self) -> str:
        """Human-readable summary."""
        return "\n".join(
            [
                f"sim time            {self.sim_time_s:10.3f} s   "
                f"(wall {self.wall_time_s:.2f} s, {self.real_time_factor:.1f}× real time)",
                f"mean damper power   {self.mean_damper_power_w:10.3f} W",
                f"RMS damper power    {self.rms_damper_power_w:10.3f} W",
                f"mean machine power  {self.mean_actuator_power_w:10.3f} W   (mechanical, "
                "absorbed by the machine)",
                f"mean harvested      {self.mean_harvested_power_w:10.3f} W   (into the battery)",
                f"battery energy      {self.battery_energy_j:10.1f} J",
                f"final SOC           {self.final_soc:10.5f}",
                f"mode                {self.final_mode} ({self.mode_changes} changes)",
                f"messages dropped    {self.messages_dropped:10d}   refused "
                f"{self.messages_refused}",
            ]
        )


def _count(text: str | None) -> int | None:
    """A counter's value from a diagnostics key value (any other text: None)."""
    if text is None or not text.isascii() or not text.isdigit():
        return None
    return int(text)


class SummaryCollector(Node):
    """Accumulates the summary; ``done`` completes when the run is over.

    ``done``'s result is None for a complete run, else the error that ended it.
    """

    def __init__(
        self, n_blocks: int, block_ns: int, name: str = graph.SUMMARY, **kwargs: Any
    ) -> None:
        """Listen for a run of ``n_blocks`` blocks of ``block_ns`` each (kwargs: the Node's)."""
        super().__init__(name, **kwargs)
        self.n_blocks = n_blocks
        self.block_ns = block_ns
        self.done: Future = Future()
        self.totals = RunTotals(block_ns * 1e-9)
        self._state_k = -1
        self._conv_k = -1
        self._gaps = 0
        self._node_refused: dict[str, int] = {}
        self._node_published: dict[str, int] = {}
        self._wall0: float | None = None  # set by the first state block: start-up excluded
        self._wall_end: float | None = None
        self._first_k = 0
        self.road_blocks = 0
        # The road's first block waits until the summary takes the road (wait_for), so
        # a run cannot start before the summary listens; the blocks are only counted.
        subscription(self, graph.ROAD_PROFILE, self._on_road, raw=True)
        # Graph node → (wall time it was last heard, the sim time it reported).
        self._heard: dict[str, tuple[float, int]] = {}
        self._advanced = time.monotonic()  # when a node last reported a later sim time
        subscription(self, graph.SUSPENSION_STATE, self._on_state, raw=True)
        subscription(self, graph.CONVERTER_STATE, self._on_conv, raw=True)
        subscription(self, graph.BATTERY_STATE, self._on_battery, raw=True)
        subscription(self, graph.DIAGNOSTICS, self._on_diag)
        subscription(self, graph.HARVEST_MODE, self._on_mode)

    def start_clock(self) -> None:
        """Forget any earlier start: the wall time counts from the next first state block."""
        self._wall0 = None
        self._advanced = time.monotonic()

    def _block_index(self, stamp_ns: int, last: int) -> int | None:
        k = stamp_ns // self.block_ns
        if k <= last:
            return None
        if k != last + 1:
            self._gaps += int(k - last - 1)
        return int(k)

    def _on_road(self, raw: bytes) -> None:
        del raw
        self.road_blocks += 1

    def _on_state(self, raw: bytes) -> None:
        try:
            block = graph.decode_block(raw, graph.STATE_CHANNELS)
        except graph.MessageContentError:
            return  # the nodes refuse it and end the run; the summary only counts
        k = self._block_index(block.start_ns, self._state_k)
        if k is None:
            return
        if self._wall0 is None:
            # The first block took about one block's share of the run: count it as such.
            self._wall0 = time.monotonic()
            self._first_k = k
        self._state_k = k
        self.totals.add_state(block.column("damper_power_w"), block.column("actuator_power_w"))
        self._check_done()

    def _on_conv(self, raw: bytes) -> None:
        try:
            stamp, values = graph.decode_record(raw, graph.CONVERTER_CHANNELS)
        except graph.MessageContentError:
            return
        k = self._block_index(stamp, self._conv_k)
        if k is None:
            return
        self._conv_k = k
        self.totals.add_converter(values[_HARVESTED])
        self._check_done()

    def _on_battery(self, raw: bytes) -> None:
        try:
            _, soc = graph.decode_battery(raw)
        except graph.MessageContentError:
            return
        self.totals.add_soc(soc)

    def _on_mode(self, msg: String) -> None:
        self.totals.add_mode(msg.data)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        stamp = graph.from_time_msg(msg.header.stamp)
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            for key, table in (
                ("messages_refused", self._node_refused),
                ("messages_published", self._node_published),
            ):
                count = _count(values.get(key))
                if count is not None:
                    table[status.name] = count
            if status.name.rsplit("/", 1)[-1] in graph.NODE_NAMES:
                last = self._heard.get(status.name)
                if last is None or stamp > last[1]:
                    self._advanced = now
                self._heard[status.name] = (now, stamp)
            error = error_of(status)
            if error is not None and not self.done.done():
                self._wall_end = time.monotonic()
                self.done.set_result(error)

    def _check_done(self) -> None:
        last = self.n_blocks - 1
        if self._state_k >= last and self._conv_k >= last and not self.done.done():
            self._wall_end = time.monotonic()
            self.done.set_result(None)

    def stall(self, now: float | None = None) -> str | None:
        """Why the run is stuck, naming the node, or None while it moves.

        A graph node heard once and then silent for :data:`SILENT_NODE_S` is stopped or
        frozen; no node reporting a later sim time for :data:`NO_PROGRESS_S` is a stall,
        and the node that is furthest behind is the one the loop waits on.
        """
        now = time.monotonic() if now is None else now
        for name, (heard, stamp) in sorted(self._heard.items()):
            if now - heard > SILENT_NODE_S:
                return (
                    f"{name.lstrip('/')} has published nothing on /diagnostics for "
                    f"{now - heard:.0f} s (it does every second): it is stopped or frozen "
                    f"at t = {stamp * 1e-9:.3f} s sim time, and the run waits for it"
                )
        per_block = 0.0
        if self._wall0 is not None and self._state_k > self._first_k:
            per_block = (now - self._wall0) / (self._state_k - self._first_k)
        bound = max(NO_PROGRESS_S, 10.0 * per_block)
        if self._heard and now - self._advanced > bound:
            name, (_, stamp) = min(self._heard.items(), key=lambda item: item[1][1])
            reached = ", ".join(
                f"{n.lstrip('/')} {t * 1e-9:.3f} s" for n, (_, t) in sorted(self._heard.items())
            )
            return (
                f"no node has moved on for {now - self._advanced:.0f} s: the run waits on "
                f"{name.lstrip('/')}, furthest behind at t = {stamp * 1e-9:.3f} s sim time "
                f"(reached: {reached})"
            )
        return None

    @property
    def progress(self) -> float:
        """Fraction of the run computed."""
        return (self._state_k + 1) / self.n_blocks

    def summary(self) -> Summary:
        """The summary of what arrived so far."""
        t = self.totals
        sim_s = t.sim_time_s
        # Wall time from the first state block to the end, scaled to the whole run (the
        # first block's own time is not measured): start-up and discovery excluded.
        blocks = self._state_k + 1
        measured = blocks - 1 - self._first_k
        if self._wall0 is None or measured <= 0:
            wall = 0.0
        else:
            wall = ((self._wall_end or time.monotonic()) - self._wall0) * blocks / measured
        return Summary(
            **t.as_dict(),
            wall_time_s=wall,
            real_time_factor=sim_s / wall if wall > 0 else math.inf,
            messages_dropped=self._gaps,
            messages_refused=sum(self._node_refused.values()),
            messages_published=sum(self._node_published.values()),
        )


# --------------------------------------------------------------------------- CLI


def build_parser() -> Any:
    """The ``summary`` command line."""
    import argparse

    from regen_suspension.cli import positive_seconds

    p = argparse.ArgumentParser(
        prog="summary",
        description="Print the summary of a run of the graph in this namespace (the one "
        "simulate prints) when the run ends: the road's duration and rates are read from "
        "its parameters. Started beside the graph (the launch file does), the nodes wait "
        "for it (their wait_for parameter), so it counts every block.",
    )
    p.add_argument("--road", default="road_profile_node", help="the road node (in this namespace)")
    p.add_argument("--summary-json", type=Path, help="also write the summary as JSON")
    p.add_argument(
        "--timeout",
        type=positive_seconds,  # nan waited for ever
        default=60.0,
        help="wall seconds to wait for the road's parameters",
    )
    return p


def road_timing_of(values: Mapping[str, Any]) -> tuple[int, int]:
    """(blocks, block ns) of a finite run from the road's parameters.

    Raises:
        ValueError: an endless run (duration 0) or parameters the road refuses.
    """
    from road_profile_node import config

    road = config.from_params(values)
    if road.n_blocks is None:
        raise ValueError("the road runs until stopped (duration 0): a summary needs an end")
    return road.n_blocks, road.timing.block_ns


def main(argv: Sequence[str] | None = None) -> int:
    """Wait for the run, print its summary; 0 when complete, 1 on an error, 130 on Ctrl-C."""
    import json
    import sys

    from regen_graph import stop
    from regen_graph.node_support import make_executor, read_parameters
    from regen_suspension.cli import init_ros, user_args

    full = list(sys.argv) if argv is None else ["summary", *argv]
    args = build_parser().parse_args(user_args(full, "summary"))
    init_ros(full)
    executor = make_executor()
    probe = Node("summary_probe")
    executor.add_node(probe)
    nodes: list[Node] = [probe]
    code = 0
    try:
        road = f"{probe.get_namespace().rstrip('/')}/{args.road}"
        end = time.monotonic() + args.timeout

        def spin_until(done: Any, what: Any) -> None:
            while not done():
                if stop.requested():
                    raise KeyboardInterrupt
                if time.monotonic() > end:
                    raise TimeoutError(f"{what()} within {args.timeout:g} s")
                executor.spin_once(timeout_sec=0.05)

        names = ("duration", "physics_rate_hz", "exchange_rate_hz")
        values = read_parameters(probe, {road: list(names)}, spin_until)[road]
        n_blocks, block_ns = road_timing_of(values)
        collector = SummaryCollector(n_blocks, block_ns)
        nodes.append(collector)
        executor.add_node(collector)
        stopped = stop.spin_until_stopped(executor, collector, collector.done)
        summary = collector.summary()
        print(summary.text(), flush=True)
        if args.summary_json is not None:
            args.summary_json.write_text(
                json.dumps(summary.as_dict(), indent=2, sort_keys=True) + "\n", encoding="utf-8"
            )
        if stopped:
            code = 130
        elif collector.done.result() is not None:
            print(f"error: the run ended: {collector.done.result()}", file=sys.stderr)
            code = 1
    except KeyboardInterrupt:
        code = 130
    except (TimeoutError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 1
    finally:
        executor.shutdown()
        for n in reversed(nodes):
            n.destroy_node()
        stop.shutdown()
    return code


if __name__ == "__main__":
    import sys

    sys.exit(main())
