"""The workspace as colcon builds it and as ``ros2 run`` / ``ros2 launch`` resolve it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

PACKAGES = (
    "regen_graph",
    "road_profile_node",
    "quarter_car_node",
    "harvest_controller",
    "boost_converter_node",
    "regen_suspension",
)
NODES = ("road_profile_node", "quarter_car_node", "harvest_controller", "boost_converter_node")
TOOLS = ("simulate", "study", "record", "replay", "rerun_bridge", "benchmark")

pytestmark = pytest.mark.e2e


def test_colcon_lists_the_six_ament_python_packages(repo_root: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "colcon", "list", "--base-paths", "src"],
        cwd=repo_root,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    found = {line.split()[0]: line.split()[-1] for line in out.splitlines() if line.strip()}
    assert found == {p: "(ros.ament_python)" for p in PACKAGES}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_ament_index_and_share(install_dir: Path, pkg: str) -> None:
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    marker = install_dir / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg
    assert marker.is_file()
    assert Path(get_package_prefix(pkg)) == install_dir / pkg
    share = Path(get_package_share_directory(pkg))
    assert (share / "package.xml").is_file()


def test_system_package_installs_launch_and_config(install_dir: Path) -> None:
    share = install_dir / "regen_suspension" / "share" / "regen_suspension"
    assert (share / "launch" / "regen_suspension.launch.py").is_file()
    for name in ("road_b_d_b.yaml", "dead_zone.yaml"):  # example overrides
        assert (share / "config" / name).is_file()


@pytest.mark.parametrize(
    ("pkg", "exe"),
    [(n, n) for n in NODES] + [("regen_suspension", t) for t in TOOLS],
)
def test_executables_where_ros2_run_finds_them(install_dir: Path, pkg: str, exe: str) -> None:
    path = install_dir / pkg / "lib" / pkg / exe
    assert path.is_file() and os.access(path, os.X_OK)


@pytest.mark.parametrize("tool", TOOLS)
def test_tools_answer_help(install_dir: Path, tool: str) -> None:
    path = install_dir / "regen_suspension" / "lib" / "regen_suspension" / tool
    res = subprocess.run(
        [str(path), "--help"], capture_output=True, text=True, timeout=60, check=False
    )
    assert res.returncode == 0, res.stderr
    assert "usage" in res.stdout.lower()


@pytest.mark.parametrize("node", NODES)
def test_nodes_start_and_end_cleanly_on_sigint(install_dir: Path, node: str) -> None:
    path = install_dir / node / "lib" / node / node
    # No params file: the nodes' own defaults are the default scenario.
    proc = subprocess.Popen(
        [str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # SIGINT once the node is in the ROS graph: a signal during its imports would get
    # Python's default (KeyboardInterrupt), not the node's handling (a sleep of 3 s was
    # not always enough on a loaded machine).
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("layout_probe", context=context)
    try:
        deadline = time.monotonic() + 60.0
        while node not in probe.get_node_names() and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()[1]
            time.sleep(0.1)
        assert node in probe.get_node_names(), probe.get_node_names()
    finally:
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
    # In the graph means its rcl node exists, so rclpy was started through stop.init and
    # the handler is in place.
    assert proc.poll() is None, proc.communicate()[1]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("node", "param", "value"),
    [
        ("road_profile_node", "speed_kmh", "-5.0"),
        ("quarter_car_node", "m1", "-1.0"),
    ],
)
def test_bad_start_parameter_ends_node_with_a_reason(
    install_dir: Path, node: str, param: str, value: str
) -> None:
    path = install_dir / node / "lib" / node / node
    res = subprocess.run(
        [str(path), "--ros-args", "-p", f"{param}:={value}"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert res.returncode != 0
    assert param in res.stderr and value.lstrip("-").rstrip("0").rstrip(".") in res.stderr
