"""What the command-line tools share: ROS arguments split off and errors in one line."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Mapping, Sequence

from regen_graph.stop import StartError


def _number(text: str, what: str, ok: Callable[[float], bool], integer: bool = False) -> float:
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed {what}") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"{text!r}: allowed {what}")
    return value


def wall_seconds(text: str) -> float:
    """An argparse type: a finite number of seconds >= 0."""
    return _number(text, "a finite number of seconds >= 0", lambda v: v >= 0.0)


def positive_seconds(text: str) -> float:
    """An argparse type: a finite number of seconds > 0."""
    return _number(text, "a finite number of seconds > 0", lambda v: v > 0.0)


def positive_count(text: str) -> int:
    """An argparse type: a whole number >= 1."""
    return int(_number(text, "a whole number >= 1", lambda v: v >= 1, integer=True))


def os_error_text(exc: OSError) -> str:
    """An OSError as one line: what failed and on which path (``cannot write X: reason``)."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is None:
        return reason
    return f"{exc.filename}: {reason}"


def user_args(full: Sequence[str], prog: str) -> list[str]:
    """The arguments after the program name with the ROS arguments (``--ros-args ...``) removed.

    Raises:
        SystemExit: ROS arguments rcl cannot parse (a ``-p`` rule without a value, a
            params file rcl refuses): exit code 2 and the reason on one line, as argparse
            does for its own arguments.
    """
    from rclpy.utilities import remove_ros_args

    from regen_graph.stop import check_ros_arguments

    try:
        check_ros_arguments(full)
    except StartError as exc:
        argparse.ArgumentParser(prog=prog).exit(2, f"{prog}: error: {exc}\n")
    return list(remove_ros_args(list(full)))[1:]


MAX_DOMAIN_ID = 232
"""The largest ``ROS_DOMAIN_ID`` Fast DDS can use: its ports 7400 + 250·id + offsets must
stay below 65536 (above it the participant is not created and nothing says why)."""


def check_ros_environment(environ: Mapping[str, str] | None = None) -> None:
    """Refuse a ``ROS_DOMAIN_ID`` rcl or Fast DDS would misread, before rclpy starts.

    rcl reads it with strtoul: ``-1`` became the default domain 0 (the run joined
    whatever else runs there), ``abc`` ends rclpy.init with an exception, 300 is taken
    but Fast DDS cannot open its ports.

    Raises:
        SystemExit: exit code 1 and the reason on one line.
    """
    env = os.environ if environ is None else environ
    text = env.get("ROS_DOMAIN_ID", "").strip()
    if text and not (text.isascii() and text.isdigit() and int(text) <= MAX_DOMAIN_ID):
        raise SystemExit(
            f"error: ROS_DOMAIN_ID = {env['ROS_DOMAIN_ID']!r}: allowed a whole number 0 to "
            f"{MAX_DOMAIN_ID} (Fast DDS's ports 7400 + 250 × id must stay below 65536)"
        )


def init_ros(args: Sequence[str]) -> None:
    """Start rclpy with the project's stop handling (:func:`regen_graph.stop.init`).

    Raises:
        SystemExit: rcl cannot start (a log directory it cannot create, a domain it
            cannot use): exit code 1 and rcl's reason on one line.
    """
    from regen_graph import stop

    check_ros_environment()
    try:
        stop.init(list(args))
    except StartError as exc:
        raise SystemExit(f"error: {exc}") from None
