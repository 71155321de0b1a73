"""Energy accounting of the chain over a damper-velocity time series (e.g. a quarter-car run).

:func:`account_energy` feeds the samples to a :class:`~boost_converter_node.chain.PowerChain`
block by block, as the node does, and sums where the mechanical energy went: coil,
rectifier, switch, converter, battery internal loss and energy stored. The stored energy
is also recomputed from the battery's charge change (coulomb counting × OCV), an
independent route to the same number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from boost_converter_node.chain import EnergyTotals, PowerChain
from boost_converter_node.errors import PowerChainError, require_positive
from boost_converter_node.params import PowerChainParams
from regen_graph.contract import Mode
from regen_graph.wire import ActuatorLaw, Command

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class EnergyAccount:
    """Where the mechanical energy of a run went.

    Attributes:
        totals: Energy totals over the run (J).
        law: The actuator law used.
        blocks: Blocks processed.
        charge_change_ah: Change of the battery's charge (A·h).
        stored_from_charge_j: ΔQ·OCV, the stored energy from coulomb counting (J).
        synchronous_fraction: Share of samples driven synchronously by the H-bridge.
        infeasible_fraction: Share of samples beyond what the hardware can do.
        mean_duty: Mean duty cycle.
    """

    totals: EnergyTotals
    law: ActuatorLaw
    blocks: int
    charge_change_ah: float
    stored_from_charge_j: float
    synchronous_fraction: float
    infeasible_fraction: float
    mean_duty: float

    @property
    def balance_relative_error(self) -> float:
        """|mechanical − Σ parts| / |mechanical| (0 for no mechanical energy)."""
        m = self.totals.mechanical_j
        return abs(self.totals.balance_error_j) / abs(m) if m != 0.0 else 0.0

    @property
    def efficiency(self) -> float:
        """Stored / mechanical energy (NaN without mechanical energy)."""
        m = self.totals.mechanical_j
        return self.totals.stored_j / m if m != 0.0 else math.nan

    def as_rows(self) -> list[tuple[str, float]]:
        """(name, J) rows of the balance, for a table."""
        t = self.totals
        return [
            ("mechanical power in", t.mechanical_j),
            ("coil loss", t.coil_j),
            ("rectifier loss", t.rectifier_j),
            ("switch loss", t.switch_j),
            ("converter loss", t.converter_j),
            ("battery internal loss", t.battery_internal_j),
            ("energy stored", t.stored_j),
            ("unmet (battery at its power limit)", t.unmet_j),
            ("balance error", t.balance_error_j),
        ]


def account_energy(
    damper_velocity_mps: npt.ArrayLike,
    dt_s: float,
    params: PowerChainParams | None = None,
    command: Command | None = None,
    actuator_force_n: npt.ArrayLike | None = None,
    block_samples: int = 20,
) -> EnergyAccount:
    """Run the chain over a damper-velocity series and account for every joule.

    Args:
        damper_velocity_mps: v_d = ẏ2 − ẏ1 at each physics sample (m/s).
        dt_s: Sample period (s).
        params: The chain (default parameters if None).
        command: The controller's command (default: regenerative, c1 = 1388 N·s/m).
        actuator_force_n: The force the car applied per sample (N); default: the law of
            the command applied to the velocity (only for laws without state feedback).
        block_samples: Samples per block (the node's exchange period).

    Returns:
        The account.
    """
    v = np.asarray(damper_velocity_mps, dtype=np.float64).reshape(-1)
    dt = require_positive("dt_s", dt_s)
    if block_samples < 1:
        raise PowerChainError(f"block_samples must be >= 1, got {block_samples!r}")
    chain = PowerChain(params)
    cmd = command if command is not None else Command(Mode.REGENERATIVE, 1388.0)
    law = chain.law_for(cmd)
    if actuator_force_n is None:
        if any(g != 0.0 for g in law.gains):
            raise PowerChainError(
                "a law with state feedback needs the car's states: pass actuator_force_n"
            )
        state = np.zeros((v.size, 4))
        state[:, 3] = v
        force = law.force(state)
    else:
        force = np.asarray(actuator_force_n, dtype=np.float64).reshape(-1)
        if force.shape != v.shape:
            raise PowerChainError(
                f"actuator_force_n has {force.size} samples for {v.size} velocities"
            )
    q0 = chain.battery_charge_ah
    blocks = 0
    sync = infeasible = 0
    duty_sum = 0.0
    for start in range(0, v.size, block_samples):
        sl = slice(start, start + block_samples)
        block = chain.process_block(v[sl], force[sl], dt)
        blocks += 1
        sync += block.synchronous_samples
        infeasible += block.infeasible_samples
        duty_sum += block.duty_cycle * block.samples
    dq = chain.battery_charge_ah - q0
    n = max(v.size, 1)
    return EnergyAccount(
        totals=chain.totals,
        law=law,
        blocks=blocks,
        charge_change_ah=dq,
        stored_from_charge_j=dq * 3600.0 * chain.params.battery.open_circuit_voltage_v,
        synchronous_fraction=sync / n,
        infeasible_fraction=infeasible / n,
        mean_duty=duty_sum / n,
    )
