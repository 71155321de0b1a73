"""HarvestController: commands by mode and preference, limits, run-time preference, inputs."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import numpy.typing as npt
import pytest

from boost_converter_node.chain import Command, PowerChain
from boost_converter_node.components import BatteryParams
from boost_converter_node.params import PowerChainParams
from harvest_controller.controller import (
    ControllerError,
    ControllerParams,
    HarvestController,
    Strategy,
    linear_law_of,
)
from harvest_controller.decision import DecisionParams, Preference
from harvest_controller.laws import COMFORT_WEIGHTS, HANDLING_WEIGHTS, design_lqr
from harvest_controller.plant import LinearLaw
from quarter_car_node.integrator import QuarterCar
from quarter_car_node.vehicle import DEFAULT_VEHICLE
from regen_graph.contract import COMMAND_CHANNELS, Mode
from regen_graph.wire import ActuatorLaw
from road_profile_node.drive import RoadBlockSource, SpeedProfile
from road_profile_node.road import RoadSpec

DT = 1e-3
N = 20
V = 60 / 3.6


Block = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]


def car_blocks(
    phi0: float, blocks: int, law: ActuatorLaw | None = None, seed: int = 2
) -> Iterator[Block]:
    """(times, body acc, wheel acc) of a car on a road under a fixed law."""
    source = RoadBlockSource(RoadSpec(phi0), seed, DT, N, SpeedProfile.constant(V))
    car = QuarterCar(DEFAULT_VEHICLE, DT, 400.0)
    law = law or ActuatorLaw.ideal_damper(988.0)
    for k in range(blocks):
        r = car.step_block(source.block(k)[:, 0], law)
        yield r.time_s, r.body_acceleration_mps2, r.wheel_acceleration_mps2


def test_initial_command_by_strategy_and_preference() -> None:
    c = HarvestController()
    cmd = c.initial_command()
    assert cmd.mode is Mode.REGENERATIVE and c.mode is Mode.REGENERATIVE
    assert cmd.target_damping_ns_per_m == c.regen_damping_ns_per_m("comfort")
    assert cmd.gains == (0.0, 0.0, 0.0, 0.0)
    assert len(cmd.as_values()) == len(COMMAND_CHANNELS)
    for strategy, mode in (
        (Strategy.PASSIVE, Mode.PASSIVE),
        (Strategy.ACTIVE, Mode.ACTIVE),
        (Strategy.REGEN, Mode.REGENERATIVE),
    ):
        c = HarvestController(ControllerParams(strategy=strategy))
        assert c.initial_command().mode is mode
    passive = HarvestController(ControllerParams(strategy=Strategy.PASSIVE)).initial_command()
    assert passive.target_damping_ns_per_m == 0.0 and passive.gains == (0.0,) * 4


def test_laws_by_preference() -> None:
    c = HarvestController()
    comfort, handling, saving = (
        c.regen_damping_ns_per_m(p) for p in ("comfort", "handling", "battery_saving")
    )
    assert comfort < saving and comfort < handling
    assert handling <= c.max_damping_ns_per_m
    assert c.active_gains("comfort") == design_lqr(DEFAULT_VEHICLE, 400.0, COMFORT_WEIGHTS).gains
    assert c.active_gains("handling") == design_lqr(DEFAULT_VEHICLE, 400.0, HANDLING_WEIGHTS).gains
    fixed = HarvestController(ControllerParams(regen_damping_ns_per_m=700.0))
    assert {fixed.regen_damping_ns_per_m(p) for p in Preference} == {700.0}
    sky = HarvestController(
        ControllerParams(
            strategy=Strategy.ACTIVE, active_law="skyhook", skyhook_damping_ns_per_m=2000.0
        )
    )
    assert sky.initial_command().gains == (0.0, 0.0, -2000.0, -0.0)


def test_rough_road_switches_to_active_after_the_window_and_shows_the_estimate() -> None:
    c = HarvestController(ControllerParams(decision=DecisionParams(min_dwell_s=1.0)))
    window_end = c.params.roughness.window_s + c.params.roughness.settle_s
    modes = []
    for t, a1, a2 in car_blocks(64e-6, 350):
        cmd = c.update(t, a1, a2, V, 0.6)
        modes.append((float(t[-1]), cmd.mode))
        assert c.roughness.valid == (t[-1] >= window_end - 1e-9)
    first_active = next(t for t, m in modes if m is Mode.ACTIVE)
    assert first_active == pytest.approx(window_end, abs=N * DT)
    assert c.roughness.class_letter == "D"
    assert c.roughness.as_values()[2] == 1.0
    assert all(m is Mode.REGENERATIVE for t, m in modes if t < first_active)


def test_active_force_limit_follows_the_battery_and_the_machine() -> None:
    chain = PowerChainParams()
    c = HarvestController(ControllerParams(strategy=Strategy.ACTIVE))
    # Before any estimate: no velocity predicted, the coil loss alone limits.
    helper = PowerChain(chain)
    assert c.initial_command().force_limit_n == pytest.approx(
        min(chain.machine.force_limit_n, helper.battery_force_limit_n(0.0))
    )
    limits = []
    for phi0 in (4e-6, 64e-6):
        c = HarvestController(ControllerParams(strategy=Strategy.ACTIVE))
        for t, a1, a2 in car_blocks(phi0, 150):
            cmd = c.update(t, a1, a2, V, 0.6)
        limits.append(cmd.force_limit_n)
    assert limits[1] < limits[0] <= chain.machine.force_limit_n
    # A 350 V electric-car pack no longer binds: the machine does.
    big = chain.replace(battery=BatteryParams.li_ion_ev_pack())
    c = HarvestController(ControllerParams(strategy=Strategy.ACTIVE, chain=big))
    assert c.initial_command().force_limit_n == chain.machine.force_limit_n


def test_low_battery_keeps_it_regenerative_and_preference_changes_at_run_time() -> None:
    c = HarvestController(ControllerParams(decision=DecisionParams(min_dwell_s=0.0)))
    blocks = list(car_blocks(64e-6, 300))
    for t, a1, a2 in blocks[:280]:
        cmd = c.update(t, a1, a2, V, 0.15)  # below the floor: row 3
        assert cmd.mode is Mode.REGENERATIVE
    cmd = c.update(*blocks[280], speed_mps=V, soc=0.6)
    assert cmd.mode is Mode.ACTIVE  # row 5 once the battery is back
    assert cmd.gains == c.active_gains("comfort")
    c.set_preference("handling")
    assert c.preference is Preference.HANDLING
    cmd = c.update(*blocks[281], speed_mps=V, soc=0.6)
    assert cmd.mode is Mode.ACTIVE and cmd.gains == c.active_gains("handling")
    c.set_preference(Preference.BATTERY_SAVING)
    cmd = c.update(*blocks[282], speed_mps=V, soc=0.6)
    assert cmd.mode is Mode.REGENERATIVE  # row 1, within the dwell: forced by the preference
    assert cmd.target_damping_ns_per_m == c.regen_damping_ns_per_m("battery_saving")


def test_the_estimator_models_the_command_in_force() -> None:
    assert linear_law_of(Command(Mode.PASSIVE, 500.0, 1, 2, 3, 4)) == LinearLaw()
    assert linear_law_of(Command(Mode.REGENERATIVE, 500.0, 1, 2, 3, 4)) == LinearLaw(
        damping_ns_per_m=500.0
    )
    assert linear_law_of(Command(Mode.ACTIVE, 500.0, 1, 2, 3, 4)) == LinearLaw((1, 2, 3, 4))


def test_deterministic() -> None:
    blocks = list(car_blocks(16e-6, 300))
    runs = []
    for _ in range(2):
        c = HarvestController(ControllerParams(decision=DecisionParams(min_dwell_s=0.0)))
        runs.append([c.update(t, a1, a2, V, 0.6).as_values() for t, a1, a2 in blocks])
    assert runs[0] == runs[1]


def test_an_undamped_passive_car_does_not_break_the_estimator() -> None:
    """No mechanical damper and the machine open: no stationary model, blocks left out."""
    params = ControllerParams(strategy=Strategy.PASSIVE, mechanical_damping_ns_per_m=0.0)
    c = HarvestController(params)
    for t, a1, a2 in car_blocks(16e-6, 20):
        cmd = c.update(t, a1, a2, V, 0.6)
    assert cmd.mode is Mode.PASSIVE
    assert not c.roughness.valid and c.roughness.window_s == 0.0


def test_bad_inputs() -> None:
    c = HarvestController()
    t = np.arange(1, 21) * DT
    z = np.zeros(20)
    with pytest.raises(ControllerError, match="soc"):
        c.update(t, z, z, V, 1.5)
    with pytest.raises(ControllerError, match="speed"):
        c.update(t, z, z, 0.0, 0.5)
    with pytest.raises(ControllerError, match="19 body samples"):
        c.update(t, z[:19], z, V, 0.5)
    with pytest.raises(ControllerError, match="strategy"):
        ControllerParams(strategy="sport")  # type: ignore[arg-type]
    with pytest.raises(ControllerError, match="active_law"):
        ControllerParams(active_law="mpc")
    with pytest.raises(ControllerError, match="mechanical_damping"):
        ControllerParams(mechanical_damping_ns_per_m=-1.0)
    with pytest.raises(ControllerError, match="regen_damping"):
        ControllerParams(regen_damping_ns_per_m=math.nan)


def _state_blocks(scenario: object) -> tuple[list[npt.NDArray[np.float64]], list[float]]:
    from regen_suspension.closed_loop import run_closed_loop

    result = run_closed_loop(scenario)  # type: ignore[arg-type]
    n = result.scenario.samples_per_block
    blocks = [result.state[k * n : (k + 1) * n] for k in range(result.mode.size)]
    return blocks, [result.scenario.chain_params().battery.initial_soc, *result.soc.tolist()]


@pytest.mark.parametrize("case", ["b_d_b", "accelerating"])
def test_decide_block_decides_as_decide_and_refuses_as_it(case: str) -> None:
    """The compiled block path (mean speed, estimate and class in one kernel call) gives
    decide's commands and estimates to the bit, and what decide refuses it refuses with
    decide's error, its state untouched."""
    from regen_graph.contract import STATE_CHANNELS
    from regen_suspension.bench_core import switching_scenario
    from regen_suspension.closed_loop import ClosedLoopScenario

    if case == "b_d_b":
        scenario = switching_scenario()
    else:
        scenario = ClosedLoopScenario(
            road_class="D", duration_s=30.0, strategy="adaptive",
            speed_profile=SpeedProfile((0.0, 30.0), (8.0, 25.0)),
        )  # fmt: skip
    blocks, socs = _state_blocks(scenario)
    body, wheel, speed = (
        STATE_CHANNELS.index(c)
        for c in ("body_acceleration_mps2", "wheel_acceleration_mps2", "speed_mps")
    )
    params = scenario.controller_params()
    a, b = HarvestController(params), HarvestController(params)
    bad_speed = blocks[3].copy()
    bad_speed[:, speed] = 0.0
    bad_sample = blocks[3].copy()
    bad_sample[7, body] = np.nan
    modes = set()
    for k, s in enumerate(blocks):
        t = (k + 1) * 0.05
        if k == 3:  # refused inputs, then the block itself
            for block, soc in ((bad_speed, 0.5), (bad_sample, 0.5), (s, 1.5), (bad_speed, -1.0)):
                errors = []
                for decide in (a.decide, b.decide_block):
                    with pytest.raises(ValueError) as info:
                        decide(t, block[:, body], block[:, wheel], block[:, speed], soc)
                    errors.append((type(info.value), str(info.value)))
                assert errors[0] == errors[1]
        ca = a.decide(t, s[:, body], s[:, wheel], s[:, speed], socs[k])
        cb = b.decide_block(t, s[:, body], s[:, wheel], s[:, speed], socs[k])
        assert ca == cb, k
        assert a.roughness == b.roughness, k
        modes.add(ca.mode)
    assert len(modes) >= 2  # (the runs switch: the law changes between blocks)
