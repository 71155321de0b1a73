"""Damper emulation: the duty law gives F = c·v (checked in the switched model) and its limits."""

from __future__ import annotations

import numpy as np
import pytest

from boost_converter_node.emulation import (
    DEAD_BAND,
    EMULATED,
    SATURATED_LOW,
    dead_zone_sweep,
    emulation_curve,
    emulation_range,
    max_emulated_damping_ns_per_m,
)
from boost_converter_node.params import PowerChainParams
from boost_converter_node.switched import SwitchedSimulator, constant_emf

P = PowerChainParams()
K = P.machine.machine_constant_n_per_a


@pytest.mark.parametrize("damping", [800.0, 1388.0])
@pytest.mark.parametrize("fraction", [0.03, 0.15, 0.5, 0.9])
def test_duty_law_makes_the_machine_a_damper_in_the_switched_model(
    damping: float, fraction: float
) -> None:
    """From just above the dead band to near v_max (DCM at the low end, CCM at the top)."""
    rng = emulation_range(P, damping)
    velocity = rng.dead_band_mps + fraction * (rng.max_velocity_mps - rng.dead_band_mps)
    curve = emulation_curve([velocity], P, damping)
    assert curve.regime[0] == EMULATED
    sim = SwitchedSimulator(
        P.circuit(converter=True),
        constant_emf(K * velocity),
        float(curve.duty[0]),
        steps_per_period=50,
    )
    run = sim.periodic_steady_state(P.boost.period_s, warmup_periods=20)
    force = K * run.mean(np.abs(run.source_current_a()))
    assert force == pytest.approx(damping * (velocity - rng.dead_band_mps), rel=0.02)


def test_emulation_range_and_what_happens_outside_it() -> None:
    rng = emulation_range(P, 1388.0)
    assert rng.dead_band_mps == pytest.approx(1.4 / K)
    assert rng.input_resistance_ohm == pytest.approx(K * K / 1388.0 - 0.54)
    assert 0.0 < rng.low_velocity_duty < P.boost.max_duty
    # the DCM resistor at D_max bounds the damping; asking for more gives c_max
    c_max = max_emulated_damping_ns_per_m(P)
    assert emulation_range(P, 10_000.0).damping_ns_per_m == pytest.approx(c_max)
    high = emulation_range(P, 10_000.0)
    assert high.low_velocity_duty == pytest.approx(P.boost.max_duty, rel=1e-6)
    # more damping keeps the emulation going to higher velocity
    assert emulation_range(P, 1500.0).max_velocity_mps > rng.max_velocity_mps
    v = np.array([0.02, 0.3, rng.max_velocity_mps * 0.95, rng.max_velocity_mps * 1.2])
    curve = emulation_curve(v, P, 1388.0)
    assert curve.regime.tolist() == [DEAD_BAND, EMULATED, EMULATED, SATURATED_LOW]
    assert curve.force_n[0] == 0.0
    assert curve.duty[2] < 0.1  # the duty falls towards 0 at the top of the range
    # a boost cannot buck: beyond v_max the force rises above the law's c·(v − v_db)
    assert curve.force_n[3] > 1388.0 * (v[3] - rng.dead_band_mps)
    assert curve.duty[3] == 0.0


def test_dead_zone_sweep_with_and_without_the_converter() -> None:
    v = np.linspace(0.0, 1.2, 121)
    sweep = dead_zone_sweep(v, P, 1388.0)
    dz = sweep.without_range.dead_band_mps
    assert dz == pytest.approx(13.4 / K)
    below = (v > 0.04) & (v < dz - 1e-9)
    assert np.all(sweep.without_converter.force_n[below] == 0.0)
    assert np.all(sweep.without_converter.harvested_power_w[below] == 0.0)
    assert np.all(sweep.with_converter.force_n[below] > 0.0)
    assert np.all(sweep.with_converter.harvested_power_w[below] > 0.0)
    assert np.all(sweep.with_converter.harvested_power_w <= sweep.ideal_power_w + 1e-9)
    above = v > dz + 0.05
    assert np.all(sweep.without_converter.force_n[above] > 0.0)
