"""What the launch file decides (issue 11): the checks, the node list, the exit policy.

launch and launch_ros are not on PyPI; the launch file only turns these into actions.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from regen_graph import graph
from regen_graph.lockstep import MAX_RECORDER_LAG_BLOCKS
from regen_suspension import launch_support as ls


def test_a_missing_params_file_is_an_error_before_anything_starts(tmp_path: Path) -> None:
    """Issue 11: ``params_file:=<missing file>`` gave a warning and ran the defaults."""
    assert ls.check_params_file("") is None
    with pytest.raises(ls.LaunchError, match="does not exist"):
        ls.check_params_file(str(tmp_path / "missing.yaml"))
    with pytest.raises(ls.LaunchError, match="is a directory"):
        ls.check_params_file(str(tmp_path))
    bad = tmp_path / "bad.yaml"
    bad.write_text("just: text\n", encoding="utf-8")
    with pytest.raises(ls.LaunchError, match="ros__parameters"):
        ls.check_params_file(str(bad))
    good = tmp_path / "good.yaml"
    good.write_text("road_profile_node:\n  ros__parameters:\n    duration: 5.0\n")
    assert ls.check_params_file(str(good)) == good.resolve()


def test_a_record_directory_that_holds_something_is_an_error(tmp_path: Path) -> None:
    """Issue 11: ``record:=<existing dir>`` ran the scenario without a bag, exit 0."""
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "x.mcap").write_bytes(b"x")
    with pytest.raises(ls.LaunchError, match="not an empty directory"):
        ls.check_record_dir(str(tmp_path / "old"))
    assert ls.check_record_dir(str(tmp_path / "new")) == (tmp_path / "new").resolve()
    assert ls.check_record_dir("") is None


def test_rerun_arguments() -> None:
    assert ls.bridge_arguments("false") is None
    assert ls.bridge_arguments("true") == ["--spawn"]
    assert ls.bridge_arguments("save:/tmp/x.rrd") == ["--save", "/tmp/x.rrd"]
    assert ls.bridge_arguments("connect:1.2.3.4:9876") == [
        "--connect",
        "rerun+http://1.2.3.4:9876/proxy",
    ]
    with pytest.raises(ls.LaunchError, match="rerun:=maybe"):
        ls.bridge_arguments("maybe")


def test_the_nodes_wait_for_the_listeners_and_the_road_ends_the_run(tmp_path: Path) -> None:
    params = tmp_path / "p.yaml"
    procs = ls.processes(params, tmp_path / "bag", ["--spawn"])
    by_role = {p.role: p for p in procs}
    assert [p.name for p in procs if p.role in ("node", "road")] == [
        n for n in graph.NODE_NAMES if n != "road_profile_node"
    ] + ["road_profile_node"]
    listeners = [graph.SUMMARY, ls.RECORDER, ls.BRIDGE]
    assert [p.name for p in procs[:3]] == listeners
    for p in procs:
        if p.role in ("node", "road"):
            assert p.parameters[0] == str(params)  # the user's file, then ours
            assert p.parameters[-1]["wait_for"] == listeners
            assert p.node_name == p.name
        else:
            assert p.node_name is None  # a name would rename every node of the process
    assert by_role["road"].parameters[-1]["shutdown_when_done"] is True
    # The recorder reports its progress and the road waits for it (the flow control).
    assert by_role["recorder"].arguments == ("--out", str(tmp_path / "bag"), "--progress")
    assert by_role["road"].parameters[-1]["recorder_lag_blocks"] == MAX_RECORDER_LAG_BLOCKS
    bare = ls.processes(None, None, None)
    assert [p.role for p in bare].count("summary") == 1 and len(bare) == 5
    assert bare[-1].parameters[-1]["wait_for"] == [graph.SUMMARY]
    assert "recorder_lag_blocks" not in bare[-1].parameters[-1]  # no recorder: not held


def test_the_exit_policy() -> None:
    p = ls.ExitPolicy()
    assert p.on_exit("road_profile_node", "road", 0) is None  # the summary ends the launch
    assert p.on_exit("summary_collector", "summary", 0) == "the run is complete"
    assert p.code == 0
    assert p.on_exit("recorder", "recorder", 0) is None  # during the shutdown
    p = ls.ExitPolicy()
    reason = p.on_exit("recorder", "recorder", 3)
    assert reason == "recorder exited with code 3: the launch ends" and p.code == 3
    assert p.on_exit("summary_collector", "summary", 1) is None and p.code == 3
    p = ls.ExitPolicy()
    assert "error" in (p.on_exit("summary_collector", "summary", 1) or "") and p.code == 1
    p = ls.ExitPolicy()
    p.on_exit("quarter_car_node", "node", -9)
    assert p.code == 1  # killed by a signal: still a failure
    p = ls.ExitPolicy()  # Ctrl-C: the summary of what was simulated, exit 130
    assert "interrupted" in (p.on_exit("summary_collector", "summary", 130) or "")
    assert p.code == 130


def test_the_exit_hook_ends_the_process_with_the_policys_code() -> None:
    code = (
        "import atexit; from regen_suspension.launch_support import ExitPolicy\n"
        "p = ExitPolicy(); p.on_exit('recorder', 'recorder', 4); atexit.register(p.exit_hook)\n"
        "print('bye')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 4 and res.stdout == "bye\n"
