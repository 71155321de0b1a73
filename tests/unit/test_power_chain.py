"""The node-facing PowerChain: laws by mode, the dead zone, blocks, balance, battery, cost."""

from __future__ import annotations

import dataclasses
import math
import timeit

import numpy as np
import pytest

from boost_converter_node.chain import BlockEnergy, Command, PowerChain
from boost_converter_node.emulation import (
    emulation_range,
    max_emulated_damping_ns_per_m,
)
from boost_converter_node.params import PowerChainParams
from regen_graph.contract import COMMAND_CHANNELS, CONVERTER_CHANNELS, Mode
from regen_graph.wire import ActuatorLaw, CommandError

P = PowerChainParams()
K = P.machine.machine_constant_n_per_a
R_LOOP = P.machine.coil_resistance_ohm + 2 * P.rectifier.diode.on_resistance_ohm


def forces(
    law: ActuatorLaw, velocity: np.ndarray, body_velocity: np.ndarray | None = None
) -> np.ndarray:
    state = np.zeros((velocity.size, 4))
    if body_velocity is not None:
        state[:, 2] = body_velocity
    state[:, 3] = velocity + state[:, 2]
    return law.force(state)


def test_command_mirrors_the_contract() -> None:
    c = Command(Mode.ACTIVE, 1000.0, 1.0, 2.0, -3.0, 4.0, 1500.0)
    values = c.as_values()
    assert len(values) == len(COMMAND_CHANNELS)
    assert dict(zip(COMMAND_CHANNELS, values, strict=True)) == {
        "mode": 2.0,
        "target_damping_ns_per_m": 1000.0,
        "gain_body_position_n_per_m": 1.0,
        "gain_wheel_position_n_per_m": 2.0,
        "gain_body_velocity_ns_per_m": -3.0,
        "gain_wheel_velocity_ns_per_m": 4.0,
        "force_limit_n": 1500.0,
    }
    assert Command.from_values(values) == c
    # The command is a wire type of the graph layer: its errors are the wire's.
    with pytest.raises(CommandError, match="mode code"):
        Command.from_values([7.0, 0, 0, 0, 0, 0, 1.0])
    with pytest.raises(CommandError, match="7 values"):
        Command.from_values([1.0, 0.0])
    with pytest.raises(CommandError, match="target_damping_ns_per_m"):
        Command(Mode.REGENERATIVE, -5.0)
    with pytest.raises(CommandError, match="force_limit_n"):
        Command(Mode.ACTIVE, force_limit_n=0.0)


def test_laws_by_mode() -> None:
    chain = PowerChain(P)
    assert chain.law_for(Command(Mode.PASSIVE, 1388.0)) == ActuatorLaw.open_circuit()
    law = chain.law_for(Command(Mode.REGENERATIVE, 1388.0, force_limit_n=1800.0))
    assert law.damping_ns_per_m == pytest.approx(1388.0)
    assert law.dead_band_mps == pytest.approx(2 * 0.7 / K)
    assert law.force_limit_n == pytest.approx(1800.0)
    assert law.gains == (0.0, 0.0, 0.0, 0.0)
    # above what D <= D_max allows down to the dead band: clamped to c_max
    c_max = max_emulated_damping_ns_per_m(P)
    assert 1388.0 < c_max < K * K / R_LOOP
    law = chain.law_for(Command(Mode.REGENERATIVE, 5000.0))
    assert law.damping_ns_per_m == pytest.approx(c_max)
    assert law.force_limit_n == pytest.approx(K * P.machine.current_limit_a)
    # without the converter: the bridge on the battery, with its dead zone
    direct = PowerChain(P.replace(converter_enabled=False))
    law = direct.law_for(Command(Mode.REGENERATIVE, 1388.0))
    assert law.damping_ns_per_m == pytest.approx(K * K / (R_LOOP + 0.2))
    assert law.dead_band_mps == pytest.approx((12.0 + 1.4) / K)
    # active: the command's gains, limited by the battery
    law = chain.law_for(Command(Mode.ACTIVE, 0.0, 0.0, 0.0, -2500.0, 0.0, 5000.0))
    assert law.gains == (0.0, 0.0, -2500.0, 0.0)
    assert law.damping_ns_per_m == 0.0
    assert law.force_limit_n == pytest.approx(chain.battery_force_limit_n())
    assert law.force_limit_n < K * P.machine.current_limit_a


def test_converter_channels_are_reported_in_contract_order() -> None:
    chain = PowerChain(P)
    law = chain.law_for(Command(Mode.REGENERATIVE, 1388.0))
    v = np.linspace(-0.4, 0.4, 20)
    block = chain.process_block(v, forces(law, v), 1e-3)
    values = block.as_values()
    assert len(values) == len(CONVERTER_CHANNELS)
    named = dict(zip(CONVERTER_CHANNELS, values, strict=True))
    assert named["mode"] == float(Mode.REGENERATIVE)
    assert named["emulated_damping_ns_per_m"] == pytest.approx(1388.0)
    assert named["harvested_power_w"] == pytest.approx(block.harvested_power_w)
    assert all(math.isfinite(x) for x in values)
    assert set(CONVERTER_CHANNELS) - {"mode"} <= set(BlockEnergy.__dataclass_fields__)


def test_dead_zone_without_and_with_the_converter() -> None:
    v = np.full(20, 0.25)  # EMF 10 V: below 12 V + 2·0.7 V
    direct = PowerChain(P.replace(converter_enabled=False))
    law = direct.law_for(Command(Mode.REGENERATIVE, 1388.0))
    block = direct.process_block(v, forces(law, v), 1e-3)
    assert block.machine_current_a == 0.0
    assert block.mechanical_power_w == 0.0
    assert block.harvested_power_w == 0.0
    assert block.rectified_voltage_v == pytest.approx(12.0)
    boosted = PowerChain(P)
    law = boosted.law_for(Command(Mode.REGENERATIVE, 1388.0))
    f = forces(law, v)
    assert f[0] == pytest.approx(1388.0 * (0.25 - 0.035))
    block = boosted.process_block(v, f, 1e-3)
    assert block.machine_current_a == pytest.approx(f[0] / K)
    assert block.harvested_power_w > 0.3 * block.mechanical_power_w > 0.0
    assert 0.0 < block.duty_cycle < P.boost.max_duty
    assert block.synchronous_samples == 0 and block.infeasible_samples == 0
    # below the diode drops nothing flows even with the converter
    v = np.full(20, 0.03)
    block = boosted.process_block(v, forces(law, v), 1e-3)
    assert block.harvested_power_w == 0.0
    assert block.duty_cycle == pytest.approx(emulation_range(P, 1388.0).low_velocity_duty)


def test_balance_closes_and_the_battery_counts_the_charge() -> None:
    rng = np.random.default_rng(3)
    for params, cmd in (
        (P, Command(Mode.REGENERATIVE, 1388.0)),
        (P.replace(converter_enabled=False), Command(Mode.REGENERATIVE, 1388.0)),
        (P, Command(Mode.ACTIVE, 0.0, 0.0, 0.0, -1500.0, 0.0)),
        (P.replace(converter_enabled=False), Command(Mode.ACTIVE, 0.0, 0.0, 0.0, -1500.0, 0.0)),
    ):
        chain = PowerChain(params)
        law = chain.law_for(cmd)
        q0 = chain.battery_charge_ah
        currents = []
        for _ in range(50):
            v = rng.normal(0.0, 0.35, 20)
            body = rng.normal(0.0, 0.15, 20)
            block = chain.process_block(v, forces(law, v, body), 1e-3)
            currents.append(block.battery_current_a)
        t = chain.totals
        assert abs(t.balance_error_j) <= 1e-9 * max(abs(t.losses_j), 1.0)
        if cmd.mode == Mode.REGENERATIVE:
            assert t.unmet_j == 0.0
        else:  # a 180 W battery cannot always give what skyhook asks: accounted, not lost
            assert t.unmet_j <= 0.0
        dq = chain.battery_charge_ah - q0
        assert dq == pytest.approx(np.sum(currents) * 20 * 1e-3 / 3600.0, rel=1e-9)
        assert t.stored_j == pytest.approx(dq * 3600.0 * 12.0, rel=1e-9)
        assert chain.battery_voltage_v == pytest.approx(12.0 + 0.2 * chain.battery_current_a)
        assert 0.0 < chain.battery_percentage < 1.0
        assert chain.battery_capacity_ah == params.battery.capacity_ah
        if cmd.mode == Mode.ACTIVE:
            assert block.synchronous_samples == 20
        else:
            assert t.stored_j > 0.0


def test_active_mode_draws_from_the_battery_when_driving() -> None:
    chain = PowerChain(P)
    law = chain.law_for(Command(Mode.ACTIVE, 0.0, 0.0, 0.0, -1500.0, 0.0))
    # body moving up while the damper compresses: skyhook pulls the body down and pushes
    # the wheel up, against the relative motion (F·v_d < 0)
    v = np.full(20, 0.1)
    body = np.full(20, 0.2)
    f = forces(law, v, body)
    assert np.all(f * v < 0.0)
    block = chain.process_block(v, f, 1e-3)
    assert block.mechanical_power_w < 0.0
    assert block.harvested_power_w < block.mechanical_power_w < 0.0
    assert block.battery_current_a < 0.0
    losses = (
        block.coil_loss_w
        + block.rectifier_loss_w
        + block.switch_loss_w
        + block.converter_loss_w
        + block.battery_internal_loss_w
    )
    assert -block.harvested_power_w == pytest.approx(-block.mechanical_power_w + losses)


def test_beyond_the_emulation_range_the_bridge_runs_synchronously() -> None:
    rng_ = emulation_range(P, 1388.0)
    assert 0.5 < rng_.max_velocity_mps < 1.5
    chain = PowerChain(P)
    law = chain.law_for(Command(Mode.REGENERATIVE, 1388.0))
    v = np.full(20, rng_.max_velocity_mps + 0.2)
    block = chain.process_block(v, forces(law, v), 1e-3)
    assert block.synchronous_samples == 20
    assert block.harvested_power_w > 0.0
    assert abs(block.totals.balance_error_j) < 1e-9 * block.totals.mechanical_j


def test_reconfigure_keeps_the_state_of_charge() -> None:
    chain = PowerChain(P)
    law = chain.law_for(Command(Mode.REGENERATIVE, 1388.0))
    v = np.full(20, 0.4)
    chain.process_block(v, forces(law, v), 1e-3)
    soc = chain.battery_percentage
    chain.reconfigure(P.replace(converter_enabled=False))
    assert chain.battery_percentage == pytest.approx(soc)
    assert not chain.params.converter_enabled
    law = chain.law_for(Command(Mode.REGENERATIVE, 1388.0))
    assert law.dead_band_mps == pytest.approx((12.0 + 1.4) / K)


def test_a_block_costs_a_fraction_of_stepping_its_samples_one_by_one() -> None:
    """The node steps the chain a block at a time; the baseline (same process) is the naive
    loop over the block's samples. Both give the same energies; the block must be far cheaper."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for cmd in (Command(Mode.REGENERATIVE, 1388.0), Command(Mode.ACTIVE, 0, 0, 0, -1500.0, 0)):
        chain = PowerChain(P)
        law = chain.law_for(cmd)
        v = rng.normal(0.0, 0.3, 20)
        f = forces(law, v, rng.normal(0.0, 0.1, 20))
        whole, by_sample = PowerChain(P), PowerChain(P)
        whole.law_for(cmd)
        by_sample.law_for(cmd)
        whole.process_block(v, f, 1e-3)
        for i in range(v.size):
            by_sample.process_block(v[i : i + 1], f[i : i + 1], 1e-3)
        for name, a in dataclasses.asdict(whole.totals).items():
            assert a == pytest.approx(getattr(by_sample.totals, name), rel=1e-12, abs=1e-15), name

        def block(chain: PowerChain = chain, v: np.ndarray = v, f: np.ndarray = f) -> None:
            chain.process_block(v, f, 1e-3)

        def samples(chain: PowerChain = chain, v: np.ndarray = v, f: np.ndarray = f) -> None:
            for i in range(v.size):
                chain.process_block(v[i : i + 1], f[i : i + 1], 1e-3)

        ratio = min(timeit.repeat(block, number=50, repeat=5)) / min(
            timeit.repeat(samples, number=50, repeat=5)
        )
        print(f"{cmd.mode.name}: one 20-sample block costs {ratio:.3f} of 20 one-sample steps")
        worst = max(worst, ratio)
    assert worst < 0.25, f"a block costs {worst:.2f} of stepping its samples one by one"
