"""The power chain's own exception type and the checks that raise it."""

from __future__ import annotations

import math
import numbers


class PowerChainError(ValueError):
    """A non-physical or out-of-range value in the power chain (names the value and the rule)."""


def require_positive(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and > 0, else raise.

    Args:
        name: Parameter name used in the message.
        value: The value to check.

    Returns:
        The value as a float.

    Raises:
        PowerChainError: If the value is not a finite number > 0.
    """
    v = _as_float(name, value)
    if not (math.isfinite(v) and v > 0.0):
        raise PowerChainError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def require_non_negative(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and >= 0, else raise.

    Args:
        name: Parameter name used in the message.
        value: The value to check.

    Returns:
        The value as a float.

    Raises:
        PowerChainError: If the value is not a finite number >= 0.
    """
    v = _as_float(name, value)
    if not (math.isfinite(v) and v >= 0.0):
        raise PowerChainError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def require_duty(name: str, value: float, upper: float = 1.0) -> float:
    """Return a duty cycle if it lies in [0, upper) (upper <= 1), else raise.

    Args:
        name: Parameter name used in the message.
        value: The duty cycle to check.
        upper: Exclusive upper bound (1 for any duty cycle).

    Returns:
        The duty cycle as a float.

    Raises:
        PowerChainError: If the duty cycle is outside [0, upper).
    """
    v = _as_float(name, value)
    if not (math.isfinite(v) and 0.0 <= v < upper):
        raise PowerChainError(f"{name} must lie in [0, {upper:g}), got {value!r}")
    return v


def _as_float(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise PowerChainError(f"{name} must be a number, got {value!r}")
    return float(value)
