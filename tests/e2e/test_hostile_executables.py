"""Every bad input to an installed executable: one clear line, a non-zero exit, no traceback.

The rows are the command-line part of docs/robustness.md. Each runs the executable as
``ros2 run`` would (``install/<pkg>/lib/<pkg>/<exe>``) and is refused before any graph
runs (a second or two each), except the last rows, which need a run: a summary JSON that
cannot be written, and a node process stopped with SIGSTOP in the middle of a run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

PACKAGE_OF = {
    "road_profile_node": "road_profile_node",
    "quarter_car_node": "quarter_car_node",
    "harvest_controller": "harvest_controller",
    "boost_converter_node": "boost_converter_node",
}


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory of hostile files: not UTF-8, a directory, an alias, a FIFO, a text 'bag'."""
    d = tmp_path_factory.mktemp("hostile")
    (d / "notutf8.yaml").write_bytes(b"\xff\xfe\x00bad")
    (d / "dir.yaml").mkdir()
    (d / "alias.yaml").write_text(
        "base: &b\n  ros__parameters:\n    seed: 3\nroad_profile_node: *b\n", encoding="utf-8"
    )
    os.mkfifo(d / "fifo.yaml")
    (d / "file").write_text("a file, not a directory\n", encoding="utf-8")
    (d / "bag.mcap").write_text("not a bag\n", encoding="utf-8")
    return d


# (executable, arguments, extra environment, what the one line says)
CASES: list[tuple[str, list[str], dict[str, str], str]] = [
    ("simulate", ["--duration", "nan"], {}, "duration = nan is not finite"),
    ("simulate", ["--duration", "inf"], {}, "duration = inf is not finite"),
    ("simulate", ["--duration", "abc"], {}, "argument --duration: invalid float value"),
    ("simulate", ["--set", "road_profile_node.physics_rate_hz=0"], {}, "physics_rate_hz = 0.0"),
    ("simulate", ["--set", "road_profile_node.exchange_rate_hz=0"], {}, "exchange_rate_hz = 0.0"),
    (
        "simulate",
        ["--set", "road_profile_node.exchange_rate_hz=2000"],
        {},
        "whole number of samples",
    ),
    ("simulate", ["--set", "road_profile_node.physics_rate_hz=1e5"], {}, "switching_frequency_hz"),
    ("simulate", ["--set", "quarter_car_node.m1=1.0e-300"], {}, "m1 = 1e-300 kg"),
    ("simulate", ["--set", "quarter_car_node.m1=1e-4"], {}, "raise physics_rate_hz above"),
    ("simulate", ["--set", "quarter_car_node.state_decimation=1000"], {}, "does not divide"),
    ("simulate", ["--set", "quarter_car_node.state_decimation=7"], {}, "does not divide"),
    ("simulate", ["--set", "quarter_car_node.state_decimation=5"], {}, "band_hz high edge"),
    (
        "simulate",
        ["--set", "boost_converter_node.machine_constant_n_per_a=1e308"],
        {},
        "machine_constant_n_per_a = 1e+308",
    ),
    ("simulate", ["--set", "boost_converter_node.coil_inductance_h=0.1"], {}, "wheel hop"),
    ("simulate", ["--set", "road_profile_node.seed=[1"], {}, "not valid YAML, line 1, column 3"),
    (
        "simulate",
        ["--set", "road_profile_node.seed=!!python/object/apply:os.system [ls]"],
        {},
        "tag",
    ),
    ("simulate", ["--params-file", "{h}/notutf8.yaml"], {}, "not UTF-8 text"),
    ("simulate", ["--params-file", "{h}/dir.yaml"], {}, "is a directory"),
    ("simulate", ["--params-file", "{h}/alias.yaml"], {}, "anchors and aliases"),
    ("simulate", ["--params-file", "{h}/fifo.yaml"], {}, "not a regular file"),
    ("simulate", ["--params-file", "/dev/zero"], {}, "not a regular file"),
    ("simulate", ["--out", "{h}/file"], {}, "cannot write"),
    ("simulate", ["--timeout", "nan"], {}, "argument --timeout"),
    ("simulate", ["--rerun", "bogus", "--duration", "0.1"], {}, "rerun sink 'bogus'"),
    ("simulate", ["--replay-road", "{h}/bag.mcap"], {}, "not an MCAP file"),
    ("simulate", [], {"ROS_DOMAIN_ID": "abc"}, "ROS_DOMAIN_ID = 'abc'"),
    ("simulate", [], {"ROS_DOMAIN_ID": "-1"}, "ROS_DOMAIN_ID = '-1'"),
    ("simulate", [], {"ROS_DOMAIN_ID": "300"}, "allowed a whole number 0 to 232"),
    ("simulate", ["--duration", "0.1"], {"ROS_LOG_DIR": "{h}/file/log"}, "rcl cannot start"),
    ("record", ["--ros-args", "-p", "foo"], {}, "bad ROS arguments"),
    ("record", ["--ros-args", "--params-file", "{h}/alias.yaml"], {}, "bad ROS arguments"),
    ("record", ["--chunk-size", "0", "-o", "{h}/r1"], {}, "chunk_size = 0 B"),
    ("record", ["--flush-period", "nan", "-o", "{h}/r2"], {}, "flush_period_s = nan"),
    ("record", ["-o", "{h}/file"], {}, "it is a file"),
    ("record", ["--topics", "", "-o", "{h}/r4"], {}, "no topic named in ''"),
    ("record", ["--topics", "/a//b", "-o", "{h}/r5"], {}, "'/a//b' is not a topic name"),
    ("record", ["-o", "{h}/r3"], {"ROS_LOG_DIR": "{h}/file/log"}, "rcl cannot start"),
    ("replay", ["{h}/bag.mcap"], {}, "not an MCAP file"),
    ("replay", ["{h}/fifo.yaml", "--info"], {}, "is empty"),
    ("replay", ["{h}/bag.mcap", "--linger", "nan"], {}, "argument --linger"),
    ("replay", ["{h}/bag.mcap", "--wait-subscribers", "-1"], {}, "argument --wait-subscribers"),
    ("replay", ["{h}/bag.mcap", "--ros-args", "-p", "foo"], {}, "bad ROS arguments"),
    ("rerun_bridge", ["--save", "{h}/o.rrd", "--bag", "{h}/bag.mcap"], {}, "not an MCAP file"),
    ("study", ["harvest", "--out", "{h}/file/sub", "--no-figures"], {}, "Not a directory"),
    ("study", ["harvest", "--length", "1e300", "--no-figures"], {}, "fit in memory"),
    ("study", ["control", "--out", "{h}/c", "--mechanical-damping", "nan"], {}, "finite damping"),
    ("study", ["control", "--out", "{h}/c", "--seed", "-1"], {}, "--seed must be an integer"),
    ("study", ["circuits", "--damping", "nan", "--out", "{h}/c2"], {}, "finite number >= 0"),
    ("benchmark", ["graph", "--runs", "0"], {}, "argument --runs"),
    ("benchmark", ["graph", "--duration", "nan"], {}, "argument --duration"),
    ("benchmark", ["road", "--json", "{h}/file/x.json"], {}, "cannot write"),
    ("quarter_car_node", ["--ros-args", "-p", "m1:=1.0e-300"], {}, "m1 = 1e-300 kg"),
    (
        "boost_converter_node",
        ["--ros-args", "-p", "machine_constant_n_per_a:=1e308"],
        {},
        "1e+308",
    ),
    ("road_profile_node", ["--ros-args", "-p", "physics_rate_hz:=0.0"], {}, "physics_rate_hz"),
    # rclpy.init's RCLError traceback (the nodes printed rcl's frames on two lines).
    ("road_profile_node", ["--ros-args", "-p", "foo"], {}, "bad ROS arguments: Couldn't parse"),
    ("quarter_car_node", ["--ros-args", "--log-level", "bogus"], {}, "bad ROS arguments"),
    ("harvest_controller", ["--ros-args", "--params-file", "{h}/alias.yaml"], {}, "bad ROS"),
    ("boost_converter_node", [], {"ROS_LOG_DIR": "{h}/file/log"}, "rcl cannot start"),
    ("rerun_bridge", ["--ros-args", "-p", "foo"], {}, "bad ROS arguments"),
    ("rerun_bridge", ["--save", "{h}/b.rrd"], {"ROS_LOG_DIR": "{h}/file/log"}, "rcl cannot start"),
    ("summary", ["--ros-args", "-r"], {}, "bad ROS arguments"),
    ("summary", [], {"ROS_LOG_DIR": "{h}/file/log"}, "rcl cannot start"),
    ("summary", ["--timeout", "nan"], {}, "argument --timeout"),  # waited for ever
]


def _path(install_dir: Path, exe: str) -> Path:
    pkg = PACKAGE_OF.get(exe, "regen_suspension")
    return install_dir / pkg / "lib" / pkg / exe


def _last_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("[INFO]")]
    return lines[-1] if lines else ""


@pytest.mark.parametrize(
    ("exe", "args", "env", "says"), CASES, ids=[f"{c[0]} {' '.join(c[1])}"[:60] for c in CASES]
)
def test_a_bad_input_ends_in_one_line_and_a_non_zero_exit(
    install_dir: Path,
    hostile: Path,
    tmp_path: Path,
    exe: str,
    args: list[str],
    env: dict[str, str],
    says: str,
) -> None:
    environ = {**os.environ, **{k: v.format(h=hostile) for k, v in env.items()}}
    argv = [str(_path(install_dir, exe)), *(a.format(h=hostile) for a in args)]
    if exe == "simulate":
        argv += ["--quiet"] + ([] if "--out" in args else ["--out", str(tmp_path / "out")])
    res = subprocess.run(
        argv, capture_output=True, text=True, timeout=120, check=False, env=environ, cwd=tmp_path
    )
    out = res.stdout + res.stderr
    assert res.returncode != 0, out
    assert "Traceback" not in out, out
    assert says in _last_line(res.stderr) or says in _last_line(res.stdout), out


def test_an_unwritable_summary_json_still_prints_the_summary(
    install_dir: Path, hostile: Path, tmp_path: Path
) -> None:
    res = subprocess.run(
        [
            str(_path(install_dir, "simulate")),
            "--duration",
            "0.5",
            "--quiet",
            "--out",
            str(tmp_path / "out"),
            "--summary-json",
            str(hostile / "file" / "summary.json"),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert res.returncode == 1, res.stderr
    assert "mean damper power" in res.stdout
    assert "cannot write" in _last_line(res.stderr) and "Traceback" not in res.stderr
    assert (tmp_path / "out" / "summary.json").is_file()  # where it can be written, it is


def _children(pid: int) -> dict[str, int]:
    """The node processes of ``pid``, by executable name."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid:
            try:
                cmd = (stat.parent / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            for part in cmd:
                name = Path(part.decode(errors="replace")).name
                if name in PACKAGE_OF:
                    found[name] = int(stat.parent.name)
    return found


@pytest.mark.slow
def test_a_stopped_node_process_is_named_within_seconds(install_dir: Path, tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [
            str(_path(install_dir, "simulate")),
            "--processes",
            "multi",
            "--duration",
            "1000",
            "--quiet",
            "--out",
            str(tmp_path / "out"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    children: dict[str, int] = {}
    try:
        deadline = time.monotonic() + 90.0
        while len(children) < 4 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
            children = _children(proc.pid)
        assert len(children) == 4, children
        time.sleep(3.0)  # the road runs: the loop is under way
        os.kill(children["quarter_car_node"], signal.SIGSTOP)
        stopped = time.monotonic()
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # the test failed: leave no node behind
            for pid in children.values():
                os.kill(pid, signal.SIGKILL)
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, err
    assert "node process quarter_car_node" in err and "is stopped" in err, err
    assert "Traceback" not in err
    # Named at the next progress check (1 s); the stopped process is continued before its
    # SIGINT, so it ends at once instead of after the 10 s its SIGINT waited before SIGKILL.
    assert time.monotonic() - stopped < 15.0
