"""The converter node's parameters and its typed configuration, no rclpy.

The typed configuration is the core's :class:`~boost_converter_node.params.PowerChainParams`,
and each parameter's default, unit and range are its flat form's
(:data:`~boost_converter_node.params.FLAT_PARAMETERS`). The converter owns the chain: it
publishes these parameters on ``/converter/chain``, and the controller respects the
limits of that chain (:func:`from_params` reads them back).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from boost_converter_node.params import FLAT_PARAMETERS, ParameterSpec, PowerChainParams
from regen_graph.parameters import ParamSpec, refusal, resolve

_DEFAULTS = PowerChainParams().as_flat()


def _spec(s: ParameterSpec) -> ParamSpec:
    default = _DEFAULTS[s.name]
    if isinstance(default, bool):
        return ParamSpec(s.name, default, s.description)
    if isinstance(default, str):
        return ParamSpec(s.name, default, s.description, read_only=True)
    # Which sizes must be strictly positive is the core's to say (from_params).
    return ParamSpec(s.name, float(default), s.description, s.unit, s.minimum, s.maximum)


PARAMS: tuple[ParamSpec, ...] = tuple(_spec(s) for s in FLAT_PARAMETERS)


def from_params(values: Mapping[str, Any]) -> PowerChainParams:
    """The chain of a parameter set (missing names keep their defaults).

    Raises:
        ValueError: an unknown name, a value out of range, a non-physical chain.
    """
    try:
        return PowerChainParams.from_flat(resolve(PARAMS, values))
    except ValueError as exc:
        raise refusal(values, exc) from None
