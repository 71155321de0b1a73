"""``simulate --record`` onto a filesystem that fills up mid-run (a real one: tmpfs).

The run must go on, print its summary and write ``--summary-json`` (on another disk);
the recorder closes the bag as far as it got and says so in one line; the exit code says
the recording is incomplete. Needs root to mount a tmpfs; skipped elsewhere (the injected
ENOSPC of ``tests/unit/test_bag_full_disk.py`` runs everywhere).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from regen_suspension.bag import NS_PER_S, BagReader

pytestmark = pytest.mark.ros

DURATION_S = 10.0
BLOCK_NS = 50_000_000  # the default exchange period (20 Hz)


@pytest.fixture()
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs: full after about 4 s of a recorded run (about 250 kB per sim second)."""
    mount = tmp_path / "small_disk"
    mount.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)],
        capture_output=True,
        text=True,
        check=False,
    )
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_full_disk_keeps_the_summary_and_closes_the_bag(small_disk: Path, tmp_path: Path) -> None:
    bag = small_disk / "bag"
    summary_json = tmp_path / "elsewhere" / "summary.json"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "regen_suspension.simulate",
            "--duration",
            str(DURATION_S),
            "--quiet",
            "--record",
            str(bag),
            "--summary-json",
            str(summary_json),
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    assert "sim time" in res.stdout and "mean damper power" in res.stdout  # the summary
    data = json.loads(summary_json.read_text())
    assert data["sim_time_s"] == pytest.approx(DURATION_S)
    assert json.loads((tmp_path / "out" / "summary.json").read_text()) == data
    (error,) = [line for line in res.stderr.splitlines() if line.startswith("error:")]
    assert "No space left on device" in error
    assert "is closed with what reached the disk" in error, error
    m = re.search(r"recording stopped at ([0-9.]+) s sim time", error)
    assert m is not None
    stopped_ns = round(float(m.group(1)) * NS_PER_S)
    assert 0 < stopped_ns < DURATION_S * NS_PER_S
    with BagReader(bag) as r:
        assert r.complete and r.problems == [], r.problems
        road = [m.log_time_ns for m in r.messages(["/road/profile"])]
        assert f"{r.message_count} messages" in error
    assert road == [k * BLOCK_NS for k in range(len(road))], "a gap in what was kept"
    assert stopped_ns - road[-1] <= NS_PER_S // 2 + 2 * BLOCK_NS, "more than 0.5 s lost"
