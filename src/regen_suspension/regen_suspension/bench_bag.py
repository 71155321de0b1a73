"""Bag benchmark: what writing a message costs, on the ``mcap`` library and by hand.

Three writers take the same stream (the recorded graph's twelve topics, their message
sizes, one message every 1/240 s of sim time) in this process, alternately, and the
median per-message time of each is printed with its ratio to the floor:

* ``McapFileWriter``: the recorder's path (its messages packed into the library
  ``Writer``'s open chunk, :func:`~regen_suspension.bag.writer.fast_add_message`, with
  the 0.5 s sim-time flush policy and the counts the bag's metadata needs);
* ``mcap.Writer`` alone (``add_message``, ``flush`` at the same chunks): what the
  recorder's writer would cost on the library's own per-message path;
* the floor: message records packed by hand into a chunk buffer that is written out
  whole at each flush, as the former hand-written ``bag.py`` did; no format around it.

The recorded share: at the graph's message rate and a real-time factor, the fraction of
wall time the writer takes (the lockstep graph's recorded/unrecorded ratio is measured by
``benchmark graph``).
"""

from __future__ import annotations

import statistics
import struct
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from mcap.writer import CompressionType, Writer

from regen_suspension.bag import McapFileWriter

SIZES = (2_120, 3_720, 330, 330, 330, 300, 300, 12, 420, 420, 800, 60)
"""Serialized sizes (bytes) of the graph's twelve recorded topics, as recorded."""
PERIOD_NS = 1_000_000_000 // 240
FLUSH_NS = 500_000_000
_MSG_HEAD = struct.Struct("<BQHIQQ")


def _stream(n: int) -> list[tuple[int, int, bytes]]:
    payloads = [bytes(range(256)) * (s // 256) + bytes(s % 256) for s in SIZES]
    return [(1 + k % len(SIZES), k * PERIOD_NS, payloads[k % len(SIZES)]) for k in range(n)]


def _ours(path: Path, stream: list[tuple[int, int, bytes]]) -> float:
    w = McapFileWriter(path, flush_period_ns=FLUSH_NS)
    sid = w.add_schema("std_msgs/msg/String", "ros2msg", b"string data")
    for k in range(len(SIZES)):
        w.add_channel(f"/t{k}", sid, "cdr", {})
    write = w.write
    t0 = time.perf_counter()
    for cid, t, data in stream:
        write(cid, t, data)
    w.close()
    return time.perf_counter() - t0


def _library(path: Path, stream: list[tuple[int, int, bytes]]) -> float:
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=768 * 1024, compression=CompressionType.NONE)
        w.start("ros2", "bench")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        for k in range(len(SIZES)):
            w.register_channel(f"/t{k}", "cdr", sid)
        add = w.add_message
        flush_at = FLUSH_NS
        t0 = time.perf_counter()
        for cid, t, data in stream:
            add(cid, t, data, t)
            if t >= flush_at:
                w.flush()
                flush_at = t + FLUSH_NS
        w.finish()
        return time.perf_counter() - t0


def _floor(path: Path, stream: list[tuple[int, int, bytes]]) -> float:
    with open(path, "wb") as f:
        chunk = bytearray()
        entries: list[tuple[int, int, int]] = []
        pack = _MSG_HEAD.pack
        flush_at = FLUSH_NS
        t0 = time.perf_counter()
        for cid, t, data in stream:
            entries.append((cid, t, len(chunk)))
            chunk += pack(0x05, 22 + len(data), cid, 0, t, t)
            chunk += data
            if t >= flush_at:
                f.write(chunk)
                f.flush()
                chunk = bytearray()
                entries = []
                flush_at = t + FLUSH_NS
        f.write(chunk)
        return time.perf_counter() - t0


WRITERS: dict[str, Callable[[Path, list[tuple[int, int, bytes]]], float]] = {
    "McapFileWriter (fast add_message + the flush policy)": _ours,
    "mcap.Writer alone": _library,
    "floor: records packed by hand, no indexes": _floor,
}


def run(
    n_messages: int = 50_000,
    rounds: int = 7,
    messages_per_sim_s: float = 204.0,
    real_time_factor: float = 20.0,
) -> dict[str, float]:
    """Measure and print; returns µs per message of each writer and the ratios."""
    stream = _stream(n_messages)
    times: dict[str, list[float]] = {name: [] for name in WRITERS}
    with tempfile.TemporaryDirectory(prefix="regen_bench_bag_") as tmp:
        for r in range(rounds):  # alternating, so that each sees the same machine
            for i, (name, fn) in enumerate(WRITERS.items()):
                path = Path(tmp) / f"{r}_{i}.mcap"
                times[name].append(fn(path, stream) / n_messages * 1e6)
                path.unlink()
    med = {name: statistics.median(v) for name, v in times.items()}
    floor = med[list(WRITERS)[-1]]
    print(
        f"bag benchmark: {n_messages} messages of the graph's sizes, 0.5 s chunks, "
        f"median of {rounds} alternating rounds"
    )
    print(f"{'writer':52s} {'µs/msg':>8s} {'× floor':>8s} {'share':>7s}")
    out: dict[str, float] = {}
    keys = ("ours_us", "library_us", "floor_us")
    for key, (name, us) in zip(keys, med.items(), strict=True):
        share = us * 1e-6 * messages_per_sim_s * real_time_factor
        print(f"{name:52s} {us:8.2f} {us / floor:8.2f} {100 * share:6.2f}%")
        out[key] = us
    out["ours_vs_floor"] = med[next(iter(WRITERS))] / floor
    out["library_vs_ours"] = out["library_us"] / out["ours_us"]
    print(f"the recorder's writer takes 1/{out['library_vs_ours']:.2f} of mcap.Writer's time")
    print(
        f"share: the writer's fraction of wall time at {messages_per_sim_s:g} messages per "
        f"sim second and {real_time_factor:g}× real time (lockstep, composed)"
    )
    return out


HISTORY_DESCRIPTION = (
    "Writing the recorded graph's stream: the recorder's writer (records packed into mcap's "
    "Writer's open chunk, with the 0.5 s sim-time flush policy), mcap's Writer.add_message "
    "alone and the floor (records packed by hand, no indexes), median microseconds per "
    "message over alternating rounds in one process."
)
HISTORY_COLUMNS = (
    "recorder (us/msg)",
    "mcap Writer (us/msg)",
    "floor (us/msg)",
    "recorder / floor",
    "mcap Writer / recorder",
)


def history_rows(result: dict[str, float]) -> list[list[str]]:
    """The history's cells of one run."""
    return [
        [
            f"{result['ours_us']:.2f}",
            f"{result['library_us']:.2f}",
            f"{result['floor_us']:.2f}",
            f"{result['ours_vs_floor']:.2f}",
            f"{result['library_vs_ours']:.2f}",
        ]
    ]
