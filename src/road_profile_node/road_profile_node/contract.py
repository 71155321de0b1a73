"""The graph's pure facts: operating modes, channel layouts, node names (no rclpy).

The pure cores import these from here; :mod:`road_profile_node.graph` adds the ROS side
(topics, message types, QoS, codecs) and re-exports them.
"""

from __future__ import annotations

import enum

# --------------------------------------------------------------------------- modes


class Mode(enum.IntEnum):
    """Operating mode of the regenerative active suspension (SPEC 4)."""

    PASSIVE = 0
    """Machine open: only the mechanical damper acts."""
    REGENERATIVE = 1
    """Power flows from the suspension to the battery."""
    ACTIVE = 2
    """The machine draws power from the battery to make a commanded force."""

    @property
    def label(self) -> str:
        """Lower-case name used on ``/harvest/mode`` and in parameters."""
        return self.name.lower()

    @classmethod
    def from_label(cls, label: str) -> Mode:
        """Parse a mode name (``passive``, ``regenerative``/``regen``, ``active``)."""
        key = label.strip().lower()
        if key == "regen":
            key = "regenerative"
        for mode in cls:
            if mode.label == key:
                return mode
        raise ValueError(
            f"unknown mode {label!r}: allowed are passive, regenerative (regen), active"
        )


# --------------------------------------------------------------------------- channels

ROAD_CHANNELS: tuple[str, ...] = (
    "elevation_m",  # y0, road elevation under the wheel
    "elevation_rate_mps",  # dy0/dt = v * slope
    "slope",  # dy0/ds (m/m)
    "distance_m",  # s, distance travelled
    "speed_mps",  # v, vehicle speed
)

STATE_CHANNELS: tuple[str, ...] = (
    "body_position_m",  # y1
    "wheel_position_m",  # y2
    "body_velocity_mps",  # dy1/dt
    "wheel_velocity_mps",  # dy2/dt
    "body_acceleration_mps2",  # d2y1/dt2 (dynamic, gravity not included)
    "wheel_acceleration_mps2",  # d2y2/dt2
    "road_elevation_m",  # y0
    "suspension_travel_m",  # y1 - y2
    "tyre_deflection_m",  # y2 - y0
    "damper_velocity_mps",  # v_d = dy2/dt - dy1/dt (compression positive)
    "mechanical_damper_force_n",  # c_mech * v_d, on the body
    "actuator_force_n",  # F_act, on the body (+), on the wheel (-)
    "dynamic_tyre_load_n",  # k2 (y2 - y0) + c2 (dy2/dt - dy0/dt)
    "damper_power_w",  # (mechanical force + actuator force) * v_d, absorbed from the motion
    "actuator_power_w",  # F_act * v_d: > 0 the machine absorbs (harvests), < 0 it drives
    "speed_mps",  # vehicle speed (copied from the road block), for the controller
)

LAW_CHANNELS: tuple[str, ...] = (
    "gain_body_position_n_per_m",
    "gain_wheel_position_n_per_m",
    "gain_body_velocity_ns_per_m",
    "gain_wheel_velocity_ns_per_m",
    "damping_ns_per_m",
    "dead_band_mps",
    "force_limit_n",
)
"""The actuator force law for one exchange period, applied by the car at the physics rate:

    F_act = clip(g · [y1, y2, ẏ1, ẏ2] + c_e · dz(v_d, v_db), ±F_max)
    dz(v, v_db) = sign(v) · max(|v| − v_db, 0)

The gains g carry the active control law (skyhook, LQR); c_e and the dead band v_db
carry what the electric machine and converter do as a damper (the rectifier's diode
drops, and without the boost converter the battery's dead zone). Every value on the wire
is finite: ``force_limit_n`` = 0 means no limit."""

COMMAND_CHANNELS: tuple[str, ...] = (
    "mode",  # Mode code
    "target_damping_ns_per_m",  # regenerative mode: the damping to emulate
    "gain_body_position_n_per_m",  # active mode: state feedback gains
    "gain_wheel_position_n_per_m",
    "gain_body_velocity_ns_per_m",
    "gain_wheel_velocity_ns_per_m",
    "force_limit_n",  # the controller's own force limit (the converter may lower it)
)

CONVERTER_CHANNELS: tuple[str, ...] = (
    "mode",
    "duty_cycle",
    "emulated_damping_ns_per_m",
    "machine_current_a",  # block mean of |i|
    "rectified_voltage_v",  # block mean
    "mechanical_power_w",  # F_act * v_d, block mean
    "coil_loss_w",
    "rectifier_loss_w",
    "switch_loss_w",
    "converter_loss_w",
    "battery_internal_loss_w",
    "harvested_power_w",  # into the battery's EMF (stored), block mean; < 0 when driving
    "battery_current_a",  # block mean, > 0 charging
)

ROUGHNESS_CHANNELS: tuple[str, ...] = (
    "phi0_m3_per_rad",
    "class_index",  # 0 = A ... 7 = H
    "valid",  # 1 once the window is full
)


NODE_NAMES: tuple[str, ...] = (
    "road_profile_node",
    "quarter_car_node",
    "harvest_controller",
    "boost_converter_node",
)
