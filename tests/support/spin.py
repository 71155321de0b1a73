"""Spinning a test's executor until a future is done, with a wall-time limit."""

from __future__ import annotations

import time

from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.task import Future

from regen_graph.stop import spin_until_stopped


def spin_until_done(executor: Executor, node: Node, future: Future, timeout_s: float) -> None:
    """Spin until ``future`` is done (a stop request also ends it).

    Raises:
        TimeoutError: not within ``timeout_s`` wall seconds (checked by the timer of
            :func:`spin_until_stopped`, so also while the executor stays busy).
    """
    end = time.monotonic() + timeout_s

    def overdue() -> BaseException | None:
        if time.monotonic() > end:
            return TimeoutError(f"not done within {timeout_s:g} s wall")
        return None

    spin_until_stopped(executor, node, future, on_step=overdue)
