"""``quarter_car_node``: integrates the quarter car one exchange block at a time.

Block k is computed when both the road block k (``/road/profile``) and the force law
for block k (``/actuator/law``) have arrived (:class:`~quarter_car_node.stage.CarStage`);
the result goes out on ``/suspension/state`` (every ``state_decimation``-th sample of
the block) and the two accelerometers on ``/suspension/{body,wheel}/imu`` (the last
sample of the block). The physics time step is the road's: it is read from the road
block's sample times. The vehicle it runs goes out on ``/suspension/vehicle`` (latched),
at start and after every accepted change; the controller designs its laws for it.
"""

from __future__ import annotations

import sys
from dataclasses import asdict
from typing import Any

from quarter_car_node import config
from quarter_car_node.stage import CarBlock, CarStage
from quarter_car_node.vehicle import GRAVITY_MPS2
from regen_graph import graph
from regen_graph.node_support import GraphNode, run_node
from regen_graph.wire import ActuatorLaw

NODE_NAME = "quarter_car_node"

_BODY_ACC = graph.STATE_CHANNELS.index("body_acceleration_mps2")
_WHEEL_ACC = graph.STATE_CHANNELS.index("wheel_acceleration_mps2")


class QuarterCarNode(GraphNode[config.CarConfig, CarStage]):
    """Thin node over :class:`~quarter_car_node.stage.CarStage`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, config.PARAMS, config.from_params, CarStage, **kwargs)
        self._state_pub = self.output(graph.SUSPENSION_STATE)
        self._body_pub = self.output(graph.BODY_IMU)
        self._wheel_pub = self.output(graph.WHEEL_IMU)
        self._vehicle_pub = self.output(graph.VEHICLE)
        self.subscribe(graph.ROAD_PROFILE, self._on_road)
        self.subscribe(graph.ACTUATOR_LAW, self._on_law)
        self._publish_vehicle()

    def on_config(self, config: config.CarConfig) -> None:
        """Take a configuration accepted at run time."""
        super().on_config(config)  # from the next block on, keeping the car's state
        self._publish_vehicle()

    def _publish_vehicle(self) -> None:
        stamp = self.stage.next_block * (self.stage.timing.block_ns if self.stage.timing else 0)
        self._vehicle_pub.publish(
            graph.pack_parameters(
                stamp, self.get_fully_qualified_name(), self.config.vehicle_params()
            )
        )
        self.health.published()

    def _on_road(self, raw: bytes) -> None:
        block = graph.decode_block(raw, graph.ROAD_CHANNELS)
        self.health.count("road_blocks_received")
        if self.stage.timing is None:
            self.get_logger().info(
                f"physics time step {block.sample_ns / 1e6:g} ms (from the road)"
            )
        self._publish(self.stage.put_road(block))

    def _on_law(self, raw: bytes) -> None:
        stamp, values = graph.decode_record(raw, graph.LAW_CHANNELS)
        self.health.count("laws_received")
        self._publish(self.stage.put_law(stamp, ActuatorLaw.from_values(values)))

    def _publish(self, blocks: list[CarBlock]) -> None:
        d = self.config.state_decimation
        for b in blocks:
            self._state_pub.publish(
                graph.encode_block(
                    b.start_ns, d * b.dt_ns, graph.STATE_CHANNELS, b.samples[d - 1 :: d]
                )
            )
            last = b.samples[-1]
            # The IMUs measure specific force: gravity included.
            self._body_pub.publish(
                graph.encode_imu(b.end_ns, "body", float(last[_BODY_ACC]) + GRAVITY_MPS2)
            )
            self._wheel_pub.publish(
                graph.encode_imu(b.end_ns, "wheel", float(last[_WHEEL_ACC]) + GRAVITY_MPS2)
            )
            self.progress_ns = b.end_ns
            self.health.count("blocks_computed")
            self.health.published(3)

    def vehicle(self) -> dict[str, float]:
        """The vehicle in use (for tests and the runner)."""
        return asdict(self.stage.config.vehicle)


def main(args: list[str] | None = None) -> int:
    """Run the quarter car node."""
    return run_node(QuarterCarNode, args)


if __name__ == "__main__":
    sys.exit(main())
