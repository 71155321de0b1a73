"""Recovery policy: what is kept of a bag that was cut, damaged or stopped by a full disk.

* :func:`recover_bag` (``record --recover``): a complete, undamaged ``.mcap`` is kept and
  only ``metadata.yaml`` is (re)written from it. Any other is rewritten by the library's
  writer with every readable message (same channels, times, bytes and chunking) and a full
  summary; the original is kept beside it as ``<name>.mcap.damaged``. The report names
  every part that was lost, with its time span and message count where known.
* :func:`close_in_place`: a file cut at a record boundary (a writer stopped by a full disk)
  is closed where it stands, a summary written after its last whole record: no copy, so it
  needs only the room of the summary.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    DataEnd,
    Footer,
    McapRecord,
    Metadata,
    MetadataIndex,
    Statistics,
    SummaryOffset,
)

from regen_suspension.bag.index import Index, scan, topics_of
from regen_suspension.bag.limits import MAGIC, BoundedFile
from regen_suspension.bag.reader import BagReader
from regen_suspension.bag.rosbag2 import (
    METADATA_FILE,
    NS_PER_S,
    TopicInfo,
    bag_metadata,
    fmt_time,
    serialized_metadata,
    write_metadata_file,
)
from regen_suspension.bag.writer import McapFileWriter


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
        loss_summary: One line totalling what was lost (None when nothing was).
    """

    bag: Path
    was_complete: bool
    message_counts: dict[str, int]
    start_ns: int
    end_ns: int
    problems: tuple[str, ...]
    damaged_copy: Path | None
    loss_summary: str | None = None

    def summary(self) -> str:
        """A few lines for the command line."""
        total = sum(self.message_counts.values())
        lines = [
            f"bag {self.bag}: "
            + ("already complete; metadata.yaml rewritten" if self.was_complete else "recovered"),
            f"  {total} messages from {fmt_time(self.start_ns)} to {fmt_time(self.end_ns)} (sim)",
        ]
        lines += [f"  {t}: {n}" for t, n in sorted(self.message_counts.items())]
        lines += [f"  lost: {p}" for p in self.problems]
        if self.loss_summary is not None:
            lines.append(f"  in all: {self.loss_summary}")
        if self.damaged_copy is not None:
            lines.append(f"  the original file is kept as {self.damaged_copy}")
        return "\n".join(lines)


def recover_bag(path: Path | str) -> RecoveryReport:
    """Make a bag whole again after a crash: a valid ``.mcap`` and ``metadata.yaml``.

    Args:
        path: The bag directory (or its ``.mcap``).

    Returns:
        What was recovered and what was lost.

    Raises:
        BagError: not a bag, or a file that is not MCAP.
    """
    bag_dir = Path(path)
    if bag_dir.is_file() and bag_dir.suffix == ".mcap":
        bag_dir = bag_dir.parent
    with BagReader(bag_dir) as reader:
        if reader.complete:
            reader.verify()
        lost = [p for p in reader.problems if METADATA_FILE not in p]
        mcap_path = reader.mcap_path
        if reader.complete and not lost:
            topics = list(reader.topics.values())
            info = bag_metadata(topics, reader.start_ns, reader.end_ns, mcap_path.name)
            write_metadata_file(bag_dir, info)
            counts = {t.name: t.message_count for t in topics}
            return RecoveryReport(bag_dir, True, counts, reader.start_ns, reader.end_ns, (), None)
        tmp, info, counts = _rewrite(reader)
        lost = [p for p in reader.problems if METADATA_FILE not in p]
        loss_summary = reader.loss_summary()
    damaged = mcap_path.with_name(mcap_path.name + ".damaged")
    n = 1
    while damaged.exists():
        damaged = mcap_path.with_name(f"{mcap_path.name}.damaged.{n}")
        n += 1
    mcap_path.replace(damaged)
    tmp.replace(mcap_path)
    write_metadata_file(bag_dir, info)
    start = info["starting_time"]["nanoseconds_since_epoch"]
    end = start + info["duration"]["nanoseconds"]
    return RecoveryReport(bag_dir, False, counts, start, end, tuple(lost), damaged, loss_summary)


def _rewrite(reader: BagReader) -> tuple[Path, dict[str, Any], dict[str, int]]:
    """Every readable message of ``reader`` into a new file beside it, chunk for chunk.

    Returns:
        (the new file, its ``metadata.yaml`` mapping, messages per topic).
    """
    idx = reader.index
    mcap_path = reader.mcap_path
    tmp = mcap_path.with_name(mcap_path.name + ".recovering")
    tmp.unlink(missing_ok=True)
    compression = next((c.compression for c in idx.chunks if c.compression), "none")
    writer = McapFileWriter(tmp, compression=compression, flush_period_ns=NS_PER_S)
    schema_map = {
        sid: writer.add_schema(s.name, s.encoding, s.data)
        for sid, s in sorted(idx.schemas.items())
    }
    channel_map = {
        cid: writer.add_channel(
            ch.topic, schema_map[ch.schema_id], ch.message_encoding, ch.metadata
        )
        for cid, ch in sorted(idx.channels.items())
        if ch.schema_id in schema_map
    }
    counts: dict[str, int] = {}
    wanted = set(channel_map)
    parts = (reader.chunk_messages(ref, wanted) for ref in idx.chunks)
    for part in itertools.chain(parts, [[m for m in idx.loose if m.channel_id in wanted]]):
        for m in part:
            writer.write(channel_map[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
            topic = idx.channels[m.channel_id].topic
            counts[topic] = counts.get(topic, 0) + 1
        writer.flush()
    start, end = writer.start_ns or 0, writer.end_ns
    topics = [replace(t, message_count=counts.get(t.name, 0)) for t in reader.topics.values()]
    info = bag_metadata(topics, start, end, mcap_path.name)
    writer.add_metadata("rosbag2", serialized_metadata(info))
    writer.close()
    return tmp, info, counts


# --------------------------------------------------------------------------- in place


def closing_records(idx: Index, at: int, metadata: dict[str, dict[str, str]]) -> bytes:
    """What closes a file whose data section ends at byte ``at``, as ``idx`` describes it.

    Metadata records, the data end, the summary (schemas, channels, statistics, chunk and
    metadata indexes, summary offsets), the footer with the summary's CRC and the magic:
    the library's records, laid out as its writer lays them out.
    """
    out = RecordBuilder()
    meta_indexes: list[McapRecord] = []
    for name, data in metadata.items():
        offset = at + out.count
        Metadata(name=name, metadata=data).write(out)
        meta_indexes.append(
            MetadataIndex(offset=offset, length=at + out.count - offset, name=name)
        )
    DataEnd(data_section_crc=0).write(out)
    summary_start = at + out.count
    summary = RecordBuilder()
    offsets: list[SummaryOffset] = []
    counts = {cid: n for cid, n in idx.counts.items() if n}
    stats = Statistics(
        attachment_count=0,
        channel_count=len(idx.channels),
        channel_message_counts=counts,
        chunk_count=len(idx.chunks),
        message_count=sum(counts.values()),
        message_end_time=idx.end_ns,
        message_start_time=idx.start_ns or 0,
        metadata_count=len(meta_indexes),
        schema_count=len(idx.schemas),
    )
    groups: Sequence[tuple[Opcode, Sequence[McapRecord]]] = (
        (Opcode.SCHEMA, list(idx.schemas.values())),
        (Opcode.CHANNEL, list(idx.channels.values())),
        (Opcode.STATISTICS, [stats]),
        (Opcode.CHUNK_INDEX, [c.chunk_index() for c in idx.chunks]),
        (Opcode.METADATA_INDEX, meta_indexes),
    )
    for opcode, records in groups:
        if not records:
            continue
        start = summary.count
        for r in records:
            r.write(summary)
        offsets.append(SummaryOffset(opcode, summary_start + start, summary.count - start))
    offset_start = summary_start + summary.count
    for o in offsets:
        o.write(summary)
    body = summary.end()
    footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start)
    footer = RecordBuilder()
    Footer(summary_start, offset_start, zlib.crc32(footer_head, zlib.crc32(body))).write(footer)
    return out.end() + body + footer.end() + MAGIC


def close_in_place(
    mcap_path: Path, good_end: int, custom_data: dict[str, str] | None = None
) -> tuple[Index, list[TopicInfo], str | None]:
    """Close an ``.mcap`` cut at ``good_end`` (a record boundary) where it stands.

    The file is read up to ``good_end``, cut there, and its summary appended; then
    ``metadata.yaml`` is written beside it. When the summary does not fit (the disk is
    still full), the file is left cut at ``good_end``: readable, and recoverable later.

    Returns:
        (the index of what the file holds, its topics, None) when closed, or
        (..., why not) when not.
    """
    with open(mcap_path, "rb") as f:
        idx = scan(BoundedFile(f, good_end), mcap_path.name)
    topics = list(topics_of(idx).values())
    info = bag_metadata(topics, idx.start_ns or 0, idx.end_ns, mcap_path.name, custom_data)
    tail = closing_records(idx, good_end, {"rosbag2": serialized_metadata(info)})
    try:
        with open(mcap_path, "r+b") as f:
            f.truncate(good_end)
            f.seek(good_end)
            f.write(tail)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.truncate(mcap_path, good_end)
        return idx, topics, f"no room for its summary: {exc.strerror or exc}"
    try:
        write_metadata_file(mcap_path.parent, info)
    except OSError as exc:
        return idx, topics, f"no room for {METADATA_FILE}: {exc.strerror or exc}"
    return idx, topics, None
