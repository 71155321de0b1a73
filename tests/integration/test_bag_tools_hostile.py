"""Every bag tool on a damaged or hostile bag: it says what was lost, within bounded memory.

The tools run as processes (``record --recover``, ``replay --info``, ``rerun_bridge --bag``),
and their peak resident memory is the child's own ``ru_maxrss`` (``os.wait4``), compared
with the same tool on a sound bag of the same kind.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from hostile_bags import HOSTILE
from regen_suspension.bag import BagWriter, StorageOptions

TOOLS = {
    "record --recover": lambda bag, tmp: ["regen_suspension.record", "--recover", str(bag)],
    "replay --info": lambda bag, tmp: ["regen_suspension.replay", str(bag), "--info"],
    "rerun_bridge --bag": lambda bag, tmp: [
        "regen_suspension.rerun_bridge",
        "--bag",
        str(bag),
        "--save",
        str(tmp / "out.rrd"),
    ],
}
N = 200  # JointState messages, 20 ms apart: 4 s, 8 chunks at the 0.5 s flush period
T = 20_000_000


def joint_bag(path: Path) -> Path:
    w = BagWriter(path, StorageOptions(flush_period_s=0.5))
    cid = w.add_topic("/joints", "sensor_msgs/msg/JointState")
    for k in range(N):
        msg = JointState(name=["a", "b"], position=[k * 1.0, -k * 1.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * T, 1_000_000_000)
        w.write(cid, k * T, serialize_message(msg))
    w.close()
    return path


def run_tool(argv: list[str]) -> tuple[int, str, str, int]:
    """(exit code, stdout, stderr, peak RSS in KiB) of ``python -m argv``."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen([sys.executable, "-m", *argv], stdout=out, stderr=err, env=env)
        killer = threading.Timer(300.0, proc.kill)  # a hang fails instead of blocking
        killer.start()
        try:
            _pid, status, usage = os.wait4(proc.pid, 0)  # the child's own peak RSS
        finally:
            killer.cancel()
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return proc.returncode, out.read(), err.read(), usage.ru_maxrss


def damaged_copy(src: Path, dst: Path) -> tuple[Path, int]:
    """A copy of a bag with one bit flipped inside its third chunk; returns (bag, offset)."""
    shutil.copytree(src, dst)
    mcap = dst / f"{src.name}_0.mcap"
    data = bytearray(mcap.read_bytes())
    pos, chunks = 8, []
    while pos + 9 <= len(data):
        op, length = data[pos], int.from_bytes(data[pos + 1 : pos + 9], "little")
        if op == 0x06:
            chunks.append((pos, 9 + length))
        if op == 0x0F:
            break
        pos += 9 + length
    off, length = chunks[2]
    data[off + length // 2] ^= 0x10
    mcap.write_bytes(bytes(data))
    return dst, off


@pytest.mark.parametrize("tool", sorted(TOOLS))
def test_every_tool_reports_a_damaged_chunk_and_what_it_lost(tool: str, tmp_path: Path) -> None:
    sound = joint_bag(tmp_path / "sound")
    bag, off = damaged_copy(sound, tmp_path / "damaged")
    code, out, err, _rss = run_tool(TOOLS[tool](bag, tmp_path))
    text = out + err
    assert "Traceback" not in err
    assert code == 0, err
    assert f"chunk at byte {off}" in text and "damaged (CRC mismatch" in text, text
    assert "messages are lost" in text
    m = re.search(r"1 damaged or missing part: (\d+) messages lost between ([0-9.]+) s", text)
    assert m is not None, text
    lost = int(m.group(1))
    assert 20 <= lost <= 30  # one 0.5 s chunk of 20 ms messages
    assert f"its {lost} messages are lost" in text
    if tool == "rerun_bridge --bag":
        assert f"logged {2 * (N - lost)} samples" in out  # two joints per message


def test_hostile_bags_stay_within_bounded_memory(tmp_path: Path) -> None:
    sound = joint_bag(tmp_path / "sound")
    baseline = {t: run_tool(argv(sound, tmp_path))[3] for t, argv in TOOLS.items()}
    for case in ("zstd chunk claiming 2 GiB (and holding it)", "lz4 chunk of 64 MiB of zeros"):
        for tool, argv in TOOLS.items():
            bag = tmp_path / "hostile"
            shutil.rmtree(bag, ignore_errors=True)
            bag.mkdir()
            (bag / "hostile_0.mcap").write_bytes(HOSTILE[case]())
            code, _out, err, rss = run_tool(argv(bag, tmp_path))
            assert "Traceback" not in err, err
            assert code in (0, 1), err
            grown_mib = (rss - baseline[tool]) / 1024
            assert grown_mib < 128, (
                f"{tool} on {case}: {grown_mib:.0f} MiB more than on a sound bag"
            )
