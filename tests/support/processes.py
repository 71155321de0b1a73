"""The installed executables as processes, and a probe node beside them (end-to-end tests)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from regen_graph import graph


def exe(install_dir: Path, package: str, name: str | None = None) -> str:
    """``install/<pkg>/lib/<pkg>/<name>``: what ``ros2 run <pkg> <name>`` runs."""
    return str(install_dir / package / "lib" / package / (name or package))


def start(
    cmd: Sequence[str], env: dict[str, str] | None = None, **kwargs: Any
) -> subprocess.Popen[str]:
    """Start a process with its output captured (text)."""
    return subprocess.Popen(
        list(cmd),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        **kwargs,
    )


def graph_processes(
    install_dir: Path,
    ros_args: Sequence[str] = (),
    road_args: Sequence[str] = (),
    nodes: Sequence[str] = graph.NODE_NAMES,
) -> dict[str, subprocess.Popen[str]]:
    """The graph's ``nodes`` (default: all four) as processes (the road last), each with
    ``ros_args`` after --ros-args."""
    procs = {}
    for node in [n for n in graph.NODE_NAMES[::-1] if n in nodes]:  # the road (first) last
        args = [*ros_args, *(road_args if node == "road_profile_node" else ())]
        cmd = [exe(install_dir, node), *(["--ros-args", *args] if args else [])]
        procs[node] = start(cmd)
    return procs


def stop(procs: Sequence[subprocess.Popen[str]] | dict[str, subprocess.Popen[str]]) -> dict:
    """SIGINT each running process, then collect (returncode, stdout, stderr) by pid."""
    items = list(procs.values()) if isinstance(procs, dict) else list(procs)
    for p in items:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    out = {}
    for p in items:
        try:
            o, e = p.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            o, e = p.communicate()
        out[p.pid] = (p.returncode, o, e)
    return out


class Probe:
    """An rclpy context, a node and an executor of the test's own."""

    def __init__(self, name: str = "e2e_probe", namespace: str = "/") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(
        self,
        done: Callable[[], bool],
        timeout_s: float = 60.0,
        alive: Sequence[subprocess.Popen[str]] = (),
    ) -> None:
        """Spin until ``done()``; fail when a process in ``alive`` ended or on timeout."""
        self._spin(timeout_s, alive)(done, lambda: "timed out")

    def _spin(
        self, timeout_s: float, alive: Sequence[subprocess.Popen[str]] = ()
    ) -> Callable[[Callable[[], bool], Callable[[], str]], None]:
        """A ``spin(done, what)``: spins until ``done()``, fails with ``what()`` on timeout
        (the form :mod:`regen_graph.node_support`'s service calls take)."""

        def spin(done: Callable[[], bool], what: Callable[[], str]) -> None:
            end = time.monotonic() + timeout_s
            while not done():
                for p in alive:
                    assert p.poll() is None, (p.args, p.communicate()[1][-3000:])
                assert time.monotonic() < end, what()
                self.executor.spin_once(timeout_sec=0.05)

        return spin

    def parameters(self, node: str, names: Sequence[str], timeout_s: float = 60.0) -> dict:
        """Parameters of ``node`` (fully qualified) over its services, as ``ros2 param get``."""
        from regen_graph.node_support import read_parameters

        return read_parameters(self.node, {node: list(names)}, self._spin(timeout_s))[node]

    def ask(
        self,
        send: Callable[[], Any],
        timeout_s: float = 60.0,
        alive: Sequence[subprocess.Popen[str]] = (),
    ) -> Any:
        """The answer to a service request that ``send`` sends (and returns the future of).

        The request is sent again until it is answered: a service drops the answer to a
        request that came before it matched the client (``wait_for_service`` true is not
        enough; :func:`regen_graph.node_support.ask_until_answered`). Only for requests that
        may be repeated. Fails when a process in ``alive`` ended or on timeout.
        """
        from regen_graph.node_support import ask_until_answered

        answers = ask_until_answered({"request": send}, self._spin(timeout_s, alive))
        return answers["request"]

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@contextmanager
def probe(name: str = "e2e_probe", namespace: str = "/") -> Iterator[Probe]:
    """A :class:`Probe` for the duration of a block."""
    p = Probe(name, namespace)
    try:
        yield p
    finally:
        p.close()


def environ(**changes: str | None) -> dict[str, str]:
    """This environment with ``changes`` (None removes a variable)."""
    env = dict(os.environ)
    for k, v in changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return env
