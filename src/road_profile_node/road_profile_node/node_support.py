"""What every node of the graph shares: declared parameters, health counters, ``main()``.

The physics stays in the pure cores; this module only wires ROS 2 to them:

* :class:`ParamSpec` declares a parameter with a descriptor (description, unit, range or
  choices). A bad value at start raises :class:`StartupParameterError` (``run_node`` logs
  it and exits non-zero); a bad value at run time is rejected with a reason and the node
  keeps its last good parameters.
* :class:`Health` counts what a node received, rejected and found missing, and publishes
  it on ``/diagnostics``.
* :func:`run_node` is the Jazzy ``main()``: init, spin, clean exit on SIGINT or SIGTERM.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from road_profile_node import graph, stop

ParamValue = bool | int | float | str | list[float] | list[str] | list[int]


class StartupParameterError(ValueError):
    """A parameter given to a node at start is invalid: the node cannot run."""


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    Attributes:
        name: Parameter name.
        default: Default value; its type is the parameter's type.
        description: What it is, for ``ros2 param describe``.
        unit: SI unit ("" when dimensionless).
        low: Inclusive lower bound (numbers), or None.
        high: Inclusive upper bound (numbers), or None.
        choices: Allowed values (strings), or None.
        read_only: True when it cannot change once the node runs.
        low_exclusive: True when the lower bound itself is not allowed (e.g. > 0).
    """

    name: str
    default: ParamValue
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    low_exclusive: bool = False
    array_type: str | None = None  # "double" or "string": needed when the default is []

    def allowed(self) -> str:
        """Human description of the allowed values."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if isinstance(self.default, bool):
            return "true or false"
        if isinstance(self.default, str) or self.array_type == "string":
            return "text"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if self.low_exclusive or self.low is None else "["
        unit = f" {self.unit}" if self.unit else ""
        return f"{left}{lo}, {hi}]{unit}"

    def check(self, value: Any) -> str | None:
        """Return why ``value`` is not allowed, or None when it is."""
        if self.choices is not None:
            if value not in self.choices:
                return f"{self.name} = {value!r} is not allowed: {self.allowed()}"
            return None
        values = value if isinstance(value, list) else [value]
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if isinstance(v, float) and not math.isfinite(v):
                return f"{self.name} = {value!r} is not finite: allowed {self.allowed()}"
            too_low = self.low is not None and (
                v <= self.low if self.low_exclusive else v < self.low
            )
            too_high = self.high is not None and v > self.high
            if too_low or too_high:
                return f"{self.name} = {value!r} is out of range: allowed {self.allowed()}"
        return None

    def descriptor(self) -> ParameterDescriptor:
        """The ROS parameter descriptor (ranges only where rclpy can express them)."""
        unit = f" [{self.unit}]" if self.unit else ""
        d = ParameterDescriptor(
            description=f"{self.description}{unit}; allowed {self.allowed()}",
            read_only=self.read_only,
        )
        scalar = self.default
        if self.low is not None and self.high is not None and not self.low_exclusive:
            if isinstance(scalar, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(self.low), to_value=float(self.high))
                ]
            elif isinstance(scalar, int) and not isinstance(scalar, bool):
                d.integer_range = [
                    IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)
                ]
        return d


CrossCheck = Callable[[dict[str, Any]], object]
"""Checks a whole parameter set, typically by building the core's configuration from it;
raises ValueError (every core's own errors are ValueErrors) with the reason."""


def declare_parameters(
    node: Node,
    specs: Sequence[ParamSpec],
    cross_check: CrossCheck | None = None,
    on_change: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their validated values.

    Args:
        node: The node.
        specs: The parameters.
        cross_check: Checks the whole set (at start and before a change is taken) and
            raises ValueError with the reason; its return value is ignored.
        on_change: Called with the whole new set after an accepted run-time change.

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
        value = param.value
        if value is None:
            value = []
        elif isinstance(value, tuple) or type(value).__name__ == "array":
            value = list(value)
        reason = spec.check(value)
        if reason is not None:
            raise StartupParameterError(f"{node.get_name()}: {reason}")
        values[spec.name] = value
    if cross_check is not None:
        try:
            cross_check(values)
        except ValueError as exc:
            raise StartupParameterError(f"{node.get_name()}: {exc}") from exc

    def callback(params: list[Parameter]) -> SetParametersResult:
        new = dict(values)
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue  # use_sim_time and other parameters rclpy owns
            if spec.read_only:
                return SetParametersResult(
                    successful=False, reason=f"{p.name} cannot change while the node runs"
                )
            value = list(p.value) if isinstance(p.value, (tuple, list)) else p.value
            if type(p.value).__name__ == "array":
                value = list(p.value)
            reason = spec.check(value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
            new[p.name] = value
        try:
            if cross_check is not None:
                cross_check(new)
            if on_change is not None:
                on_change(new)
        except ValueError as exc:  # the core refused the set: keep the last good one
            return SetParametersResult(successful=False, reason=str(exc))
        values.update(new)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)
    return values


@dataclass
class Health:
    """Counters of one node, published on ``/diagnostics``."""

    node: Node
    hardware_id: str = "regen_suspension"
    counters: dict[str, int] = field(default_factory=dict)
    last_error: str = ""
    stamp_ns: Callable[[], int] | None = None  # the sim time to stamp with; node clock if None

    def __post_init__(self) -> None:
        self._pub = publisher(self.node, graph.DIAGNOSTICS)

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to a counter."""
        self.counters[name] = self.counters.get(name, 0) + n

    def published(self, n: int = 1) -> None:
        """Count ``n`` messages this node published on the graph's topics."""
        self.count("messages_published", n)

    def reject(self, topic: str, reason: str) -> None:
        """A message was rejected (not propagated): count it and keep the reason."""
        self.count("messages_rejected")
        self.last_error = f"{topic}: {reason}"
        self.node.get_logger().warning(
            f"rejected a message on {topic}: {reason}", throttle_duration_sec=5.0
        )

    def status(self) -> DiagnosticStatus:
        """The node's status now."""
        level = DiagnosticStatus.OK
        message = "ok"
        if self.counters.get("messages_rejected", 0) or self.counters.get("messages_dropped", 0):
            level = DiagnosticStatus.WARN
            message = self.last_error or "messages dropped"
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
        if self.stamp_ns is not None:
            msg.header.stamp = graph.to_time_msg(self.stamp_ns())
        else:
            msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._pub.publish(msg)


def publisher(node: Node, topic: graph.Topic) -> Any:
    """A publisher on one of the contract's topics, with its type and QoS."""
    return node.create_publisher(topic.msg_type, topic.name, topic.qos)


def subscription(node: Node, topic: graph.Topic, callback: Callable[[Any], None]) -> Any:
    """A subscription to one of the contract's topics, with its type and QoS."""
    return node.create_subscription(topic.msg_type, topic.name, callback, topic.qos)


def make_executor(kind: str | None = None) -> rclpy.executors.Executor:
    """The executor to spin on: ``events`` or ``single`` (default: $REGEN_EXECUTOR or single)."""
    if kind is None:
        import os

        kind = os.environ.get("REGEN_EXECUTOR", "single")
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
) -> int:
    """The Jazzy ``main()`` of one node: returns the process exit code.

    Args:
        factory: Builds the node (after ``rclpy.init``).
        args: Command line (default ``sys.argv``).
        until: Given the node, a future to spin until (the node then exits by itself when
            it completes), or None to spin until SIGINT.

    A :class:`StartupParameterError` ends the node with the reason on stderr and exit
    code 2; SIGINT or SIGTERM ends it cleanly with 0 (see :mod:`road_profile_node.stop`).
    """
    stop.init(args if args is not None else sys.argv)
    node: Node | None = None
    code = 0
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        stop.spin_until_stopped(executor, node, until(node) if until is not None else None)
    except StartupParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        stop.shutdown()
    return code
