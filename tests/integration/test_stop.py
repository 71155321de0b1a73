"""SIGINT and SIGTERM stop a spin between callbacks, never inside rclpy (regen_graph.stop).

CI once saw ``harvest_controller`` end with exit code 1 on SIGINT: rclpy's own handler shut
the context down from its thread while the executor's thread was inside ``take_message``.
These tests signal a busy executor from inside its own callbacks, where that race lived.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Future
from std_msgs.msg import Int32

from regen_graph import stop
from support.spin import spin_until_done

pytestmark = pytest.mark.ros


def _events_executor():
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


EXECUTORS = {"events": _events_executor, "single": SingleThreadedExecutor}


class _PingPong:
    """A node that answers its own messages: the executor never runs out of work."""

    def __init__(self, signal_after: int | None = None) -> None:
        import rclpy

        self.node = rclpy.create_node("stop_ping_pong")
        self.count = 0
        self.signal_after = signal_after
        self._pub = self.node.create_publisher(Int32, "/stop_test/ping", 10)
        self.node.create_subscription(Int32, "/stop_test/ping", self._on_ping, 10)

    def _on_ping(self, msg: Int32) -> None:
        self.count += 1
        if self.count == self.signal_after:
            os.kill(os.getpid(), signal.SIGINT)
        self._pub.publish(Int32(data=msg.data + 1))

    def start(self) -> None:
        self._pub.publish(Int32(data=0))


@pytest.fixture()
def stop_session():
    """The default context started as the project's executables start it."""
    before = {s: signal.getsignal(s) for s in stop.SIGNALS}
    stop.init(["test_stop"])
    yield
    stop.shutdown()
    assert {s: signal.getsignal(s) for s in stop.SIGNALS} == before


@pytest.mark.parametrize("kind", sorted(EXECUTORS))
def test_a_signal_inside_a_busy_spin_stops_it_with_the_context_still_up(
    stop_session, kind: str
) -> None:
    pp = _PingPong(signal_after=500)
    executor = EXECUTORS[kind]()
    executor.add_node(pp.node)
    pp.start()
    try:
        assert stop.spin_until_stopped(executor, pp.node, step_s=0.05) is True
        # The spin kept taking messages after the signal (the busy loop) and nothing was
        # shut down under it: the process itself decides when to end.
        assert pp.count >= 500
        assert executor.context.ok()
        assert stop.requested()
    finally:
        executor.remove_node(pp.node)
        pp.node.destroy_node()


@pytest.fixture()
def idle_node(stop_session):
    """A node with nothing to do, on a SingleThreadedExecutor."""
    import rclpy

    node = rclpy.create_node("stop_idle")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    yield node, executor
    executor.remove_node(node)
    node.destroy_node()


def test_sigterm_stops_like_sigint(idle_node) -> None:
    node, executor = idle_node
    timer = node.create_timer(0.01, lambda: (timer.cancel(), os.kill(os.getpid(), signal.SIGTERM)))
    assert stop.spin_until_stopped(executor, node, step_s=0.05) is True


def test_a_second_signal_raises_keyboard_interrupt(stop_session) -> None:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.05)
    assert stop.requested()
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)


@pytest.mark.parametrize("kind", sorted(EXECUTORS))
def test_the_spin_returns_false_when_its_future_completes(stop_session, kind: str) -> None:
    pp = _PingPong()
    executor = EXECUTORS[kind]()
    executor.add_node(pp.node)
    done: Future = Future()
    pp.node.create_timer(0.1, lambda: done.done() or done.set_result(pp.count))
    pp.start()
    try:
        assert stop.spin_until_stopped(executor, pp.node, done, step_s=0.05) is False
        assert done.done()
        assert not stop.requested()
    finally:
        executor.remove_node(pp.node)
        pp.node.destroy_node()


@pytest.mark.parametrize("kind", sorted(EXECUTORS))
def test_an_exception_from_on_step_ends_the_spin_and_is_raised(stop_session, kind: str) -> None:
    pp = _PingPong()
    executor = EXECUTORS[kind]()
    executor.add_node(pp.node)
    steps: list[int] = []

    def on_step() -> BaseException | None:
        steps.append(pp.count)
        return RuntimeError("node process ended") if len(steps) == 3 else None

    pp.start()
    try:
        with pytest.raises(RuntimeError, match="node process ended"):
            stop.spin_until_stopped(executor, pp.node, step_s=0.05, on_step=on_step)
        assert len(steps) == 3
        assert steps[-1] > 0  # the busy spin was running between the checks
    finally:
        executor.remove_node(pp.node)
        pp.node.destroy_node()


def test_a_request_before_the_spin_returns_at_once(idle_node) -> None:
    node, executor = idle_node
    stop.request()
    assert stop.spin_until_stopped(executor, node) is True


@pytest.mark.parametrize("kind", sorted(EXECUTORS))
def test_spin_until_done_times_out_while_the_executor_stays_busy(stop_session, kind: str) -> None:
    pp = _PingPong()
    executor = EXECUTORS[kind]()
    executor.add_node(pp.node)
    pp.start()
    try:
        with pytest.raises(TimeoutError, match=r"not done within 0\.5 s"):
            spin_until_done(executor, pp.node, Future(), 0.5)
        assert pp.count > 0
    finally:
        executor.remove_node(pp.node)
        pp.node.destroy_node()


def test_shutdown_clears_the_request() -> None:
    stop.init(["test_stop"])
    stop.request()
    stop.shutdown()
    assert not stop.requested()
