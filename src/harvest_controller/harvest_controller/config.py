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
import math
from collections.abc import Mapping
from typing import Any

from boost_converter_node.emulation import largest_damping_ns_per_m
from boost_converter_node.params import PowerChainParams
from harvest_controller.controller import ControllerParams, Strategy
from harvest_controller.decision import DecisionParams, Preference
from harvest_controller.roughness import RoughnessParams
from quarter_car_node.config import CarConfig, check_law
from regen_graph.lockstep import Timing
from regen_graph.parameters import ParameterError, ParamSpec, refusal, resolve
from regen_graph.wire import ActuatorLaw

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
    try:
        return _controller_params(p)
    except ValueError as exc:
        raise refusal(values, exc) from None


def _controller_params(p: Mapping[str, Any]) -> ControllerParams:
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


class PlantError(ParameterError):
    """A car, a power chain and a timing that do not make a plant the graph can simulate."""


def check_plant(
    car: CarConfig,
    chain: PowerChainParams,
    roughness: RoughnessParams | None = None,
    timing: Timing | None = None,
) -> None:
    """Refuse a car and a chain that cannot be simulated together (at the run's timing).

    The rules that need both (each node checks its own values alone):

    * The averaged chain treats the machine current as quasi-static: it leaves out the
      coil's inductance. The current follows the EMF with the time constant
      L_coil/R, R = K²/c the loop's resistance at damping c, so the force is right only
      below the corner R/(2π·L_coil); at the most damping the chain gives (the smallest
      R) that corner must lie above the car's wheel hop, the fastest motion the machine
      damps (the default chain: 159 Hz against 11.3 Hz). Below it the model's force at the
      wheel hop is more than 30 % off (1/√2 at the corner) and nothing says so.
    * With the timing: the car applies the chain's strongest law once per physics step
      (:func:`quarter_car_node.config.check_law`), the converter averages whole PWM periods
      over each state sample (:meth:`PowerChainParams.check_time_step`) and the
      controller's roughness band stays below the state samples' Nyquist frequency
      (:meth:`RoughnessParams.check_sample_interval`); the state samples are
      ``state_decimation`` physics steps apart.

    Raises:
        PlantError: the rule that fails, naming the parameters.
    """
    k = chain.machine.machine_constant_n_per_a
    c_max = largest_damping_ns_per_m(chain)
    wheel_hz = car.vehicle.natural_frequencies_hz[1]
    if c_max > 0.0:
        corner_hz = k * k / c_max / (2.0 * math.pi * chain.machine.coil_inductance_h)
        if not corner_hz > wheel_hz:
            raise PlantError(
                f"coil_inductance_h = {chain.machine.coil_inductance_h:g} H puts the machine's "
                f"electrical corner at {corner_hz:.4g} Hz (at its most damping, "
                f"{c_max:.4g} N·s/m), not above the wheel hop at {wheel_hz:.4g} Hz: the "
                "averaged chain leaves the coil's inductance out and would give the wrong "
                f"force there; allowed coil_inductance_h < "
                f"{k * k / c_max / (2.0 * math.pi * wheel_hz):.3g} H"
            )
    if timing is None:
        return
    law = ActuatorLaw(damping_ns_per_m=c_max, force_limit_n=chain.machine.force_limit_n)
    reason = check_law(car, timing.dt_s, law)
    if reason is not None:
        raise PlantError(f"the chain's most damping law: {reason}")
    state_dt = timing.dt_s * car.state_decimation
    where = (
        f"state samples every {state_dt * 1e3:g} ms (physics_rate_hz = "
        f"{1.0 / timing.dt_s:g}, state_decimation = {car.state_decimation})"
    )
    try:
        chain.check_time_step(state_dt)
        (roughness or RoughnessParams()).check_sample_interval(state_dt)
    except ValueError as exc:
        raise PlantError(f"{where}: {exc}") from None
