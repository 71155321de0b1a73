"""``harvest_controller``: roughness, battery state of charge and preference decide the mode.

Per exchange block k the node takes the car's state block k (the two accelerometers and
the speed at every physics sample) and the battery state reported at its start, and
publishes the command for block k+1 on ``/harvest/command``, the roughness estimate on
``/harvest/roughness`` and, when it changes, the mode on ``/harvest/mode``
(:class:`~harvest_controller.stage.ControllerStage`). It designs its laws for the car's
vehicle (``/suspension/vehicle``) and the converter's chain (``/converter/chain``) and
publishes the command for block 0 once it has both. ``preference`` may change at run
time.
"""

from __future__ import annotations

import sys
from typing import Any

from rcl_interfaces.msg import ParameterEvent
from std_msgs.msg import String

from boost_converter_node import config as chain_config
from harvest_controller import config
from harvest_controller.controller import ControllerParams
from harvest_controller.stage import ControllerStage, Decision
from quarter_car_node import config as car_config
from regen_graph import graph
from regen_graph.contract import Mode
from regen_graph.lockstep import BlockRefused
from regen_graph.node_support import GraphNode, run_node

NODE_NAME = "harvest_controller"


class HarvestControllerNode(GraphNode[ControllerParams, ControllerStage]):
    """Thin node over :class:`~harvest_controller.stage.ControllerStage`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, config.PARAMS, config.from_params, ControllerStage, **kwargs)
        self._mode: Mode | None = None
        self._cmd_pub = self.output(graph.HARVEST_COMMAND)
        self._mode_pub = self.output(graph.HARVEST_MODE)
        self._rough_pub = self.output(graph.ROUGHNESS)
        self.subscribe(graph.SUSPENSION_STATE, self._on_state)
        self.subscribe(graph.BATTERY_STATE, self._on_battery)
        self.subscribe(graph.VEHICLE, self._on_vehicle, raw=False)
        self.subscribe(graph.CHAIN, self._on_chain, raw=False)
        self.get_logger().info(
            f"waiting for the vehicle on {graph.VEHICLE.name} and the power chain on "
            f"{graph.CHAIN.name}"
        )

    @property
    def controller(self) -> Any:
        """The controller core (None until the vehicle and the chain are known)."""
        return self.stage.controller

    def _on_vehicle(self, msg: ParameterEvent) -> None:
        self._configure(
            graph.VEHICLE, msg, lambda v: self.stage.set_car(car_config.from_params(v))
        )

    def _on_chain(self, msg: ParameterEvent) -> None:
        self._configure(
            graph.CHAIN, msg, lambda v: self.stage.set_chain(chain_config.from_params(v))
        )

    def _configure(self, topic: graph.Topic, msg: ParameterEvent, take: Any) -> None:
        """Design for a vehicle or a chain; one it cannot design for is refused, with why.

        The stage keeps its last good design and the node keeps running; the refusal is
        an ERROR status (the run cannot go on with a controller designed for another car).
        """
        try:
            take(graph.unpack_parameters(msg))
            self.get_logger().info(f"designing for {topic.name} of {msg.node}")
            start = self.stage.start()
        except ValueError as exc:  # the cores' errors, and the stage's DesignError
            stamp = graph.from_time_msg(msg.stamp)
            self.health.refuse(BlockRefused(topic.name, stamp, None, f"from {msg.node}: {exc}"))
            return
        if start is not None:
            self._publish([start])

    def _on_state(self, raw: bytes) -> None:
        self._publish(self.stage.put_state(graph.decode_block(raw, graph.STATE_CHANNELS)))

    def _on_battery(self, raw: bytes) -> None:
        stamp, soc = graph.decode_battery(raw)
        self._publish(self.stage.put_soc(stamp, soc))

    def _publish(self, decisions: list[Decision]) -> None:
        for d in decisions:
            self._cmd_pub.publish(
                graph.encode_record(d.stamp_ns, graph.COMMAND_CHANNELS, d.command.as_values())
            )
            self.health.published()
            if d.estimate is not None:
                est = d.estimate
                self._rough_pub.publish(
                    graph.encode_record(
                        d.stamp_ns,
                        graph.ROUGHNESS_CHANNELS,
                        [est.phi0_m3_per_rad, float(est.class_index), float(est.valid)],
                    )
                )
                self.health.count("blocks_decided")
                self.health.published()
                self.progress_ns = d.stamp_ns
            if d.command.mode != self._mode:
                self._mode = d.command.mode
                self._mode_pub.publish(String(data=self._mode.label))
                self.health.count("mode_changes")
                self.health.published()


def main(args: list[str] | None = None) -> int:
    """Run the controller node."""
    return run_node(HarvestControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
