"""Reading bags, whole or damaged, in log-time order.

:class:`BagReader` indexes the ``.mcap`` through its summary or, when there is none to
trust, record by record (:mod:`regen_suspension.bag.index`), then gives the messages in
log-time order, reading each chunk through :func:`~regen_suspension.bag.limits.chunk_records`
(size limits, CRC, the library's record parser). The library's own
``SeekingReader.iter_messages`` is not used for this: it stops at the first chunk that does
not decode, where a damaged bag must go on with the next one, and decompresses a chunk to
whatever size its frame claims.

Every chunk that cannot be read is reported once, with its time span and, from its message
indexes, how many messages it held (:attr:`BagReader.problems`, :attr:`BagReader.losses`).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from mcap.opcode import Opcode
from mcap.records import Chunk, Message, MessageIndex

from regen_suspension.bag.index import ChunkInfo, Index, Loss, chunk_loss, read_summary, scan
from regen_suspension.bag.index import topics_of as _topics_of
from regen_suspension.bag.limits import (
    MAGIC,
    MAX_PENDING_BYTES,
    RECORD_HEAD,
    BoundedFile,
    RecordError,
    chunk_records,
    read_record_at,
)
from regen_suspension.bag.rosbag2 import (
    METADATA_FILE,
    BagError,
    Closing,
    TopicInfo,
    fmt_time,
    read_metadata_file,
)


@dataclass(frozen=True)
class BagMessage:
    """One stored message.

    Attributes:
        topic: Topic name.
        log_time_ns: Sim time it was recorded at (ns).
        publish_time_ns: Publish time (ns); the recorder stores the sim stamp here too.
        data: The serialized CDR bytes as they arrived.
        sequence: Per-channel sequence number (0: none).
    """

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0


def _resolve(path: Path) -> tuple[Path, Path]:
    """(bag directory, ``.mcap`` file) of a bag directory or a bare ``.mcap``."""
    if not path.exists():
        raise BagError(f"no bag at {path}: the path does not exist")
    if not path.is_dir():
        return path.parent, path
    try:
        files = sorted(x for x in path.iterdir() if x.suffix == ".mcap" and x.is_file())
    except OSError as exc:
        raise BagError(f"cannot read the bag directory {path}: {exc.strerror or exc}") from exc
    if not files:
        raise BagError(f"{path} is not an MCAP bag: there is no .mcap file in it")
    if len(files) > 1:
        raise BagError(
            f"{path} holds several .mcap files ({', '.join(x.name for x in files)}): "
            "split bags are not supported"
        )
    return path, files[0]


class BagReader(Closing):
    """Reads a bag directory (or a bare ``.mcap`` file), complete or damaged.

    A complete file is read through its summary. A file without one (the recorder was
    killed) or with a damaged one is read record by record up to where it breaks; what
    could not be read is listed in :attr:`problems` (and :attr:`losses`), and everything
    else is available.

    Args:
        path: A bag directory or an ``.mcap`` file.

    Raises:
        BagError: nothing at the path, no ``.mcap`` in the directory, several ``.mcap``
            files (split bags are not supported), or a file that is not MCAP at all.
    """

    def __init__(self, path: Path | str) -> None:
        given = Path(path)
        self.path, self.mcap_path = _resolve(given)
        self.problems: list[str] = []
        try:
            size = self.mcap_path.stat().st_size
            if size == 0:
                raise BagError(f"{self.mcap_path} is empty: nothing was ever written to it")
            self._file: BinaryIO = open(self.mcap_path, "rb")  # noqa: SIM115 (see close())
        except OSError as exc:
            raise BagError(f"cannot read {self.mcap_path}: {exc.strerror or exc}") from exc
        self._bf = BoundedFile(self._file, size)
        try:
            magic = self._bf.read_at(0, len(MAGIC))
            if magic != MAGIC:
                if MAGIC.startswith(magic):
                    raise BagError(f"{self.mcap_path} is cut short ({size} bytes): no data")
                raise BagError(
                    f"{self.mcap_path} is not an MCAP file: it starts with {magic!r}, "
                    f"not {MAGIC!r}"
                )
            idx, distrust = read_summary(self._bf)
            if idx is None:
                idx = scan(self._bf, self.mcap_path.name)
                if distrust is not None:
                    idx.problems.insert(
                        0, f"{self.mcap_path.name}: {distrust}; it was read record by record"
                    )
        except BagError:
            self._file.close()
            raise
        except OSError as exc:
            self._file.close()
            raise BagError(f"cannot read {self.mcap_path}: {exc.strerror or exc}") from exc
        self._idx = idx
        self.problems.extend(idx.problems)
        self.metadata: dict[str, Any] | None = None
        self._read_metadata_file(given)
        self.topics: dict[str, TopicInfo] = _topics_of(idx, self.metadata)
        self._channel_topic = {cid: ch.topic for cid, ch in idx.channels.items()}
        self._lost_chunks: set[int] = set()
        orphans = sorted(c for c in set(idx.counts) - set(idx.channels) if idx.counts[c])
        if orphans:
            n = sum(idx.counts[c] for c in orphans)
            self._note(
                Loss(
                    f"{n} messages on channels {orphans} whose definition was lost are skipped",
                    n,
                ),
                None,
            )

    # ------------------------------------------------------------------ facts

    @property
    def index(self) -> Index:
        """What the file holds and where (schemas, channels, chunks)."""
        return self._idx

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
        """Messages readable in the bag (as far as known: damage is found when read)."""
        return sum(t.message_count for t in self.topics.values())

    @property
    def losses(self) -> list[Loss]:
        """What could not be read so far, with counts and time spans where known."""
        return list(self._idx.losses)

    def loss_summary(self) -> str | None:
        """One line totalling :attr:`losses` (None when nothing was lost)."""
        losses = self._idx.losses
        if not losses:
            return None
        known = [x.messages for x in losses if x.messages is not None]
        n = f"{sum(known)} messages" if known else "messages"
        if len(known) < len(losses):
            n += " and more (a part of unknown size)" if known else " (how many is not known)"
        starts = [x.start_ns for x in losses if x.start_ns is not None]
        ends = [x.end_ns for x in losses if x.end_ns is not None]
        span = f" between {fmt_time(min(starts))} and {fmt_time(max(ends))}" if starts else ""
        parts = f"{len(losses)} damaged or missing part{'s' if len(losses) > 1 else ''}"
        return f"{self.mcap_path.name}: {parts}: {n} lost{span} (sim)"

    def _read_metadata_file(self, given: Path) -> None:
        info, problem = read_metadata_file(self.path)
        if problem is not None:
            self.problems.append(problem)
        elif info is None and given.is_dir():
            self.problems.append(
                f"{given} has no {METADATA_FILE} (the recorder did not close the bag); "
                "`record --recover` writes it"
            )
        self.metadata = info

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

    # ------------------------------------------------------------------ messages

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

        Raises:
            BagError: chunks overlap in time so much that giving their messages in order
                would hold more than ``MAX_PENDING_BYTES`` of them at once.
        """
        wanted = None if topics is None else set(self.check_topics(topics))
        cids = {c for c, t in self._channel_topic.items() if wanted is None or t in wanted}
        topic_of = self._channel_topic
        # (time, kind, file offset, index in chunk, item): a chunk (kind 0) is opened when
        # the time reaches its first message; its messages (kind 1) then queue in order
        heap: list[tuple[int, int, int, int, Any]] = []
        for ref in self._idx.chunks:
            heap.append((ref.start_ns, 0, ref.offset, 0, ref))
        for i, m in enumerate(self._idx.loose):
            if m.channel_id in cids:
                heap.append((m.log_time, 1, -1, i, m))
        heapq.heapify(heap)
        pending = 0
        while heap:
            _t, kind, offset, _i, item = heapq.heappop(heap)
            if kind == 0:
                for j, msg in enumerate(self.chunk_messages(item, cids, on_problem)):
                    heapq.heappush(heap, (msg.log_time, 1, offset, j, msg))
                    pending += len(msg.data)
                if pending > MAX_PENDING_BYTES:
                    raise BagError(
                        f"{self.mcap_path.name}: its chunks overlap in time so much that "
                        f"reading them in time order would hold more than "
                        f"{MAX_PENDING_BYTES // 2**20} MiB of messages at once (the limit)"
                    )
                continue
            pending -= len(item.data)
            yield BagMessage(
                topic_of[item.channel_id],
                item.log_time,
                item.publish_time,
                item.data,
                item.sequence,
            )

    def chunk_messages(
        self,
        ref: ChunkInfo,
        cids: set[int] | None = None,
        on_problem: Callable[[str], None] | None = None,
    ) -> list[Message]:
        """The messages of one chunk (of channels ``cids``; all when None), in file order.

        A chunk that cannot be read gives none; its loss is recorded (once) and reported.
        """
        try:
            head = self._bf.head_at(ref.offset)
            if ref.length and (head is None or RECORD_HEAD + head[1] != ref.length):
                raise RecordError(f"it is not the {ref.length} bytes long its index says")
            rec = read_record_at(self._bf, ref.offset, Opcode.CHUNK)
            assert isinstance(rec, Chunk)
            records = chunk_records(rec)
        except RecordError as exc:
            self._lose_chunk(ref, str(exc), on_problem)
            return []
        return [
            r for r in records if isinstance(r, Message) and (cids is None or r.channel_id in cids)
        ]

    def _lose_chunk(
        self, ref: ChunkInfo, reason: str, on_problem: Callable[[str], None] | None
    ) -> None:
        if ref.offset in self._lost_chunks:
            return
        self._lost_chunks.add(ref.offset)
        if ref.counts is None:
            ref.counts = self._indexed_counts(ref)
        if self._idx.complete and ref.counts:
            # the summary's statistics counted these messages: they are not readable
            for cid, n in ref.counts.items():
                self._idx.counts[cid] = max(0, self._idx.counts.get(cid, 0) - n)
            self.topics = _topics_of(self._idx, self.metadata)
        self._note(chunk_loss(self.mcap_path.name, ref, reason), on_problem)

    def _indexed_counts(self, ref: ChunkInfo) -> dict[int, int] | None:
        """Messages per channel of a chunk, from its message index records (None if none)."""
        counts: dict[int, int] = {}
        for cid, off in ref.index_offsets.items():
            try:
                mi = read_record_at(self._bf, off, Opcode.MESSAGE_INDEX)
            except RecordError:
                return None
            assert isinstance(mi, MessageIndex)
            counts[cid] = len(mi.records)
        return counts or None

    def _note(self, loss: Loss, on_problem: Callable[[str], None] | None) -> None:
        if loss.text in self.problems:
            return
        self._idx.lose(loss)
        self.problems.append(loss.text)
        if on_problem is not None:
            on_problem(loss.text)

    def verify(self) -> list[str]:
        """Read every chunk once; returns the problems found (also in :attr:`problems`)."""
        before = len(self.problems)
        for ref in self._idx.chunks:
            self.chunk_messages(ref, set())
        return self.problems[before:]

    def close(self) -> None:
        """Close the file."""
        self._file.close()
