"""SIGINT and SIGTERM as a stop request that the spin checks between callbacks.

rclpy's own signal handlers shut the context down from a thread of their own, while the
executor's thread may be in the middle of a take or a publish. Under load that race shows
as ``RuntimeError: Unable to convert call argument '0' to Python object`` from
``take_message`` (a node process ending with exit code 1 after Ctrl-C) or
``RCLError: Failed to publish: publisher's context is invalid`` (``simulate`` ending with
a traceback).

Every executable of the project therefore starts rclpy through :func:`init` and spins
through :func:`spin_until_stopped`. The first SIGINT or SIGTERM only sets a flag; a timer
sees it within ``step_s`` and the spin returns, and the process ends in order: its nodes
are destroyed and the context is shut down in the same thread (:func:`shutdown`). A
second signal raises :class:`KeyboardInterrupt`, for a process that does not stop.

Outside the main thread (where Python cannot install signal handlers) :func:`init` leaves
rclpy's default handlers in place.

:func:`init` also keeps DDS on this host (:func:`keep_local_discovery`) unless the user set
a non-empty ``ROS_AUTOMATIC_DISCOVERY_RANGE``, lets its services answer a client they
have not matched yet (:func:`patient_services`), and remembers the command line it started
rclpy with (:func:`arguments`): the nodes read their parameter overrides from it in the
project's precedence (:mod:`regen_graph.overrides`).
"""

from __future__ import annotations

import os
import signal
import threading
import weakref
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

SIGNALS = (signal.SIGINT, signal.SIGTERM)

RCLError: type[RuntimeError] = _rclpy.RCLError
"""What rcl raises through rclpy (bad ROS arguments, an environment it cannot start in)."""

DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
LOCAL_RANGE = "LOCALHOST"

# A plain flag, not a threading.Event: the handler runs in the main thread between two
# bytecodes, possibly while that thread holds the very lock an Event would take.
_requested = False
_previous: dict[int, Any] = {}


def requested() -> bool:
    """True once SIGINT or SIGTERM arrived since :func:`init`."""
    return _requested


def request() -> None:
    """Ask the loop to stop, as a signal would (for tests and embedding code)."""
    global _requested
    _requested = True


def _on_signal(signum: int, frame: FrameType | None) -> None:
    del frame
    if _requested:
        raise KeyboardInterrupt(f"second {signal.Signals(signum).name}")
    request()


_arguments: weakref.WeakKeyDictionary[Context, tuple[str, ...]] = weakref.WeakKeyDictionary()


def keep_local_discovery(env: dict[str, str] | None = None) -> dict[str, str]:
    """DDS discovery on this host only, unless the user set a non-empty range.

    rcl reads ``ROS_AUTOMATIC_DISCOVERY_RANGE`` when rclpy starts; unset or empty it means
    the whole subnet. This sets it to ``LOCALHOST`` in ``env`` (default: this process's
    environment, before rclpy starts) and returns a copy, e.g. for a child process.
    """
    target: Any = os.environ if env is None else env
    if not target.get(DISCOVERY_RANGE, "").strip():
        target[DISCOVERY_RANGE] = LOCAL_RANGE
    return dict(target)


PROFILES_FILE = "FASTRTPS_DEFAULT_PROFILES_FILE"
"""Where Fast DDS 2 (Jazzy's) reads its XML profiles from (``FASTDDS_`` in Fast DDS 3)."""

SERVICE_PROFILES = Path(__file__).with_name("fastdds_services.xml")
"""The project's Fast DDS profile: how long a service waits for a late client's reader
(``max_blocking_time`` of the ``service`` profile, 2 s; :func:`patient_services`)."""


def patient_services(env: dict[str, str] | None = None) -> dict[str, str]:
    """Let this process's services answer a client whose reader they have not matched yet.

    ``wait_for_service`` is true once the *client* has matched the service; a request
    that arrives before the *service* has matched the client's response reader (under
    load, a second or more after) has its answer dropped by rmw_fastrtps after 100 ms
    ("failed to send response (timeout): client will not receive response"), and
    ``ros2 param get/describe/set``, which ask once and wait without a limit, hang. With
    the project's profile (:data:`SERVICE_PROFILES`) a service waits up to 2 s for
    that match instead, and no longer than the match takes. Left alone when the user
    gives Fast DDS profiles of their own (the variable, ``FASTDDS_DEFAULT_PROFILES_FILE``,
    or ``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory). Sets it in ``env``
    (default: this process's environment, before rclpy starts) and returns a copy.
    """
    target: Any = os.environ if env is None else env
    own = (PROFILES_FILE, "FASTDDS_DEFAULT_PROFILES_FILE")
    if not any(target.get(v) for v in own) and not Path("DEFAULT_FASTRTPS_PROFILES.xml").exists():
        target[PROFILES_FILE] = str(SERVICE_PROFILES)
    return dict(target)


def arguments(context: Context | None = None) -> tuple[str, ...] | None:
    """The command line :func:`init` started ``context`` with (default: rclpy's default).

    None for a context started otherwise.
    """
    ctx = context if context is not None else rclpy.get_default_context()
    return _arguments.get(ctx)


class StartError(RuntimeError):
    """rcl refused the command line or cannot start: one line, and the exit code to end with.

    Attributes:
        code: 2 for ROS arguments rcl cannot parse (as argparse ends on a bad argument), 1
            for an environment rcl cannot start in (a log directory it cannot create).
    """

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def rcl_error_text(exc: BaseException) -> str:
    """An rcl error as one line: the reason, without rcl's ``, at <file>:<line>`` frames."""
    return " ".join(str(exc).split(", at /")[0].split())


def check_ros_arguments(argv: Sequence[str]) -> None:
    """Refuse ROS arguments rcl cannot parse, before rclpy starts.

    ``rclpy.init`` on such a command line logs rcl's ``Failed to parse global arguments``
    and raises an RCLError whose text carries rcl's source frames; rcl's argument parser
    alone (``remove_ros_args``) says nothing and raises the reason.

    Raises:
        StartError: a ``-p`` rule without ``name:=value``, a remap without its rule, a log
            level rcl does not know, a params file rcl's parser refuses (code 2).
    """
    from rclpy.utilities import remove_ros_args

    try:
        remove_ros_args(list(argv))
    except RCLError as exc:  # and its RCLInvalidROSArgsError
        text = rcl_error_text(exc).removeprefix("Failed to parse ROS arguments: ")
        raise StartError(f"bad ROS arguments: {text}", 2) from None


def init(args: Sequence[str] | None = None) -> None:
    """``rclpy.init`` with SIGINT and SIGTERM turned into a stop request, DDS on this host.

    Args:
        args: The command line, ROS arguments included (default ``sys.argv``).

    Raises:
        StartError: ROS arguments rcl cannot parse (:func:`check_ros_arguments`), or rcl
            cannot start; the handlers are left as they were.
    """
    import sys

    global _requested
    _requested = False
    keep_local_discovery()
    patient_services()
    argv = tuple(args) if args is not None else tuple(sys.argv)
    check_ros_arguments(argv)
    try:
        if threading.current_thread() is not threading.main_thread():
            rclpy.init(args=list(argv))
        else:
            for sig in SIGNALS:
                _previous.setdefault(sig, signal.getsignal(sig))
                signal.signal(sig, _on_signal)
            rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        _restore_handlers()
        raise StartError(f"rcl cannot start: {rcl_error_text(exc)}", 1) from None
    _arguments[rclpy.get_default_context()] = argv


def _restore_handlers() -> None:
    if threading.current_thread() is threading.main_thread():
        while _previous:
            sig, handler = _previous.popitem()
            signal.signal(sig, handler)


def shutdown() -> None:
    """Shut the default context down (if up), clear the request, restore the handlers."""
    global _requested
    _requested = False
    try:
        rclpy.try_shutdown()
    finally:
        _restore_handlers()


def spin_until_stopped(
    executor: Executor,
    node: Node,
    future: Future | None = None,
    step_s: float = 0.2,
    on_step: Callable[[], BaseException | None] | None = None,
) -> bool:
    """Spin until ``future`` is done, a stop is requested or the context shuts down.

    A steady-clock timer on ``node`` checks the stop request every ``step_s``: a busy
    EventsExecutor does not return from ``spin_until_future_complete`` at its timeout, and
    Python runs a signal handler only between bytecodes, so the loop itself would not see
    the request until the run ends.

    Args:
        executor: The executor, with ``node`` added.
        node: Carries the timer.
        future: What to spin until (None: until stopped).
        step_s: Period of the check (wall seconds).
        on_step: Called at every check; an exception it returns ends the spin and is
            raised here (raising it inside the callback would make the EventsExecutor log
            it as fatal).

    Returns:
        True when it ended on a stop request.
    """
    if _requested:
        return True
    target: Future = Future()
    failure: list[BaseException] = []

    def finish(_: object = None) -> None:
        if not target.done():
            target.set_result(None)

    def check() -> None:
        if _requested:
            finish()  # a stop wins over whatever on_step would report
        elif on_step is not None and (exc := on_step()) is not None:
            failure.append(exc)
            finish()

    if future is not None:
        future.add_done_callback(finish)
    timer = node.create_timer(step_s, check, clock=Clock(clock_type=ClockType.STEADY_TIME))
    try:
        while not target.done() and executor.context.ok():
            executor.spin_until_future_complete(target, timeout_sec=step_s)
    finally:
        node.destroy_timer(timer)
    if failure:
        raise failure[0]
    return _requested
