"""``simulate --recorder process --record``: the recorder as a process of its own, in the flow
control.

The installed ``simulate`` starts the installed ``record --progress`` in the run's
namespace; the road waits for its progress (``recorder_lag_blocks``), so the bag holds
every block of every per-block topic; the recorder process is always ended and reaped; a
recorder that dies, or cannot start, ends the run with an error that names it; a bag that
lacks blocks is reported as a short recording, never passed as whole.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from regen_graph import graph
from regen_suspension.bag import BagReader, BagWriter

pytestmark = pytest.mark.ros

BLOCK_NS = 50_000_000  # the default exchange period (20 Hz)


def _command(install_dir: Path, tmp_path: Path, bag: Path, *args: str) -> list[str]:
    """The installed simulate recording into ``bag``, quiet, its summary under tmp_path."""
    exe = install_dir / "regen_suspension" / "lib" / "regen_suspension" / "simulate"
    return [
        *(str(exe), "--quiet", "--recorder", "process", "--record", str(bag)),
        *("--out", str(tmp_path / "out"), *args),
    ]


def _run(cmd: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)


def _start(cmd: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _recorders(bag: Path) -> list[int]:
    """The pids of processes recording into ``bag``."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            parts = cmdline.read_bytes().split(b"\0")
        except OSError:
            continue
        if any(p.endswith(b"/record") for p in parts) and str(bag).encode() in parts:
            found.append(int(cmdline.parent.name))
    return found


def _run_then(
    proc: subprocess.Popen[str], bag: Path, act: Callable[[int], None]
) -> tuple[int, str, str]:
    """Once the recorder records, ``act`` on its pid; then the run's end: pid, stdout, stderr."""
    try:
        pid = _wait_for_recorder(bag, proc)
        act(pid)
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:  # the test failed: leave nothing behind
            proc.kill()
            proc.communicate()
    return pid, out, err


def _wait_for_recorder(bag: Path, proc: subprocess.Popen[str], timeout_s: float = 120.0) -> int:
    """The recorder's pid, once the loop runs (its chunks reach the file)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        pids = _recorders(bag)
        if pids and sum(f.stat().st_size for f in bag.glob("*.mcap")) > 200_000:
            return pids[0]
        time.sleep(0.1)
    raise AssertionError("the recorder did not start recording")


@pytest.mark.parametrize("processes", ["composed", "multi"])
def test_a_recorded_run_holds_every_block_and_ends_its_recorder(
    install_dir: Path, tmp_path: Path, processes: str
) -> None:
    from regen_suspension.simulate import short_recording

    bag = tmp_path / "bag"
    res = _run(_command(install_dir, tmp_path, bag, "--processes", processes, "--duration", "10"))
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    assert f"into {bag}" in res.stderr  # the recorder's own last line, passed on
    assert _recorders(bag) == []  # ended and reaped
    n = 10 * 20
    assert short_recording(bag, n, BLOCK_NS) == []
    with BagReader(bag) as r:
        r.verify()
        assert r.problems == []
        counts = {name: t.message_count for name, t in r.topics.items()}
    # One message a block on every per-block topic; the law, command and battery have
    # the one for block 0 (or the start) too.
    for topic in (graph.ROAD_PROFILE, graph.SUSPENSION_STATE, graph.CONVERTER_STATE):
        assert counts[topic.name] == n, topic.name
    for topic in (graph.ACTUATOR_LAW, graph.HARVEST_COMMAND, graph.BATTERY_STATE):
        assert counts[topic.name] == n + 1, topic.name
    assert graph.RECORD_PROGRESS.name not in counts  # the recorder's own, not the graph's


def test_a_recorder_killed_mid_run_ends_the_run_naming_it(
    install_dir: Path, tmp_path: Path
) -> None:
    bag = tmp_path / "bag"
    proc = _start(_command(install_dir, tmp_path, bag, "--duration", "600"))
    pid, _, err = _run_then(proc, bag, lambda pid: os.kill(pid, signal.SIGKILL))
    assert proc.returncode == 1, err[-3000:]
    assert "Traceback" not in err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert f"the recorder process (record --out {bag}, pid {pid}) was killed by SIGKILL" in line
    assert f"record --recover {bag}" in line
    rec = subprocess.run(
        [
            str(install_dir / "regen_suspension" / "lib" / "regen_suspension" / "record"),
            "--recover",
            str(bag),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert rec.returncode == 0, rec.stderr
    with BagReader(bag) as r:
        road = sorted(m.log_time_ns for m in r.messages([graph.ROAD_PROFILE.name]))
    assert road and road == [k * BLOCK_NS for k in range(len(road))], "a gap in what was kept"


def test_a_recorder_that_cannot_start_ends_the_run_naming_it(
    install_dir: Path, tmp_path: Path
) -> None:
    bag = Path("/proc/no_such_dir/bag")  # cannot be created, even by root
    res = _run(_command(install_dir, tmp_path, bag, "--duration", "10"))
    assert res.returncode == 1, res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    (line,) = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert f"the recorder process (record --out {bag}" in line, line
    assert "ended with exit code 1" in line and "cannot create bag directory" in line, line


def test_without_the_flow_control_a_stalled_recorder_gives_a_short_recording(
    install_dir: Path, tmp_path: Path
) -> None:
    """recorder_lag_blocks = 0: the road does not wait for the recorder, which SIGSTOP then
    holds 4 s, far more than the writers' 1000 messages a topic: the run completes (its
    summary printed), and its bag is reported short, naming each topic and the blocks it
    lacks (exit code 1). After the stall the recorder either records what is still on its
    way or, when Fast DDS has stopped sending to the reader that did not answer, nothing
    more (simulate then waits 30 s for the last block): the same report either way."""
    bag = tmp_path / "bag"
    no_flow_control = ("--set", "road_profile_node.recorder_lag_blocks=0")
    proc = _start(_command(install_dir, tmp_path, bag, "--duration", "300", *no_flow_control))

    def stall(pid: int) -> None:
        os.kill(pid, signal.SIGSTOP)
        time.sleep(4.0)
        os.kill(pid, signal.SIGCONT)

    _, out, err = _run_then(proc, bag, stall)
    assert proc.returncode == 1, err[-3000:]
    assert "sim time" in out and "mean damper power" in out, err[-3000:]  # the summary
    (line,) = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert line.startswith(f"error: the recording {bag} is short: /road/profile "), line
    assert "/road/profile lacks blocks" in line and "/suspension/state lacks blocks" in line


def test_short_recording_names_the_blocks_a_bag_lacks(tmp_path: Path) -> None:
    from regen_suspension.record import msg_type_name
    from regen_suspension.simulate import short_recording

    data = graph.encode_block(
        0, 1_000_000, graph.ROAD_CHANNELS, np.zeros((50, len(graph.ROAD_CHANNELS)))
    )

    def write(bag: Path, skip: set[int], last: int) -> None:
        with BagWriter(bag) as w:
            channels = {
                t.name: w.add_topic(t.name, msg_type_name(t.msg_type))
                for t in graph.PER_BLOCK_TOPICS
            }
            for k in range(last + 1):
                for name, cid in channels.items():
                    if not (name == graph.ROAD_PROFILE.name and k in skip):
                        w.mcap.write(cid, k * BLOCK_NS, data)  # (the checker reads stamps)

    write(tmp_path / "whole", set(), 19)
    assert short_recording(tmp_path / "whole", 20, BLOCK_NS) == []
    write(tmp_path / "gaps", {3, 7, 8, 9}, 19)
    (line,) = short_recording(tmp_path / "gaps", 20, BLOCK_NS)
    assert line == f"the recording {tmp_path / 'gaps'} is short: /road/profile lacks blocks 3, 7-9"
    # A run that completed has every block up to its last; an interrupted one what it got.
    (line,) = short_recording(tmp_path / "whole", 25, BLOCK_NS)
    assert "lacks blocks 20-24" in line and line.count("lacks") == len(graph.PER_BLOCK_TOPICS)
    assert short_recording(tmp_path / "whole", None, BLOCK_NS) == []
