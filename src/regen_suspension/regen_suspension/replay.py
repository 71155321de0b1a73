"""``ros2 run regen_suspension replay BAG``: publish a bag again, owning ``/clock``.

:class:`Replayer` publishes the stored bytes as they are (no decode, no re-encode), in
log-time order, either

* at their recorded timing scaled by ``rate`` (sim seconds per wall second), or
* in lockstep with a live car (``lockstep=True``): road block k+W goes out only once the
  loop has taken block k, which the converter's law for block k+1 says (blocks 0..W−1 at
  once), exactly as the road node does (:class:`~regen_graph.lockstep.SendWindow`), and
  ``/clock`` carries the sim time through which the loop has computed. An ERROR status on
  ``/diagnostics`` (a node refused a block) or an ack that does not fit the window ends
  the replay with that error. Any other replayed topic goes out in log-time order
  between the road blocks.

Replaying the whole bag gives the recorded payloads byte for byte. Replaying only
``/road/profile`` into a live car, controller and converter re-runs the rest of the graph
on the recorded road: the what-if (``simulate --replay-road``).

``/clock``: when the bag's ``/clock`` is replayed its recorded messages are published; else
the replayer publishes its own (rate mode: the log time of each message as it goes out;
lockstep: the end of the last block the loop has taken).

A damaged bag is replayed as far as it is readable, after the replayer has said what was
lost (:attr:`BagReader.problems`).
"""

from __future__ import annotations

import argparse
import bisect
import math
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock

from regen_graph import graph, stop
from regen_graph.lockstep import MAX_LOOKAHEAD_BLOCKS, BlockRefused, SendWindow
from regen_graph.node_support import error_of, missing_subscribers, subscription
from regen_suspension.bag import (
    NS_PER_S,
    BagError,
    BagReader,
    leading_stamp_reader,
    parse_topic_list,
)
from regen_suspension.cli import init_ros, positive_seconds, user_args, wall_seconds
from regen_suspension.record import import_msg_type

NODE_NAME = "replayer"
ROAD = graph.ROAD_PROFILE.name
STATE = graph.SUSPENSION_STATE.name
LAW = graph.ACTUATOR_LAW.name
CLOCK = graph.CLOCK.name


def qos_for_replay(topic: str, offered: Sequence[dict[str, Any]]) -> QoSProfile:
    """The QoS to publish a topic with: the contract's, else what was offered when recorded.

    DDS does not tell a subscriber the publisher's history depth, so a recorded offer has
    none; the depth is the contract's loop depth (1000).
    """
    contract = graph.TOPICS_BY_NAME.get(topic)
    if contract is not None:
        return contract.qos
    reliable = bool(offered) and all(q.get("reliability") == "reliable" for q in offered)
    latched = bool(offered) and all(q.get("durability") == "transient_local" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=graph.LOOP_QOS.depth,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if reliable or not offered
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


@dataclass
class ReplayResult:
    """What a replay did.

    Attributes:
        bag: The bag replayed.
        published: Messages published per topic.
        clock_published: ``/clock`` messages the replayer made itself.
        start_ns: Log time of the first message published (ns).
        end_ns: Log time of the last (ns).
        wall_s: Wall time from the first to the last message (s).
        lost: What could not be read from the bag.
        error: Why the replay stopped early (None when it completed).
        acked_blocks: Lockstep: road blocks the car computed.
    """

    bag: Path
    published: dict[str, int] = field(default_factory=dict)
    clock_published: int = 0
    start_ns: int = 0
    end_ns: int = 0
    wall_s: float = 0.0
    lost: list[str] = field(default_factory=list)
    error: str | None = None
    acked_blocks: int = 0

    @property
    def complete(self) -> bool:
        """True when every readable message was published (and acknowledged in lockstep)."""
        return self.error is None

    def summary(self) -> str:
        """Lines for the command line."""
        n = sum(self.published.values())
        lines = [
            f"replayed {n} messages of {self.bag} from {self.start_ns / NS_PER_S:.3f} s to "
            f"{self.end_ns / NS_PER_S:.3f} s (sim) in {self.wall_s:.2f} s wall",
        ]
        lines += [f"  {t}: {c}" for t, c in sorted(self.published.items())]
        if self.clock_published:
            lines.append(f"  /clock (made by the replayer): {self.clock_published}")
        lines += [f"  lost: {p}" for p in self.lost]
        if self.error:
            lines.append(f"  stopped early: {self.error}")
        return "\n".join(lines)


class Replayer(Node):
    """Publishes a bag's messages with their recorded timing or in lockstep with the car.

    Args:
        bag: Bag directory or ``.mcap`` file (or an open :class:`BagReader`, which the
            replayer then owns).
        topics: Topics to publish (all of the bag's when None); an unknown name is an error
            that lists the bag's topics.
        rate: Sim seconds per wall second (rate mode; in lockstep mode, when given, road
            blocks also wait for their wall time).
        lockstep: Gate the road on the live loop's ``/actuator/law`` (see module doc).
        lookahead: W, road blocks sent ahead of the car's progress.
        clock: Publish ``/clock`` (the recorded one when replayed, else our own).
        wait_for_subscribers_s: Before starting, wait up to this long (wall s) until every
            replayed topic has a subscriber.
        stall_timeout_s: Lockstep: give up when the car has not answered for this long.
        recorder_lag: Lockstep: R, road blocks sent ahead of a recorder's progress on
            ``record/progress``, as the road node's ``recorder_lag_blocks`` (None: no
            recorder holds the road).
        start: Start at once (else call :meth:`start`).
        node_name: Node name (default ``replayer``; in lockstep the road's,
            ``road_profile_node``: it takes the road's place, and the graph's nodes wait for
            the road by name before their first message on the road's ack).
        **kwargs: Passed to :class:`rclpy.node.Node`.

    Raises:
        BagError: a missing or unreadable bag, an unknown topic, or options that do not
            go together (e.g. lockstep while replaying ``/suspension/state`` itself).
    """

    def __init__(
        self,
        bag: Path | str | BagReader,
        topics: Iterable[str] | None = None,
        *,
        rate: float | None = None,
        lockstep: bool = False,
        lookahead: int = 2,
        clock: bool = True,
        wait_for_subscribers_s: float = 1.0,
        stall_timeout_s: float = 30.0,
        recorder_lag: int | None = None,
        start: bool = True,
        node_name: str | None = None,
        **kwargs: Any,
    ) -> None:
        if rate is not None and not (rate > 0.0 and math.isfinite(rate)):
            raise BagError(f"rate = {rate}: allowed a finite factor > 0 (sim s per wall s)")
        if not 1 <= lookahead <= MAX_LOOKAHEAD_BLOCKS:
            raise BagError(f"lookahead = {lookahead}: allowed 1 to {MAX_LOOKAHEAD_BLOCKS} blocks")
        self.reader = bag if isinstance(bag, BagReader) else BagReader(bag)
        try:
            selected = (
                list(self.reader.topics)
                if topics is None
                else self.reader.check_topics(parse_topic_list(list(topics)))
            )
            if lockstep:
                if ROAD not in selected:
                    raise BagError(
                        f"--lockstep paces the road on the car: {ROAD} must be replayed "
                        f"(selected: {', '.join(selected)})"
                    )
                for own in (STATE, CLOCK):
                    if own in selected:
                        raise BagError(
                            f"--lockstep runs a live car (its {STATE}) and publishes {CLOCK} "
                            f"from its progress: leave {own} out of the replayed topics "
                            f"(e.g. --topics {ROAD})"
                        )
        except BagError:
            self.reader.close()
            raise
        if node_name is None:
            node_name = graph.ROAD_PROFILE.publisher if lockstep else NODE_NAME
        super().__init__(node_name, **kwargs)
        self.topics = selected
        self.rate = rate
        self.lockstep = lockstep
        self.lookahead = lookahead
        self.own_clock = clock and CLOCK not in selected
        self.wait_for_subscribers_s = wait_for_subscribers_s
        self.stall_timeout_s = stall_timeout_s
        self.done: Future = Future()
        self.result = ReplayResult(self.reader.path)
        self._pubs: dict[str, Any] = {}
        for name in selected:
            info = self.reader.topics[name]
            cls = import_msg_type(info.msg_type)
            # Relative: a bag replays into the replayer's namespace (see record).
            self._pubs[name] = self.create_publisher(
                cls, name.lstrip("/"), qos_for_replay(name, info.offered_qos_profiles)
            )
        self._clock_pub = (
            self.create_publisher(Clock, graph.CLOCK.relative, graph.CLOCK_QOS)
            if self.own_clock
            else None
        )
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._last_ack_wall = time.monotonic()
        self._road_stamps: list[int] = []
        self._window = SendWindow(lookahead)
        if lockstep:
            self._road_stamps = self._scan_road_stamps()
            n_road = max(len(self._road_stamps), 1)
            self._window = SendWindow(lookahead, n_road, recorder_lag)
            subscription(self, graph.ACTUATOR_LAW, self._on_law, raw=True)
            if recorder_lag is not None:
                subscription(self, graph.RECORD_PROGRESS, self._on_record_progress)
            subscription(self, graph.DIAGNOSTICS, self._on_diagnostics)
        for p in self.reader.problems:
            self.get_logger().warning(f"bag {self.reader.path}: {p}; replaying what is readable")
        self._thread: threading.Thread | None = None
        self.get_logger().info(
            f"replaying {', '.join(selected)} from {self.reader.path} "
            + ("in lockstep with the car" if lockstep else f"at {rate or 1.0:g}× real time")
        )
        if start:
            self.start()

    # ------------------------------------------------------------------ control

    def start(self) -> None:
        """Start publishing (in a thread of its own); :attr:`done` completes at the end."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="replayer", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop publishing early."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    def close(self) -> None:
        """Stop, wait for the publishing thread and close the bag."""
        self.stop()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10.0)
        self.reader.close()

    def destroy_node(self) -> None:
        """Stop and close, then destroy the node."""
        try:
            self.close()
        finally:
            super().destroy_node()

    # ------------------------------------------------------------------ lockstep

    def _scan_road_stamps(self) -> list[int]:
        read = leading_stamp_reader(self.reader.topics[ROAD].msg_type)
        stamps = []
        for m in self.reader.messages([ROAD]):
            t = read(m.data) if read is not None else None
            stamps.append(m.log_time_ns if t is None else t)
        return stamps

    def _on_law(self, raw: bytes) -> None:
        """Law j (stamped at the start of road block j, or at the end of the last) acks j−1."""
        try:
            stamp, _ = graph.decode_record(raw, graph.LAW_CHANNELS)
            j = bisect.bisect_left(self._road_stamps, stamp)
            if j < len(self._road_stamps) and self._road_stamps[j] != stamp:
                raise BlockRefused(LAW, stamp, None, "stamp between two recorded road blocks")
            if j == 0:
                return  # the law for block 0: the loop starts
            with self._cond:
                self._window.ack(LAW, stamp, j - 1)
                self._last_ack_wall = time.monotonic()
                self._cond.notify_all()
        except (BlockRefused, ValueError) as exc:
            self._fail(f"{NODE_NAME} refused {exc}")
            return
        self.result.acked_blocks = j
        if self._clock_pub is not None:
            self._clock_pub.publish(graph.encode_clock(stamp))
            self.result.clock_published += 1

    def _on_record_progress(self, msg: Any) -> None:
        """A recorder holds every per-block message through the reported stamp."""
        stamp = graph.from_time_msg(msg.clock)
        with self._cond:
            if stamp >= graph.RECORD_RELEASED_NS:
                self._window.follow(None)
            else:
                self._window.follow(bisect.bisect_right(self._road_stamps, stamp) - 1)
            self._cond.notify_all()

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            error = error_of(status)
            if error is not None:
                self._fail(error)

    def _fail(self, error: str) -> None:
        """End the replay with ``error`` (the first one)."""
        with self._cond:
            if self.result.error is None:
                self.result.error = error
            self._stop.set()
            self._cond.notify_all()

    def _wait_for(self, ready: Callable[[], bool]) -> bool:
        """Block (holding the condition) until ``ready()``; False when stopped or stalled."""
        with self._cond:
            while not ready():
                if self._stop.is_set():
                    return False
                if time.monotonic() - self._last_ack_wall > self.stall_timeout_s:
                    self.result.error = (
                        f"the car has not answered for {self.stall_timeout_s:g} s (last "
                        f"{LAW} for block {self._window.acked + 1}): is the graph running?"
                    )
                    return False
                self._cond.wait(timeout=0.1)
        return True

    def _wait_for_ack(self, k: int) -> bool:
        """Block until road block k may go out; False when stopped or stalled."""
        return self._wait_for(lambda: k in self._window.due())

    def _wait_until_done(self) -> None:
        """Block until the loop has taken every road block (or stopped or stalled)."""
        self._wait_for(lambda: self._window.done)

    # ------------------------------------------------------------------ worker

    def _wait_subscribers(self) -> str | None:
        """Wait for the readers; returns why the run cannot start (None when it can)."""
        if self.lockstep:
            # The road's consumer must get the first block (the topics are volatile): wait
            # for the car, as the road node does, up to the stall timeout.
            road = self._pubs[ROAD]
            needed = graph.required_subscribers(graph.ROAD_PROFILE)
            since = logged = time.monotonic()
            while (missing := missing_subscribers(self, road, needed)) and not self._stop.wait(
                0.02
            ):
                if time.monotonic() - since > self.stall_timeout_s:
                    return (
                        f"the car has not answered for {self.stall_timeout_s:g} s: "
                        f"{', '.join(missing)} has not subscribed to {ROAD} (nothing was sent)"
                    )
                if time.monotonic() - logged > 10.0:
                    logged = time.monotonic()
                    self.get_logger().info(f"waiting for {', '.join(needed)} to take {ROAD}")
        end = time.monotonic() + self.wait_for_subscribers_s
        missing = list(self.topics)
        while missing and time.monotonic() < end and not self._stop.is_set():
            # matched in DDS, not only announced in the ROS graph: a subscriber the graph
            # already lists may not receive yet
            missing = [t for t in self.topics if self._pubs[t].get_subscription_count() == 0]
            time.sleep(0.02)
        if missing and self.wait_for_subscribers_s > 0:
            self.get_logger().info(f"nobody subscribes to {', '.join(missing)} yet; starting")
        if self.own_clock and self.count_publishers(graph.CLOCK.relative) > 1:
            self.get_logger().warning(
                f"another node publishes {CLOCK} (the road node?): two clocks will fight"
            )
        return None

    def _wait_for_acks(self, timeout_s: float = 5.0) -> None:
        """Let every reliable subscriber acknowledge what was published before we end.

        A process that exits right after its last publish can take messages still in
        flight (or history still owed to a late-matched reader) with it.
        """
        pubs = [*self._pubs.values(), *([self._clock_pub] if self._clock_pub else [])]
        end = time.monotonic() + timeout_s
        late = [
            p.topic_name
            for p in pubs
            if not p.wait_for_all_acked(Duration(seconds=max(0.0, end - time.monotonic())))
        ]
        if late:
            self.get_logger().warning(
                f"not every subscriber acknowledged {', '.join(late)} within {timeout_s:g} s"
            )

    def _run(self) -> None:
        res = self.result
        try:
            res.error = self._wait_subscribers()
            wall0: float | None = None
            t0 = 0
            road_k = 0
            last_clock = -1
            n_road = len(self._road_stamps)

            def lost(msg: str) -> None:
                self.get_logger().warning(f"bag {self.reader.path}: {msg}")

            for m in self.reader.messages(self.topics, on_problem=lost):
                if res.error is not None:
                    break  # the car never came
                if self._stop.is_set():
                    res.error = res.error or "stopped"
                    break
                if wall0 is None:
                    wall0 = time.monotonic()
                    t0 = m.log_time_ns
                    res.start_ns = t0
                if self.lockstep and m.topic == ROAD:
                    if not self._wait_for_ack(road_k):
                        res.error = res.error or "stopped"
                        break
                    with self._cond:
                        self._window.mark_sent(road_k)
                    road_k += 1
                if self.rate is not None:
                    due = wall0 + (m.log_time_ns - t0) / NS_PER_S / self.rate
                    delay = due - time.monotonic()
                    if delay > 0 and self._stop.wait(delay):
                        res.error = "stopped"
                        break
                if (
                    self._clock_pub is not None
                    and not self.lockstep
                    and m.log_time_ns > last_clock
                ):
                    self._clock_pub.publish(Clock(clock=graph.to_time_msg(m.log_time_ns)))
                    res.clock_published += 1
                    last_clock = m.log_time_ns
                self._pubs[m.topic].publish(m.data)
                res.published[m.topic] = res.published.get(m.topic, 0) + 1
                res.end_ns = m.log_time_ns
            if self.lockstep and res.error is None and n_road:
                # the run is complete when the loop has taken the last road block
                self._wait_until_done()
                if not self._window.done and res.error is None:
                    res.error = "stopped before the loop took the last road block"
            res.wall_s = 0.0 if wall0 is None else time.monotonic() - wall0
            self._wait_for_acks()
        except Exception as exc:  # the thread must always complete `done`
            res.error = f"{type(exc).__name__}: {exc}"
        res.lost = list(self.reader.problems)
        if res.error and res.error != "stopped":
            self.get_logger().error(f"replay stopped early: {res.error}")
        if not self.done.done():
            self.done.set_result(res)


# --------------------------------------------------------------------------- the road of a bag


def road_timing(bag: Path | str | BagReader) -> tuple[int, int]:
    """(number of road blocks, block duration ns) of a recorded run.

    Raises:
        BagError: the bag has no ``/road/profile`` (or fewer than two blocks).
    """
    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    try:
        reader.check_topics([ROAD])
        read = leading_stamp_reader(reader.topics[ROAD].msg_type)
        stamps = [
            (read(m.data) if read is not None else None) or m.log_time_ns
            for m in reader.messages([ROAD])
        ]
    finally:
        if not isinstance(bag, BagReader):
            reader.close()
    if len(stamps) < 2:
        raise BagError(f"{reader.path} has {len(stamps)} road block(s): need at least 2")
    return len(stamps), int(np.median(np.diff(stamps)))


# --------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    """The ``replay`` command line."""
    p = argparse.ArgumentParser(
        prog="replay",
        description="Publish a recorded bag again, owning /clock: at the recorded timing "
        "(--rate), or in lockstep with a live car (--lockstep, e.g. --topics /road/profile "
        "to re-run the rest of the graph on a recorded road).",
    )
    p.add_argument("bag", type=Path, help="bag directory (or .mcap file)")
    p.add_argument(
        "--topics",
        action="append",
        default=[],
        metavar="T1,T2",
        help="only these topics (default: all of the bag's)",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="FACTOR",
        help="sim seconds per wall second (default 1)",
    )
    mode.add_argument(
        "--lockstep",
        action="store_true",
        help="as fast as the live car answers: road block k+W after its state k",
    )
    p.add_argument("--lookahead", type=int, default=2, metavar="W", help="lockstep blocks ahead")
    p.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    p.add_argument(
        "--wait-subscribers",
        type=wall_seconds,
        default=2.0,
        metavar="S",
        help="wait up to S wall seconds for subscribers before starting (default 2)",
    )
    p.add_argument(
        "--stall-timeout",
        type=positive_seconds,
        default=30.0,
        metavar="S",
        help="lockstep: give up when the car is silent this long (default 30 s)",
    )
    p.add_argument(
        "--linger",
        type=wall_seconds,
        default=1.0,
        metavar="S",
        help="stay up S wall seconds after the last message so it is delivered (default 1)",
    )
    p.add_argument("--info", action="store_true", help="only print what the bag holds")
    return p


def bag_info(reader: BagReader) -> str:
    """``ros2 bag info``-like lines."""
    lines = [
        f"bag:       {reader.path}",
        f"file:      {reader.mcap_path.name} ({reader.mcap_path.stat().st_size} bytes, "
        + ("complete" if reader.complete else "not closed")
        + ")",
        f"duration:  {(reader.end_ns - reader.start_ns) / NS_PER_S:.3f} s "
        f"(sim {reader.start_ns / NS_PER_S:.3f} to {reader.end_ns / NS_PER_S:.3f} s)",
        f"messages:  {reader.message_count}",
        "topics:",
    ]
    width = max((len(t) for t in reader.topics), default=0)
    for t in sorted(reader.topics.values(), key=lambda t: t.name):
        lines.append(f"  {t.name:{width}s}  {t.msg_type:40s} {t.message_count:8d}")
    lines += [f"problem:   {p}" for p in reader.problems]
    if (loss := reader.loss_summary()) is not None:
        lines.append(f"lost:      {loss}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Replay a bag; returns the exit code (1 on a bad bag or option, 3 if it stalled)."""
    full = list(sys.argv) if argv is None else ["replay", *argv]
    args = build_parser().parse_args(user_args(full, "replay"))
    try:
        reader = BagReader(args.bag)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.info:
        with reader:
            reader.verify()
            print(bag_info(reader))
        return 0
    reader.verify()  # say what was lost before publishing anything
    for p in reader.problems:
        print(f"warning: {p}; replaying what is readable", file=sys.stderr)
    if (loss := reader.loss_summary()) is not None:
        print(f"warning: {loss}", file=sys.stderr)
    init_ros(full)
    node: Replayer | None = None
    code = 0
    try:
        topics = parse_topic_list(args.topics) if args.topics else None
        node = Replayer(
            reader,
            topics,
            rate=args.rate if args.rate is not None else (None if args.lockstep else 1.0),
            lockstep=args.lockstep,
            lookahead=args.lookahead,
            clock=not args.no_clock,
            wait_for_subscribers_s=args.wait_subscribers,
            stall_timeout_s=args.stall_timeout,
        )
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
        executor.add_node(node)
        if stop.spin_until_stopped(executor, node, node.done):
            print(f"interrupted; {node.result.summary()}")
        else:
            end = time.monotonic() + max(args.linger, 0.0)
            while time.monotonic() < end and not stop.requested():
                executor.spin_once(timeout_sec=0.05)
            res = node.result
            print(res.summary())
            if res.error:
                code = 3
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 1
        reader.close()
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is not None:
            print(node.result.summary())
    finally:
        if node is not None:
            node.destroy_node()
        stop.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
