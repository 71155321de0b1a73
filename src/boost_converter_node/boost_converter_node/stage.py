"""The converter's step of the lockstep, no rclpy: command k+1 and state k in, law k+1 out.

The node (:mod:`boost_converter_node.node`) and the reference loop
(:mod:`regen_suspension.closed_loop`) both run the power chain through
:class:`ConverterStage`. Its join is keyed by the law's block j: law j needs command j and
state j−1 (none before block 0, so law 0 needs command 0 only). State j−1 first runs the
averaged chain over that block (the battery's update), then the law for block j follows
from command j.
"""

from __future__ import annotations

from dataclasses import dataclass

from boost_converter_node.chain import BlockEnergy, PowerChain
from boost_converter_node.params import PowerChainParams
from quarter_car_node.compiled import COMPILED, Kernel
from regen_graph import cdr
from regen_graph.contract import COMMAND_TOPIC, STATE_TOPIC, Block
from regen_graph.lockstep import BlockGrid, Join
from regen_graph.wire import ActuatorLaw, Command

_TECHNOLOGY = {"nimh": cdr.TECHNOLOGY_NIMH, "li_ion": cdr.TECHNOLOGY_LION}


@dataclass(frozen=True)
class ConverterStep:
    """The law for block j, and what block j−1 did to the battery.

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
        kernel: The chain's kernel (:mod:`quarter_car_node.compiled`).
    """

    def __init__(self, params: PowerChainParams, kernel: Kernel = COMPILED) -> None:
        self.kernel = kernel
        self.chain = PowerChain(params, kernel)
        self._pending: PowerChainParams | None = None
        # Law j from command j and state j-1: state k is joined as k+1 (none for law 0).
        self._join = Join(
            {COMMAND_TOPIC: 0, STATE_TOPIC: 0},
            given={STATE_TOPIC: {0: None}},
            offsets={STATE_TOPIC: 1},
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
        c = self.chain
        current = c.battery_current_a
        return cdr.BatteryReading(
            voltage_v=c.battery_voltage_v,
            current_a=current,
            charge_ah=c.battery_charge_ah,
            capacity_ah=c.battery_capacity_ah,
            percentage=c.battery_percentage,
            status=(
                cdr.STATUS_CHARGING
                if current > 0.0
                else cdr.STATUS_DISCHARGING
                if current < 0.0
                else cdr.STATUS_NOT_CHARGING
            ),
            technology=_TECHNOLOGY.get(c.params.battery.chemistry, cdr.TECHNOLOGY_UNKNOWN),
        )

    def put_command(self, stamp_ns: int, command: Command) -> list[ConverterStep]:
        """Take the command for the block starting at ``stamp_ns``; returns the steps made."""
        self._join.put_stamped(COMMAND_TOPIC, stamp_ns, command)
        return self._advance()

    def put_state(self, block: Block) -> list[ConverterStep]:
        """Take state block k (channels ``STATE_CHANNELS``); returns the steps made."""
        if self._join.grid is None:
            self._join.set_grid(BlockGrid(block.end_ns - block.start_ns))
        assert self._join.grid is not None
        k = self._join.grid.check_block(STATE_TOPIC, block.start_ns, block.end_ns)
        self._join.put(STATE_TOPIC, block.start_ns, k, block)
        return self._advance()

    def _advance(self) -> list[ConverterStep]:
        out = []
        for j, inputs in self._join.ready():
            state: Block | None = inputs[STATE_TOPIC]
            energy = None
            energy_stamp = 0
            if state is not None:
                energy = self.chain.process_block(
                    state.column("damper_velocity_mps"),
                    state.column("actuator_force_n"),
                    state.sample_ns * 1e-9,
                )
                energy_stamp = state.start_ns
                if self._pending is not None:
                    self.chain.reconfigure(self._pending)
                    self._pending = None
            stamp = state.end_ns if state is not None else 0
            law = self.chain.law_for(inputs[COMMAND_TOPIC])
            out.append(ConverterStep(j, stamp, law, energy, energy_stamp, self.battery()))
        return out
