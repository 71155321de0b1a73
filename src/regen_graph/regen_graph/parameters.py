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

    def descriptor(self) -> Any:
        """The ROS parameter descriptor (ranges only where rclpy can express them)."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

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


def resolve(specs: Sequence[ParamSpec], given: Mapping[str, Any]) -> dict[str, Any]:
    """Every parameter of ``specs``: the given values over the defaults, each checked.

    Raises:
        ParameterError: an unknown name (the known ones are listed) or a value out of range.
    """
    by_name = {s.name: s for s in specs}
    unknown = sorted(set(given) - set(by_name))
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) {', '.join(unknown)}; known are {', '.join(by_name)}"
        )
    values = {s.name: s.default for s in specs}
    values.update(given)
    for name, value in values.items():
        reason = by_name[name].check(value)
        if reason is not None:
            raise ParameterError(reason)
    return values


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
