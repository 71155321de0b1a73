"""The road's step of the lockstep, no rclpy: which blocks go out, their samples, the acks.

The road node (:mod:`road_profile_node.node`) and the reference loop
(:mod:`regen_suspension.closed_loop`) both drive the road through :class:`RoadStage`:
block k goes out once the loop has taken block k − W, which the converter's law for block
k − W + 1 says (:class:`~regen_graph.lockstep.SendWindow`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from regen_graph.contract import LAW_TOPIC
from regen_graph.lockstep import BlockGrid, BlockRefused, SendWindow, Timing
from road_profile_node.config import RoadConfig
from road_profile_node.drive import RoadBlockSource


class RoadStage:
    """The road's side of the lockstep over a road source.

    Args:
        source: The road core.
        timing: The physics step and the blocks (the source's).
        lookahead: W, blocks sent ahead of the last one the loop has taken.
        n_blocks: Blocks of the run (None: endless).
    """

    def __init__(
        self, source: RoadBlockSource, timing: Timing, lookahead: int, n_blocks: int | None
    ) -> None:
        self.source = source
        self.timing = timing
        self.window = SendWindow(lookahead, n_blocks)
        self._started = False

    @classmethod
    def of(cls, config: RoadConfig) -> RoadStage:
        """The stage of a road configuration (realises the road: takes a moment)."""
        return cls(config.source(), config.timing, config.lookahead_blocks, config.n_blocks)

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

    def send(self, k: int) -> npt.NDArray[np.float64]:
        """The samples of block k (``ROAD_CHANNELS``), the next one due; it counts as sent."""
        self.window.mark_sent(k)
        return self.source.block(k)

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
