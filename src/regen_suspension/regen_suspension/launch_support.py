"""What the launch file decides, as plain functions (launch and launch_ros are not on PyPI).

``launch/regen_suspension.launch.py`` only turns these into launch actions, so the tests
import this module:

* :func:`check_params_file` and :func:`check_record_dir`: the arguments are checked before
  anything starts (a missing ``params_file`` is an error, not a warning and a run of the
  defaults; a ``record`` directory that holds something is an error, not a run without a
  bag).
* :func:`processes`: the node list. The four nodes, the ``summary`` (it prints the run's
  summary at the end, as ``simulate`` does), a recorder and a bridge when asked; every node
  gets ``wait_for`` = the listeners, so they receive every message from the first, and the
  road ``shutdown_when_done``.
* :class:`ExitPolicy`: a process that exits non-zero ends the launch with that exit code
  and a message; the summary's exit ends it with the summary's code (0 for a complete run,
  1 when the run ended on an error); the road's normal end leaves it to the summary.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from regen_graph import graph
from regen_graph.lockstep import MAX_RECORDER_LAG_BLOCKS
from regen_suspension.params import ParamsFileError, read_params_file

PACKAGE = "regen_suspension"
RECORDER = graph.RECORDER
BRIDGE = "rerun_bridge"


INTERRUPTED = 130
"""The exit code of the summary (and simulate) stopped by SIGINT or SIGTERM."""


class LaunchError(ValueError):
    """A launch argument that cannot be used: the launch does not start."""


def check_params_file(text: str) -> Path | None:
    """The ``params_file`` argument: None when empty, else a readable params file.

    Raises:
        LaunchError: it does not exist, is not a file or is not a params file.
    """
    if not text.strip():
        return None
    path = Path(text).expanduser()
    if not path.is_file():
        what = "is a directory" if path.is_dir() else "does not exist"
        raise LaunchError(f"params_file:={text}: {path} {what}")
    try:
        read_params_file(path)
    except (ParamsFileError, OSError) as exc:
        raise LaunchError(f"params_file:={text}: {exc}") from exc
    return path.resolve()


def check_record_dir(text: str) -> Path | None:
    """The ``record`` argument: None when empty, else a directory to create (or empty).

    Raises:
        LaunchError: it exists and holds something, or is a file.
    """
    if not text.strip():
        return None
    path = Path(text).expanduser()
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise LaunchError(f"record:={text}: {path} exists and is not an empty directory")
    return path.resolve()


def bridge_arguments(text: str) -> list[str] | None:
    """The ``rerun`` argument as ``rerun_bridge`` options (None: no bridge).

    ``true``/``1``/``yes`` spawn a viewer; ``spawn``, ``connect[:ADDR]`` and ``save:PATH``
    are the bridge's sinks.

    Raises:
        LaunchError: anything else.
    """
    from regen_suspension.rerun_bridge import RerunBridgeError, parse_sink

    value = text.strip()
    if value.lower() in ("", "0", "false", "no"):
        return None
    if value.lower() in ("1", "true", "yes"):
        value = "spawn"
    try:
        sink = parse_sink(value)
    except RerunBridgeError as exc:
        raise LaunchError(f"rerun:={text}: {exc}") from exc
    if sink.kind == "spawn":
        return ["--spawn"]
    if sink.kind == "connect":
        assert sink.target is not None
        return ["--connect", sink.target]
    assert sink.target is not None
    return ["--save", sink.target]


@dataclass(frozen=True)
class Process:
    """One process of the launch.

    Attributes:
        package: Its package.
        executable: Its executable.
        name: The node name.
        role: ``node``, ``road``, ``summary``, ``recorder`` or ``bridge``.
        parameters: Params files and dicts, in order (later ones win).
        arguments: Command-line arguments.
    """

    package: str
    executable: str
    name: str
    role: str
    parameters: tuple[Any, ...] = ()
    arguments: tuple[str, ...] = ()

    @property
    def node_name(self) -> str | None:
        """The name to give the node, or None for a tool that names its own nodes.

        A name given in launch renames every node of the process (``-r __node:=``); the
        summary has a second node of its own.
        """
        return self.name if self.role in ("node", "road") else None


def processes(
    params_file: Path | None, record: Path | None, bridge: list[str] | None
) -> list[Process]:
    """The launch's processes: listeners first, then the nodes (the road last)."""
    listeners = [Process(PACKAGE, "summary", graph.SUMMARY, "summary")]
    if record is not None:
        listeners.append(
            Process(
                PACKAGE, "record", RECORDER, "recorder", (), ("--out", str(record), "--progress")
            )
        )
    if bridge is not None:
        listeners.append(Process(PACKAGE, "rerun_bridge", BRIDGE, "bridge", (), tuple(bridge)))
    files: tuple[Any, ...] = (str(params_file),) if params_file is not None else ()
    wait_for = {"wait_for": [p.name for p in listeners]}
    nodes = [
        Process(pkg, pkg, pkg, "node", (*files, wait_for))
        for pkg in graph.NODE_NAMES
        if pkg != "road_profile_node"
    ]
    # The recorder is in the flow control: one that falls behind slows the run.
    lag = {"recorder_lag_blocks": MAX_RECORDER_LAG_BLOCKS} if record is not None else {}
    road = Process(
        "road_profile_node",
        "road_profile_node",
        "road_profile_node",
        "road",
        (*files, {**wait_for, "shutdown_when_done": True, **lag}),
    )
    return [*listeners, *nodes, road]


@dataclass
class ExitPolicy:
    """Who ends the launch, and with which exit code.

    Attributes:
        code: The launch's exit code (the first non-zero one).
        reasons: What ended it, in order.
    """

    code: int = 0
    reasons: list[str] = field(default_factory=list)
    ending: bool = False

    def on_exit(self, name: str, role: str, returncode: int) -> str | None:
        """A process ended; returns the reason to end the launch now (None: go on)."""
        if returncode != 0 and self.code == 0:
            self.code = returncode if 0 < returncode < 256 else 1
        if self.ending:
            if returncode != 0:
                self.reasons.append(f"{name} exited with code {returncode}")
            return None
        reason: str | None = None
        if role == "summary":
            if returncode == 0:
                reason = "the run is complete"
            elif returncode == INTERRUPTED:
                reason = "the run was interrupted (Ctrl-C): the summary of what was simulated"
            else:
                reason = f"the run ended with an error (summary exit code {returncode})"
        elif returncode != 0:
            reason = f"{name} exited with code {returncode}: the launch ends"
        elif role != "road":
            reason = f"{name} ended: the launch ends"
        if reason is not None:
            self.ending = True
            self.reasons.append(reason)
        return reason

    def exit_hook(self) -> None:
        """At interpreter exit: end ``ros2 launch`` with :attr:`code` (it would say 0).

        ``launch`` returns 1 only for its own errors, never a process's code; registered
        with :func:`atexit.register` by the launch file.
        """
        if self.code:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(self.code)
