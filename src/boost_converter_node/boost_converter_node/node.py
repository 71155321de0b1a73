"""``boost_converter_node``: the electric damper, rectifier, boost converter and battery.

Per exchange block k the node takes the car's state block k (damper velocity and the
force the car applied at every physics sample) and the controller's command for block
k+1, runs the averaged power chain over block k (battery update), and publishes the
converter record and the battery state for block k and the force law for block k+1
(the physical loop back to the car). At start it publishes the battery's initial state
and, once the first command is in, the law for block 0.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import BatteryState, JointState, PointCloud2

from boost_converter_node.chain import Command, PowerChain
from boost_converter_node.errors import PowerChainError
from boost_converter_node.params import FLAT_PARAMETERS, PowerChainParams
from road_profile_node import graph
from road_profile_node.node_support import (
    Health,
    ParamSpec,
    declare_parameters,
    publisher,
    run_node,
    subscription,
)

NODE_NAME = "boost_converter_node"

_DEFAULTS = PowerChainParams().as_flat()


def _spec(s: Any) -> ParamSpec:
    default = _DEFAULTS[s.name]
    if isinstance(default, bool):
        return ParamSpec(s.name, default, s.description)
    if isinstance(default, str):
        return ParamSpec(s.name, default, s.description, read_only=True)
    return ParamSpec(
        s.name,
        float(default),
        s.description,
        s.unit,
        low=s.minimum,
        high=s.maximum,
        # Which sizes must be strictly positive is the core's to say (the cross-check).
    )


PARAMS: tuple[ParamSpec, ...] = tuple(_spec(s) for s in FLAT_PARAMETERS)


def _chain_params(p: dict[str, Any]) -> PowerChainParams:
    return PowerChainParams.from_flat({s.name: p[s.name] for s in FLAT_PARAMETERS})


class BoostConverterNode(Node):
    """Thin node over :class:`boost_converter_node.chain.PowerChain`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.p = declare_parameters(self, PARAMS, _chain_params, self._on_params)
        self.health = Health(self)
        self.chain = PowerChain(_chain_params(self.p))
        self._pending_params: PowerChainParams | None = None
        self._states: dict[int, graph.Block] = {}
        self._commands: dict[int, Command] = {}
        self._next_ns = 0  # start of the next state block to process
        self._law_sent = False
        self._law_pub = publisher(self, graph.ACTUATOR_LAW)
        self._conv_pub = publisher(self, graph.CONVERTER_STATE)
        self._bat_pub = publisher(self, graph.BATTERY_STATE)
        subscription(self, graph.SUSPENSION_STATE, self._on_state)
        subscription(self, graph.HARVEST_COMMAND, self._on_command)
        self.create_timer(1.0, self.health.publish)
        self._publish_battery(0)

    def _on_params(self, p: dict[str, Any]) -> None:
        # Validated here (so a bad set is refused with the core's reason) and applied
        # between blocks, keeping the battery's state of charge.
        self._pending_params = _chain_params(p)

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

    def _on_command(self, msg: JointState) -> None:
        try:
            stamp, values = graph.unpack_record(msg, graph.COMMAND_CHANNELS)
            command = Command.from_values([values[c] for c in graph.COMMAND_CHANNELS])
        except (graph.MessageContentError, PowerChainError, ValueError) as exc:
            self.health.reject(graph.HARVEST_COMMAND.name, str(exc))
            return
        if stamp < self._next_ns:
            return
        self._commands[stamp] = command
        if stamp == 0 and not self._law_sent:
            self._publish_law(0, self.chain.law_for(command))
            self._law_sent = True
        self._advance()

    def _advance(self) -> None:
        """Process every state block whose next command is here, in order."""
        while self._next_ns in self._states:
            block = self._states[self._next_ns]
            end_ns = int(block.times_ns[-1])
            if end_ns not in self._commands or not self._law_sent:
                return
            del self._states[self._next_ns]
            self._commands.pop(self._next_ns, None)
            dt_s = float(block.times_ns[0] - block.start_ns) * 1e-9
            try:
                energy = self.chain.process_block(
                    block.column("damper_velocity_mps"), block.column("actuator_force_n"), dt_s
                )
            except PowerChainError as exc:
                self.health.reject(graph.SUSPENSION_STATE.name, str(exc))
                return
            if self._pending_params is not None:
                self.chain.reconfigure(self._pending_params)
                self._pending_params = None
            self._conv_pub.publish(
                graph.pack_record(block.start_ns, graph.CONVERTER_CHANNELS, energy.as_values())
            )
            self._publish_battery(end_ns)
            self._publish_law(end_ns, self.chain.law_for(self._commands[end_ns]))
            self.health.count("blocks_processed")
            self.health.published(2)
            self._next_ns = end_ns

    def _publish_law(self, stamp_ns: int, law: Any) -> None:
        self._law_pub.publish(graph.pack_record(stamp_ns, graph.LAW_CHANNELS, law.as_values()))
        self.health.published()

    def _publish_battery(self, stamp_ns: int) -> None:
        c = self.chain
        msg = BatteryState()
        msg.header.stamp = graph.to_time_msg(stamp_ns)
        msg.voltage = float(c.battery_voltage_v)
        msg.current = float(c.battery_current_a)
        msg.charge = float(c.battery_charge_ah)
        msg.capacity = float(c.battery_capacity_ah)
        msg.design_capacity = float(c.battery_capacity_ah)
        msg.percentage = float(c.battery_percentage)
        msg.temperature = float("nan")  # not modelled (BatteryState's "unmeasured")
        msg.power_supply_status = (
            BatteryState.POWER_SUPPLY_STATUS_CHARGING
            if c.battery_current_a > 0.0
            else BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
            if c.battery_current_a < 0.0
            else BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
        )
        msg.power_supply_technology = {
            "lead_acid": BatteryState.POWER_SUPPLY_TECHNOLOGY_UNKNOWN,
            "nimh": BatteryState.POWER_SUPPLY_TECHNOLOGY_NIMH,
            "li_ion": BatteryState.POWER_SUPPLY_TECHNOLOGY_LION,
        }.get(str(self.p["battery_chemistry"]), BatteryState.POWER_SUPPLY_TECHNOLOGY_UNKNOWN)
        msg.present = True
        msg.cell_voltage = []
        msg.cell_temperature = []
        self._bat_pub.publish(msg)
        self.health.published()

    @property
    def soc(self) -> float:
        """Battery state of charge (0-1)."""
        return float(np.clip(self.chain.battery_percentage, 0.0, 1.0))


def main(args: list[str] | None = None) -> int:
    """Run the converter node."""
    return run_node(BoostConverterNode, args)


if __name__ == "__main__":
    sys.exit(main())
