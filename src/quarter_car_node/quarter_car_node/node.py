"""``quarter_car_node``: integrates the quarter car one exchange block at a time.

Block k is computed when both the road block k (``/road/profile``) and the force law
for block k (``/actuator/law``) have arrived; the result goes out on
``/suspension/state`` (every sample of the block) and the two accelerometers on
``/suspension/{body,wheel}/imu`` (the last sample of the block). The physics time step
is the road's: it is read from the road block's sample times.
"""

from __future__ import annotations

import sys
from dataclasses import asdict
from typing import Any

import numpy as np
import numpy.typing as npt
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, PointCloud2

from quarter_car_node.actuator import ActuatorLaw, ActuatorLawError
from quarter_car_node.integrator import QuarterCar
from quarter_car_node.vehicle import DEFAULT_VEHICLE, GRAVITY_MPS2, VehicleParams
from road_profile_node import graph
from road_profile_node.node_support import (
    Health,
    ParamSpec,
    declare_parameters,
    publisher,
    run_node,
    subscription,
)

NODE_NAME = "quarter_car_node"

VEHICLE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "m1", DEFAULT_VEHICLE.m1, "Sprung mass (body)", "kg", low=0.0, high=1e5, low_exclusive=True
    ),
    ParamSpec(
        "m2",
        DEFAULT_VEHICLE.m2,
        "Unsprung mass (wheel, axle)",
        "kg",
        low=0.0,
        high=1e4,
        low_exclusive=True,
    ),
    ParamSpec(
        "k1",
        DEFAULT_VEHICLE.k1,
        "Suspension stiffness",
        "N/m",
        low=0.0,
        high=1e8,
        low_exclusive=True,
    ),
    ParamSpec(
        "k2", DEFAULT_VEHICLE.k2, "Tyre stiffness", "N/m", low=0.0, high=1e9, low_exclusive=True
    ),
    ParamSpec("c2", DEFAULT_VEHICLE.c2, "Tyre damping", "N·s/m", low=0.0, high=1e6),
    ParamSpec(
        "mechanical_damping",
        DEFAULT_VEHICLE.c1,
        "Damping of the mechanical damper in parallel with the machine",
        "N·s/m",
        low=0.0,
        high=1e6,
    ),
)
"""The vehicle as node parameters: the one declaration every node that models the car uses
(the controller declares the same names, so a params file's ``/**`` section sets both)."""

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


def _vehicle(p: dict[str, Any]) -> VehicleParams:
    return VehicleParams(
        m1=p["m1"], m2=p["m2"], k1=p["k1"], k2=p["k2"], c1=p["mechanical_damping"], c2=p["c2"]
    )


class QuarterCarNode(Node):
    """Thin node over :class:`quarter_car_node.integrator.QuarterCar`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.p = declare_parameters(self, PARAMS, _vehicle, self._on_params)
        self.health = Health(self)
        self._vehicle = _vehicle(self.p)
        self._car: QuarterCar | None = None  # built when the first road block gives dt
        self._dt_ns: int | None = None
        self._roads: dict[int, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = {}
        self._laws: dict[int, ActuatorLaw] = {}
        self._next_ns = 0  # start of the next block to compute
        self._pending_vehicle: VehicleParams | None = None
        self._state_pub = publisher(self, graph.SUSPENSION_STATE)
        self._imu_pubs = {
            "body": publisher(self, graph.BODY_IMU),
            "wheel": publisher(self, graph.WHEEL_IMU),
        }
        subscription(self, graph.ROAD_PROFILE, self._on_road)
        subscription(self, graph.ACTUATOR_LAW, self._on_law)
        self.create_timer(1.0, self.health.publish)

    def _on_params(self, p: dict[str, Any]) -> None:
        # Applied from the next block on, keeping the car's state.
        self._pending_vehicle = _vehicle(p)

    def _on_road(self, msg: PointCloud2) -> None:
        try:
            block = graph.unpack_block(msg, graph.ROAD_CHANNELS)
        except graph.MessageContentError as exc:
            self.health.reject(graph.ROAD_PROFILE.name, str(exc))
            return
        if len(block.times_ns) == 0:
            self.health.reject(graph.ROAD_PROFILE.name, "empty block")
            return
        dt = int(block.times_ns[0] - block.start_ns)
        if dt <= 0 or np.any(np.diff(block.times_ns) != dt):
            self.health.reject(graph.ROAD_PROFILE.name, "samples not evenly spaced")
            return
        if self._dt_ns is None:
            self._dt_ns = dt
            self._car = QuarterCar(self._vehicle, dt * 1e-9)
            self.get_logger().info(f"physics time step {dt / 1e6:g} ms (from the road)")
        elif dt != self._dt_ns:
            self.health.reject(
                graph.ROAD_PROFILE.name, f"time step {dt} ns differs from {self._dt_ns} ns"
            )
            return
        if block.start_ns < self._next_ns:
            return  # already computed (transient-local repeat)
        self._roads[block.start_ns] = (
            block.column("elevation_m").copy(),
            block.column("speed_mps").copy(),
        )
        self.health.count("road_blocks_received")
        self._advance()

    def _on_law(self, msg: JointState) -> None:
        try:
            stamp, values = graph.unpack_record(msg, graph.LAW_CHANNELS)
            law = ActuatorLaw.from_values([values[c] for c in graph.LAW_CHANNELS])
        except (graph.MessageContentError, ActuatorLawError) as exc:
            self.health.reject(graph.ACTUATOR_LAW.name, str(exc))
            return
        if stamp < self._next_ns:
            return
        self._laws[stamp] = law
        self.health.count("laws_received")
        self._advance()

    def _advance(self) -> None:
        """Compute every block whose road and law are both here, in order."""
        while self._next_ns in self._roads and self._next_ns in self._laws:
            assert self._car is not None and self._dt_ns is not None
            if self._pending_vehicle is not None:
                car = QuarterCar(self._pending_vehicle, self._dt_ns * 1e-9)
                car.reset(self._car.state, self._car.road_y0_m)
                self._car = car
                self._vehicle = self._pending_vehicle
                self._pending_vehicle = None
            start = self._next_ns
            road, speed = self._roads.pop(start)
            law = self._laws.pop(start)
            result = self._car.step_block(road, law)
            samples = np.column_stack((result.as_array(graph.STATE_CHANNELS[:-1]), speed))
            d = self.p["state_decimation"]
            self._state_pub.publish(
                graph.pack_block(start, d * self._dt_ns, graph.STATE_CHANNELS, samples[d - 1 :: d])
            )
            end = start + len(road) * self._dt_ns
            self._publish_imus(end, samples[-1])
            self.health.count("blocks_computed")
            self.health.published(3)
            self._next_ns = end

    def _publish_imus(self, stamp_ns: int, last: npt.NDArray[np.float64]) -> None:
        index = {c: i for i, c in enumerate(graph.STATE_CHANNELS)}
        for part in ("body", "wheel"):
            msg = Imu()
            msg.header.stamp = graph.to_time_msg(stamp_ns)
            msg.header.frame_id = part
            msg.orientation_covariance[0] = -1.0  # no orientation estimate
            msg.angular_velocity_covariance[0] = -1.0
            msg.linear_acceleration.z = (
                float(last[index[f"{part}_acceleration_mps2"]]) + GRAVITY_MPS2
            )
            self._imu_pubs[part].publish(msg)

    def vehicle(self) -> dict[str, float]:
        """The vehicle in use (for tests and the runner)."""
        return asdict(self._vehicle)


def main(args: list[str] | None = None) -> int:
    """Run the quarter car node."""
    return run_node(QuarterCarNode, args)


if __name__ == "__main__":
    sys.exit(main())
