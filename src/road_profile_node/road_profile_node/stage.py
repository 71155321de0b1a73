"""The road's step of the lockstep, no rclpy: which blocks go out, their samples, the acks.

The road node (:mod:`road_profile_node.node`) and the reference loop
(:mod:`regen_suspension.closed_loop`) both drive the road through :class:`RoadStage`:
block k goes out once the loop has taken block k − W, which the converter's law for block
k − W + 1 says, and, with a recorder in the flow control, once the recorder has taken
block k − R (:class:`~regen_graph.lockstep.SendWindow`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from regen_graph.contract import LAW_TOPIC, RECORD_RELEASED_NS
from regen_graph.lockstep import BlockGrid, BlockRefused, SendWindow, Timing
from road_profile_node.config import RoadConfig
from road_profile_node.drive import RoadBlockSource


class Pacer:
    """Paced mode: when a block may go out on the wall clock, at ``rate`` sim s per wall s.

    The schedule is a line through an anchor (wall time, sim time): block k is due at
    ``anchor_wall + (t_k - anchor_sim) / rate``. It is anchored when the first block goes
    out and again at every change of the rate (or from lockstep to paced), at the wall time
    of the change and the sim time the schedule had reached then (never beyond the next
    block due: a loop that lagged does not run flat out to catch up). So a change takes
    effect from the moment it is made, not as if the run had had that rate from its start.
    """

    def __init__(self) -> None:
        self._anchor: tuple[float, int] | None = None
        self._rate: float | None = None

    @property
    def started(self) -> bool:
        """True once anchored."""
        return self._anchor is not None

    def start(self, wall_s: float, sim_ns: int, rate: float) -> None:
        """Anchor the schedule: the block starting at ``sim_ns`` is due at ``wall_s``."""
        self._anchor = (wall_s, sim_ns)
        self._rate = rate

    def change(self, wall_s: float, next_ns: int, rate: float) -> None:
        """The rate is ``rate`` from ``wall_s`` on; ``next_ns`` is the next block's start."""
        if self._anchor is None or self._rate is None:
            self.start(wall_s, next_ns, rate)
            return
        reached = self.sim_at(wall_s)
        self.start(wall_s, min(reached, next_ns), rate)

    def sim_at(self, wall_s: float) -> int:
        """The sim time (ns) the schedule has reached at ``wall_s``."""
        assert self._anchor is not None and self._rate is not None
        wall0, sim0 = self._anchor
        return sim0 + round((wall_s - wall0) * self._rate * 1e9)

    def due_s(self, start_ns: int) -> float:
        """The wall time (s) the block starting at ``start_ns`` is due."""
        assert self._anchor is not None and self._rate is not None
        wall0, sim0 = self._anchor
        return wall0 + (start_ns - sim0) * 1e-9 / self._rate


class RoadStage:
    """The road's side of the lockstep over a road source.

    Args:
        source: The road core.
        timing: The physics step and the blocks (the source's).
        lookahead: W, blocks sent ahead of the last one the loop has taken.
        n_blocks: Blocks of the run (None: endless).
        recorder_lag: R, blocks sent ahead of a recorder's progress (None: no recorder
            holds the road).
    """

    def __init__(
        self,
        source: RoadBlockSource,
        timing: Timing,
        lookahead: int,
        n_blocks: int | None,
        recorder_lag: int | None = None,
    ) -> None:
        self.source = source
        self.timing = timing
        self.window = SendWindow(lookahead, n_blocks, recorder_lag)
        self._started = False

    @classmethod
    def of(cls, config: RoadConfig) -> RoadStage:
        """The stage of a road configuration (realises the road: takes a moment)."""
        return cls(
            config.source(),
            config.timing,
            config.lookahead_blocks,
            config.n_blocks,
            config.recorder_lag_blocks or None,
        )

    @property
    def grid(self) -> BlockGrid:
        """The block grid."""
        return self.timing.grid

    @property
    def done(self) -> bool:
        """True once the loop has taken every block of a finite run."""
        return self.window.done

    def reconfigure(self, config: RoadConfig) -> None:
        """Take a configuration accepted at run time (only the node's pacing can change)."""

    def due(self) -> range:
        """The blocks that may go out now, in order."""
        return self.window.due()

    @property
    def next_ns(self) -> int:
        """The start of the next block to go out (ns)."""
        return self.grid.start_ns(self.window.sent)

    def send(self, k: int) -> npt.NDArray[np.float64]:
        """The samples of block k (``ROAD_CHANNELS``), the next one due; it counts as sent."""
        self.window.mark_sent(k)
        return self.source.block(k)

    def take_progress(self, stamp_ns: int) -> None:
        """A recorder holds every per-block message through ``stamp_ns`` (ns).

        :data:`~regen_graph.graph.RECORD_RELEASED_NS` and later: it no longer holds the road.
        """
        if stamp_ns >= RECORD_RELEASED_NS:
            self.window.follow(None)
        elif stamp_ns >= 0:
            self.window.follow(stamp_ns // self.grid.block_ns)

    def take_law(self, stamp_ns: int) -> int | None:
        """Take the law for the block at ``stamp_ns``: the block it acks (None for block 0).

        Raises:
            BlockRefused: a law off the grid, a second law for block 0, an ack out of order.
        """
        j = self.grid.index(LAW_TOPIC, stamp_ns)
        if j == 0:  # the law for block 0: the loop starts, no block is done yet
            if self._started:
                raise BlockRefused(LAW_TOPIC, stamp_ns, 0, "a second law for block 0")
            self._started = True
            return None
        self.window.ack(LAW_TOPIC, stamp_ns, j - 1)
        return j - 1
