"""What a ROS user does with the installed executables (issue 11), over real DDS.

``ros2 run`` runs ``install/<pkg>/lib/<pkg>/<exe>`` with the same arguments, so the tests
start those; parameters are read over the nodes' parameter services, as ``ros2 param``
does (rclpy clients). The ``ros2`` command line itself is not on PyPI.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile

from regen_graph import graph
from support.processes import environ, exe, graph_processes, probe, start, stop

pytestmark = [pytest.mark.e2e, pytest.mark.ros]

ROAD = "/road_profile_node"
TYPO = "road_profile_node:\n  ros__parameters:\n    durtion: 10.0\n"


def yaml_file(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_ros_run_applies_later_files_and_p_over_every_section(
    install_dir: Path, tmp_path: Path
) -> None:
    """Issue 11: a later file's ``/**`` did not override an earlier file's node section,
    and ``-p`` lost to any node section (rcl applies ``/**`` and ``-p`` first)."""
    own = yaml_file(
        tmp_path,
        "own.yaml",
        "road_profile_node:\n  ros__parameters:\n    duration: 120.0\n    road_class: C\n"
        "    seed: 3\nquarter_car_node:\n  ros__parameters:\n    m1: 300.0\n",
    )
    wild = yaml_file(
        tmp_path,
        "wild.yaml",
        "/**:\n  ros__parameters:\n    duration: 10.0\n    road_class: D\n    m1: 250.0\n",
    )
    files = ["--params-file", own, "--params-file", wild]
    road = start([exe(install_dir, "road_profile_node"), "--ros-args", *files, "-p", "seed:=7"])
    car = start([exe(install_dir, "quarter_car_node"), "--ros-args", *files])
    dwell = yaml_file(
        tmp_path, "c.yaml", "harvest_controller:\n  ros__parameters:\n    min_dwell: 4.0\n"
    )
    dwell_args = ["--params-file", dwell, "-p", "min_dwell:=1.5"]
    p_over = start([exe(install_dir, "harvest_controller"), "--ros-args", *dwell_args])
    try:
        with probe() as pr:
            alive = [road, car, p_over]
            pr.spin_until(lambda: True, alive=alive)
            got = pr.parameters(ROAD, ["duration", "road_class", "seed"])
            assert got == {"duration": 10.0, "road_class": "D", "seed": 7}
            assert pr.parameters("/quarter_car_node", ["m1"]) == {"m1": 250.0}
            assert pr.parameters("/harvest_controller", ["min_dwell"]) == {"min_dwell": 1.5}
    finally:
        results = stop([road, car, p_over])
    assert all(code == 0 and "Traceback" not in err for code, _, err in results.values())


@pytest.mark.parametrize(
    ("node", "args", "words"),
    [
        (
            "road_profile_node",
            ["--params-file", "TYPO"],
            ["unknown parameter(s) durtion (from", "(road_profile_node)", "it has"],
        ),
        ("road_profile_node", ["-p", "seed:=2.5"], ["seed = 2.5 is a double", "integer"]),
        ("road_profile_node", ["-p", "duration:=abc"], ["duration = 'abc' is text"]),
        ("quarter_car_node", ["-p", "m1:=true"], ["m1 = True is a bool", "double"]),
        ("road_profile_node", ["-p", "duration:=.inf"], ["duration", "not finite"]),
    ],
    ids=["typo", "int", "text", "bool", "inf"],
)
def test_a_bad_start_value_is_one_line_naming_the_parameter(
    install_dir: Path, tmp_path: Path, node: str, args: list[str], words: list[str]
) -> None:
    """Issue 15: typos in params files were ignored, seed=2.5 ran seed 1, m1=true a 1 kg body."""
    typo = yaml_file(
        tmp_path, "t.yaml", "road_profile_node:\n  ros__parameters:\n    durtion: 10.0\n"
    )
    argv = [typo if a == "TYPO" else a for a in args]
    res = subprocess.run(
        [exe(install_dir, node), "--ros-args", *argv],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert res.returncode == 2, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    for w in words:
        assert w in res.stderr, res.stderr[-2000:]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--set", "quarter_car_node.m1=true"], ["m1 = True is a bool"]),
        (["--set", "road_profile_node.seed=2.5"], ["seed = 2.5 is a double"]),
        (["--params-file", "WILD_TYPO"], ["no node of the graph has the parameter(s) durtion"]),
        (["--params-file", "TYPO"], ["road_profile_node has no parameter durtion"]),
    ],
    ids=["set-bool", "set-double", "wildcard-typo", "section-typo"],
)
def test_simulate_refuses_what_the_nodes_would_refuse_before_it_starts(
    install_dir: Path, tmp_path: Path, argv: list[str], words: list[str]
) -> None:
    typo = yaml_file(
        tmp_path, "t.yaml", "road_profile_node:\n  ros__parameters:\n    durtion: 10.0\n"
    )
    wild = yaml_file(tmp_path, "w.yaml", "/**:\n  ros__parameters:\n    durtion: 10.0\n")
    argv = [{"TYPO": typo, "WILD_TYPO": wild}.get(a, a) for a in argv]
    res = subprocess.run(
        [
            *(exe(install_dir, "regen_suspension", "simulate"), "--quiet", "--duration", "1"),
            *("--out", str(tmp_path / "out"), *argv),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode != 0 and "Traceback" not in res.stderr, res.stderr[-2000:]
    for w in words:
        assert w in res.stderr, res.stderr[-2000:]


def test_the_parameter_services_describe_what_is_allowed(install_dir: Path) -> None:
    """Issue 11: enums showed empty constraints, descriptions said ``[0, inf]``; and an
    empty array parameter, declared by type only, made every ``get`` that named it fail."""
    from rclpy.parameter_client import AsyncParameterClient

    road = start([exe(install_dir, "road_profile_node")])
    try:
        with probe() as pr:
            client = AsyncParameterClient(pr.node, ROAD)
            pr.spin_until(client.services_are_ready, alive=[road])
            names = ["time_mode", "duration", "seed", "speed_profile_times", "rate_factor"]
            # Asked again until answered: services_are_ready is the client's match, and the
            # service drops the answer to a request it gets before its own (under load).
            described = pr.ask(lambda: client.describe_parameters(names), alive=[road])
            d = {x.name: x for x in described.descriptors}
            assert "'lockstep'" in d["time_mode"].additional_constraints
            assert "'paced'" in d["time_mode"].additional_constraints
            (fr,) = d["duration"].floating_point_range
            assert (fr.from_value, fr.to_value) == (0.0, 1e7)
            (ir,) = d["seed"].integer_range
            assert (ir.from_value, ir.to_value) == (0, 2**31 - 1)
            assert all("inf" not in x.description + x.additional_constraints for x in d.values())
            got = pr.parameters(ROAD, names)
            assert got["speed_profile_times"] == [] and got["time_mode"] == "lockstep"
            refused = [Parameter("rate_factor", value=float("inf")), Parameter("seed", value=2.5)]
            inf, seed = pr.ask(lambda: client.set_parameters(refused), alive=[road]).results
            assert not inf.successful and "rate_factor" in inf.reason
            assert not seed.successful and "seed" in seed.reason  # read-only: rclpy's own
            assert pr.parameters(ROAD, ["rate_factor", "seed"]) == {"rate_factor": 1.0, "seed": 1}
    finally:
        stop([road])


class UserRoad:
    """A user's road node with the default QoS (reliable, volatile, depth 10), named as the
    contract's road: it drives the car, controller and converter in lockstep for
    ``n_blocks`` blocks (raised while it runs, it goes on; at most the whole road)."""

    def __init__(self, node: Any, n_blocks: int) -> None:
        from road_profile_node.config import RoadConfig

        road = RoadConfig()
        self.timing = road.timing
        self.source = road.source()
        self.road_blocks = road.n_blocks or n_blocks
        self.n_blocks = n_blocks
        self.sent = 0
        self.acked = -1
        self.states: list[int] = []
        default = QoSProfile(depth=10)
        self.pub = node.create_publisher(
            graph.ROAD_PROFILE.msg_type, graph.ROAD_PROFILE.name, default
        )
        node.create_subscription(
            graph.ACTUATOR_LAW.msg_type, graph.ACTUATOR_LAW.name, self.on_law, default, raw=True
        )
        node.create_subscription(
            graph.SUSPENSION_STATE.msg_type,
            graph.SUSPENSION_STATE.name,
            lambda raw: self.states.append(graph.decode_block(raw, graph.STATE_CHANNELS).start_ns),
            default,
            raw=True,
        )

    def pump(self) -> None:
        while self.sent < min(self.acked + 3, self.n_blocks):
            k = self.sent
            self.pub.publish(
                graph.encode_block(
                    k * self.timing.block_ns,
                    self.timing.dt_ns,
                    graph.ROAD_CHANNELS,
                    self.source.block(k),
                )
            )
            self.sent += 1

    def on_law(self, raw: bytes) -> None:
        stamp, _ = graph.decode_record(raw, graph.LAW_CHANNELS)
        self.acked = stamp // self.timing.block_ns - 1
        self.pump()


def test_a_user_node_with_the_default_qos_drives_the_loop_and_readers_see_current_data(
    install_dir: Path,
) -> None:
    """Issue 11: ``ros2 topic pub`` with its default QoS could feed no input (the inputs
    were transient-local), and ``ros2 topic echo --once /battery/state`` printed a sample
    from 40 s before (a 1000-deep transient-local history)."""
    procs = graph_processes(install_dir)
    road = procs.pop("road_profile_node")
    road.kill()  # the user's node is the road here
    road.communicate()
    n = 60
    try:
        with probe(name="road_profile_node") as pr:
            user = UserRoad(pr.node, n)
            alive = list(procs.values())
            pr.spin_until(lambda: user.pub.get_subscription_count() > 0, alive=alive)
            user.pump()
            pr.spin_until(lambda: user.acked >= 30, alive=alive)
            late: list[int] = []
            pr.node.create_subscription(
                graph.BATTERY_STATE.msg_type,
                graph.BATTERY_STATE.name,
                lambda raw: late.append(graph.decode_battery(raw)[0]),
                QoSProfile(depth=10),  # what ros2 topic echo subscribes with to volatile
                raw=True,
            )
            since = (user.acked + 1) * user.timing.block_ns
            # The converter sends to the new subscription once discovery has told it of it
            # (a second or more under load, while the last 30 blocks take less; a run that
            # has ended sends nothing more): the road goes on until the echo had a message.
            user.n_blocks = user.road_blocks
            pr.spin_until(lambda: len(late) > 0, alive=alive)
            n = user.n_blocks = max(n, user.sent)
            user.pump()
            # The last law may come before the last state (two writers, two processes).
            pr.spin_until(lambda: user.acked >= n - 1 and len(user.states) >= n, alive=alive)
            offered = pr.node.get_publishers_info_by_topic(graph.BATTERY_STATE.name)
        assert user.states == [k * user.timing.block_ns for k in range(n)]
        assert late[0] >= since  # current data, no history from the start of the run
        assert [i.qos_profile.durability for i in offered] == [DurabilityPolicy.VOLATILE]
    finally:
        results = stop(procs)
    assert all(code == 0 for code, _, _ in results.values()), results


def test_a_node_says_whom_it_holds_its_first_messages_for(install_dir: Path) -> None:
    """The road alone (``wait_for:=[recorder]``): it sends nothing, and says why."""
    road = start(
        [exe(install_dir, "road_profile_node"), "--ros-args", "-p", "wait_for:=[recorder]"]
    )
    try:
        with probe() as pr:
            assert pr.parameters(ROAD, ["wait_for"]) == {"wait_for": ["recorder"]}
            end = time.monotonic() + 3.0
            pr.spin_until(lambda: time.monotonic() > end, alive=[road])
    finally:
        ((code, _, err),) = stop([road]).values()
    assert code == 0
    assert "holding the first messages until their subscribers are there" in err
    assert "/road/profile: quarter_car_node, recorder" in err


@pytest.mark.parametrize(
    "name", ["road_profile_node", "boost_converter_node", "rerun_bridge", "summary"]
)
def test_bad_ros_arguments_are_one_line_and_exit_2(install_dir: Path, name: str) -> None:
    """docs/robustness.md's open row: the nodes printed rcl's ``Failed to parse global
    arguments`` and a line with rcl's source frames; rerun_bridge and summary a traceback."""
    package = name if name in graph.NODE_NAMES else "regen_suspension"
    res = subprocess.run(
        [exe(install_dir, package, name), "--ros-args", "-p", "foo"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1, res.stderr
    assert "bad ROS arguments: Couldn't parse parameter override rule: '-p foo'" in lines[0]
    assert ", at /" not in lines[0]  # rcl's source frames


def _udp_ports(pid: int) -> set[int]:
    """The local UDP ports of a process's sockets (Linux /proc)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:[") : -1])
    ports = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


@pytest.mark.parametrize(
    ("package", "name", "args"),
    [
        ("road_profile_node", "road_profile_node", []),
        ("regen_suspension", "record", ["-o", "BAG"]),
        ("regen_suspension", "rerun_bridge", ["--save", "RRD"]),
    ],
)
@pytest.mark.parametrize("empty", ["", "  "])
def test_dds_stays_on_the_host_when_the_range_is_empty(
    install_dir: Path, tmp_path: Path, package: str, name: str, args: list[str], empty: str
) -> None:
    """Issue 15: with ROS_AUTOMATIC_DISCOVERY_RANGE set but empty, rcl reads the whole
    subnet: a participant then binds the domain's multicast discovery port (7400 + 250·id),
    which it does not with LOCALHOST. Started directly, as ``ros2 run`` starts them."""
    domain = int(os.environ["ROS_DOMAIN_ID"])
    argv = [{"BAG": str(tmp_path / "bag"), "RRD": str(tmp_path / "x.rrd")}.get(a, a) for a in args]
    env = environ(ROS_AUTOMATIC_DISCOVERY_RANGE=empty)
    proc = start([exe(install_dir, package, name), *argv], env=env)
    try:
        base = 7400 + 250 * domain
        ports: set[int] = set()
        end = time.monotonic() + 60.0
        while not any(base < p < base + 250 for p in ports) and time.monotonic() < end:
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            time.sleep(0.2)
            ports = _udp_ports(proc.pid)
        assert any(base < p < base + 250 for p in ports), ports  # its participant is up
        time.sleep(1.0)
        assert base not in _udp_ports(proc.pid)  # no multicast discovery on the network
    finally:
        stop([proc])
