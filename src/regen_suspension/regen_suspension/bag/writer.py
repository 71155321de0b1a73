"""Writing bags with the ``mcap`` library's :class:`~mcap.writer.Writer`.

The crash-safety policy is ours, the format the library's: :class:`McapFileWriter` calls
``Writer.flush()`` (which finishes the chunk in progress and flushes the stream) once the
open chunk's messages span ``flush_period_ns`` of *sim* time (log time), and when asked
(``flush_if_older`` for a wall-time bound). A writer killed with SIGKILL thus leaves a file
whose every chunk but the open one is whole; :func:`~regen_suspension.bag.recover_bag` makes
it a complete bag again. The library writes a schema or channel into the chunk of the next
message and repeats them all in the summary.

A write that fails (a full disk, an I/O error) raises :class:`BagWriteError`; the file is
cut back to its last whole flush, and :meth:`BagWriter.salvage` closes it there (summary and
``metadata.yaml`` in the room the cut freed) or says what is left to do.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import struct
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, BinaryIO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from regen_suspension.bag.rosbag2 import (
    COMPRESSIONS,
    NS_PER_S,
    PROFILE,
    BagError,
    Closing,
    TopicInfo,
    bag_file_name,
    bag_metadata,
    channel_metadata,
    fmt_time,
    message_definition,
    serialized_metadata,
    write_metadata_file,
)

LIBRARY = f"regen_suspension record ({LIBRARY_IDENTIFIER})"
_COMPRESSION = {
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}
_NO_TIME = 2**64


class BagWriteError(BagError):
    """Writing a bag failed (a full disk, an I/O error); the message says what is kept.

    Attributes:
        kept_bytes: The file is whole up to this offset (its last successful flush).
    """

    def __init__(self, message: str, kept_bytes: int = 0) -> None:
        super().__init__(message)
        self.kept_bytes = kept_bytes


AddMessage = Callable[[int, int, bytes, int, int], None]
"""``Writer.add_message``'s signature, positionally: channel, log time, data, publish time,
sequence."""

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, times
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIXED = 22  # the record's bytes before the data: channel, sequence, two times


class _PackedMessageIndex(MessageIndex):
    """A chunk's message index for one channel, its record packed in one ``struct`` call.

    ``MessageIndex.write`` writes each entry's two numbers one call at a time: a third of
    the writer's time at the graph's chunks (a hundred messages each). The same bytes.
    """

    def write(self, stream: RecordBuilder) -> None:
        n = len(self.records)
        stream.write(
            struct.pack(
                f"<BQHI{2 * n}Q",
                Opcode.MESSAGE_INDEX,
                6 + 16 * n,
                self.channel_id,
                16 * n,
                *itertools.chain.from_iterable(self.records),
            )
        )


def fast_add_message(writer: Writer, chunk_size: int) -> AddMessage | None:
    """``writer.add_message`` without its per-message objects: the same bytes, a third the time.

    The library's ``add_message`` builds a :class:`mcap.records.Message` and writes it
    through a record builder field by field (about 4 us a message here, more than the rest
    of the recorder's path together; ``benchmark bag``). This packs the message record in
    one ``struct`` call into the library writer's open chunk and keeps the writer's own
    statistics, chunk times and message index as ``add_message`` does (mcap 1.6.0's
    ``Writer`` and ``ChunkBuilder``; the index's records packed in one call too, by
    :class:`_PackedMessageIndex`); chunks, chunk indexes, CRCs and the summary stay the
    library's. The files are byte for byte those of ``add_message``
    (tests/unit/test_bag_writer_fast.py).

    Returns:
        The fast ``add_message``, or None when ``writer`` is not the layout this was built
        on (another mcap version, or a writer without chunks): then use ``add_message``.
    """
    try:
        stats = writer._Writer__statistics  # type: ignore[attr-defined]
        builder = writer._Writer__chunk_builder  # type: ignore[attr-defined]
        finalize = writer._Writer__maybe_finalize_chunk  # type: ignore[attr-defined]
        _ = (builder.record_writer._buffer, builder.num_messages, builder.message_start_time)
        _ = (builder.message_end_time, stats.message_count, stats.message_start_time)
        _ = stats.message_end_time
    except AttributeError:
        return None
    counts = stats.channel_message_counts
    indices = builder.message_indices
    if not isinstance(counts, defaultdict) or not isinstance(indices, dict):
        return None
    head = _MESSAGE_HEAD.pack

    def add(channel_id: int, log_time: int, data: bytes, publish_time: int, seq: int) -> None:
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:  # noqa: PLR1730 (cheaper than max)
            stats.message_end_time = log_time
        counts[channel_id] += 1
        stats.message_count += 1
        if builder.num_messages == 0 or log_time < builder.message_start_time:
            builder.message_start_time = log_time
        if log_time > builder.message_end_time:  # noqa: PLR1730
            builder.message_end_time = log_time
        index = indices.get(channel_id)
        if index is None:
            index = indices[channel_id] = _PackedMessageIndex(channel_id, [])
        buf = builder.record_writer._buffer  # (a new one after each chunk)
        index.records.append((log_time, buf.tell()))
        builder.num_messages += 1
        buf.write(
            head(
                _MESSAGE_OPCODE,
                _MESSAGE_FIXED + len(data),
                channel_id,
                seq,
                log_time,
                publish_time,
            )
        )
        buf.write(data)
        if buf.tell() > chunk_size:
            finalize()

    return add


class McapFileWriter:
    """A chunked ``.mcap`` writer (``ros2`` profile) that keeps the file readable after a kill.

    Messages collect in the library writer's open chunk, which is finished and flushed to
    the file when it reaches ``chunk_size`` bytes, when its messages span
    ``flush_period_ns`` of log time, and on :meth:`flush`. :meth:`close` writes the summary
    and the footer.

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
        if compression not in _COMPRESSION:
            raise BagError(
                f"unknown compression {compression!r}: allowed are {', '.join(COMPRESSIONS)}"
            )
        self.path = Path(path)
        try:
            self._file: BinaryIO = open(self.path, "xb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise BagError(f"cannot create {self.path}: {exc.strerror or exc}") from exc
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression]
        )
        self._add: AddMessage = (
            fast_add_message(self._writer, chunk_size) or self._writer.add_message
        )
        self._flush_period_ns = flush_period_ns
        self._fsync = fsync
        self._schemas: set[int] = set()
        self._counts: dict[int, int] = {}
        self._start_ns = _NO_TIME
        self._end_ns = 0
        self._last_ns = 0
        self._pending = 0
        self._flush_at_ns = 0
        self._flushed_through_ns: int | None = None
        self._chunk_opened_wall = 0.0
        self._good_end = 0
        self._closed = False
        self.failure: BagWriteError | None = None
        """Why writing stopped, after a failed write."""
        try:
            self._writer.start(PROFILE, LIBRARY)
            self._file.flush()
        except OSError as exc:
            raise self._fail(exc) from exc
        self._good_end = self._file.tell()

    # ------------------------------------------------------------------ state

    @property
    def closed(self) -> bool:
        """True once closed (by :meth:`close`, :meth:`abort` or a failed write)."""
        return self._closed

    @property
    def message_counts(self) -> dict[int, int]:
        """Messages written per channel id (including the open chunk)."""
        return dict(self._counts)

    @property
    def last_log_time_ns(self) -> int:
        """Log time of the last message written (ns); 0 before the first."""
        return self._last_ns

    @property
    def start_ns(self) -> int | None:
        """First log time (ns); None before the first message."""
        return None if self._start_ns == _NO_TIME else self._start_ns

    @property
    def end_ns(self) -> int:
        """Last log time (ns); 0 before the first message."""
        return self._end_ns

    @property
    def kept_bytes(self) -> int:
        """The file is whole up to this offset: the end of its last successful flush."""
        return self._good_end

    def _check_open(self) -> None:
        if self._closed:
            raise self.failure or BagError(f"{self.path} is closed")

    def _fail(self, exc: OSError) -> BagWriteError:
        """Stop writing after an OS error: the file keeps what its last flush wrote."""
        self._closed = True
        with contextlib.suppress(OSError):
            self._file.close()  # its buffer is lost (the raw file is closed even so)
        with contextlib.suppress(OSError):
            os.truncate(self.path, self._good_end)
        self.failure = BagWriteError(
            f"{exc.strerror or exc} writing {self.path}", kept_bytes=self._good_end
        )
        return self.failure

    # ------------------------------------------------------------------ writing

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema; returns its id (it reaches the file with the next chunk)."""
        self._check_open()
        sid = int(self._writer.register_schema(name, encoding, data))
        self._schemas.add(sid)
        return sid

    def add_channel(
        self, topic: str, schema_id: int, encoding: str, metadata: dict[str, str]
    ) -> int:
        """Add a channel; returns its id (it reaches the file with the next chunk)."""
        self._check_open()
        if schema_id not in self._schemas:
            raise BagError(f"channel {topic}: unknown schema id {schema_id}")
        cid = self._writer.register_channel(topic, encoding, schema_id, dict(metadata))
        self._counts[cid] = 0
        return cid

    def write(
        self,
        channel_id: int,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Append one message to the open chunk (:meth:`write_many` of one).

        Args:
            channel_id: From :meth:`add_channel`.
            log_time_ns: Log time (ns, >= 0).
            data: Serialized message.
            publish_time_ns: Publish time (ns); defaults to the log time.
            sequence: Per-channel sequence number (0: none).

        Raises:
            BagWriteError: the write failed (the file keeps what was flushed before).
            BagError: the writer is closed.
        """
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        self.write_many(((channel_id, log_time_ns, data, publish, sequence),))

    def write_many(self, messages: Sequence[tuple[int, int, bytes, int, int]]) -> None:
        """Append messages to the open chunk (the hot path), in order.

        Each is ``(channel_id, log_time_ns, data, publish_time_ns, sequence)``. A chunk
        is finished and flushed to the file once its messages span ``flush_period_ns`` of
        log time (and when it reaches ``chunk_size``).

        Raises:
            BagWriteError: a write failed (the file keeps what was flushed before).
            BagError: the writer is closed.
        """
        if self._closed:
            self._check_open()
        add, counts = self._add, self._counts
        for channel_id, t, data, publish, sequence in messages:
            if not self._pending:
                self._open_chunk(t)
            self._pending += 1
            counts[channel_id] += 1
            if t < self._start_ns:  # noqa: PLR1730 (the hot path: cheaper than min)
                self._start_ns = t
            if t > self._end_ns:  # noqa: PLR1730
                self._end_ns = t
            try:
                add(channel_id, t, data, publish, sequence)
            except OSError as exc:  # the library wrote a chunk that filled its size
                raise self._fail(exc) from exc
            if t >= self._flush_at_ns:
                self.flush()
        if messages:
            self._last_ns = messages[-1][1]

    def _open_chunk(self, log_time_ns: int) -> None:
        self._chunk_opened_wall = time.monotonic()
        if self._flushed_through_ns is None:
            self._flushed_through_ns = log_time_ns
        self._flush_at_ns = max(self._flushed_through_ns, log_time_ns) + self._flush_period_ns

    def flush(self) -> None:
        """Finish the open chunk (if any) and flush it to the file (``Writer.flush()``).

        Raises:
            BagWriteError: the write failed (the file keeps what was flushed before).
        """
        self._check_open()
        try:
            self._writer.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        except OSError as exc:
            raise self._fail(exc) from exc
        self._good_end = self._file.tell()
        if self._pending:
            self._flushed_through_ns = self._end_ns
            self._pending = 0

    def flush_if_older(self, wall_period_s: float) -> bool:
        """Flush when the open chunk holds messages older than ``wall_period_s`` (wall s)."""
        if self._closed or not self._pending:
            return False
        if time.monotonic() - self._chunk_opened_wall < wall_period_s:
            return False
        self.flush()
        return True

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (e.g. rosbag2's ``serialized_metadata``)."""
        self.flush()
        try:
            self._writer.add_metadata(name, data)
        except OSError as exc:
            raise self._fail(exc) from exc

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file. Idempotent.

        Raises:
            BagWriteError: the write failed (the file keeps what was flushed before).
        """
        if self._closed:
            if self.failure is not None:
                raise self.failure
            return
        try:
            self._writer.finish()
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
            self._file.close()
        except OSError as exc:
            raise self._fail(exc) from exc
        self._closed = True

    def abort(self) -> None:
        """Flush what is written and close the file without a summary (as a crash would)."""
        if self._closed:
            return
        self.flush()
        self._file.close()
        self._closed = True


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


def check_bag_dir(path: Path) -> None:
    """Refuse a bag directory that cannot be recorded into (it must not exist, or be empty).

    Raises:
        BagError: it is a file, or a directory that holds something.
    """
    if path.exists():
        if not path.is_dir():
            raise BagError(f"cannot record into {path}: it is a file")
        if any(path.iterdir()):
            raise BagError(
                f"cannot record into {path}: the directory exists and is not empty "
                "(bags are never overwritten; pick a new name)"
            )


class BagWriter(Closing):
    """Writes a rosbag2 MCAP bag directory: ``<dir>/<dir name>_0.mcap`` and ``metadata.yaml``.

    Use as a context manager or call :meth:`close`. ``metadata.yaml`` is written by
    :meth:`close`; after a crash, :func:`~regen_suspension.bag.recover_bag` rebuilds it.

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
        check_bag_dir(self.path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"cannot create bag directory {self.path}: {exc}") from exc
        self.mcap_path = self.path / bag_file_name(self.path)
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
        self._salvaged: str | None = None
        self._kept: dict[str, int] | None = None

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
        cid = self._mcap.add_channel(name, sid, "cdr", channel_metadata(qos, type_hash))
        self._topics[cid] = TopicInfo(name, msg_type, "cdr", qos, type_hash, 0)
        self._channel_by_topic[name] = cid
        return cid

    @property
    def mcap(self) -> McapFileWriter:
        """The ``.mcap`` writer (its ``write`` is the hot path a recorder binds to)."""
        return self._mcap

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
        """Messages written per topic (after a failed write: those the bag kept)."""
        if self._kept is not None:
            return dict(self._kept)
        counts = self._mcap.message_counts
        return {t.name: counts.get(cid, 0) for cid, t in self._topics.items()}

    @property
    def closed(self) -> bool:
        """True once closed (or given up after a failed write)."""
        return self._mcap.closed

    def topics(self) -> list[TopicInfo]:
        """The registered topics with their current counts."""
        counts = self.message_counts
        return [replace(t, message_count=counts.get(t.name, 0)) for t in self._topics.values()]

    def close(self) -> Path:
        """Finish the ``.mcap`` (summary, rosbag2 metadata record) and write ``metadata.yaml``.

        Returns:
            The bag directory. Idempotent.

        Raises:
            BagWriteError: writing failed, now or before; the bag is closed as far as it
                got (:meth:`salvage`) and the message says what it holds.
        """
        if self._mcap.failure is not None:
            raise BagWriteError(self.salvage(), self._mcap.kept_bytes)
        if self._mcap.closed:
            return self.path
        try:
            self._mcap.flush()
            info = bag_metadata(
                self.topics(),
                self._mcap.start_ns or 0,
                self._mcap.end_ns,
                self.mcap_path.name,
                self.custom_data,
            )
            self._mcap.add_metadata("rosbag2", serialized_metadata(info))
            self._mcap.close()
            write_metadata_file(self.path, info)
        except BagWriteError:
            raise BagWriteError(self.salvage(), self._mcap.kept_bytes) from None
        except OSError as exc:  # metadata.yaml
            raise BagWriteError(
                f"{exc.strerror or exc} writing {self.path}/metadata.yaml: the .mcap is "
                f"complete; `record --recover {self.path}` writes metadata.yaml"
            ) from exc
        return self.path

    def salvage(self) -> str:
        """After a failed write: close the bag as far as it got; one line on what it holds.

        The ``.mcap`` was cut back to its last whole flush; a summary is written there and
        ``metadata.yaml`` beside it. When even that does not fit, the file stays cut at
        that point (readable, and whole again with ``record --recover`` once there is
        room). Idempotent.
        """
        if self._salvaged is not None:
            return self._salvaged
        from regen_suspension.bag.recovery import close_in_place

        failure = self._mcap.failure
        stopped = fmt_time(self._mcap.last_log_time_ns)
        try:
            idx, topics, why = close_in_place(
                self.mcap_path, self._mcap.kept_bytes, self.custom_data
            )
        except OSError as exc:
            self._kept = {}
            self._salvaged = (
                f"{failure}: recording stopped at {stopped} sim time; the bag {self.path} "
                f"cannot be read back ({exc.strerror or exc})"
            )
            return self._salvaged
        self._kept = {t.name: t.message_count for t in topics}
        n = sum(self._kept.values())
        held = (
            f"{n} messages from {fmt_time(idx.start_ns)} to {fmt_time(idx.end_ns)} (sim)"
            if idx.start_ns is not None
            else "no messages"
        )
        state = (
            f"the bag {self.path} is closed with what reached the disk: {held}"
            if why is None
            else f"the bag {self.path} keeps {held} but could not be closed ({why}): free "
            f"some space, then `record --recover {self.path}`"
        )
        self._salvaged = f"{failure}: recording stopped at {stopped} sim time; {state}"
        self._mcap.failure = BagWriteError(self._salvaged, self._mcap.kept_bytes)
        return self._salvaged
