"""Paced mode: a change of rate is measured from the change, not from the start (issue 11)."""

from __future__ import annotations

import pytest

from road_profile_node.stage import Pacer

S = 1_000_000_000


def test_a_lower_rate_at_30_s_does_not_stall_the_run() -> None:
    """Issue 11: ``rate_factor 0.5`` at sim 30 s gave no /clock for about 40 s (the due
    time of block t was t / 0.5 from the start of the run: 60 s, at wall 30 s)."""
    p = Pacer()
    p.start(100.0, 0, 1.0)  # wall 100 s: block 0 due
    assert p.due_s(30 * S) == pytest.approx(130.0)
    p.change(130.0, 30 * S, 0.5)  # at wall 130 s, the next block starts at 30 s
    assert p.due_s(30 * S) == pytest.approx(130.0)  # at once, not at 160 s
    assert p.due_s(31 * S) == pytest.approx(132.0)  # then 2 wall s per sim s


def test_a_higher_rate_does_not_run_flat_out_to_catch_up() -> None:
    p = Pacer()
    p.start(0.0, 0, 1.0)
    p.change(30.0, 30 * S, 10.0)
    assert p.due_s(31 * S) == pytest.approx(30.1)  # not "due since 3.1 s"


def test_a_lagging_loop_is_not_made_to_catch_up_after_a_change() -> None:
    p = Pacer()
    p.start(0.0, 0, 1.0)
    # at wall 50 s the loop has only reached 30 s (it is slow): the schedule would be at
    # 50 s; re-anchored at the next block, not at 50 s, so no burst of 20 s of blocks
    p.change(50.0, 30 * S, 1.0)
    assert p.due_s(30 * S) == pytest.approx(50.0)
    assert p.due_s(40 * S) == pytest.approx(60.0)


def test_a_change_before_the_start_anchors_it() -> None:
    p = Pacer()
    assert not p.started
    p.change(5.0, 0, 2.0)
    assert p.started and p.due_s(S) == pytest.approx(5.5)
