"""The converter's step of the lockstep, no rclpy: command k+1 and state k in, law k+1 out.

The node (:mod:`boost_converter_node.node`) and the reference loop
(:mod:`regen_suspension.closed_loop`) both run the power chain through
:class:`ConverterStage`. Its join is keyed by the law's block j: law j needs command j and
state j−1 (none before block 0, so law 0 needs command 0 only). State j−1 first runs the
averaged chain over that block (the battery's update), then the law for block j follows
from command j.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from boost_converter_node.chain import BlockEnergy, PowerChain
from boost_converter_node.params import PowerChainParams
from regen_graph import cdr
from regen_graph.contract import COMMAND_TOPIC, STATE_CHANNELS, STATE_TOPIC, Block
from regen_graph.kernels import COMPILED, Kernel
from regen_graph.lockstep import BlockGrid, Join, Timing
from regen_graph.wire import ActuatorLaw, Command

FloatArray = npt.NDArray[np.float64]

_DAMPER_VELOCITY = STATE_CHANNELS.index("damper_velocity_mps")
_ACTUATOR_FORCE = STATE_CHANNELS.index("actuator_force_n")

_new = tuple.__new__

_TECHNOLOGY = {"nimh": cdr.TECHNOLOGY_NIMH, "li_ion": cdr.TECHNOLOGY_LION}


class ConverterStep(NamedTuple):
    """The law for block j, and what block j−1 did to the battery.

    A named tuple: cheap to make, once a block.

    Attributes:
        j: The block the law is for.
        stamp_ns: Its start t_j (ns).
        law: The force law for block j.
        energy: Block j−1's flows (None for j = 0).
        energy_stamp_ns: The start of block j−1 (ns; the converter record's stamp).
        battery: The battery at t_j.
    """

    j: int
    stamp_ns: int
    law: ActuatorLaw
    energy: BlockEnergy | None
    energy_stamp_ns: int
    battery: cdr.BatteryReading


class ConverterStage:
    """Joins the controller's commands and the car's state by block; steps the power chain.

    Args:
        params: The chain.
        kernel: The chain's kernel (:mod:`regen_graph.kernels`).
        timing: The run's timing when the caller knows it (else the first state block
            tells the grid, and each block its sample spacing).
    """

    def __init__(
        self, params: PowerChainParams, kernel: Kernel = COMPILED, timing: Timing | None = None
    ) -> None:
        self.kernel = kernel
        self.chain = PowerChain(params, kernel)
        self._pending: PowerChainParams | None = None
        # Law j from command j and state j-1: state k is joined as k+1 (none for law 0).
        self._join = Join(
            {COMMAND_TOPIC: 0, STATE_TOPIC: 0},
            given={STATE_TOPIC: {0: None}},
            offsets={STATE_TOPIC: 1},
            grid=timing.grid if timing is not None else None,
        )

    @property
    def params(self) -> PowerChainParams:
        """The chain in use."""
        return self._pending or self.chain.params

    @property
    def grid(self) -> BlockGrid | None:
        """The block grid, once the first state block told it."""
        return self._join.grid

    def reconfigure(self, params: PowerChainParams) -> None:
        """Take another chain after the next block (the battery's charge is kept)."""
        self._pending = params

    def battery(self) -> cdr.BatteryReading:
        """The battery now, as ``/battery/state`` reports it."""
        battery = self.chain.battery
        voltage, current, charge, capacity, soc = battery.reading()
        if current > 0.0:
            status = cdr.STATUS_CHARGING
        elif current < 0.0:
            status = cdr.STATUS_DISCHARGING
        else:
            status = cdr.STATUS_NOT_CHARGING
        technology = _TECHNOLOGY.get(battery.params.chemistry, cdr.TECHNOLOGY_UNKNOWN)
        # (tuple.__new__: the named tuple without its Python-level __new__, once a block)
        return _new(
            cdr.BatteryReading, (voltage, current, charge, capacity, soc, status, technology)
        )

    def put_command(self, stamp_ns: int, command: Command) -> list[ConverterStep]:
        """Take the command for the block starting at ``stamp_ns``; returns the steps made."""
        inputs = self._join.offer(COMMAND_TOPIC, stamp_ns, command)
        return [] if inputs is None else self._advance(inputs)

    def put_state(self, block: Block) -> list[ConverterStep]:
        """Take state block k (channels ``STATE_CHANNELS``); returns the steps made."""
        if self._join.grid is None:
            self._join.set_grid(BlockGrid(block.end_ns - block.start_ns))
        assert self._join.grid is not None
        k = self._join.grid.check_block(STATE_TOPIC, block.start_ns, block.end_ns)
        self._join.put(STATE_TOPIC, block.start_ns, k, (block.data, block.sample_ns))
        return self._advance()

    def _advance(self, inputs: tuple[Any, ...] | None = None) -> list[ConverterStep]:
        """Step the block ``inputs`` complete (if given) and every complete one after it."""
        out = []
        join = self._join
        if inputs is None:
            inputs = join.take()
        while inputs is not None:
            command, state = inputs
            out.append(self.step(join.next - 1, command, state))
            inputs = join.take()
        return out

    def step(
        self, j: int, command: Command, state: tuple[FloatArray, int] | None
    ) -> ConverterStep:
        """Law j from command j, after block j − 1's state ran the chain.

        ``state`` is block j − 1's samples (N × ``STATE_CHANNELS``) and their spacing (ns),
        None for j = 0. The per-block work of the node, once its join has the block's
        inputs, and of the reference loop.
        """
        chain = self.chain
        if state is None:
            return ConverterStep(j, 0, chain.law_for(command), None, 0, self.battery())
        samples, sample_ns = state
        energy = chain.process_block(
            samples[:, _DAMPER_VELOCITY], samples[:, _ACTUATOR_FORCE], sample_ns * 1e-9
        )
        grid = self._join.grid
        assert grid is not None
        stamp = j * grid.block_ns
        if self._pending is not None:
            chain.reconfigure(self._pending)
            self._pending = None
        law = chain.law_for(command)
        return _new(ConverterStep, (j, stamp, law, energy, stamp - grid.block_ns, self.battery()))
