"""``ros2 run regen_suspension rerun_bridge``: every signal of the graph in Rerun, on sim time.

:class:`RerunBridge` subscribes to the contract's topics (reliable, so every sample
arrives) and logs each value on the ``sim_time`` timeline from the messages' own stamps,
never the wall clock: a signal block's samples each at ``t_k + time_offset_ns[i]``, a
record at its stamp. Entity paths follow the topics and channels
(``/suspension/state/body_position_m``, ``/converter/state/duty_cycle``,
``/battery/state/percentage``, ``/suspension/body/imu/linear_acceleration/z``, ...);
``/harvest/mode`` and ``/diagnostics`` are text logs (the mode at the last ``/clock``; a
stamp more than 10 s from ``/clock``, e.g. wall-clock diagnostics, also goes there).
Samples are buffered and sent with ``send_columns`` a few times a second, so a block
costs one array append, not one log call per sample.

The blueprint (:func:`default_blueprint`) has panels for road and body/wheel motion,
damper power, battery state of charge and current, and mode and duty cycle.

Sinks: ``spawn`` (start a viewer), ``connect[:ADDR]`` (a running viewer, default
``rerun+http://127.0.0.1:9876/proxy``) or ``save:PATH.rrd`` (headless, no viewer).
``rerun_bridge --bag BAG --save out.rrd`` converts a recorded bag without ROS traffic.

A viewer that is missing or goes away never blocks a run or a stop (:class:`ViewerLink`):
the connection is made in a thread of its own after a quick check that something listens
(``spawn`` on a machine without a display does not try), the bridge says at once when the
viewer is not reachable and then drops what it would have sent, and closing waits at most
about a second for a viewer before it gives up and says what was not shown. (The Rerun
SDK's own ``flush`` and shutdown wait without limit, or 5 s per sink, for a viewer that is
not there, and a signal cannot interrupt them.)
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import sys
import threading
import time
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import numpy.typing as npt
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from regen_graph import graph
from regen_graph.node_support import run_node

NODE_NAME = "rerun_bridge"
TIMELINE = "sim_time"
APPLICATION_ID = "regen_suspension"
DEFAULT_GRPC = "rerun+http://127.0.0.1:9876/proxy"
_LEVELS = {0: "INFO", 1: "WARN", 2: "ERROR", 3: "WARN"}
FOREIGN_STAMP_NS = 10 * 1_000_000_000
"""A stamp this far from the last ``/clock`` is from another clock (a node not on sim
time): such a message is logged at the last ``/clock`` instead, as the recorder does."""


class RerunBridgeError(ValueError):
    """A sink specification or option the bridge cannot use."""


@dataclass(frozen=True)
class Sink:
    """Where the recording goes.

    Attributes:
        kind: ``spawn``, ``connect`` or ``save``.
        target: The gRPC URL (connect) or the ``.rrd`` path (save).
    """

    kind: str
    target: str | None = None


def parse_sink(spec: str) -> Sink:
    """Parse ``spawn``, ``connect``, ``connect:ADDR`` or ``save:PATH``.

    ``ADDR`` is ``host:port`` or a full ``rerun+http://...`` URL.

    Raises:
        RerunBridgeError: anything else.
    """
    kind, sep, rest = spec.strip().partition(":")
    kind = kind.lower()
    if kind == "spawn" and not sep:
        return Sink("spawn")
    if kind == "connect":
        if not rest:
            return Sink("connect", DEFAULT_GRPC)
        url = rest if "://" in rest else f"rerun+http://{rest}/proxy"
        return Sink("connect", url)
    if kind == "save" and rest:
        return Sink("save", rest)
    raise RerunBridgeError(
        f"rerun sink {spec!r}: allowed are spawn, connect, connect:HOST:PORT (or a "
        "rerun+http:// URL) and save:PATH.rrd"
    )


def default_blueprint() -> Any:
    """The viewer layout: road and motion, damper power, battery, mode and duty cycle."""
    import rerun.blueprint as rrb

    road = graph.ROAD_PROFILE.name
    state = graph.SUSPENSION_STATE.name
    conv = graph.CONVERTER_STATE.name
    batt = graph.BATTERY_STATE.name
    cmd = graph.HARVEST_COMMAND.name
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(
                name="Road and body/wheel motion",
                origin="/",
                contents=[
                    f"{road}/elevation_m",
                    f"{state}/body_position_m",
                    f"{state}/wheel_position_m",
                ],
            ),
            rrb.TimeSeriesView(
                name="Damper power",
                origin="/",
                contents=[
                    f"{state}/damper_power_w",
                    f"{state}/actuator_power_w",
                    f"{conv}/mechanical_power_w",
                    f"{conv}/harvested_power_w",
                ],
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    name="Battery state of charge", origin="/", contents=[f"{batt}/percentage"]
                ),
                rrb.TimeSeriesView(
                    name="Battery current",
                    origin="/",
                    contents=[f"{batt}/current", f"{conv}/battery_current_a"],
                ),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    name="Mode and duty cycle",
                    origin="/",
                    contents=[f"{conv}/mode", f"{cmd}/mode", f"{conv}/duty_cycle"],
                ),
                rrb.TextLogView(name="Mode changes", origin=graph.HARVEST_MODE.name),
            ),
        ),
        collapse_panels=True,
    )


def _entity(*parts: str) -> str:
    """An entity path from a topic and sub-names (each escaped)."""
    import rerun as rr

    head = parts[0].rstrip("/")
    rest = [rr.escape_entity_path_part(p.strip("/")) for p in parts[1:] if p.strip("/")]
    return "/".join([head, *rest]) if rest else head


@dataclass
class _Series:
    times: list[npt.NDArray[np.int64]] = field(default_factory=list)
    values: list[npt.NDArray[np.float64]] = field(default_factory=list)
    pending: int = 0


@dataclass
class _Texts:
    times: list[int] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    levels: list[str] = field(default_factory=list)


class RerunLogger:
    """Buffers scalar and text samples per entity; sends them with ``send_columns``.

    Rclpy-free: the bridge node and the bag converter both feed it decoded messages
    through :meth:`log_message`.

    Args:
        rec: The recording stream.
        flush_samples: Send once this many samples are buffered (besides :meth:`flush`).
    """

    def __init__(
        self, rec: Any, flush_samples: int = 50_000, link: ViewerLink | None = None
    ) -> None:
        self.rec = rec
        self.link = link
        self.dropped = 0
        self.flush_samples = flush_samples
        self.sample_counts: dict[str, int] = {}
        self._series: dict[str, _Series] = {}
        self._texts: dict[str, _Texts] = {}
        self._named: set[str] = set()
        self._pending = 0
        self.sim_now_ns = 0
        self._clock_seen = False
        self.rejected = 0
        self.foreign_stamps = 0

    # -- buffering

    def scalars(self, entity: str, times_ns: npt.ArrayLike, values: npt.ArrayLike) -> None:
        """Buffer samples of one scalar series (times in ns of sim time)."""
        t = np.asarray(times_ns, dtype=np.int64).ravel()
        v = np.asarray(values, dtype=np.float64).ravel()
        if t.shape != v.shape:
            raise ValueError(f"{entity}: {t.size} times for {v.size} values")
        ok = np.isfinite(v)
        if not ok.all():
            t, v = t[ok], v[ok]
        if not t.size:
            return
        s = self._series.get(entity)
        if s is None:
            s = self._series[entity] = _Series()
        s.times.append(t)
        s.values.append(v)
        s.pending += t.size
        self._pending += t.size
        self.sample_counts[entity] = self.sample_counts.get(entity, 0) + int(t.size)
        if self._pending >= self.flush_samples:
            self.flush()

    def scalar(self, entity: str, time_ns: int, value: float) -> None:
        """Buffer one sample."""
        if math.isfinite(value):
            self.scalars(entity, [time_ns], [value])

    def text(self, entity: str, time_ns: int, text: str, level: str = "INFO") -> None:
        """Buffer one text log line."""
        tx = self._texts.get(entity)
        if tx is None:
            tx = self._texts[entity] = _Texts()
        tx.times.append(int(time_ns))
        tx.texts.append(text)
        tx.levels.append(level)
        self.sample_counts[entity] = self.sample_counts.get(entity, 0) + 1
        self._pending += 1

    def flush(self) -> None:
        """Send everything buffered (drop it when the viewer is not reachable)."""
        import rerun as rr

        if self.link is not None and self.link.failed is not None:
            self.dropped += self._pending
            for s in self._series.values():
                s.times.clear()
                s.values.clear()
                s.pending = 0
            for tx in self._texts.values():
                tx.times.clear()
                tx.texts.clear()
                tx.levels.clear()
            self._pending = 0
            return

        for entity, s in self._series.items():
            if not s.pending:
                continue
            if entity not in self._named:
                self.rec.log(
                    entity, rr.SeriesLines(names=[entity.rsplit("/", 1)[-1]]), static=True
                )
                self._named.add(entity)
            t = np.concatenate(s.times)
            v = np.concatenate(s.values)
            s.times.clear()
            s.values.clear()
            s.pending = 0
            self.rec.send_columns(
                entity,
                indexes=[rr.TimeColumn(TIMELINE, duration=t.astype("timedelta64[ns]"))],
                columns=rr.Scalars.columns(scalars=v),
            )
        for entity, tx in self._texts.items():
            if not tx.times:
                continue
            self.rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn(TIMELINE, duration=np.asarray(tx.times, dtype="timedelta64[ns]"))
                ],
                columns=rr.TextLog.columns(text=tx.texts, level=tx.levels),
            )
            tx.times.clear()
            tx.texts.clear()
            tx.levels.clear()
        self._pending = 0

    # -- messages

    def log_message(self, topic: str, msg: Any) -> bool:
        """Log one decoded ROS message by its type; False when its type is not handled."""
        kind = type(msg).__name__
        handler = getattr(self, f"_log_{kind}", None)
        if handler is None:
            return False
        try:
            handler(topic, msg)
        except (graph.MessageContentError, ValueError):
            self.rejected += 1
        return True

    def _stamp(self, msg: Any) -> int:
        """The header stamp, unless it is from another clock (see ``record``)."""
        t = graph.from_time_msg(msg.header.stamp)
        if self._clock_seen and abs(t - self.sim_now_ns) > FOREIGN_STAMP_NS:
            self.foreign_stamps += 1
            return self.sim_now_ns
        return t

    def _log_Clock(self, topic: str, msg: Any) -> None:
        self.sim_now_ns = max(self.sim_now_ns, graph.from_time_msg(msg.clock))
        self._clock_seen = True

    def _log_PointCloud2(self, topic: str, msg: Any) -> None:
        block = graph.unpack_block(msg)
        for j, ch in enumerate(block.channels):
            self.scalars(_entity(topic, ch), block.times_ns, block.data[:, j])

    def _log_JointState(self, topic: str, msg: Any) -> None:
        stamp = self._stamp(msg)
        for name, value in zip(msg.name, msg.position, strict=False):
            self.scalar(_entity(topic, name), stamp, float(value))

    def _log_Imu(self, topic: str, msg: Any) -> None:
        stamp = self._stamp(msg)
        for group in ("linear_acceleration", "angular_velocity"):
            vec = getattr(msg, group)
            for axis in ("x", "y", "z"):
                self.scalar(_entity(topic, group, axis), stamp, float(getattr(vec, axis)))

    def _log_BatteryState(self, topic: str, msg: Any) -> None:
        stamp = self._stamp(msg)
        for name in ("voltage", "current", "charge", "capacity", "percentage", "temperature"):
            self.scalar(_entity(topic, name), stamp, float(getattr(msg, name)))

    def _log_String(self, topic: str, msg: Any) -> None:
        self.text(_entity(topic), self.sim_now_ns, str(msg.data))

    def _log_DiagnosticArray(self, topic: str, msg: Any) -> None:
        stamp = self._stamp(msg)
        for st in msg.status:
            values = ", ".join(f"{kv.key}={kv.value}" for kv in st.values)
            level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else st.level
            self.text(
                _entity(topic, st.name or "status"),
                stamp,
                f"{st.message}" + (f" ({values})" if values else ""),
                _LEVELS.get(int(level), "INFO"),
            )


VIEWER_CLOSE_S = 0.8
"""Wall seconds closing waits for a viewer to take what was sent."""


def _listening(host: str, port: int, timeout_s: float = 1.0) -> bool:
    """True when something accepts TCP connections at host:port."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def _no_display() -> bool:
    """True on a Linux machine without a display (a spawned viewer cannot open a window)."""
    return sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


class ViewerLink:
    """A recording stream's connection to a viewer, which never blocks its caller for long.

    ``spawn`` and ``connect`` are made in a daemon thread: first a check that a viewer
    listens (``connect``), or can be started (``spawn``: a display), then the SDK's own
    ``spawn``/``connect_grpc``. :attr:`failed` says why the viewer is not reachable (None
    while it is, or may still be).

    Args:
        rec: The recording stream.
        sink: ``spawn`` or ``connect``.
        blueprint: The default blueprint.
        on_failure: Called once, from the thread, with the reason.
    """

    def __init__(
        self,
        rec: Any,
        sink: Sink,
        blueprint: Any = None,
        on_failure: Any = None,
    ) -> None:
        self.rec = rec
        self.sink = sink
        self.failed: str | None = None
        self.connected = threading.Event()
        self.resolved = threading.Event()
        """Set once connected or failed."""
        self._blueprint = blueprint
        self._on_failure = on_failure
        self._thread = threading.Thread(target=self._connect, name="rerun-viewer", daemon=True)
        self._thread.start()

    @property
    def where(self) -> str:
        """The viewer, for messages."""
        return self.sink.target or "spawned on 127.0.0.1:9876"

    def _fail(self, reason: str) -> None:
        if self.failed is None:
            self.failed = reason
            self.resolved.set()
            if self._on_failure is not None:
                self._on_failure(reason)

    def _connect(self) -> None:
        try:
            if self.sink.kind == "connect":
                assert self.sink.target is not None
                url = urlsplit(self.sink.target)
                host, port = url.hostname or "127.0.0.1", url.port or 9876
                if not _listening(host, port):
                    self._fail(f"the Rerun viewer at {self.sink.target} is not reachable")
                    return
                self.rec.connect_grpc(self.sink.target, default_blueprint=self._blueprint)
            else:
                if not _listening("127.0.0.1", 9876, 0.2) and _no_display():
                    self._fail(
                        "no Rerun viewer can be spawned here: no display (DISPLAY and "
                        "WAYLAND_DISPLAY are unset); use save:PATH.rrd, or connect to a "
                        "viewer elsewhere"
                    )
                    return
                self.rec.spawn(default_blueprint=self._blueprint)
                if not _listening("127.0.0.1", 9876):
                    self._fail("the spawned Rerun viewer did not start (nothing on port 9876)")
                    return
            self.connected.set()
            self.resolved.set()
        except Exception as exc:  # the SDK raises RuntimeError/OSError subclasses from Rust
            self._fail(f"the Rerun viewer ({self.where}) is not reachable: {exc}")

    def close(self, timeout_s: float = VIEWER_CLOSE_S) -> str | None:
        """Send what is left and disconnect, waiting at most about ``timeout_s``.

        Returns:
            Why not everything reached the viewer, or None when it did.
        """
        import rerun as rr

        end = time.monotonic() + timeout_s  # for the connection, the flush and the end

        def left() -> float:
            return max(0.05, end - time.monotonic())

        self._thread.join(timeout=0.0 if self.failed else timeout_s)
        problem = self.failed
        if problem is None and not self.connected.is_set():
            problem = f"the Rerun viewer ({self.where}) did not answer"
        if problem is None:
            try:
                self.rec.flush(timeout_sec=left())
            except Exception:  # the SDK's "flush timed out"
                problem = f"the Rerun viewer ({self.where}) went away or did not take everything"
        rec, self.rec = self.rec, None
        # The SDK's disconnect waits without limit for a viewer that took the connection
        # and then does not answer (a hung or vanished viewer, seen after a flush that
        # succeeded), 5 s per unreachable sink when it disconnects, drops the stream or
        # shuts down at exit: disconnect in a daemon thread, wait for it at most
        # ``timeout_s``, and when it does not end skip the SDK's shutdown hook, so that
        # this process ends now.
        closer = threading.Thread(target=rec.disconnect, name="rerun-close", daemon=True)
        closer.start()
        if problem is None:
            closer.join(timeout=left())
            if closer.is_alive():
                problem = f"the Rerun viewer ({self.where}) did not answer at the end"
        if problem is not None:
            rr.unregister_shutdown()
        return problem


def open_recording(
    sink: Sink | str,
    *,
    recording_id: str | None = None,
    application_id: str = APPLICATION_ID,
    blueprint: bool = True,
    on_failure: Any = None,
) -> tuple[Any, ViewerLink | None]:
    """A Rerun recording stream to ``sink``, with the blueprint, and its viewer link.

    A ``save`` sink is opened at once (no link); ``spawn`` and ``connect`` through a
    :class:`ViewerLink`, which connects in the background.

    Raises:
        RerunBridgeError: a bad sink, or a file that cannot be opened.
    """
    import rerun as rr

    s = parse_sink(sink) if isinstance(sink, str) else sink
    rec = rr.RecordingStream(application_id, recording_id=recording_id or str(uuid.uuid4()))
    bp = default_blueprint() if blueprint else None
    if s.kind != "save":
        return rec, ViewerLink(rec, s, bp, on_failure)
    assert s.target is not None
    try:
        path = Path(s.target)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(path), default_blueprint=bp)
    except Exception as exc:  # rerun raises RuntimeError/OSError subclasses from Rust
        raise RerunBridgeError(f"cannot open the Rerun sink save {s.target}: {exc}") from exc
    return rec, None


def close_recording(rec: Any, link: ViewerLink | None) -> str | None:
    """Flush and close a stream from :func:`open_recording`; why not all was shown, or None."""
    if link is not None:
        return link.close()
    rec.flush()  # a file: the data is written, whatever the time
    rec.disconnect()
    return None


class RerunBridge(Node):
    """Streams the graph's signals to Rerun on the sim-time timeline.

    Args:
        sink: ``spawn``, ``connect[:ADDR]``, ``save:PATH`` (or a :class:`Sink`).
        topics: Contract topics to log (all of ``graph.ALL_TOPICS`` when None).
        recording_id: Rerun recording id (random when None).
        flush_period_s: Wall seconds between sends of the buffered samples.
        node_name: Node name.
        **kwargs: Passed to :class:`rclpy.node.Node`.

    Raises:
        RerunBridgeError: a bad sink or a topic outside the contract.
    """

    def __init__(
        self,
        sink: Sink | str,
        topics: Iterable[str] | None = None,
        *,
        recording_id: str | None = None,
        flush_period_s: float = 0.2,
        node_name: str = NODE_NAME,
        **kwargs: Any,
    ) -> None:
        chosen = list(graph.ALL_TOPICS)
        if topics is not None:
            names = list(topics)
            unknown = [t for t in names if t not in graph.TOPICS_BY_NAME]
            if unknown:
                raise RerunBridgeError(
                    f"the bridge logs the graph's topics; {', '.join(unknown)} is not one of "
                    f"{', '.join(graph.TOPICS_BY_NAME)}"
                )
            chosen = [graph.TOPICS_BY_NAME[t] for t in names]
        self.sink = parse_sink(sink) if isinstance(sink, str) else sink
        super().__init__(node_name, **kwargs)
        self.viewer_problem: str | None = None
        """Why the viewer did not show everything (None while it did)."""
        self.rec, self.link = open_recording(
            self.sink, recording_id=recording_id, on_failure=self._on_viewer_failure
        )
        self.logger = RerunLogger(self.rec, link=self.link)
        self._closed = False
        for t in chosen:
            # The contract's (reliable) QoS, not sensor-data QoS: every sample is plotted.
            self.create_subscription(t.msg_type, t.relative, self._callback(t.name), t.qos)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(flush_period_s, self._flush, clock=steady)
        self.get_logger().info(
            f"streaming {len(chosen)} topics to Rerun ({self.sink.kind}"
            + (f" {self.sink.target}" if self.sink.target else "")
            + ")"
        )

    @classmethod
    def from_spec(cls, spec: str, **kwargs: Any) -> RerunBridge:
        """A bridge from ``simulate --rerun`` style text: ``spawn|connect[:ADDR]|save:PATH``."""
        return cls(parse_sink(spec), **kwargs)

    def _callback(self, topic: str) -> Any:
        log = self.logger.log_message

        def on_message(msg: Any) -> None:
            if not self._closed:
                log(topic, msg)

        return on_message

    def _flush(self) -> None:
        if not self._closed:
            self.logger.flush()

    @property
    def sample_counts(self) -> dict[str, int]:
        """Samples logged per entity so far."""
        return dict(self.logger.sample_counts)

    def _on_viewer_failure(self, reason: str) -> None:
        self.viewer_problem = reason
        if self.context.ok():
            self.get_logger().warning(f"{reason}: nothing is shown; the graph runs on")

    def close(self) -> None:
        """Send what is buffered and close the sink (an ``.rrd`` is complete after this).

        Waits at most about a second for a viewer; says what it could not show.
        """
        if self._closed:
            return
        self._closed = True
        self.logger.flush()
        problem = close_recording(self.rec, self.link)
        # No reference to the stream may outlive this: the SDK's drop of a stream whose
        # viewer is unreachable waits 5 s (see ViewerLink.close).
        self.rec = self.logger.rec = None
        if problem is not None:
            self.viewer_problem = problem
            dropped = self.logger.dropped
            print(
                f"warning: rerun_bridge: {problem}"
                + (f"; {dropped} samples were not shown" if dropped else ""),
                file=sys.stderr,
            )

    def destroy_node(self) -> None:
        """Close the sink, then destroy the node."""
        try:
            self.close()
        finally:
            super().destroy_node()


def bag_to_rerun(
    bag: Path | str, sink: Sink | str, topics: Sequence[str] | None = None
) -> dict[str, int]:
    """Log a recorded bag to Rerun (no ROS traffic); returns the samples per entity.

    A damaged bag is logged as far as it is readable, after a warning per damaged or
    missing part and before one that totals what was lost (stderr).

    Raises:
        BagError: a missing or unreadable bag, or an unknown topic.
        RerunBridgeError: a bad sink.
    """
    from rclpy.serialization import deserialize_message

    from regen_suspension.bag import BagReader
    from regen_suspension.record import import_msg_type

    def warn(problem: str) -> None:
        print(f"warning: {problem}; converting what is readable", file=sys.stderr)

    with BagReader(bag) as reader:
        reader.verify()  # every damaged chunk is named before anything is logged
        for p in reader.problems:
            warn(p)
        selected = list(reader.topics) if topics is None else reader.check_topics(topics)
        classes = {t: import_msg_type(reader.topics[t].msg_type) for t in selected}
        rec, link = open_recording(sink)
        if link is not None:
            link.resolved.wait(timeout=15.0)
            if not link.connected.is_set():
                raise RerunBridgeError(link.close(0.0) or "the Rerun viewer did not answer")
        logger = RerunLogger(rec, link=link)
        for m in reader.messages(selected, on_problem=warn):
            logger.log_message(m.topic, deserialize_message(m.data, classes[m.topic]))
        logger.flush()
        closed = close_recording(rec, link)
        if closed is not None:
            raise RerunBridgeError(closed)
        if (loss := reader.loss_summary()) is not None:
            print(f"warning: {loss}", file=sys.stderr)
    return dict(logger.sample_counts)


def build_parser() -> argparse.ArgumentParser:
    """The ``rerun_bridge`` command line."""
    p = argparse.ArgumentParser(
        prog="rerun_bridge",
        description="Stream the graph's signals to Rerun on the sim-time timeline "
        "(entity paths follow the topics), with a blueprint of the main panels.",
    )
    sink = p.add_mutually_exclusive_group(required=True)
    sink.add_argument("--spawn", action="store_true", help="start a Rerun viewer")
    sink.add_argument(
        "--connect",
        nargs="?",
        const=DEFAULT_GRPC,
        metavar="ADDR",
        help=f"a running viewer (HOST:PORT or URL; default {DEFAULT_GRPC})",
    )
    sink.add_argument("--save", type=Path, metavar="PATH.rrd", help="write an .rrd, headless")
    p.add_argument(
        "--topics",
        action="append",
        default=[],
        metavar="T1,T2",
        help="only these topics (default: all of the graph's)",
    )
    p.add_argument(
        "--bag", type=Path, metavar="BAG", help="log a recorded bag instead of live topics"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the bridge until Ctrl-C (or convert a bag); returns the exit code."""
    from regen_suspension.bag import BagError, parse_topic_list
    from regen_suspension.cli import user_args

    full = list(sys.argv) if argv is None else ["rerun_bridge", *argv]
    args = build_parser().parse_args(user_args(full, "rerun_bridge"))
    if args.spawn:
        sink = Sink("spawn")
    elif args.save is not None:
        sink = Sink("save", str(args.save))
    else:
        sink = parse_sink(f"connect:{args.connect}")
    try:
        topics = parse_topic_list(args.topics) if args.topics else None
        if args.bag is not None:
            counts = bag_to_rerun(args.bag, sink, topics)
            print(
                f"logged {sum(counts.values())} samples on {len(counts)} entities from "
                f"{args.bag}" + (f" into {sink.target}" if sink.kind == "save" else "")
            )
            return 0
    except (BagError, RerunBridgeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1

    def finish(node: RerunBridge) -> None:
        node.close()
        n = sum(node.sample_counts.values())
        shown = "" if node.viewer_problem is None else " (not shown: see the warning)"
        print(f"logged {n} samples on {len(node.sample_counts)} entities{shown}")

    return run_node(
        lambda: RerunBridge(sink, topics), full, errors={RerunBridgeError: 1}, finish=finish
    )


if __name__ == "__main__":
    sys.exit(main())
