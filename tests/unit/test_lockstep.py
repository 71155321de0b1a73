"""The lockstep core without ROS: the road's window, the join of a node's inputs, the grid."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from regen_graph.lockstep import (
    MAX_EARLY_MESSAGES,
    MAX_LOOKAHEAD_BLOCKS,
    MAX_RECORDER_LAG_BLOCKS,
    BlockGrid,
    BlockRefused,
    Join,
    SendWindow,
    Timing,
    TimingError,
)

BLOCK_NS = 50_000_000


# --------------------------------------------------------------------------- timing, grid


def test_timing_from_rates_and_its_refusals() -> None:
    t = Timing.from_rates(1000.0, 20.0)
    assert (t.dt_ns, t.samples, t.block_ns, t.dt_s) == (1_000_000, 50, BLOCK_NS, 1e-3)
    assert t.blocks_in(120.0) == 2400
    assert t.blocks_in(10.01) == 201  # the last block ends after the duration
    assert t.blocks_in(0.0) is None  # endless
    for rates, match in (
        ((1000.0, 30.0), "whole number of samples"),
        ((3.0, 1.0), "whole number of ns"),
        ((0.0, 1.0), "physics_rate_hz"),
        ((1000.0, float("nan")), "exchange_rate_hz"),
    ):
        with pytest.raises(TimingError, match=match):
            Timing.from_rates(*rates)
    with pytest.raises(TimingError, match="duration"):
        t.blocks_in(float("inf"))


def test_grid_names_the_block_of_a_stamp_and_refuses_one_off_it() -> None:
    grid = BlockGrid(BLOCK_NS)
    assert grid.index("/x", 3 * BLOCK_NS) == 3
    assert grid.start_ns(3) == 3 * BLOCK_NS
    assert grid.check_block("/x", 2 * BLOCK_NS, 3 * BLOCK_NS) == 2
    with pytest.raises(BlockRefused, match=r"/x a message \(t = 0\.051 s\): stamp off the block"):
        grid.index("/x", BLOCK_NS + 1_000_000)
    with pytest.raises(BlockRefused, match=r"block 2 .*spans 100000000 ns"):
        grid.check_block("/x", 2 * BLOCK_NS, 4 * BLOCK_NS)
    with pytest.raises(BlockRefused):
        grid.index("/x", -BLOCK_NS)


# --------------------------------------------------------------------------- the road's side


def test_window_sends_w_ahead_and_takes_acks_in_order() -> None:
    w = SendWindow(2, n_blocks=5)
    assert list(w.due()) == [0, 1]
    for k in w.due():
        w.mark_sent(k)
    assert list(w.due()) == []
    w.ack("/a", BLOCK_NS, 0)
    assert list(w.due()) == [2]
    w.mark_sent(2)
    for k in (1, 2):
        w.ack("/a", (k + 1) * BLOCK_NS, k)
    assert list(w.due()) == [3, 4]  # and never past the last block
    for k in (3, 4):
        w.mark_sent(k)
        w.ack("/a", (k + 1) * BLOCK_NS, k)
    assert w.done and list(w.due()) == []


def test_window_refuses_repeats_acks_out_of_order_and_for_blocks_not_sent() -> None:
    w = SendWindow(2)
    w.mark_sent(0)
    w.mark_sent(1)
    w.ack("/a", BLOCK_NS, 0)
    with pytest.raises(BlockRefused, match="block 0 was already acknowledged"):
        w.ack("/a", BLOCK_NS, 0)
    with pytest.raises(BlockRefused, match="out of order"):
        w.ack("/a", 3 * BLOCK_NS, 2)  # block 2 was never sent
    w.mark_sent(2)
    with pytest.raises(BlockRefused, match="out of order"):
        w.ack("/a", 3 * BLOCK_NS, 2)  # block 1 first
    assert w.acked == 0 and not w.done
    with pytest.raises(ValueError, match="not the next one due"):
        w.mark_sent(5)
    for bad in (0, MAX_LOOKAHEAD_BLOCKS + 1):
        with pytest.raises(TimingError):
            SendWindow(bad)


def test_window_with_a_follower_sends_no_block_more_than_its_lag_beyond_it() -> None:
    """A recorder in the flow control: block k goes out once the loop has taken k - W and
    the follower has taken k - R; a follower that stops holds the road, one released does
    not, and an earlier report changes nothing."""
    w = SendWindow(2, n_blocks=100, follower_lag=3)
    assert list(w.due()) == [0, 1] and not w.held_by_follower
    for _ in range(10):  # the loop acks at once: only the follower holds the road
        for j in w.due():
            w.mark_sent(j)
        if w.acked + 1 < w.sent:
            w.ack("/a", BLOCK_NS, w.acked + 1)
    assert w.sent == 3 and w.held_by_follower and list(w.due()) == []
    with pytest.raises(ValueError, match="not the next one due"):
        w.mark_sent(3)
    w.follow(1)  # it has taken blocks 0 and 1: up to block 4 may go out
    assert list(w.due()) == [3, 4]
    w.follow(0)  # an older report
    assert list(w.due()) == [3, 4]
    for j in w.due():
        w.mark_sent(j)
    while w.acked + 1 < w.sent:
        w.ack("/a", BLOCK_NS, w.acked + 1)
    assert w.sent == 5 and w.held_by_follower
    w.follow(None)  # it stopped recording: only the loop holds the road now
    assert list(w.due()) == [5, 6] and not w.held_by_follower
    for bad in (0, MAX_RECORDER_LAG_BLOCKS + 1):
        with pytest.raises(TimingError, match="follower lag"):
            SendWindow(2, follower_lag=bad)


@settings(max_examples=60, deadline=None)
@given(
    lag=st.integers(1, 8),
    lookahead=st.integers(1, 5),
    steps=st.lists(st.sampled_from(["ack", "follow", "send"]), max_size=200),
)
def test_the_road_is_never_more_than_the_lag_ahead_of_its_follower(
    lag: int, lookahead: int, steps: list[str]
) -> None:
    """Whatever the order of acks and reports, sent <= followed + 1 + lag and <= acked + 1 + W."""
    w = SendWindow(lookahead, n_blocks=50, follower_lag=lag)
    followed = -1
    for step in steps:
        if step == "send":
            for j in w.due():
                w.mark_sent(j)
        elif step == "ack" and w.acked + 1 < w.sent:
            w.ack("/a", BLOCK_NS, w.acked + 1)
        elif step == "follow" and followed + 1 < w.sent:
            followed += 1
            w.follow(followed)
        assert w.sent <= followed + 1 + lag
        assert w.sent <= w.acked + 1 + lookahead


# --------------------------------------------------------------------------- the join


def test_join_hands_out_complete_blocks_in_order_whatever_the_arrival_order() -> None:
    j = Join({"road": 1, "law": 0}, grid=BlockGrid(BLOCK_NS))
    j.put_stamped("road", 0, "r0")
    j.put_stamped("road", BLOCK_NS, "r1")  # one ahead: within the road's horizon
    assert list(j.ready()) == []
    j.put_stamped("law", 0, "l0")
    assert list(j.ready()) == [(0, {"road": "r0", "law": "l0"})]
    assert j.next == 1 and j.has("road", 1) and not j.has("law", 1)
    j.put_stamped("law", BLOCK_NS, "l1")
    assert list(j.ready()) == [(1, {"road": "r1", "law": "l1"})]


def test_join_refuses_repeats_second_publishers_and_what_runs_ahead() -> None:
    j = Join({"state": 0, "soc": 0}, grid=BlockGrid(BLOCK_NS))
    j.put_stamped("state", 0, 1)
    with pytest.raises(BlockRefused, match="a second message for the same block"):
        j.put_stamped("state", 0, 2)
    with pytest.raises(BlockRefused, match="ahead of the loop: the node waits for block 0"):
        j.put_stamped("soc", BLOCK_NS, 0.7)
    j.put_stamped("soc", 0, 0.7)
    assert [k for k, _ in j.ready()] == [0]
    with pytest.raises(BlockRefused, match=r"state block 0 .*taken already"):
        j.put_stamped("state", 0, 3)
    with pytest.raises(BlockRefused, match="off the block grid"):
        j.put_stamped("state", BLOCK_NS + 1, 4)


def test_join_holds_what_comes_before_the_grid_and_places_it_then() -> None:
    j = Join({"command": 0, "state": 0}, given={"state": {0: None}})
    j.put_stamped("command", 0, "c0")  # stamp 0 is block 0 on any grid
    assert list(j.ready()) == [(0, {"command": "c0", "state": None})]
    j.put_stamped("command", BLOCK_NS, "c1")  # before any state block told the size
    assert list(j.ready()) == []
    j.set_grid(BlockGrid(BLOCK_NS))
    j.put("state", 0, 1, "s0")
    assert list(j.ready()) == [(1, {"command": "c1", "state": "s0"})]
    # a held message that turns out ahead of the loop is refused when the grid is known
    k = Join({"command": 0})
    k.put_stamped("command", 5 * BLOCK_NS, "c5")
    with pytest.raises(BlockRefused, match="ahead of the loop"):
        k.set_grid(BlockGrid(BLOCK_NS))
    # and it holds a bounded number
    m = Join({"command": 0})
    for i in range(MAX_EARLY_MESSAGES):
        m.put_stamped("command", (i + 1) * BLOCK_NS, i)
    with pytest.raises(BlockRefused, match="too many messages before the block size"):
        m.put_stamped("command", 99 * BLOCK_NS, 99)


@settings(max_examples=60, deadline=None)
@given(st.permutations(range(12)), st.integers(1, 4))
def test_any_delivery_order_gives_the_same_blocks(order: list[int], lookahead: int) -> None:
    """A car-like join over six blocks: road and law messages delivered in any order that
    the lockstep allows (each law only once its block's predecessor was computed, roads at
    most W ahead) yield blocks 0..5 in order with their own inputs."""
    messages = [("road", k) for k in range(6)] + [("law", k) for k in range(6)]
    j = Join({"road": lookahead - 1, "law": 0}, grid=BlockGrid(BLOCK_NS))
    pending = [messages[i] for i in order]
    out: list[tuple[int, dict[str, object]]] = []
    for _ in range(len(pending) * len(pending)):
        if not pending:
            break
        for msg in list(pending):
            name, k = msg
            allowed = k <= j.next + j.horizons[name]
            if allowed:
                j.put(name, k * BLOCK_NS, k, (name, k))
                pending.remove(msg)
                out.extend(j.ready())
                break
    assert [k for k, _ in out] == list(range(6))
    assert all(v == {"road": ("road", k), "law": ("law", k)} for k, v in out)


def test_every_road_lookahead_the_parameters_allow_is_a_valid_window() -> None:
    for w, n in itertools.product((1, 2, MAX_LOOKAHEAD_BLOCKS), (1, 7)):
        window = SendWindow(w, n)
        assert len(window.due()) == min(w, n)
