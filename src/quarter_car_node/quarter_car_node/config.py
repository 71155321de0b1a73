"""The car node's parameters and its typed configuration, no rclpy.

The defaults are the core's (:data:`~quarter_car_node.vehicle.DEFAULT_VEHICLE`,
:data:`~quarter_car_node.vehicle.DEFAULT_MECHANICAL_DAMPING_NS_PER_M`): the car that
``ros2 run quarter_car_node quarter_car_node`` runs without a params file is the car of
the default scenario. The car owns the vehicle: it publishes the parameters of
:data:`VEHICLE_PARAMS` on ``/suspension/vehicle``, and the controller designs its laws
for those (:func:`from_params` reads them back).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from quarter_car_node.vehicle import (
    DEFAULT_MECHANICAL_DAMPING_NS_PER_M,
    DEFAULT_VEHICLE,
    VehicleParams,
)
from regen_graph.lockstep import MAX_PHYSICS_RATE_HZ, Timing
from regen_graph.parameters import ParameterError, ParamSpec, refusal, resolve
from regen_graph.wire import ActuatorLaw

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

    def __post_init__(self) -> None:
        if isinstance(self.state_decimation, bool) or not isinstance(self.state_decimation, int):
            raise ParameterError(
                f"state_decimation = {self.state_decimation!r} must be a whole number >= 1"
            )
        # No physics rate the road accepts resolves a faster car (see check_timing).
        reason = _unresolved(self.vehicle, 1.0 / MAX_PHYSICS_RATE_HZ)
        if reason is not None:
            raise ParameterError(
                f"{reason}: no physics rate can simulate it (at most "
                f"{MAX_PHYSICS_RATE_HZ:g} Hz); give the masses and stiffnesses of a car"
            )

    def vehicle_params(self) -> dict[str, float]:
        """The values of :data:`VEHICLE_PARAMS` (what ``/suspension/vehicle`` carries)."""
        return {**self.vehicle.as_dict(), "mechanical_damping": self.mechanical_damping_ns_per_m}


def _unresolved(vehicle: VehicleParams, dt_s: float) -> str | None:
    """Why a physics step dt cannot simulate the vehicle, or None when it can.

    The discretisation itself is exact for any dt (the matrix exponential), but the
    force law is piecewise affine and its regime (inside the dead band, linear,
    saturated) is decided from the state at the start of each step; the samples are all
    the controller and the converter see. A mode at or above the Nyquist frequency 1/(2·dt)
    turns more than half a period within one step: its samples alias to another
    frequency, and a regime decided once per half period or less is no law at all. So
    both undamped natural frequencies must lie below 1/(2·dt). The default car (1.15 Hz,
    11.3 Hz) at 1 kHz stays a factor 44 below it.
    """
    body, wheel = vehicle.natural_frequencies_hz
    nyquist = 0.5 / dt_s
    if wheel < nyquist:
        return None
    v = vehicle
    return (
        f"m1 = {v.m1:g} kg, m2 = {v.m2:g} kg, k1 = {v.k1:g} N/m, k2 = {v.k2:g} N/m give "
        f"natural frequencies of {body:.4g} Hz and {wheel:.4g} Hz, not below the Nyquist "
        f"frequency {nyquist:g} Hz of a {dt_s * 1e3:g} ms physics step"
    )


def check_timing(config: CarConfig, timing: Timing) -> None:
    """Refuse a car that the run's physics step and blocks cannot simulate.

    Args:
        config: The car.
        timing: The run's physics step and block size (the road's).

    Raises:
        ParameterError: a natural frequency at or above the Nyquist frequency of the step
            (see :func:`_unresolved`), or a ``state_decimation`` that does not divide
            the block (a state block must cover the road block it was computed from).
    """
    reason = _unresolved(config.vehicle, timing.dt_s)
    if reason is not None:
        rate = 1.0 / timing.dt_s
        need = 2.0 * config.vehicle.natural_frequencies_hz[1]
        raise ParameterError(
            f"{reason} (physics_rate_hz = {rate:g}): raise physics_rate_hz above "
            f"{need:.4g} Hz or give a slower car"
        )
    d, n = config.state_decimation, timing.samples
    if n % d != 0:
        divisors = ", ".join(str(i) for i in range(1, n + 1) if n % i == 0)
        raise ParameterError(
            f"state_decimation = {d} does not divide the {n} physics samples of a block "
            f"(physics_rate_hz / exchange_rate_hz): allowed are {divisors}"
        )


MAX_SATURATED_STEP_GAIN = 2.0
"""The most a saturated physics step may move the force law's linear part, in force limits.

The law's linear part (gains and c_e) is inside the exact discretisation; what is
explicit is the regime, decided from the state at the start of each step. Over a step
in which the law is saturated the car applies ±F_max for the whole step. If that step
alone can move the linear part g·x + c_e·v_d by more than the 2·F_max between the
limits, a step that starts saturated one way can end beyond the other limit, and the
regime taken for the whole step is wrong for most of it. Below 2 a saturated step ends
at worst just inside the other limit, where the next step is exact. Measured (class C
and D at 60 km/h, F_max 1 to 4 kN, dt = 1 ms against dt = 50 µs): every figure within
0.5 % for a gain up to 2; the wheel acceleration RMS 0.5 to 2.4 % off at 2.5, 1 to 3 %
at 3, 2 to 6 % at 4, 7 to 15 % at 6 and 70 % at 100, the mean powers up to 10 %. For a
damper c_e the gain is c_e·dt·(1/m1 + 1/m2): at 1 ms on the default car, c_e up to
72 kN·s/m (the default chain emulates at most 1.6 kN·s/m)."""


def saturated_step_gain(config: CarConfig, dt_s: float, law: ActuatorLaw) -> float:
    """How far one step under a constant force F moves the law's linear part, over F.

    κ = −K·e_F, with K the law's linear gains and e_F the car's exact response over one
    step to a unit constant force (springs and dampers included).
    """
    from quarter_car_node.integrator import discretise, linear_gains

    e = discretise(config.vehicle, config.mechanical_damping_ns_per_m, dt_s).e_force
    gains = linear_gains(law)
    return -sum(g * float(x) for g, x in zip(gains, e, strict=True))


def check_law(config: CarConfig, dt_s: float, law: ActuatorLaw) -> str | None:
    """Why the car cannot apply ``law`` once per physics step ``dt_s``, or None.

    Only a law with a force limit saturates (see :data:`MAX_SATURATED_STEP_GAIN`).
    """
    if math.isinf(law.force_limit_n):
        return None
    gain = saturated_step_gain(config, dt_s, law)
    if not gain >= MAX_SATURATED_STEP_GAIN:  # NaN is refused too
        return None
    v = config.vehicle
    return (
        f"the law (damping {law.damping_ns_per_m:g} N·s/m, gains {list(law.gains)}, force "
        f"limit {law.force_limit_n:g} N) cannot be applied once per {dt_s * 1e3:g} ms step "
        f"on m1 = {v.m1:g} kg, m2 = {v.m2:g} kg: a saturated step moves its force by "
        f"{gain:.3g} force limits, more than the {MAX_SATURATED_STEP_GAIN:g} between them, "
        "so the force decided at a step's start would be wrong for most of it; the damping "
        "needs "
        f"c·dt·(1/m1 + 1/m2) < {MAX_SATURATED_STEP_GAIN:g} (a higher physics_rate_hz, "
        "heavier masses or a weaker machine)"
    )


def from_params(values: Mapping[str, Any]) -> CarConfig:
    """The configuration of a parameter set (missing names keep their defaults).

    Raises:
        ValueError: an unknown name, a value out of range, a non-physical vehicle, or
            one that no physics rate can simulate.
    """
    p = resolve(PARAMS, values)
    try:
        v = VehicleParams(m1=p["m1"], m2=p["m2"], k1=p["k1"], k2=p["k2"], c1=p["c1"], c2=p["c2"])
        return CarConfig(v, float(p["mechanical_damping"]), int(p["state_decimation"]))
    except ValueError as exc:
        raise refusal(values, exc) from None
