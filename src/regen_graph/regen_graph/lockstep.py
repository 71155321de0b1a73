"""The lockstep of the loop, no rclpy: which blocks may go out, and when a node may compute.

The loop runs in exchange blocks of N physics samples: block k covers (t_k, t_k + N·dt],
t_k = k·N·dt. Who waits for what::

    road:        block k goes out once k <= acked + W          (W: lookahead_blocks)
    car:         state k      from road k and law k
    controller:  command k+1  from state k and the battery reported at t_k
    converter:   law k+1      from command k+1 and state k      (law 0 from command 0)
    road:        acked = k    on law k+1
    road:        and, with a recorder in the flow control, k <= recorded + R
                 (R: recorder_lag_blocks; recorded: the block the recorder holds every
                 per-block message of, on /record/progress)

Law k+1 exists only once the controller and the converter have both accepted state k,
so the road's ack says that the whole loop has taken block k (an ack from the state
itself would count a block that a consumer then refused).

Every input of a node is keyed by the block it belongs to and joined in :class:`Join`,
which hands out complete blocks in order, whatever order the messages came in: the graph
computes the same thing composed, in separate processes and in the reference loop
without ROS (:mod:`regen_suspension.closed_loop`). The road's side is
:class:`SendWindow`.

Nothing but the road runs ahead: the loop is sequential (each block needs the law the
last one produced). So an input may be at most its *horizon* ahead of the block its
node waits for: 0 for every input but the road's, W − 1 for the road's. A message the
lockstep cannot take (off the block grid, ahead of its horizon, a repeat or a second one
for the same block) raises :class:`BlockRefused`, which names the input and the block;
the node refuses it and the run ends (see docs/design.md).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

MAX_LOOKAHEAD_BLOCKS = 100
"""The most blocks the road may send ahead of the loop's progress (``lookahead_blocks``)."""

MAX_RECORDER_LAG_BLOCKS = 50
"""The most blocks the road may send ahead of a recorder's progress (``recorder_lag_blocks``).

A recorder in another process is not in the loop: it falls behind when its core is busy,
and a reader more than a topic's history behind (``/clock``: 100 messages, one a block)
loses messages at the writer. Held to this many blocks, it is never more than about 50
messages of any topic behind."""

MAX_PHYSICS_RATE_HZ = 100_000.0
"""The highest physics rate a run may have (``physics_rate_hz``): a step of 10 µs. A car
whose natural frequencies lie above its Nyquist frequency cannot be simulated at all."""

MAX_EARLY_MESSAGES = 16
"""Messages an input may hold before the node knows the block size (see :class:`Join`)."""

NS_PER_S = 1_000_000_000


class TimingError(ValueError):
    """Rates or a duration that do not make a whole number of samples and blocks."""


class BlockRefused(ValueError):  # noqa: N818 (a refusal, like a rejection, not an error)
    """A message the lockstep does not take: names the input, the block and why.

    Attributes:
        input: The input (a topic name, or a name of the caller's).
        block: The block it claimed to belong to (None when its stamp is not on the grid).
        stamp_ns: Its stamp (ns).
        reason: Why it was refused.
    """

    def __init__(self, input: str, stamp_ns: int, block: int | None, reason: str) -> None:
        self.input = input
        self.stamp_ns = stamp_ns
        self.block = block
        self.reason = reason
        where = f"block {block}" if block is not None else "a message"
        super().__init__(f"{input} {where} (t = {stamp_ns / NS_PER_S:.3f} s): {reason}")


@dataclass(frozen=True)
class Timing:
    """The physics step and the exchange blocks of a run.

    Attributes:
        dt_ns: Physics time step (ns).
        samples: Physics samples per exchange block, N.
    """

    dt_ns: int
    samples: int

    def __post_init__(self) -> None:
        if self.dt_ns < 1 or self.samples < 1:
            raise TimingError(
                f"need dt_ns >= 1 and samples >= 1, got {self.dt_ns}, {self.samples}"
            )

    @classmethod
    def from_rates(cls, physics_rate_hz: float, exchange_rate_hz: float) -> Timing:
        """The timing of a physics rate and a block rate (Hz).

        Raises:
            TimingError: a rate that is not a positive finite number, a physics step that
                is not a whole number of ns, or a block that is not a whole number of
                samples.
        """
        for name, rate in (
            ("physics_rate_hz", physics_rate_hz),
            ("exchange_rate_hz", exchange_rate_hz),
        ):
            if not (math.isfinite(rate) and rate > 0.0):
                raise TimingError(f"{name} = {rate!r} must be a finite rate > 0 Hz")
        n = physics_rate_hz / exchange_rate_hz
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise TimingError(
                f"physics_rate_hz / exchange_rate_hz = {physics_rate_hz:g} / "
                f"{exchange_rate_hz:g} must be a whole number of samples per block"
            )
        dt_ns = NS_PER_S / physics_rate_hz
        if abs(dt_ns - round(dt_ns)) > 1e-6:
            raise TimingError(
                f"physics_rate_hz = {physics_rate_hz:g} must give a whole number of ns per step"
            )
        return cls(round(dt_ns), round(n))

    # (kept once computed: the stages read them every block)

    @functools.cached_property
    def dt_s(self) -> float:
        """Physics time step (s)."""
        return self.dt_ns / NS_PER_S

    @functools.cached_property
    def block_ns(self) -> int:
        """Duration of a block (ns)."""
        return self.dt_ns * self.samples

    @functools.cached_property
    def grid(self) -> BlockGrid:
        """The block grid."""
        return BlockGrid(self.block_ns)

    def blocks_in(self, duration_s: float) -> int | None:
        """Blocks that cover ``duration_s`` (the last one may end after it); None for 0.

        Raises:
            TimingError: a negative or non-finite duration.
        """
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise TimingError(f"duration = {duration_s!r} must be a finite time >= 0 s")
        duration_ns = round(duration_s * NS_PER_S)
        return -(-duration_ns // self.block_ns) if duration_ns > 0 else None


@dataclass(frozen=True)
class BlockGrid:
    """Block k starts at k·block_ns: stamps to block indices and back.

    Attributes:
        block_ns: Duration of a block (ns).
    """

    block_ns: int

    def __post_init__(self) -> None:
        if self.block_ns < 1:
            raise TimingError(f"a block must last at least 1 ns, got {self.block_ns}")

    def start_ns(self, k: int) -> int:
        """Stamp of block k (ns)."""
        return k * self.block_ns

    def index(self, input: str, stamp_ns: int) -> int:
        """The block a stamp belongs to.

        Raises:
            BlockRefused: a stamp before 0 or between two block starts.
        """
        k, rest = divmod(stamp_ns, self.block_ns)
        if rest or k < 0:
            raise BlockRefused(
                input, stamp_ns, None, f"stamp off the block grid of {self.block_ns} ns"
            )
        return k

    def check_block(self, input: str, start_ns: int, end_ns: int) -> int:
        """The index of a block that starts and ends where given; refuses another span."""
        k = self.index(input, start_ns)
        if end_ns - start_ns != self.block_ns:
            raise BlockRefused(
                input,
                start_ns,
                k,
                f"the block spans {end_ns - start_ns} ns, the run's blocks {self.block_ns} ns",
            )
        return k


class SendWindow:
    """The road's side of the lockstep: which blocks may go out, and their acks.

    Blocks ``acked + 1 .. acked + lookahead`` may be out at once (and no more than
    ``n_blocks``); acks come in order, each for a block already sent. With a follower (a
    recorder in another process, ``follower_lag``), block k goes out only once the
    follower has taken block ``k - follower_lag`` too (:meth:`follow`): a follower that
    falls behind slows the run instead of losing messages.

    Args:
        lookahead: W, blocks sent ahead of the last acked one (1 to MAX_LOOKAHEAD_BLOCKS).
        n_blocks: Blocks of the run (None: endless).
        follower_lag: R, blocks sent ahead of the follower's progress (1 to
            MAX_RECORDER_LAG_BLOCKS), or None: no follower.
    """

    def __init__(
        self, lookahead: int, n_blocks: int | None = None, follower_lag: int | None = None
    ) -> None:
        if not 1 <= lookahead <= MAX_LOOKAHEAD_BLOCKS:
            raise TimingError(
                f"lookahead = {lookahead} must be 1 to {MAX_LOOKAHEAD_BLOCKS} blocks"
            )
        if n_blocks is not None and n_blocks < 1:
            raise TimingError(f"a run needs at least one block, got {n_blocks}")
        if follower_lag is not None and not 1 <= follower_lag <= MAX_RECORDER_LAG_BLOCKS:
            raise TimingError(
                f"follower lag = {follower_lag} must be 1 to {MAX_RECORDER_LAG_BLOCKS} blocks"
            )
        self.lookahead = lookahead
        self.n_blocks = n_blocks
        self.follower_lag = follower_lag
        self.acked = -1
        self.followed = -1
        """The last block the follower has taken (-1: none yet)."""
        self.sent = 0

    def _limit(self) -> int:
        """The first block that may not go out now."""
        limit = self.acked + 1 + self.lookahead
        if self.follower_lag is not None:
            limit = min(limit, self.followed + 1 + self.follower_lag)
        if self.n_blocks is not None:
            limit = min(limit, self.n_blocks)
        return limit

    def due(self) -> range:
        """The blocks that may go out now (in order)."""
        return range(self.sent, max(self._limit(), self.sent))

    def mark_sent(self, k: int) -> None:
        """Block k went out (the first one of :meth:`due`)."""
        if k != self.sent or k >= self._limit():
            raise ValueError(f"block {k} is not the next one due ({self.due()})")
        self.sent += 1

    def follow(self, k: int | None) -> None:
        """The follower has taken block k (an earlier report changes nothing).

        None: the follower no longer holds the run (it stopped recording).
        """
        if k is None:
            self.follower_lag = None
        else:
            self.followed = max(self.followed, k)

    @property
    def held_by_follower(self) -> bool:
        """True when the next block waits for the follower only (the loop has taken enough)."""
        if self.follower_lag is None or self.followed + 1 + self.follower_lag > self.sent:
            return False
        return self.acked + 1 + self.lookahead > self.sent and (
            self.n_blocks is None or self.sent < self.n_blocks
        )

    def ack(self, input: str, stamp_ns: int, k: int) -> None:
        """Block k is done (the loop has taken it).

        Raises:
            BlockRefused: an ack out of order: a repeat, or one for a block not sent yet.
        """
        if k <= self.acked:
            raise BlockRefused(
                input, stamp_ns, k, f"block {k} was already acknowledged (a repeat)"
            )
        if k != self.acked + 1 or k >= self.sent:
            raise BlockRefused(
                input,
                stamp_ns,
                k,
                f"out of order: the loop is at block {self.acked + 1} and {self.sent} "
                "blocks were sent",
            )
        self.acked = k

    @property
    def done(self) -> bool:
        """True once every block of a finite run is acked."""
        return self.n_blocks is not None and self.acked + 1 >= self.n_blocks


class Join:
    """A node's inputs keyed by block; hands out the blocks whose inputs are all in, in order.

    Taking a message and handing out a block cost O(1) (a count of the inputs the next
    block still lacks), so that a node pays little for them block after block.

    Args:
        horizons: Input name → how many blocks beyond the one the node waits for it may
            be (0: at most that block).
        first: The first block the node waits for.
        given: Inputs known in advance, by block (e.g. "no state before block 0").
        grid: The block grid, or None until the first block tells it (:meth:`set_grid`);
            until then a message stamped after 0 is held (at most MAX_EARLY_MESSAGES).
        offsets: Input name → what its block k is joined as (k + offset): the converter
            makes law k+1 from state k. Refusals name the input's own block.
    """

    def __init__(
        self,
        horizons: Mapping[str, int],
        first: int = 0,
        given: Mapping[str, Mapping[int, Any]] | None = None,
        grid: BlockGrid | None = None,
        offsets: Mapping[str, int] | None = None,
    ) -> None:
        self.horizons = dict(horizons)
        self.offsets = dict(offsets or {})
        self.next = first
        self.grid = grid
        self._have: dict[str, dict[int, Any]] = {name: {} for name in self.horizons}
        self._inputs = tuple(self._have.values())  # in the order of ``horizons``
        self._early: list[tuple[str, int, Any]] = []
        for name, values in (given or {}).items():
            self._have[name].update(values)
        self._missing = self._count_missing()

    def _count_missing(self) -> int:
        """The inputs block ``next`` still lacks."""
        k = self.next
        missing = 0
        for have in self._inputs:
            if k not in have:
                missing += 1
        return missing

    def set_grid(self, grid: BlockGrid) -> None:
        """Take the block grid, and place what came before it.

        Raises:
            BlockRefused: a held message that is off the grid or out of its horizon.
        """
        self.grid = grid
        early, self._early = self._early, []
        for name, stamp, value in early:
            self.put_stamped(name, stamp, value)

    def put_stamped(self, name: str, stamp_ns: int, value: Any) -> None:
        """Take an input stamped at the start of its block (ns); see :meth:`put`."""
        if self.grid is None:
            if stamp_ns == 0:
                self.put(name, stamp_ns, 0, value)
            elif len(self._early) < MAX_EARLY_MESSAGES:
                self._early.append((name, stamp_ns, value))
            else:
                raise BlockRefused(
                    name, stamp_ns, None, "too many messages before the block size is known"
                )
            return
        k, rest = divmod(stamp_ns, self.grid.block_ns)
        if rest or k < 0:
            self.grid.index(name, stamp_ns)  # raises: off the grid
        self.put(name, stamp_ns, k, value)

    def offer(self, name: str, stamp_ns: int, value: Any) -> tuple[Any, ...] | None:
        """Take an input, then hand out the next block if its inputs are now all in.

        :meth:`put_stamped` (the input stamped at the start of its block), then
        :meth:`take`. Each message of a node goes this way: one
        call, and for the block the node waits for (the usual case) a few comparisons and
        a dict entry.

        Returns:
            The next block's inputs, in the order of ``horizons``, or None.

        Raises:
            BlockRefused: as :meth:`put` and :meth:`put_stamped`.
        """
        k = None
        if self.grid is not None:
            k, rest = divmod(stamp_ns, self.grid.block_ns)
            if rest:
                k = None  # (put_stamped refuses it)
        if k is not None and k + self.offsets.get(name, 0) == self.next:
            have = self._have[name]
            key = self.next
            if key not in have:
                have[key] = value
                self._missing -= 1
                return None if self._missing else self.take()
        if k is None:
            self.put_stamped(name, stamp_ns, value)
        else:
            self.put(name, stamp_ns, k, value)  # (and its refusals)
        return self.take()

    def put(self, name: str, stamp_ns: int, k: int, value: Any) -> None:
        """Take input ``name`` of block k (its own block: see ``offsets``).

        Raises:
            BlockRefused: block k was taken already, is ahead of the input's horizon, or
                already has this input.
        """
        have = self._have[name]
        offset = self.offsets.get(name, 0)
        key, waits = k + offset, self.next - offset
        if key < self.next:
            raise BlockRefused(
                name, stamp_ns, k, f"block {k} was taken already (a repeat or a second publisher)"
            )
        if key > self.next + self.horizons[name]:
            raise BlockRefused(
                name,
                stamp_ns,
                k,
                f"ahead of the loop: the node waits for block {waits}",
            )
        if key in have:
            raise BlockRefused(
                name, stamp_ns, k, "a second message for the same block (a second publisher?)"
            )
        have[key] = value
        if key == self.next:
            self._missing -= 1

    def has(self, name: str, k: int) -> bool:
        """True when input ``name`` of block k is in (and not handed out yet)."""
        return k + self.offsets.get(name, 0) in self._have[name]

    def take(self) -> tuple[Any, ...] | None:
        """The next block's inputs, in the order of ``horizons``, once all are in (else None).

        The block is handed out: ``next`` moves on to the one after it.
        """
        if self._missing:
            return None
        k = self.next
        inputs = self._inputs
        if len(inputs) == 2:  # (every node's join: the common case spelt out)
            values: tuple[Any, ...] = (inputs[0].pop(k), inputs[1].pop(k))
        else:
            values = tuple([have.pop(k) for have in inputs])
        self.next = k + 1
        self._missing = self._count_missing()
        return values

    def ready(self) -> Iterator[tuple[int, dict[str, Any]]]:
        """Hand out (k, {input: value}) for every complete block from the next one, in order."""
        while (values := self.take()) is not None:
            yield self.next - 1, dict(zip(self.horizons, values, strict=True))
