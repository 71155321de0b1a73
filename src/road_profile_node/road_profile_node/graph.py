"""The graph contract: every topic name, message type, channel layout and QoS, defined once.

Every package of the simulator depends on ``road_profile_node`` (the root of the
dependency chain), so the contract lives here and is imported everywhere else.

Conventions
-----------
*Signal blocks.* Time series that cross the physical loop travel as several samples per
message, so that the message budget per simulated second stays small (rclpy receives
about 5k messages/s on the SingleThreadedExecutor). A block is a standard
``sensor_msgs/PointCloud2``: one "point" per sample, one FLOAT64 field per channel. It is
the standard stamped type for a table of N samples × C named values, and it packs and
unpacks as one buffer (about 10× cheaper in rclpy than a JointTrajectory of N points):

* ``header.stamp`` is the sim time t_k at the *start* of the block;
* the first field is ``time_offset_ns``: sample i is taken at t_k + time_offset_ns[i]
  (samples at t_k + dt, ..., t_k + N·dt: a block covers the half-open (t_k, t_k + N·dt]);
* the other fields are the channels, named with their SI unit as suffix
  (e.g. ``elevation_m``); ``height`` = 1, ``width`` = N, little-endian, dense.

*Records.* Stamped named values that are not a multi-sample series (commands, laws,
converter state) are ``sensor_msgs/JointState`` with ``name`` the channel names and
``position`` the values, stamped at the sim time they apply from.

*Mode codes.* The operating mode travels as a float code in the command record
(:class:`Mode`) and as its name on ``/harvest/mode`` (``std_msgs/String``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState, PointCloud2, PointField
from std_msgs.msg import String

# The pure facts live in contract.py (importable without rclpy); re-exported here.
from road_profile_node.contract import COMMAND_CHANNELS as COMMAND_CHANNELS
from road_profile_node.contract import CONVERTER_CHANNELS as CONVERTER_CHANNELS
from road_profile_node.contract import LAW_CHANNELS as LAW_CHANNELS
from road_profile_node.contract import NODE_NAMES as NODE_NAMES
from road_profile_node.contract import ROAD_CHANNELS as ROAD_CHANNELS
from road_profile_node.contract import ROUGHNESS_CHANNELS as ROUGHNESS_CHANNELS
from road_profile_node.contract import STATE_CHANNELS as STATE_CHANNELS
from road_profile_node.contract import Mode as Mode

# --------------------------------------------------------------------------- QoS

LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Closed-loop and recorded data: reliable, deep enough that nothing is lost in lockstep
(at most a few blocks are in flight), transient-local so that a node or recorder that
matches a moment late still receives the first blocks."""

CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""``/clock``: reliable so that sim-time timers see every step."""

VIEW_QOS = qos_profile_sensor_data
"""Only for what only feeds a viewer."""

# --------------------------------------------------------------------------- topics


EVERY_NODE = "every node"
"""``Topic.publisher`` of a topic that each graph node publishes (``/diagnostics``)."""


@dataclass(frozen=True)
class Topic:
    """One topic of the graph: name, message type, QoS and who publishes it."""

    name: str
    msg_type: Any
    qos: QoSProfile
    publisher: str
    description: str
    channels: tuple[str, ...] = ()


CLOCK = Topic("/clock", Clock, CLOCK_QOS, "road_profile_node", "Sim time; one owner.")
ROAD_PROFILE = Topic(
    "/road/profile",
    PointCloud2,
    LOOP_QOS,
    "road_profile_node",
    "Road under the wheel, one block per exchange period at the physics rate.",
    ROAD_CHANNELS,
)
SUSPENSION_STATE = Topic(
    "/suspension/state",
    PointCloud2,
    LOOP_QOS,
    "quarter_car_node",
    "Body and wheel motion, accelerometers, travel, damper velocity, forces and power, one "
    "block per exchange period at the signal rate.",
    STATE_CHANNELS,
)
BODY_IMU = Topic(
    "/suspension/body/imu",
    Imu,
    LOOP_QOS,
    "quarter_car_node",
    "Body accelerometer (last sample of each block; specific force, gravity included).",
)
WHEEL_IMU = Topic(
    "/suspension/wheel/imu",
    Imu,
    LOOP_QOS,
    "quarter_car_node",
    "Wheel accelerometer (last sample of each block; specific force, gravity included).",
)
ACTUATOR_LAW = Topic(
    "/actuator/law",
    JointState,
    LOOP_QOS,
    "boost_converter_node",
    "Force law of the machine for the next exchange period (the physical loop).",
    LAW_CHANNELS,
)
CONVERTER_STATE = Topic(
    "/converter/state",
    JointState,
    LOOP_QOS,
    "boost_converter_node",
    "Duty cycle, emulated damping, voltages, power flow and losses over the last block.",
    CONVERTER_CHANNELS,
)
BATTERY_STATE = Topic(
    "/battery/state",
    BatteryState,
    LOOP_QOS,
    "boost_converter_node",
    "Battery voltage, current, charge and state of charge.",
)
HARVEST_COMMAND = Topic(
    "/harvest/command",
    JointState,
    LOOP_QOS,
    "harvest_controller",
    "Mode and command for the machine and converter, for the next exchange period.",
    COMMAND_CHANNELS,
)
HARVEST_MODE = Topic(
    "/harvest/mode", String, LOOP_QOS, "harvest_controller", "Operating mode, on change."
)
ROUGHNESS = Topic(
    "/harvest/roughness",
    JointState,
    LOOP_QOS,
    "harvest_controller",
    "Online estimate of the road's Φ0 and ISO 8608 class.",
    ROUGHNESS_CHANNELS,
)
DIAGNOSTICS = Topic("/diagnostics", DiagnosticArray, LOOP_QOS, EVERY_NODE, "Health and counters.")

ALL_TOPICS: tuple[Topic, ...] = (
    CLOCK,
    ROAD_PROFILE,
    SUSPENSION_STATE,
    BODY_IMU,
    WHEEL_IMU,
    ACTUATOR_LAW,
    CONVERTER_STATE,
    BATTERY_STATE,
    HARVEST_COMMAND,
    HARVEST_MODE,
    ROUGHNESS,
    DIAGNOSTICS,
)
TOPICS_BY_NAME: dict[str, Topic] = {t.name: t for t in ALL_TOPICS}


# --------------------------------------------------------------------------- time


def to_time_msg(t_ns: int) -> Time:
    """Sim time (ns) to ``builtin_interfaces/Time``."""
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def from_time_msg(stamp: Time) -> int:
    """``builtin_interfaces/Time`` to sim time (ns)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def to_duration_msg(d_ns: int) -> Duration:
    """A duration (ns) to ``builtin_interfaces/Duration``."""
    return Duration(sec=d_ns // 1_000_000_000, nanosec=d_ns % 1_000_000_000)


def from_duration_msg(d: Duration) -> int:
    """``builtin_interfaces/Duration`` to ns."""
    return int(d.sec) * 1_000_000_000 + int(d.nanosec)


# --------------------------------------------------------------------------- codecs


class MessageContentError(ValueError):
    """A message that does not follow the contract (channels, sizes, non-finite values)."""


TIME_OFFSET_FIELD = "time_offset_ns"

_FIELDS_CACHE: dict[tuple[str, ...], list[PointField]] = {}


def _fields(channels: tuple[str, ...]) -> list[PointField]:
    fields = _FIELDS_CACHE.get(channels)
    if fields is None:
        names = (TIME_OFFSET_FIELD, *channels)
        fields = [
            PointField(name=n, offset=8 * i, datatype=PointField.FLOAT64, count=1)
            for i, n in enumerate(names)
        ]
        _FIELDS_CACHE[channels] = fields
    return fields


def pack_block(
    start_ns: int, dt_ns: int, channels: Sequence[str], samples: npt.ArrayLike
) -> PointCloud2:
    """Pack samples (shape N × channels) taken at start + (i+1)·dt into a signal block."""
    data = np.asarray(samples, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != len(channels):
        raise MessageContentError(
            f"block samples must have shape (N, {len(channels)}), got {data.shape}"
        )
    n, c = data.shape
    table = np.empty((n, c + 1), dtype="<f8")
    table[:, 0] = np.arange(1, n + 1, dtype=np.float64) * dt_ns
    table[:, 1:] = data
    msg = PointCloud2()
    msg.header.stamp = to_time_msg(start_ns)
    msg.height = 1
    msg.width = n
    msg.fields = _fields(tuple(channels))
    msg.is_bigendian = False
    msg.point_step = 8 * (c + 1)
    msg.row_step = msg.point_step * n
    msg.is_dense = True
    msg.data = table.tobytes()
    return msg


@dataclass(frozen=True)
class Block:
    """A decoded signal block."""

    start_ns: int
    times_ns: npt.NDArray[np.int64]  # absolute sample times
    channels: tuple[str, ...]
    data: npt.NDArray[np.float64]  # shape (N, len(channels))

    def column(self, name: str) -> npt.NDArray[np.float64]:
        """One channel's samples."""
        try:
            return self.data[:, self.channels.index(name)]
        except ValueError:
            raise MessageContentError(
                f"block has no channel {name!r}; it has {', '.join(self.channels)}"
            ) from None


def unpack_block(msg: PointCloud2, expected: Sequence[str] | None = None) -> Block:
    """Decode a signal block; reject a wrong layout, wrong channels and non-finite values."""
    names = tuple(f.name for f in msg.fields)
    if not names or names[0] != TIME_OFFSET_FIELD:
        raise MessageContentError(f"block fields must start with {TIME_OFFSET_FIELD!r}")
    channels = names[1:]
    if expected is not None and tuple(expected) != channels:
        raise MessageContentError(
            f"block channels {list(channels)} differ from the contract {list(expected)}"
        )
    c = len(names)
    n = int(msg.width) * int(msg.height)
    if (
        any(
            f.datatype != PointField.FLOAT64 or f.offset != 8 * i for i, f in enumerate(msg.fields)
        )
        or msg.point_step != 8 * c
        or msg.is_bigendian
        or len(msg.data) != 8 * c * n
    ):
        raise MessageContentError("block layout is not dense little-endian FLOAT64 fields")
    table = np.frombuffer(bytes(msg.data), dtype="<f8").reshape(n, c)
    if not np.all(np.isfinite(table)):
        bad = sorted({names[j] for j in np.argwhere(~np.isfinite(table))[:, 1]})
        raise MessageContentError(f"non-finite values in channels {', '.join(bad)}")
    start = from_time_msg(msg.header.stamp)
    times = start + table[:, 0].astype(np.int64)
    return Block(start, times, channels, table[:, 1:].astype(np.float64))


def pack_record(stamp_ns: int, channels: Sequence[str], values: Sequence[float]) -> JointState:
    """Pack named values into a stamped record."""
    if len(values) != len(channels):
        raise MessageContentError(f"{len(values)} values for {len(channels)} channels")
    msg = JointState()
    msg.header.stamp = to_time_msg(stamp_ns)
    msg.name = list(channels)
    msg.position = [float(v) for v in values]
    return msg


def unpack_record(
    msg: JointState, expected: Sequence[str] | None = None
) -> tuple[int, dict[str, float]]:
    """Decode a record into (stamp ns, {channel: value}); reject non-finite values."""
    names = tuple(msg.name)
    if expected is not None and tuple(expected) != names:
        raise MessageContentError(
            f"record channels {list(names)} differ from the contract {list(expected)}"
        )
    if len(msg.position) != len(names):
        raise MessageContentError(f"{len(msg.position)} values for {len(names)} channels")
    values = {n: float(v) for n, v in zip(names, msg.position, strict=True)}
    bad = [n for n, v in values.items() if not math.isfinite(v)]
    if bad:
        raise MessageContentError(f"non-finite values in channels {', '.join(bad)}")
    return from_time_msg(msg.header.stamp), values
