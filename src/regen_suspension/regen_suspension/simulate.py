"""``ros2 run regen_suspension simulate``: run the whole graph for one scenario.

The four nodes run either composed in this process on one executor, or as one process
per node (the installed executables, as ``ros2 run`` would start them). Either way the
summary comes from what the graph published, collected by a node in this process, and
is printed and optionally written as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node

from regen_graph import graph, stop
from regen_suspension.bag import BagError
from regen_suspension.cli import RCLError, check_ros_environment, rcl_error_text, wall_seconds
from regen_suspension.params import (
    ParamsFileError,
    effective_params,
    parse_value,
    write_params_file,
)
from regen_suspension.summary import Summary, SummaryCollector


class SimulationError(RuntimeError):
    """The graph did not complete the run."""


class RecordingFailed(Exception):  # noqa: N818 (the run completed; its recording did not)
    """The run completed but its recording could not be written whole (a full disk).

    Attributes:
        summary: The run's summary.
        run_args: The parsed command line.
    """

    def __init__(self, summary: Summary, run_args: argparse.Namespace, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.summary = summary
        self.run_args = run_args


class SimulationInterrupted(Exception):  # noqa: N818 (a stop, like KeyboardInterrupt, not an error)
    """SIGINT or SIGTERM stopped the run; ``summary`` covers what was simulated."""

    def __init__(self, summary: Summary | None) -> None:
        super().__init__("interrupted")
        self.summary = summary


def ensure_local_discovery(env: dict[str, str] | None = None) -> dict[str, str]:
    """Keep DDS on this host unless the user chose a discovery range."""
    target = os.environ if env is None else env
    target.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return dict(target)


def build_parser() -> argparse.ArgumentParser:
    """The simulate command line."""
    p = argparse.ArgumentParser(
        prog="simulate",
        description="Run the regenerative suspension graph (road, quarter car, controller, "
        "converter) for one scenario and print the summary.",
    )
    p.add_argument(
        "--params-file",
        action="append",
        default=None,
        metavar="FILE",
        help="ROS 2 params file of overrides (repeatable; later files win). Without one, "
        "the nodes' own defaults: the default scenario.",
    )
    road = p.add_mutually_exclusive_group()
    road.add_argument("--road-class", metavar="A-H", help="ISO 8608 road class")
    road.add_argument("--phi0", type=float, metavar="M3_PER_RAD", help="road roughness Φ0")
    p.add_argument("--speed-kmh", type=float, help="constant vehicle speed (km/h)")
    p.add_argument("--duration", type=float, help="simulated duration (s)")
    p.add_argument("--seed", type=int, help="road seed")
    p.add_argument(
        "--preference",
        choices=("battery_saving", "comfort", "handling"),
        help="the controller's preference",
    )
    p.add_argument(
        "--strategy",
        choices=("adaptive", "regen", "active", "passive"),
        help="the controller's strategy",
    )
    p.add_argument(
        "--time-mode",
        choices=("lockstep", "paced"),
        help="lockstep: as fast as possible; paced: follow the wall clock",
    )
    p.add_argument("--rate-factor", type=float, help="paced mode: sim seconds per wall second")
    p.add_argument(
        "--processes",
        choices=("composed", "multi"),
        default="composed",
        help="all nodes in this process, or one process per node",
    )
    p.add_argument(
        "--executor",
        choices=("events", "single"),
        default="events",
        help="composed mode: rclpy EventsExecutor or SingleThreadedExecutor",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override one parameter (value parsed as YAML)",
    )
    p.add_argument("--out", type=Path, help="directory for the summary and the overrides file")
    p.add_argument("--summary-json", type=Path, help="write the summary as JSON")
    p.add_argument("--record", type=Path, metavar="DIR", help="record the run as an MCAP bag")
    p.add_argument(
        "--replay-road",
        type=Path,
        metavar="BAG",
        help="what-if: drive the road recorded in BAG (in lockstep, owning /clock) "
        "instead of generating one; the rest of the graph runs live",
    )
    p.add_argument(
        "--rerun",
        metavar="spawn|connect[:ADDR]|save:PATH",
        help="stream the run to the Rerun viewer",
    )
    p.add_argument(
        "--timeout",
        type=wall_seconds,
        default=0.0,
        help="give up after this many wall seconds (0: 60 s + 10× sim time)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def _overrides(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    o: dict[str, dict[str, Any]] = {n: {} for n in graph.NODE_NAMES}
    road = o["road_profile_node"]
    if args.road_class is not None:
        road["road_class"] = args.road_class.upper()
        road["phi0"] = 0.0
    if args.phi0 is not None:
        road["phi0"] = float(args.phi0)
    for key, attr in (
        ("speed_kmh", "speed_kmh"),
        ("duration", "duration"),
        ("seed", "seed"),
        ("time_mode", "time_mode"),
        ("rate_factor", "rate_factor"),
    ):
        value = getattr(args, attr)
        if value is not None:
            road[key] = value
    if args.preference is not None:
        o["harvest_controller"]["preference"] = args.preference
    if args.strategy is not None:
        o["harvest_controller"]["strategy"] = args.strategy
    for item in args.set:
        key, sep, value = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or node not in o:
            raise SystemExit(
                f"error: --set {item!r}: expected NODE.PARAM=VALUE with NODE one of "
                f"{', '.join(graph.NODE_NAMES)}"
            )
        spec = _node_specs(node).get(param)
        if spec is None:
            raise SystemExit(
                f"error: --set {item!r}: {node} has no parameter {param!r}; it has "
                f"{', '.join(sorted(_node_specs(node)))}"
            )
        parsed = parse_value(value, f"--set {item!r}")  # as rcl reads it from the file
        if isinstance(spec.default, float) and type(parsed) is int:
            parsed = float(parsed)  # YAML reads 50 as an integer; the parameter is a double
        o[node][param] = parsed
    return o


def _write_overrides(out: Path | None, overrides: dict[str, dict[str, Any]]) -> Path:
    """The command line's overrides as a params file in ``out`` (default: a new temp dir)."""
    out_dir = out if out is not None else Path(tempfile.mkdtemp(prefix="regen_simulate_"))
    target = out_dir / "params_overrides.yaml"
    try:
        return write_params_file(target, overrides)
    except OSError as exc:
        raise SimulationError(f"cannot write {target} (--out): {exc.strerror or exc}") from None


def _node_specs(node: str) -> dict[str, Any]:
    """The declared parameters of one of the graph's nodes (graph.NODE_NAMES), by name."""
    import importlib

    module = importlib.import_module(f"{node}.config")  # each node package's pure config
    return {s.name: s for s in module.PARAMS}


def _road_timing(files: Sequence[Path]) -> tuple[int, int]:
    """(number of blocks, block duration ns) of the run described by ``files``.

    Every node's parameters are checked first, alone and together, as the nodes and the
    reference loop check them (:func:`~regen_suspension.closed_loop.node_configs`): a
    set the graph cannot run is refused before any node starts.
    """
    from regen_suspension.closed_loop import node_configs

    try:
        road = node_configs({n: effective_params(files, n) for n in graph.NODE_NAMES}).road
    except ValueError as exc:
        raise SimulationError(str(exc)) from exc
    if road.n_blocks is None:
        raise SimulationError("simulate needs a finite duration (road_profile_node.duration > 0)")
    return road.n_blocks, road.timing.block_ns


def _extra_nodes(args: argparse.Namespace) -> list[Node]:
    nodes: list[Node] = []
    if args.record is not None:
        from regen_suspension.record import Recorder

        nodes.append(Recorder(args.record))
    if args.rerun is not None:
        from regen_suspension.rerun_bridge import RerunBridge

        nodes.append(RerunBridge.from_spec(args.rerun))
    return nodes


def _ended_child(children: Sequence[subprocess.Popen[bytes]]) -> SimulationError | None:
    """The error to report if a node process has ended (they run until we stop them)."""
    for child in children:
        if child.poll() is not None:
            return SimulationError(
                f"node process {child.args!r} ended early with exit code {child.returncode}"
            )
    return None


def _stalled(
    collector: SummaryCollector, children: Sequence[subprocess.Popen[bytes]]
) -> SimulationError | None:
    """A node process that is stopped (SIGSTOP, a debugger), or a node gone silent or stuck."""
    for child in children:
        try:  # Linux: the state is the field after the command name's parenthesis
            state = Path(f"/proc/{child.pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state in ("T", "t"):
            cmd = child.args
            name = Path(str(cmd[0] if isinstance(cmd, (list, tuple)) else cmd)).name
            return SimulationError(
                f"node process {name} (pid {child.pid}) is stopped "
                "(SIGSTOP or a debugger): the run waits for it"
            )
    reason = collector.stall()
    return None if reason is None else SimulationError(reason)


def _spin_until_done(
    executor: rclpy.executors.Executor,
    collector: SummaryCollector,
    timeout_s: float,
    quiet: bool,
    children: Sequence[subprocess.Popen[bytes]] = (),
) -> None:
    t0 = time.monotonic()
    last_print = t0

    def step() -> BaseException | None:
        # Once a second, from a timer inside the spin: a busy EventsExecutor does not
        # return to this loop before the run completes.
        nonlocal last_print
        now = time.monotonic()
        if not quiet and now - last_print > 2.0:
            print(f"\r[simulate] {100 * collector.progress:5.1f} %", end="", file=sys.stderr)
            last_print = now
        if (ended := _ended_child(children) or _stalled(collector, children)) is not None:
            return ended
        if now - t0 > timeout_s:
            return SimulationError(
                f"the run did not complete within {timeout_s:.0f} s wall time "
                f"({100 * collector.progress:.1f} % done)"
            )
        return None

    try:
        stopped = stop.spin_until_stopped(
            executor, collector, collector.done, step_s=1.0, on_step=step
        )
    except SimulationError:
        # A node process ended: when it ended the run on a refused block, the collector
        # hears the ERROR status that says which (published at once; wait a moment for
        # it). Else the error is the process's (which printed its own reason above).
        end = time.monotonic() + 2.0
        while not collector.done.done() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        if not collector.done.done() or collector.done.result() is None:
            raise
    else:
        if stopped:
            if not quiet:
                print(file=sys.stderr)
            raise SimulationInterrupted(collector.summary())
    if collector.done.result() is not None:
        if not quiet:
            print(file=sys.stderr)
        raise SimulationError(f"the run ended: {collector.done.result()}")
    if not quiet:
        print("\r[simulate] 100.0 %", file=sys.stderr)


NodeFactory = Callable[[], Node]
Children = list[subprocess.Popen[bytes]]
GraphStart = Callable[[rclpy.executors.Executor, list[Node], Children], None]
"""Starts the four nodes: adds those it makes to the nodes and the executor, or starts
processes (into the children)."""


def _composed(args: argparse.Namespace) -> GraphStart:
    """All four nodes in this process on one executor."""

    def start(executor: rclpy.executors.Executor, nodes: list[Node], children: Children) -> None:
        from boost_converter_node.node import BoostConverterNode
        from harvest_controller.node import HarvestControllerNode
        from quarter_car_node.node import QuarterCarNode
        from road_profile_node.node import RoadProfileNode

        road: Node
        if args.replay_road is not None:
            from regen_suspension.replay import Replayer

            road = Replayer(args.replay_road, [graph.ROAD_PROFILE.name], lockstep=True)
        else:
            road = RoadProfileNode()
        for n in (BoostConverterNode(), HarvestControllerNode(), QuarterCarNode(), road):
            nodes.append(n)
            executor.add_node(n)

    return start


def _ros_args(files: Sequence[Path]) -> list[str]:
    args = ["--ros-args"]
    for f in files:
        args += ["--params-file", str(f)]
    return args


def _local_nodes(
    nodes: list[Node],
    n_blocks: int,
    block_ns: int,
    args: argparse.Namespace,
    extra: Sequence[NodeFactory],
) -> SummaryCollector:
    """The nodes of this process beside the graph: the summary, a recorder, a bridge, extras.

    They go into ``nodes`` as they are made, so that a failure still tears them down.
    """
    collector = SummaryCollector(n_blocks, block_ns)
    nodes.append(collector)
    nodes.extend(_extra_nodes(args))
    nodes.extend(f() for f in extra)
    return collector


def _teardown(executor: rclpy.executors.Executor, nodes: Sequence[Node]) -> list[str]:
    """Shut the executor down, then close and destroy the nodes and the context.

    The executor first: an EventsExecutor that is not shut down keeps the publishers of
    destroyed nodes alive, and with them their transient-local history, which a later run
    in the same process then receives (seen here: a run refused the last one's blocks).

    Returns:
        What a recorder could not write (it closed its bag as far as it got).
    """
    executor.shutdown()
    errors: list[str] = []
    for n in reversed(nodes):
        close = getattr(n, "close", None)
        try:
            if callable(close):
                close()
        except BagError as exc:
            errors.append(str(exc))
        n.destroy_node()
    stop.shutdown()
    return errors


def executable(package: str, name: str) -> Path:
    """The installed executable ``install/<pkg>/lib/<pkg>/<name>`` that ``ros2 run`` runs."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(package)) / "lib" / package / name
    if not path.exists():
        raise SimulationError(f"executable {path} is not installed (colcon build first)")
    return path


def expected_publishers(topic: str, started: Sequence[str]) -> int:
    """How many of the ``started`` graph nodes publish ``topic`` (0 for other topics)."""
    t = graph.TOPICS_BY_NAME.get(topic)
    if t is None:
        return 0
    if t.publisher == graph.EVERY_NODE:
        return len(started)
    return int(t.publisher in started)


def _wait_until_matched(
    executor: rclpy.executors.Executor,
    nodes: Sequence[Node],
    started: Sequence[str],
    children: Sequence[subprocess.Popen[bytes]],
    timeout_s: float = 60.0,
) -> None:
    """Spin until each subscription of ``nodes`` has matched every started publisher."""
    deadline = time.monotonic() + timeout_s
    while True:
        missing = sorted(
            {
                s.topic_name
                for n in nodes
                for s in n.subscriptions
                if s.get_publisher_count() < expected_publishers(s.topic_name, started)
            }
        )
        if not missing:
            return
        if stop.requested():
            raise SimulationInterrupted(None)
        if (ended := _ended_child(children)) is not None:
            raise ended
        if time.monotonic() > deadline:
            raise SimulationError(
                f"the nodes {', '.join(started)} were not discovered within {timeout_s:.0f} s: "
                f"no publisher matched for {', '.join(missing)}"
            )
        executor.spin_once(timeout_sec=0.05)


def _multiprocess(files: Sequence[Path]) -> GraphStart:
    """One process per node, started from the installed executables."""
    env = ensure_local_discovery(dict(os.environ))

    def start(executor: rclpy.executors.Executor, nodes: list[Node], children: Children) -> None:
        # The road starts the loop, so it starts last: every subscription in this process
        # (the summary, a recorder, a bridge) is matched to the other nodes first. Their
        # history is transient-local, but only while the publisher lives, and discovery
        # across processes can lag by seconds on a loaded machine.
        started: list[str] = []
        for group in (
            ("boost_converter_node", "harvest_controller", "quarter_car_node"),
            ("road_profile_node",),
        ):
            for pkg in group:
                cmd = [str(executable(pkg, pkg)), *_ros_args(files)]
                # A process group of their own: a Ctrl-C in the terminal reaches only this
                # process, which then signals each node once (a second SIGINT would force
                # a node out in the middle of its shutdown).
                children.append(subprocess.Popen(cmd, env=env, process_group=0))
                started.append(pkg)
            _wait_until_matched(executor, nodes, started, children)

    return start


def run_graph(
    files: Sequence[Path],
    n_blocks: int,
    block_ns: int,
    args: argparse.Namespace,
    extra: Sequence[NodeFactory] = (),
) -> Summary:
    """Run the graph composed or one process per node (``args.processes``), and tear down.

    This process holds the summary, a recorder or bridge when asked, the ``extra`` nodes
    and, composed, the four nodes too.
    """
    from regen_graph.node_support import make_executor

    composed = args.processes == "composed"
    start = _composed(args) if composed else _multiprocess(files)
    # After the end: the last diagnostics and battery messages; across processes a
    # diagnostics period, so that the nodes' counters arrive.
    linger_s = 0.3 if composed else 1.5

    stop.init(["simulate", *_ros_args(files)])
    nodes: list[Node] = []
    children: Children = []
    executor = make_executor(args.executor)
    try:
        collector = _local_nodes(nodes, n_blocks, block_ns, args, extra)
        for n in nodes:
            executor.add_node(n)
        start(executor, nodes, children)
        collector.start_clock()
        timeout = args.timeout or 60.0 + 10.0 * n_blocks * block_ns * 1e-9
        _spin_until_done(executor, collector, timeout, args.quiet, children)
        for n in nodes:
            health = getattr(n, "health", None)
            if health is not None:
                health.publish()
        end = time.monotonic() + linger_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        summary = collector.summary()
    finally:
        _stop_children(children)
        errors = _teardown(executor, nodes)
    if errors:
        raise RecordingFailed(summary, args, errors)
    return summary


def _stop_children(children: Sequence[subprocess.Popen[bytes]]) -> None:
    """End the node processes: one SIGINT each, then SIGKILL after 10 s."""
    for child in children:
        if child.poll() is None:
            child.send_signal(signal.SIGINT)
    for child in children:
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def prepare(argv: Sequence[str]) -> tuple[argparse.Namespace, list[Path], int, int]:
    """Parse and check a command line, before anything starts.

    Returns:
        The parsed arguments, the params files the nodes get (the command line's
        overrides last), the number of blocks and the block duration (ns).

    Raises:
        SystemExit: a bad argument (argparse), a bad ``ROS_DOMAIN_ID`` or ``--set``.
        ParamsFileError: a params file is missing or malformed.
        SimulationError: parameters the graph cannot run, an --out it cannot write.
        BagError: a --replay-road bag that cannot be read.
    """
    args = build_parser().parse_args(list(argv))
    check_ros_environment()
    ensure_local_discovery()
    files = [Path(f) for f in args.params_file or []]
    for f in files:
        effective_params([f], "road_profile_node")  # reads and checks the layout
    files.append(_write_overrides(args.out, _overrides(args)))
    if args.replay_road is not None:
        if args.processes != "composed":
            raise SimulationError(
                "--replay-road runs composed (the replayer lives in this process)"
            )
        from regen_suspension.replay import road_timing

        n_blocks, block_ns = road_timing(args.replay_road)
    else:
        n_blocks, block_ns = _road_timing(files)
    return args, files, n_blocks, block_ns


def simulate(
    argv: Sequence[str], extra: Sequence[NodeFactory] = ()
) -> tuple[Summary, argparse.Namespace]:
    """Run one scenario from command-line arguments; ``extra`` nodes join this process.

    Raises:
        ParamsFileError: a params file is missing or malformed.
        SimulationError: the run did not complete.
        StartupParameterError: a node refused its parameters.
        RecordingFailed: the run completed, its ``--record`` bag not (it carries the
            summary).
    """
    args, files, n_blocks, block_ns = prepare(argv)
    return run_graph(files, n_blocks, block_ns, args, extra), args


def main(argv: Sequence[str] | None = None) -> int:
    """Run one scenario; returns the exit code."""
    from regen_graph.node_support import StartupParameterError
    from regen_suspension.rerun_bridge import RerunBridgeError

    recording_error: str | None = None
    try:
        summary, args = simulate(sys.argv[1:] if argv is None else argv)
    except RecordingFailed as exc:
        summary, args, recording_error = exc.summary, exc.run_args, str(exc)
    except (
        ParamsFileError,
        SimulationError,
        StartupParameterError,
        BagError,
        RerunBridgeError,
    ) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except RCLError as exc:  # rcl could not start (e.g. its log directory)
        print(f"error: rcl cannot start: {rcl_error_text(exc)}", file=sys.stderr)
        return 1
    except SimulationInterrupted as exc:
        if exc.summary is None:
            print("interrupted before the run started", file=sys.stderr)
        else:
            print(
                f"interrupted after {exc.summary.sim_time_s:.2f} s of simulated time; "
                "the summary of what was simulated:",
                file=sys.stderr,
            )
            print(exc.summary.text())
        return 130
    print(summary.text())
    data = summary.as_dict()
    data["processes"] = args.processes
    text = json.dumps(data, indent=2, sort_keys=True)
    code = 0 if summary.messages_dropped == 0 else 3
    targets = [args.out / "summary.json"] if args.out is not None else []
    targets += [args.summary_json] if args.summary_json is not None else []
    for target in targets:  # each where it can: a full disk under one is not under all
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text + "\n", encoding="utf-8")
        except OSError as exc:
            print(f"error: cannot write {target}: {exc.strerror or exc}", file=sys.stderr)
            code = 1
    if recording_error is not None:
        print(f"error: {recording_error}", file=sys.stderr)
        code = 1
    return code


if __name__ == "__main__":
    sys.exit(main())
