"""The reference closed loop: road, car, controller and power chain in lockstep, without ROS.

The four pure cores run in exactly the order the graph uses, so that the graph's
correctness test can compare its streams against :func:`run_closed_loop`:

    cmd_0 = controller.initial_command();  law_0 = chain.law_for(cmd_0)
    for each block k = 0, 1, ...:
        road_k  = RoadBlockSource.block(k)                 (s = ∫v dt at the physics dt)
        state_k = car.step_block(road_k elevation, law_k)
        cmd_k+1 = controller.update(state_k times, body and wheel accelerations,
                                    speed of road_k, SOC after block k − 1)
        energy_k = chain.process_block(state_k damper velocity, actuator force, dt)
                                                          (the battery is now after block k)
        law_k+1 = chain.law_for(cmd_k+1)

The SOC the controller sees at block k is the one the battery reported at the start of
block k (its initial SOC for k = 0), as the node sees ``/battery/state`` stamped at t_k.
Everything is deterministic: a scenario gives the same result to the bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from boost_converter_node.chain import PowerChain
from boost_converter_node.params import PowerChainParams
from harvest_controller.controller import ControllerParams, HarvestController, Strategy
from harvest_controller.decision import DecisionParams, Preference
from harvest_controller.roughness import RoughnessParams
from quarter_car_node import car_kernel
from quarter_car_node.compiled import COMPILED, Kernel
from quarter_car_node.integrator import QuarterCar
from quarter_car_node.iso2631 import weighted_rms
from quarter_car_node.vehicle import DEFAULT_VEHICLE, VehicleParams
from road_profile_node.drive import RoadBlockSource, RoughnessSchedule, SpeedProfile
from road_profile_node.graph import Mode
from road_profile_node.iso8608 import resolve_phi0
from road_profile_node.road import RoadSpec

FloatArray = npt.NDArray[np.float64]

DEFAULT_MECHANICAL_DAMPING_NS_PER_M = 400.0
"""Residual mechanical damper of the reference runs (N·s/m, ≈ 0.3·c1): with the machine
open (the passive fallback) the car stays damped (body ζ ≈ 0.08). The graph's default
params file uses 0 (the machine emulates all of c1): pass 0 to compare with it."""


class ClosedLoopError(ValueError):
    """An invalid closed-loop scenario."""


@dataclass(frozen=True)
class ClosedLoopScenario:
    """One run of the closed loop.

    Attributes:
        road_class: ISO 8608 class letter (A-H), or None when ``phi0`` is given.
        phi0: Φ0 (m³/rad), or None when ``road_class`` is given.
        seed: Road realisation seed.
        speed_kmh: Constant vehicle speed (km/h), unless ``speed_profile`` is given.
        duration_s: Simulated time (s), rounded down to whole blocks.
        dt_s: Physics time step (s).
        samples_per_block: Physics samples per exchange block.
        strategy: ``passive``, ``regen``, ``active`` or ``adaptive``.
        preference: ``battery_saving``, ``comfort`` or ``handling``.
        schedule: Roughness by road segment (default: Φ0 everywhere).
        speed_profile: Speed against time (default: the constant ``speed_kmh``).
        vehicle: Vehicle parameters.
        mechanical_damping_ns_per_m: Mechanical damper in parallel with the machine (N·s/m).
        chain: Power chain parameters.
        initial_soc: Battery SOC at the start (default: the chain's).
        decision: Decision thresholds, hysteresis and dwell.
        roughness: Roughness estimator settings.
        active_law: ``lqr`` or ``skyhook``.
        skyhook_damping_ns_per_m: c_sky of the skyhook law (N·s/m).
        regen_damping_ns_per_m: Damping emulated in regenerative mode for every
            preference (N·s/m); None chooses it by preference (the node's
            ``regen_damping`` = 0).
        road_spec_kwargs: Extra :class:`RoadSpec` fields (band, ΔΩ, waviness).
    """

    road_class: str | None = "C"
    phi0: float | None = None
    seed: int = 1
    speed_kmh: float = 60.0
    duration_s: float = 60.0
    dt_s: float = 1e-3
    samples_per_block: int = 20
    strategy: str = "adaptive"
    preference: str = "comfort"
    schedule: RoughnessSchedule | None = None
    speed_profile: SpeedProfile | None = None
    vehicle: VehicleParams = DEFAULT_VEHICLE
    mechanical_damping_ns_per_m: float = DEFAULT_MECHANICAL_DAMPING_NS_PER_M
    chain: PowerChainParams = field(default_factory=PowerChainParams)
    initial_soc: float | None = None
    decision: DecisionParams = field(default_factory=DecisionParams)
    roughness: RoughnessParams = field(default_factory=RoughnessParams)
    active_law: str = "lqr"
    skyhook_damping_ns_per_m: float = 2500.0
    regen_damping_ns_per_m: float | None = None
    road_spec_kwargs: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        resolve_phi0(self.road_class if self.phi0 is None else None, self.phi0)
        Strategy.from_label(self.strategy)
        Preference.from_label(self.preference)
        if not (math.isfinite(self.speed_kmh) and self.speed_kmh > 0.0):
            raise ClosedLoopError(f"speed_kmh must be > 0 km/h, got {self.speed_kmh!r}")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise ClosedLoopError(f"dt_s must be > 0 s, got {self.dt_s!r}")
        if not (isinstance(self.samples_per_block, int) and self.samples_per_block >= 1):
            raise ClosedLoopError(
                f"samples_per_block must be an integer >= 1, got {self.samples_per_block!r}"
            )
        block = self.samples_per_block * self.dt_s
        if not (math.isfinite(self.duration_s) and self.duration_s >= block):
            raise ClosedLoopError(
                f"duration_s must cover at least one block ({block:g} s), got {self.duration_s!r}"
            )
        if self.initial_soc is not None and not (0.0 <= self.initial_soc <= 1.0):
            raise ClosedLoopError(f"initial_soc must be in [0, 1], got {self.initial_soc!r}")

    @property
    def phi0_m3_per_rad(self) -> float:
        """Φ0 of the road (m³/rad)."""
        return resolve_phi0(self.road_class if self.phi0 is None else None, self.phi0)

    @property
    def blocks(self) -> int:
        """Number of exchange blocks."""
        return math.floor(self.duration_s / (self.samples_per_block * self.dt_s) + 1e-9)

    def chain_params(self) -> PowerChainParams:
        """The chain with the scenario's initial SOC."""
        if self.initial_soc is None:
            return self.chain
        battery = replace(self.chain.battery, initial_soc=self.initial_soc)
        return self.chain.replace(battery=battery)

    def controller_params(self) -> ControllerParams:
        """The controller's configuration for this scenario."""
        speed = (
            float(self.speed_profile.speed(0.0)) if self.speed_profile else self.speed_kmh / 3.6
        )
        return ControllerParams(
            strategy=Strategy.from_label(self.strategy),
            preference=Preference.from_label(self.preference),
            decision=self.decision,
            roughness=self.roughness,
            vehicle=self.vehicle,
            mechanical_damping_ns_per_m=self.mechanical_damping_ns_per_m,
            dt_s=self.dt_s,
            speed_mps=speed,
            chain=self.chain_params(),
            active_law=self.active_law,
            skyhook_damping_ns_per_m=self.skyhook_damping_ns_per_m,
            regen_damping_ns_per_m=self.regen_damping_ns_per_m,
        )


@dataclass(frozen=True)
class ClosedLoopResult:
    """Per-sample signals, per-block records and totals of a closed-loop run.

    Per sample (N = blocks × samples_per_block): ``time_s``, ``road_m``,
    ``body_acceleration_mps2``, ``wheel_acceleration_mps2``, ``suspension_travel_m``,
    ``dynamic_tyre_load_n``, ``damper_velocity_mps``, ``actuator_force_n``,
    ``damper_power_w`` (mechanical damper and machine, absorbed from the motion),
    ``actuator_power_w`` (F_act·v_d, > 0 the machine absorbs).

    Per block: ``block_end_s``, ``mode`` (in force over the block, codes of
    :class:`~road_profile_node.graph.Mode`), ``soc`` (after the block),
    ``harvested_power_w`` (block mean into the battery's OCV, < 0 when driving),
    ``phi0_estimate`` / ``class_estimate`` / ``estimate_valid`` (after the block),
    ``force_limit_n`` (of the law in force).
    """

    scenario: ClosedLoopScenario
    time_s: FloatArray
    road_m: FloatArray
    body_acceleration_mps2: FloatArray
    wheel_acceleration_mps2: FloatArray
    suspension_travel_m: FloatArray
    dynamic_tyre_load_n: FloatArray
    damper_velocity_mps: FloatArray
    actuator_force_n: FloatArray
    damper_power_w: FloatArray
    actuator_power_w: FloatArray
    block_end_s: FloatArray
    mode: npt.NDArray[np.int64]
    soc: FloatArray
    harvested_power_w: FloatArray
    phi0_estimate: FloatArray
    class_estimate: npt.NDArray[np.int64]
    estimate_valid: npt.NDArray[np.bool_]
    force_limit_n: FloatArray
    distance_m: float
    battery_energy_j: float
    energy_balance_error_j: float
    mode_switches: int

    # ---------------------------------------------------------------- totals

    @property
    def duration_s(self) -> float:
        """Simulated time (s)."""
        return float(self.block_end_s[-1])

    @property
    def mean_damper_power_w(self) -> float:
        """Mean power absorbed by the mechanical damper and the machine (W)."""
        return float(np.mean(self.damper_power_w))

    @property
    def rms_damper_power_w(self) -> float:
        """RMS of the damper power (W)."""
        return float(np.sqrt(np.mean(self.damper_power_w**2)))

    @property
    def mean_actuator_power_w(self) -> float:
        """Mean F_act·v_d (W)."""
        return float(np.mean(self.actuator_power_w))

    @property
    def mean_harvested_power_w(self) -> float:
        """Mean power into the battery's OCV (W, < 0: drawn from it)."""
        return self.battery_energy_j / self.duration_s

    @property
    def final_soc(self) -> float:
        """State of charge at the end."""
        return float(self.soc[-1])

    @property
    def net_energy_j_per_km(self) -> float:
        """Energy into the battery per km driven (J/km, > 0 harvested)."""
        return self.battery_energy_j / (self.distance_m / 1000.0)

    def mode_fractions(self) -> dict[str, float]:
        """Share of the time spent in each mode."""
        return {m.label: float(np.mean(self.mode == int(m))) for m in Mode}

    def mode_history(self) -> list[tuple[float, str]]:
        """(start time (s), mode) of every stretch of constant mode."""
        starts = self.block_end_s - self.scenario.samples_per_block * self.scenario.dt_s
        out: list[tuple[float, str]] = []
        for t, m in zip(starts.tolist(), self.mode.tolist(), strict=True):
            label = Mode(m).label
            if not out or out[-1][1] != label:
                out.append((t, label))
        return out

    # ---------------------------------------------------------------- figures of merit

    def _skip(self, settle_s: float) -> slice:
        return slice(min(round(settle_s / self.scenario.dt_s), self.time_s.size - 1), None)

    def aw_rms_mps2(self, settle_s: float = 2.0) -> float:
        """ISO 2631-1 W_k-weighted RMS body acceleration (m/s²), after ``settle_s``."""
        settle = min(settle_s, 0.5 * self.duration_s)
        return float(
            weighted_rms(self.body_acceleration_mps2, 1.0 / self.scenario.dt_s, settle_s=settle)
        )

    def tyre_load_rms_rel(self, settle_s: float = 2.0) -> float:
        """RMS dynamic tyre load over the static load, after ``settle_s``."""
        f = self.dynamic_tyre_load_n[self._skip(settle_s)]
        return float(np.sqrt(np.mean(f**2))) / self.scenario.vehicle.static_tyre_load_n

    def travel_rms_m(self, settle_s: float = 2.0) -> float:
        """RMS suspension travel (m), after ``settle_s``."""
        x = self.suspension_travel_m[self._skip(settle_s)]
        return float(np.sqrt(np.mean(x**2)))

    def travel_peak_m(self, settle_s: float = 2.0) -> float:
        """Peak |suspension travel| (m), after ``settle_s``."""
        return float(np.max(np.abs(self.suspension_travel_m[self._skip(settle_s)])))

    def summary(self) -> dict[str, float]:
        """The totals of a run (the keys of the graph's summary where they exist)."""
        return {
            "mean_damper_power_w": self.mean_damper_power_w,
            "rms_damper_power_w": self.rms_damper_power_w,
            "mean_harvested_power_w": self.mean_harvested_power_w,
            "battery_energy_j": self.battery_energy_j,
            "final_soc": self.final_soc,
            "sim_time_s": self.duration_s,
            "distance_m": self.distance_m,
            "net_energy_j_per_km": self.net_energy_j_per_km,
            "mode_switches": float(self.mode_switches),
        }


def run_closed_loop(scenario: ClosedLoopScenario, kernel: Kernel = COMPILED) -> ClosedLoopResult:
    """Run the four cores in lockstep over the scenario (see the module docstring).

    Args:
        scenario: The run.
        kernel: The cores' kernels: ``compiled`` (default) or ``reference``, the
            pure-Python and numpy code they were checked against (the baseline of
            ``benchmark core``).

    Raises:
        ClosedLoopError: for an invalid scenario (the cores raise their own errors for
            values they refuse).
        KernelError: for an unknown kernel.
    """
    sc = scenario
    n = sc.samples_per_block
    speed = sc.speed_profile or SpeedProfile.constant(sc.speed_kmh / 3.6)
    spec = RoadSpec(sc.phi0_m3_per_rad, **dict(sc.road_spec_kwargs))  # type: ignore[arg-type]
    source = RoadBlockSource(spec, sc.seed, sc.dt_s, n, speed, schedule=sc.schedule)
    car = QuarterCar(sc.vehicle, sc.dt_s, sc.mechanical_damping_ns_per_m, kernel)
    controller = HarvestController(sc.controller_params(), kernel)
    chain = PowerChain(sc.chain_params(), kernel)

    blocks = sc.blocks
    total = blocks * n
    # The per-sample signals, one row each: the compiled car step hands them over as the
    # first rows of its output.
    channels = np.empty((len(_SIGNALS), total))
    modes: list[int] = []
    socs: list[float] = []
    harvested: list[float] = []
    estimates: list[tuple[float, int, bool]] = []
    limits: list[float] = []

    command = controller.initial_command()
    law = chain.law_for(command)
    soc = chain.battery_percentage
    switches = 0
    dt = sc.dt_s
    road = np.zeros((1, 5))
    for k in range(blocks):
        road = source.block(k)
        state = car.step_block(road[:, 0], law)
        rows = state.channel_rows()
        if rows is not None:
            channels[:, k * n : (k + 1) * n] = rows[: len(_SIGNALS)]
        else:
            for i, name in enumerate(_SIGNALS):
                channels[i, k * n : (k + 1) * n] = getattr(state, name)
        modes.append(command.mode)
        limits.append(law.force_limit_n)

        next_command = controller.update(
            state.time_s,
            state.body_acceleration_mps2,
            state.wheel_acceleration_mps2,
            road[:, 4],
            soc,
        )
        energy = chain.process_block(state.damper_velocity_mps, state.actuator_force_n, dt)
        soc = chain.battery_percentage
        law = chain.law_for(next_command)
        if next_command.mode is not command.mode:
            switches += 1
        command = next_command

        socs.append(soc)
        harvested.append(energy.harvested_power_w)
        est = controller.roughness
        estimates.append((est.phi0_m3_per_rad, est.class_index, est.valid))

    signals = {name: channels[i] for i, name in enumerate(_SIGNALS_OUT)}
    phi0s, classes, valid = zip(*estimates, strict=True) if estimates else ((), (), ())
    totals = chain.totals
    return ClosedLoopResult(
        scenario=sc,
        **signals,
        block_end_s=signals["time_s"][n - 1 :: n].copy(),
        mode=np.array(modes, dtype=np.int64),
        soc=np.array(socs),
        harvested_power_w=np.array(harvested),
        phi0_estimate=np.array(phi0s, dtype=np.float64),
        class_estimate=np.array(classes, dtype=np.int64),
        estimate_valid=np.array(valid, dtype=bool),
        force_limit_n=np.array(limits),
        distance_m=float(road[-1, 3]),
        battery_energy_j=float(totals.stored_j),
        energy_balance_error_j=float(totals.balance_error_j),
        mode_switches=switches,
    )


_SIGNALS = car_kernel.CHANNELS[: car_kernel.LOOP_SIGNALS]
"""The per-sample signals of a result (BlockResult fields and properties)."""
_SIGNALS_OUT = tuple("road_m" if name == "road_elevation_m" else name for name in _SIGNALS)
"""Their names in :class:`ClosedLoopResult`."""


def run_many(scenarios: Sequence[ClosedLoopScenario], workers: int = 1) -> list[ClosedLoopResult]:
    """Run scenarios, in ``workers`` processes when > 1 (results in the given order)."""
    if workers <= 1 or len(scenarios) <= 1:
        return [run_closed_loop(s) for s in scenarios]
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(workers, len(scenarios))) as pool:
        return pool.map(run_closed_loop, scenarios, chunksize=1)
