"""The reference closed loop: exact call order, determinism, energy, oracle, mode switching."""

from __future__ import annotations

import math

import numpy as np
import pytest

from boost_converter_node.chain import PowerChain
from harvest_controller.controller import HarvestController
from harvest_controller.decision import DecisionParams
from quarter_car_node.integrator import QuarterCar
from regen_graph.contract import Mode
from regen_suspension.closed_loop import (
    ClosedLoopError,
    ClosedLoopScenario,
    run_closed_loop,
    run_many,
)
from road_profile_node.drive import RoadBlockSource, RoughnessSchedule, SpeedProfile
from road_profile_node.iso8608 import phi0_for_class
from road_profile_node.road import RoadSpec


def test_the_documented_sequence_to_the_bit() -> None:
    """Re-implement the graph's order by hand and compare every sample and command."""
    sc = ClosedLoopScenario(
        road_class="D",
        speed_kmh=50.0,
        duration_s=7.0,
        seed=4,
        decision=DecisionParams(min_dwell_s=0.5),
    )
    res = run_closed_loop(sc)

    source = RoadBlockSource(
        RoadSpec(sc.phi0_m3_per_rad),
        sc.seed,
        sc.dt_s,
        sc.samples_per_block,
        SpeedProfile.constant(sc.speed_kmh / 3.6),
    )
    car = QuarterCar(sc.vehicle, sc.dt_s, sc.mechanical_damping_ns_per_m)
    controller = HarvestController(sc.controller_params())
    chain = PowerChain(sc.chain_params())
    cmd = controller.initial_command()
    law = chain.law_for(cmd)
    soc_seen = []
    modes = []
    body = []
    for k in range(sc.blocks):
        road = source.block(k)
        state = car.step_block(road[:, 0], law)
        body.append(state.body_acceleration_mps2)
        modes.append(int(cmd.mode))
        # after block k − 1, as /battery/state carries it (a float32)
        soc_seen.append(float(np.float32(chain.battery_percentage)))
        cmd = controller.update(
            state.time_s,
            state.body_acceleration_mps2,
            state.wheel_acceleration_mps2,
            road[:, 4],
            soc_seen[-1],
        )
        chain.process_block(state.damper_velocity_mps, state.actuator_force_n, sc.dt_s)
        law = chain.law_for(cmd)
    assert np.array_equal(np.concatenate(body), res.body_acceleration_mps2)
    assert modes == res.mode.tolist()
    assert chain.totals.stored_j == res.battery_energy_j
    assert set(modes) == {int(Mode.REGENERATIVE), int(Mode.ACTIVE)}  # both paths ran


def test_deterministic_and_parallel_runs_agree() -> None:
    scenarios = [
        ClosedLoopScenario(road_class="C", duration_s=3.0, strategy=s) for s in ("regen", "active")
    ]
    serial = run_many(scenarios)
    parallel = run_many(scenarios, workers=2)
    for a, b in zip(serial, parallel, strict=True):
        assert np.array_equal(a.damper_velocity_mps, b.damper_velocity_mps)
        assert a.battery_energy_j == b.battery_energy_j


@pytest.mark.parametrize("strategy", ["passive", "regen", "active"])
def test_energy_balance_and_the_oracle(strategy: str) -> None:
    """Damper power against (π/2)·k2·Φ0·v (docs/model.md §3.2) and the chain's balance."""
    sc = ClosedLoopScenario(
        road_class="C", speed_kmh=60.0, duration_s=40.0, seed=7, strategy=strategy
    )
    res = run_closed_loop(sc)
    oracle = math.pi / 2 * sc.vehicle.k2 * sc.phi0_m3_per_rad * sc.speed_kmh / 3.6
    assert res.mean_damper_power_w == pytest.approx(oracle, rel=0.12)
    mech = float(np.sum(res.actuator_power_w)) * sc.dt_s
    # The chain's balance closes within 1 % (issue 4); to rounding on the passive paths.
    tol = 1e-2 if strategy == "active" else 1e-9
    assert abs(res.energy_balance_error_j) <= tol * max(abs(mech), 1.0)
    if strategy == "passive":
        assert res.battery_energy_j == 0.0 and np.all(res.actuator_force_n == 0.0)
    else:
        assert res.battery_energy_j > 0.0  # even the active law harvests on class C
    assert res.final_soc == pytest.approx(
        0.7 + res.battery_energy_j / (12.0 * 3600.0 * 60.0), abs=1e-4
    )
    assert res.distance_m == pytest.approx(sc.speed_kmh / 3.6 * 40.0)
    assert res.net_energy_j_per_km == pytest.approx(res.battery_energy_j / 0.6667, rel=1e-3)


def test_adaptive_switches_with_the_road_and_its_hysteresis() -> None:
    """B → D → B at 60 km/h: regenerative on B, active on D, once each way."""
    v = 60.0 / 3.6
    change = (20.0, 45.0)
    schedule = RoughnessSchedule(
        (0.0, change[0] * v, change[1] * v),
        (phi0_for_class("B"), phi0_for_class("D"), phi0_for_class("B")),
    )
    sc = ClosedLoopScenario(road_class="B", duration_s=70.0, schedule=schedule, seed=2)
    res = run_closed_loop(sc)
    history = res.mode_history()
    assert [m for _, m in history] == ["regenerative", "active", "regenerative"]
    assert res.mode_switches == 2
    window = sc.roughness.window_s
    on, off = history[1][0], history[2][0]
    # The estimate crosses rough_on (32e-6) about half-way through the window and comes
    # back under rough_off (16e-6) about 80 % of the way (linear mixing of 4e-6 and 64e-6).
    assert change[0] + 0.3 * window < on < change[0] + window + 0.5
    assert change[1] + 0.6 * window < off < change[1] + window + 0.5
    # On the way back the estimate passes the rough_on threshold long before rough_off:
    # without hysteresis the mode would have changed there.
    t = res.block_end_s
    crossed = t[(t > change[1]) & (res.phi0_estimate < sc.decision.rough_on_phi0)][0]
    assert off - crossed > 0.5
    assert res.class_estimate[np.searchsorted(t, change[0] + window + 1.0)] == 3  # D


def test_battery_limits_in_the_loop() -> None:
    low = run_closed_loop(ClosedLoopScenario(road_class="D", duration_s=12.0, initial_soc=0.15))
    assert set(low.mode.tolist()) == {int(Mode.REGENERATIVE)}
    assert low.final_soc > 0.15
    full = run_closed_loop(
        ClosedLoopScenario(
            road_class="D", duration_s=3.0, initial_soc=0.97, preference="battery_saving"
        )
    )
    assert full.mode.tolist()[1:] == [int(Mode.PASSIVE)] * (full.mode.size - 1)
    assert full.final_soc == pytest.approx(0.97, abs=1e-6)


def test_node_parameters_reach_the_loop() -> None:
    """The node's regen_damping and active_law parameters have their scenario twins."""
    fixed = run_closed_loop(
        ClosedLoopScenario(
            duration_s=0.2,
            strategy="regen",
            mechanical_damping_ns_per_m=0.0,
            regen_damping_ns_per_m=1388.0,
        )
    )
    vd = fixed.damper_velocity_mps
    force = fixed.actuator_force_n
    moving = np.abs(vd) > 0.05  # beyond the diode dead band 2·V_f/K = 0.035 m/s
    dead_band = 2 * 0.7 / 40.0
    np.testing.assert_allclose(
        force[moving], 1388.0 * (vd[moving] - np.sign(vd[moving]) * dead_band), rtol=1e-9
    )
    sky = run_closed_loop(
        ClosedLoopScenario(
            duration_s=0.2,
            strategy="active",
            active_law="skyhook",
            skyhook_damping_ns_per_m=1000.0,
        )
    )
    assert np.all(np.abs(sky.actuator_force_n) <= sky.force_limit_n.max() + 1e-9)
    unsaturated = np.abs(sky.actuator_force_n) < 0.99 * sky.force_limit_n.min()
    body_velocity = np.cumsum(sky.body_acceleration_mps2) * 1e-3  # rough, from rest
    assert np.corrcoef(sky.actuator_force_n[unsaturated], -body_velocity[unsaturated])[0, 1] > 0.99


def test_figures_of_merit() -> None:
    res = run_closed_loop(ClosedLoopScenario(road_class="C", duration_s=6.0, strategy="regen"))
    assert 0.0 < res.travel_rms_m() < res.travel_peak_m()
    assert 0.1 < res.aw_rms_mps2() < 3.0
    assert 0.05 < res.tyre_load_rms_rel() < 1.0
    assert sum(res.mode_fractions().values()) == pytest.approx(1.0)
    summary = res.summary()
    assert summary["sim_time_s"] == pytest.approx(6.0)
    assert summary["final_soc"] == res.final_soc


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"speed_kmh": 0.0}, "speed_kmh"),
        ({"duration_s": 0.001}, "at least one block"),
        ({"samples_per_block": 0}, "samples_per_block"),
        ({"initial_soc": 1.5}, "initial_soc"),
        ({"strategy": "sport"}, "strategy"),
        ({"road_class": "Z"}, "road class"),
    ],
)
def test_bad_scenarios(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ClosedLoopScenario(**kwargs)
    assert issubclass(ClosedLoopError, ValueError)


def test_the_loop_decodes_blocks_and_the_soc_as_the_codec_does() -> None:
    """The reference loop skips the bytes; what it builds is what a subscriber decodes."""
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from hypothesis.extra.numpy import arrays

    from regen_graph import cdr
    from regen_graph.contract import STATE_CHANNELS, Block
    from regen_suspension.closed_loop import _wire_block, _wire_soc

    c = len(STATE_CHANNELS)
    finite = st.floats(allow_nan=False, allow_infinity=False, width=64)

    @settings(max_examples=60, deadline=None)
    @given(
        samples=st.integers(1, 60).flatmap(lambda n: arrays(np.float64, (n, c), elements=finite)),
        start_k=st.integers(0, 10**6),
        dt_ns=st.sampled_from([100_000, 1_000_000, 2_000_000]),
        soc=st.floats(0.0, 1.0),
    )
    def check(samples: np.ndarray, start_k: int, dt_ns: int, soc: float) -> None:
        start = start_k * dt_ns * samples.shape[0]
        raw = cdr.write_block(start, dt_ns, STATE_CHANNELS, samples)
        decoded = cdr.read_block(raw, STATE_CHANNELS)
        assert decoded is not None
        via_bytes = Block.from_table(decoded[0], STATE_CHANNELS, decoded[1])
        direct = _wire_block(start, dt_ns, STATE_CHANNELS, samples)
        assert direct.start_ns == via_bytes.start_ns
        assert np.array_equal(direct.times_ns, via_bytes.times_ns)
        assert np.array_equal(direct.data, via_bytes.data)
        battery = cdr.BatteryReading(12.6, 0.0, 30.0, 50.0, soc, 0, 0)
        read = cdr.read_battery_percentage(cdr.write_battery(start, battery))
        assert read is not None
        assert _wire_soc(battery) == read[1]

    check()
