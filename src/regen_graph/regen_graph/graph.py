"""The graph contract: every topic name, message type, channel layout, QoS and codec.

Every package of the simulator stands on ``regen_graph``, so the contract lives here and
is imported everywhere else; the rclpy-free part (modes, channels, blocks) is
:mod:`regen_graph.contract`, re-exported here.

Conventions
-----------
*Signal blocks.* Time series that cross the physical loop travel as several samples per
message, so that the message budget per simulated second stays small. A block is a
standard ``sensor_msgs/PointCloud2``: one "point" per sample, one FLOAT64 field per
channel. It is the standard stamped type for a table of N samples × C named values:

* ``header.stamp`` is the sim time t_k at the *start* of the block;
* the first field is ``time_offset_ns``: sample i is taken at t_k + time_offset_ns[i]
  (samples at t_k + dt, ..., t_k + N·dt: a block covers the half-open (t_k, t_k + N·dt]);
* the other fields are the channels, named with their SI unit as suffix
  (e.g. ``elevation_m``); ``height`` = 1, ``width`` = N, little-endian, dense.

*Records.* Stamped named values that are not a multi-sample series (commands, laws,
converter state) are ``sensor_msgs/JointState`` with ``name`` the channel names and
``position`` the values, stamped at the sim time they apply from.

*Configuration.* The car publishes the vehicle it runs and the converter the power chain
(``/suspension/vehicle``, ``/converter/chain``: ``rcl_interfaces/ParameterEvent``, the
parameters with their types, latched); the controller designs its laws for those, so
the car and the converter are the one source of both.

*Codecs.* The loop's nodes publish and take serialised bytes: :func:`encode_block` and
:func:`decode_block` (records: :func:`encode_record`, :func:`decode_record`) write and
read the CDR directly (:mod:`regen_graph.cdr`), and fall back to rclpy's deserialisation
for a message of another layout. :func:`pack_block` and :func:`unpack_block` are the same
codec on message objects, for tools that hold those.

*Mode codes.* The operating mode travels as a float code in the command record
(:class:`Mode`) and as its name on ``/harvest/mode`` (``std_msgs/String``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterEvent
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState, PointCloud2, PointField
from std_msgs.msg import String

from regen_graph import cdr, contract
from regen_graph.cdr import BatteryReading as BatteryReading
from regen_graph.contract import COMMAND_CHANNELS as COMMAND_CHANNELS
from regen_graph.contract import CONVERTER_CHANNELS as CONVERTER_CHANNELS
from regen_graph.contract import LAW_CHANNELS as LAW_CHANNELS
from regen_graph.contract import NODE_NAMES as NODE_NAMES
from regen_graph.contract import RECORD_RELEASED_NS as RECORD_RELEASED_NS
from regen_graph.contract import ROAD_CHANNELS as ROAD_CHANNELS
from regen_graph.contract import ROUGHNESS_CHANNELS as ROUGHNESS_CHANNELS
from regen_graph.contract import STATE_CHANNELS as STATE_CHANNELS
from regen_graph.contract import TIME_OFFSET_FIELD as TIME_OFFSET_FIELD

# The pure facts live in contract.py (importable without rclpy); re-exported here.
from regen_graph.contract import Block as Block
from regen_graph.contract import MessageContentError as MessageContentError
from regen_graph.contract import Mode as Mode

# --------------------------------------------------------------------------- QoS

LOOP_DEPTH = 1000
"""History of every data topic, publisher and subscriber side. In the loop at most W + 1
messages of a topic are in flight (W = ``lookahead_blocks`` <= 100, the road's blocks; one
for every other input: the lockstep waits for each); the rest is room for a listener that
falls behind (a recorder, a bridge, ``simulate``'s summary may lag 1000 messages of a topic,
50 s of sim time at 20 blocks/s, before it loses one)."""

LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOOP_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""The loop's data and what inspects it: reliable, so the lockstep loses nothing; volatile, so
a reader sees current data and any publisher with the default QoS (reliable, volatile, depth
10: ``ros2 topic pub``, a user's node) can feed an input. Nothing is lost at the start
either: a node holds its first messages on a topic until that topic's consumers have
subscribed (:func:`required_subscribers`)."""

CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""``clock``: reliable so that sim-time timers see every step (a best-effort reader, as
rclpy's time source, matches it too)."""

CONFIG_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Configuration a node runs with: the last one, latched for whoever starts later (as
``/robot_description``; a publisher needs ``--qos-durability transient_local``)."""

PROGRESS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""``record/progress``: only the latest report counts, latched for a road that starts later."""

VIEW_QOS = qos_profile_sensor_data
"""Only for what only feeds a viewer."""

# --------------------------------------------------------------------------- topics


EVERY_NODE = "every node"
"""``Topic.publisher`` of a topic that each graph node publishes (``/diagnostics``)."""

SUMMARY = "summary_collector"
"""The node that sums a run up (``simulate``'s, or the ``summary`` executable's)."""

RECORDER = "recorder"
"""The recorder's node name (``record``)."""


PER_BLOCK = "one per exchange block (`exchange_rate_hz`, 20/s)"
"""``Topic.rate`` of the loop's topics: one message per exchange block of sim time."""
PER_BLOCK_LAST_SAMPLE = "one per block (its last sample)"
"""``Topic.rate`` of the IMU topics: one message per block, of the block's last sample."""


@dataclass(frozen=True)
class Topic:
    """One topic of the graph: name, message type, QoS, who publishes and who takes it.

    Attributes:
        name: The topic in the root namespace (``/road/profile``); nodes use it relative
            (:attr:`relative`), so ``-r __ns:=/car2`` moves the whole graph, and bags and
            viewers name it so.
        msg_type: The message type.
        qos: Its QoS (publishers and subscribers alike).
        publisher: The node that publishes it (one per topic and namespace).
        description: What it carries.
        channels: The channels of a block or record.
        subscribers: The nodes that take it (the loop's and the summary); a publisher holds
            its first messages until they have subscribed.
        held: Publications wait for the subscribers (False for the latched configuration
            and the 1 Hz diagnostics, which repeat themselves).
        rate: How often it is published, in words (the README's topic table).
    """

    name: str
    msg_type: Any
    qos: QoSProfile
    publisher: str
    description: str
    channels: tuple[str, ...] = ()
    subscribers: tuple[str, ...] = ()
    held: bool = True
    rate: str = PER_BLOCK

    @property
    def relative(self) -> str:
        """The name nodes publish and subscribe with, relative to their namespace."""
        return self.name.lstrip("/")


CLOCK = Topic(
    "/clock",
    Clock,
    CLOCK_QOS,
    "road_profile_node",
    "Sim time; one owner.",
    rate="`clock_rate_hz` of sim time (20/s)",
)
ROAD_PROFILE = Topic(
    contract.ROAD_TOPIC,
    PointCloud2,
    LOOP_QOS,
    "road_profile_node",
    "Road under the wheel, one block per exchange period at the physics rate.",
    ROAD_CHANNELS,
    ("quarter_car_node", SUMMARY),
)
SUSPENSION_STATE = Topic(
    contract.STATE_TOPIC,
    PointCloud2,
    LOOP_QOS,
    "quarter_car_node",
    "Body and wheel motion, accelerometers, travel, damper velocity, forces and power, one "
    "block per exchange period at the signal rate.",
    STATE_CHANNELS,
    ("harvest_controller", "boost_converter_node", SUMMARY),
)
BODY_IMU = Topic(
    "/suspension/body/imu",
    Imu,
    LOOP_QOS,
    "quarter_car_node",
    "Body accelerometer (last sample of each block; specific force, gravity included).",
    rate=PER_BLOCK_LAST_SAMPLE,
)
WHEEL_IMU = Topic(
    "/suspension/wheel/imu",
    Imu,
    LOOP_QOS,
    "quarter_car_node",
    "Wheel accelerometer (last sample of each block; specific force, gravity included).",
    rate=PER_BLOCK_LAST_SAMPLE,
)
ACTUATOR_LAW = Topic(
    contract.LAW_TOPIC,
    JointState,
    LOOP_QOS,
    "boost_converter_node",
    "Force law of the machine for the next exchange period (the physical loop).",
    LAW_CHANNELS,
    ("quarter_car_node", "road_profile_node"),
)
CONVERTER_STATE = Topic(
    "/converter/state",
    JointState,
    LOOP_QOS,
    "boost_converter_node",
    "Duty cycle, emulated damping, voltages, power flow and losses over the last block.",
    CONVERTER_CHANNELS,
    (SUMMARY,),
)
BATTERY_STATE = Topic(
    contract.BATTERY_TOPIC,
    BatteryState,
    LOOP_QOS,
    "boost_converter_node",
    "Battery voltage, current, charge and state of charge.",
    (),
    ("harvest_controller", SUMMARY),
)
HARVEST_COMMAND = Topic(
    contract.COMMAND_TOPIC,
    JointState,
    LOOP_QOS,
    "harvest_controller",
    "Mode and command for the machine and converter, for the next exchange period.",
    COMMAND_CHANNELS,
    ("boost_converter_node",),
)
HARVEST_MODE = Topic(
    "/harvest/mode",
    String,
    LOOP_QOS,
    "harvest_controller",
    "Operating mode, on change.",
    (),
    (SUMMARY,),
    rate="on a change of mode",
)
ROUGHNESS = Topic(
    "/harvest/roughness",
    JointState,
    LOOP_QOS,
    "harvest_controller",
    "Online estimate of the road's Φ0 and ISO 8608 class.",
    ROUGHNESS_CHANNELS,
)
DIAGNOSTICS = Topic(
    "/diagnostics",
    DiagnosticArray,
    LOOP_QOS,
    EVERY_NODE,
    "Health and counters; an ERROR status names a block the lockstep refused (the run ends).",
    (),
    ("road_profile_node", SUMMARY),
    held=False,
    rate="1/s of wall time; at once with an ERROR",
)
VEHICLE = Topic(
    "/suspension/vehicle",
    ParameterEvent,
    CONFIG_QOS,
    "quarter_car_node",
    "The vehicle the car runs (its parameters m1 ... mechanical_damping); the controller "
    "designs its laws for it.",
    (),
    ("harvest_controller",),
    held=False,
    rate="at start and on a change",
)
CHAIN = Topic(
    "/converter/chain",
    ParameterEvent,
    CONFIG_QOS,
    "boost_converter_node",
    "The power chain the converter runs (its parameters); the controller respects its limits.",
    (),
    ("harvest_controller",),
    held=False,
    rate="at start and on a change",
)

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
    VEHICLE,
    CHAIN,
)
TOPICS_BY_NAME: dict[str, Topic] = {t.name: t for t in ALL_TOPICS}

PER_BLOCK_TOPICS: tuple[Topic, ...] = tuple(
    t for t in ALL_TOPICS if t.rate in (PER_BLOCK, PER_BLOCK_LAST_SAMPLE)
)
"""The topics that carry one message for every block of the run, stamped on the block grid
(the block's start, or its end): a recorder's progress is the least of their last stamps,
and a whole recording has every block of each."""

RECORD_PROGRESS_EVERY = 32
"""A recorder in the flow control reports its progress every this many messages of the
per-block topics (and 20 times a second of wall time)."""

RECORD_PROGRESS = Topic(
    "/record/progress",
    Clock,
    PROGRESS_QOS,
    RECORDER,
    "How far a recorder in the flow control has got: the sim time through which it holds "
    "every message of the per-block topics (the road waits for it: recorder_lag_blocks).",
    held=False,
    rate=f"every {RECORD_PROGRESS_EVERY} per-block messages recorded, and 20/s of wall time",
)
"""Not one of the graph's own topics (not in ALL_TOPICS): a recorder's, never recorded."""

DECLARED_SUBSCRIBERS = frozenset(s for t in ALL_TOPICS for s in t.subscribers)
"""Every node the contract says subscribes to some topic."""


def required_subscribers(topic: Topic, wait_for: Sequence[str] = ()) -> tuple[str, ...]:
    """The nodes a publisher of ``topic`` waits for before its first message goes out.

    The loop's consumers of the topic always; of the ``wait_for`` nodes, those the contract
    names (the summary) where it says they subscribe, any other (a recorder, a bridge) on
    every topic, and one given as ``node:topic`` (``poison:suspension/state``: a node
    that takes only some topics) on that topic only.
    """
    loop = [s for s in topic.subscribers if s in NODE_NAMES]
    extra: list[str] = []
    for w in wait_for:
        name, one, only = w.partition(":")
        if name in loop or name in extra:
            continue
        if one:
            if only.strip("/") == topic.relative:
                extra.append(name)
        elif name in topic.subscribers or name not in DECLARED_SUBSCRIBERS:
            extra.append(name)
    return tuple(loop + extra)


def topics_taken_by(node: str) -> tuple[Topic, ...]:
    """The topics the contract says ``node`` subscribes to."""
    return tuple(t for t in ALL_TOPICS if node in t.subscribers)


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


def _deserialize(raw: bytes, msg_type: Any) -> Any:
    """Deserialise bytes that are not the fast layout with rclpy; garbage is refused.

    Any bytes can arrive (a publisher may publish serialised data directly): rclpy raises
    RMWError, a RuntimeError the nodes' refusals would not catch.
    """
    try:
        return deserialize_message(raw, msg_type)
    except Exception as exc:  # rclpy's RMWError, and what its type support raises
        raise MessageContentError(
            f"not a {msg_type.__name__} ({len(raw)} bytes): {' '.join(str(exc).split())}"
        ) from None


def _samples(channels: Sequence[str], samples: npt.ArrayLike) -> npt.NDArray[np.float64]:
    data = np.asarray(samples, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != len(channels) or data.shape[0] == 0:
        raise MessageContentError(
            f"block samples must have shape (N >= 1, {len(channels)}), got {data.shape}"
        )
    return data


def encode_block(
    start_ns: int, dt_ns: int, channels: Sequence[str], samples: npt.ArrayLike
) -> bytes:
    """A signal block (samples N × channels taken at start + (i+1)·dt), serialised."""
    return cdr.write_block(start_ns, dt_ns, tuple(channels), _samples(channels, samples))


def decode_block(raw: bytes, expected: Sequence[str]) -> Block:
    """Decode a serialised signal block; reject a wrong layout, channels and non-finite values."""
    channels = tuple(expected)
    fast = cdr.read_block(raw, channels)
    if fast is None:
        return unpack_block(_deserialize(raw, PointCloud2), channels)
    return Block.from_table(fast[0], channels, fast[1])


def pack_block(
    start_ns: int, dt_ns: int, channels: Sequence[str], samples: npt.ArrayLike
) -> PointCloud2:
    """Pack samples (shape N × channels) taken at start + (i+1)·dt into a signal block."""
    msg: PointCloud2 = deserialize_message(
        encode_block(start_ns, dt_ns, channels, samples), PointCloud2
    )
    return msg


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
        or n == 0
    ):
        raise MessageContentError("block layout is not dense little-endian FLOAT64 fields")
    table = np.frombuffer(bytes(msg.data), dtype="<f8").reshape(n, c)
    return Block.from_table(from_time_msg(msg.header.stamp), channels, table)


def _finite(channels: Sequence[str], values: Sequence[float]) -> None:
    bad = [n for n, v in zip(channels, values, strict=True) if not math.isfinite(v)]
    if bad:
        raise MessageContentError(f"non-finite values in channels {', '.join(bad)}")


def encode_record(stamp_ns: int, channels: Sequence[str], values: Sequence[float]) -> bytes:
    """Named values at a stamp, serialised as a record."""
    if len(values) != len(channels):
        raise MessageContentError(f"{len(values)} values for {len(channels)} channels")
    return cdr.write_record(stamp_ns, tuple(channels), values)


def decode_record(raw: bytes, expected: Sequence[str]) -> tuple[int, tuple[float, ...]]:
    """Decode a serialised record into (stamp ns, values in the order of ``expected``)."""
    channels = tuple(expected)
    fast = cdr.read_record(raw, channels)
    if fast is None:
        stamp, by_name = unpack_record(_deserialize(raw, JointState), channels)
        return stamp, tuple(by_name.values())
    _finite(channels, fast[1])
    return fast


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
    values = [float(v) for v in msg.position]
    _finite(names, values)
    return from_time_msg(msg.header.stamp), dict(zip(names, values, strict=True))


def encode_clock(t_ns: int) -> bytes:
    """``/clock`` at a sim time (ns), serialised."""
    return cdr.write_clock(t_ns)


def encode_imu(stamp_ns: int, frame_id: str, acceleration_z_mps2: float) -> bytes:
    """A vertical accelerometer reading (specific force, m/s²) as a serialised Imu."""
    return cdr.write_imu(stamp_ns, frame_id, acceleration_z_mps2)


def encode_battery(stamp_ns: int, reading: BatteryReading) -> bytes:
    """The battery's state as a serialised ``sensor_msgs/BatteryState``."""
    return cdr.write_battery(stamp_ns, reading)


def decode_battery(raw: bytes) -> tuple[int, float]:
    """(stamp ns, state of charge) of a serialised battery state; refuses a non-finite SOC."""
    fast = cdr.read_battery_percentage(raw)
    if fast is None:
        msg = _deserialize(raw, BatteryState)
        fast = from_time_msg(msg.header.stamp), float(msg.percentage)
    if not math.isfinite(fast[1]):
        raise MessageContentError(f"non-finite state of charge {fast[1]!r}")
    return fast


ParameterValue = bool | int | float | str | list[float] | list[str] | list[int]


def pack_parameters(
    stamp_ns: int, node: str, values: Mapping[str, ParameterValue]
) -> ParameterEvent:
    """A node's parameters (their typed values) as the message of a configuration topic."""
    msg = ParameterEvent()
    msg.stamp = to_time_msg(stamp_ns)
    msg.node = node
    msg.new_parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    return msg


def unpack_parameters(msg: ParameterEvent) -> dict[str, ParameterValue]:
    """The parameters of a configuration message, by name."""
    out: dict[str, ParameterValue] = {}
    for p in msg.new_parameters:
        value = Parameter.from_parameter_msg(p).value
        out[p.name] = list(value) if isinstance(value, (list, tuple)) else value
    return out
