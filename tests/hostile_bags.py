"""Crafted hostile ``.mcap`` files, shared by the unit and the integration tiers."""

from __future__ import annotations

import io
import random
import struct
import zlib
from collections.abc import Callable

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Schema, Statistics

from regen_suspension.bag import MCAP_MAGIC


def mcap_file(*records: object, summary: bytes = b"") -> bytes:
    rb = RecordBuilder()
    Header("ros2", "crafted").write(rb)
    for r in records:
        if isinstance(r, bytes):
            rb.write(r)
        else:
            r.write(rb)  # type: ignore[attr-defined]
    return MCAP_MAGIC + rb.end() + summary


def definitions() -> RecordBuilder:
    inner = RecordBuilder()
    Schema(1, b"string data", "ros2msg", "std_msgs/msg/String").write(inner)
    Channel(1, "/a", "cdr", {}, 1).write(inner)
    return inner


def stamped(t: int) -> Message:
    return Message(1, t, b"\x00\x01\x00\x00" + struct.pack("<iI", 0, t) + b"data", t, 0)


def zstd_bomb(claim: int, frame: int, head: bytes = b"") -> Chunk:
    """A zstd chunk whose frame really decompresses to ``frame`` bytes (zeros after ``head``)."""
    out = io.BytesIO()
    w = zstandard.ZstdCompressor(level=1).stream_writer(out, size=frame, closefd=False)
    w.write(head)
    left = frame - len(head)
    zeros = bytes(2**22)
    while left > 0:
        w.write(zeros[: min(left, len(zeros))])
        left -= len(zeros)
    w.flush(zstandard.FLUSH_FRAME)
    return Chunk("zstd", out.getvalue(), 0, 0, 0, claim)


def lz4_bomb(size: int) -> Chunk:
    import lz4.frame

    return Chunk("lz4", lz4.frame.compress(bytes(size)), 0, 0, 0, size)


def raw_record(opcode: int, length: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, length) + body


def _unchecked_summary() -> bytes:
    inner = definitions()
    stamped(5).write(inner)
    body = inner.end()
    chunk = Chunk("", body, 5, 5, zlib.crc32(body), len(body))
    head = mcap_file(chunk, DataEnd(0))
    start = len(head)
    rb = RecordBuilder()
    Statistics(0, 1, {1: 1}, 1, 1, 5, 5, 0, 1).write(rb)
    stats = bytearray(rb.end())
    stats[9 + 8 + 2 + 4 * 4 + 16 : 9 + 8 + 2 + 4 * 4 + 20] = struct.pack("<I", 2**32 - 1)
    foot = RecordBuilder()
    Footer(start, 0, 0).write(foot)  # CRC 0: no check, as some writers leave it
    return head + bytes(stats) + foot.end() + MCAP_MAGIC


HOSTILE: dict[str, Callable[[], bytes]] = {
    "record length 2**63": lambda: mcap_file(raw_record(0x06, 2**63 - 1, b"\x00" * 64)),
    "chunk data length 2**60": lambda: mcap_file(
        raw_record(
            0x06,
            64,
            struct.pack("<QQQI", 0, 0, 10, 0)
            + b"\x00" * 4
            + struct.pack("<Q", 2**60)
            + b"\x00" * 24,
        )
    ),
    "schema name length 2**32-1": lambda: mcap_file(
        raw_record(0x03, 20, struct.pack("<HI", 1, 2**32 - 1) + b"\x00" * 14)
    ),
    "message index of 2**31 entries": lambda: mcap_file(
        raw_record(0x07, 22, struct.pack("<HI", 1, 2**31) + b"\x00" * 16)
    ),
    "statistics counts of 2**32-1 bytes, summary without CRC": _unchecked_summary,
    "zstd chunk claiming 2 GiB (and holding it)": lambda: mcap_file(zstd_bomb(2**31, 2**31)),
    "zstd chunk claiming 1000 B, holding 256 MiB": lambda: mcap_file(
        zstd_bomb(1000, 2**28, definitions().end())
    ),
    "zstd chunk claiming 200 MiB, under the absolute cap": lambda: mcap_file(
        zstd_bomb(200 * 2**20, 200 * 2**20)
    ),
    "lz4 chunk of 64 MiB of zeros": lambda: mcap_file(lz4_bomb(64 * 2**20)),
    "random bytes after the magic": lambda: MCAP_MAGIC + random.Random(1).randbytes(30_000),
    "random bytes": lambda: random.Random(2).randbytes(30_000),
}
