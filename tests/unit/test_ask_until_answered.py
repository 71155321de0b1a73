"""Service requests sent again until answered (regen_graph.node_support.ask_until_answered).

Fast DDS drops the answer to a request that reaches a service before the service has matched
the client's response reader, although the client's ``wait_for_service`` was already true
(ros2/rmw_fastrtps#390, #467). A client that asks once then waits for good: what the
parameter-service waits of tests/e2e/test_ros_user.py did under the suite's load.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from rclpy.task import Future

from regen_graph.node_support import ask_until_answered


class DroppingService:
    """A service whose first ``drop`` requests are never answered (their answers lost)."""

    def __init__(self, drop: int) -> None:
        self.drop = drop
        self.requests = 0

    def ask(self) -> Future:
        self.requests += 1
        future = Future()
        if self.requests > self.drop:
            future.set_result(f"answer to request {self.requests}")
        return future


def spin_for(wall_s: float) -> Callable[[Callable[[], bool], Callable[[], str]], None]:
    """A stand-in for an executor's spin: polls ``done`` until it holds or ``wall_s`` passed."""

    def spin_until(done: Callable[[], bool], what: Callable[[], str]) -> None:
        end = time.monotonic() + wall_s
        while not done():
            if time.monotonic() > end:
                raise TimeoutError(what())
            time.sleep(0.001)

    return spin_until


def test_a_dropped_request_is_asked_again_and_the_first_answer_taken() -> None:
    lossy = DroppingService(drop=2)
    answers = ask_until_answered({"road": lossy.ask}, spin_for(5.0), again_s=0.01)
    assert answers == {"road": "answer to request 3"}
    assert lossy.requests == 3


def test_an_answered_request_is_not_sent_again() -> None:
    first, late = DroppingService(drop=0), DroppingService(drop=1)
    answers = ask_until_answered({"a": first.ask, "b": late.ask}, spin_for(5.0), again_s=0.01)
    assert answers == {"a": "answer to request 1", "b": "answer to request 2"}
    assert (first.requests, late.requests) == (1, 2)


def test_asking_once_is_what_waits_for_good() -> None:
    """The cause: with no second request (``again_s`` longer than the wait) no answer comes."""
    lossy = DroppingService(drop=1)
    with pytest.raises(TimeoutError, match=r"no answer to road \(requests sent: 1\)"):
        ask_until_answered({"road": lossy.ask}, spin_for(0.2), again_s=60.0)
