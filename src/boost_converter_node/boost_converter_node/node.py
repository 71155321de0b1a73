"""``boost_converter_node``: the electric damper, rectifier, boost converter and battery.

Per exchange block k the node takes the car's state block k (damper velocity and the
force the car applied at every physics sample) and the controller's command for block
k+1, runs the averaged power chain over block k (battery update), and publishes the
converter record and the battery state for block k and the force law for block k+1
(the physical loop back to the car, and the road's ack of block k)
(:class:`~boost_converter_node.stage.ConverterStage`). At start it publishes the
battery's initial state, the chain it runs on ``/converter/chain`` (latched; again after
every accepted change) and, once the first command is in, the law for block 0.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from boost_converter_node import config
from boost_converter_node.params import PowerChainParams
from boost_converter_node.stage import ConverterStage, ConverterStep
from regen_graph import graph
from regen_graph.node_support import GraphNode, run_node
from regen_graph.wire import Command

NODE_NAME = "boost_converter_node"


class BoostConverterNode(GraphNode[PowerChainParams, ConverterStage]):
    """Thin node over :class:`~boost_converter_node.stage.ConverterStage`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, config.PARAMS, config.from_params, ConverterStage, **kwargs)
        self._law_pub = self.output(graph.ACTUATOR_LAW)
        self._conv_pub = self.output(graph.CONVERTER_STATE)
        self._bat_pub = self.output(graph.BATTERY_STATE)
        self._chain_pub = self.output(graph.CHAIN)
        self.subscribe(graph.SUSPENSION_STATE, self._on_state)
        self.subscribe(graph.HARVEST_COMMAND, self._on_command)
        self._publish_chain(0)
        self._bat_pub.publish(graph.encode_battery(0, self.stage.battery()))
        self.health.published()

    @property
    def chain(self) -> Any:
        """The power chain core."""
        return self.stage.chain

    def on_config(self, config: PowerChainParams) -> None:
        """Take a configuration accepted at run time."""
        super().on_config(config)  # between blocks, keeping the battery's state of charge
        self._publish_chain(self.progress_ns)

    def _publish_chain(self, stamp_ns: int) -> None:
        self._chain_pub.publish(
            graph.pack_parameters(stamp_ns, self.get_fully_qualified_name(), self.config.as_flat())
        )
        self.health.published()

    def _on_state(self, raw: bytes) -> None:
        self._publish(self.stage.put_state(graph.decode_block(raw, graph.STATE_CHANNELS)))

    def _on_command(self, raw: bytes) -> None:
        stamp, values = graph.decode_record(raw, graph.COMMAND_CHANNELS)
        self._publish(self.stage.put_command(stamp, Command.from_values(values)))

    def _publish(self, steps: list[ConverterStep]) -> None:
        for s in steps:
            if s.energy is not None:
                self._conv_pub.publish(
                    graph.encode_record(
                        s.energy_stamp_ns, graph.CONVERTER_CHANNELS, s.energy.as_values()
                    )
                )
                self._bat_pub.publish(graph.encode_battery(s.stamp_ns, s.battery))
                self.health.count("blocks_processed")
                self.health.published(2)
                self.progress_ns = s.stamp_ns
            self._law_pub.publish(
                graph.encode_record(s.stamp_ns, graph.LAW_CHANNELS, s.law.as_values())
            )
            self.health.published()

    @property
    def soc(self) -> float:
        """Battery state of charge (0-1)."""
        return float(np.clip(self.stage.chain.battery_percentage, 0.0, 1.0))


def main(args: list[str] | None = None) -> int:
    """Run the converter node."""
    return run_node(BoostConverterNode, args)


if __name__ == "__main__":
    sys.exit(main())
