"""The Rerun bridge, headless: a known synthetic stream saved to .rrd and read back."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rc

from regen_graph import graph
from regen_suspension.record import Recorder
from regen_suspension.rerun_bridge import (
    TIMELINE,
    RerunBridge,
    RerunBridgeError,
    parse_sink,
)
from support import synthetic_graph as sg

pytestmark = pytest.mark.ros

N_BLOCKS = 100


def read_rrd(path: Path) -> tuple[dict[str, int], dict[str, np.ndarray], set[str], list[str]]:
    """Rows per entity, sim times (ns) per entity, timelines used, blueprint view names."""
    reader = rc.RrdReader(path)
    rows: dict[str, int] = {}
    times: dict[str, list[np.ndarray]] = {}
    timelines: set[str] = set()
    for chunk in reader.stream():
        if chunk.is_static:
            continue
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        timelines.update(chunk.timeline_names)
        batch = chunk.to_record_batch()
        if TIMELINE in batch.schema.names:
            col = batch.column(TIMELINE).cast("int64").to_numpy()
            times.setdefault(chunk.entity_path, []).append(col)
    views: list[str] = []
    for bp in reader.blueprints():
        for chunk in reader.stream(store=bp):
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.endswith("display_name"):
                    for v in batch.column(name).to_pylist():
                        views += [str(x) for x in (v if isinstance(v, list) else [v]) if x]
    return rows, {e: np.sort(np.concatenate(t)) for e, t in times.items()}, timelines, views


def test_bridge_saves_every_sample_on_sim_time(tmp_path: Path, ros: None) -> None:
    rrd = tmp_path / "run.rrd"
    bridge = RerunBridge.from_spec(f"save:{rrd}")
    rec = Recorder(tmp_path / "bag")  # the same stream, for the bag->rrd check below
    res = sg.run(N_BLOCKS, [bridge, rec], settle_s=0.3)
    assert res.blocks == N_BLOCKS
    counts = bridge.sample_counts
    bridge.destroy_node()
    rec.destroy_node()
    rows, times, timelines, views = read_rrd(rrd)

    samples = N_BLOCKS * sg.SAMPLES
    for ch in graph.STATE_CHANNELS:
        assert rows[f"/suspension/state/{ch}"] == samples, ch
    for ch in graph.ROAD_CHANNELS:
        assert rows[f"/road/profile/{ch}"] == samples, ch
    for ch in graph.CONVERTER_CHANNELS:
        assert rows[f"/converter/state/{ch}"] == N_BLOCKS, ch
    # As in the graph's lockstep: the commands for blocks 0 .. N (the last one comes out of
    # block N − 1), the battery's first report and one after each block.
    for ch in graph.COMMAND_CHANNELS:
        assert rows[f"/harvest/command/{ch}"] == N_BLOCKS + 1, ch
    assert rows["/battery/state/percentage"] == N_BLOCKS + 1
    assert rows["/battery/state/current"] == N_BLOCKS + 1
    assert rows["/suspension/body/imu/linear_acceleration/z"] == N_BLOCKS
    assert rows["/harvest/roughness/phi0_m3_per_rad"] == N_BLOCKS // 10
    assert rows["/harvest/mode"] == counts["/harvest/mode"] > 0  # text log of the modes
    assert rows == {e: n for e, n in counts.items()}  # nothing lost between bridge and file
    # every sample of a block at its own sim time: t_k + (i+1) dt, never the wall clock
    expected = np.arange(1, samples + 1, dtype=np.int64) * sg.DT_NS
    assert np.array_equal(times["/suspension/state/body_position_m"], expected)
    assert np.array_equal(
        times["/converter/state/duty_cycle"], np.arange(N_BLOCKS, dtype=np.int64) * sg.BLOCK_NS
    )
    assert timelines == {TIMELINE}
    for panel in (
        "Road and body/wheel motion",
        "Damper power",
        "Battery state of charge",
        "Battery current",
        "Mode and duty cycle",
    ):
        assert panel in views

    # the same stream converted from the bag gives the same entities and sample counts
    out = tmp_path / "from_bag.rrd"
    conv = subprocess.run(
        [
            sys.executable,
            "-m",
            "regen_suspension.rerun_bridge",
            "--bag",
            str(tmp_path / "bag"),
            "--save",
            str(out),
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert conv.returncode == 0, conv.stderr
    rows_bag, times_bag, _, _ = read_rrd(out)
    assert rows_bag == rows
    assert np.array_equal(
        times_bag["/suspension/state/body_position_m"],
        times["/suspension/state/body_position_m"],
    )


def test_sink_specs() -> None:
    assert parse_sink("spawn").kind == "spawn"
    assert parse_sink("connect").target == "rerun+http://127.0.0.1:9876/proxy"
    assert parse_sink("connect:10.0.0.2:9877").target == "rerun+http://10.0.0.2:9877/proxy"
    assert parse_sink("save:/tmp/x.rrd").target == "/tmp/x.rrd"
    for bad in ("", "save", "save:", "viewer", "spawn:now"):
        with pytest.raises(RerunBridgeError, match="allowed are"):
            parse_sink(bad)


def test_bridge_refuses_topics_outside_the_contract(tmp_path: Path, ros: None) -> None:
    with pytest.raises(RerunBridgeError, match="/not/ours"):
        RerunBridge(f"save:{tmp_path / 'x.rrd'}", ["/not/ours"])


def test_logger_files_foreign_stamps_at_sim_time(tmp_path: Path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from regen_suspension.rerun_bridge import RerunLogger, open_recording

    rrd = tmp_path / "x.rrd"
    rec, _ = open_recording(f"save:{rrd}", blueprint=False)
    logger = RerunLogger(rec)
    logger.log_message("/clock", Clock(clock=graph.to_time_msg(5 * 10**9)))
    diag = DiagnosticArray(status=[DiagnosticStatus(name="/node", message="ok")])
    diag.header.stamp = graph.to_time_msg(1_797_000_000 * 10**9)  # a wall-clock stamp
    logger.log_message("/diagnostics", diag)
    record = graph.pack_record(5 * 10**9 + 40_000_000, ["duty_cycle"], [0.4])
    logger.log_message("/converter/state", record)
    logger.log_message("/harvest/mode", String(data="regenerative"))
    logger.flush()
    rec.flush()
    rec.disconnect()
    rows, times, _, _ = read_rrd(rrd)
    assert rows == {"/diagnostics/node": 1, "/converter/state/duty_cycle": 1, "/harvest/mode": 1}
    assert times["/diagnostics/node"].tolist() == [5 * 10**9]
    assert times["/converter/state/duty_cycle"].tolist() == [5 * 10**9 + 40_000_000]
    assert times["/harvest/mode"].tolist() == [5 * 10**9]
    assert logger.foreign_stamps == 1
