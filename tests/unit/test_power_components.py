"""Power chain components: validation, battery coulomb counting, the flat parameter form."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from boost_converter_node.averaged import boost_average, chain_operating_point
from boost_converter_node.chain import Command, PowerChain
from boost_converter_node.components import (
    Battery,
    BatteryParams,
    BoostParams,
    DiodeParams,
    MachineParams,
    RectifierParams,
    ResistorLoad,
)
from boost_converter_node.errors import PowerChainError
from boost_converter_node.params import FLAT_PARAMETERS, PowerChainParams
from boost_converter_node.switched import ChainCircuit, SwitchedSimulator, constant_emf
from regen_graph.contract import Mode


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: MachineParams(coil_resistance_ohm=0.0), "coil_resistance_ohm"),
        (lambda: MachineParams(coil_inductance_h=-1e-3), "coil_inductance_h"),
        (lambda: MachineParams(machine_constant_n_per_a=0.0), "machine_constant_n_per_a"),
        (lambda: DiodeParams(0.7, 0.0), "on_resistance_ohm"),
        (lambda: RectifierParams(filter_capacitance_f=0.0), "filter_capacitance_f"),
        (lambda: BoostParams(inductance_h=0.0), "inductance_h"),
        (lambda: BoostParams(inductor_resistance_ohm=-0.1), "inductor_resistance_ohm"),
        (lambda: BoostParams(output_capacitance_f=0.0), "output_capacitance_f"),
        (lambda: BoostParams(switching_frequency_hz=0.0), "switching_frequency_hz"),
        (lambda: BoostParams(max_duty=1.0), "max_duty"),
        (lambda: BatteryParams(capacity_ah=0.0), "capacity_ah"),
        (lambda: BatteryParams(open_circuit_voltage_v=-12.0), "open_circuit_voltage_v"),
        (lambda: BatteryParams(internal_resistance_ohm=0.0), "internal_resistance_ohm"),
        (lambda: ResistorLoad(0.0), "resistance_ohm"),
        (lambda: BatteryParams(initial_soc=1.5), "initial_soc"),
    ],
)
def test_non_physical_values_name_the_value_and_the_rule(
    make: Callable[[], object], name: str
) -> None:
    with pytest.raises(PowerChainError) as err:
        make()
    assert name in str(err.value)
    assert ">" in str(err.value) or "[" in str(err.value)
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("duty", [-0.1, 1.0, 1.2, math.nan])
def test_duty_outside_unit_interval_is_refused(duty: float) -> None:
    circuit = ChainCircuit(1.0, 0.0, DiodeParams(), 1e-3, BatteryParams(), BoostParams())
    with pytest.raises(PowerChainError, match=r"duty must lie in \[0, 1\)"):
        SwitchedSimulator(circuit, constant_emf(5.0), duty)
    with pytest.raises(PowerChainError, match="duty"):
        boost_average(duty, 5.0, 12.0, BoostParams())
    with pytest.raises(PowerChainError, match="duty"):
        chain_operating_point(5.0, 1.0, 1.4, 0.1, BatteryParams(), BoostParams(), duty)


def test_switching_frequency_too_low_for_the_time_step_is_refused() -> None:
    chain = PowerChain(PowerChainParams(boost=BoostParams(switching_frequency_hz=1000.0)))
    chain.law_for(Command(Mode.REGENERATIVE, 1000.0))
    v = np.full(20, 0.2)
    with pytest.raises(PowerChainError) as err:
        chain.process_block(v, np.full(20, 100.0), 1e-3)  # one PWM period per sample
    msg = str(err.value)
    assert "switching_frequency_hz=1000" in msg and "dt_s=0.001" in msg and ">= 2000" in msg
    chain.process_block(v, np.full(20, 100.0), 2e-3)  # two periods: accepted
    circuit = ChainCircuit(1.0, 0.0, DiodeParams(), 1e-3, BatteryParams(), BoostParams())
    with pytest.raises(PowerChainError, match="steps_per_period"):
        SwitchedSimulator(circuit, constant_emf(5.0), 0.5, steps_per_period=4)


def test_bad_block_input_is_refused() -> None:
    chain = PowerChain()
    with pytest.raises(PowerChainError, match="same length"):
        chain.process_block(np.zeros(3), np.zeros(4), 1e-3)
    with pytest.raises(PowerChainError, match="finite"):
        chain.process_block(np.array([0.1, math.nan]), np.zeros(2), 1e-3)
    with pytest.raises(PowerChainError, match="dt_s"):
        chain.process_block(np.zeros(2), np.zeros(2), 0.0)


def test_battery_counts_coulombs_and_stops_at_full() -> None:
    bat = Battery(BatteryParams(capacity_ah=10.0, initial_soc=0.5))
    bat.update(np.full(360, 10.0), 1.0)  # 10 A for 360 s = 1 A·h
    assert bat.charge_ah == pytest.approx(6.0)
    assert bat.percentage == pytest.approx(0.6)
    assert bat.current_a == pytest.approx(10.0)
    assert bat.voltage_v == pytest.approx(12.0 + 0.2 * 10.0)
    assert bat.stored_energy_j == pytest.approx(1.0 * 3600.0 * 12.0)
    clipped = bat.update(np.full(3600, 10.0), 1.0)  # 10 A·h more: only 4 fit
    assert bat.percentage == pytest.approx(1.0)
    assert clipped == pytest.approx(6.0)
    bat.update(np.full(100, -36.0), 1.0)  # discharge 1 A·h
    assert bat.charge_ah == pytest.approx(9.0)
    assert bat.voltage_v < 12.0


def test_battery_current_for_terminal_power_solves_the_quadratic() -> None:
    b = BatteryParams()
    p = np.array([-100.0, -10.0, 0.0, 10.0, 500.0])
    i = b.current_for_terminal_power(p)
    assert np.allclose((b.open_circuit_voltage_v + b.internal_resistance_ohm * i) * i, p)
    assert b.max_power_w == pytest.approx(180.0)


def test_high_voltage_packs_are_a_configuration_away() -> None:
    for pack in (BatteryParams.nimh_hybrid_pack(), BatteryParams.li_ion_ev_pack()):
        assert pack.open_circuit_voltage_v > 150.0
        chain = PowerChain(PowerChainParams(battery=pack, converter_enabled=False))
        law = chain.law_for(Command(Mode.REGENERATIVE, 1388.0))
        assert law.dead_band_mps == pytest.approx((pack.open_circuit_voltage_v + 1.4) / 40.0)


def test_flat_parameters_round_trip_and_reject_unknown_names() -> None:
    p = PowerChainParams()
    flat = p.as_flat()
    assert set(flat) == {s.name for s in FLAT_PARAMETERS}
    assert PowerChainParams.from_flat(flat) == p
    changed = dict(
        flat, boost_inductance_h=22e-6, converter_enabled=False, diode_forward_voltage_v=0.4
    )
    q = PowerChainParams.from_flat(changed)
    assert q.boost.inductance_h == 22e-6
    assert not q.converter_enabled
    assert q.rectifier.diode.forward_voltage_v == 0.4
    assert q.rectifier.diode.on_resistance_ohm == p.rectifier.diode.on_resistance_ohm
    with pytest.raises(PowerChainError, match="unknown power chain parameter"):
        PowerChainParams.from_flat({"no_such_value": 1.0})
    with pytest.raises(PowerChainError, match="coil_resistance_ohm"):
        PowerChainParams.from_flat({"coil_resistance_ohm": -1.0})


def test_default_machine_makes_c1_feasible_and_spans_the_battery() -> None:
    m = MachineParams()
    assert m.short_circuit_damping_ns_per_m > 1.5 * 1388.0
    emf = m.machine_constant_n_per_a * np.array([0.1, 0.5])
    assert emf[0] < 12.0 < emf[1] <= 20.0 + 1e-9
    assert m.force_limit_n >= 1388.0 * 1.4
