"""The bag writer's fast ``add_message``: byte for byte the ``mcap`` library's files."""

from __future__ import annotations

import io

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from regen_suspension.bag.writer import fast_add_message

_MESSAGE = st.tuples(
    st.integers(0, 2),  # which channel
    st.integers(0, 2**40),  # log time (any order)
    st.binary(max_size=700),
    st.integers(0, 2**40),  # publish time
    st.integers(0, 2**32 - 1),  # sequence
    st.booleans(),  # flush after it
)


def _file(stream: list, compression: CompressionType, chunk_size: int, fast: bool) -> bytes:
    out = io.BytesIO()
    w = Writer(out, chunk_size=chunk_size, compression=compression)
    w.start("ros2", "test")
    sid = w.register_schema("pkg/msg/T", "ros2msg", b"int32 a")
    channels = [w.register_channel(f"/t{i}", "cdr", sid, {"k": str(i)}) for i in range(3)]
    add = fast_add_message(w, chunk_size) if fast else w.add_message
    assert add is not None
    for which, log_time, data, publish_time, seq, flush in stream:
        add(channels[which], log_time, data, publish_time, seq)
        if flush:
            w.flush()
    w.finish()
    return out.getvalue()


@settings(max_examples=60, deadline=None)
@given(
    stream=st.lists(_MESSAGE, max_size=80),
    compression=st.sampled_from(list(CompressionType)),
    chunk_size=st.sampled_from([1024, 4096, 768 * 1024]),
)
def test_the_fast_path_writes_the_librarys_bytes(
    stream: list, compression: CompressionType, chunk_size: int
) -> None:
    """Any stream (out-of-order times, empty messages, chunks closed by size and by flush,
    every compression): the same file, byte for byte, as ``Writer.add_message``."""
    library = _file(stream, compression, chunk_size, fast=False)
    fast = _file(stream, compression, chunk_size, fast=True)
    assert fast == library
    reader = make_reader(io.BytesIO(fast))
    got = [
        (m.log_time, m.data, m.sequence) for _, _, m in reader.iter_messages(log_time_order=False)
    ]
    assert got == [(t, d, q) for _, t, d, _, q, _ in stream]


def test_the_pinned_mcap_has_the_layout_the_fast_path_needs() -> None:
    """A new mcap version that moves the writer's internals fails here (not silently slow)."""
    assert fast_add_message(Writer(io.BytesIO()), 1024) is not None


def test_a_writer_without_chunks_gets_no_fast_path() -> None:
    assert fast_add_message(Writer(io.BytesIO(), use_chunking=False), 1024) is None
