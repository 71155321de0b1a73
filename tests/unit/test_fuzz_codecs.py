"""Fuzz tier: the loop's codecs on any bytes, and their round trips.

Any bytes reach a node (a publisher may publish serialised data directly): each decoder
returns a valid decode or raises MessageContentError, never another exception (rclpy's
RMWError on garbage escaped the nodes' refusals before). Bounded for a 2-core CI: a few
hundred examples per property, a few seconds in all.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from regen_graph import cdr, graph
from regen_graph.contract import Block

pytestmark = pytest.mark.fuzz

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

CHANNEL_SETS = (graph.STATE_CHANNELS, graph.ROAD_CHANNELS, ("a",))
RECORD_SETS = (graph.LAW_CHANNELS, graph.COMMAND_CHANNELS, graph.CONVERTER_CHANNELS)


def _valid_block(n: int, channels: tuple[str, ...]) -> bytes:
    samples = np.arange(n * len(channels), dtype=np.float64).reshape(n, len(channels))
    return graph.encode_block(7 * 50_000_000, 1_000_000, channels, samples)


def _valid_record(channels: tuple[str, ...]) -> bytes:
    return graph.encode_record(50_000_000, channels, [float(i) for i in range(len(channels))])


def _mutated(data: st.DataObject, raw: bytes) -> bytes:
    """``raw`` with a few bytes changed, cut short or extended."""
    b = bytearray(raw)
    for _ in range(data.draw(st.integers(0, 6))):
        if b:
            b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(b)))
    tail = data.draw(st.binary(max_size=16))
    return bytes(b[:cut]) + tail if data.draw(st.booleans()) else bytes(b)


def _check_block(block: Block, channels: tuple[str, ...]) -> None:
    assert block.channels == channels
    assert block.data.shape == (len(block.times_ns), len(channels))
    assert np.isfinite(block.data).all()


def _decode_everything(raw: bytes) -> None:
    """Every decoder on ``raw``: a valid result or MessageContentError, nothing else."""
    for channels in CHANNEL_SETS:
        with contextlib.suppress(graph.MessageContentError):
            _check_block(graph.decode_block(raw, channels), channels)
        assert cdr.read_block(raw, channels) is None or len(raw) >= 28
    for channels in RECORD_SETS:
        try:
            stamp, values = graph.decode_record(raw, channels)
            assert len(values) == len(channels)
            assert all(math.isfinite(v) for v in values)
            assert isinstance(stamp, int)
        except graph.MessageContentError:
            pass
        cdr.read_record(raw, channels)  # None or a tuple, never an exception
    try:
        _, soc = graph.decode_battery(raw)
        assert math.isfinite(soc)
    except graph.MessageContentError:
        pass


@FUZZ
@given(st.binary(max_size=1200))
def test_any_bytes_decode_or_are_refused(raw: bytes) -> None:
    _decode_everything(raw)


@FUZZ
@given(
    st.data(),
    st.integers(1, 60),
    st.sampled_from(CHANNEL_SETS),
    st.sampled_from(RECORD_SETS),
)
def test_damaged_messages_decode_or_are_refused(
    data: st.DataObject, n: int, channels: tuple[str, ...], record: tuple[str, ...]
) -> None:
    _decode_everything(_mutated(data, _valid_block(n, channels)))
    _decode_everything(_mutated(data, _valid_record(record)))
    battery = graph.encode_battery(0, cdr.BatteryReading(12.0, 1.0, 40.0, 60.0, 0.7, 1, 0))
    _decode_everything(_mutated(data, battery))


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@FUZZ
@given(
    st.integers(0, 10**6),
    st.integers(1, 10**7),
    st.sampled_from(CHANNEL_SETS),
    st.data(),
)
def test_blocks_round_trip_exactly(
    k: int, dt_ns: int, channels: tuple[str, ...], data: st.DataObject
) -> None:
    n = data.draw(st.integers(1, 40))
    values = data.draw(st.lists(finite, min_size=n * len(channels), max_size=n * len(channels)))
    samples = np.array(values, dtype=np.float64).reshape(n, len(channels))
    start = k * n * dt_ns
    block = graph.decode_block(graph.encode_block(start, dt_ns, channels, samples), channels)
    assert block.start_ns == start
    assert np.array_equal(block.times_ns, start + dt_ns * np.arange(1, n + 1))
    assert np.array_equal(block.data, samples)
    # The same bytes through rclpy's message objects.
    unpacked = graph.unpack_block(graph.pack_block(start, dt_ns, channels, samples), channels)
    assert np.array_equal(unpacked.data, samples)


@FUZZ
@given(st.sampled_from(CHANNEL_SETS), st.integers(1, 20), st.data())
def test_a_non_finite_sample_is_refused_by_name(
    channels: tuple[str, ...], n: int, data: st.DataObject
) -> None:
    samples = np.zeros((n, len(channels)))
    i, j = data.draw(st.integers(0, n - 1)), data.draw(st.integers(0, len(channels) - 1))
    samples[i, j] = data.draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    raw = graph.encode_block(0, 1_000_000, channels, samples)
    with pytest.raises(graph.MessageContentError, match=channels[j]):
        graph.decode_block(raw, channels)


@FUZZ
@given(st.sampled_from(RECORD_SETS), st.integers(0, 2**31 * 10**9 - 1), st.data())
def test_records_round_trip_and_refuse_non_finite_values(
    channels: tuple[str, ...], stamp: int, data: st.DataObject
) -> None:
    values = data.draw(st.lists(finite, min_size=len(channels), max_size=len(channels)))
    assert graph.decode_record(graph.encode_record(stamp, channels, values), channels) == (
        stamp,
        tuple(values),
    )
    j = data.draw(st.integers(0, len(channels) - 1))
    values[j] = math.nan
    with pytest.raises(graph.MessageContentError, match=channels[j]):
        graph.decode_record(graph.encode_record(stamp, channels, values), channels)


@FUZZ
@given(st.integers(0, 2**31 * 10**9 - 1), st.floats(0.0, 1.0))
def test_the_battery_round_trips_its_state_of_charge(stamp: int, soc: float) -> None:
    raw = graph.encode_battery(stamp, cdr.BatteryReading(12.0, -3.0, 30.0, 60.0, soc, 2, 1))
    got_stamp, got = graph.decode_battery(raw)
    assert got_stamp == stamp
    assert got == np.float32(soc)


def test_a_time_offset_beyond_int64_is_refused_by_name() -> None:
    samples = np.zeros((3, len(graph.ROAD_CHANNELS)))
    raw = bytearray(graph.encode_block(0, 1_000_000, graph.ROAD_CHANNELS, samples))
    table = cdr.read_block(bytes(raw), graph.ROAD_CHANNELS)
    assert table is not None
    offset = raw.find(np.float64(1_000_000).tobytes())  # the first sample's time offset
    raw[offset : offset + 8] = np.float64(1e300).tobytes()
    with pytest.raises(graph.MessageContentError, match="time_offset_ns beyond"):
        graph.decode_block(bytes(raw), graph.ROAD_CHANNELS)
