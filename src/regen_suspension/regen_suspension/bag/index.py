"""What an ``.mcap`` file holds and where: from its summary, or record by record.

:func:`read_summary` reads a closed file's summary (schemas, channels, statistics, chunk
indexes), after checking its CRC and that it points inside the file. When there is none
to trust (the recorder was killed, the file was cut, a bit flipped in the summary)
:func:`scan` reads the data section record by record with the library's
:class:`~mcap.stream_reader.StreamReader`, decoding and checking every chunk, up to where
the file ends or breaks. Either way the result is an :class:`Index`; what could not be
read is in its :attr:`Index.problems` and :attr:`Index.losses`.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Any

from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    Footer,
    Message,
    MessageIndex,
    Schema,
    Statistics,
)

from regen_suspension.bag.limits import (
    FOOTER_RECORD,
    MAGIC,
    OPCODE_NAMES,
    RECORD_HEAD,
    BoundedFile,
    RecordError,
    chunk_records,
    parse_records,
    read_record_at,
)
from regen_suspension.bag.rosbag2 import TopicInfo, fmt_time, load_qos, metadata_topics

USER_OPCODES = 0x80
"""Opcodes from here on are the application's own: readers skip them (MCAP spec)."""


@dataclass
class ChunkInfo:
    """Where a chunk is and what it holds.

    Attributes:
        offset: Byte offset of the chunk record.
        length: Length of the whole record (bytes, header included).
        start_ns: First log time in it (ns).
        end_ns: Last log time in it (ns).
        compression: ``""``, ``zstd`` or ``lz4``.
        compressed_size: Bytes of (compressed) record data.
        uncompressed_size: Bytes of records once decompressed.
        index_offsets: Offset of its message index record, per channel id.
        index_length: Bytes of its message index records.
        counts: Messages per channel id, when known (decoded, or from the message indexes).
    """

    offset: int
    length: int
    start_ns: int
    end_ns: int
    compression: str = ""
    compressed_size: int = 0
    uncompressed_size: int = 0
    index_offsets: dict[int, int] = field(default_factory=dict)
    index_length: int = 0
    counts: dict[int, int] | None = None

    @classmethod
    def of_index(cls, ci: ChunkIndex) -> ChunkInfo:
        """From a summary's chunk index."""
        return cls(
            ci.chunk_start_offset,
            ci.chunk_length,
            ci.message_start_time,
            ci.message_end_time,
            ci.compression,
            ci.compressed_size,
            ci.uncompressed_size,
            dict(ci.message_index_offsets),
            ci.message_index_length,
        )

    def chunk_index(self) -> ChunkIndex:
        """The chunk index record that describes this chunk in a summary."""
        return ChunkIndex(
            message_start_time=self.start_ns,
            message_end_time=self.end_ns,
            chunk_start_offset=self.offset,
            chunk_length=self.length,
            message_index_offsets=dict(self.index_offsets),
            message_index_length=self.index_length,
            compression=self.compression,
            compressed_size=self.compressed_size,
            uncompressed_size=self.uncompressed_size,
        )


@dataclass(frozen=True)
class Loss:
    """Messages that could not be read.

    Attributes:
        text: The problem, as a sentence for the user.
        messages: How many messages were lost (None when not known).
        start_ns: First log time of what was lost (ns; None when not known).
        end_ns: Last log time of what was lost (ns; None when not known).
    """

    text: str
    messages: int | None = None
    start_ns: int | None = None
    end_ns: int | None = None


def chunk_loss(file_name: str, info: ChunkInfo, reason: str) -> Loss:
    """The loss of one damaged chunk, with its time span and message count where known."""
    n = None if info.counts is None else sum(info.counts.values())
    span = ""
    if info.start_ns or info.end_ns:
        span = f" (messages from {fmt_time(info.start_ns)} to {fmt_time(info.end_ns)})"
    what = "its messages are lost" if n is None else f"its {n} messages are lost"
    return Loss(
        f"{file_name}: the chunk at byte {info.offset}{span} is damaged ({reason}); {what}",
        n,
        info.start_ns if span else None,
        info.end_ns if span else None,
    )


@dataclass
class Index:
    """The contents of an ``.mcap`` file.

    Attributes:
        schemas: By id.
        channels: By id.
        chunks: The readable chunks (summary: all it lists), in file order.
        loose: Messages outside chunks, in file order.
        counts: Readable messages per channel id.
        start_ns: First log time (ns); None when there are no messages.
        end_ns: Last log time (ns).
        complete: Read from a valid summary (the file was closed properly).
        problems: What is wrong with the file, one sentence each.
        losses: What could not be read, with counts and times where known.
        good_end: Offset after the last whole record of the data section.
    """

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunks: list[ChunkInfo] = field(default_factory=list)
    loose: list[Message] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int = 0
    complete: bool = False
    problems: list[str] = field(default_factory=list)
    losses: list[Loss] = field(default_factory=list)
    good_end: int = len(MAGIC)

    def lose(self, loss: Loss) -> None:
        """Record a loss (once) and its problem."""
        if loss.text not in self.problems:
            self.problems.append(loss.text)
            self.losses.append(loss)

    def add_messages(self, messages: list[Message]) -> dict[int, int]:
        """Count messages as readable; returns their count per channel."""
        counts: dict[int, int] = {}
        for m in messages:
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
            t = m.log_time
            self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
            self.end_ns = max(self.end_ns, t)
        for cid, n in counts.items():
            self.counts[cid] = self.counts.get(cid, 0) + n
        return counts


# --------------------------------------------------------------------------- summary


def read_summary(f: BoundedFile) -> tuple[Index | None, str | None]:
    """The index from a closed file's summary.

    Returns:
        (the index, None), or (None, why the summary cannot be trusted) when the file has
        one that is damaged, or (None, None) when it has none (it was not closed).
    """
    size = f.size
    if size < 2 * len(MAGIC) + FOOTER_RECORD or f.read_at(size - len(MAGIC), 8) != MAGIC:
        return None, None
    foot_pos = size - len(MAGIC) - FOOTER_RECORD
    try:
        footer = read_record_at(f, foot_pos, Opcode.FOOTER)
    except RecordError as exc:
        return None, f"its footer is damaged ({exc})"
    assert isinstance(footer, Footer)
    start = footer.summary_start
    if start == 0:
        return None, "it was closed without a summary"
    if not len(MAGIC) < start <= foot_pos:
        return None, f"its footer points to byte {start}, outside the file"
    blob = f.read_at(start, foot_pos + FOOTER_RECORD - start)
    if footer.summary_crc and zlib.crc32(blob[:-4]) != footer.summary_crc:
        return None, "its summary is damaged (CRC mismatch)"
    idx = Index(complete=True, good_end=start)
    stats: Statistics | None = None
    try:
        for rec in parse_records(blob):
            if isinstance(rec, Schema):
                idx.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                idx.channels[rec.id] = rec
            elif isinstance(rec, ChunkIndex):
                idx.chunks.append(ChunkInfo.of_index(rec))
            elif isinstance(rec, Statistics):
                stats = rec
    except RecordError as exc:
        return None, f"its summary does not parse ({exc})"
    if stats is None:
        return None, "its summary has no statistics"
    for c in idx.chunks:
        if not (len(MAGIC) <= c.offset and c.offset + c.length <= start):
            return None, f"its summary lists a chunk at byte {c.offset}, outside the data"
    if stats.message_count and not idx.chunks:
        return None, "its summary lists no chunks"
    idx.chunks.sort(key=lambda c: c.offset)
    idx.counts = dict(stats.channel_message_counts)
    if stats.message_count:
        idx.start_ns, idx.end_ns = stats.message_start_time, stats.message_end_time
    return idx, None


# --------------------------------------------------------------------------- scan


def _chunk_header_times(f: BoundedFile, pos: int) -> tuple[int, int]:
    """The (start, end) log times a chunk record's header claims; (0, 0) if unreadable."""
    body = f.read_at(pos + RECORD_HEAD, 16)
    if len(body) < 16:
        return 0, 0
    return int.from_bytes(body[:8], "little"), int.from_bytes(body[8:], "little")


def scan(f: BoundedFile, file_name: str) -> Index:
    """Read a file record by record, keeping everything readable (cut or damaged).

    Every chunk is decompressed and checked (size, CRC, records); a damaged one is a loss
    (its time span from its header, its count from the message indexes that follow it), and
    reading goes on after it. Reading stops where the file is cut, at data that is not a
    record, or at the end of the data section.
    """
    idx = Index()
    size = f.size
    pos = len(MAGIC)
    last: ChunkInfo | None = None  # the chunk the following message indexes belong to
    damaged: tuple[ChunkInfo, str] | None = None
    saw_data_end = False

    def settle_damaged() -> None:
        nonlocal damaged
        if damaged is not None:
            idx.lose(chunk_loss(file_name, *damaged))
            damaged = None

    while pos < size:
        head = f.head_at(pos)
        if head is None:
            settle_damaged()
            idx.lose(
                Loss(
                    f"{file_name} ends {size - pos} bytes into a record header at byte {pos}: "
                    "the file was cut while being written"
                )
            )
            break
        op, length = head
        end = pos + RECORD_HEAD + length
        name = OPCODE_NAMES.get(op)
        if name is None and op < USER_OPCODES:
            settle_damaged()
            idx.lose(
                Loss(
                    f"{file_name} has unreadable data at byte {pos} (unknown record type "
                    f"0x{op:02x}): the remaining {size - pos} bytes are lost"
                )
            )
            break
        if end > size:
            settle_damaged()
            t0, t1 = _chunk_header_times(f, pos) if op == Opcode.CHUNK else (0, 0)
            inside = f" (messages from {fmt_time(t0)} to {fmt_time(t1)})" if t1 else ""
            idx.lose(
                Loss(
                    f"{file_name} is cut inside a {name or 'user'} record at byte {pos}"
                    f"{inside} ({size - pos - RECORD_HEAD} of its {length} bytes are there): "
                    "the file was not closed (the recorder was killed?); the last "
                    f"{size - pos} bytes are lost",
                    None,
                    t0 if t1 else None,
                    t1 if t1 else None,
                )
            )
            break
        if name is None:  # an application's own record: skipped, as the spec says
            pos = idx.good_end = end
            continue
        if op != Opcode.MESSAGE_INDEX:
            settle_damaged()
            last = None
        try:
            rec = read_record_at(f, pos, op)
        except RecordError as exc:
            if op == Opcode.CHUNK:
                t0, t1 = _chunk_header_times(f, pos)
                last = ChunkInfo(pos, end - pos, t0, t1)
                damaged = (last, str(exc))
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                idx.problems.append(f"{file_name}: a {name} definition is damaged ({exc})")
            pos = idx.good_end = end
            continue
        if isinstance(rec, Chunk):
            last = ChunkInfo(
                pos,
                end - pos,
                rec.message_start_time,
                rec.message_end_time,
                rec.compression,
                len(rec.data),
                rec.uncompressed_size,
            )
            try:
                inner = chunk_records(rec)
            except RecordError as exc:
                damaged = (last, str(exc))
            else:
                for r in inner:
                    if isinstance(r, Schema):
                        idx.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        idx.channels[r.id] = r
                msgs = [r for r in inner if isinstance(r, Message)]
                last.counts = idx.add_messages(msgs)
                if msgs:  # the times of what it holds, not what its header says
                    last.start_ns = min(m.log_time for m in msgs)
                    last.end_ns = max(m.log_time for m in msgs)
                idx.chunks.append(last)
        elif isinstance(rec, MessageIndex):
            if last is not None:
                last.index_offsets[rec.channel_id] = pos
                last.index_length += end - pos
                if damaged is not None and damaged[0] is last:
                    last.counts = {**(last.counts or {}), rec.channel_id: len(rec.records)}
        elif isinstance(rec, Schema):
            idx.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            idx.channels[rec.id] = rec
        elif isinstance(rec, Message):
            idx.loose.append(rec)
            idx.add_messages([rec])
        elif op in (Opcode.DATA_END, Opcode.FOOTER):
            saw_data_end = True
            pos = idx.good_end = end
            break
        pos = idx.good_end = end
    settle_damaged()
    if not idx.problems:
        idx.problems.append(
            f"{file_name} has no usable summary (cut or damaged after its data): all of its "
            "records were read"
            if saw_data_end
            else f"{file_name} has no summary or footer (the recorder did not close it): "
            "all of its records were read"
        )
    return idx


def topics_of(idx: Index, metadata: dict[str, Any] | None = None) -> dict[str, TopicInfo]:
    """The topics of an indexed file, with their readable message counts.

    The QoS and the type hash come from the channels' metadata (``ros2`` profile), else
    from ``metadata.yaml``'s entry for the topic.
    """
    meta_topics = metadata_topics(metadata)
    out: dict[str, TopicInfo] = {}
    for cid, ch in sorted(idx.channels.items()):
        schema = idx.schemas.get(ch.schema_id)
        tm = meta_topics.get(ch.topic, {})
        qos = load_qos(ch.metadata.get("offered_qos_profiles", ""))
        if not qos and isinstance(tm.get("offered_qos_profiles"), list):
            qos = tuple(q for q in tm["offered_qos_profiles"] if isinstance(q, dict))
        type_hash = ch.metadata.get("topic_type_hash", "") or str(
            tm.get("type_description_hash", "")
        )
        count = idx.counts.get(cid, 0)
        prev = out.get(ch.topic)
        if prev is not None:
            count += prev.message_count
        out[ch.topic] = TopicInfo(
            ch.topic, schema.name if schema else "", ch.message_encoding, qos, type_hash, count
        )
    return out
