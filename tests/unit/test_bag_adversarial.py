"""Bags as a hostile or careless user hands them over: cut, flipped, forged, random.

The property every case checks: opening never raises anything but ``BagError``; what is
read is a subset of what was written (the same topic, time and bytes), in time order; and
whatever written message is missing is reported (no silent loss). ``record --recover``
then makes a bag that reads back whole with exactly those messages. Memory stays within
the stated limits (tracemalloc here; the process RSS of the command-line tools in
``tests/integration/test_bag_tools_hostile.py``).
"""

from __future__ import annotations

import io
import random
import shutil
import struct
import tempfile
import tracemalloc
import zlib
from collections import Counter
from pathlib import Path

import pytest
import zstandard
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import RecordBuilder
from mcap.records import (
    Chunk,
    Message,
    MessageIndex,
)
from mcap.stream_reader import StreamReader, breakup_chunk

from hostile_bags import HOSTILE, definitions, mcap_file, stamped
from regen_suspension.bag import (
    MAX_CHUNK_BYTES,
    MCAP_MAGIC,
    BagError,
    BagReader,
    BagWriter,
    StorageOptions,
    chunk_size_limit,
    recover_bag,
)

T = 20_000_000  # 20 ms between messages (ns)
N = 60  # messages per topic: 1.2 s of sim time, 12 chunks at a 0.1 s flush period
TOPICS = ("/a", "/b")
Sent = Counter[tuple[str, int, bytes]]


def payload(topic: str, k: int) -> bytes:
    rng = random.Random(f"{topic}{k}")
    return bytes(rng.randrange(256) for _ in range(rng.randrange(20, 300)))


def write_bag(path: Path, compression: str = "none") -> Sent:
    w = BagWriter(path, StorageOptions(flush_period_s=0.1, compression=compression))
    cids = {t: w.add_topic(t, "std_msgs/msg/String") for t in TOPICS}
    sent: Sent = Counter()
    for k in range(N):
        for t in TOPICS:
            w.write(cids[t], k * T, payload(t, k))
            sent[(t, k * T, payload(t, k))] += 1
    w.close()
    return sent


@pytest.fixture(scope="module", params=["none", "zstd"])
def written(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> tuple[bytes, Sent]:
    """The .mcap bytes of a closed bag and what was written into it."""
    bag = tmp_path_factory.mktemp(f"bag_{request.param}") / "b"
    sent = write_bag(bag, request.param)
    return (bag / "b_0.mcap").read_bytes(), sent


def top_records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, whole length) of every top-level record, by the spec's framing."""
    out = []
    pos = len(MCAP_MAGIC)
    while pos + 9 <= len(data) - len(MCAP_MAGIC):
        op, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, op, 9 + length))
        pos += 9 + length
    return out


def chunk_counts(data: bytes) -> dict[int, int]:
    """Messages per chunk offset, read by the mcap library alone (the expectation)."""
    out = {}
    for pos, op, _length in top_records(data):
        if op == 0x06:
            reader = StreamReader(io.BytesIO(data[pos:]), skip_magic=True, emit_chunks=True)
            chunk = next(reader.records)
            assert isinstance(chunk, Chunk)
            out[pos] = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
    return out


def as_bag(tmp: Path, data: bytes, name: str = "x") -> Path:
    bag = tmp / name
    if bag.exists():
        shutil.rmtree(bag)
    bag.mkdir()
    (bag / f"{name}_0.mcap").write_bytes(data)
    return bag


def read_checked(bag: Path, sent: Sent | None) -> tuple[Sent, list[str]] | None:
    """Read a bag and check the property (only the order when ``sent`` is None); None when
    it is refused with a BagError."""
    try:
        reader = BagReader(bag)
    except BagError as exc:
        assert str(exc) and "\n" not in str(exc)
        return None
    with reader:
        got: Sent = Counter()
        last = -1
        for m in reader.messages():
            assert m.log_time_ns >= last, "out of time order"
            last = m.log_time_ns
            got[(m.topic, m.log_time_ns, m.data)] += 1
        problems = [p for p in reader.problems if "metadata.yaml" not in p]
    if sent is None:
        return got, problems
    assert not got - sent, "a message that was never written"
    if got != sent:
        assert problems, "messages are missing and nothing says so"
    return got, problems


def recovered_checked(bag: Path, got: Sent) -> None:
    """``record --recover`` keeps exactly what the reader could read, in a whole bag."""
    try:
        report = recover_bag(bag)
    except BagError as exc:
        assert "\n" not in str(exc)
        return
    assert sum(report.message_counts.values()) == sum(got.values())
    with BagReader(bag) as r:
        assert r.complete and r.problems == [], r.problems
        again = Counter((m.topic, m.log_time_ns, m.data) for m in r.messages())
    assert again == got


# --------------------------------------------------------------------------- cut


def test_truncated_at_every_record_boundary(written: tuple[bytes, Sent], tmp_path: Path) -> None:
    data, sent = written
    counts = chunk_counts(data)
    records = top_records(data)
    data_end = next(pos for pos, op, _ in records if op == 0x0F)
    for cut in range(len(MCAP_MAGIC)):
        assert read_checked(as_bag(tmp_path, data[:cut]), sent) is None
    for pos, op, length in records:
        for cut in (pos, pos + 1, pos + 9, pos + length // 2):
            res = read_checked(as_bag(tmp_path, data[:cut]), sent)
            assert res is not None, cut
            got, problems = res
            whole = sum(n for off, n in counts.items() if off + _len(records, off) <= cut)
            assert sum(got.values()) == whole, (cut, op)
            assert problems, "a cut file that does not say so"
            if op == 0x06 and cut < data_end:
                recovered_checked(as_bag(tmp_path, data[:cut], "r"), got)


def _len(records: list[tuple[int, int, int]], offset: int) -> int:
    return next(length for pos, _op, length in records if pos == offset)


# --------------------------------------------------------------------------- flips


def flipped(data: bytes, pos: int, bit: int = 0) -> bytes:
    b = bytearray(data)
    b[pos] ^= 1 << bit
    return bytes(b)


def test_a_flipped_bit_in_a_chunk_loses_that_chunk_and_says_how_much(
    written: tuple[bytes, Sent], tmp_path: Path
) -> None:
    data, sent = written
    counts = chunk_counts(data)
    for pos, length in [(p, n) for p, op, n in top_records(data) if op == 0x06][2:5]:
        for where in (pos + 9 + 24, pos + length // 2, pos + length - 1):  # CRC, data, data
            bag = as_bag(tmp_path, flipped(data, where, 3))
            res = read_checked(bag, sent)
            assert res is not None
            got, problems = res
            assert sum(got.values()) == sum(sent.values()) - counts[pos]
            (p,) = problems
            assert f"chunk at byte {pos}" in p and "damaged" in p
            assert f"its {counts[pos]} messages are lost" in p
            assert "messages from" in p
            with BagReader(bag) as r:
                r.verify()
                assert "1 damaged or missing part" in (r.loss_summary() or "")
                assert sum(t.message_count for t in r.topics.values()) == sum(got.values())
            recovered_checked(bag, got)


def test_a_flipped_bit_in_the_summary_or_footer_loses_nothing(
    written: tuple[bytes, Sent], tmp_path: Path
) -> None:
    data, sent = written
    records = top_records(data)
    data_end = next(pos for pos, op, _ in records if op == 0x0F)
    summary = [(p, op, n) for p, op, n in records if p > data_end]
    assert {op for _, op, _ in summary} >= {0x03, 0x04, 0x08, 0x0B, 0x02}
    for pos, _op, length in summary:
        for where in (pos, pos + 1, pos + length // 2, pos + length - 1):
            res = read_checked(as_bag(tmp_path, flipped(data, where, 5)), sent)
            assert res is not None
            assert res[0] == sent, (pos, where)
    # the footer's summary CRC itself, and the trailing magic
    for where in (len(data) - 9, len(data) - 1):
        res = read_checked(as_bag(tmp_path, flipped(data, where)), sent)
        assert res is not None and res[0] == sent
        assert any("summary" in p for p in res[1]), res[1]


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    mutations=st.lists(
        st.one_of(
            st.tuples(st.just("flip"), st.floats(0, 1), st.integers(0, 7)),
            st.tuples(st.just("junk"), st.floats(0, 1), st.binary(min_size=1, max_size=64)),
            st.tuples(st.just("cut"), st.floats(0, 1), st.just(0)),
            st.tuples(st.just("insert"), st.floats(0, 1), st.binary(min_size=1, max_size=16)),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_any_corruption_reads_a_subset_and_reports_the_rest(
    written: tuple[bytes, Sent], mutations: list[tuple[str, float, object]]
) -> None:
    data, sent = written
    b = bytearray(data)
    for kind, where, arg in mutations:
        pos = min(int(where * len(b)), len(b) - 1)
        if kind == "flip":
            b[pos] ^= 1 << int(arg)  # type: ignore[call-overload]
        elif kind == "junk":
            b[pos : pos + len(arg)] = arg  # type: ignore[arg-type]
        elif kind == "cut":
            del b[max(pos, 1) :]
        else:
            b[pos:pos] = arg  # type: ignore[assignment]
    with tempfile.TemporaryDirectory() as tmp:
        bag = as_bag(Path(tmp), bytes(b))
        res = read_checked(bag, sent)
        if res is not None:
            recovered_checked(bag, res[0])


# --------------------------------------------------------------------------- crafted


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_files_allocate_within_the_limits(case: str, tmp_path: Path) -> None:
    data = HOSTILE[case]()
    assert len(data) < 600_000, "the hostile file itself is small"
    bag = as_bag(tmp_path, data)
    tracemalloc.start()
    try:
        outcome = read_checked(bag, None)
        if outcome is not None:
            with BagReader(bag) as r:
                r.verify()
                text = " ".join(r.problems)
            recovered_checked(bag, outcome[0])
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    bound = chunk_size_limit(len(data)) + 4 * len(data) + 2**22
    assert peak < bound, f"{case}: {peak / 2**20:.1f} MiB allocated (bound {bound / 2**20:.1f})"
    if outcome is not None and "claiming" in case and "holding 256" not in case:
        assert "over the limit of" in text and "MiB" in text, text


def test_the_limits_are_stated() -> None:
    assert chunk_size_limit(30_000) == 1024 * 30_000
    assert chunk_size_limit(10) == 2**20
    assert chunk_size_limit(10**9) == MAX_CHUNK_BYTES


def test_a_lost_channel_definition_is_counted(tmp_path: Path) -> None:
    """The library writes a channel into the chunk of its first message: if that chunk of
    an unclosed file is damaged, the later messages of the channel are reported lost."""

    first = definitions()
    stamped(1).write(first)
    body = first.end()
    bad = Chunk("", body, 1, 1, zlib.crc32(body) ^ 1, len(body))
    later = RecordBuilder()
    for t in (2, 3, 4):
        stamped(t).write(later)
    body2 = later.end()
    good = Chunk("", body2, 2, 4, zlib.crc32(body2), len(body2))
    idx = MessageIndex(1, [(1, 0)])
    bag = as_bag(tmp_path, mcap_file(bad, idx, good))
    with BagReader(bag) as r:
        assert list(r.messages()) == []
        text = "\n".join(r.problems)
    assert "chunk at byte" in text and "its 1 messages are lost" in text
    assert "3 messages on channels [1] whose definition was lost" in text


# --------------------------------------------------------------------------- the library


def test_time_order_is_the_librarys_own(tmp_path: Path) -> None:
    """On a sound file BagReader gives exactly the sequence of the library's reader
    (log time, then chunk, then place in the chunk), here with chunks that overlap."""
    from mcap.reader import make_reader

    bag = tmp_path / "b"
    w = BagWriter(bag, StorageOptions(flush_period_s=0.1))
    a = w.add_topic("/a", "std_msgs/msg/String")
    b = w.add_topic("/b", "std_msgs/msg/String")
    for k in range(50):
        w.write(a, k * T, payload("/a", k))
        w.write(b, (49 - k) * T, payload("/b", k))  # backwards: every chunk overlaps
        w.write(b, k * T, payload("/c", k))  # and equal times across channels
    w.close()
    with open(bag / "b_0.mcap", "rb") as f:
        theirs = [
            (ch.topic, m.log_time, m.data)
            for _s, ch, m in make_reader(f).iter_messages(log_time_order=True)
        ]
    with BagReader(bag) as r:
        ours = [(m.topic, m.log_time_ns, m.data) for m in r.messages()]
    assert ours == theirs and len(ours) == 150


def test_why_not_the_librarys_reader(written: tuple[bytes, Sent], tmp_path: Path) -> None:
    """The library's SeekingReader stops at the first damaged chunk; a bag tool must read
    on. (Should the library learn to skip, BagReader could hand the reading back to it.)"""
    from mcap.reader import make_reader

    data, sent = written
    pos, length = [(p, n) for p, op, n in top_records(data) if op == 0x06][1]
    bag = as_bag(tmp_path, flipped(data, pos + length // 2))
    with open(bag / "x_0.mcap", "rb") as f, pytest.raises((ValueError, zstandard.ZstdError)):
        for _ in make_reader(f, validate_crcs=True).iter_messages(log_time_order=True):
            pass
    res = read_checked(bag, sent)
    assert res is not None
    assert sum(res[0].values()) == sum(sent.values()) - chunk_counts(data)[pos]
