"""Runs beside other runs, a viewer that is not there, a rate changed at run time (issues 11, 15).

Each test drives the installed executables as ``ros2 run`` would, over real DDS on this
test's domain; the node processes of a test are stopped by the test (SIGINT, then SIGKILL
if one does not end).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from regen_graph import graph
from support.processes import environ, exe, probe, start, stop

pytestmark = [pytest.mark.e2e, pytest.mark.ros]

PHYSICS = (
    "mean_damper_power_w",
    "rms_damper_power_w",
    "mean_actuator_power_w",
    "mean_harvested_power_w",
    "battery_energy_j",
    "final_soc",
    "sim_time_s",
    "blocks",
    "state_samples",
    "mode_changes",
    "final_mode",
    "messages_dropped",
    "messages_refused",
)
"""What a run computed (its wall time and message counts follow the machine)."""


def simulate(install_dir: Path, tmp_path: Path, name: str, *args: str) -> list[str]:
    """The command line of a quiet ``simulate`` writing ``<name>.json``."""
    return [
        exe(install_dir, "regen_suspension", "simulate"),
        "--quiet",
        *("--out", str(tmp_path / name), "--summary-json", str(tmp_path / f"{name}.json")),
        *args,
    ]


def finish(proc: subprocess.Popen[str], timeout_s: float = 600.0) -> tuple[int, str, str]:
    """Wait for a process; kill it (and fail) if it does not end."""
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"{proc.args!r} did not end within {timeout_s} s: {err[-2000:]}")
    return proc.returncode, out, err


def physics(path: Path) -> dict[str, object]:
    data = json.loads(path.read_text(encoding="utf-8"))
    return {k: data[k] for k in PHYSICS}


@pytest.mark.slow
def test_two_runs_and_a_leftover_node_on_one_domain_give_what_each_run_gives_alone(
    install_dir: Path, tmp_path: Path
) -> None:
    """Issue 15: two runs on one domain reported 5609.8 W and 5587.4 W instead of 76.9 W
    and 72.9 W, and a leftover road_profile_node did the same to a multi-process run.
    Each run has a namespace of its own: composed and multi-process at the same time, with
    a road of another seed left over in the root namespace, give the alone summaries."""
    runs = {
        "composed": ("--seed", "5", "--processes", "composed"),
        "multi": ("--seed", "6", "--processes", "multi"),
    }
    common = ("--duration", "2", "--speed-kmh", "72")
    alone = {}
    for name, args in runs.items():
        code, _, err = finish(
            start(simulate(install_dir, tmp_path, f"{name}_alone", *args, *common))
        )
        assert code == 0, err[-3000:]
        alone[name] = physics(tmp_path / f"{name}_alone.json")
    leftover = start([exe(install_dir, "road_profile_node"), "--ros-args", "-p", "seed:=9"])
    try:
        together = [
            start(simulate(install_dir, tmp_path, name, *args, *common))
            for name, args in runs.items()
        ]
        results = [finish(p) for p in together]
        assert leftover.poll() is None  # it was there all along
    finally:
        stop([leftover])
    for (code, _, err), name in zip(results, runs, strict=True):
        assert code == 0 and "Traceback" not in err, err[-3000:]
        assert physics(tmp_path / f"{name}.json") == alone[name], name
    assert alone["composed"] != alone["multi"]  # the seeds differ: a mix would show


def test_a_namespace_with_another_graph_in_it_is_refused_naming_it(
    install_dir: Path, tmp_path: Path
) -> None:
    """``--namespace /`` where a road runs already: refused before the run, by name."""
    leftover = start([exe(install_dir, "road_profile_node")])
    try:
        with probe() as pr:  # the leftover is up (its parameter services answer)
            pr.parameters("/road_profile_node", ["seed"])
        cmd = simulate(install_dir, tmp_path, "root", "--namespace", "/", "--duration", "1")
        code, out, err = finish(start(cmd), 180.0)
    finally:
        stop([leftover])
    assert code == 1 and "Traceback" not in err, err[-3000:]
    assert "namespace / has another graph or a stray publisher" in err
    assert "/road/profile: /road_profile_node" in err
    assert out == ""


@contextmanager
def silent_listener() -> Iterator[int]:
    """A TCP port that accepts connections and never answers: a viewer that hangs."""
    server = socket.create_server(("127.0.0.1", 0))
    server.listen(8)
    accepted: list[socket.socket] = []
    done = threading.Event()

    def accept() -> None:
        server.settimeout(0.2)
        while not done.is_set():
            try:
                accepted.append(server.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1]
    finally:
        done.set()
        thread.join(timeout=2)
        for s in accepted:
            s.close()
        server.close()


def free_port() -> int:
    with socket.create_server(("127.0.0.1", 0)) as s:
        return int(s.getsockname()[1])


NO_DISPLAY = {"DISPLAY": None, "WAYLAND_DISPLAY": None}


@pytest.mark.parametrize("viewer", ["missing", "silent", "spawn"])
def test_a_viewer_that_is_not_there_never_blocks_a_run(
    install_dir: Path, tmp_path: Path, viewer: str
) -> None:
    """Issue 11: ``simulate --rerun spawn`` (or ``connect`` with no viewer) reached 100 %,
    printed no summary and blocked for good, deaf to SIGINT and SIGTERM."""
    with silent_listener() as port:
        sink = {
            "missing": f"connect:127.0.0.1:{free_port()}",
            "silent": f"connect:127.0.0.1:{port}",
            "spawn": "spawn",
        }[viewer]
        cmd = simulate(install_dir, tmp_path, viewer, "--duration", "1", "--rerun", sink)
        code, out, err = finish(start(cmd, env=environ(**NO_DISPLAY)), 300.0)
    assert code == 0, err[-3000:]
    assert "mean damper power" in out and "Traceback" not in err
    said = {
        "missing": ("is not reachable",),
        "silent": ("did not answer", "went away or did not take everything"),
        "spawn": ("no display",),
    }
    assert any(words in err for words in said[viewer]), err[-3000:]


@pytest.mark.parametrize("viewer", ["silent", "spawn"])
def test_the_bridge_without_a_viewer_ends_at_once_on_ctrl_c(
    install_dir: Path, viewer: str
) -> None:
    """Issue 11: ``rerun_bridge --spawn`` with no graph, then Ctrl-C: a gRPC traceback and
    exit 1; under launch the bridge ignored SIGINT and SIGTERM and was SIGKILLed."""
    with silent_listener() as port:
        args = ["--connect", f"127.0.0.1:{port}"] if viewer == "silent" else ["--spawn"]
        bridge = start(
            [exe(install_dir, "regen_suspension", "rerun_bridge"), *args],
            env=environ(**NO_DISPLAY),
        )
        try:
            with probe() as pr:  # up: its node is in the graph
                pr.spin_until(lambda: "rerun_bridge" in pr.node.get_node_names(), alive=[bridge])
            time.sleep(1.0)
            bridge.send_signal(signal.SIGINT)
            asked = time.monotonic()
            code, out, err = finish(bridge, 30.0)
            took = time.monotonic() - asked
        finally:
            if bridge.poll() is None:
                bridge.kill()
                bridge.communicate()
    assert code == 0 and "Traceback" not in err, err[-3000:]
    assert "logged 0 samples" in out
    # The issue asks for 2 s; a loaded machine gets a margin, a hang (the bug) gets none.
    assert took < 10.0, took


def test_lowering_the_rate_factor_at_run_time_takes_effect_at_once(
    install_dir: Path, tmp_path: Path
) -> None:
    """Issue 11: ``ros2 param set /road_profile_node rate_factor 0.5`` at sim 30 s of a
    paced run was accepted, then no ``/clock`` for about 40 s: the due time was measured
    from the start of the run, not from the change."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import QoSProfile

    ns = "/pace_test"
    cmd = simulate(
        install_dir, tmp_path, "paced", "--namespace", ns, "--processes", "multi",
        *("--time-mode", "paced", "--rate-factor", "4", "--duration", "1000"),
    )  # fmt: skip
    sim = start(cmd, start_new_session=True)
    try:
        with probe(namespace=ns) as pr:
            clock: list[int] = []
            pr.node.create_subscription(
                graph.CLOCK.msg_type,
                graph.CLOCK.relative,
                lambda m: clock.append(graph.from_time_msg(m.clock)),
                QoSProfile(depth=10),
            )
            pr.spin_until(lambda: bool(clock) and clock[-1] >= 8_000_000_000, 180.0, [sim])
            client = AsyncParameterClient(pr.node, f"{ns}/road_profile_node")
            pr.spin_until(client.services_are_ready, 60.0, [sim])
            slower = [Parameter("rate_factor", value=0.5)]  # asked again until answered
            set_result = pr.ask(lambda: client.set_parameters(slower), 60.0, [sim])
            assert set_result.results[0].successful
            at_change = clock[-1]
            end = time.monotonic() + 4.0
            pr.spin_until(lambda: time.monotonic() > end, 30.0, [sim])
            advanced_s = (clock[-1] - at_change) * 1e-9
    finally:
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGINT)
        code, out, err = finish(sim, 120.0)
    # 4 wall seconds at 0.5: 2 s of sim time (the bug: none for many seconds).
    assert 0.5 < advanced_s < 3.0, advanced_s
    assert code == 130 and "Traceback" not in err, err[-3000:]
    assert "interrupted after" in err and "mean damper power" in out
