"""The controller's step of the lockstep, no rclpy: state k and the SOC at t_k in, command k+1 out.

The node (:mod:`harvest_controller.node`) and the reference loop
(:mod:`regen_suspension.closed_loop`) both run the controller through
:class:`ControllerStage`. The controller is designed for the car's vehicle and the
converter's chain (:meth:`ControllerStage.set_car`, :meth:`ControllerStage.set_chain`);
the command for block 0 goes out once both are known (:meth:`ControllerStage.start`).

The node puts what arrives on the wire into the join (:meth:`ControllerStage.put_state`
checks a state block's size and grid), which hands each complete block to
:meth:`ControllerStage.step`; the reference loop, whose blocks come in order on its own
grid, calls :meth:`ControllerStage.step` itself.

A car, a chain or a configuration the controller cannot be designed for is refused before
the stage takes it (:meth:`ControllerStage.check_design`), with the reason: the stage keeps
its last good design.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from boost_converter_node.params import PowerChainParams
from harvest_controller.config import check_plant, for_plant
from harvest_controller.controller import ControllerParams, HarvestController
from harvest_controller.roughness import RoughnessEstimate
from quarter_car_node.config import CarConfig
from regen_graph.contract import BATTERY_TOPIC, STATE_CHANNELS, STATE_TOPIC, Block
from regen_graph.kernels import COMPILED, Kernel
from regen_graph.lockstep import BlockGrid, BlockRefused, Join, Timing
from regen_graph.wire import Command

FloatArray = npt.NDArray[np.float64]

_BODY = STATE_CHANNELS.index("body_acceleration_mps2")
_WHEEL = STATE_CHANNELS.index("wheel_acceleration_mps2")
_SPEED = STATE_CHANNELS.index("speed_mps")

_new = tuple.__new__


class DesignError(ValueError):
    """The controller cannot be designed for a car, a chain and a configuration."""


class Decision(NamedTuple):
    """A command and what it was decided on (a named tuple: cheap to make, once a block).

    Attributes:
        k: The state block decided on (−1: the command for block 0, before any).
        stamp_ns: Where the command applies from: the end of block k (ns).
        command: The command for the next block.
        estimate: The roughness estimate after block k (None before any block).
    """

    k: int
    stamp_ns: int
    command: Command
    estimate: RoughnessEstimate | None


class ControllerStage:
    """Joins the car's state and the battery's SOC by block and runs the controller on each.

    Args:
        params: The controller's own configuration (:func:`harvest_controller.config.from_params`).
        car: The car it controls (or later, :meth:`set_car`).
        chain: The converter's chain (or later, :meth:`set_chain`).
        kernel: The roughness estimator's kernel (:mod:`regen_graph.kernels`).
        timing: The run's timing when the caller knows it (else the first state block
            tells it).
    """

    def __init__(
        self,
        params: ControllerParams,
        car: CarConfig | None = None,
        chain: PowerChainParams | None = None,
        kernel: Kernel = COMPILED,
        timing: Timing | None = None,
    ) -> None:
        self.params = params
        self.kernel = kernel
        self.car = car
        self.chain = chain
        self.controller: HarvestController | None = None
        self._dt_s = params.dt_s
        self._rebuild = False
        self._shape: tuple[int, int] | None = None  # samples per block, sample spacing (ns)
        self._sample_s = 0.0
        self._join = Join({STATE_TOPIC: 0, BATTERY_TOPIC: 0})
        self._plant_checked = False  # the car and the chain together (check_plant)
        if timing is not None:
            self._set_shape((timing.samples, timing.dt_ns))

    @property
    def next_block(self) -> int:
        """The state block the controller decides on next."""
        return self._join.next

    @property
    def grid(self) -> BlockGrid | None:
        """The block grid, once the first state block told it."""
        return self._join.grid

    def set_car(self, car: CarConfig) -> None:
        """Design for this car (from the next block on, the estimator restarting).

        Raises:
            ValueError: the controller cannot be designed for it (the stage keeps its car).
        """
        self.check_design(car=car)
        self.car = car
        self._rebuild = True
        self._plant_checked = False

    def set_chain(self, chain: PowerChainParams) -> None:
        """Respect this chain (from the next block on).

        Raises:
            ValueError: the controller cannot be designed for it (the stage keeps its chain).
        """
        self.check_design(chain=chain)
        self.chain = chain
        self._rebuild = True
        self._plant_checked = False

    def check(self, params: ControllerParams) -> None:
        """Refuse a configuration the controller cannot be designed with (a run-time change).

        Raises:
            ValueError: see :meth:`check_design`.
        """
        self.check_design(params=params)

    def check_design(
        self,
        params: ControllerParams | None = None,
        car: CarConfig | None = None,
        chain: PowerChainParams | None = None,
    ) -> None:
        """Design a controller for these (default: what the stage has) and drop it.

        Nothing to check until both the car and the chain are known.

        Raises:
            ValueError: the car and the chain cannot be simulated together, or the design
                fails (:class:`DesignError`, with the reason); the stage is unchanged.
        """
        params = params if params is not None else self.params
        car = car if car is not None else self.car
        chain = chain if chain is not None else self.chain
        if car is None or chain is None:
            return
        check_plant(car, chain, params.roughness)
        speed = self.controller.params.speed_mps if self.controller is not None else None
        self._design(params, car, chain, self._dt_s, speed or params.speed_mps)

    def reconfigure(self, params: ControllerParams) -> None:
        """Take another configuration: a new preference at once, anything else between blocks."""
        only_preference = dataclasses.replace(params, preference=self.params.preference)
        if self.controller is not None and only_preference == self.params:
            self.controller.set_preference(params.preference)
        else:
            self._rebuild = True
        self.params = params

    def start(self) -> Decision | None:
        """The command for block 0, once the car and the chain are known (else None)."""
        if self.controller is not None or self.car is None or self.chain is None:
            return None
        self.controller = self._build(self._dt_s, self.params.speed_mps)
        self._rebuild = False
        return Decision(-1, 0, self.controller.initial_command(), None)

    def _set_shape(self, shape: tuple[int, int]) -> None:
        self._shape = shape
        self._sample_s = shape[1] * 1e-9  # the state samples' spacing (s)
        self._join.set_grid(BlockGrid(shape[0] * shape[1]))

    def put_state(self, block: Block) -> list[Decision]:
        """Take state block k (channels ``STATE_CHANNELS``); returns the decisions now made.

        Raises:
            BlockRefused: a block of another size than the first, off the grid, a repeat,
                or ahead of the block the controller waits for; a car and a chain that
                cannot be simulated together (:func:`~harvest_controller.config.check_plant`).
        """
        if not self._plant_checked and self.car is not None and self.chain is not None:
            try:
                check_plant(self.car, self.chain, self.params.roughness)
            except ValueError as exc:
                raise BlockRefused(STATE_TOPIC, block.start_ns, None, str(exc)) from None
            self._plant_checked = True
        shape = (len(block.times_ns), block.sample_ns)
        if self._shape is None:
            self._set_shape(shape)
        elif shape != self._shape:
            raise BlockRefused(
                STATE_TOPIC,
                block.start_ns,
                None,
                f"{shape[0]} samples of {shape[1]} ns, the run's state blocks have "
                f"{self._shape[0]} of {self._shape[1]} ns",
            )
        assert self._join.grid is not None
        k = self._join.grid.check_block(STATE_TOPIC, block.start_ns, block.end_ns)
        self._join.put(STATE_TOPIC, block.start_ns, k, block.data)
        return self._advance()

    def put_soc(self, stamp_ns: int, soc: float) -> list[Decision]:
        """Take the state of charge the battery reported at ``stamp_ns``."""
        if self.controller is None:  # nothing can be decided before the command for block 0
            self._join.put_stamped(BATTERY_TOPIC, stamp_ns, soc)
            return []
        inputs = self._join.offer(BATTERY_TOPIC, stamp_ns, soc)
        return [] if inputs is None else self._advance(inputs)

    def _build(self, dt_s: float, speed_mps: float) -> HarvestController:
        assert self.car is not None and self.chain is not None
        return self._design(self.params, self.car, self.chain, dt_s, speed_mps)

    def _design(
        self,
        params: ControllerParams,
        car: CarConfig,
        chain: PowerChainParams,
        dt_s: float,
        speed_mps: float,
    ) -> HarvestController:
        """The controller for these; every failure of its design is a :class:`DesignError`."""
        plant = dataclasses.replace(for_plant(params, car, chain), dt_s=dt_s, speed_mps=speed_mps)
        try:
            return HarvestController(plant, self.kernel)
        except (ArithmeticError, np.linalg.LinAlgError) as exc:  # a design that diverged
            raise DesignError(
                f"the controller cannot be designed for this car and chain: "
                f"{type(exc).__name__}: {exc}"
            ) from None

    def _advance(self, inputs: tuple[Any, ...] | None = None) -> list[Decision]:
        """Decide on the block ``inputs`` complete (if given) and every complete one after."""
        out: list[Decision] = []
        if self.controller is None:
            return out  # nothing can be decided before the command for block 0
        join = self._join
        if inputs is None:
            inputs = join.take()
        while inputs is not None:
            samples, soc = inputs
            out.append(self.step(join.next - 1, samples, soc))
            inputs = join.take()
        return out

    def step(self, k: int, samples: FloatArray, soc: float) -> Decision:
        """Decide on state block k (N × ``STATE_CHANNELS``) and the SOC reported at t_k.

        The per-block work of the node, once its join has the block's inputs, and of the
        reference loop. The SOC is taken within [0, 1].
        """
        assert self.controller is not None and self._shape is not None
        dt_s = self._sample_s
        speed = samples[:, _SPEED]
        if self._rebuild or abs(dt_s - self._dt_s) > 1e-12:
            self.controller = self._build(dt_s, float(speed[0]))
            self._dt_s = dt_s
            self._rebuild = False
        n, sample_ns = self._shape
        end_ns = (k + 1) * n * sample_ns
        controller = self.controller
        command = controller.decide_block(
            end_ns * 1e-9, samples[:, _BODY], samples[:, _WHEEL], speed, min(max(soc, 0.0), 1.0)
        )
        # (tuple.__new__: the named tuple without its Python-level __new__, once a block)
        return _new(Decision, (k, end_ns, command, controller.roughness))
