"""The car node's parameters and its typed configuration, no rclpy.

The defaults are the core's (:data:`~quarter_car_node.vehicle.DEFAULT_VEHICLE`,
:data:`~quarter_car_node.vehicle.DEFAULT_MECHANICAL_DAMPING_NS_PER_M`): the car that
``ros2 run quarter_car_node quarter_car_node`` runs without a params file is the car of
the default scenario. The car owns the vehicle: it publishes the parameters of
:data:`VEHICLE_PARAMS` on ``/suspension/vehicle``, and the controller designs its laws
for those (:func:`from_params` reads them back).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from quarter_car_node.vehicle import (
    DEFAULT_MECHANICAL_DAMPING_NS_PER_M,
    DEFAULT_VEHICLE,
    VehicleParams,
)
from regen_graph.parameters import ParamSpec, resolve

_V = DEFAULT_VEHICLE

VEHICLE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("m1", _V.m1, "Sprung mass (body)", "kg", low=0.0, high=1e5, low_exclusive=True),
    ParamSpec(
        "m2", _V.m2, "Unsprung mass (wheel, axle)", "kg", low=0.0, high=1e4, low_exclusive=True
    ),
    ParamSpec("k1", _V.k1, "Suspension stiffness", "N/m", low=0.0, high=1e8, low_exclusive=True),
    ParamSpec("k2", _V.k2, "Tyre stiffness", "N/m", low=0.0, high=1e9, low_exclusive=True),
    ParamSpec(
        "c1",
        _V.c1,
        "Design suspension damping, mechanical and electric (the controller's regenerative "
        "laws are designed around it)",
        "N·s/m",
        low=0.0,
        high=1e6,
    ),
    ParamSpec("c2", _V.c2, "Tyre damping", "N·s/m", low=0.0, high=1e6),
    ParamSpec(
        "mechanical_damping",
        DEFAULT_MECHANICAL_DAMPING_NS_PER_M,
        "Damping of the mechanical damper in parallel with the machine",
        "N·s/m",
        low=0.0,
        high=1e6,
    ),
)
"""The vehicle: the car's parameters that it publishes for the controller."""

PARAMS: tuple[ParamSpec, ...] = (
    *VEHICLE_PARAMS,
    ParamSpec(
        "state_decimation",
        1,
        "Publish every n-th physics sample on /suspension/state",
        "",
        low=1,
        high=1000,
        read_only=True,
    ),
)


@dataclass(frozen=True)
class CarConfig:
    """What the car runs.

    Attributes:
        vehicle: The vehicle (its c1 the design damping).
        mechanical_damping_ns_per_m: The mechanical damper in parallel with the machine
            (N·s/m), the car's c_mech.
        state_decimation: Every n-th physics sample goes out on ``/suspension/state``.
    """

    vehicle: VehicleParams = DEFAULT_VEHICLE
    mechanical_damping_ns_per_m: float = DEFAULT_MECHANICAL_DAMPING_NS_PER_M
    state_decimation: int = 1

    def vehicle_params(self) -> dict[str, float]:
        """The values of :data:`VEHICLE_PARAMS` (what ``/suspension/vehicle`` carries)."""
        return {**self.vehicle.as_dict(), "mechanical_damping": self.mechanical_damping_ns_per_m}


def from_params(values: Mapping[str, Any]) -> CarConfig:
    """The configuration of a parameter set (missing names keep their defaults).

    Raises:
        ValueError: an unknown name, a value out of range, a non-physical vehicle.
    """
    p = resolve(PARAMS, values)
    vehicle = VehicleParams(m1=p["m1"], m2=p["m2"], k1=p["k1"], k2=p["k2"], c1=p["c1"], c2=p["c2"])
    return CarConfig(vehicle, float(p["mechanical_damping"]), int(p["state_decimation"]))
