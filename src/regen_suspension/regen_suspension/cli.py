"""What the command-line tools share: ROS arguments split off and errors in one line."""

from __future__ import annotations

import argparse
from collections.abc import Sequence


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

    try:
        return list(remove_ros_args(list(full)))[1:]
    except Exception as exc:  # rclpy's RCLInvalidROSArgsError and RCLError
        # rcl appends ", at <source file>:<line>" frames; the reason is before them.
        reason = " ".join(str(exc).split(", at /")[0].split())
        argparse.ArgumentParser(prog=prog).exit(2, f"{prog}: error: bad ROS arguments: {reason}\n")
        raise  # not reached: exit raises SystemExit
