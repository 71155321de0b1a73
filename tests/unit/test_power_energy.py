"""Energy accounting over a damper-velocity series, against the switched model."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from boost_converter_node.chain import Command
from boost_converter_node.emulation import EmulationDutyController, emulation_range
from boost_converter_node.energy import account_energy
from boost_converter_node.params import PowerChainParams
from boost_converter_node.switched import SwitchedSimulator, sampled_emf
from regen_graph.contract import Mode

P = PowerChainParams()
K = P.machine.machine_constant_n_per_a


def quarter_car_velocity(duration_s: float, dt_s: float, seed: int = 7) -> np.ndarray:
    """Damper velocity of the default quarter car on a class C road at 60 km/h.

    The road velocity is white for w = 2 (docs/model.md §1.8: one-sided PSD Φ0·v); from
    (Y1 − Y2)/Y0 = −m1·k2·s²/D(s) (docs/model.md §2.4), the damper velocity v_d = ẏ2 − ẏ1 is
    m1·k2·s²/D(s) times the road velocity — an independent route from the car node.
    """
    m1, m2, k1, k2, c1 = 343.75, 40.0, 20053.0, 182087.0, 1388.0
    phi0, speed = 16e-6, 60.0 / 3.6
    n = round(duration_s / dt_s)
    rng = np.random.default_rng(seed)
    # one-sided in angular frequency: variance Φ0·v·(π/dt) up to the Nyquist ω = π/dt
    road_rate = rng.normal(0.0, math.sqrt(phi0 * speed * math.pi / dt_s), n)
    den = [m1 * m2, c1 * (m1 + m2), k1 * (m1 + m2) + k2 * m1, c1 * k2, k1 * k2]
    num = [m1 * k2, 0.0, 0.0]
    sys = scipy.signal.cont2discrete((num, den), dt_s, method="bilinear")
    b, a = np.squeeze(sys[0]), sys[1]
    return np.asarray(scipy.signal.lfilter(b, a, road_rate), dtype=np.float64)


def test_energy_balance_of_a_quarter_car_run_closes_within_1_percent() -> None:
    dt = 5e-4
    v = quarter_car_velocity(20.0, dt)
    rms = float(np.sqrt(np.mean(v * v)))
    assert 0.2 < rms < 0.27  # docs/model.md §3.1: c1·E[v²] = 76.3 W → 0.234 m/s RMS
    for converter in (True, False):
        account = account_energy(v, dt, P.replace(converter_enabled=converter))
        t = account.totals
        law = account.law
        state = np.zeros((v.size, 4))
        state[:, 3] = v
        mech = float(np.sum(law.force(state) * v) * dt)
        assert t.mechanical_j == pytest.approx(mech, rel=1e-9)
        parts = (
            t.coil_j
            + t.rectifier_j
            + t.switch_j
            + t.converter_j
            + t.battery_internal_j
            + t.stored_j
            + t.unmet_j
        )
        assert abs(t.mechanical_j - parts) <= 0.01 * t.mechanical_j
        assert account.balance_relative_error < 0.01
        # the stored energy by coulomb counting is the same number
        assert account.stored_from_charge_j == pytest.approx(t.stored_j, rel=1e-6)
        assert 0.0 < account.efficiency < 1.0
        assert t.coil_j > 0.0 and t.rectifier_j > 0.0 and t.battery_internal_j > 0.0
        if converter:
            assert t.switch_j > 0.0 and t.converter_j > 0.0
            with_stored = t.stored_j
        else:
            assert t.switch_j == 0.0 and t.converter_j == 0.0
            # the dead zone: far less reaches the battery from the same motion
            assert t.stored_j < 0.7 * with_stored


def test_averaged_accounting_matches_the_switched_model_over_a_velocity_series() -> None:
    """0.1 s of a 2 Hz + 11 Hz damper velocity, resolved PWM period by PWM period."""
    duration, dt = 0.1, 5e-4
    t = np.arange(0.0, duration + 1e-12, dt)

    def velocity(tt: np.ndarray | float) -> np.ndarray:
        return 0.3 * np.sin(2 * math.pi * 2.0 * tt + 0.7) + 0.15 * np.sin(2 * math.pi * 11.0 * tt)

    v = velocity(t)
    c = 1388.0
    controller = EmulationDutyController(P, c, lambda s: float(velocity(s)))
    circuit = P.circuit(converter=True)
    sim = SwitchedSimulator(circuit, sampled_emf(t, K * v), controller, steps_per_period=40)
    # start from the averaged state at t = 0 (filter charged to R_in·i)
    rng = emulation_range(P, c)
    i0 = controller.target_current_a(v[0])
    x0 = np.array([i0, rng.input_resistance_ohm * i0, i0, 12.0])
    run = sim.run(duration, x0=x0)
    energy = run.energies()
    assert abs(energy.balance_error_j) < 1e-3 * energy.source_j
    # the averaged chain over the same velocity samples (each held for dt)
    mid = 0.5 * (v[1:] + v[:-1])
    account = account_energy(mid, dt, P, Command(Mode.REGENERATIVE, c))
    t_avg = account.totals
    assert energy.source_j == pytest.approx(t_avg.mechanical_j, rel=0.01)
    assert energy.source_resistance_j == pytest.approx(t_avg.coil_j, rel=0.01)
    assert energy.rectifier_j == pytest.approx(t_avg.rectifier_j, rel=0.01)
    converter = energy.switch_j + energy.inductor_j + energy.diode_j
    assert converter == pytest.approx(t_avg.switch_j + t_avg.converter_j, rel=0.03)
    # what the switched run still holds in its inductors and capacitors at the end (it
    # started from rest at the battery's OCV) is on its way to the battery
    assert energy.battery_stored_j + energy.stored_change_j == pytest.approx(
        t_avg.stored_j, rel=0.015
    )
