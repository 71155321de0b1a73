"""``ros2 run regen_suspension record``: record the graph into a rosbag2-compatible MCAP bag.

:class:`Recorder` is a node: ``simulate --record DIR``, the launch file and ``ros2 run``
start it as a process of its own (``simulate --recorder inline`` adds it to simulate's
executor instead). It subscribes with ``raw=True`` (the bytes as
they arrived, never decoded) using the contract's QoS (reliable, volatile: started beside
the graph under launch, it is in the nodes' ``wait_for``, so they hold their first messages
until it has subscribed), and stores every message at its own sim stamp (see
:mod:`regen_suspension.bag`). In the process of a composed run it takes the per-block
topics from the publishers instead (``tapped``, :meth:`Recorder.tap`): the same bytes, without
a DDS take each. Chunks reach the file at least every ``flush_period_s`` of sim
time (0.5 s by default) and every ``flush_wall_period_s`` of wall time, so a recorder
killed with SIGKILL loses at most that much; ``record --recover BAG`` then makes the bag
whole again.

Times: a message is filed at its own sim stamp (``header.stamp``, or ``clock`` for
``/clock``), read from the bytes; a stampless one (``std_msgs/String``) at the last
``/clock``; a stamp more than 10 s away from the last ``/clock`` (a node stamping with the
wall clock) is replaced by the last ``/clock`` too, and counted in a warning at the end.

Flow control: ``--progress`` (what ``simulate --record`` and the launch file's ``record:=``
start it with) publishes on ``record/progress`` how far the recording has got: the least of
the last stamps of the per-block topics (``graph.PER_BLOCK_TOPICS``), every
``graph.RECORD_PROGRESS_EVERY`` messages of those and 20 times a second. A road with
``recorder_lag_blocks`` = R sends no block more than R beyond it, so a recorder in a process
of its own (the recording's work on another core) that falls behind slows the run instead
of losing messages at the writers; after a failed write it reports
``graph.RECORD_RELEASED_NS`` and holds the road no longer. On SIGINT or SIGTERM it first
takes what has arrived (until ``DRAIN_QUIET_S`` pass without a message), then closes the
bag.

Topics: by default every topic of the contract (``graph.ALL_TOPICS``) and every other topic
that appears on the graph (discovered once a second; ``/rosout``, ``/parameter_events`` and
hidden topics excepted), each registered in the bag at its first message with the QoS its
publishers offer. Names are the recorder's namespace's: started with ``-r __ns:=/car2`` it
records ``/car2/suspension/state`` as ``/suspension/state`` (and a topic outside its
namespace by its full name), so a bag replays into a graph in any namespace.
"""

from __future__ import annotations

import argparse
import importlib
import struct
import sys
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from regen_graph import graph, stop
from regen_graph.node_support import PublishTap
from regen_suspension.bag import (
    BagError,
    BagWriteError,
    BagWriter,
    StampReader,
    StorageOptions,
    TopicInfo,
    default_bag_name,
    leading_stamp_reader,
    message_definition,
    parse_topic_list,
    qos_profile_dict,
    recover_bag,
)
from regen_suspension.cli import init_ros, user_args

NODE_NAME = graph.RECORDER
IGNORED_TOPICS = frozenset({"/rosout", "/parameter_events", graph.RECORD_PROGRESS.name})
_TIMER_PERIOD_S = 0.25
_PROGRESS_PERIOD_S = 0.05
PROGRESS_EVERY = graph.RECORD_PROGRESS_EVERY
"""Messages of the per-block topics between two progress reports (about 4 blocks)."""
DRAIN_QUIET_S = 0.2
"""After a stop request, the recorder takes messages until this long (wall s) passes
without one (at most ``DRAIN_MAX_S``), then closes the bag."""
DRAIN_MAX_S = 10.0
_PER_BLOCK = frozenset(t.name for t in graph.PER_BLOCK_TOPICS)
_STAMP_LE = struct.Struct("<iI")
_FOREIGN_STAMP_NS = 10 * 1_000_000_000
"""A stamp this far from the last ``/clock`` is not sim time (10 s; lockstep runs ahead by
a few blocks at most)."""
_DISCOVERY_PERIOD_S = 1.0


def msg_type_name(cls: Any) -> str:
    """``package/msg/Type`` of an rclpy message class."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def import_msg_type(name: str) -> Any:
    """The rclpy message class of ``package/msg/Type``.

    Raises:
        BagError: the package or the type cannot be imported here.
    """
    parts = name.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise BagError(f"{name!r} is not a message type name (package/msg/Type)")
    try:
        module = importlib.import_module(f"{parts[0]}.msg")
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as exc:
        raise BagError(f"message type {name} is not available here: {exc}") from exc


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """An rclpy QoS profile in rosbag2's metadata v9 form."""
    return qos_profile_dict(
        history=qos.history.name.lower(),
        depth=int(qos.depth),
        reliability=qos.reliability.name.lower(),
        durability=qos.durability.name.lower(),
        deadline_ns=qos.deadline.nanoseconds,
        lifespan_ns=qos.lifespan.nanoseconds,
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration_ns=qos.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions),
    )


def _deep(qos: QoSProfile, depth: int = 1000) -> QoSProfile:
    """The contract's QoS with a reader history of at least ``depth``.

    Only reliability, durability, deadline and liveliness decide whether a reader matches;
    the depth is the reader's own, and a deep one keeps a recorder that falls behind for a
    moment (e.g. ``/clock``, depth 100 in the contract) from losing messages.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(int(qos.depth), depth),
        reliability=qos.reliability,
        durability=qos.durability,
        deadline=qos.deadline,
        lifespan=qos.lifespan,
        liveliness=qos.liveliness,
        liveliness_lease_duration=qos.liveliness_lease_duration,
    )


def adapt_qos_to_offers(offers: Sequence[QoSProfile], depth: int = 1000) -> QoSProfile:
    """rosbag2's rule: reliable / transient-local only when every publisher offers it."""
    reliable = bool(offers) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = bool(offers) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.SYSTEM_DEFAULT,
    )


@dataclass
class _Topic:
    name: str  # in the bag: relative to the recorder's namespace, made absolute
    msg_type: str
    qos: QoSProfile
    stamp: StampReader | None
    is_clock: bool
    channel: int | None = None
    resolved: str = ""  # on the wire
    slot: int = -1  # its place in the progress marks (a per-block topic), else -1


class Recorder(Node):
    """Records topics into a bag directory, as the serialized bytes that arrived.

    Args:
        output: Bag directory to create (must not exist, or be empty).
        topics: Topics to record; None records the contract's topics and, with
            ``discover``, every other topic that appears.
        discover: Also record topics found on the graph (default: only when ``topics`` is
            None).
        storage: Chunking, compression and flush options.
        progress: Publish how far the recording has got on ``record/progress`` (see the
            module doc), for a road that waits for it.
        tapped: Contract topics (names) to take from a
            :class:`~regen_graph.node_support.PublishTap` (:meth:`tap`) instead of
            subscribing: for a recorder in the process that publishes them.
        node_name: Node name.
        **kwargs: Passed to :class:`rclpy.node.Node` (e.g. ``context``).

    Raises:
        BagError: the output exists and is not empty, a bad option, a topic name that is
            not valid, or a contract type without a message definition.
    """

    def __init__(
        self,
        output: Path | str,
        topics: Sequence[str] | None = None,
        *,
        discover: bool | None = None,
        storage: StorageOptions | None = None,
        progress: bool = False,
        tapped: Collection[str] = (),
        node_name: str = NODE_NAME,
        **kwargs: Any,
    ) -> None:
        wanted = None if topics is None else parse_topic_list(list(topics))
        self._discover = (wanted is None) if discover is None else bool(discover)
        self._bag = BagWriter(Path(output), storage, {"recorded_by": "regen_suspension record"})
        super().__init__(node_name, **kwargs)
        self.bag_path = self._bag.path
        self._topics: dict[str, _Topic] = {}
        self._wanted: set[str] | None = None if wanted is None else set(wanted)
        self._sim_now_ns = 0
        self._clock_seen = False
        self._foreign_stamps = 0
        self._failure: BagError | None = None
        self._failure_raised = False
        self._closed = False
        self._marks: list[int | None] = []  # the last stamp of each per-block topic
        self._unreported = [0]  # per-block messages since the last progress report
        self._taken = [0]
        self._reported_ns = -1
        self._progress_pub = None
        if progress:
            self._progress_pub = self.create_publisher(
                graph.RECORD_PROGRESS.msg_type,
                graph.RECORD_PROGRESS.relative,
                graph.RECORD_PROGRESS.qos,
            )
        self._tapped: list[_Topic] = []  # by their tap keys
        self._tap_keys: dict[str, int] = {}
        self._tap_queue: list[tuple[int, bytes]] = []
        for t in graph.ALL_TOPICS:
            if wanted is None or t.name in wanted:
                if t.name in tapped:
                    self._take_from_tap(t)
                else:
                    self._subscribe(
                        t.relative, msg_type_name(t.msg_type), t.msg_type, _deep(t.qos)
                    )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._flush_timer = self.create_timer(_TIMER_PERIOD_S, self._on_timer, clock=steady)
        if self._progress_pub is not None:
            self.create_timer(_PROGRESS_PERIOD_S, self._report_progress, clock=steady)
        self._pending = set() if wanted is None else set(wanted) - set(self._topics)
        self._discovery_timer = None
        if self._discover or self._pending:
            self._discovery_timer = self.create_timer(
                _DISCOVERY_PERIOD_S, self._discover_topics, clock=steady
            )
        self.get_logger().info(
            f"recording {len(self._topics)} topics into {self.bag_path}"
            + (", and any other topic that appears" if self._discover else "")
            + (
                f"; waiting for publishers of {', '.join(sorted(self._pending))}"
                if self._pending
                else ""
            )
        )

    # ------------------------------------------------------------------ subscriptions

    def bag_name(self, resolved: str) -> str:
        """The name a topic on the wire has in the bag: relative to our namespace."""
        ns = self.get_namespace().rstrip("/")
        if ns and resolved.startswith(ns + "/"):
            return resolved[len(ns) :]
        return resolved

    def _subscribe(self, wire: str, msg_type: str, cls: Any, qos: QoSProfile) -> None:
        """Subscribe to ``wire`` (relative: in our namespace; or absolute)."""
        message_definition(msg_type)  # fail now, not at the first message
        st = _Topic(
            "",
            msg_type,
            qos,
            leading_stamp_reader(msg_type),
            msg_type == "rosgraph_msgs/msg/Clock",
        )
        sub = self.create_subscription(cls, wire, self._callback(st), qos, raw=True)
        st.resolved = sub.topic_name
        st.name = self.bag_name(st.resolved)
        self._add(st)

    def _take_from_tap(self, topic: graph.Topic) -> None:
        """Take ``topic`` from the publishers' tap (:meth:`tap`), not from a subscription."""
        msg_type = msg_type_name(topic.msg_type)
        message_definition(msg_type)
        is_clock = msg_type == "rosgraph_msgs/msg/Clock"
        st = _Topic("", msg_type, topic.qos, leading_stamp_reader(msg_type), is_clock)
        st.resolved = self.resolve_topic_name(topic.relative)
        st.name = self.bag_name(st.resolved)
        self._add(st)
        self._tap_keys[st.resolved] = len(self._tapped)
        self._tapped.append(st)

    def tap(self) -> PublishTap:
        """The tap for the publishers of the ``tapped`` topics (to install before they exist)."""
        return PublishTap(self.get_name(), dict(self._tap_keys), self._tap_queue, self.drain_tap)

    def drain_tap(self) -> None:
        """Record what the tapped publishers have handed over (:meth:`tap`), in their order.

        The tap's hot path: one loop over the waiting messages (each filed at
        :meth:`_file_time`, as a subscribed message is), then one call of the writer for
        them all.
        """
        queue = self._tap_queue
        if not queue:
            return
        items = queue[:]
        queue.clear()
        self._taken[0] += len(items)
        if self._closed:
            return
        topics, marks, file_time = self._tapped, self._marks, self._file_time
        batch = []
        try:
            for key, data in items:
                st = topics[key]
                cid = st.channel
                if cid is None:
                    cid = self._open_channel(st)
                t = file_time(st, data)
                batch.append((cid, t, data, t, 0))
                if st.slot >= 0:
                    marks[st.slot] = t
            self._bag.mcap.write_many(batch)
        except (OSError, BagError) as exc:
            self._fail(exc)
            return
        if self._progress_pub is not None:
            self._unreported[0] += len(items)
            if self._unreported[0] >= PROGRESS_EVERY:
                self._report_progress()

    def _file_time(self, st: _Topic, data: bytes) -> int:
        """The sim time (ns) a message of ``st`` is filed at (the module doc's "Times").

        Its own stamp, read from the bytes; a stampless one's, the last sim time; a
        ``/clock`` message's stamp is the sim time from then on.
        """
        if st.stamp is None:  # std_msgs/String and other stampless types
            t = self.sim_time_ns
        elif len(data) >= 12 and data[1] == 1:  # little-endian CDR, the usual case
            sec, nsec = _STAMP_LE.unpack_from(data, 4)
            t = sec * 1_000_000_000 + nsec if sec >= 0 else self.sim_time_ns
        else:
            stamp = st.stamp(data)
            t = self.sim_time_ns if stamp is None else stamp
        if st.is_clock:
            self._sim_now_ns = t
            self._clock_seen = True
        elif self._clock_seen and abs(t - self._sim_now_ns) > _FOREIGN_STAMP_NS:
            # stamped from another clock (a node not on sim time: the wall clock, or 0):
            # file it at the sim time it arrived instead
            t = self._sim_now_ns
            self._foreign_stamps += 1
        return t

    def _add(self, st: _Topic) -> None:
        if st.name in _PER_BLOCK:
            st.slot = len(self._marks)
            self._marks.append(None)
        self._topics[st.name] = st

    def _callback(self, st: _Topic) -> Callable[[bytes], None]:
        """The per-topic hot path: read the stamp from the bytes, append them to the chunk.

        A closure over locals, since every attribute lookup counts at ~10k messages/s.
        """
        write = self._bag.mcap.write
        file_time = self._file_time
        slot = -1  # (st.slot is set once the subscription exists: read at the first message)
        marks = self._marks
        unreported = self._unreported
        report = self._report_progress
        taken = self._taken
        cid = -1

        tap_queue = self._tap_queue

        def on_message(data: bytes) -> None:
            nonlocal cid, slot
            if tap_queue:  # what was published before it, first (e.g. the /clock)
                self.drain_tap()
            taken[0] += 1
            if self._closed:
                return
            try:
                if cid < 0:
                    cid = self._open_channel(st)
                    slot = st.slot
                t = file_time(st, data)
                write(cid, t, data)
                if slot >= 0:  # a per-block topic: the recorder's progress
                    marks[slot] = t
                    unreported[0] += 1
                    if unreported[0] >= PROGRESS_EVERY:
                        report()
            except (OSError, BagError) as exc:
                self._fail(exc)

        return on_message

    def _report_progress(self) -> None:
        """Publish how far the recording has got, when it has got further.

        The least of the per-block topics' last stamps (those seen so far): every message
        of them up to it is in the bag. After a failure, ``RECORD_RELEASED_NS``.
        """
        self._unreported[0] = 0
        if self._progress_pub is None:
            return
        if self._closed:
            progress = graph.RECORD_RELEASED_NS
        else:
            seen = [m for m in self._marks if m is not None]
            if not seen:
                return
            progress = min(seen)
        if progress > self._reported_ns and self.context.ok():
            self._reported_ns = progress
            self._progress_pub.publish(graph.encode_clock(progress))

    def _discover_topics(self) -> None:
        for resolved, types in self.get_topic_names_and_types():
            name = self.bag_name(resolved)
            if name in self._topics or name in IGNORED_TOPICS or topic_or_service_is_hidden(name):
                continue
            if self._wanted is not None and name not in self._wanted:
                continue
            if not self._discover and name not in self._pending:
                continue
            if len(types) != 1:
                self.get_logger().warning(
                    f"not recording {name}: it carries several types ({', '.join(types)})",
                    once=True,
                )
                continue
            try:
                cls = import_msg_type(types[0])
                offers = [i.qos_profile for i in self.get_publishers_info_by_topic(resolved)]
                if not offers:
                    continue
                self._subscribe(resolved, types[0], cls, adapt_qos_to_offers(offers))
            except BagError as exc:
                self.get_logger().warning(f"not recording {name}: {exc}", once=True)
                continue
            self._pending.discard(name)
            self.get_logger().info(f"recording {name} ({types[0]}) too")
        if not self._discover and not self._pending and self._discovery_timer is not None:
            self._discovery_timer.cancel()

    def _open_channel(self, st: _Topic) -> int:
        infos = self.get_publishers_info_by_topic(st.resolved)
        offers = [qos_to_dict(i.qos_profile) for i in infos]
        if not offers:  # the publisher is gone already: keep what we asked for
            offers = [qos_to_dict(st.qos)]
        st.channel = self._bag.add_topic(st.name, st.msg_type, offers)
        return st.channel

    def _on_timer(self) -> None:
        self.drain_tap()
        if self._closed:
            return
        try:
            self._bag.flush_if_older()
        except (OSError, BagError) as exc:
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        """Stop recording; after a failed write, close the bag as far as it got, and say so."""
        if self._failure is None:
            if isinstance(exc, BagWriteError):
                self._failure = BagWriteError(self._bag.salvage(), exc.kept_bytes)
            else:
                self._failure = BagError(f"cannot write to {self.bag_path}: {exc}")
            if self.context.ok():
                self.get_logger().error(str(self._failure))
        self._closed = True
        self._report_progress()  # the road no longer waits for this recorder

    # ------------------------------------------------------------------ results

    @property
    def error(self) -> str | None:
        """Why recording stopped early, or None."""
        return None if self._failure is None else str(self._failure)

    @property
    def messages_taken(self) -> int:
        """Messages that arrived so far (recorded, or dropped after a failure)."""
        return self._taken[0]

    @property
    def progress_ns(self) -> int:
        """The last progress reported on ``record/progress`` (ns; -1: none yet)."""
        return self._reported_ns

    @property
    def recorded_through_ns(self) -> int:
        """How far the recording has got, with or without ``progress`` (ns).

        The least of the per-block topics' last stamps recorded (-1 until each has one;
        ``graph.RECORD_RELEASED_NS`` after a failure): every message of them up to it is
        in the bag.
        """
        if self._closed:
            return graph.RECORD_RELEASED_NS
        self.drain_tap()
        marks = self._marks
        return -1 if not marks or None in marks else min(m for m in marks if m is not None)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages recorded so far, per topic."""
        self.drain_tap()
        return self._bag.message_counts

    @property
    def sim_time_ns(self) -> int:
        """The latest sim time seen (ns): the last ``/clock``, else the last stamp recorded."""
        return self._sim_now_ns if self._clock_seen else self._bag.mcap.last_log_time_ns

    def topics(self) -> list[TopicInfo]:
        """The topics in the bag with their counts."""
        return self._bag.topics()

    def flush(self) -> None:
        """Write everything received so far to the file."""
        self.drain_tap()
        if not self._bag.closed:
            self._bag.flush()

    def close(self) -> Path:
        """Finish the bag (summary, ``metadata.yaml``); idempotent. Returns the bag dir.

        Raises:
            BagError: recording stopped early (:class:`BagWriteError`: a full disk, an I/O
                error; the bag is closed as far as it got and the message says what it
                holds). Raised by the first call after the failure only.
        """
        self.drain_tap()
        self._closed = True
        if not self._bag.closed:
            try:
                self._bag.close()
            except (OSError, BagError) as exc:
                self._fail(exc)
            if self._failure is None and self._foreign_stamps and self.context.ok():
                self.get_logger().warning(
                    f"{self._foreign_stamps} messages were stamped more than 10 s away from "
                    "/clock (a node not on sim time?): they are filed at the sim time they "
                    "arrived"
                )
            if self._failure is None and self.context.ok():  # no logger after Ctrl-C
                n = sum(self._bag.message_counts.values())
                self.get_logger().info(
                    f"recorded {n} messages on {len(self._bag.topics())} topics into "
                    f"{self.bag_path}"
                )
        if self._failure is not None and not self._failure_raised:
            self._failure_raised = True
            raise self._failure
        return self.bag_path

    def destroy_node(self) -> None:
        """Finish the bag, then destroy the node."""
        try:
            self.close()
        finally:
            super().destroy_node()


# --------------------------------------------------------------------------- CLI


def spin_until_shutdown(node: Node, executor: Executor | None = None) -> None:
    """Spin ``node`` until SIGINT / SIGTERM (see :mod:`regen_graph.stop`), then drain it.

    On the EventsExecutor by default (the fastest here), in steps of 0.2 s: a blocking
    ``spin()`` would not return on a signal, and ``spin_once`` returns to Python after
    every message. A :class:`Recorder` then takes what has arrived (:func:`drain`).
    """
    if executor is None:
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    try:
        stop.spin_until_stopped(executor, node)
        if isinstance(node, Recorder):
            drain(node, executor)
    finally:
        executor.remove_node(node)


def drain(
    node: Recorder, executor: Executor, quiet_s: float = DRAIN_QUIET_S, max_s: float = DRAIN_MAX_S
) -> None:
    """Take what has arrived: spin until ``quiet_s`` pass without a message (at most ``max_s``).

    A recorder is stopped once the graph has stopped publishing (``simulate`` stops it
    last): what is still queued for it, or on its way, belongs in the bag.
    """
    now = time.monotonic()
    end, quiet = now + max_s, now + quiet_s
    seen = node.messages_taken
    while now < min(end, quiet) and node.context.ok():
        executor.spin_once(timeout_sec=min(0.05, quiet_s))
        now = time.monotonic()
        if node.messages_taken != seen:
            seen, quiet = node.messages_taken, now + quiet_s


def build_parser() -> argparse.ArgumentParser:
    """The ``record`` command line."""
    p = argparse.ArgumentParser(
        prog="record",
        description="Record the graph's topics into a rosbag2-compatible MCAP bag "
        "(a directory with metadata.yaml and the .mcap). Stop with Ctrl-C. "
        "After a crash, `record --recover BAG` makes the bag whole again.",
    )
    p.add_argument(
        "topics_pos",
        nargs="*",
        metavar="TOPIC",
        help="topics to record (default: every topic of the graph contract, plus any other "
        "topic that appears)",
    )
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        metavar="DIR",
        help="bag directory to create (default: rosbag2_YYYY_MM_DD-HH_MM_SS)",
    )
    p.add_argument(
        "--topics", action="append", default=[], metavar="T1,T2", help="topics, comma separated"
    )
    p.add_argument(
        "--no-discover",
        action="store_true",
        help="record only the contract's (or the given) topics, not others that appear",
    )
    p.add_argument(
        "--compression",
        choices=("none", "zstd", "lz4"),
        default="none",
        help="chunk compression (default none, as rosbag2)",
    )
    p.add_argument(
        "--chunk-size", type=int, default=768 * 1024, metavar="BYTES", help="chunk size"
    )
    p.add_argument(
        "--flush-period",
        type=float,
        default=0.5,
        metavar="SIM_S",
        help="write the open chunk to disk at least every this much sim time (s, <= 1; "
        "bounds what a crash loses)",
    )
    p.add_argument(
        "--flush-wall-period",
        type=float,
        default=1.0,
        metavar="S",
        help="and at least every this much wall time (s)",
    )
    p.add_argument("--fsync", action="store_true", help="fsync after each flush (power loss)")
    p.add_argument(
        "--progress",
        action="store_true",
        help="publish how far the recording has got on record/progress, for a road with "
        "recorder_lag_blocks > 0 to wait for (simulate --record and record:= use it)",
    )
    p.add_argument(
        "--recover",
        type=Path,
        metavar="BAG",
        help="do not record: repair BAG after a crash (rebuild a valid .mcap and "
        "metadata.yaml from what is readable) and report what was kept and lost",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Record until Ctrl-C (or repair a bag with ``--recover``); returns the exit code."""
    full = list(sys.argv) if argv is None else ["record", *argv]
    args = build_parser().parse_args(user_args(full, "record"))
    if args.recover is not None:
        try:
            report = recover_bag(args.recover)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(report.summary())
        return 0
    try:
        storage = StorageOptions(
            chunk_size=args.chunk_size,
            compression=args.compression,
            flush_period_s=args.flush_period,
            flush_wall_period_s=args.flush_wall_period,
            fsync=args.fsync,
        )
        topics = parse_topic_list([*args.topics_pos, *args.topics]) or None
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out if args.out is not None else Path(default_bag_name())
    init_ros(full)
    node: Recorder | None = None
    code = 0
    try:
        node = Recorder(
            out,
            topics,
            discover=False if args.no_discover else None,
            storage=storage,
            progress=args.progress,
        )
        spin_until_shutdown(node)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.close()
            except BagError as exc:
                print(f"error: {exc}", file=sys.stderr)
                code = 1
            counts = node.message_counts
            print(
                f"recorded {sum(counts.values())} messages on {len(counts)} topics "
                f"into {node.bag_path}"
            )
            node.destroy_node()
        stop.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
