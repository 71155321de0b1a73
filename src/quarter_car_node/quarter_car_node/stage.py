"""The car's step of the lockstep, no rclpy: road block k and law k in, state block k out.

The node (:mod:`quarter_car_node.node`) and the reference loop
(:mod:`regen_suspension.closed_loop`) both run the car through :class:`CarStage`, so
they join its inputs and step it the same way. The physics time step is the road's: the
first road block gives it (and the block size every later block must have).

The node puts what arrives on the wire into the join (:meth:`CarStage.put_road` checks a
road block's spacing, size and grid), which hands each complete block to
:meth:`CarStage.step`; the reference loop, whose blocks come in order on its own grid,
calls :meth:`CarStage.step` itself.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from quarter_car_node.config import CarConfig, check_law, check_timing
from quarter_car_node.integrator import QuarterCar
from regen_graph.contract import LAW_TOPIC, ROAD_TOPIC, STATE_CHANNELS, Block
from regen_graph.kernels import COMPILED, Kernel
from regen_graph.lockstep import MAX_LOOKAHEAD_BLOCKS, BlockGrid, BlockRefused, Join, Timing
from regen_graph.wire import ActuatorLaw

FloatArray = npt.NDArray[np.float64]

CAR_CHANNELS = STATE_CHANNELS[:-1]
"""The state channels the car computes; the last, ``speed_mps``, is the road's."""
_CAR_SUMS = len(CAR_CHANNELS)
_SPEED = STATE_CHANNELS.index("speed_mps")

_new = tuple.__new__


class CarBlock(NamedTuple):
    """One computed block (a named tuple: cheap to make, once a block).

    Attributes:
        k: Block index.
        start_ns: Its start t_k (ns).
        dt_ns: Physics time step (ns).
        samples: Every physics sample, shape (N, len(STATE_CHANNELS)).
        sums: Each of the car's channels (``CAR_CHANNELS``) summed over the block, as
            ``np.add.reduce`` sums a column of ``samples`` (for the run's totals).
    """

    k: int
    start_ns: int
    dt_ns: int
    samples: FloatArray
    sums: FloatArray

    @property
    def end_ns(self) -> int:
        """The end of the block (ns)."""
        return self.start_ns + len(self.samples) * self.dt_ns


class CarStage:
    """Joins road and law by block and steps :class:`QuarterCar` over each complete one.

    Args:
        config: The car.
        kernel: The integrator's kernel (:mod:`regen_graph.kernels`).
        timing: The run's timing when the caller knows it (else the first road block
            tells it); a car it cannot simulate is refused (ParameterError, see
            :func:`~quarter_car_node.config.check_timing`).
        out: The run's state table (blocks·N × ``STATE_CHANNELS``) when the caller keeps
            one: block k's samples are written into its rows k·N … (k+1)·N − 1 and
            handed out as that view; None: a new array per block.
    """

    def __init__(
        self,
        config: CarConfig,
        kernel: Kernel = COMPILED,
        timing: Timing | None = None,
        out: FloatArray | None = None,
    ) -> None:
        self.config = config
        self.kernel = kernel
        self.timing: Timing | None = None
        self._car: QuarterCar | None = None
        self._pending: CarConfig | None = None
        self._out = out
        self._law_accepted: ActuatorLaw | None = None  # the last law checked (_accept_law)
        self._law_linear: tuple[tuple[float, ...], float] | None = None
        # The road runs up to W blocks ahead; the law is that of the block computed next.
        self._join = Join({ROAD_TOPIC: MAX_LOOKAHEAD_BLOCKS - 1, LAW_TOPIC: 0})
        if timing is not None:
            self._set_timing(timing)

    @property
    def next_block(self) -> int:
        """The block the car computes next."""
        return self._join.next

    @property
    def grid(self) -> BlockGrid | None:
        """The block grid, once the first road block told it."""
        return self.timing.grid if self.timing is not None else None

    def reconfigure(self, config: CarConfig) -> None:
        """Take another vehicle from the next block on (the car's state is kept)."""
        self._pending = config

    def check(self, config: CarConfig) -> None:
        """Refuse a configuration the run's timing cannot simulate (once the road told it).

        Raises:
            ParameterError: see :func:`~quarter_car_node.config.check_timing`.
        """
        if self.timing is not None:
            check_timing(config, self.timing)

    def _set_timing(self, timing: Timing) -> None:
        """Take the run's timing, refusing a car it cannot simulate (``check_timing``)."""
        check_timing(self.config, timing)
        self.timing = timing
        self._join.set_grid(timing.grid)
        self._car = QuarterCar(
            self.config.vehicle, timing.dt_s, self.config.mechanical_damping_ns_per_m, self.kernel
        )

    def put_road(self, block: Block) -> list[CarBlock]:
        """Take road block k (channels ``ROAD_CHANNELS``); returns the blocks now computed.

        Raises:
            BlockRefused: unevenly spaced samples, another time step or size than the
                first block's, a stamp off the block grid, a repeat, or one too far ahead;
                a first block whose time step cannot simulate the car (or whose size the
                decimation does not divide); a law the car cannot apply at its step.
        """
        dt = block.sample_ns
        if dt <= 0 or np.any(np.diff(block.times_ns) != dt):
            raise BlockRefused(ROAD_TOPIC, block.start_ns, None, "samples not evenly spaced")
        if self.timing is None:
            try:
                self._set_timing(Timing(dt, len(block.times_ns)))
            except ValueError as exc:
                raise BlockRefused(ROAD_TOPIC, block.start_ns, None, str(exc)) from None
        elif (dt, len(block.times_ns)) != (self.timing.dt_ns, self.timing.samples):
            raise BlockRefused(
                ROAD_TOPIC,
                block.start_ns,
                None,
                f"{len(block.times_ns)} samples of {dt} ns, the run's blocks have "
                f"{self.timing.samples} of {self.timing.dt_ns} ns",
            )
        assert self.timing is not None
        k = self.timing.grid.check_block(ROAD_TOPIC, block.start_ns, block.end_ns)
        road = (block.column("elevation_m").copy(), block.column("speed_mps").copy())
        self._join.put(ROAD_TOPIC, block.start_ns, k, road)
        return self._advance()

    def put_law(self, stamp_ns: int, law: ActuatorLaw) -> list[CarBlock]:
        """Take the law of the block starting at ``stamp_ns``; returns the blocks computed."""
        inputs = self._join.offer(LAW_TOPIC, stamp_ns, law)
        return [] if inputs is None else self._advance(inputs)

    def _advance(self, inputs: tuple[Any, ...] | None = None) -> list[CarBlock]:
        """Step the block ``inputs`` complete (if given) and every complete one after it."""
        out = []
        join = self._join
        if inputs is None:
            inputs = join.take()
        while inputs is not None:
            (elevation, speed), law = inputs
            out.append(self.step(join.next - 1, elevation, speed, law))
            inputs = join.take()
        return out

    def step(self, k: int, elevation: FloatArray, speed: FloatArray, law: ActuatorLaw) -> CarBlock:
        """Compute block k from its road (elevation (m) and speed (m/s) per sample) and law.

        The per-block work of the node, once its join has the block's inputs, and of the
        reference loop.

        Raises:
            BlockRefused: new parameters the run's timing cannot simulate, or a law the
                car cannot apply at its step (:func:`~quarter_car_node.config.check_law`).
        """
        t = self.timing
        assert self._car is not None and t is not None
        if self._pending is not None:
            self._take_pending(k)
        if law is not self._law_accepted:
            self._accept_law(k, law)
        n = t.samples
        out = self._out
        samples = np.empty((n, len(STATE_CHANNELS))) if out is None else out[k * n : k * n + n]
        sums = np.empty(_CAR_SUMS)
        self._car.step_into(elevation, law, samples, CAR_CHANNELS, sums)
        samples[:, _SPEED] = speed
        # (tuple.__new__: the named tuple without its Python-level __new__, once a block)
        return _new(CarBlock, (k, k * t.block_ns, t.dt_ns, samples, sums))

    def _take_pending(self, k: int) -> None:
        """Make the pending configuration the car's, its state kept (at block k)."""
        t = self.timing
        c = self._pending
        assert self._car is not None and t is not None and c is not None
        self._pending = None
        try:  # accepted by the node without the timing: the run cannot take it
            check_timing(c, t)
        except ValueError as exc:
            raise BlockRefused("its new parameters", k * t.block_ns, k, str(exc)) from None
        car = QuarterCar(c.vehicle, t.dt_s, c.mechanical_damping_ns_per_m, self.kernel)
        car.reset(self._car.state, self._car.road_y0_m)
        self._car, self.config = car, c
        self._law_accepted = None
        self._law_linear = None

    def _accept_law(self, k: int, law: ActuatorLaw) -> None:
        """Refuse a law the car cannot apply once per physics step (at block k).

        Whether it can (:func:`~quarter_car_node.config.check_law`) depends on the law's
        linear part (gains and damping) and on whether it has a force limit at all, not
        on the limit's value: a linear part that passed with a limit passes with any, so
        a law whose limit alone changes block by block is not checked again.
        """
        t = self.timing
        assert t is not None
        linear = (law.gains, law.damping_ns_per_m)
        if linear != self._law_linear:
            reason = check_law(self.config, t.dt_s, law)
            if reason is not None:
                raise BlockRefused(LAW_TOPIC, k * t.block_ns, k, reason)
            if not math.isinf(law.force_limit_n):
                self._law_linear = linear
        self._law_accepted = law
