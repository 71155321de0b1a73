"""``ros2 run regen_suspension simulate``: run the whole graph for one scenario.

The four nodes run either composed in this process on one executor, or as one process
per node (the installed executables, as ``ros2 run`` would start them). Either way the
summary comes from what the graph published, collected by a node in this process, and
is printed and optionally written as JSON.

A run has an identity: its namespace, one of its own unless ``--namespace`` names one
(``/sim_<8 hex digits>``, printed at the start), so a second run, graph or leftover node
on the same domain cannot reach it. Before the loop starts, ``simulate`` reads back every
parameter the nodes hold over their parameter services (as ``ros2 param get`` does) and
refuses to start when one differs from what it planned, and it refuses a namespace where
another node publishes one of the graph's topics. The road's first block waits until the
summary (and the recorder, the bridge and any extra node of this process) has subscribed
(the nodes' ``wait_for`` parameter), so they get every message from the first.

``--record DIR`` starts the installed ``record`` as a process of its own in the run's
namespace (:class:`RecorderProcess`), as ``ros2 bag record`` is: the recording's work runs
on another core. It is in the flow control (``record --progress``, the road's
``recorder_lag_blocks``), so a recorder that falls behind slows the run instead of losing
messages; at the end of the run ``simulate`` waits until it has recorded the last block,
stops it (it takes what is still on its way, then closes the bag) and checks the bag: a
per-block topic that lacks a block of the run is a short recording (exit code 1, the
summary printed). A recorder that ends early, or is stopped, ends the run with an error
that names it.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node

from regen_graph import graph, stop
from regen_graph.lockstep import MAX_RECORDER_LAG_BLOCKS
from regen_graph.node_support import UNNAMED, publishers_on
from regen_graph.overrides import matches, node_overrides
from regen_graph.parameters import GRAPH_PARAMS, RCLPY_PARAMETERS, WAIT_FOR, ParameterError
from regen_graph.params_file import read_sections
from regen_suspension.bag import BagError, BagReader, check_bag_dir
from regen_suspension.cli import StartError, check_ros_environment, wall_seconds
from regen_suspension.params import ParamsFileError, parse_value, write_params_file
from regen_suspension.summary import Summary, SummaryCollector

RECORDER_PLACES = ("inline", "process", "subscribed")
"""Where ``--record``'s recorder runs (``--recorder``): the first is the default (inline: in
a composed run every message would otherwise cross to another process, which costs the
publishing thread about as much as recording it here, see docs/design.md). Inline, in a
composed run, it takes the per-block topics and ``/clock`` from their publishers
(:class:`~regen_graph.node_support.PublishTap`); ``subscribed`` is inline with every topic
through DDS, as a recorder elsewhere takes them (the tap's reference)."""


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
        "--recorder",
        choices=RECORDER_PLACES,
        default=RECORDER_PLACES[0],
        help="with --record: the recorder in this process's executor (default; in a "
        "composed run it takes the per-block topics straight from their publishers), as a "
        "process of its own (the installed record, as ros2 bag record runs), or in this "
        "process taking every topic through DDS (subscribed)",
    )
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
    p.add_argument(
        "--namespace",
        metavar="NS",
        help="the graph's namespace (default: one of its own per run, /sim_<hex>; '/' "
        "for the root namespace, where a second graph is refused)",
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
    if args.record is not None and not _recorder_keeps_up(args):
        road["recorder_lag_blocks"] = MAX_RECORDER_LAG_BLOCKS  # the recorder's flow control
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
        try:
            o[node][param] = spec.coerce(parsed)  # strict types; 50 for a double is 50.0
        except ParameterError as exc:
            raise SystemExit(f"error: --set {item!r}: {exc}") from None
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
    """The parameters of one of the graph's nodes (graph.NODE_NAMES), by name.

    Its own (its package's pure config) and the graph layer's (``wait_for``).
    """
    import importlib

    module = importlib.import_module(f"{node}.config")
    return {s.name: s for s in (*module.PARAMS, *GRAPH_PARAMS)}


DISCOVERY_S = 3.0
"""Wall seconds ``simulate`` lets DDS discovery run before it looks for another graph in a
namespace the user chose (a fresh one cannot hold any): a Fast DDS participant announces
itself every 3 s after its first burst, and a short run completed before it had seen a
node that was there all along (under load)."""


def fresh_namespace() -> str:
    """A namespace of its own for one run: ``/sim_`` and 8 random hex digits."""
    return f"/sim_{secrets.token_hex(4)}"


def full_name(namespace: str, node: str) -> str:
    """The fully qualified name of ``node`` in ``namespace``."""
    return f"{namespace.rstrip('/')}/{node}"


def plan(files: Sequence[Path], namespace: str) -> dict[str, dict[str, Any]]:
    """Every parameter of each node, as the nodes will hold them (the documented precedence).

    Args:
        files: The params files, in order (the last: ``simulate``'s own overrides).
        namespace: The graph's namespace.

    Raises:
        ParamsFileError: a file that cannot be read or is not a params file.
        SimulationError: a section that names no node of the graph (a typo in a node name,
            an absolute name outside the graph's namespace); a name a node does not have
            (in its section, or in ``/**`` for no node of the graph), a value of another
            type or out of range; each names the node, the parameter and where it was set.
    """
    specs = {n: _node_specs(n) for n in graph.NODE_NAMES}
    fqns = [full_name(namespace, n) for n in graph.NODE_NAMES]
    for f in files:
        for key, _ in read_sections(f):
            if not any(matches(key, fqn) for fqn in fqns):
                raise SimulationError(
                    f"params file {f}: section {key} names no node of the graph in namespace "
                    f"{namespace} (a bare node name, e.g. road_profile_node, names the node "
                    "in whatever namespace it runs)"
                )
    out: dict[str, dict[str, Any]] = {}
    everywhere: dict[str, str] = {}
    for node in graph.NODE_NAMES:
        o = node_overrides(full_name(namespace, node), [str(f) for f in files])
        unknown = sorted(n for n in o.own if n not in specs[node] and n not in RCLPY_PARAMETERS)
        if unknown:
            raise SimulationError(
                f"{node} has no parameter "
                + ", ".join(f"{n} (set in {o.sources[n]})" for n in unknown)
                + f"; it has {', '.join(sorted(specs[node]))}"
            )
        everywhere.update({n: o.sources[n] for n in set(o.values) - o.own})
        values = {s.name: s.default for s in specs[node].values()}
        for name, value in o.values.items():
            if name not in specs[node]:
                continue
            try:
                values[name] = specs[node][name].coerce(value)
            except ParameterError as exc:
                raise SimulationError(f"{node}: {exc} (from {o.sources[name]})") from exc
            reason = specs[node][name].check(values[name])
            if reason is not None:
                raise SimulationError(f"{node}: {reason} (from {o.sources[name]})")
        out[node] = values
    nobody = sorted(
        n
        for n in everywhere
        if n not in RCLPY_PARAMETERS and not any(n in specs[x] for x in graph.NODE_NAMES)
    )
    if nobody:
        raise SimulationError(
            "no node of the graph has the parameter(s) "
            + ", ".join(f"{n} (set in {everywhere[n]})" for n in nobody)
        )
    return out


def _road_timing(planned: Mapping[str, Mapping[str, Any]]) -> tuple[int, int]:
    """(number of blocks, block duration ns) of the run the planned parameters describe.

    Every node's parameters are checked first, alone and together, as the nodes and the
    reference loop check them (:func:`~regen_suspension.closed_loop.node_configs`): a
    set the graph cannot run is refused before any node starts.
    """
    from regen_suspension.closed_loop import node_configs

    params = {n: {k: v for k, v in p.items() if k != WAIT_FOR.name} for n, p in planned.items()}
    try:
        road = node_configs(params).road
    except ValueError as exc:
        raise SimulationError(str(exc)) from exc
    if road.n_blocks is None:
        raise SimulationError("simulate needs a finite duration (road_profile_node.duration > 0)")
    return road.n_blocks, road.timing.block_ns


def _listeners(args: argparse.Namespace) -> list[Node]:
    """A recorder in this process (``--recorder inline``) and a bridge, when asked.

    They must get every message from the first. An inline recorder of a composed run
    installs its tap (:func:`tapped_topics`) before the graph's publishers exist.
    """
    nodes: list[Node] = []
    if args.record is not None and args.recorder in ("inline", "subscribed"):
        from regen_graph.node_support import install_tap
        from regen_suspension.record import Recorder

        # (its progress on record/progress is for a road that waits for it)
        progress = not _recorder_keeps_up(args)
        recorder = Recorder(args.record, progress=progress, tapped=tapped_topics(args))
        install_tap(recorder.tap())
        nodes.append(recorder)
    if args.rerun is not None:
        from regen_suspension.rerun_bridge import RerunBridge

        nodes.append(RerunBridge.from_spec(args.rerun))
    return nodes


def tapped_topics(args: argparse.Namespace) -> frozenset[str]:
    """The topics an inline recorder takes from their publishers' tap (the rest: DDS).

    In a composed run, the per-block topics and ``/clock``: one owner each, made in this
    process and spun by its single-threaded executor (strangers are refused). Not those
    of a replayed road (its thread publishes them), nor any with ``--recorder subscribed``.
    """
    if args.recorder != "inline" or args.processes != "composed":
        return frozenset()
    names = {graph.CLOCK.name, *(t.name for t in graph.PER_BLOCK_TOPICS)}
    if args.replay_road is not None:
        names -= {graph.CLOCK.name, graph.ROAD_PROFILE.name}
    return frozenset(names)


def _recorder_keeps_up(args: argparse.Namespace) -> bool:
    """The recorder takes every per-block topic from the publishers' tap.

    It then records each message as it is published and cannot fall behind, so the road
    need not wait for it.
    """
    return {t.name for t in graph.PER_BLOCK_TOPICS} <= tapped_topics(args)


def _waited_on(node: Node, namespace: str) -> list[str]:
    """The ``wait_for`` entries of a node of this process: ``name:topic`` per topic it takes.

    A node that takes only some of the graph's topics, waited for on every topic, held the
    others' first messages for ever.
    """
    prefix = namespace.rstrip("/")
    taken = {s.topic_name.removeprefix(prefix) for s in node.subscriptions}
    name = node.get_name()
    return [f"{name}:{t.relative}" for t in graph.ALL_TOPICS if t.name in taken]


def _ended_child(children: Sequence[subprocess.Popen[bytes]]) -> SimulationError | None:
    """The error to report if a node process has ended (they run until we stop them)."""
    for child in children:
        if child.poll() is not None:
            if isinstance(child, RecorderProcess):
                return SimulationError(child.ended_early())
            return SimulationError(
                f"node process {child.args!r} ended early with exit code {child.returncode}"
            )
    return None


def _stalled(
    collector: SummaryCollector, children: Sequence[subprocess.Popen[bytes]]
) -> SimulationError | None:
    """A node process that is stopped (SIGSTOP, a debugger), or a node gone silent or stuck."""
    stopped = _stopped_child(children)
    if stopped is not None:
        return stopped
    reason = collector.stall()
    return None if reason is None else SimulationError(reason)


def _stopped_child(children: Sequence[subprocess.Popen[bytes]]) -> SimulationError | None:
    """A node process that is stopped (SIGSTOP, a debugger): the run would wait for it."""
    for child in children:
        if isinstance(child, RecorderProcess) and not child.holds_run:
            continue  # not in the flow control: the run does not wait for it
        try:  # Linux: the state is the field after the command name's parenthesis
            state = Path(f"/proc/{child.pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state in ("T", "t"):
            cmd = child.args
            name = Path(str(cmd[0] if isinstance(cmd, (list, tuple)) else cmd)).name
            what = "the recorder process" if isinstance(child, RecorderProcess) else "node process"
            return SimulationError(
                f"{what} {name} (pid {child.pid}) is stopped "
                "(SIGSTOP or a debugger): the run waits for it"
            )
    return None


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
        # has the ERROR status that says which (the node waits until its readers have its
        # last statuses before it exits, see GraphNode.settle), or gets it within a moment
        # from the node that refused. Else the error is the process's own (it printed its
        # reason above).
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


def _ros_args(
    files: Sequence[Path], params: Sequence[str], namespace: str | None = None
) -> list[str]:
    args = ["--ros-args"]
    if namespace is not None:
        args += ["-r", f"__ns:={namespace}"]
    for f in files:
        args += ["--params-file", str(f)]
    return [*args, *params]


def _start_composed(
    args: argparse.Namespace,
    files: Sequence[Path],
    params: Sequence[str],
    executor: Any,
    nodes: list[Node],
) -> None:
    """The four nodes in this process, on its executor (the namespace is the context's)."""
    from boost_converter_node.node import BoostConverterNode
    from harvest_controller.node import HarvestControllerNode
    from quarter_car_node.node import QuarterCarNode
    from road_profile_node.node import RoadProfileNode

    own = {"cli_args": _ros_args(files, params)}
    makers: list[Callable[[], Node]] = [
        lambda: BoostConverterNode(**own),
        lambda: HarvestControllerNode(**own),
        lambda: QuarterCarNode(**own),
    ]
    if args.replay_road is not None:
        from regen_suspension.replay import Replayer

        makers.append(
            lambda: Replayer(
                args.replay_road,
                [graph.ROAD_PROFILE.name],
                lockstep=True,
                start=False,
                recorder_lag=MAX_RECORDER_LAG_BLOCKS if args.record is not None else None,
            )
        )
    else:
        makers.append(lambda: RoadProfileNode(**own))
    for make in makers:
        n = make()
        nodes.append(n)
        executor.add_node(n)


def executable(package: str, name: str) -> Path:
    """The installed executable ``install/<pkg>/lib/<pkg>/<name>`` that ``ros2 run`` runs."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(package)) / "lib" / package / name
    if not path.exists():
        raise SimulationError(f"executable {path} is not installed (colcon build first)")
    return path


def _start_processes(
    files: Sequence[Path], params: Sequence[str], namespace: str, children: Children
) -> None:
    """One process per node, from the installed executables (as ``ros2 run`` starts them)."""
    env = stop.keep_local_discovery(dict(os.environ))
    for pkg in graph.NODE_NAMES:
        cmd = [str(executable(pkg, pkg)), *_ros_args(files, params, namespace)]
        # A process group of their own: a Ctrl-C in the terminal reaches only this
        # process, which then signals each node once (a second SIGINT would force a node
        # out in the middle of its shutdown).
        children.append(subprocess.Popen(cmd, env=env, process_group=0))


class RecorderProcess(subprocess.Popen[bytes]):
    """The installed ``record`` as a process of its own, in the run's namespace.

    Started with ``--progress`` (the road waits for it, ``recorder_lag_blocks``). Its output
    is passed on to this process's stderr, but for its ``error:`` lines, which ``simulate``
    reports itself, in one line that names the bag (:meth:`finish`).

    Args:
        bag: The bag directory (checked by :func:`prepare`).
        namespace: The run's namespace.
        holds_run: The road waits for its progress (a stopped recorder stalls the run).
    """

    STOP_TIMEOUT_S = 30.0
    """Wall seconds it may take to drain and close the bag after its SIGTERM (then SIGKILL)."""

    def __init__(self, bag: Path, namespace: str, holds_run: bool = True) -> None:
        self.bag = bag
        self.holds_run = holds_run
        self.progress_ns = -1
        self.error_lines: list[str] = []
        cmd = [
            str(executable("regen_suspension", "record")),
            "--out",
            str(bag),
            "--progress",
            "--ros-args",
            "-r",
            f"__ns:={namespace}",
        ]
        env = stop.keep_local_discovery(dict(os.environ))
        # A process group of its own: a Ctrl-C reaches only simulate, which stops it last.
        super().__init__(
            cmd, env=env, process_group=0, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        self._relay = threading.Thread(target=self._pass_on, name="recorder output", daemon=True)
        self._relay.start()

    def _pass_on(self) -> None:
        assert self.stdout is not None
        for raw in self.stdout:
            line = raw.decode(errors="replace")
            if line.startswith("error: "):
                self.error_lines.append(line.removeprefix("error: ").strip())
            else:
                sys.stderr.write(line)
                sys.stderr.flush()

    def watch(self, node: Node) -> None:
        """Follow its progress (``record/progress``) on ``node``."""
        topic = graph.RECORD_PROGRESS

        def take(msg: Any) -> None:
            self.progress_ns = max(self.progress_ns, graph.from_time_msg(msg.clock))

        node.create_subscription(topic.msg_type, topic.relative, take, topic.qos)

    def _said(self) -> str:
        self._relay.join(timeout=5.0)  # what it printed before it ended
        return f": {'; '.join(self.error_lines)}" if self.error_lines else ""

    def ended_early(self) -> str:
        """Why the run cannot go on: the recorder ended before it was stopped."""
        code = self.returncode
        how = (
            f"was killed by {signal.Signals(-code).name}"
            if code is not None and code < 0
            else f"ended with exit code {code}"
        )
        return (
            f"the recorder process (record --out {self.bag}, pid {self.pid}) {how} before "
            f"the run ended{self._said()}; the bag holds what reached the disk (`record "
            f"--recover {self.bag}` closes a cut bag)"
        )

    def finish(self) -> list[str]:
        """Stop it (SIGCONT, SIGTERM; SIGKILL after ``STOP_TIMEOUT_S``) and reap it.

        It takes what is still on its way, then closes the bag. Returns what went wrong with
        the recording (empty when it closed the bag whole).
        """
        if self.poll() is None:
            self.send_signal(signal.SIGCONT)
            self.send_signal(signal.SIGTERM)
        try:
            self.wait(timeout=self.STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.kill()
            self.wait()
            return [
                f"the recorder process did not close {self.bag} within "
                f"{self.STOP_TIMEOUT_S:.0f} s and was killed (`record --recover {self.bag}`)"
            ]
        self._said()  # (its last lines)
        if self.returncode == 0:
            return []
        if self.error_lines:
            return list(self.error_lines)
        return [
            f"the recorder process (record --out {self.bag}) ended with exit code "
            f"{self.returncode}"
        ]


def short_recording(bag: Path, n_blocks: int | None, block_ns: int) -> list[str]:
    """What a bag of a run lacks: a block of a per-block topic (``graph.PER_BLOCK_TOPICS``).

    Each of those topics carries one message a block, stamped on the block grid: their
    stamps must follow each other block by block, and, for a run that completed
    (``n_blocks``), reach its last block.

    Returns:
        One line per topic that lacks blocks (empty: every block is there).
    """
    problems = []
    with BagReader(bag) as reader:
        names = [t.name for t in graph.PER_BLOCK_TOPICS]
        stamps: dict[str, list[int]] = {n: [] for n in names}
        for m in reader.messages(names):
            stamps[m.topic].append(m.log_time_ns)
    for name, seen in stamps.items():
        ks = sorted(t // block_ns for t in seen)  # (chunks may overlap in time)
        gaps = [(a + 1, b - 1) for a, b in itertools.pairwise(ks) if b > a + 1]
        twice = sorted({b for a, b in itertools.pairwise(ks) if b <= a})
        if twice:
            problems.append(f"{name} repeats blocks {', '.join(map(str, twice[:5]))}")
        if not ks and n_blocks is not None:
            problems.append(f"{name} has no message")
            continue
        if ks and ks[0] > 1:
            gaps.insert(0, (0, ks[0] - 1))
        if ks and n_blocks is not None and ks[-1] < n_blocks - 1:
            gaps.append((ks[-1] + 1, n_blocks - 1))
        if gaps:
            where = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in gaps[:5])
            more = f" and {len(gaps) - 5} more gaps" if len(gaps) > 5 else ""
            problems.append(f"{name} lacks blocks {where}{more}")
    if problems:
        return [f"the recording {bag} is short: " + "; ".join(problems)]
    return []


def _spin_until(
    executor: Any,
    done: Callable[[], bool],
    what: Callable[[], str],
    children: Sequence[subprocess.Popen[bytes]],
    timeout_s: float,
) -> None:
    """Spin until ``done()``; a stop request, an ended node process or the timeout ends it."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if stop.requested():
            raise SimulationInterrupted(None)
        if (ended := _ended_child(children) or _stopped_child(children)) is not None:
            raise ended
        if time.monotonic() > deadline:
            raise SimulationError(f"{what()} within {timeout_s:.0f} s")
        executor.spin_once(timeout_sec=0.05)


def read_back(
    executor: Any,
    probe: Node,
    namespace: str,
    planned: Mapping[str, Mapping[str, Any]],
    children: Sequence[subprocess.Popen[bytes]] = (),
    timeout_s: float = 60.0,
) -> None:
    """Read every planned parameter back from the nodes, over their parameter services.

    Args:
        executor: Spins ``probe`` (and, composed, the nodes that answer).
        probe: The node that asks.
        namespace: The graph's namespace.
        planned: Node → parameter → the value ``simulate`` planned.
        children: The node processes (one that ends is an error).
        timeout_s: Wall seconds for the nodes' services to appear and answer.

    Raises:
        SimulationError: a node holds another value or type (names the node, the
            parameter and both values), or did not answer.
    """
    from regen_graph.node_support import read_parameters

    held = read_parameters(
        probe,
        {full_name(namespace, n): list(v) for n, v in planned.items()},
        lambda done, what: _spin_until(executor, done, what, children, timeout_s),
    )
    differ = []
    for node, values in planned.items():
        got = held[full_name(namespace, node)]
        for name, want in values.items():
            have = got[name]
            if have is None and want == []:
                have = []  # rclpy cannot type an empty array: the node holds it unset
            same = have == want and type(have) is type(want)
            if isinstance(want, list) and isinstance(have, list):
                same = same and all(type(a) is type(b) for a, b in zip(want, have, strict=True))
            if not same:
                differ.append(f"{node}.{name}: planned {want!r}, the node holds {have!r}")
    if differ:
        raise SimulationError(
            "the nodes do not hold the parameters simulate planned: " + "; ".join(differ)
        )


def check_alone(probe: Node, namespace: str, started: Sequence[str] = graph.NODE_NAMES) -> None:
    """Refuse a namespace where another node publishes one of the graph's topics.

    A replayed road (``--replay-road``) is published by the replayer under the road's name.

    Raises:
        SimulationError: names each topic and its publishers (a second graph, a leftover
            node, a stray publisher).
    """
    strays = []
    for t in graph.ALL_TOPICS:
        if t.publisher == graph.EVERY_NODE:
            continue
        name = f"{namespace.rstrip('/')}{t.name}"
        found = publishers_on(probe, name)
        expected = [full_name(namespace, t.publisher)] if t.publisher in started else []
        named = [n for n in found if n != UNNAMED]
        # An endpoint seen before discovery named its node is one of ours when the count
        # is ours; anyone named that is not ours, or one publisher too many, is a stranger.
        if len(found) > len(expected) or any(n not in expected for n in named):
            strays.append(f"{name}: {', '.join(found)}")
    if strays:
        raise SimulationError(
            f"namespace {namespace} has another graph or a stray publisher "
            f"({'; '.join(strays)}): run elsewhere (--namespace) or stop them"
        )


def run_graph(
    files: Sequence[Path],
    n_blocks: int,
    block_ns: int,
    args: argparse.Namespace,
    extra: Sequence[NodeFactory] = (),
) -> Summary:
    """Run the graph composed or one process per node (``args.processes``), and tear down.

    This process holds the summary, a recorder or bridge when asked, the ``extra`` nodes
    and, composed, the four nodes too. The recorder, the bridge and the ``extra`` nodes
    start first; the nodes wait for them and for the summary (``wait_for``, given as
    ``-p``, over every file), which starts once every node holds the planned parameters.

    Args:
        files: The params files, as :func:`prepare` returns them.
        n_blocks: The run's number of blocks.
        block_ns: The block duration (ns).
        args: The parsed command line (``args.namespace`` set by :func:`prepare`).
        extra: Further nodes of this process.
    """
    from regen_graph.node_support import install_tap, make_executor
    from regen_suspension.replay import Replayer

    composed = args.processes == "composed"
    # After the end: the last diagnostics and battery messages; across processes a
    # diagnostics period, so that the nodes' counters arrive.
    linger_s = 0.3 if composed else 1.5

    namespace = args.namespace
    stop.init(["simulate", "--ros-args", "-r", f"__ns:={namespace}"])
    nodes: list[Node] = []
    children: Children = []
    watched: Children = children  # the node processes, and the recorder's
    recorder: RecorderProcess | None = None
    executor = make_executor(args.executor)
    summary: Summary | None = None
    late = ""  # why the recorder had not recorded the last block in time
    try:
        planned = plan(files, namespace)
        if args.record is not None and args.recorder == "process":  # first: it takes a moment
            lag = planned[graph.ROAD_PROFILE.publisher]["recorder_lag_blocks"]
            recorder = RecorderProcess(args.record, namespace, holds_run=lag > 0)
            watched = [*children, recorder]
        nodes.extend(_listeners(args))
        wait_for = [graph.SUMMARY, *(n.get_name() for n in nodes)]  # they take every topic
        if recorder is not None:
            wait_for.append(graph.RECORDER)
        for make in extra:
            n = make()
            nodes.append(n)
            wait_for += _waited_on(n, namespace)
        for values in planned.values():
            values[WAIT_FOR.name] = list(wait_for)
        # Quoted: rcl would read a bare y or true as a bool.
        params = ["-p", f"{WAIT_FOR.name}:=[{', '.join(repr(w) for w in wait_for)}]"]
        probe = Node("simulate")
        nodes.append(probe)
        if recorder is not None:
            recorder.watch(probe)
        for n in nodes:
            executor.add_node(n)
        if not args.own_namespace:  # a namespace of the user's: others may be there already
            end = time.monotonic() + DISCOVERY_S
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
        check_alone(probe, namespace, ())
        if not args.quiet:
            print(f"[simulate] the graph runs in namespace {namespace}", file=sys.stderr)
        if composed:
            _start_composed(args, files, params, executor, nodes)
        else:
            _start_processes(files, params, namespace, children)
            if recorder is not None:
                watched = [*children, recorder]
        # A replayed road has no parameters to read back.
        road = graph.ROAD_PROFILE.publisher
        asked = {n: v for n, v in planned.items() if n != road or args.replay_road is None}
        try:
            read_back(executor, probe, namespace, asked, watched)
        except SimulationError:  # another graph answered, or hid ours: name it
            check_alone(probe, namespace)
            raise
        check_alone(probe, namespace)
        collector = SummaryCollector(n_blocks, block_ns)
        nodes.append(collector)
        executor.add_node(collector)
        collector.start_clock()
        for n in nodes:
            if isinstance(n, Replayer):  # a replayed road starts now
                n.start()
        timeout = args.timeout or 60.0 + 10.0 * n_blocks * block_ns * 1e-9
        _spin_until_done(executor, collector, timeout, args.quiet, watched)
        for n in nodes:
            health = getattr(n, "health", None)
            if health is not None:
                health.publish()
        end = time.monotonic() + linger_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        recorded = _recorded_through(recorder, nodes)
        if recorded is not None:  # the recorder has the last block of every per-block topic
            last_ns = (n_blocks - 1) * block_ns
            try:
                _spin_until(
                    executor,
                    lambda: recorded() >= last_ns,
                    lambda: (
                        f"the recorder did not record the run's last block ({last_ns / 1e9:.2f} s)"
                    ),
                    watched,
                    RecorderProcess.STOP_TIMEOUT_S,
                )
            except SimulationError as exc:
                # The run completed (its summary stands): what the recording lacks is
                # reported with it. (A recorder stopped for seconds may get nothing more:
                # Fast DDS can stop sending to a reader that did not answer.)
                late = str(exc)
        summary = collector.summary()
    finally:
        install_tap(None)  # (the publishers made keep it until they are destroyed)
        _stop_children(children)
        errors = [] if recorder is None else _finish_recorder(recorder, nodes)
        errors += _teardown(executor, nodes)
    assert summary is not None  # the try block completed
    if args.record is not None and not errors:
        errors = short_recording(args.record, n_blocks, block_ns) or ([late] if late else [])
    if errors:
        raise RecordingFailed(summary, args, errors)
    return summary


def _recorded_through(
    recorder: RecorderProcess | None, nodes: Sequence[Node]
) -> Callable[[], int] | None:
    """How far the run's recorder has recorded (ns), wherever it runs; None: no recorder."""
    if recorder is not None:
        return lambda: recorder.progress_ns
    from regen_suspension.record import Recorder

    for n in nodes:
        if isinstance(n, Recorder):
            return lambda: n.recorded_through_ns
    return None


def _finish_recorder(recorder: RecorderProcess, nodes: Sequence[Node]) -> list[str]:
    """Stop the recorder last: once what the nodes of this process published has reached it.

    Returns:
        What went wrong with the recording.
    """
    from regen_graph.node_support import GraphNode

    for n in nodes:
        if isinstance(n, GraphNode) and n.context.ok():
            n.settle(0.5)
    return recorder.finish()


def _teardown(executor: rclpy.executors.Executor, nodes: Sequence[Node]) -> list[str]:
    """Shut the executor down, then close and destroy the nodes and the context.

    The executor first: an EventsExecutor that is not shut down keeps the publishers of
    destroyed nodes alive.

    Returns:
        What a recorder could not write (it closed its bag as far as it got), and what a
        bridge could not show.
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


def _stop_children(children: Sequence[subprocess.Popen[bytes]]) -> None:
    """End the node processes: one SIGTERM each, then SIGKILL after 10 s.

    SIGTERM, which a node takes as it takes SIGINT (:mod:`regen_graph.stop`), and which
    ends a process still starting Python quietly: a SIGINT then (a Ctrl-C in the first
    seconds of a multi-process run) gave a ``KeyboardInterrupt`` traceback from inside
    ``site``. SIGCONT first: a process stopped with SIGSTOP (or by a debugger) keeps a
    signal pending until it runs again, so it took the whole 10 s and a SIGKILL, ending
    without its last diagnostics and leaving its DDS state to time out.
    """
    for child in children:
        if child.poll() is None:
            child.send_signal(signal.SIGCONT)
            child.send_signal(signal.SIGTERM)
    for child in children:
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def prepare(argv: Sequence[str]) -> tuple[argparse.Namespace, list[Path], int, int]:
    """Parse and check a command line, before anything starts.

    Chooses the run's namespace (``args.namespace``: the one given, else one of its own),
    writes the command line's overrides as the last params file and plans every node's
    parameters from the files in the one precedence (:func:`plan`), checked as the nodes
    check them, alone and together.

    Returns:
        The parsed arguments, the params files the nodes get (the command line's
        overrides last), the number of blocks and the block duration (ns).

    Raises:
        SystemExit: a bad argument (argparse), a bad ``ROS_DOMAIN_ID`` or ``--set``.
        ParamsFileError: a params file is missing or malformed.
        SimulationError: parameters the graph cannot run, a bad namespace, an --out it
            cannot write.
        BagError: a --replay-road bag that cannot be read.
    """
    from rclpy.validate_namespace import validate_namespace

    args = build_parser().parse_args(list(argv))
    check_ros_environment()
    stop.keep_local_discovery()
    namespace = args.namespace or fresh_namespace()
    try:
        validate_namespace(namespace)
    except Exception as exc:  # rclpy's InvalidNamespaceException
        raise SimulationError(f"--namespace {namespace!r}: {exc}") from None
    args.own_namespace, args.namespace = args.namespace is None, namespace
    files = [Path(f) for f in args.params_file or []]
    if args.replay_road is not None and args.processes != "composed":
        raise SimulationError("--replay-road runs composed (the replayer lives in this process)")
    if args.record is not None:
        check_bag_dir(args.record)
    files.append(_write_overrides(args.out, _overrides(args)))
    planned = plan(files, namespace)
    if args.replay_road is not None:
        from regen_suspension.replay import road_timing

        n_blocks, block_ns = road_timing(args.replay_road)
    else:
        n_blocks, block_ns = _road_timing(planned)
    return args, files, n_blocks, block_ns


def simulate(
    argv: Sequence[str], extra: Sequence[NodeFactory] = ()
) -> tuple[Summary, argparse.Namespace]:
    """Run one scenario from command-line arguments; ``extra`` nodes join this process.

    The ``extra`` nodes start before the graph, which waits until they have subscribed.

    Raises:
        ParamsFileError: a params file is missing or malformed.
        SimulationError: the run did not complete, or could not start (a parameter the
            nodes do not hold as planned, another graph in the namespace).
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
    except StartError as exc:  # rcl could not start (e.g. its log directory)
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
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
    data["namespace"] = args.namespace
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
