"""The controller node's parameters and its typed configuration, no rclpy.

The defaults are the core's (:class:`~harvest_controller.controller.ControllerParams`,
:class:`~harvest_controller.decision.DecisionParams`,
:class:`~harvest_controller.roughness.RoughnessParams`). The controller has no vehicle
and no power chain of its own: it designs its laws for the car's vehicle and respects the
converter's limits, which those nodes publish (``/suspension/vehicle``,
``/converter/chain``); :func:`for_plant` puts them into the configuration.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from boost_converter_node.params import PowerChainParams
from harvest_controller.controller import ControllerParams, Strategy
from harvest_controller.decision import DecisionParams, Preference
from harvest_controller.roughness import RoughnessParams
from quarter_car_node.config import CarConfig
from regen_graph.parameters import ParamSpec, resolve

_C = ControllerParams()
_D = _C.decision
_R = _C.roughness

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "strategy",
        _C.strategy.value,
        "adaptive: the decision table; or a fixed mode",
        choices=tuple(s.value for s in Strategy),
    ),
    ParamSpec(
        "preference",
        _C.preference.value,
        "What the user favours (may change at run time)",
        choices=tuple(p.value for p in Preference),
    ),
    ParamSpec(
        "active_law", _C.active_law, "Control law of the active mode", choices=("lqr", "skyhook")
    ),
    ParamSpec(
        "skyhook_damping",
        _C.skyhook_damping_ns_per_m,
        "Skyhook damping c_sky",
        "N·s/m",
        low=0.0,
        high=1e5,
    ),
    ParamSpec(
        "regen_damping",
        0.0 if _C.regen_damping_ns_per_m is None else _C.regen_damping_ns_per_m,
        "Damping the machine emulates in regenerative mode; 0 chooses it by preference",
        "N·s/m",
        low=0.0,
        high=1e5,
    ),
    ParamSpec("soc_ceiling", _D.soc_ceiling, "SOC at or above which charging stops", "", 0.0, 1.0),
    ParamSpec(
        "soc_floor", _D.soc_floor, "SOC at or below which no active power is drawn", "", 0.0, 1.0
    ),
    ParamSpec(
        "soc_hysteresis", _D.soc_hysteresis, "SOC margin to re-enter the normal band", "", 0.0, 0.5
    ),
    ParamSpec(
        "rough_on_phi0",
        _D.rough_on_phi0,
        "Φ0 at or above which the road is rough",
        "m³/rad",
        low=0.0,
        high=1.0,
        low_exclusive=True,
    ),
    ParamSpec(
        "rough_off_phi0",
        _D.rough_off_phi0,
        "Φ0 at or below which it is smooth again",
        "m³/rad",
        low=0.0,
        high=1.0,
        low_exclusive=True,
    ),
    ParamSpec(
        "min_dwell",
        _D.min_dwell_s,
        "Minimum time in a mode before the road may change it",
        "s",
        low=0.0,
        high=3600.0,
    ),
    ParamSpec(
        "roughness_window",
        _R.window_s,
        "Sliding window of the roughness estimator",
        "s",
        low=0.5,
        high=600.0,
    ),
)


def from_params(values: Mapping[str, Any]) -> ControllerParams:
    """The controller's configuration of a parameter set (missing names keep their defaults).

    It holds the default vehicle and chain until :func:`for_plant` gives it the car's
    and the converter's.

    Raises:
        ValueError: an unknown name, a value out of range, an inconsistent set (e.g. the
            SOC floor above the ceiling).
    """
    p = resolve(PARAMS, values)
    return ControllerParams(
        strategy=Strategy.from_label(p["strategy"]),
        preference=Preference.from_label(p["preference"]),
        decision=DecisionParams(
            soc_ceiling=p["soc_ceiling"],
            soc_floor=p["soc_floor"],
            soc_hysteresis=p["soc_hysteresis"],
            rough_on_phi0=p["rough_on_phi0"],
            rough_off_phi0=p["rough_off_phi0"],
            min_dwell_s=p["min_dwell"],
        ),
        roughness=RoughnessParams(window_s=p["roughness_window"]),
        active_law=p["active_law"],
        skyhook_damping_ns_per_m=p["skyhook_damping"],
        regen_damping_ns_per_m=p["regen_damping"] or None,
    )


def for_plant(
    params: ControllerParams, car: CarConfig, chain: PowerChainParams
) -> ControllerParams:
    """The configuration with the car's vehicle and mechanical damper and the converter's chain."""
    return dataclasses.replace(
        params,
        vehicle=car.vehicle,
        mechanical_damping_ns_per_m=car.mechanical_damping_ns_per_m,
        chain=chain,
    )
