"""What every node of the graph shares: typed parameters, health and refusals, ``main()``.

The physics stays in the pure cores; this module only wires ROS 2 to them:

* :func:`declare_parameters` declares a node's :class:`~regen_graph.parameters.ParamSpec`
  table with descriptors and returns the node's typed configuration, built by the
  package's pure ``from_params``. A bad value at start raises
  :class:`StartupParameterError` (``run_node`` prints it and exits 2); at run time a
  change is validated in the on-set callback (refused with the reason: the node keeps its
  last good configuration) and applied in the post-set callback.
* :class:`Health` counts what a node received, published and refused, and publishes it
  on ``/diagnostics``; a refused block is published at once as an ERROR status that names
  the node, the topic and the block, and ends the run (the road and ``simulate`` listen).
* :class:`GraphNode` is the base of the four loop nodes.
* :func:`run_node` is the Jazzy ``main()``: init, spin, clean exit on SIGINT or SIGTERM,
  non-zero when the node's run failed.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from regen_graph import cdr, graph, stop
from regen_graph.lockstep import BlockGrid, BlockRefused
from regen_graph.parameters import ParamSpec

C = TypeVar("C")


class StartupParameterError(ValueError):
    """A parameter given to a node at start is invalid: the node cannot run."""


def _plain(value: Any) -> Any:
    """A parameter value as the specs hold it (arrays as lists, an unset array as [])."""
    if value is None:
        return []
    if isinstance(value, tuple) or type(value).__name__ == "array":
        return list(value)
    return value


def declare_parameters(
    node: Node,
    specs: Sequence[ParamSpec],
    build: Callable[[dict[str, Any]], C],
    apply: Callable[[C], None] | None = None,
) -> C:
    """Declare ``specs`` on ``node`` and return the typed configuration of their values.

    Args:
        node: The node.
        specs: The parameters.
        build: Turns a whole set of values into the typed configuration; raises
            ValueError with the reason (every core's own errors are ValueErrors).
        apply: Called with the new configuration after an accepted run-time change.

    Raises:
        StartupParameterError: a start value (from a params file or the command line)
            is not allowed; the message names the parameter, the value and the range.
    """
    values: dict[str, Any] = {}
    by_name = {s.name: s for s in specs}
    for spec in specs:
        default: Any = spec.default
        if spec.array_type is not None and spec.default == []:
            default = (
                Parameter.Type.DOUBLE_ARRAY
                if spec.array_type == "double"
                else Parameter.Type.STRING_ARRAY
            )
        try:
            param = node.declare_parameter(spec.name, default, spec.descriptor())
        except Exception as exc:  # rclpy's range/type exceptions
            raise StartupParameterError(
                f"{node.get_name()}: parameter {spec.name}: {exc}; allowed {spec.allowed()}"
            ) from exc
        value = _plain(param.value)
        reason = spec.check(value)
        if reason is not None:
            raise StartupParameterError(f"{node.get_name()}: {reason}")
        values[spec.name] = value
    try:
        config = build(values)
    except ValueError as exc:
        raise StartupParameterError(f"{node.get_name()}: {exc}") from exc

    def merged(params: list[Parameter]) -> dict[str, Any]:
        new = dict(values)
        new.update({p.name: _plain(p.value) for p in params if p.name in by_name})
        return new

    def validate(params: list[Parameter]) -> SetParametersResult:
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue  # use_sim_time and the other parameters rclpy owns
            if spec.read_only:
                return SetParametersResult(
                    successful=False, reason=f"{p.name} cannot change while the node runs"
                )
            reason = spec.check(_plain(p.value))
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
        try:
            build(merged(params))
        except ValueError as exc:  # the core refused the set: the last good one stays
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def take(params: list[Parameter]) -> None:
        if not any(p.name in by_name for p in params):
            return
        new = merged(params)
        config = build(new)  # validated a moment ago
        values.update(new)
        if apply is not None:
            apply(config)

    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(take)
    return config


@dataclass
class Health:
    """Counters of one node, published on ``/diagnostics``; its refusals end the run.

    Attributes:
        node: The node.
        stamp_ns: The sim time the node has reached (ns): diagnostics carry sim time
            whatever the node's clock.
        counters: Name → count.
        refused: The first refusal (None while every message was taken).
    """

    node: Node
    stamp_ns: Callable[[], int]
    counters: dict[str, int] = field(default_factory=dict)
    refused: BlockRefused | None = None
    hardware_id: str = "regen_suspension"

    def __post_init__(self) -> None:
        self._pub = publisher(self.node, graph.DIAGNOSTICS)

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to a counter."""
        self.counters[name] = self.counters.get(name, 0) + n

    def published(self, n: int = 1) -> None:
        """Count ``n`` messages this node published on the graph's topics."""
        self.count("messages_published", n)

    def refuse(self, exc: BlockRefused) -> None:
        """A message the node cannot take: count it, log it and say so at once (ERROR)."""
        self.count("messages_refused")
        if self.refused is None:
            self.refused = exc
            self.node.get_logger().error(f"refused {exc}; the run cannot go on")
        self.publish()

    def status(self) -> DiagnosticStatus:
        """The node's status now."""
        if self.refused is not None:
            level, message = DiagnosticStatus.ERROR, f"refused {self.refused}"
        else:
            level, message = DiagnosticStatus.OK, "ok"
        return DiagnosticStatus(
            level=level,
            name=self.node.get_fully_qualified_name(),
            message=message,
            hardware_id=self.hardware_id,
            values=[KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())],
        )

    def publish(self) -> None:
        """Publish the status on ``/diagnostics``."""
        msg = DiagnosticArray()
        msg.header.stamp = graph.to_time_msg(self.stamp_ns())
        msg.status = [self.status()]
        self._pub.publish(msg)


def refusal(
    topic: graph.Topic, raw: bytes, exc: Exception, grid: BlockGrid | None = None
) -> BlockRefused:
    """A refusal of a message that could not be decoded or taken, named by its block.

    Args:
        topic: Where it came.
        raw: The message.
        exc: Why it was refused.
        grid: The node's block grid, when known: names the block of the message's stamp.
    """
    if isinstance(exc, BlockRefused):
        return exc
    stamp = cdr.read_stamp(raw) if len(raw) >= 12 else 0
    block = None
    if grid is not None and stamp >= 0 and stamp % grid.block_ns == 0:
        block = stamp // grid.block_ns
    return BlockRefused(topic.name, stamp, block, str(exc))


def error_of(status: DiagnosticStatus) -> str | None:
    """The run-ending error an ERROR status reports (``node: message``), else None."""
    if status.level != DiagnosticStatus.ERROR:
        return None
    return f"{status.name.lstrip('/')} {status.message}"


def publisher(node: Node, topic: graph.Topic) -> Any:
    """A publisher on one of the contract's topics, with its type and QoS."""
    return node.create_publisher(topic.msg_type, topic.name, topic.qos)


def subscription(
    node: Node, topic: graph.Topic, callback: Callable[[Any], None], raw: bool = False
) -> Any:
    """A subscription to one of the contract's topics, with its type and QoS.

    With ``raw`` the callback gets the serialised bytes (for the codecs of :mod:`.graph`).
    """
    return node.create_subscription(topic.msg_type, topic.name, callback, topic.qos, raw=raw)


class Stage(Protocol):
    """What a node's pure stage offers its node."""

    @property
    def grid(self) -> BlockGrid | None:
        """The block grid, once the stage's first block told it."""

    def reconfigure(self, config: Any) -> None:
        """Take a configuration accepted at run time."""


S = TypeVar("S", bound=Stage)


class GraphNode(Node, Generic[C, S]):
    """The base of the loop's nodes: typed parameters, their stage, health, refusals.

    Args:
        name: Node name.
        specs: The node's parameters.
        build: Their typed configuration (the package's ``from_params``).
        make_stage: The node's pure stage, from its configuration.
        **kwargs: Passed to :class:`rclpy.node.Node`.
    """

    def __init__(
        self,
        name: str,
        specs: Sequence[ParamSpec],
        build: Callable[[dict[str, Any]], C],
        make_stage: Callable[[C], S],
        **kwargs: Any,
    ) -> None:
        super().__init__(name, **kwargs)
        self.progress_ns = 0  # the sim time the node has computed through
        self.health = Health(self, lambda: self.progress_ns)
        self.config: C = declare_parameters(self, specs, build, self._reconfigure)
        self.stage: S = make_stage(self.config)
        # Wall time: the counters' rate does not follow the simulation's speed.
        self.create_timer(1.0, self.health.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _reconfigure(self, config: C) -> None:
        self.config = config
        self.on_config(config)

    def on_config(self, config: C) -> None:
        """Take a new configuration accepted at run time (default: the stage takes it)."""
        self.stage.reconfigure(config)

    @property
    def grid(self) -> BlockGrid | None:
        """The node's block grid once it knows it (names the block of a refused message)."""
        return self.stage.grid

    def on_refused(self, exc: BlockRefused) -> None:
        """Called after the node refused a message (default: nothing more to do)."""

    def subscribe(self, topic: graph.Topic, take: Callable[[bytes], None]) -> Any:
        """A raw subscription whose refusals (decode errors, lockstep) are the node's."""

        def callback(raw: bytes) -> None:
            try:
                take(raw)
            except (BlockRefused, ValueError) as exc:  # codec and core errors are ValueErrors
                refused = refusal(topic, raw, exc, self.grid)
                self.health.refuse(refused)
                self.on_refused(refused)

        return subscription(self, topic, callback, raw=True)


def make_executor(kind: str | None = None) -> rclpy.executors.Executor:
    """The executor to spin on: ``events`` or ``single`` (default: $REGEN_EXECUTOR or events).

    The EventsExecutor takes about six times the messages per second of the
    SingleThreadedExecutor here; with one process per node it took the graph from 12× to
    21× real time (60 s runs, ``simulate --processes multi``, this 2-core machine).
    """
    if kind is None:
        import os

        kind = os.environ.get("REGEN_EXECUTOR", "events")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        return SingleThreadedExecutor()
    raise ValueError(f"unknown executor {kind!r}: allowed are 'events', 'single'")


def run_node(
    factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    until: Callable[[Any], Any] | None = None,
    errors: Mapping[type[Exception], int] | None = None,
    finish: Callable[[Any], int | None] | None = None,
) -> int:
    """The Jazzy ``main()`` of one node: returns the process exit code.

    Args:
        factory: Builds the node (after ``rclpy.init``).
        args: Command line (default ``sys.argv``).
        until: Given the node, a future to spin until (the node then exits by itself when
            it completes), or None to spin until SIGINT. Its result is None when the run
            succeeded, else the error that ended it.
        errors: Further errors that end the node with their message and an exit code.
        finish: Given the node, its last words before it is destroyed (also after an
            error); returns an exit code, or None to keep the one there is.

    A :class:`StartupParameterError` ends the node with the reason on stderr and exit
    code 2, a failed run with its error and exit code 1; SIGINT or SIGTERM ends it
    cleanly with 0 (see :mod:`regen_graph.stop`).
    """
    codes: dict[type[Exception], int] = {StartupParameterError: 2, **(errors or {})}
    stop.init(args if args is not None else sys.argv)
    node: Node | None = None
    executor: rclpy.executors.Executor | None = None
    code = 0
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        future = until(node) if until is not None else None
        stopped = stop.spin_until_stopped(executor, node, future)
        if not stopped and future is not None and future.done() and future.result() is not None:
            print(f"error: {future.result()}", file=sys.stderr)
            code = 1
    except tuple(codes) as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = next(c for kind, c in codes.items() if isinstance(exc, kind))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()  # before the node: it holds the node's entities
        if node is not None:
            if finish is not None:
                code = finish(node) or code
            node.destroy_node()
        stop.shutdown()
    return code
