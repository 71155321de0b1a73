"""The loop's messages as the bytes the middleware carries (CDR), without rclpy.

rclpy turns every message into a Python object on take and back on publish: a state block
of 17 channels built 18 ``PointField`` objects per take (about 45 µs; four takes per
block), a law record a ``JointState`` with its lists. The loop's own messages have a layout
fixed by their channels and size, so they are written here straight into CDR and read
back by comparing their fixed part with the expected bytes and viewing the samples in
place (a few µs each).

The encoding is XCDR1 little-endian (encapsulation ``00 01 00 00``, primitives aligned to
their size from the end of the encapsulation, padding zeroed), byte for byte what rclpy
publishes for the same message (tested). :func:`read_block` and :func:`read_record` take
only that layout with an empty ``frame_id`` and return None for anything else (another
publisher's frame id, other channels, a big-endian block): the caller then falls back to
rclpy's deserialisation, which reads any valid message.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from regen_graph.contract import TIME_OFFSET_FIELD

ENCAPSULATION = b"\x00\x01\x00\x00"
"""CDR, little-endian (the representation identifier of every sample)."""

FLOAT64 = 8
"""``sensor_msgs/PointField.FLOAT64``."""

NS_PER_S = 1_000_000_000

_EMPTY_FRAME_ID = b"\x01\x00\x00\x00\x00"  # string length 1 (its NUL), the NUL
_HEADER_END = 12  # encapsulation (4) + stamp sec (4) + stamp nanosec (4)
_MAX_TRAILING_PAD = 7  # the middleware may pad a sample (to 4 bytes across processes)


class _Writer:
    """Appends CDR primitives, aligned from the end of the encapsulation, padding zeroed."""

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)

    def align(self, size: int) -> None:
        self.buf += bytes(-(len(self.buf) - len(ENCAPSULATION)) % size)

    def u8(self, value: int) -> None:
        self.buf.append(value)

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", value)

    def f32(self, value: float) -> None:
        self.align(4)
        self.buf += struct.pack("<f", value)

    def f64(self, value: float) -> int:
        """Write a double; returns its offset."""
        self.align(8)
        offset = len(self.buf)
        self.buf += struct.pack("<d", value)
        return offset

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.u32(len(data))
        self.buf += data

    def header(self, frame_id: str = "") -> None:
        self.buf += bytes(8)  # the stamp, written per message by stamp_bytes
        self.string(frame_id)


def stamp_bytes(t_ns: int) -> bytes:
    """``builtin_interfaces/Time`` of a sim time (ns), as CDR."""
    return struct.pack("<iI", t_ns // NS_PER_S, t_ns % NS_PER_S)


def read_stamp(raw: bytes) -> int:
    """The leading ``Time`` of a message (header stamp or ``Clock.clock``), in ns."""
    sec, nanosec = struct.unpack_from("<iI", raw, 4)
    return sec * NS_PER_S + nanosec


# --------------------------------------------------------------------------- blocks


@dataclass(frozen=True)
class _BlockLayout:
    """``sensor_msgs/PointCloud2`` of N samples × (time offset + channels), all FLOAT64."""

    prefix: bytes  # from the end of the stamp through the data's length
    data_offset: int
    columns: int
    samples: int

    @property
    def data_end(self) -> int:
        return self.data_offset + 8 * self.columns * self.samples


@functools.lru_cache(maxsize=64)
def _block_layout(channels: tuple[str, ...], samples: int) -> _BlockLayout:
    names = (TIME_OFFSET_FIELD, *channels)
    point_step = 8 * len(names)
    w = _Writer()
    w.header()
    w.u32(1)  # height
    w.u32(samples)  # width
    w.u32(len(names))
    for i, name in enumerate(names):
        w.string(name)
        w.u32(8 * i)  # offset
        w.u8(FLOAT64)
        w.u32(1)  # count
    w.u8(0)  # is_bigendian
    w.u32(point_step)
    w.u32(point_step * samples)  # row_step
    w.u32(point_step * samples)  # data length
    return _BlockLayout(bytes(w.buf[_HEADER_END:]), len(w.buf), len(names), samples)


def write_block(
    start_ns: int, dt_ns: int, channels: tuple[str, ...], samples: npt.NDArray[np.float64]
) -> bytes:
    """A signal block as CDR: samples (N × channels) taken at start + (i+1)·dt.

    Args:
        start_ns: The block's stamp t_k (ns).
        dt_ns: Sample spacing (ns).
        channels: Channel names (the samples' columns).
        samples: Shape (N, len(channels)).
    """
    n, c = samples.shape
    table = np.empty((n, c + 1), dtype="<f8")
    table[:, 0] = np.arange(1, n + 1, dtype=np.float64) * dt_ns
    table[:, 1:] = samples
    layout = _block_layout(channels, n)
    return b"".join(
        (ENCAPSULATION, stamp_bytes(start_ns), layout.prefix, table.tobytes(), b"\x01")
    )


def read_block(
    raw: bytes, channels: tuple[str, ...]
) -> tuple[int, npt.NDArray[np.float64]] | None:
    """(stamp ns, table N × (1 + channels)) of a block in the layout of :func:`write_block`.

    Returns None for any other layout (the caller then deserialises it the slow way).
    """
    if len(raw) < 28 or raw[:4] != ENCAPSULATION or raw[12:17] != _EMPTY_FRAME_ID:
        return None
    width = int.from_bytes(raw[24:28], "little")
    if 8 * (1 + len(channels)) * width > len(raw):  # more samples than the bytes hold
        return None
    layout = _block_layout(channels, width)
    end = layout.data_end
    if (
        not 0 <= len(raw) - end - 1 <= _MAX_TRAILING_PAD
        or raw[end] != 1  # is_dense
        or raw[_HEADER_END : layout.data_offset] != layout.prefix
    ):
        return None
    table = np.frombuffer(
        raw, dtype="<f8", count=layout.columns * layout.samples, offset=layout.data_offset
    )
    return read_stamp(raw), table.reshape(layout.samples, layout.columns)


# --------------------------------------------------------------------------- records


@dataclass(frozen=True)
class _RecordLayout:
    """``sensor_msgs/JointState`` with ``name`` = channels, ``position`` = values."""

    prefix: bytes  # from the end of the stamp to the first value
    values_offset: int
    fmt: str

    @property
    def values_end(self) -> int:
        return self.values_offset + struct.calcsize(self.fmt)


_NO_VELOCITY_NO_EFFORT = bytes(8)  # two empty sequences


@functools.lru_cache(maxsize=64)
def _record_layout(channels: tuple[str, ...]) -> _RecordLayout:
    if not channels:
        raise ValueError("a record needs at least one channel")
    w = _Writer()
    w.header()
    w.u32(len(channels))
    for name in channels:
        w.string(name)
    w.u32(len(channels))
    w.align(8)
    return _RecordLayout(bytes(w.buf[_HEADER_END:]), len(w.buf), f"<{len(channels)}d")


def write_record(stamp_ns: int, channels: tuple[str, ...], values: Sequence[float]) -> bytes:
    """A record (named values at a stamp) as CDR."""
    layout = _record_layout(channels)
    if len(values) != len(channels):
        raise ValueError(f"{len(values)} values for {len(channels)} channels")
    return b"".join(
        (
            ENCAPSULATION,
            stamp_bytes(stamp_ns),
            layout.prefix,
            struct.pack(layout.fmt, *values),
            _NO_VELOCITY_NO_EFFORT,
        )
    )


def read_record(raw: bytes, channels: tuple[str, ...]) -> tuple[int, tuple[float, ...]] | None:
    """(stamp ns, values) of a record in the layout of :func:`write_record`, else None."""
    layout = _record_layout(channels)
    end = layout.values_end
    if (
        not 0 <= len(raw) - end - 8 <= _MAX_TRAILING_PAD
        or raw[:4] != ENCAPSULATION
        or raw[_HEADER_END : layout.values_offset] != layout.prefix
        or raw[end : end + 8] != _NO_VELOCITY_NO_EFFORT
    ):
        return None
    return read_stamp(raw), struct.unpack_from(layout.fmt, raw, layout.values_offset)


# --------------------------------------------------------------------------- others


def write_clock(t_ns: int) -> bytes:
    """``rosgraph_msgs/Clock`` as CDR."""
    return ENCAPSULATION + stamp_bytes(t_ns)


@functools.lru_cache(maxsize=8)
def _imu_template(frame_id: str) -> tuple[bytes, int]:
    """An Imu without orientation and angular rate, and the offset of its acceleration z.

    Orientation and angular velocity are not measured (their covariance[0] is −1).
    """
    w = _Writer()
    w.header(frame_id)
    values = [
        *(0.0, 0.0, 0.0, 1.0),  # orientation: the identity quaternion
        *(-1.0, *[0.0] * 8),  # orientation covariance: not estimated
        *(0.0, 0.0, 0.0),  # angular velocity
        *(-1.0, *[0.0] * 8),  # angular velocity covariance: not measured
        *(0.0, 0.0),  # linear acceleration x, y
    ]
    for value in values:
        w.f64(value)
    z_offset = w.f64(0.0)  # linear acceleration z
    for _ in range(9):
        w.f64(0.0)  # linear acceleration covariance: unknown
    return bytes(w.buf), z_offset


def write_imu(stamp_ns: int, frame_id: str, acceleration_z_mps2: float) -> bytes:
    """An accelerometer reading along z as ``sensor_msgs/Imu`` CDR."""
    template, z = _imu_template(frame_id)
    return b"".join(
        (
            ENCAPSULATION,
            stamp_bytes(stamp_ns),
            template[_HEADER_END:z],
            struct.pack("<d", acceleration_z_mps2),
            template[z + 8 :],
        )
    )


# sensor_msgs/BatteryState's constants (a test holds them to the message's).
STATUS_CHARGING = 1
STATUS_DISCHARGING = 2
STATUS_NOT_CHARGING = 3
TECHNOLOGY_UNKNOWN = 0
TECHNOLOGY_NIMH = 1
TECHNOLOGY_LION = 2


@dataclass(frozen=True)
class BatteryReading:
    """What ``sensor_msgs/BatteryState`` carries of the simulated battery.

    Attributes:
        voltage_v: Terminal voltage (V).
        current_a: Current (A, > 0 charging).
        charge_ah: Charge (A·h).
        capacity_ah: Capacity (A·h).
        percentage: State of charge (0-1).
        status: ``POWER_SUPPLY_STATUS_*``.
        technology: ``POWER_SUPPLY_TECHNOLOGY_*``.
    """

    voltage_v: float
    current_a: float
    charge_ah: float
    capacity_ah: float
    percentage: float
    status: int
    technology: int


_PERCENTAGE_OFFSET = 44  # after the header with an empty frame id and six float32


def write_battery(stamp_ns: int, b: BatteryReading) -> bytes:
    """``sensor_msgs/BatteryState`` CDR (temperature NaN: not modelled; present)."""
    w = _Writer()
    w.header()
    for value in (b.voltage_v, math.nan, b.current_a, b.charge_ah, b.capacity_ah, b.capacity_ah):
        w.f32(value)  # voltage, temperature, current, charge, capacity, design capacity
    w.f32(b.percentage)
    w.u8(b.status)
    w.u8(0)  # health: unknown
    w.u8(b.technology)
    w.u8(1)  # present
    w.u32(0)  # cell voltages
    w.u32(0)  # cell temperatures
    w.string("")  # location
    w.string("")  # serial number
    w.buf[4:_HEADER_END] = stamp_bytes(stamp_ns)
    return bytes(w.buf)


@functools.lru_cache(maxsize=1)
def _battery_tail() -> bytes:
    """The bytes after the status bytes in :func:`write_battery`'s layout.

    Empty cell arrays, empty location and serial number: the same for every reading.
    """
    return write_battery(0, BatteryReading(0.0, 0.0, 0.0, 0.0, 0.0, 0, 0))[
        _PERCENTAGE_OFFSET + 8 :
    ]


def read_battery_percentage(raw: bytes) -> tuple[int, float] | None:
    """(stamp ns, state of charge) of a battery state in :func:`write_battery`'s layout.

    Returns None for any other layout (a frame id, cell voltages, a location): the caller
    then deserialises it the slow way, which checks the whole message.
    """
    tail = _PERCENTAGE_OFFSET + 8
    end = tail + len(_battery_tail())
    if (
        not 0 <= len(raw) - end <= _MAX_TRAILING_PAD
        or raw[:4] != ENCAPSULATION
        or raw[12:17] != _EMPTY_FRAME_ID
        or raw[tail:end] != _battery_tail()
    ):
        return None
    return read_stamp(raw), struct.unpack_from("<f", raw, _PERCENTAGE_OFFSET)[0]
