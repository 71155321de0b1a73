"""MCAP records from untrusted files, parsed by the ``mcap`` library within stated bounds.

The library's parsers trust the lengths they read: a field claiming 2**40 bytes makes a
plain file object allocate them, and a chunk is decompressed to whatever its zstd frame
says (``zstandard.decompress`` ignores ``max_output_size`` when the frame carries a
content size: a 30 KB file of such chunks decompresses to 2 GB). Here

* every read goes through :class:`BoundedFile`, which never hands out more than the file
  holds, and each record is parsed by the library's :class:`~mcap.stream_reader.StreamReader`
  from its own bytes, its length checked against the file first (:func:`read_record_at`,
  :func:`parse_records`): a field that claims more than its record runs into the end of
  those bytes;
* a chunk may decompress to at most :func:`chunk_size_limit` bytes (1024 times its
  compressed size, at least 1 MiB, never more than :data:`MAX_CHUNK_BYTES`), decompressed
  with a bound on the output, then checked against its size and CRC before the library
  splits it into records (:func:`chunk_records`).

So reading a file allocates at most about the file's size plus one chunk's limit per chunk
held at once; readers bound the chunks held at once with :data:`MAX_PENDING_BYTES`.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Chunk, McapRecord
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC

MAGIC = MCAP0_MAGIC
RECORD_HEAD = 9
"""Bytes before a record's body: opcode (1) and length (8)."""
FOOTER_RECORD = RECORD_HEAD + 20
MAX_CHUNK_BYTES = 256 * 2**20
"""No chunk may decompress to more than this (256 MiB), whatever its compressed size."""
MAX_CHUNK_RATIO = 1024
"""A chunk may decompress to at most this many times its compressed size ..."""
MIN_CHUNK_LIMIT = 2**20
"""... but 1 MiB is allowed to any chunk (a chunk of zeros compresses beyond 1024:1)."""
MAX_PENDING_BYTES = 512 * 2**20
"""Message bytes a reader holds at once to give them in time order (512 MiB): chunks
that overlap in time more than that are refused rather than read out of order."""

OPCODE_NAMES = {op.value: op.name.lower().replace("_", " ") for op in Opcode}
PARSE_ERRORS = (McapError, ValueError, EOFError, IndexError, struct.error)
"""What the library's parsers raise on malformed bytes (UnicodeDecodeError is a ValueError)."""


def _mib(n: int) -> str:
    return f"{n / 2**20:g} MiB"


class RecordError(ValueError):
    """A record that cannot be read as what it should be; the message says why."""


class BoundedFile:
    """A read-only file whose reads never reach past its end.

    ``read_at(pos, n)`` with any ``n`` allocates at most what is left in the file, so a
    hostile length field costs nothing.

    Args:
        f: The open file.
        size: Its size (bytes).
    """

    def __init__(self, f: BinaryIO, size: int) -> None:
        self._f = f
        self.size = size

    def read_at(self, pos: int, n: int) -> bytes:
        """Up to ``n`` bytes from byte ``pos`` (fewer at the end of the file)."""
        n = max(0, min(n, self.size - pos))
        self._f.seek(pos)
        return self._f.read(n)

    def head_at(self, pos: int) -> tuple[int, int] | None:
        """(opcode, length) of the record at ``pos``, or None when fewer than 9 bytes remain."""
        head = self.read_at(pos, RECORD_HEAD)
        if len(head) < RECORD_HEAD:
            return None
        return head[0], int.from_bytes(head[1:], "little")


def parse_records(data: bytes) -> Iterator[McapRecord]:
    """The records in ``data`` (whole records, no magic), parsed by the library.

    The stream is the bytes themselves, so no field can make the parser read, or allocate,
    beyond them.

    Raises:
        RecordError: a record that does not parse or runs past the end of ``data``.
    """
    stream = io.BytesIO(data)
    reader = StreamReader(stream, skip_magic=True, emit_chunks=True, record_size_limit=len(data))
    records = reader.records
    while stream.tell() < len(data):
        start = stream.tell()
        try:
            record = next(records)
        except StopIteration:  # after a footer
            return
        except PARSE_ERRORS as exc:
            raise RecordError(f"the record at +{start} does not parse ({exc})") from exc
        yield record


def read_record_at(f: BoundedFile, pos: int, opcode: int | None = None) -> McapRecord:
    """The record at byte ``pos``, parsed by the library from its own bytes.

    Args:
        f: The file.
        pos: Offset of the record's opcode byte.
        opcode: The record type expected there (any known type when None).

    Raises:
        RecordError: no such record there, it runs past the end of the file, it is of an
            unknown type, or its fields do not fill exactly its length.
    """
    head = f.head_at(pos)
    if head is None:
        raise RecordError(f"the file ends within the record header at byte {pos}")
    op, length = head
    name = OPCODE_NAMES.get(op)
    if opcode is not None and op != opcode:
        raise RecordError(
            f"byte {pos} holds a {name or f'0x{op:02x}'} record, not a {OPCODE_NAMES[opcode]}"
        )
    if name is None:
        raise RecordError(f"unknown record type 0x{op:02x} at byte {pos}")
    if pos + RECORD_HEAD + length > f.size:
        raise RecordError(
            f"the {name} record at byte {pos} claims {length} bytes; the file ends "
            f"{f.size - pos - RECORD_HEAD} bytes into it"
        )
    raw = f.read_at(pos, RECORD_HEAD + length)
    stream = io.BytesIO(raw)
    reader = StreamReader(stream, skip_magic=True, emit_chunks=True, record_size_limit=length)
    try:
        record = next(reader.records)
    except (*PARSE_ERRORS, StopIteration) as exc:
        raise RecordError(f"the {name} record at byte {pos} does not parse ({exc})") from exc
    return record


def chunk_size_limit(compressed_size: int) -> int:
    """The most a chunk of ``compressed_size`` bytes may decompress to (bytes)."""
    return min(MAX_CHUNK_BYTES, max(MIN_CHUNK_LIMIT, MAX_CHUNK_RATIO * compressed_size))


def _decompress(chunk: Chunk) -> bytes:
    size = chunk.uncompressed_size
    if chunk.compression == "":
        return chunk.data
    limit = chunk_size_limit(len(chunk.data))
    if size > limit:
        raise RecordError(
            f"it claims {size} bytes uncompressed from {len(chunk.data)} compressed, over the "
            f"limit of {limit} bytes ({MAX_CHUNK_RATIO}× its compressed size, at least "
            f"{_mib(MIN_CHUNK_LIMIT)}, at most {_mib(MAX_CHUNK_BYTES)})"
        )
    want = size + 1  # one byte more than claimed reveals a chunk that holds more
    try:
        if chunk.compression == "zstd":
            import zstandard

            parts: list[bytes] = []
            got = 0
            with zstandard.ZstdDecompressor().stream_reader(
                chunk.data, read_across_frames=True
            ) as r:
                while got < want:
                    part = r.read(want - got)
                    if not part:
                        break
                    parts.append(part)
                    got += len(part)
            return b"".join(parts)
        if chunk.compression == "lz4":
            import lz4.frame

            return bytes(lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, want))
    except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError: corrupt data
        raise RecordError(f"its {chunk.compression} data is corrupt ({exc})") from exc
    raise RecordError(f"it uses an unsupported compression {chunk.compression!r}")


_HEAD = struct.Struct("<BQ")
_IN_CHUNKS = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)
_MESSAGE_FIELDS = 22


def _check_framing(data: bytes) -> None:
    """Raise unless ``data`` is whole records of the kinds a chunk may hold.

    The library's :func:`~mcap.stream_reader.breakup_chunk` skips any other record, so a
    chunk of zeros would be millions of empty ones; and it reads a message shorter than its
    fields as the rest of the chunk.
    """
    pos = 0
    n = len(data)
    while pos < n:
        if n - pos < RECORD_HEAD:
            raise RecordError(f"{n - pos} stray bytes end its records")
        op, length = _HEAD.unpack_from(data, pos)
        if op not in _IN_CHUNKS and op < 0x80:
            kind = OPCODE_NAMES.get(op, f"0x{op:02x}")
            raise RecordError(
                f"it holds a {kind} record at +{pos} (chunks hold schemas, channels, messages)"
            )
        if op == Opcode.MESSAGE and length < _MESSAGE_FIELDS:
            raise RecordError(f"a message record at +{pos} is shorter than its fields")
        pos += RECORD_HEAD + length
        if pos > n:
            raise RecordError(f"a record overruns it by {pos - n} bytes")


def chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The records inside a chunk (messages, schemas, channels), checked first.

    Raises:
        RecordError: the chunk is over the size limit, its data does not decompress to the
            size it claims, its CRC does not match, or its records do not parse.
    """
    data = _decompress(chunk)
    if len(data) != chunk.uncompressed_size:
        got = (
            f"more than {chunk.uncompressed_size}"
            if len(data) > chunk.uncompressed_size
            else str(len(data))
        )
        raise RecordError(
            f"it holds {got} bytes of records, its header says {chunk.uncompressed_size}"
        )
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise RecordError("CRC mismatch: its bytes are not those written")
    _check_framing(data)
    plain = Chunk(
        compression="",
        data=data,
        message_start_time=chunk.message_start_time,
        message_end_time=chunk.message_end_time,
        uncompressed_crc=0,
        uncompressed_size=len(data),
    )
    try:
        return breakup_chunk(plain)
    except PARSE_ERRORS as exc:
        raise RecordError(f"its records do not parse ({exc})") from exc
