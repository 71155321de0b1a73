"""The car's step of the lockstep, no rclpy: road block k and law k in, state block k out.

The node (:mod:`quarter_car_node.node`) and the reference loop
(:mod:`regen_suspension.closed_loop`) both run the car through :class:`CarStage`, so
they join its inputs and step it the same way. The physics time step is the road's: the
first road block gives it (and the block size every later block must have).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from quarter_car_node.compiled import COMPILED, Kernel
from quarter_car_node.config import CarConfig, check_law, check_timing
from quarter_car_node.integrator import QuarterCar
from regen_graph.contract import LAW_TOPIC, ROAD_TOPIC, STATE_CHANNELS, Block
from regen_graph.lockstep import MAX_LOOKAHEAD_BLOCKS, BlockGrid, BlockRefused, Join, Timing
from regen_graph.wire import ActuatorLaw

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CarBlock:
    """One computed block.

    Attributes:
        k: Block index.
        start_ns: Its start t_k (ns).
        dt_ns: Physics time step (ns).
        samples: Every physics sample, shape (N, len(STATE_CHANNELS)).
    """

    k: int
    start_ns: int
    dt_ns: int
    samples: FloatArray

    @property
    def end_ns(self) -> int:
        """The end of the block (ns)."""
        return self.start_ns + len(self.samples) * self.dt_ns


class CarStage:
    """Joins road and law by block and steps :class:`QuarterCar` over each complete one.

    Args:
        config: The car.
        kernel: The integrator's kernel (:mod:`quarter_car_node.compiled`).
    """

    def __init__(self, config: CarConfig, kernel: Kernel = COMPILED) -> None:
        self.config = config
        self.kernel = kernel
        self.timing: Timing | None = None
        self._car: QuarterCar | None = None
        self._pending: CarConfig | None = None
        self._law_checked: ActuatorLaw | None = None
        # The road runs up to W blocks ahead; the law is that of the block computed next.
        self._join = Join({ROAD_TOPIC: MAX_LOOKAHEAD_BLOCKS - 1, LAW_TOPIC: 0})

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
            timing = Timing(dt, len(block.times_ns))
            try:
                check_timing(self.config, timing)
            except ValueError as exc:
                raise BlockRefused(ROAD_TOPIC, block.start_ns, None, str(exc)) from None
            self.timing = timing
            self._join.set_grid(self.timing.grid)
            self._car = QuarterCar(
                self.config.vehicle,
                self.timing.dt_s,
                self.config.mechanical_damping_ns_per_m,
                self.kernel,
            )
        elif (dt, len(block.times_ns)) != (self.timing.dt_ns, self.timing.samples):
            raise BlockRefused(
                ROAD_TOPIC,
                block.start_ns,
                None,
                f"{len(block.times_ns)} samples of {dt} ns, the run's blocks have "
                f"{self.timing.samples} of {self.timing.dt_ns} ns",
            )
        k = self.timing.grid.check_block(ROAD_TOPIC, block.start_ns, block.end_ns)
        road = (block.column("elevation_m").copy(), block.column("speed_mps").copy())
        self._join.put(ROAD_TOPIC, block.start_ns, k, road)
        return self._advance()

    def put_law(self, stamp_ns: int, law: ActuatorLaw) -> list[CarBlock]:
        """Take the law of the block starting at ``stamp_ns``; returns the blocks computed."""
        self._join.put_stamped(LAW_TOPIC, stamp_ns, law)
        return self._advance()

    def _advance(self) -> list[CarBlock]:
        out = []
        for k, inputs in self._join.ready():
            assert self._car is not None and self.timing is not None
            if self._pending is not None:
                c = self._pending
                self._pending = None
                try:  # accepted by the node without the timing: the run cannot take it
                    check_timing(c, self.timing)
                except ValueError as exc:
                    start = self.timing.grid.start_ns(k)
                    raise BlockRefused("its new parameters", start, k, str(exc)) from None
                car = QuarterCar(
                    c.vehicle, self.timing.dt_s, c.mechanical_damping_ns_per_m, self.kernel
                )
                car.reset(self._car.state, self._car.road_y0_m)
                self._car, self.config = car, c
                self._law_checked = None
            elevation, speed = inputs[ROAD_TOPIC]
            law: ActuatorLaw = inputs[LAW_TOPIC]
            if law != self._law_checked:
                reason = check_law(self.config, self.timing.dt_s, law)
                if reason is not None:
                    raise BlockRefused(LAW_TOPIC, self.timing.grid.start_ns(k), k, reason)
                self._law_checked = law
            result = self._car.step_block(elevation, law)
            samples = np.column_stack((result.as_array(STATE_CHANNELS[:-1]), speed))
            out.append(CarBlock(k, self.timing.grid.start_ns(k), self.timing.dt_ns, samples))
        return out
