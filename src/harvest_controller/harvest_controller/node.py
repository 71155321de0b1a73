"""``harvest_controller``: roughness, battery state of charge and preference decide the mode.

Per exchange block k the node takes the car's state block k (the two accelerometers and
the speed at every physics sample) and the battery state reported at its start, and
publishes the command for block k+1 on ``/harvest/command``, the roughness estimate on
``/harvest/roughness`` and, when it changes, the mode on ``/harvest/mode``. At start it
publishes the command for block 0. ``preference`` may change at run time.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import BatteryState, PointCloud2
from std_msgs.msg import String

from boost_converter_node.node import PARAMS as CHAIN_PARAMS
from boost_converter_node.params import FLAT_PARAMETERS, PowerChainParams
from harvest_controller.controller import (
    ControllerError,
    ControllerParams,
    HarvestController,
    Strategy,
)
from harvest_controller.decision import DecisionParams, Preference
from harvest_controller.roughness import RoughnessParams
from quarter_car_node.node import VEHICLE_PARAMS
from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParams
from road_profile_node import graph
from road_profile_node.graph import Mode
from road_profile_node.node_support import (
    Health,
    ParamSpec,
    declare_parameters,
    publisher,
    run_node,
    subscription,
)

NODE_NAME = "harvest_controller"

_D = DecisionParams()
_R = RoughnessParams()
_C = ControllerParams()

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "strategy",
        "adaptive",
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
        0.0,
        "Damping the machine emulates in regenerative mode; 0 chooses it by preference",
        "N·s/m",
        low=0.0,
        high=1e5,
    ),
    ParamSpec(
        "soc_ceiling",
        _D.soc_ceiling,
        "SOC at or above which charging stops",
        "",
        low=0.0,
        high=1.0,
    ),
    ParamSpec(
        "soc_floor",
        _D.soc_floor,
        "SOC at or below which no active power is drawn",
        "",
        low=0.0,
        high=1.0,
    ),
    ParamSpec(
        "soc_hysteresis",
        _D.soc_hysteresis,
        "SOC margin to re-enter the normal band",
        "",
        low=0.0,
        high=0.5,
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
    # The vehicle: the car node's declarations (c1 on top: the design damping, which the
    # controller's regenerative laws are bounded around).
    *VEHICLE_PARAMS,
    ParamSpec("c1", DEFAULT_VEHICLE.c1, "Design suspension damping", "N·s/m", low=0.0, high=1e6),
    # The power chain the laws respect (force limit, the damping it can emulate, the
    # battery's current limit): the converter's own parameters under the same names, so
    # one params-file entry in the /** section sets both nodes.
    *CHAIN_PARAMS,
)


def _controller_params(p: dict[str, Any], dt_s: float, speed_mps: float) -> ControllerParams:
    chain = PowerChainParams.from_flat({spec.name: p[spec.name] for spec in FLAT_PARAMETERS})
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
        vehicle=VehicleParams(
            m1=p["m1"], m2=p["m2"], k1=p["k1"], k2=p["k2"], c1=p["c1"], c2=p["c2"]
        ),
        mechanical_damping_ns_per_m=p["mechanical_damping"],
        dt_s=dt_s,
        speed_mps=speed_mps,
        chain=chain,
        active_law=p["active_law"],
        skyhook_damping_ns_per_m=p["skyhook_damping"],
        regen_damping_ns_per_m=p["regen_damping"] or None,
    )


def _check(p: dict[str, Any]) -> ControllerParams:
    return _controller_params(p, _C.dt_s, _C.speed_mps)


class HarvestControllerNode(Node):
    """Thin node over :class:`harvest_controller.controller.HarvestController`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.p = declare_parameters(self, PARAMS, _check, self._on_params)
        self.health = Health(self)
        self._dt_s = _C.dt_s  # replaced by the state blocks' time step when it differs
        self.controller = HarvestController(_controller_params(self.p, self._dt_s, _C.speed_mps))
        self._pending: dict[str, Any] | None = None
        self._states: dict[int, graph.Block] = {}
        self._socs: dict[int, float] = {}
        self._next_ns = 0
        self._mode: Mode | None = None
        self._cmd_pub = publisher(self, graph.HARVEST_COMMAND)
        self._mode_pub = publisher(self, graph.HARVEST_MODE)
        self._rough_pub = publisher(self, graph.ROUGHNESS)
        subscription(self, graph.SUSPENSION_STATE, self._on_state)
        subscription(self, graph.BATTERY_STATE, self._on_battery)
        self.create_timer(1.0, self.health.publish)
        self._publish_command(0, self.controller.initial_command())

    def _on_params(self, p: dict[str, Any]) -> None:
        only_preference = all(p[k] == self.p[k] for k in self.p if k != "preference")
        if only_preference:
            self.controller.set_preference(p["preference"])
        else:
            # Rebuilt between blocks (the estimator restarts its window); the set was
            # already checked by building it (declare_parameters' cross-check).
            self._pending = dict(p)

    def _on_battery(self, msg: BatteryState) -> None:
        stamp = graph.from_time_msg(msg.header.stamp)
        if not math.isfinite(msg.percentage):
            self.health.reject(graph.BATTERY_STATE.name, "non-finite state of charge")
            return
        if stamp < self._next_ns:
            return
        self._socs[stamp] = float(min(max(msg.percentage, 0.0), 1.0))
        self._advance()

    def _on_state(self, msg: PointCloud2) -> None:
        try:
            block = graph.unpack_block(msg, graph.STATE_CHANNELS)
        except graph.MessageContentError as exc:
            self.health.reject(graph.SUSPENSION_STATE.name, str(exc))
            return
        if block.start_ns < self._next_ns or len(block.times_ns) == 0:
            return
        self._states[block.start_ns] = block
        self._advance()

    def _advance(self) -> None:
        """Decide for every state block whose battery report is here, in order."""
        while self._next_ns in self._states and self._next_ns in self._socs:
            block = self._states.pop(self._next_ns)
            soc = self._socs.pop(self._next_ns)
            dt_s = float(block.times_ns[0] - block.start_ns) * 1e-9
            speed = block.column("speed_mps")
            if self._pending is not None or abs(dt_s - self._dt_s) > 1e-12:
                self._dt_s = dt_s
                self.controller = HarvestController(
                    _controller_params(self._pending or self.p, dt_s, float(speed[0]))
                )
                self._pending = None
            try:
                command = self.controller.update(
                    block.times_ns * 1e-9,
                    block.column("body_acceleration_mps2"),
                    block.column("wheel_acceleration_mps2"),
                    speed,
                    soc,
                )
            except ControllerError as exc:
                self.health.reject(graph.SUSPENSION_STATE.name, str(exc))
                return
            end_ns = int(block.times_ns[-1])
            self._publish_command(end_ns, command)
            est = self.controller.roughness
            self._rough_pub.publish(
                graph.pack_record(
                    end_ns,
                    graph.ROUGHNESS_CHANNELS,
                    [est.phi0_m3_per_rad, float(est.class_index), float(est.valid)],
                )
            )
            self.health.count("blocks_decided")
            self.health.published()
            self._next_ns = end_ns

    def _publish_command(self, stamp_ns: int, command: Any) -> None:
        self._cmd_pub.publish(
            graph.pack_record(stamp_ns, graph.COMMAND_CHANNELS, command.as_values())
        )
        self.health.published()
        mode = Mode(int(command.mode))
        if mode != self._mode:
            self._mode = mode
            self._mode_pub.publish(String(data=mode.label))
            self.health.count("mode_changes")
            self.health.published()


def main(args: list[str] | None = None) -> int:
    """Run the controller node."""
    return run_node(HarvestControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
