"""The reference closed loop: road, car, controller and power chain in lockstep, without ROS.

The graph's four nodes are thin wrappers over the stages of their packages (the join of
their inputs and the per-block step of their core); this loop runs the same stages' steps
in the order their joins hand the blocks out (:mod:`regen_graph.lockstep`), only without
the middleware. So it computes what the graph computes, block by block (a test holds the
graph, composed and in separate processes, to it), and its totals come from the same
:class:`~regen_graph.totals.RunTotals`. The order::

    cmd_0 = controller.initial_command();  law_0 = chain.law_for(cmd_0)
    for each block k = 0, 1, ...:
        road_k  = RoadBlockSource.block(k)                 (s = ∫v dt at the physics dt;
                                                            without the slope, unused)
        state_k = car.step_block(road_k elevation, law_k)
        cmd_k+1 = controller.update(state_k times, body and wheel accelerations,
                                    speed of road_k, SOC after block k − 1)
        energy_k = chain.process_block(state_k damper velocity, actuator force, dt)
                                                          (the battery is now after block k)
        law_k+1 = chain.law_for(cmd_k+1)

The joins are what a node needs to put messages that arrive in any order back into block
order and to refuse what does not fit the grid; the loop makes its blocks in that order
on its own grid, so it hands each stage's ``step`` its inputs itself (the joins would hand
the same inputs over, a test of the lockstep holds them to any delivery order). The road's
send window only paces the graph: the road's block k is the same whenever it is made.

What travels is what the graph's codec (:mod:`regen_graph.cdr`) would deliver, without
the bytes: a block's CDR is its table of float64 copied byte for byte and its stamp is on
the block grid, so each stage gets the samples as they are with the block's stamp; the
records (commands, laws, converter state) carry float64 values, which the codec passes
unchanged; the SOC the controller sees at block k is the one the battery reported at the
start of block k (its initial SOC for k = 0) as ``/battery/state`` carries it (a float32).
The car writes each block straight into the run's state table, where the controller and
the converter read it (no copies). What the nodes check on what arrives (spacing, size and
span on the grid; the finiteness the decoder checks) the loop's own blocks cannot fail.

No rclpy is imported here (a test checks it in a fresh interpreter). Everything is
deterministic: a scenario gives the same result to the bit.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from boost_converter_node import config as chain_config
from boost_converter_node.params import PowerChainParams
from boost_converter_node.stage import ConverterStage
from harvest_controller import config as controller_config
from harvest_controller.controller import ControllerParams, Strategy
from harvest_controller.decision import DecisionParams, Preference
from harvest_controller.roughness import RoughnessParams
from harvest_controller.stage import ControllerStage, Decision
from quarter_car_node import config as car_config
from quarter_car_node.config import CarConfig
from quarter_car_node.iso2631 import weighted_rms
from quarter_car_node.stage import CarStage
from quarter_car_node.vehicle import DEFAULT_MECHANICAL_DAMPING_NS_PER_M, VehicleParams
from regen_graph import cdr
from regen_graph.contract import (
    CONVERTER_CHANNELS,
    NODE_NAMES,
    STATE_CHANNELS,
    Mode,
)
from regen_graph.kernels import COMPILED, Kernel
from regen_graph.lockstep import SendWindow, Timing, TimingError
from regen_graph.totals import RunTotals
from road_profile_node import config as road_config
from road_profile_node.drive import RoadBlockSource, RoughnessSchedule, SpeedProfile
from road_profile_node.iso8608 import resolve_phi0
from road_profile_node.road import RoadSpec

FloatArray = npt.NDArray[np.float64]

_ROAD = road_config.RoadConfig()
_CONTROLLER = ControllerParams()


class ClosedLoopError(ValueError):
    """An invalid closed-loop scenario."""


@dataclass(frozen=True)
class ClosedLoopScenario:
    """One run of the closed loop; the defaults are the nodes' own (the default scenario).

    Attributes:
        road_class: ISO 8608 class letter (A-H), or None when ``phi0`` is given.
        phi0: Φ0 (m³/rad), or None when ``road_class`` is given.
        seed: Road realisation seed.
        speed_kmh: Constant vehicle speed (km/h), unless ``speed_profile`` is given.
        duration_s: Simulated time (s), in whole blocks (the last may end after it).
        dt_s: Physics time step (s), a whole number of ns.
        samples_per_block: Physics samples per exchange block.
        lookahead_blocks: Road blocks sent ahead of the loop's progress.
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

    road_class: str | None = _ROAD.road_class
    phi0: float | None = None
    seed: int = _ROAD.seed
    speed_kmh: float = _ROAD.speed_kmh
    duration_s: float = _ROAD.duration
    dt_s: float = _ROAD.timing.dt_s
    samples_per_block: int = _ROAD.timing.samples
    lookahead_blocks: int = _ROAD.lookahead_blocks
    strategy: str = _CONTROLLER.strategy.value
    preference: str = _CONTROLLER.preference.value
    schedule: RoughnessSchedule | None = None
    speed_profile: SpeedProfile | None = None
    vehicle: VehicleParams = CarConfig().vehicle
    mechanical_damping_ns_per_m: float = DEFAULT_MECHANICAL_DAMPING_NS_PER_M
    chain: PowerChainParams = field(default_factory=PowerChainParams)
    initial_soc: float | None = None
    decision: DecisionParams = field(default_factory=DecisionParams)
    roughness: RoughnessParams = field(default_factory=RoughnessParams)
    active_law: str = _CONTROLLER.active_law
    skyhook_damping_ns_per_m: float = _CONTROLLER.skyhook_damping_ns_per_m
    regen_damping_ns_per_m: float | None = _CONTROLLER.regen_damping_ns_per_m
    road_spec_kwargs: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        resolve_phi0(self.road_class if self.phi0 is None else None, self.phi0)
        Strategy.from_label(self.strategy)
        Preference.from_label(self.preference)
        if not (math.isfinite(self.speed_kmh) and self.speed_kmh > 0.0):
            raise ClosedLoopError(f"speed_kmh must be > 0 km/h, got {self.speed_kmh!r}")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise ClosedLoopError(f"dt_s must be > 0 s, got {self.dt_s!r}")
        if abs(self.dt_s * 1e9 - round(self.dt_s * 1e9)) > 1e-6:
            raise ClosedLoopError(f"dt_s must be a whole number of ns, got {self.dt_s!r}")
        if not (isinstance(self.samples_per_block, int) and self.samples_per_block >= 1):
            raise ClosedLoopError(
                f"samples_per_block must be an integer >= 1, got {self.samples_per_block!r}"
            )
        block = self.samples_per_block * self.dt_s
        if not (math.isfinite(self.duration_s) and self.duration_s >= block):
            raise ClosedLoopError(
                f"duration_s must cover at least one block ({block:g} s), got {self.duration_s!r}"
            )
        try:  # (the road node's window; it paces the graph, the loop's results not)
            SendWindow(self.lookahead_blocks)
        except TimingError as exc:
            raise ClosedLoopError(str(exc)) from None
        if self.initial_soc is not None and not (0.0 <= self.initial_soc <= 1.0):
            raise ClosedLoopError(f"initial_soc must be in [0, 1], got {self.initial_soc!r}")
        # What the nodes check at their first block: the car at the physics step, the car
        # and the chain together.
        car = self.car_config()
        car_config.check_timing(car, self.timing)
        controller_config.check_plant(car, self.chain_params(), self.roughness, self.timing)

    @property
    def phi0_m3_per_rad(self) -> float:
        """Φ0 of the road (m³/rad)."""
        return resolve_phi0(self.road_class if self.phi0 is None else None, self.phi0)

    @property
    def timing(self) -> Timing:
        """The physics step and the blocks."""
        return Timing(round(self.dt_s * 1e9), self.samples_per_block)

    @property
    def blocks(self) -> int:
        """Number of exchange blocks (as the road node counts them)."""
        n = self.timing.blocks_in(self.duration_s)
        assert n is not None  # at least one block (checked)
        return n

    def chain_params(self) -> PowerChainParams:
        """The chain with the scenario's initial SOC."""
        if self.initial_soc is None:
            return self.chain
        battery = replace(self.chain.battery, initial_soc=self.initial_soc)
        return self.chain.replace(battery=battery)

    def car_config(self) -> CarConfig:
        """The car's configuration for this scenario."""
        return CarConfig(self.vehicle, self.mechanical_damping_ns_per_m)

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

    def road_source(self, *, slope: bool = True) -> RoadBlockSource:
        """The road core for this scenario (``slope``: see :class:`RoadBlockSource`)."""
        speed = self.speed_profile or SpeedProfile.constant(self.speed_kmh / 3.6)
        spec = RoadSpec(self.phi0_m3_per_rad, **dict(self.road_spec_kwargs))  # type: ignore[arg-type]
        t = self.timing
        return RoadBlockSource(
            spec, self.seed, t.dt_s, t.samples, speed, self.schedule, slope=slope
        )


@dataclass(frozen=True)
class NodeConfigs:
    """The configurations of the four nodes of one set of parameters."""

    road: road_config.RoadConfig
    car: CarConfig
    controller: ControllerParams
    chain: PowerChainParams


def node_configs(params: Mapping[str, Mapping[str, Any]]) -> NodeConfigs:
    """Every node's configuration of these parameters ({node name: {name: value}}), checked.

    Each node's parameters go through its package's own ``from_params`` (the defaults of
    a missing name are the node's); then what the nodes check at their first block: the
    car at the road's physics step and blocks, the car and the chain together. So a set
    the graph cannot run is refused before anything starts.

    Raises:
        ClosedLoopError: an unknown node, or the node(s) and the reason they refuse it.
    """
    unknown = sorted(set(params) - set(NODE_NAMES))
    if unknown:
        raise ClosedLoopError(f"no node named {', '.join(unknown)} in the graph")
    built: dict[str, Any] = {}
    for node, module in zip(
        NODE_NAMES, (road_config, car_config, controller_config, chain_config), strict=True
    ):
        try:
            built[node] = module.from_params(params.get(node, {}))
        except (ValueError, TypeError) as exc:  # TypeError: a value of another type
            raise ClosedLoopError(f"{node}: {exc}") from None
    road, car = built["road_profile_node"], built["quarter_car_node"]
    ctl, chain = built["harvest_controller"], built["boost_converter_node"]
    try:
        car_config.check_timing(car, road.timing)
    except ValueError as exc:
        raise ClosedLoopError(f"quarter_car_node: {exc}") from None
    try:
        controller_config.check_plant(car, chain, ctl.roughness, road.timing)
    except ValueError as exc:
        raise ClosedLoopError(f"quarter_car_node and boost_converter_node: {exc}") from None
    return NodeConfigs(road, car, ctl, chain)


def scenario_from_params(params: Mapping[str, Mapping[str, Any]]) -> ClosedLoopScenario:
    """The scenario the graph runs with these node parameters ({node name: {name: value}}).

    The reference loop runs what the nodes would (:func:`node_configs`).

    Raises:
        ValueError: an unknown node or parameter, or a value a node would refuse.
    """
    c = node_configs(params)
    road, car, ctl, chain = c.road, c.car, c.controller, c.chain
    spec = road.spec
    if road.n_blocks is None:
        raise ClosedLoopError("the reference loop needs a finite duration (duration > 0)")
    return ClosedLoopScenario(
        road_class=None,
        phi0=spec.phi0,
        seed=road.seed,
        duration_s=road.duration,
        dt_s=road.timing.dt_s,
        samples_per_block=road.timing.samples,
        lookahead_blocks=road.lookahead_blocks,
        strategy=ctl.strategy.value,
        preference=ctl.preference.value,
        schedule=road.schedule,
        speed_profile=road.speed,
        vehicle=car.vehicle,
        mechanical_damping_ns_per_m=car.mechanical_damping_ns_per_m,
        chain=chain,
        decision=ctl.decision,
        roughness=ctl.roughness,
        active_law=ctl.active_law,
        skyhook_damping_ns_per_m=ctl.skyhook_damping_ns_per_m,
        regen_damping_ns_per_m=ctl.regen_damping_ns_per_m,
        road_spec_kwargs=tuple(
            (name, getattr(spec, name))
            for name in ("waviness", "omega_min", "omega_max", "d_omega")
        ),
    )


class _Channel:
    """A result's view of one channel of its per-sample state (or per-block converter) table."""

    def __init__(self, channel: str, doc: str, table: str = "state") -> None:
        self.table = table
        self.index = (STATE_CHANNELS if table == "state" else CONVERTER_CHANNELS).index(channel)
        self.__doc__ = doc

    def __get__(self, result: Any, owner: type | None = None) -> FloatArray:
        column: FloatArray = getattr(result, self.table)[:, self.index]
        return column


@dataclass(frozen=True)
class ClosedLoopResult:
    """Per-sample signals, per-block records and totals of a closed-loop run.

    Per sample (N = blocks × samples_per_block): ``time_s`` and ``state`` (N ×
    ``STATE_CHANNELS``, what ``/suspension/state`` carries), with views of its channels:
    ``road_m``, ``body_acceleration_mps2``, ``wheel_acceleration_mps2``,
    ``suspension_travel_m``, ``dynamic_tyre_load_n``, ``damper_velocity_mps``,
    ``actuator_force_n``, ``damper_power_w`` (mechanical damper and machine, absorbed
    from the motion), ``actuator_power_w`` (F_act·v_d, > 0 the machine absorbs).

    Per block: ``block_end_s``, ``mode`` (in force over the block, codes of
    :class:`~regen_graph.contract.Mode`), ``soc`` (after the block, as
    ``/battery/state`` reports it), ``converter`` (blocks × ``CONVERTER_CHANNELS``, what
    ``/converter/state`` carries; ``harvested_power_w`` its block mean into the
    battery's OCV, < 0 when driving), ``phi0_estimate`` / ``class_estimate`` /
    ``estimate_valid`` (after the block), ``force_limit_n`` (of the law in force).
    """

    scenario: ClosedLoopScenario
    time_s: FloatArray
    state: FloatArray
    block_end_s: FloatArray
    mode: npt.NDArray[np.int64]
    soc: FloatArray
    converter: FloatArray
    phi0_estimate: FloatArray
    class_estimate: npt.NDArray[np.int64]
    estimate_valid: npt.NDArray[np.bool_]
    force_limit_n: FloatArray
    distance_m: float
    energy_balance_error_j: float
    totals: RunTotals

    road_m = _Channel("road_elevation_m", "Road elevation under the wheel (m).")
    body_acceleration_mps2 = _Channel("body_acceleration_mps2", "Body acceleration (m/s²).")
    wheel_acceleration_mps2 = _Channel("wheel_acceleration_mps2", "Wheel acceleration (m/s²).")
    suspension_travel_m = _Channel("suspension_travel_m", "y1 − y2 (m).")
    dynamic_tyre_load_n = _Channel("dynamic_tyre_load_n", "k2·(y2 − y0) + c2·(ẏ2 − ẏ0) (N).")
    damper_velocity_mps = _Channel("damper_velocity_mps", "ẏ2 − ẏ1 (m/s).")
    actuator_force_n = _Channel("actuator_force_n", "F_act (N).")
    damper_power_w = _Channel(
        "damper_power_w", "Absorbed by the mechanical damper and machine (W)."
    )
    actuator_power_w = _Channel("actuator_power_w", "F_act·v_d (W).")
    harvested_power_w = _Channel(
        "harvested_power_w", "Block means of the power into the battery's OCV (W).", "converter"
    )

    # ---------------------------------------------------------------- totals

    @property
    def duration_s(self) -> float:
        """Simulated time (s)."""
        return float(self.block_end_s[-1])

    @property
    def mean_damper_power_w(self) -> float:
        """Mean power absorbed by the mechanical damper and the machine (W)."""
        return self.totals.mean_damper_power_w

    @property
    def rms_damper_power_w(self) -> float:
        """RMS of the damper power (W)."""
        return self.totals.rms_damper_power_w

    @property
    def mean_actuator_power_w(self) -> float:
        """Mean F_act·v_d (W)."""
        return self.totals.mean_actuator_power_w

    @property
    def battery_energy_j(self) -> float:
        """Energy into the battery's OCV (J, < 0: drawn from it)."""
        return self.totals.battery_energy_j

    @property
    def mean_harvested_power_w(self) -> float:
        """Mean power into the battery's OCV (W, < 0: drawn from it)."""
        return self.totals.mean_harvested_power_w

    @property
    def final_soc(self) -> float:
        """State of charge at the end."""
        return self.totals.final_soc

    @property
    def mode_switches(self) -> int:
        """Mode changes, the command for the block after the run included."""
        return self.totals.mode_changes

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

    def summary(self) -> dict[str, Any]:
        """The totals of a run under the graph's summary keys, and the distance driven."""
        return {
            **self.totals.as_dict(),
            "distance_m": self.distance_m,
            "net_energy_j_per_km": self.net_energy_j_per_km,
        }


def run_closed_loop(scenario: ClosedLoopScenario, kernel: Kernel = COMPILED) -> ClosedLoopResult:
    """Run the four stages in lockstep over the scenario (see the module docstring).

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
    timing = sc.timing
    n, blocks, block_ns, dt_ns = timing.samples, sc.blocks, timing.block_ns, timing.dt_ns
    state = np.empty((blocks * n, len(STATE_CHANNELS)))
    # (the car takes the elevation and the speed of the road node's blocks: the same
    # numbers to the bit without the slope, which is half the road's transforms)
    source = sc.road_source(slope=False)
    # The car writes each block into the run's state table; the controller and the
    # converter read it there (views, no copies).
    car = CarStage(sc.car_config(), kernel, timing, out=state)
    controller = ControllerStage(
        sc.controller_params(), sc.car_config(), sc.chain_params(), kernel, timing
    )
    converter = ConverterStage(sc.chain_params(), kernel, timing)
    totals = RunTotals(block_ns * 1e-9)
    damper_power, actuator_power = _DAMPER_POWER, _ACTUATOR_POWER
    elevation, speed = (source.channels.index(c) for c in ("elevation_m", "speed_mps"))
    # The per-block records, in block order (made arrays at the end): flat lists of
    # numbers, so that no container per block lives through the run (a run's worth of
    # them made the garbage collector sweep the whole heap every few runs).
    modes: list[int] = []  # of the command in force over block 0, 1, ... (one too many)
    phi0s: list[float] = []  # the estimate after block 0, 1, ...
    classes: list[int] = []
    valid: list[bool] = []
    records: list[float] = []  # the converter's, of block 0, 1, ... one after the other
    socs: list[float] = []  # after block 0, 1, ...
    limits: list[float] = []  # of the law for block 0, 1, ... (one too many)

    def on_decision(d: Decision) -> None:
        mode = d.command.mode
        if not modes or mode != modes[-1]:  # (RunTotals.add_mode counts changes only)
            totals.add_mode(mode.label)
        modes.append(int(mode))
        est = d.estimate
        if est is not None:
            phi0s.append(est.phi0_m3_per_rad)
            classes.append(est.class_index)
            valid.append(est.valid)

    # What the nodes publish at start: the command for block 0, law 0 from it and the
    # battery's first report (the SOC the controller decides block 0 with).
    start = controller.start()
    assert start is not None
    on_decision(start)
    step = converter.step(0, start.command, None)
    law = step.law
    limits.append(law.force_limit_n)
    soc = _wire_soc(converter.battery())
    for k in range(blocks):
        road = source.block(k)
        b = car.step(k, road[:, elevation], road[:, speed], law)
        samples = b.samples
        # RunTotals.add_state, with the sums the car's kernel took as numpy does
        power = samples[:, damper_power]
        sums = b.sums
        # (ndarray.dot is np.dot without its dispatch: the same BLAS call)
        totals.add_state_sums(
            sums.item(damper_power), float(power.dot(power)), sums.item(actuator_power), n
        )
        decision = controller.step(k, samples, soc)
        on_decision(decision)
        step = converter.step(k + 1, decision.command, (samples, dt_ns))
        assert step.energy is not None
        values = step.energy.as_values()
        totals.add_converter(values[_HARVESTED])
        records.extend(values)
        soc = _wire_soc(step.battery)
        socs.append(soc)
        law = step.law
        limits.append(law.force_limit_n)
    if blocks:  # (the last SOC reported: RunTotals keeps no other)
        totals.add_soc(soc)
    assert len(phi0s) == blocks and len(modes) == len(limits) == blocks + 1
    times_s = _sample_times_ns(timing.dt_ns, 0, blocks * n)
    times_s *= 1e-9
    return ClosedLoopResult(
        scenario=sc,
        time_s=times_s,
        state=state,
        block_end_s=times_s[n - 1 :: n].copy(),
        mode=np.array(modes[:blocks], dtype=np.int64),
        soc=np.array(socs),
        converter=np.array(records).reshape(blocks, len(CONVERTER_CHANNELS)),
        phi0_estimate=np.array(phi0s, dtype=np.float64),
        class_estimate=np.array(classes, dtype=np.int64),
        estimate_valid=np.array(valid, dtype=bool),
        force_limit_n=np.array(limits[:blocks]),
        distance_m=float(road[-1, source.channels.index("distance_m")]),
        energy_balance_error_j=float(converter.chain.totals.balance_error_j),
        totals=totals,
    )


def _sample_times_ns(dt_ns: int, first: int, count: int) -> FloatArray:
    """The times (ns) of samples first + 1 … first + count of a run, as a block carries them.

    A block starting at sample s holds the times t_s + (i + 1)·dt, i < N (its stamp plus
    the offsets its table carries, :func:`regen_graph.cdr.write_block`): sample s + i + 1
    of the run at (s + i + 1)·dt. As float64, which holds these whole numbers exactly
    (below 2⁵³ ns, 104 days), so that the seconds are ``times_ns * 1e-9`` of the integers.
    """
    times = np.arange(first + 1, first + count + 1, dtype=np.float64)
    times *= dt_ns
    return times


def _wire_soc(battery: cdr.BatteryReading) -> float:
    """The battery's state of charge as ``/battery/state`` carries it: a float32.

    The records of the loop (commands, laws, converter state) carry float64 values, which
    the codec passes unchanged; only the SOC is rounded on the wire.
    """
    # (struct rounds to float32 as numpy does, in a third of the time; a SOC never
    # overflows a float32)
    soc: float = _FLOAT32.unpack(_FLOAT32.pack(battery.percentage))[0]
    return soc


_FLOAT32 = struct.Struct("<f")


_HARVESTED = CONVERTER_CHANNELS.index("harvested_power_w")
_DAMPER_POWER = STATE_CHANNELS.index("damper_power_w")
_ACTUATOR_POWER = STATE_CHANNELS.index("actuator_power_w")
