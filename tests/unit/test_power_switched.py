"""Switched model: exact stepping, energy balance, and agreement with the averaged model."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from boost_converter_node.averaged import chain_operating_point
from boost_converter_node.components import BatteryParams, DiodeParams, ResistorLoad
from boost_converter_node.errors import PowerChainError
from boost_converter_node.params import PowerChainParams
from boost_converter_node.reference import ReferenceValues, simulate_reference
from boost_converter_node.switched import (
    FREEWHEEL,
    ChainCircuit,
    SwitchedSimulator,
    _expm,
    constant_emf,
    sine_emf,
)

PARAMS = PowerChainParams()
K = PARAMS.machine.machine_constant_n_per_a


def test_matrix_exponential_matches_scipy_also_when_stiff() -> None:
    rng = np.random.default_rng(0)
    for scale in (1e-3, 1.0, 50.0, 1e4):
        m = rng.normal(size=(7, 7))
        skew = rng.normal(size=(7, 7))
        a = -(m @ m.T + np.eye(7) + (skew - skew.T)) * scale  # stable, like the circuits
        ref = scipy.linalg.expm(a)
        # Two Padé-and-squaring implementations: each within ~1e-13 of exp(a) relative to
        # its norm (scaled to the stiffest case, 1e4 × a unit-size matrix) on any BLAS
        # kernel (OPENBLAS_CORETYPE changes the matrix products' rounding, not the bound).
        assert np.allclose(_expm(a), ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def test_direct_chain_reaches_the_analytic_dc_state() -> None:
    # bridge straight on a battery, constant EMF: i = (e − 2·V_f − OCV)/(R_s + 2·R_on + R_b)
    d = DiodeParams(0.7, 0.05)
    for l_s in (0.0, 1e-3):
        circuit = ChainCircuit(1.0, l_s, d, 1e-3, BatteryParams(12.0, 0.2))
        sim = SwitchedSimulator(circuit, constant_emf(16.0), step_s=2e-5)
        run = sim.run(0.1)
        i = run.source_current_a()[-1]
        assert i == pytest.approx((16.0 - 1.4 - 12.0) / 1.3, rel=1e-6)
    # below the threshold nothing flows, exactly
    run = SwitchedSimulator(circuit, constant_emf(13.0), step_s=2e-5).run(0.05)
    assert np.all(run.source_current_a() == 0.0)


def test_negative_emf_conducts_through_the_other_diode_pair() -> None:
    circuit = PARAMS.circuit(converter=False)
    pos = SwitchedSimulator(circuit, constant_emf(20.0), step_s=1e-5)
    neg = SwitchedSimulator(circuit, constant_emf(-20.0), step_s=1e-5)
    a = pos.periodic_steady_state(1e-3, warmup_periods=10)
    b = neg.periodic_steady_state(1e-3, warmup_periods=10)
    assert b.source_current_a()[-1] == pytest.approx(-a.source_current_a()[-1], rel=1e-9)
    assert b.energies().battery_stored_j == pytest.approx(a.energies().battery_stored_j, rel=1e-9)


@pytest.mark.parametrize("name", ["A", "B", "A-battery", "B-battery"])
def test_energy_balance_of_the_reference_circuits_closes(name: str) -> None:
    result = simulate_reference(name, ReferenceValues())
    assert result.run is not None
    energy = result.run.energies()
    scale = max(abs(energy.source_j), 1e-6)
    assert abs(energy.balance_error_j) / scale < 1e-4
    # a periodic steady state stores nothing net
    assert abs(energy.stored_change_j) / scale < 1e-4


def test_the_bridge_freewheels_when_the_boost_pulls_the_filter_below_two_knees() -> None:
    # The calibrated B-battery: a 22 µF filter feeds a 12 mH boost inductor carrying
    # amperes; near the source's zero crossings the inductor drains the filter below
    # −2·V_f and all four diodes conduct (ngspice clamps it the same way).
    values = ReferenceValues()
    result = simulate_reference("B-battery", values)
    run = result.run
    assert run is not None
    assert np.any(run.bridge == FREEWHEEL)
    v_r = run.state("rectified_voltage_v")
    knees = 2.0 * values.diode.forward_voltage_v
    assert v_r.min() < -knees
    # the clamp: below −2·V_f only by the slope's drop at the inductor's current
    i_l = run.state("inductor_current_a")
    assert v_r.min() > -knees - values.diode.on_resistance_ohm * i_l.max() - 1e-9
    energy = run.energies()
    assert abs(energy.balance_error_j) / energy.source_j < 1e-4
    # while freewheeling the source only drives its circulating current e/(R_s + R_on)
    fw = np.flatnonzero(run.bridge == FREEWHEEL)
    i_s = run.source_current_a()
    r_circ = values.source_resistance_ohm + values.diode.on_resistance_ohm
    assert i_s[fw] == pytest.approx(run.emf_v[fw] / r_circ, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    ("velocity_mps", "duty"),
    [
        (0.05, 0.8),  # DCM, a few volts: the dead-zone region without a converter
        (0.1, 0.3),
        (0.2, 0.6),  # DCM
        (0.3, 0.6),  # CCM
        (0.5, 0.3),  # CCM
        (0.8, 0.85),  # CCM, high current
    ],
)
def test_switched_and_averaged_models_agree_within_2_percent(
    velocity_mps: float, duty: float
) -> None:
    """The damper chain with its coil inductance, boost and battery at a constant velocity."""
    circuit = PARAMS.circuit(converter=True)
    emf = K * velocity_mps
    sim = SwitchedSimulator(circuit, constant_emf(emf), duty, steps_per_period=50)
    run = sim.periodic_steady_state(PARAMS.boost.period_s, warmup_periods=20)
    energy = run.energies()
    op = chain_operating_point(
        emf,
        PARAMS.machine.coil_resistance_ohm,
        PARAMS.rectifier.drop_v,
        PARAMS.rectifier.resistance_ohm,
        PARAMS.battery,
        PARAMS.boost,
        duty,
    )
    duration = energy.duration_s
    assert run.mean(np.abs(run.source_current_a())) == pytest.approx(op.source_current_a, rel=0.02)
    assert energy.battery_stored_j / duration == pytest.approx(op.battery_power_w, rel=0.02)
    assert energy.source_j / duration == pytest.approx(op.source_power_w, rel=0.02)
    assert run.mean(run.state("rectified_voltage_v")) == pytest.approx(
        op.rectified_voltage_v, rel=0.02
    )
    losses = energy.inductor_j + energy.switch_j + energy.diode_j
    assert losses / duration == pytest.approx(op.switch_loss_w + op.converter_loss_w, rel=0.02)
    assert abs(energy.balance_error_j) < 1e-4 * energy.source_j


def test_bad_runs_are_refused() -> None:
    circuit = ChainCircuit(1.0, 0.0, DiodeParams(), 1e-3, ResistorLoad(10.0))
    sim = SwitchedSimulator(circuit, sine_emf(5.0, 100.0), step_s=1e-5)
    with pytest.raises(PowerChainError, match="x0 must have 1 values"):
        sim.run(0.01, x0=[0.0, 0.0])
    with pytest.raises(PowerChainError, match="duration_s"):
        sim.run(0.0)
    with pytest.raises(PowerChainError, match="source_resistance_ohm"):
        ChainCircuit(0.0, 0.0, DiodeParams(), 1e-3, ResistorLoad(10.0))
