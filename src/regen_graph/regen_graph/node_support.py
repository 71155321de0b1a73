"""What every node of the graph shares: typed parameters, health and refusals, ``main()``.

The physics stays in the pure cores; this module only wires ROS 2 to them:

* :func:`declare_parameters` declares a node's :class:`~regen_graph.parameters.ParamSpec`
  table with descriptors and returns the node's typed configuration, built by the
  package's pure ``from_params``. The start values come from the node's command line in
  the project's precedence (:mod:`regen_graph.overrides`: later files over earlier ones,
  ``-p`` over files, ``/**`` and node sections alike), strictly typed; a bad value, a value
  of another type or a name the node does not have (a typo in its section) raises
  :class:`StartupParameterError` (``run_node`` prints it and exits 2). At run time a
  change is validated in the on-set callback (refused with the reason: the node keeps its
  last good configuration) and applied in the post-set callback.
* :class:`Health` counts what a node received, published and refused, and publishes it
  on ``/diagnostics``; a refused block is published at once as an ERROR status that names
  the node, the topic and the block, and ends the run (the road and ``simulate`` listen).
* :class:`HeldPublisher` holds a node's first messages on a topic until the topic's
  consumers have subscribed (the topics are volatile: nothing reaches a reader that is
  not matched yet).
* :class:`PublishTap` hands what this process publishes on some topics straight to a
  consumer in it (an inline recorder of a composed run), without a DDS take.
* :class:`GraphNode` is the base of the four loop nodes: it also refuses a message on a
  lockstep input that has a second publisher (a second graph or a stray publisher in the
  namespace), naming every publisher.
* :func:`run_node` is the Jazzy ``main()``: init, spin, clean exit on SIGINT or SIGTERM,
  non-zero when the node's run failed.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Generic, Protocol, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSCompatibility, qos_check_compatible
from rclpy.serialization import serialize_message

from regen_graph import cdr, graph, stop
from regen_graph.lockstep import BlockGrid, BlockRefused
from regen_graph.overrides import CommandLine, Overrides, node_overrides
from regen_graph.parameters import GRAPH_PARAMS, WAIT_FOR, ParameterError, ParamSpec
from regen_graph.params_file import ParamsFileError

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


def command_line_overrides(node: Node, cli_args: Sequence[str] | None = None) -> Overrides | None:
    """The node's parameters from its command line, in the project's precedence.

    Args:
        node: The node.
        cli_args: The node's own arguments (``Node(cli_args=...)``), after its context's.

    Returns:
        None when the context was not started through :func:`regen_graph.stop.init` and
        the node has no arguments of its own (its command line is unknown: the node keeps
        rcl's values).

    Raises:
        StartupParameterError: a params file or ``-p`` that cannot be read.
    """
    context_args = stop.arguments(node.context)
    if context_args is None and cli_args is None:
        return None
    argv = [*(context_args or ()), "--", *(cli_args or ())]
    try:
        line = CommandLine.parse(argv)
        return node_overrides(node.get_fully_qualified_name(), line.params_files, line.params)
    except ParamsFileError as exc:  # and the overrides' OverrideError
        raise StartupParameterError(f"{node.get_name()}: {exc}") from exc


def _declare_array(node: Node, spec: ParamSpec, use_rcl: bool) -> Parameter:
    """Declare an array parameter to start as [] (or as rcl's value with ``use_rcl``).

    rclpy cannot infer an array's type from [] and leaves a parameter declared by its
    type alone unset (its parameter service then answers no ``get_parameters`` request
    that names it, so ``ros2 param get`` and ``dump`` fail): declare it by type, set it to
    the typed [] when nothing else set it, then give it its (read-only) descriptor.
    """
    kind = Parameter.Type.DOUBLE_ARRAY if spec.kind == "double[]" else Parameter.Type.STRING_ARRAY
    descriptor = spec.descriptor()
    writable = type(descriptor)(description=descriptor.description)
    node.declare_parameter(spec.name, kind, writable, ignore_override=not use_rcl)
    if node.get_parameter_or(spec.name).type_ == Parameter.Type.NOT_SET:
        node.set_parameters([Parameter(spec.name, kind, [])])
    node.set_descriptor(spec.name, descriptor)
    return node.get_parameter(spec.name)


def _start_value(node: Node, spec: ParamSpec, overrides: Overrides | None) -> Any:
    """The value to declare ``spec`` with: the override (strictly typed, checked) or the default.

    The check comes before rclpy's own range check in ``declare_parameter``, whose message
    (``Invalid parameter value (inf) for parameter. Reason: ...``) names no rule.
    """
    if overrides is None or spec.name not in overrides.values:
        return spec.default
    reason: str | None
    try:
        value = spec.coerce(overrides.values[spec.name])
    except ParameterError as exc:
        reason = str(exc)
    else:
        reason = spec.check(_plain(value))
        if reason is None:
            return value
    raise StartupParameterError(
        f"{node.get_name()}: {reason} (from {overrides.sources[spec.name]})"
    )


def declare_parameters(
    node: Node,
    specs: Sequence[ParamSpec],
    build: Callable[[dict[str, Any]], C],
    apply: Callable[[C], None] | None = None,
    overrides: Overrides | None = None,
    check: Callable[[C], None] | None = None,
) -> C:
    """Declare ``specs`` on ``node`` and return the typed configuration of their values.

    Args:
        node: The node.
        specs: The parameters.
        build: Turns a whole set of values into the typed configuration; raises
            ValueError with the reason (every core's own errors are ValueErrors).
        apply: Called with the new configuration after an accepted run-time change.
        overrides: The start values (:func:`command_line_overrides`); None keeps rcl's.
        check: At run time, after ``build``: refuses (ValueError) a configuration that
            what the node holds now cannot take (the car's stage at the run's time step,
            the controller's design for the car and chain it has).

    Raises:
        StartupParameterError: a start value (from a params file or the command line)
            is not allowed or of another type; the message names the parameter, the value,
            the range and where the value came from.
    """
    values: dict[str, Any] = {}
    by_name = {s.name: s for s in specs}
    for spec in specs:
        start = _start_value(node, spec, overrides)
        try:
            if spec.kind.endswith("[]") and (start == [] or overrides is None):
                param = _declare_array(node, spec, use_rcl=overrides is None)
            else:
                param = node.declare_parameter(
                    spec.name, start, spec.descriptor(), ignore_override=overrides is not None
                )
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
        """Refuse a change with the reason, naming the node: the last good set stays."""
        reason = _refusal(params)
        if reason is None:
            return SetParametersResult(successful=True)
        node.get_logger().warning(f"refused a parameter change: {reason}")
        return SetParametersResult(successful=False, reason=f"{node.get_name()}: {reason}")

    def _refusal(params: list[Parameter]) -> str | None:
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue  # use_sim_time and the other parameters rclpy owns
            if spec.read_only:
                return f"{p.name} cannot change while the node runs"
            reason = spec.check(_plain(p.value))
            if reason is not None:
                return reason
        try:
            config = build(merged(params))
            if check is not None:
                check(config)
        except ValueError as exc:  # the core refused the set
            return str(exc)
        return None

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


def refuse_unknown(node: Node, overrides: Overrides | None) -> None:
    """Refuse a name set for this node (its own section or ``-p``) that it does not have.

    Call after every parameter is declared. A ``/**`` entry may be another node's: only
    ``simulate``, which knows every node, refuses an unknown one there.

    Raises:
        StartupParameterError: names the parameter, where it was set and the node's own.
    """
    if overrides is None:
        return
    unknown = sorted(n for n in overrides.own if not node.has_parameter(n))
    if unknown:
        where = "; ".join(f"{n} (from {overrides.sources[n]})" for n in unknown)
        known = ", ".join(sorted(node._parameters))  # rclpy has no getter
        raise StartupParameterError(
            f"{node.get_name()}: unknown parameter(s) {where}; it has {known}"
        )
    sim_time = overrides.values.get("use_sim_time")
    if sim_time is not None and sim_time != node.get_parameter("use_sim_time").value:
        if not isinstance(sim_time, bool):
            raise StartupParameterError(
                f"{node.get_name()}: use_sim_time = {sim_time!r} is not true or false "
                f"(from {overrides.sources['use_sim_time']})"
            )
        node.set_parameters([Parameter("use_sim_time", value=sim_time)])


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

    def settle(self, timeout_s: float = 1.0) -> bool:
        """Wait (up to ``timeout_s``) until every subscriber has the statuses published.

        A process that ends right after its ERROR status would take it along, unsent
        (``simulate`` then saw only the road's exit code, not the refusal it reported).
        """
        return bool(self._pub.wait_for_all_acked(Duration(seconds=timeout_s)))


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
    """A publisher on one of the contract's topics (relative name), with its type and QoS.

    With a :class:`PublishTap` installed that takes the topic, it is a
    :class:`TappedPublisher`.
    """
    return tapped(node.create_publisher(topic.msg_type, topic.relative, topic.qos))


@dataclass(frozen=True)
class PublishTap:
    """What this process publishes on some topics, handed at once to a consumer in it.

    A recorder in the process of a composed run (``simulate --recorder inline``) takes the
    loop's per-block topics this way instead of through DDS, where each message cost it a
    take and a dispatch of about 20 us, four times what writing it to the bag costs (see
    docs/design.md). The publishers still publish on DDS for every other reader. For
    topics whose every publisher is made in this process by :func:`publisher` (a topic has
    one owner; a second publisher is refused), with the consumer spun by the same
    single-threaded executor as the publishers (it is called in the publishing thread).

    A tapped publisher appends ``(key, bytes)`` to ``queue`` and calls ``drain`` once
    ``batch`` messages wait (the consumer drains it too whenever it needs to be current):
    no Python call per message.

    Attributes:
        consumer: The consumer's node name: a tapped publisher does not wait for its
            subscription (:class:`HeldPublisher`).
        keys: Per resolved topic name, the key the consumer knows the topic by.
        queue: Where the messages wait for the consumer, in the order published.
        drain: The consumer's: take what waits in ``queue``.
        batch: Messages that may wait before a publisher drains the queue.
    """

    consumer: str
    keys: Mapping[str, int]
    queue: list[tuple[int, bytes]]
    drain: Callable[[], None]
    batch: int = 10


_tap: PublishTap | None = None


def install_tap(tap: PublishTap | None) -> None:
    """Tap the publishers made from now on (None: no tap; those made before keep theirs)."""
    global _tap
    _tap = tap


class TappedPublisher:
    """An rclpy publisher that also hands each message's bytes to a :class:`PublishTap`.

    Args:
        pub: The rclpy publisher (anything else is its attribute).
        tap: The tap.
        key: The tap's key of this topic.
    """

    __slots__ = ("_append", "_batch", "_drain", "_key", "_pub", "_queue", "tap")

    def __init__(self, pub: Any, tap: PublishTap, key: int) -> None:
        self._pub = pub
        self._key = key
        self._queue = tap.queue
        self._append = tap.queue.append
        self._drain = tap.drain
        self._batch = tap.batch
        self.tap = tap

    def publish(self, msg: Any) -> None:
        """Publish ``msg`` (a message or its serialised bytes), then hand over its bytes.

        A message is serialised here and its bytes published: the consumer gets what the
        wire carries (rclpy's serialiser leaves CDR padding bytes as it finds them, which
        the middleware's own serialisation of the message would zero).
        """
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        self._pub.publish(data)
        self._append((self._key, data))
        if len(self._queue) >= self._batch:
            self._drain()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pub, name)


def tapped(pub: Any) -> Any:
    """``pub``, tapped when the installed :class:`PublishTap` takes its topic."""
    tap = _tap
    key = None if tap is None else tap.keys.get(pub.topic_name)
    return pub if key is None or tap is None else TappedPublisher(pub, tap, key)


def subscription(
    node: Node, topic: graph.Topic, callback: Callable[[Any], None], raw: bool = False
) -> Any:
    """A subscription to one of the contract's topics (relative name), with its type and QoS.

    With ``raw`` the callback gets the serialised bytes (for the codecs of :mod:`.graph`).
    """
    return node.create_subscription(topic.msg_type, topic.relative, callback, topic.qos, raw=raw)


def missing_subscribers(node: Node, pub: Any, required: Sequence[str]) -> list[str]:
    """Which of the ``required`` nodes (in ``node``'s namespace) ``pub`` cannot reach yet.

    A required node must have a subscription on the topic in the ROS graph, and the
    publisher must have matched (in DDS, where a volatile message goes only to readers
    matched when it is written) every subscription the graph shows whose QoS is
    compatible with its own. Empty when every message published now reaches them all.
    """
    infos = node.get_subscriptions_info_by_topic(pub.topic_name)
    ns = node.get_namespace()
    present = {i.node_name for i in infos if i.node_namespace == ns}
    missing = [r for r in required if r not in present]
    if missing:
        return missing
    compatible = sum(
        1
        for i in infos
        if qos_check_compatible(pub.qos_profile, i.qos_profile)[0] != QoSCompatibility.ERROR
    )
    if pub.get_subscription_count() < compatible:
        return ["(subscriptions not matched yet)"]
    return []


class HeldPublisher:
    """A publisher that holds its messages until the topic's consumers have subscribed.

    The loop's topics are volatile (a reader gets what is published once it is matched),
    so the first message of each publisher waits until every node that must get it can
    (:func:`regen_graph.graph.required_subscribers`); after that, messages go out at
    once. Held messages go out in order.

    Args:
        node: The publishing node.
        topic: The topic.
        wait_for: Listener nodes to wait for besides the topic's consumers.
    """

    def __init__(self, node: Node, topic: graph.Topic, wait_for: Sequence[str] = ()) -> None:
        self.node = node
        self.topic = topic
        self.pub = publisher(node, topic)
        self.required = graph.required_subscribers(topic, wait_for) if topic.held else ()
        if isinstance(self.pub, TappedPublisher):  # its consumer takes it from the tap
            self.required = tuple(r for r in self.required if r != self.pub.tap.consumer)
        self._held: list[Any] | None = [] if self.required else None

    @property
    def open(self) -> bool:
        """True once messages go out at once (checks the subscribers while closed)."""
        return self.try_open()

    def try_open(self) -> bool:
        """Open when the consumers can be reached, and send what was held; True when open."""
        if self._held is None:
            return True
        if missing_subscribers(self.node, self.pub, self.required):
            return False
        held, self._held = self._held, None
        for msg in held:
            self.pub.publish(msg)
        return True

    def waiting_for(self) -> list[str]:
        """The nodes it still waits for (empty when open)."""
        if self._held is None:
            return []
        return missing_subscribers(self.node, self.pub, self.required)

    def publish(self, msg: Any) -> None:
        """Publish ``msg`` (a message or its serialised bytes), or hold it until open."""
        if self._held is None:
            self.pub.publish(msg)
            return
        self._held.append(msg)
        self.try_open()


UNNAMED = "(a node discovery has not named yet)"
"""How :func:`publishers_on` shows a publisher whose node DDS has not named yet (rmw gives
``_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_`` for an endpoint seen before its node)."""


def publishers_on(node: Node, topic_name: str) -> list[str]:
    """The nodes that publish ``topic_name`` (resolved), by fully qualified name.

    A publisher whose node is not known yet is :data:`UNNAMED` (listed last).
    """
    names = [
        UNNAMED
        if i.node_name == "_NODE_NAME_UNKNOWN_"
        else f"{i.node_namespace.rstrip('/')}/{i.node_name}"
        for i in node.get_publishers_info_by_topic(topic_name)
    ]
    return sorted(names, key=lambda n: (n == UNNAMED, n))


def second_publisher(node: Node, sub: Any) -> str | None:
    """Why a lockstep input with more than one publisher is refused (None with one)."""
    if sub.get_publisher_count() <= 1:
        return None
    names = publishers_on(node, sub.topic_name)
    return (
        f"{len(names) or 'several'} publishers on {sub.topic_name}: {', '.join(names)} "
        "(a second graph or a stray publisher in this namespace; the lockstep takes one)"
    )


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

    Its outputs (:meth:`output`) hold their first messages until the topic's consumers
    (and the nodes of the ``wait_for`` parameter) have subscribed; its lockstep inputs
    (:meth:`subscribe`) refuse a message when the topic has a second publisher.

    Args:
        name: Node name.
        specs: The node's parameters.
        build: Their typed configuration (the package's ``from_params``).
        make_stage: The node's pure stage, from its configuration.
        **kwargs: Passed to :class:`rclpy.node.Node`.
    """

    HOLD_CHECK_S = 0.02
    """Wall seconds between two checks of the held outputs' subscribers."""

    def __init__(
        self,
        name: str,
        specs: Sequence[ParamSpec],
        build: Callable[[dict[str, Any]], C],
        make_stage: Callable[[C], S],
        **kwargs: Any,
    ) -> None:
        super().__init__(name, **kwargs)
        self._specs = {s.name: s for s in (*GRAPH_PARAMS, *specs)}
        self.progress_ns = 0  # the sim time the node has computed through
        self.health = Health(self, lambda: self.progress_ns)
        overrides = command_line_overrides(self, kwargs.get("cli_args"))
        shared = declare_parameters(self, GRAPH_PARAMS, dict, None, overrides)
        self.wait_for: tuple[str, ...] = tuple(shared[WAIT_FOR.name])
        self.config: C = declare_parameters(
            self, specs, build, self._reconfigure, overrides, self._check_config
        )
        refuse_unknown(self, overrides)
        self.stage: S = make_stage(self.config)
        self._outputs: list[HeldPublisher] = []
        self._held_since = time.monotonic()
        self._held_logged = 0.0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._hold_timer = self.create_timer(self.HOLD_CHECK_S, self._check_held, clock=steady)
        # Wall time: the counters' rate does not follow the simulation's speed.
        self.create_timer(1.0, self.health.publish, clock=steady)

    def output(self, topic: graph.Topic) -> HeldPublisher:
        """A publisher on ``topic`` that holds its first messages until they can arrive."""
        out = HeldPublisher(self, topic, self.wait_for)
        self._outputs.append(out)
        return out

    def _check_held(self) -> None:
        waiting = {o.topic.name: o.waiting_for() for o in self._outputs if not o.try_open()}
        if not waiting:
            self._hold_timer.cancel()
            return
        now = time.monotonic()
        if now - self._held_since > 2.0 and now - self._held_logged > 10.0:
            self._held_logged = now
            self.get_logger().info(
                "holding the first messages until their subscribers are there: "
                + "; ".join(f"{t}: {', '.join(w)}" for t, w in sorted(waiting.items()))
            )

    def settle(self, timeout_s: float = 1.0) -> None:
        """Before the node goes: let every subscriber take what it published (bounded)."""
        end = time.monotonic() + timeout_s
        self.health.settle(timeout_s)
        for o in self._outputs:
            o.pub.wait_for_all_acked(Duration(seconds=max(0.0, end - time.monotonic())))

    def _reconfigure(self, config: C) -> None:
        self.config = config
        self.on_config(config)

    def _check_config(self, config: C) -> None:
        """Let the stage refuse a run-time configuration it cannot take (its ``check``)."""
        check = getattr(self.stage, "check", None)
        if check is not None:
            check(config)

    def _apply_descriptor(
        self, parameter: Parameter, descriptor: Any = None, check_read_only: bool = True
    ) -> SetParametersResult:
        """The type and range check of rclpy, its refusal worded by the parameter's own rule.

        rclpy refuses a value of another type or outside the descriptor's range before any
        on-set callback runs, and says ``Wrong parameter type, expected 'Type.DOUBLE' got
        'Type.INTEGER'`` without naming the node or the parameter (``ros2 param load`` sets
        many at once): the refusal names both, with the value and what is allowed.
        """
        result: SetParametersResult = super()._apply_descriptor(
            parameter, descriptor, check_read_only
        )
        spec = getattr(self, "_specs", {}).get(parameter.name)  # rclpy's own: set later
        if result.successful or spec is None or result.reason.startswith("Trying to set"):
            return result
        value = _plain(parameter.value)
        try:
            reason = spec.check(spec.coerce(value))
        except ParameterError as exc:
            reason = str(exc)
        if reason is None:  # a type coerce takes (an integer for a double): rclpy does not
            written = [float(v) for v in value] if isinstance(value, list) else float(value)
            given = "a list of integers" if isinstance(value, list) else "an integer"
            reason = (
                f"{parameter.name} = {value!r} is {given}; the parameter is {spec.kind} "
                f"(write {written!r}): allowed {spec.allowed()}"
            )
        result.reason = f"{self.get_name()}: {reason}"
        return result

    def on_config(self, config: C) -> None:
        """Take a new configuration accepted at run time (default: the stage takes it)."""
        self.stage.reconfigure(config)

    @property
    def grid(self) -> BlockGrid | None:
        """The node's block grid once it knows it (names the block of a refused message)."""
        return self.stage.grid

    def on_refused(self, exc: BlockRefused) -> None:
        """Called after the node refused a message (default: nothing more to do)."""

    def refuse(self, topic: graph.Topic, raw: bytes | None, exc: Exception) -> None:
        """Refuse a message of ``topic``: count it, say so at once (ERROR), tell the node."""
        refused = refusal(topic, raw or b"", exc, self.grid)
        self.health.refuse(refused)
        self.on_refused(refused)

    def subscribe(self, topic: graph.Topic, take: Callable[[Any], None], raw: bool = True) -> Any:
        """A lockstep input: one publisher only, and its refusals are the node's.

        A message is refused (and the run ends) when it does not decode, the lockstep
        cannot take it (:class:`BlockRefused`), the core refuses it, or the topic has a
        second publisher (named, with the first, in the refusal).
        """
        sub: Any = None

        def callback(msg: Any) -> None:
            try:
                stranger = second_publisher(self, sub)
                if stranger is not None:
                    raise ValueError(stranger)
                take(msg)
            except (BlockRefused, ValueError) as exc:  # codec and core errors are ValueErrors
                self.refuse(topic, msg if raw else None, exc)

        sub = subscription(self, topic, callback, raw=raw)
        return sub


ASK_AGAIN_S = 2.0
"""Wall seconds :func:`ask_until_answered` waits for an answer before it asks again."""

K = TypeVar("K")


def ask_until_answered(
    requests: Mapping[K, Callable[[], Any]],
    spin_until: Callable[[Callable[[], bool], Callable[[], str]], None],
    again_s: float = ASK_AGAIN_S,
) -> dict[K, Any]:
    """Send service requests and send each again until it is answered; the first answers.

    Fast DDS (rmw_fastrtps) answers only a client whose response reader the service has
    matched: ``wait_for_service`` is true once the *client* has matched the service, and
    a request that arrives before the *service* has matched the client's reader (under
    load, a second or more later) has its answer dropped on the service's side after
    100 ms ("failed to send response (timeout): client will not receive response";
    ros2/rmw_fastrtps#390, #467, #704), so a client that asks once waits for good. Only
    for requests that may be repeated (reads, or sets of the same values).

    Args:
        requests: Key → a callable that sends the request and returns its future
            (``client.call_async(...)``, ``AsyncParameterClient.get_parameters(...)``).
        spin_until: Spins the executor until its first argument returns True; raises with
            the text of its second when it gives up.
        again_s: Wall seconds to wait for an answer before a request is sent again.

    Returns:
        Key → the result of the first answer to its request.
    """
    sent: dict[K, list[Any]] = {k: [] for k in requests}
    asked: dict[K, float] = {}

    def answered() -> bool:
        now = time.monotonic()
        for k, futures in sent.items():
            if any(f.done() for f in futures):
                continue
            if k not in asked or now - asked[k] > again_s:
                futures.append(requests[k]())
                asked[k] = now
        return all(any(f.done() for f in futures) for futures in sent.values())

    spin_until(
        answered,
        lambda: (
            "no answer to "
            + ", ".join(
                f"{k} (requests sent: {len(f)})"
                for k, f in sent.items()
                if not any(x.done() for x in f)
            )
        ),
    )
    return {k: next(f for f in futures if f.done()).result() for k, futures in sent.items()}


def read_parameters(
    node: Node,
    wanted: Mapping[str, Sequence[str]],
    spin_until: Callable[[Callable[[], bool], Callable[[], str]], None],
) -> dict[str, dict[str, Any]]:
    """Read parameters of other nodes over their parameter services (as ``ros2 param get``).

    Each request is sent again until answered (:func:`ask_until_answered`).

    Args:
        node: The node that asks.
        wanted: Fully qualified node name → parameter names.
        spin_until: Spins the executor until its first argument returns True; raises with
            the text of its second when it gives up.

    Returns:
        Node → parameter → value (Python types; arrays as lists; None when not set).
    """
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    clients = {n: AsyncParameterClient(node, n) for n in wanted}
    spin_until(
        lambda: all(c.services_are_ready() for c in clients.values()),
        lambda: (
            "the parameter services of "
            + ", ".join(n for n, c in clients.items() if not c.services_are_ready())
            + " did not appear"
        ),
    )
    answers = ask_until_answered(
        {n: partial(clients[n].get_parameters, list(wanted[n])) for n in wanted}, spin_until
    )
    out: dict[str, dict[str, Any]] = {}
    for n, answer in answers.items():
        values = [parameter_value_to_python(v) for v in answer.values]
        out[n] = {
            name: (v.tolist() if hasattr(v, "tolist") else list(v) if isinstance(v, tuple) else v)
            for name, v in zip(wanted[n], values, strict=True)
        }
    return out


def make_executor(kind: str | None = None) -> rclpy.executors.Executor:
    """The executor to spin on: ``events`` or ``single`` (default: $REGEN_EXECUTOR or events).

    The EventsExecutor takes about six times the messages per second of the
    SingleThreadedExecutor here; with one process per node it took the graph from 12× to
    21× real time (60 s runs, ``simulate --processes multi``, this 2-core machine).
    """
    if kind is None:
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

    ROS arguments rcl cannot parse end the node with one line and exit code 2, an rcl
    that cannot start with exit code 1 (:class:`regen_graph.stop.StartError`); a
    :class:`StartupParameterError` ends it with the reason on stderr and exit code 2, a
    failed run with its error and exit code 1; SIGINT or SIGTERM ends it cleanly with 0
    (see :mod:`regen_graph.stop`).
    """
    codes: dict[type[Exception], int] = {StartupParameterError: 2, **(errors or {})}
    argv = list(args if args is not None else sys.argv)
    try:
        stop.init(argv)
    except stop.StartError as exc:  # bad ROS arguments, or rcl cannot start
        prog = os.path.basename(argv[0]) if argv else "node"
        print(f"error: {prog}: {exc}", file=sys.stderr)
        return exc.code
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
            if isinstance(node, GraphNode) and node.context.ok():
                node.settle()  # what it said last (an ERROR status) must reach its readers
            if finish is not None:
                code = finish(node) or code
            node.destroy_node()
        stop.shutdown()
    return code
