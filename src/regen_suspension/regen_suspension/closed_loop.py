"""The reference closed loop: road, car, controller and power chain in lockstep, without ROS.

The graph's four nodes are thin wrappers over the stages of their packages (the join of
their inputs and the call of their core); this loop runs the same stages, joined by the
same lockstep (:mod:`regen_graph.lockstep`), and passes every block and record through
the same CDR codec (:mod:`regen_graph.cdr`) as the graph, only without the middleware.
So it computes what the graph computes, block by block (a test holds the graph,
composed and in separate processes, to it), and its totals come from the same
:class:`~regen_graph.totals.RunTotals`. The order it amounts to::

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
block k (its initial SOC for k = 0) as ``/battery/state`` carries it (a float32). No rclpy
is imported here (a test checks it in a fresh interpreter). Everything is deterministic: a
scenario gives the same result to the bit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from boost_converter_node import config as chain_config
from boost_converter_node.params import PowerChainParams
from boost_converter_node.stage import ConverterStage, ConverterStep
from harvest_controller import config as controller_config
from harvest_controller.controller import ControllerParams, Strategy
from harvest_controller.decision import DecisionParams, Preference
from harvest_controller.roughness import RoughnessParams
from harvest_controller.stage import ControllerStage, Decision
from quarter_car_node import config as car_config
from quarter_car_node.compiled import COMPILED, Kernel
from quarter_car_node.config import CarConfig
from quarter_car_node.iso2631 import weighted_rms
from quarter_car_node.stage import CarBlock, CarStage
from quarter_car_node.vehicle import DEFAULT_MECHANICAL_DAMPING_NS_PER_M, VehicleParams
from regen_graph import cdr
from regen_graph.contract import (
    CONVERTER_CHANNELS,
    NODE_NAMES,
    ROAD_CHANNELS,
    STATE_CHANNELS,
    Block,
    Mode,
)
from regen_graph.lockstep import Timing
from regen_graph.totals import RunTotals
from road_profile_node import config as road_config
from road_profile_node.drive import RoadBlockSource, RoughnessSchedule, SpeedProfile
from road_profile_node.iso8608 import resolve_phi0
from road_profile_node.road import RoadSpec
from road_profile_node.stage import RoadStage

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

    def road_source(self) -> RoadBlockSource:
        """The road core for this scenario."""
        speed = self.speed_profile or SpeedProfile.constant(self.speed_kmh / 3.6)
        spec = RoadSpec(self.phi0_m3_per_rad, **dict(self.road_spec_kwargs))  # type: ignore[arg-type]
        t = self.timing
        return RoadBlockSource(spec, self.seed, t.dt_s, t.samples, speed, self.schedule)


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
    n, blocks = timing.samples, sc.blocks
    road = RoadStage(sc.road_source(), timing, sc.lookahead_blocks, blocks)
    car = CarStage(sc.car_config(), kernel)
    controller = ControllerStage(
        sc.controller_params(), sc.car_config(), sc.chain_params(), kernel
    )
    converter = ConverterStage(sc.chain_params(), kernel)
    totals = RunTotals(timing.block_ns * 1e-9)
    rec = _Record(blocks, n)
    queue: deque[Callable[[], None]] = deque()

    def later(
        then: Callable[[list[Any]], None], put: Callable[..., list[Any]], *args: Any
    ) -> None:
        """Deliver ``args`` to a stage's ``put`` in turn, and its outputs to ``then``."""
        queue.append(lambda: then(put(*args)))

    def pump() -> None:
        for k in road.due():
            start = timing.grid.start_ns(k)
            block = _wire_block(start, timing.dt_ns, ROAD_CHANNELS, road.send(k))
            rec.distance_m = float(block.column("distance_m")[-1])
            later(on_state, car.put_road, block)

    def on_state(computed: list[CarBlock]) -> None:
        for b in computed:
            state = _wire_block(b.start_ns, b.dt_ns, STATE_CHANNELS, b.samples)
            rec.take_state(b.k, state)
            totals.add_state(state.column("damper_power_w"), state.column("actuator_power_w"))
            later(on_decisions, controller.put_state, state)
            later(on_steps, converter.put_state, state)

    def on_decisions(decisions: list[Decision]) -> None:
        for d in decisions:
            rec.take_decision(d)
            totals.add_mode(d.command.mode.label)
            later(on_steps, converter.put_command, d.stamp_ns, d.command)

    def on_steps(steps: list[ConverterStep]) -> None:
        for s in steps:
            if s.energy is not None:
                values = s.energy.as_values()
                totals.add_converter(values[_HARVESTED])
                rec.converter[s.j - 1] = values
                soc = _wire_soc(s.battery)
                rec.soc[s.j - 1] = soc
                totals.add_soc(soc)
                later(on_decisions, controller.put_soc, s.stamp_ns, soc)
            if s.j < blocks:
                rec.force_limit_n[s.j] = s.law.force_limit_n
            if road.take_law(s.stamp_ns) is not None:
                pump()
            later(on_state, car.put_law, s.stamp_ns, s.law)

    # What the nodes publish at start: the command for block 0, the battery's first report.
    start = controller.start()
    assert start is not None
    on_decisions([start])
    later(on_decisions, controller.put_soc, 0, _wire_soc(converter.battery()))
    pump()
    while not road.done:
        if not queue:
            raise ClosedLoopError(f"the loop stalled at block {road.window.acked + 1}")
        queue.popleft()()
    totals_energy = converter.chain.totals
    return ClosedLoopResult(
        scenario=sc,
        time_s=rec.time_s,
        state=rec.state,
        block_end_s=rec.block_end_s,
        mode=rec.mode,
        soc=rec.soc,
        converter=rec.converter,
        phi0_estimate=rec.phi0,
        class_estimate=rec.classes,
        estimate_valid=rec.valid,
        force_limit_n=rec.force_limit_n,
        distance_m=rec.distance_m,
        energy_balance_error_j=float(totals_energy.balance_error_j),
        totals=totals,
    )


def _wire_block(
    start_ns: int, dt_ns: int, channels: tuple[str, ...], samples: FloatArray
) -> Block:
    """A block as a subscriber decodes it from the graph's CDR (``cdr.write_block``).

    The CDR of a block is its table of float64 (the time offsets, then the samples) copied
    byte for byte, so the table is the block decoded; building it here is exact and skips
    the bytes (``tests/unit/test_closed_loop.py`` holds it to the codec's round trip).
    """
    table = np.empty((samples.shape[0], len(channels) + 1))
    table[:, 0] = np.arange(1, samples.shape[0] + 1, dtype=np.float64) * dt_ns
    table[:, 1:] = samples
    return Block.from_table(start_ns, channels, table)


def _wire_soc(battery: cdr.BatteryReading) -> float:
    """The battery's state of charge as ``/battery/state`` carries it: a float32.

    The records of the loop (commands, laws, converter state) carry float64 values, which
    the codec passes unchanged; only the SOC is rounded on the wire.
    """
    return float(np.float32(battery.percentage))


_HARVESTED = CONVERTER_CHANNELS.index("harvested_power_w")


class _Record:
    """The per-sample and per-block arrays of a run, filled as the blocks come."""

    def __init__(self, blocks: int, samples: int) -> None:
        self.samples = samples
        self.time_s = np.empty(blocks * samples)
        self.state = np.empty((blocks * samples, len(STATE_CHANNELS)))
        self.block_end_s = np.empty(blocks)
        self.mode = np.empty(blocks, dtype=np.int64)
        self.soc = np.empty(blocks)
        self.converter = np.empty((blocks, len(CONVERTER_CHANNELS)))
        self.phi0 = np.empty(blocks)
        self.classes = np.empty(blocks, dtype=np.int64)
        self.valid = np.empty(blocks, dtype=bool)
        self.force_limit_n = np.empty(blocks)
        self.distance_m = 0.0

    def take_state(self, k: int, state: Block) -> None:
        rows = slice(k * self.samples, (k + 1) * self.samples)
        self.time_s[rows] = state.times_ns * 1e-9
        self.state[rows] = state.data
        self.block_end_s[k] = state.end_ns * 1e-9

    def take_decision(self, d: Decision) -> None:
        if d.k + 1 < self.mode.size:
            self.mode[d.k + 1] = int(d.command.mode)
        if d.estimate is not None:
            self.phi0[d.k] = d.estimate.phi0_m3_per_rad
            self.classes[d.k] = d.estimate.class_index
            self.valid[d.k] = d.estimate.valid


def run_many(scenarios: Sequence[ClosedLoopScenario], workers: int = 1) -> list[ClosedLoopResult]:
    """Run scenarios, in ``workers`` processes when > 1 (results in the given order)."""
    if workers <= 1 or len(scenarios) <= 1:
        return [run_closed_loop(s) for s in scenarios]
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(workers, len(scenarios))) as pool:
        return pool.map(run_closed_loop, scenarios, chunksize=1)
