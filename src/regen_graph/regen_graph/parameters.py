"""Node parameters as declarations, no rclpy: name, default, unit, range, description.

Each node package holds its parameter table in a pure ``config`` module, built from the
core's own dataclass defaults (one owner per default), and turns a set of values into
its typed configuration there (``from_params``). :mod:`regen_graph.node_support` declares
the table on a node; tools (``simulate``, the reference loop, the parameter reference in
docs/parameters.md) read it without starting ROS.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

ParamValue = bool | int | float | str | list[float] | list[str] | list[int]


class ParameterError(ValueError):
    """A parameter that is unknown or whose value is not allowed (named, with the rule)."""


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
        array_type: ``double`` or ``string`` for an array parameter whose default is [].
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
    array_type: str | None = None

    @property
    def kind(self) -> str:
        """The parameter's ROS type: bool, integer, double, string, double[] or string[]."""
        if self.array_type is not None:
            return f"{self.array_type}[]"
        if isinstance(self.default, list):
            items = self.default
            return "string[]" if items and isinstance(items[0], str) else "double[]"
        if isinstance(self.default, bool):
            return "bool"
        if isinstance(self.default, int):
            return "integer"
        if isinstance(self.default, float):
            return "double"
        return "string"

    def allowed(self) -> str:
        """Human description of the allowed values (what :meth:`check` accepts)."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        kind = self.kind
        if kind == "bool":
            return "true or false"
        if kind in ("string", "string[]"):
            return "text" if kind == "string" else "a list of text"
        unit = f" {self.unit}" if self.unit else ""
        number = "an integer" if kind == "integer" else "a finite number"
        if kind == "double[]":
            number = "finite numbers"

        def fmt(v: float) -> str:
            return str(int(v)) if kind == "integer" else f"{v:g}"

        lo = None if self.low is None else fmt(self.low)
        hi = None if self.high is None else fmt(self.high)
        if lo is not None and hi is not None:
            left = "(" if self.low_exclusive else "["
            return f"{number} in {left}{lo}, {hi}]{unit}"
        if lo is not None:
            return f"{number} {'>' if self.low_exclusive else '>='} {lo}{unit}"
        if hi is not None:
            return f"{number} <= {hi}{unit}"
        return number + unit

    def coerce(self, value: Any) -> Any:
        """``value`` as this parameter's type, or :class:`ParameterError` if it is another.

        Strict, as ``ros2 param set`` is: an integer is taken for a double (50 for 50.0),
        nothing else crosses types (2.5 is not an integer, true is not a number, "3" is
        not a number).
        """
        kind = self.kind

        def wrong() -> ParameterError:
            got = type(value).__name__ if not isinstance(value, list) else "list"
            return ParameterError(
                f"{self.name} = {value!r} is {_article(got)}; the parameter is {kind}: "
                f"allowed {self.allowed()}"
            )

        if kind == "bool":
            if isinstance(value, bool):
                return value
            raise wrong()
        if kind == "integer":
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            raise wrong()
        if kind == "double":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise wrong()
            return float(value)
        if kind == "string":
            if isinstance(value, str):
                return value
            raise wrong()
        if not isinstance(value, (list, tuple)):
            raise wrong()
        items = list(value)
        if kind == "string[]":
            if all(isinstance(v, str) for v in items):
                return items
            raise wrong()
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
            return [float(v) for v in items]
        raise wrong()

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

    def descriptor(self) -> Any:
        """The ROS parameter descriptor: description, type, constraints and ranges.

        ``additional_constraints`` states what :meth:`check` accepts (``ros2 param
        describe`` shows it); the integer and floating-point ranges are set where rclpy
        can express them (inclusive bounds; an open end is ±inf for a double).
        """
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        types = {
            "bool": 1,
            "integer": 2,
            "double": 3,
            "string": 4,
            "double[]": 8,
            "string[]": 9,
        }
        unit = f" [{self.unit}]" if self.unit else ""
        d = ParameterDescriptor(
            description=f"{self.description}{unit}",
            type=types[self.kind],
            additional_constraints=f"allowed {self.allowed()}",
            read_only=self.read_only,
        )
        if self.low_exclusive or (self.low is None and self.high is None):
            return d
        if self.kind == "double":
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=-math.inf if self.low is None else float(self.low),
                    to_value=math.inf if self.high is None else float(self.high),
                )
            ]
        elif self.kind == "integer" and self.low is not None and self.high is not None:
            d.integer_range = [
                IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)
            ]
        return d


def _article(type_name: str) -> str:
    names = {"str": "text", "bool": "a bool", "int": "an integer", "float": "a double"}
    return names.get(type_name, f"a {type_name}")


def resolve(specs: Sequence[ParamSpec], given: Mapping[str, Any]) -> dict[str, Any]:
    """Every parameter of ``specs``: the given values over the defaults, each checked.

    Raises:
        ParameterError: an unknown name (the known ones are listed), a value of another
            type (:meth:`ParamSpec.coerce`) or out of range.
    """
    by_name = {s.name: s for s in specs}
    unknown = sorted(set(given) - set(by_name))
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) {', '.join(unknown)}; known are {', '.join(by_name)}"
        )
    values = {s.name: s.default for s in specs}
    values.update({name: by_name[name].coerce(value) for name, value in given.items()})
    for name, value in values.items():
        reason = by_name[name].check(value)
        if reason is not None:
            raise ParameterError(reason)
    return values


WAIT_FOR = ParamSpec(
    "wait_for",
    [],
    "Nodes (in this node's namespace) that must subscribe to this node's topics before it "
    "publishes on them, besides the loop's own consumers: a recorder, a bridge or a summary "
    "started beside the graph then gets every message from the first (e.g. [recorder]; "
    "name:topic waits for that node on that topic only, e.g. tap:suspension/state, quoted "
    "in YAML: -p \"wait_for:=['tap:suspension/state']\")",
    array_type="string",
    read_only=True,
)
"""A parameter of every node of the graph (:class:`~regen_graph.node_support.GraphNode`)."""

GRAPH_PARAMS: tuple[ParamSpec, ...] = (WAIT_FOR,)
"""The graph layer's own parameters, declared by every node of the loop."""

RCLPY_PARAMETERS: tuple[str, ...] = ("use_sim_time", "start_type_description_service")
"""Parameters rclpy declares on every node itself."""


def refusal(values: Mapping[str, Any], exc: ValueError) -> ValueError:
    """A core's refusal of a parameter set, naming the parameters given where it does not.

    The cores name their own fields (``speed must be > 0 m/s``, ``current_limit_a``);
    the user set node parameters (``speed_kmh``, ``machine_current_limit_a``): when the
    message names none of those given, they are put in front with their values.
    """
    message = str(exc)
    if any(name in message for name in values):
        return exc
    given = ", ".join(f"{name} = {value!r}" for name, value in values.items())
    return ParameterError(f"{given}: {message}" if given else message)
