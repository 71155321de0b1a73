"""Rosbag2-compatible MCAP bags: write, read, check and recover them without ROS.

A bag is a directory holding ``metadata.yaml`` (rosbag2's format, version 9) and one
``<bag name>_0.mcap`` file in the ``ros2`` MCAP profile: ``ros2msg`` schemas with the full
message definitions, ``cdr`` message encoding, and per channel the offered QoS
(``offered_qos_profiles``, a YAML list) and the type hash (``topic_type_hash``). This is what
``ros2 bag record -s mcap`` writes on Jazzy, so ``ros2 bag info`` / ``ros2 bag play``, rosbags'
``AnyReader``, the ``mcap`` library and Rerun all open it.

Times. ``log_time`` (rosbag2's receive time) is *sim time* (ns): the recorder stamps a
message with its own ``header.stamp`` (or, for ``rosgraph_msgs/Clock``, its ``clock``), read
straight from the serialized bytes (:func:`leading_stamp_reader`); ``publish_time`` holds
the same. Messages are indexed by it, so readers and replay see them in sim-time order.

Crash safety. :class:`McapFileWriter` closes a chunk and flushes it to the file whenever
its messages span ``flush_period_ns`` of sim time (and on :meth:`McapFileWriter.flush`), and
writes schemas and channels outside chunks the moment they appear. A writer killed with
SIGKILL thus leaves a file that :class:`BagReader` reads up to the last whole chunk, and
that :func:`recover_bag` turns back into a complete bag.

Nothing here imports rclpy: the recorder and the replayer wire these classes to ROS.
"""

from __future__ import annotations

import heapq
import os
import re
import struct
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import yaml

MCAP_MAGIC = b"\x89MCAP0\r\n"
METADATA_FILE = "metadata.yaml"
ROSBAG2_VERSION = 9
"""rosbag2 metadata version written (Jazzy): QoS profiles as YAML lists with policy names."""
ROS_DISTRO = "jazzy"
LIBRARY = "regen_suspension bag.py (mcap ros2 profile)"

NS_PER_S = 1_000_000_000
DURATION_INFINITE_NS = 2**63 - 1
"""rmw's infinite duration; rosbag2 writes it as ``{sec: 9223372036, nsec: 854775807}``."""

# MCAP opcodes (https://mcap.dev/spec)
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F
_OPCODE_NAMES = {
    OP_HEADER: "header",
    OP_FOOTER: "footer",
    OP_SCHEMA: "schema",
    OP_CHANNEL: "channel",
    OP_MESSAGE: "message",
    OP_CHUNK: "chunk",
    OP_MESSAGE_INDEX: "message index",
    OP_CHUNK_INDEX: "chunk index",
    OP_ATTACHMENT: "attachment",
    OP_ATTACHMENT_INDEX: "attachment index",
    OP_STATISTICS: "statistics",
    OP_METADATA: "metadata",
    OP_METADATA_INDEX: "metadata index",
    OP_SUMMARY_OFFSET: "summary offset",
    OP_DATA_END: "data end",
}
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc

_REC = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish
_MSG_FIELDS = struct.Struct("<HIQQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_STAMP_LE = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")

COMPRESSIONS = ("none", "zstd", "lz4")


class BagError(Exception):
    """A bag that cannot be written, read or recovered as asked; the message says why."""


# --------------------------------------------------------------------------- types


@cache
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@cache
def message_definition(msgtype: str) -> tuple[str, str]:
    """The full ``ros2msg`` definition of a type and its RIHS01 type hash.

    Args:
        msgtype: Type name such as ``sensor_msgs/msg/JointState``.

    Returns:
        (definition text with every nested type after ``====`` separators, ``RIHS01_...``).

    Raises:
        BagError: the type is not one of ROS 2 Jazzy's standard interfaces.
    """
    store = _typestore()
    if msgtype not in store.fielddefs:
        raise BagError(
            f"no message definition for {msgtype}: only ROS 2 Jazzy's standard interfaces "
            "are known to the recorder"
        )
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return str(text), str(store.hash_rihs01(msgtype))


StampReader = Callable[[bytes], "int | None"]


def _read_leading_stamp(data: bytes) -> int | None:
    if len(data) < 12:
        return None
    st = _STAMP_LE if data[1] & 1 else _STAMP_BE
    sec, nsec = st.unpack_from(data, 4)
    if sec < 0 or nsec >= NS_PER_S:
        return None
    return int(sec) * NS_PER_S + int(nsec)


def leading_stamp_reader(msgtype: str) -> StampReader | None:
    """A function reading the sim stamp (ns) from a message's serialized CDR bytes.

    Works for types whose first field is a ``std_msgs/Header`` (its ``stamp``) or a
    ``builtin_interfaces/Time`` (``rosgraph_msgs/Clock``): both put ``int32 sec, uint32
    nanosec`` right after the 4-byte CDR encapsulation header. The function returns None for
    a buffer too short or a negative stamp.

    Args:
        msgtype: Type name such as ``trajectory_msgs/msg/JointTrajectory``.

    Returns:
        The reader, or None when the type carries no leading stamp (``std_msgs/String``).
    """
    store = _typestore()
    fields = store.fielddefs.get(msgtype)
    if not fields or not fields[1]:
        return None
    _name, (_node, ftype) = fields[1][0]
    if ftype in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time"):
        return _read_leading_stamp
    return None


# --------------------------------------------------------------------------- records


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag.

    Attributes:
        name: Topic name.
        msg_type: Type name, ``package/msg/Type``.
        serialization_format: ``cdr``.
        offered_qos_profiles: The QoS the publishers offered, rosbag2 v9 dicts.
        type_description_hash: ``RIHS01_...``.
        message_count: Messages stored.
    """

    name: str
    msg_type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: tuple[dict[str, Any], ...] = ()
    type_description_hash: str = ""
    message_count: int = 0


@dataclass(frozen=True)
class BagMessage:
    """One stored message.

    Attributes:
        topic: Topic name.
        log_time_ns: Sim time it was recorded at (ns).
        publish_time_ns: Publish time (ns); the recorder stores the sim stamp here too.
        data: The serialized CDR bytes as they arrived.
        sequence: Per-channel sequence number (1, 2, ...).
    """

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0


@dataclass
class _Channel:
    id: int
    schema_id: int
    topic: str
    encoding: str
    metadata: dict[str, str]


@dataclass
class _Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class _ChunkRef:
    offset: int  # of the chunk record (its opcode byte)
    start_ns: int
    end_ns: int
    message_count: int = -1  # unknown until read


def _prefixed(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _string_map(d: dict[str, str]) -> bytes:
    body = b"".join(_prefixed(k) + _prefixed(v) for k, v in d.items())
    return _U32.pack(len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _REC.pack(opcode, len(body)) + body


def _schema_record(s: _Schema) -> bytes:
    return _record(
        OP_SCHEMA,
        _U16.pack(s.id)
        + _prefixed(s.name)
        + _prefixed(s.encoding)
        + _U32.pack(len(s.data))
        + s.data,
    )


def _channel_record(c: _Channel) -> bytes:
    return _record(
        OP_CHANNEL,
        _U16.pack(c.id)
        + _U16.pack(c.schema_id)
        + _prefixed(c.topic)
        + _prefixed(c.encoding)
        + _string_map(c.metadata),
    )


class _Cursor:
    """Little-endian field reader over one record body."""

    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes | memoryview, pos: int = 0) -> None:
        self.buf = buf
        self.pos = pos

    def u16(self) -> int:
        v = _U16.unpack_from(self.buf, self.pos)[0]
        self.pos += 2
        return int(v)

    def u32(self) -> int:
        v = _U32.unpack_from(self.buf, self.pos)[0]
        self.pos += 4
        return int(v)

    def u64(self) -> int:
        v = _U64.unpack_from(self.buf, self.pos)[0]
        self.pos += 8
        return int(v)

    def raw(self, n: int) -> bytes:
        if self.pos + n > len(self.buf):
            raise ValueError(f"field of {n} bytes overruns its record")
        v = bytes(self.buf[self.pos : self.pos + n])
        self.pos += n
        return v

    def string(self) -> str:
        return self.raw(self.u32()).decode()

    def string_map(self) -> dict[str, str]:
        length = self.u32()
        stop = self.pos + length
        out: dict[str, str] = {}
        while self.pos < stop:
            k = self.string()
            out[k] = self.string()
        return out


def _parse_schema(body: bytes | memoryview) -> _Schema:
    c = _Cursor(body)
    sid = c.u16()
    name = c.string()
    enc = c.string()
    data = c.raw(c.u32())
    return _Schema(sid, name, enc, data)


def _parse_channel(body: bytes | memoryview) -> _Channel:
    c = _Cursor(body)
    cid = c.u16()
    sid = c.u16()
    topic = c.string()
    enc = c.string()
    meta = c.string_map()
    return _Channel(cid, sid, topic, enc, meta)


def _compressor(name: str) -> Callable[[memoryview], bytes | memoryview]:
    if name == "none":
        return lambda b: b
    if name == "zstd":
        import zstandard

        cctx = zstandard.ZstdCompressor(level=1)
        return cctx.compress
    if name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    raise BagError(f"unknown compression {name!r}: allowed are {', '.join(COMPRESSIONS)}")


def _decompress(name: str, data: bytes, size: int) -> bytes:
    if name == "":
        return data
    if name == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if name == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {name!r}")


# --------------------------------------------------------------------------- writer


class McapFileWriter:
    """A chunked MCAP writer (``ros2`` profile) that keeps the file readable after a kill.

    Schemas and channels go into the data section (outside chunks) as they are added and are
    flushed at once; messages collect in a chunk that is closed and flushed when it reaches
    ``chunk_size`` bytes, when its messages span ``flush_period_ns`` of log time, and on
    :meth:`flush`. :meth:`close` writes the summary (schemas, channels, statistics, chunk and
    metadata indexes, summary offsets) and the footer.

    Args:
        path: The ``.mcap`` file to create (must not exist).
        chunk_size: Chunk size that closes a chunk (bytes, uncompressed).
        compression: ``none``, ``zstd`` or ``lz4``.
        flush_period_ns: Log-time span after which a chunk is closed and flushed (ns).
        fsync: Also ``fsync`` the file after each flush (survives power loss, not only a
            killed process; slower).

    Raises:
        BagError: the file exists or cannot be created, or a bad option.
    """

    def __init__(
        self,
        path: Path,
        *,
        chunk_size: int = 768 * 1024,
        compression: str = "none",
        flush_period_ns: int = NS_PER_S // 2,
        fsync: bool = False,
    ) -> None:
        if chunk_size < 1024:
            raise BagError(f"chunk_size = {chunk_size} B is too small: allowed >= 1024 B")
        if flush_period_ns <= 0:
            raise BagError(f"flush_period = {flush_period_ns} ns: allowed > 0")
        self.path = Path(path)
        self._compress = _compressor(compression)
        self._compression = "" if compression == "none" else compression
        try:
            self._file: BinaryIO = open(self.path, "xb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise BagError(f"cannot create {self.path}: {exc.strerror or exc}") from exc
        self._chunk_size = chunk_size
        self._flush_period_ns = flush_period_ns
        self._fsync = fsync
        self._pos = 0
        self._schemas: dict[int, _Schema] = {}
        self._channels: dict[int, _Channel] = {}
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._chunk = bytearray()
        self._entries: list[tuple[int, int, int]] = []  # channel, log time, offset in chunk
        self._flush_at_ns = 0
        self._last_flushed_ns = 0
        self._chunk_start_ns = 0
        self._chunk_end_ns = 0
        self._chunk_opened_wall = 0.0
        self._flushed_through_ns: int | None = None
        self._closed = False
        self._emit(MCAP_MAGIC)
        self._emit(_record(OP_HEADER, _prefixed("ros2") + _prefixed(LIBRARY)))
        self._file.flush()

    # -- low level

    def _emit(self, b: bytes | memoryview) -> None:
        self._file.write(b)
        self._pos += len(b)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran."""
        return self._closed

    @property
    def message_counts(self) -> dict[int, int]:
        """Messages written per channel id (including the open chunk)."""
        counts = dict(self._counts)
        for cid, _t, _o in self._entries:
            counts[cid] += 1
        return counts

    @property
    def pending_messages(self) -> int:
        """Messages in the open chunk, not yet in the file."""
        return len(self._entries)

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema; returns its id (written and flushed at once)."""
        self._check_open()
        sid = len(self._schemas) + 1
        s = _Schema(sid, name, encoding, data)
        self._schemas[sid] = s
        self._emit(_schema_record(s))
        self._file.flush()
        return sid

    def add_channel(
        self, topic: str, schema_id: int, encoding: str, metadata: dict[str, str]
    ) -> int:
        """Add a channel; returns its id (written and flushed at once)."""
        self._check_open()
        if schema_id not in self._schemas:
            raise BagError(f"channel {topic}: unknown schema id {schema_id}")
        cid = len(self._channels) + 1
        c = _Channel(cid, schema_id, topic, encoding, dict(metadata))
        self._channels[cid] = c
        self._counts[cid] = 0
        self._emit(_channel_record(c))
        self._file.flush()
        return cid

    def write(
        self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int | None = None
    ) -> None:
        """Append one message to the open chunk (the hot path).

        Args:
            channel_id: From :meth:`add_channel`.
            log_time_ns: Log time (ns, >= 0).
            data: Serialized message.
            publish_time_ns: Publish time (ns); defaults to the log time.
        """
        chunk = self._chunk
        if not chunk:
            self._open_chunk(log_time_ns)
        self._entries.append((channel_id, log_time_ns, len(chunk)))
        chunk += _MSG_HEAD.pack(
            OP_MESSAGE,
            22 + len(data),
            channel_id,
            0,
            log_time_ns,
            log_time_ns if publish_time_ns is None else publish_time_ns,
        )
        chunk += data
        if len(chunk) >= self._chunk_size or log_time_ns >= self._flush_at_ns:
            self.flush()

    def _open_chunk(self, log_time_ns: int) -> None:
        self._chunk_opened_wall = time.monotonic()
        if self._flushed_through_ns is None:
            self._flushed_through_ns = log_time_ns
        self._flush_at_ns = max(self._flushed_through_ns, log_time_ns) + self._flush_period_ns

    @property
    def last_log_time_ns(self) -> int:
        """Log time of the last message written (ns); 0 before the first."""
        if self._entries:
            return self._entries[-1][1]
        return self._last_flushed_ns

    def flush(self) -> None:
        """Close the open chunk (if any), write its message indexes and flush the file."""
        self._check_open()
        if self._chunk:
            self._write_chunk()
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def flush_if_older(self, wall_period_s: float) -> bool:
        """Flush when the open chunk holds messages older than ``wall_period_s`` (wall s)."""
        if self._closed or not self._chunk:
            return False
        if time.monotonic() - self._chunk_opened_wall < wall_period_s:
            return False
        self.flush()
        return True

    def _write_chunk(self) -> None:
        entries = self._entries
        per_channel: dict[int, list[int]] = {}
        start_ns = end_ns = entries[0][1]
        for cid, t, off in entries:
            idx = per_channel.get(cid)
            if idx is None:
                idx = per_channel[cid] = []
            idx.append(t)
            idx.append(off)
            if t < start_ns:
                start_ns = t
            elif t > end_ns:
                end_ns = t
        for cid, idx in per_channel.items():
            self._counts[cid] += len(idx) // 2
        self._chunk_start_ns = start_ns
        self._chunk_end_ns = end_ns
        data = memoryview(self._chunk)  # no copy: the bytearray is replaced below
        compressed = self._compress(data)
        chunk_start = self._pos
        body = (
            _U64.pack(self._chunk_start_ns)
            + _U64.pack(self._chunk_end_ns)
            + _U64.pack(len(data))
            + _U32.pack(zlib.crc32(data))
            + _prefixed(self._compression)
            + _U64.pack(len(compressed))
        )
        self._emit(_REC.pack(OP_CHUNK, len(body) + len(compressed)) + body)
        self._emit(compressed)
        chunk_length = self._pos - chunk_start
        index_offsets: list[tuple[int, int]] = []
        index_start = self._pos
        for cid, pairs_list in sorted(per_channel.items()):
            index_offsets.append((cid, self._pos))
            pairs = struct.pack(f"<{len(pairs_list)}Q", *pairs_list)
            self._emit(_record(OP_MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(len(pairs)) + pairs))
        index_length = self._pos - index_start
        offsets = b"".join(_U16.pack(c) + _U64.pack(o) for c, o in index_offsets)
        self._chunk_indexes.append(
            _record(
                OP_CHUNK_INDEX,
                _U64.pack(self._chunk_start_ns)
                + _U64.pack(self._chunk_end_ns)
                + _U64.pack(chunk_start)
                + _U64.pack(chunk_length)
                + _U32.pack(len(offsets))
                + offsets
                + _U64.pack(index_length)
                + _prefixed(self._compression)
                + _U64.pack(len(compressed))
                + _U64.pack(len(data)),
            )
        )
        if self._start_ns is None or self._chunk_start_ns < self._start_ns:
            self._start_ns = self._chunk_start_ns
        self._end_ns = max(self._end_ns, self._chunk_end_ns)
        self._flushed_through_ns = max(self._flushed_through_ns or 0, end_ns)
        self._last_flushed_ns = entries[-1][1]
        data.release()
        self._chunk = bytearray()
        self._entries = []

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (e.g. rosbag2's ``serialized_metadata``)."""
        self._check_open()
        self.flush()
        offset = self._pos
        rec = _record(OP_METADATA, _prefixed(name) + _string_map(data))
        self._emit(rec)
        self._metadata_indexes.append(
            _record(OP_METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(rec)) + _prefixed(name))
        )
        self._file.flush()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file. Idempotent."""
        if self._closed:
            return
        self.flush()
        self._emit(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = self._pos
        groups: list[tuple[int, bytes]] = []
        groups.append((OP_SCHEMA, b"".join(_schema_record(s) for s in self._schemas.values())))
        groups.append((OP_CHANNEL, b"".join(_channel_record(c) for c in self._channels.values())))
        counts = b"".join(_U16.pack(c) + _U64.pack(n) for c, n in self._counts.items())
        stats = _record(
            OP_STATISTICS,
            _U64.pack(sum(self._counts.values()))
            + _U16.pack(len(self._schemas))
            + _U32.pack(len(self._channels))
            + _U32.pack(0)
            + _U32.pack(len(self._metadata_indexes))
            + _U32.pack(len(self._chunk_indexes))
            + _U64.pack(self._start_ns or 0)
            + _U64.pack(self._end_ns)
            + _U32.pack(len(counts))
            + counts,
        )
        groups.append((OP_STATISTICS, stats))
        groups.append((OP_CHUNK_INDEX, b"".join(self._chunk_indexes)))
        groups.append((OP_METADATA_INDEX, b"".join(self._metadata_indexes)))
        summary = bytearray()
        offsets = bytearray()
        for opcode, blob in groups:
            if not blob:
                continue
            offsets += _record(
                OP_SUMMARY_OFFSET,
                bytes([opcode]) + _U64.pack(summary_start + len(summary)) + _U64.pack(len(blob)),
            )
            summary += blob
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = (
            _REC.pack(OP_FOOTER, 20) + _U64.pack(summary_start) + _U64.pack(summary_offset_start)
        )
        crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
        self._emit(bytes(summary))
        self._emit(footer_head + _U32.pack(crc))
        self._emit(MCAP_MAGIC)
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._file.close()
        self._closed = True

    def abort(self) -> None:
        """Flush what is written and close the file without a summary (as a crash would)."""
        if self._closed:
            return
        self.flush()
        self._file.close()
        self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path} is closed")


def qos_profile_dict(
    history: str = "keep_last",
    depth: int = 1000,
    reliability: str = "reliable",
    durability: str = "transient_local",
    deadline_ns: int = 0,
    lifespan_ns: int = 0,
    liveliness: str = "system_default",
    liveliness_lease_duration_ns: int = 0,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One QoS profile in rosbag2's metadata v9 form (policy names, durations as sec/nsec)."""

    def t(ns: int) -> dict[str, int]:
        ns = min(max(int(ns), 0), DURATION_INFINITE_NS)
        return {"sec": ns // NS_PER_S, "nsec": ns % NS_PER_S}

    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": t(deadline_ns),
        "lifespan": t(lifespan_ns),
        "liveliness": liveliness,
        "liveliness_lease_duration": t(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def _dump_yaml(obj: Any) -> str:
    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False, width=4096)


def _load_qos(text: str) -> tuple[dict[str, Any], ...]:
    if not text.strip():
        return ()
    loaded = yaml.safe_load(text)
    if not isinstance(loaded, list):
        return ()
    return tuple(x for x in loaded if isinstance(x, dict))


def bag_metadata(
    topics: Sequence[TopicInfo],
    start_ns: int,
    end_ns: int,
    relative_file: str,
    compression: str = "",
    custom_data: dict[str, str] | None = None,
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of ``metadata.yaml`` (version 9).

    Args:
        topics: Topics with their counts.
        start_ns: First log time (ns).
        end_ns: Last log time (ns).
        relative_file: The ``.mcap`` file's name inside the bag directory.
        compression: Chunk compression (``""``, ``zstd``, ``lz4``): storage-level, so rosbag2's
            ``compression_format``/``compression_mode`` stay empty either way.
        custom_data: Free key/value strings (``custom_data``).
    """
    del compression  # MCAP chunk compression is invisible to rosbag2's compression fields
    count = sum(t.message_count for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    return {
        "version": ROSBAG2_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msg_type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [dict(q) for q in t.offered_qos_profiles],
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [relative_file],
        "files": [
            {
                "path": relative_file,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }


def write_metadata_file(bag_dir: Path, info: dict[str, Any]) -> Path:
    """Write ``metadata.yaml`` atomically (temporary file, then rename); returns its path."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(_dump_yaml({"rosbag2_bagfile_information": info}), encoding="utf-8")
    tmp.replace(path)
    return path


@dataclass(frozen=True)
class StorageOptions:
    """How a bag is stored.

    Attributes:
        chunk_size: Uncompressed chunk size that closes a chunk (bytes).
        compression: Chunk compression: ``none`` (rosbag2's default), ``zstd`` or ``lz4``.
        flush_period_s: Sim-time span after which the open chunk is written and flushed (s);
            bounds what a crash can lose. At most 1 s.
        flush_wall_period_s: Wall-time age after which an open chunk is flushed anyway (s),
            for runs slower than real time or stalled.
        fsync: ``fsync`` after each flush (survives power loss too; slower).
    """

    chunk_size: int = 768 * 1024
    compression: str = "none"
    flush_period_s: float = 0.5
    flush_wall_period_s: float = 1.0
    fsync: bool = False

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise BagError(
                f"compression = {self.compression!r}: allowed are {', '.join(COMPRESSIONS)}"
            )
        if not 0.0 < self.flush_period_s <= 1.0:
            raise BagError(
                f"flush_period_s = {self.flush_period_s} s: allowed (0, 1] s (crash safety "
                "promises at most one second of sim time lost)"
            )
        if not 0.0 < self.flush_wall_period_s <= 60.0:
            raise BagError(f"flush_wall_period_s = {self.flush_wall_period_s} s: allowed (0, 60]")
        if self.chunk_size < 1024:
            raise BagError(f"chunk_size = {self.chunk_size} B: allowed >= 1024 B")


class BagWriter:
    """Writes a rosbag2 MCAP bag directory: ``<dir>/<dir name>_0.mcap`` and ``metadata.yaml``.

    Use as a context manager or call :meth:`close`. ``metadata.yaml`` is written by
    :meth:`close`; after a crash, :func:`recover_bag` rebuilds it.

    Args:
        bag_dir: The bag directory; it must not exist or be empty.
        options: Storage options.
        custom_data: Strings for ``custom_data`` in the metadata.

    Raises:
        BagError: the directory exists and is not empty, or cannot be created.
    """

    def __init__(
        self,
        bag_dir: Path | str,
        options: StorageOptions | None = None,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        self.path = Path(bag_dir)
        self.options = options or StorageOptions()
        self.custom_data = dict(custom_data or {})
        if self.path.exists():
            if not self.path.is_dir():
                raise BagError(f"cannot record into {self.path}: it is a file")
            if any(self.path.iterdir()):
                raise BagError(
                    f"cannot record into {self.path}: the directory exists and is not empty "
                    "(bags are never overwritten; pick a new name)"
                )
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"cannot create bag directory {self.path}: {exc}") from exc
        name = self.path.resolve().name or "bag"
        self.mcap_path = self.path / f"{name}_0.mcap"
        self._mcap = McapFileWriter(
            self.mcap_path,
            chunk_size=self.options.chunk_size,
            compression=self.options.compression,
            flush_period_ns=round(self.options.flush_period_s * NS_PER_S),
            fsync=self.options.fsync,
        )
        self._schemas: dict[str, int] = {}
        self._topics: dict[int, TopicInfo] = {}
        self._channel_by_topic: dict[str, int] = {}

    def add_topic(
        self,
        name: str,
        msg_type: str,
        offered_qos_profiles: Sequence[dict[str, Any]] = (),
        msgdef: str | None = None,
        type_hash: str | None = None,
    ) -> int:
        """Register a topic (schema + channel); returns the channel id to :meth:`write` to.

        Args:
            name: Topic name.
            msg_type: ``package/msg/Type``.
            offered_qos_profiles: The publishers' QoS, rosbag2 v9 dicts.
            msgdef: Full ``ros2msg`` definition; generated from the type when None.
            type_hash: ``RIHS01_...``; generated from the type when None.

        Raises:
            BagError: the topic is already registered, or the type is unknown.
        """
        if name in self._channel_by_topic:
            raise BagError(f"topic {name} is already in the bag")
        if msgdef is None or type_hash is None:
            gen_def, gen_hash = message_definition(msg_type)
            msgdef = gen_def if msgdef is None else msgdef
            type_hash = gen_hash if type_hash is None else type_hash
        sid = self._schemas.get(msg_type)
        if sid is None:
            sid = self._mcap.add_schema(msg_type, "ros2msg", msgdef.encode())
            self._schemas[msg_type] = sid
        qos = tuple(dict(q) for q in offered_qos_profiles)
        cid = self._mcap.add_channel(
            name,
            sid,
            "cdr",
            {
                "offered_qos_profiles": _dump_yaml(list(qos)) if qos else "",
                "topic_type_hash": type_hash,
            },
        )
        self._topics[cid] = TopicInfo(name, msg_type, "cdr", qos, type_hash, 0)
        self._channel_by_topic[name] = cid
        return cid

    @property
    def mcap(self) -> McapFileWriter:
        """The ``.mcap`` writer (its ``write`` is the hot path a recorder binds to)."""
        return self._mcap

    def channel_of(self, topic: str) -> int | None:
        """The channel id of a registered topic, or None."""
        return self._channel_by_topic.get(topic)

    def write(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """Store one serialized message at a log time (ns)."""
        self._mcap.write(channel_id, log_time_ns, data)

    def flush(self) -> None:
        """Write the open chunk to the file now."""
        self._mcap.flush()

    def flush_if_older(self) -> bool:
        """Flush when the open chunk is older than ``options.flush_wall_period_s``."""
        return self._mcap.flush_if_older(self.options.flush_wall_period_s)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written per topic."""
        counts = self._mcap.message_counts
        return {t.name: counts.get(cid, 0) for cid, t in self._topics.items()}

    @property
    def closed(self) -> bool:
        """True once closed."""
        return self._mcap.closed

    def topics(self) -> list[TopicInfo]:
        """The registered topics with their current counts."""
        counts = self._mcap.message_counts
        return [
            TopicInfo(
                t.name,
                t.msg_type,
                t.serialization_format,
                t.offered_qos_profiles,
                t.type_description_hash,
                counts.get(cid, 0),
            )
            for cid, t in self._topics.items()
        ]

    def close(self) -> Path:
        """Finish the ``.mcap`` (summary, rosbag2 metadata record) and write ``metadata.yaml``.

        Returns:
            The bag directory. Idempotent.
        """
        if self._mcap.closed:
            return self.path
        self._mcap.flush()
        start = self._mcap._start_ns or 0
        end = self._mcap._end_ns
        info = bag_metadata(
            self.topics(),
            start,
            end,
            self.mcap_path.name,
            self.options.compression,
            self.custom_data,
        )
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(info)})
        self._mcap.close()
        write_metadata_file(self.path, info)
        return self.path

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


# --------------------------------------------------------------------------- reader


@dataclass
class _Index:
    schemas: dict[int, _Schema] = field(default_factory=dict)
    channels: dict[int, _Channel] = field(default_factory=dict)
    chunks: list[_ChunkRef] = field(default_factory=list)
    loose: list[tuple[int, int, int, int, bytes]] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int = 0
    complete: bool = False
    problems: list[str] = field(default_factory=list)
    good_end: int = 8  # byte offset after the last record read whole


def _fmt_t(ns: int) -> str:
    return f"{ns / NS_PER_S:.3f} s"


def _parse_chunk(body: memoryview | bytes) -> tuple[int, int, bytes]:
    """Chunk body -> (start_ns, end_ns, uncompressed records); raises ValueError if corrupt."""
    c = _Cursor(body)
    start = c.u64()
    end = c.u64()
    size = c.u64()
    crc = c.u32()
    comp = c.string()
    length = c.u64()
    raw = c.raw(length)
    data = _decompress(comp, raw, size)
    if len(data) != size:
        raise ValueError(f"chunk holds {len(data)} bytes, its header says {size}")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("CRC mismatch")
    return start, end, data


def _iter_records(data: bytes) -> Iterator[tuple[int, memoryview]]:
    mv = memoryview(data)
    pos = 0
    n = len(data)
    while pos < n:
        if n - pos < 9:
            raise ValueError(f"{n - pos} stray bytes at the end of a chunk")
        opcode, length = _REC.unpack_from(mv, pos)
        pos += 9
        if pos + length > n:
            raise ValueError("a record overruns its chunk")
        yield opcode, mv[pos : pos + length]
        pos += length


_RawMessage = tuple[int, int, int, int, bytes]  # channel, sequence, log ns, publish ns, data


def _chunk_messages(data: bytes) -> Iterator[_RawMessage | _Schema | _Channel]:
    """Records of an uncompressed chunk: messages as (channel, seq, log, publish, data)."""
    for opcode, body in _iter_records(data):
        if opcode == OP_MESSAGE:
            cid, seq, log, pub = _MSG_FIELDS.unpack_from(body, 0)
            yield cid, seq, log, pub, bytes(body[22:])
        elif opcode == OP_SCHEMA:
            yield _parse_schema(body)
        elif opcode == OP_CHANNEL:
            yield _parse_channel(body)


def _read_summary(f: BinaryIO, size: int) -> _Index | None:
    """The index from a complete file's summary, or None when there is no usable summary."""
    if size < len(MCAP_MAGIC) * 2 + _FOOTER_SIZE:
        return None
    f.seek(size - len(MCAP_MAGIC))
    if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return None
    f.seek(size - len(MCAP_MAGIC) - _FOOTER_SIZE)
    foot = f.read(_FOOTER_SIZE)
    opcode, length = _REC.unpack_from(foot, 0)
    if opcode != OP_FOOTER or length != 20:
        return None
    summary_start, _offsets_start = struct.unpack_from("<QQ", foot, 9)
    if summary_start == 0 or summary_start >= size:
        return None
    f.seek(summary_start)
    blob = f.read(size - len(MCAP_MAGIC) - _FOOTER_SIZE - summary_start)
    idx = _Index(complete=True, good_end=summary_start)
    have_stats = False
    try:
        for op, body in _iter_records(blob):
            if op == OP_SCHEMA:
                s = _parse_schema(body)
                idx.schemas[s.id] = s
            elif op == OP_CHANNEL:
                ch = _parse_channel(body)
                idx.channels[ch.id] = ch
            elif op == OP_CHUNK_INDEX:
                c = _Cursor(body)
                start, end, offset = c.u64(), c.u64(), c.u64()
                idx.chunks.append(_ChunkRef(offset, start, end))
            elif op == OP_STATISTICS:
                c = _Cursor(body)
                c.u64()
                c.u16()
                c.u32()
                c.u32()
                c.u32()
                c.u32()
                start, end = c.u64(), c.u64()
                n = c.u32()
                stop = c.pos + n
                while c.pos < stop:
                    cid = c.u16()
                    idx.counts[cid] = c.u64()
                idx.start_ns, idx.end_ns = start, end
                have_stats = True
    except (ValueError, struct.error, UnicodeDecodeError):
        return None
    total = sum(n for n in idx.counts.values())
    if not have_stats or (total > 0 and not idx.chunks):
        return None  # a summary we cannot trust to list the messages: scan instead
    if not idx.counts:
        idx.start_ns = None
    return idx


def _scan(f: BinaryIO, size: int, path: Path) -> _Index:
    """Read a file record by record, keeping everything readable (truncated or damaged)."""
    idx = _Index()
    f.seek(len(MCAP_MAGIC))
    pos = len(MCAP_MAGIC)
    saw_data_end = False
    while pos < size:
        if size - pos < 9:
            idx.problems.append(
                f"{path.name} ends {size - pos} bytes into a record header at byte {pos}: "
                "the file was cut while being written"
            )
            break
        f.seek(pos)
        opcode, length = _REC.unpack(f.read(9))
        name = _OPCODE_NAMES.get(opcode)
        if name is None:
            idx.problems.append(
                f"{path.name} has unreadable data at byte {pos} (unknown record type "
                f"0x{opcode:02x}): the remaining {size - pos} bytes are lost"
            )
            break
        if pos + 9 + length > size:
            idx.problems.append(
                f"{path.name} is cut inside a {name} record at byte {pos} "
                f"({size - pos - 9} of its {length} bytes are there): the file was not closed "
                f"(the recorder was killed?); the last {size - pos} bytes are lost"
            )
            break
        body = f.read(length)
        if opcode == OP_CHUNK:
            try:
                start, end, data = _parse_chunk(body)
                n = 0
                for item in _chunk_messages(data):
                    if isinstance(item, _Schema):
                        idx.schemas[item.id] = item
                    elif isinstance(item, _Channel):
                        idx.channels[item.id] = item
                    else:
                        n += 1
                        idx.counts[item[0]] = idx.counts.get(item[0], 0) + 1
                        t = item[2]
                        idx.start_ns = t if idx.start_ns is None else min(idx.start_ns, t)
                        idx.end_ns = max(idx.end_ns, t)
                idx.chunks.append(_ChunkRef(pos, start, end, n))
            except Exception as exc:  # any decoding failure means a damaged chunk
                try:
                    s, e = struct.unpack_from("<QQ", body, 0)
                    span = f" (messages from {_fmt_t(s)} to {_fmt_t(e)})"
                except struct.error:
                    span = ""
                idx.problems.append(
                    f"{path.name}: the chunk at byte {pos}{span} is damaged ({exc}); "
                    "its messages are lost"
                )
        elif opcode == OP_SCHEMA:
            s_ = _parse_schema(body)
            idx.schemas[s_.id] = s_
        elif opcode == OP_CHANNEL:
            ch = _parse_channel(body)
            idx.channels[ch.id] = ch
        elif opcode == OP_MESSAGE:
            cid, seq, log, pub = _MSG_FIELDS.unpack_from(body, 0)
            idx.loose.append((cid, seq, log, pub, bytes(body[22:])))
            idx.counts[cid] = idx.counts.get(cid, 0) + 1
            idx.start_ns = log if idx.start_ns is None else min(idx.start_ns, log)
            idx.end_ns = max(idx.end_ns, log)
        elif opcode == OP_DATA_END:
            saw_data_end = True
            pos += 9 + length
            idx.good_end = pos
            break
        pos += 9 + length
        idx.good_end = pos
    if not saw_data_end and not idx.problems:
        idx.problems.append(
            f"{path.name} has no summary or footer (the recorder did not close it): "
            "all of its records were read"
        )
    return idx


class BagReader:
    """Reads a bag directory (or a bare ``.mcap`` file), complete or damaged.

    A complete file is read through its summary. A file without one (the recorder was
    killed) or with damaged records is read record by record up to where it breaks; what
    could not be read is listed in :attr:`problems`, and everything before it is available.

    Args:
        path: A bag directory or an ``.mcap`` file.

    Raises:
        BagError: nothing at the path, no ``.mcap`` in the directory, several ``.mcap``
            files (split bags are not supported), or a file that is not MCAP at all.
    """

    def __init__(self, path: Path | str) -> None:
        p = Path(path)
        if not p.exists():
            raise BagError(f"no bag at {p}: the path does not exist")
        if p.is_dir():
            files = sorted(x for x in p.iterdir() if x.suffix == ".mcap" and x.is_file())
            if not files:
                raise BagError(f"{p} is not an MCAP bag: there is no .mcap file in it")
            if len(files) > 1:
                raise BagError(
                    f"{p} holds several .mcap files ({', '.join(x.name for x in files)}): "
                    "split bags are not supported"
                )
            self.path = p
            self.mcap_path = files[0]
        else:
            self.path = p.parent
            self.mcap_path = p
        self.problems: list[str] = []
        self.metadata: dict[str, Any] | None = None
        size = self.mcap_path.stat().st_size
        if size == 0:
            raise BagError(f"{self.mcap_path} is empty: nothing was ever written to it")
        self._file: BinaryIO = open(self.mcap_path, "rb")  # noqa: SIM115 (closed in close())
        try:
            magic = self._file.read(len(MCAP_MAGIC))
            if magic != MCAP_MAGIC[: len(magic)] or len(magic) < len(MCAP_MAGIC):
                if magic == MCAP_MAGIC[: len(magic)]:
                    raise BagError(f"{self.mcap_path} is cut short ({size} bytes): no data")
                raise BagError(
                    f"{self.mcap_path} is not an MCAP file: it starts with {magic!r}, "
                    f"not {MCAP_MAGIC!r}"
                )
            idx = _read_summary(self._file, size)
            if idx is None:
                idx = _scan(self._file, size, self.mcap_path)
        except BagError:
            self._file.close()
            raise
        except (OSError, ValueError, struct.error) as exc:
            self._file.close()
            raise BagError(f"cannot read {self.mcap_path}: {exc}") from exc
        self._idx = idx
        self.problems.extend(idx.problems)
        self._read_metadata_file(p)
        self.topics: dict[str, TopicInfo] = self._topics()
        self._channel_topic = {cid: ch.topic for cid, ch in idx.channels.items()}
        orphans = sorted(set(idx.counts) - set(idx.channels))
        if orphans:
            n = sum(idx.counts[c] for c in orphans)
            self.problems.append(
                f"{n} messages on channels {orphans} whose definition was lost are skipped"
            )

    @property
    def complete(self) -> bool:
        """True when the file was closed properly (it has a summary and a footer)."""
        return self._idx.complete

    @property
    def start_ns(self) -> int:
        """First log time (ns); 0 for an empty bag."""
        return self._idx.start_ns or 0

    @property
    def end_ns(self) -> int:
        """Last log time (ns); 0 for an empty bag."""
        return self._idx.end_ns if self._idx.start_ns is not None else 0

    @property
    def message_count(self) -> int:
        """Messages readable in the bag."""
        return sum(t.message_count for t in self.topics.values())

    def _read_metadata_file(self, given: Path) -> None:
        meta = self.path / METADATA_FILE
        if not meta.exists():
            if given.is_dir():
                self.problems.append(
                    f"{given} has no {METADATA_FILE} (the recorder did not close the bag); "
                    "`record --recover` writes it"
                )
            return
        try:
            loaded = yaml.safe_load(meta.read_text(encoding="utf-8"))
            info = loaded["rosbag2_bagfile_information"]
            if not isinstance(info, dict):
                raise TypeError("not a mapping")
            self.metadata = info
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            self.problems.append(f"{meta} is unreadable ({exc}); the .mcap is read without it")

    def _topics(self) -> dict[str, TopicInfo]:
        idx = self._idx
        meta_topics: dict[str, dict[str, Any]] = {}
        if self.metadata:
            for entry in self.metadata.get("topics_with_message_count") or []:
                tm = entry.get("topic_metadata", {}) if isinstance(entry, dict) else {}
                if "name" in tm:
                    meta_topics[tm["name"]] = tm
        out: dict[str, TopicInfo] = {}
        for cid, ch in sorted(idx.channels.items()):
            schema = idx.schemas.get(ch.schema_id)
            msg_type = schema.name if schema else ""
            qos_text = ch.metadata.get("offered_qos_profiles", "")
            try:
                qos = _load_qos(qos_text)
            except yaml.YAMLError:
                qos = ()
            tm = meta_topics.get(ch.topic, {})
            if not qos and isinstance(tm.get("offered_qos_profiles"), list):
                qos = tuple(tm["offered_qos_profiles"])
            type_hash = ch.metadata.get("topic_type_hash", "") or str(
                tm.get("type_description_hash", "")
            )
            count = idx.counts.get(cid, 0)
            prev = out.get(ch.topic)
            if prev is not None:
                count += prev.message_count
            out[ch.topic] = TopicInfo(ch.topic, msg_type, ch.encoding, qos, type_hash, count)
        return out

    def check_topics(self, names: Iterable[str]) -> list[str]:
        """Validate a topic filter against the bag.

        Returns:
            The names, in the given order, duplicates removed.

        Raises:
            BagError: a name is not in the bag; the message lists the bag's topics.
        """
        wanted = list(dict.fromkeys(n.strip() for n in names if n.strip()))
        unknown = [n for n in wanted if n not in self.topics]
        if unknown:
            have = ", ".join(sorted(self.topics)) or "(none)"
            raise BagError(
                f"topic{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} not in bag "
                f"{self.path}; it has: {have}"
            )
        return wanted

    def messages(
        self,
        topics: Iterable[str] | None = None,
        on_problem: Callable[[str], None] | None = None,
    ) -> Iterator[BagMessage]:
        """The messages in log-time order (file order among equal times).

        Args:
            topics: Only these topics (validated with :meth:`check_topics`); all when None.
            on_problem: Called with a description when a damaged chunk is skipped (it is
                also appended to :attr:`problems`).
        """
        wanted = None if topics is None else set(self.check_topics(topics))
        cids = {c for c, t in self._channel_topic.items() if wanted is None or t in wanted}
        heap: list[tuple[int, int, int, int, Any]] = []
        for ref in self._idx.chunks:
            heapq.heappush(heap, (ref.start_ns, 0, ref.offset, 0, ref))
        for i, (cid, seq, log, pub, data) in enumerate(self._idx.loose):
            if cid in cids:
                heapq.heappush(heap, (log, 1, -1, i, (cid, seq, log, pub, data)))
        while heap:
            _t, kind, offset, _i, item = heapq.heappop(heap)
            if kind == 0:
                for j, msg in enumerate(self._load_chunk(item, cids, on_problem)):
                    heapq.heappush(heap, (msg[2], 1, offset, j, msg))
                continue
            cid, seq, log, pub, data = item
            yield BagMessage(self._channel_topic[cid], log, pub, data, seq)

    def _load_chunk(
        self, ref: _ChunkRef, cids: set[int], on_problem: Callable[[str], None] | None
    ) -> list[tuple[int, int, int, int, bytes]]:
        try:
            self._file.seek(ref.offset)
            opcode, length = _REC.unpack(self._file.read(9))
            if opcode != OP_CHUNK:
                raise ValueError(f"no chunk record at byte {ref.offset}")
            _s, _e, data = _parse_chunk(self._file.read(length))
            return [m for m in _chunk_messages(data) if isinstance(m, tuple) and m[0] in cids]
        except Exception as exc:  # any decoding failure means a damaged chunk
            msg = (
                f"{self.mcap_path.name}: the chunk at byte {ref.offset} (messages from "
                f"{_fmt_t(ref.start_ns)} to {_fmt_t(ref.end_ns)}) is damaged ({exc}); "
                "its messages are lost"
            )
            if msg not in self.problems:
                self.problems.append(msg)
                if on_problem is not None:
                    on_problem(msg)
            return []

    def verify(self) -> list[str]:
        """Read every chunk once; returns the problems found (also in :attr:`problems`)."""
        before = len(self.problems)
        all_cids = set(self._channel_topic)
        for ref in self._idx.chunks:
            self._load_chunk(ref, all_cids, None)
        return self.problems[before:]

    def close(self) -> None:
        """Close the file."""
        self._file.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


# --------------------------------------------------------------------------- recovery


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover_bag` did.

    Attributes:
        bag: The bag directory.
        was_complete: The ``.mcap`` was already closed properly (only metadata rewritten).
        message_counts: Messages in the recovered bag, per topic.
        start_ns: First log time (ns).
        end_ns: Last log time (ns).
        problems: What was damaged or lost.
        damaged_copy: Where the original file was kept, when it was rewritten.
    """

    bag: Path
    was_complete: bool
    message_counts: dict[str, int]
    start_ns: int
    end_ns: int
    problems: tuple[str, ...]
    damaged_copy: Path | None

    def summary(self) -> str:
        """A few lines for the command line."""
        total = sum(self.message_counts.values())
        lines = [
            f"bag {self.bag}: "
            + ("already complete; metadata.yaml rewritten" if self.was_complete else "recovered"),
            f"  {total} messages from {_fmt_t(self.start_ns)} to {_fmt_t(self.end_ns)} (sim)",
        ]
        lines += [f"  {t}: {n}" for t, n in sorted(self.message_counts.items())]
        lines += [f"  lost: {p}" for p in self.problems]
        if self.damaged_copy is not None:
            lines.append(f"  the original file is kept as {self.damaged_copy}")
        return "\n".join(lines)


def recover_bag(path: Path | str) -> RecoveryReport:
    """Make a bag whole again after a crash: a valid ``.mcap`` and ``metadata.yaml``.

    A complete ``.mcap`` is kept and only ``metadata.yaml`` is (re)written from it. An
    incomplete or damaged one is rewritten with every readable message (same channels,
    times and bytes) and a full summary; the original is kept beside it as
    ``<name>.mcap.damaged``.

    Args:
        path: The bag directory.

    Returns:
        What was recovered and what was lost.

    Raises:
        BagError: not a bag, or nothing readable in it.
    """
    bag_dir = Path(path)
    if bag_dir.is_file() and bag_dir.suffix == ".mcap":
        bag_dir = bag_dir.parent
    with BagReader(bag_dir) as reader:
        complete = reader.complete
        lost = [p for p in reader.problems if METADATA_FILE not in p]
        if complete:
            lost += reader.verify()
        mcap_path = reader.mcap_path
        idx = reader._idx
        if complete and not lost:
            topics = list(reader.topics.values())
            info = bag_metadata(topics, reader.start_ns, reader.end_ns, mcap_path.name)
            write_metadata_file(bag_dir, info)
            return RecoveryReport(
                bag_dir,
                True,
                {t.name: t.message_count for t in topics},
                reader.start_ns,
                reader.end_ns,
                (),
                None,
            )
        tmp = mcap_path.with_name(mcap_path.name + ".recovering")
        if tmp.exists():
            tmp.unlink()
        writer = McapFileWriter(tmp, flush_period_ns=NS_PER_S)
        schema_map: dict[int, int] = {}
        channel_map: dict[int, int] = {}
        for sid, s in sorted(idx.schemas.items()):
            schema_map[sid] = writer.add_schema(s.name, s.encoding, s.data)
        for cid, ch in sorted(idx.channels.items()):
            if ch.schema_id in schema_map:
                channel_map[cid] = writer.add_channel(
                    ch.topic, schema_map[ch.schema_id], ch.encoding, ch.metadata
                )
        counts: dict[str, int] = {}
        start: int | None = None
        end = 0
        for ref in idx.chunks:
            for m in reader._load_chunk(ref, set(channel_map), None):
                cid, _seq, log, pub, data = m
                writer.write(channel_map[cid], log, data, pub)
                topic = idx.channels[cid].topic
                counts[topic] = counts.get(topic, 0) + 1
                start = log if start is None else min(start, log)
                end = max(end, log)
            writer.flush()
        for cid, _seq, log, pub, data in idx.loose:
            if cid in channel_map:
                writer.write(channel_map[cid], log, data, pub)
                topic = idx.channels[cid].topic
                counts[topic] = counts.get(topic, 0) + 1
                start = log if start is None else min(start, log)
                end = max(end, log)
        lost = [p for p in reader.problems if METADATA_FILE not in p]
        topics = [
            TopicInfo(
                t.name,
                t.msg_type,
                t.serialization_format,
                t.offered_qos_profiles,
                t.type_description_hash,
                counts.get(t.name, 0),
            )
            for t in reader.topics.values()
        ]
    info = bag_metadata(topics, start or 0, end, mcap_path.name)
    writer.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(info)})
    writer.close()
    damaged = mcap_path.with_name(mcap_path.name + ".damaged")
    n = 1
    while damaged.exists():
        damaged = mcap_path.with_name(f"{mcap_path.name}.damaged.{n}")
        n += 1
    mcap_path.replace(damaged)
    tmp.replace(mcap_path)
    write_metadata_file(bag_dir, info)
    return RecoveryReport(bag_dir, False, counts, start or 0, end, tuple(lost), damaged)


def default_bag_name(now: float | None = None) -> str:
    """rosbag2's default bag directory name, ``rosbag2_YYYY_MM_DD-HH_MM_SS``."""
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S", time.localtime(now))


_TOPIC_RE = re.compile(r"^/[A-Za-z0-9_/~{}]*$")


def parse_topic_list(text: str | Sequence[str]) -> list[str]:
    """Split ``/a,/b`` (or a list of such strings) into topic names; reject bad names.

    Raises:
        BagError: a name that is not an absolute ROS topic name.
    """
    parts = [text] if isinstance(text, str) else list(text)
    names: list[str] = []
    for part in parts:
        for raw in part.split(","):
            name = raw.strip()
            if not name:
                continue
            if not _TOPIC_RE.match(name):
                raise BagError(
                    f"{name!r} is not a topic name: give absolute names such as /road/profile"
                )
            names.append(name)
    return list(dict.fromkeys(names))
