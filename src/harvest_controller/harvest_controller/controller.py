"""The harvest controller: the object the node holds, one update per exchange period.

Per exchange period the node gives the controller the block of accelerometer samples
that the car produced under the command in force, the speed and the battery state of
charge; the controller

1. updates the roughness estimate (:mod:`harvest_controller.roughness`), modelling the
   car with the linear part of the command that was in force over that block;
2. decides the mode (:mod:`harvest_controller.decision`), or holds the fixed mode of a
   ``passive``/``regen``/``active`` strategy (those ignore the battery limits: they are
   for comparisons);
3. returns the command for the next period (:mod:`harvest_controller.laws`):

   * passive: the machine open (no force, no damping);
   * regenerative: the damping the machine emulates, chosen for the preference;
   * active: state-feedback gains (LQR weighted for the preference, or skyhook) and a
     force limit, the smaller of the machine's limit K·I_max and the force at which the
     machine, driving against the damper velocity σ_v the model predicts for the law on
     the estimated road, would draw the battery's current limit
     (:meth:`boost_converter_node.chain.PowerChain.battery_force_limit_n`). The converter
     applies the same limit at the velocity it measured over the last block; the
     controller's prediction lets the limit anticipate a rougher road.

The controller is deterministic: the same blocks give the same commands, bit for bit.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from boost_converter_node.chain import PowerChain
from boost_converter_node.emulation import max_emulated_damping_ns_per_m
from boost_converter_node.params import PowerChainParams
from harvest_controller.decision import DecisionParams, ModeDecider, Preference
from harvest_controller.laws import (
    design_lqr,
    harvest_damping,
    predict,
    regen_damping,
    skyhook_gains,
    weights_for,
)
from harvest_controller.plant import LinearLaw, PlantError
from harvest_controller.roughness import RoughnessEstimate, RoughnessEstimator, RoughnessParams
from quarter_car_node.vehicle import (
    DEFAULT_MECHANICAL_DAMPING_NS_PER_M,
    DEFAULT_VEHICLE,
    VehicleParams,
)
from regen_graph.contract import ACTIVE, Mode, parse_label
from regen_graph.kernels import COMPILED, Kernel, flat64
from regen_graph.wire import Command

_sum = np.add.reduce


def _valid_soc(soc: float) -> bool:
    """A state of charge :meth:`HarvestController.decide` takes: a number in [0, 1]."""
    return math.isfinite(soc) and 0.0 <= soc <= 1.0


FloatArray = npt.NDArray[np.float64]
Gains = tuple[float, float, float, float]


class ControllerError(ValueError):
    """An invalid controller parameter or input."""


class Strategy(enum.Enum):
    """How the mode is chosen: fixed (for comparisons) or by the decision table."""

    PASSIVE = "passive"
    REGEN = "regen"
    ACTIVE = "active"
    ADAPTIVE = "adaptive"

    @classmethod
    def from_label(cls, label: str | Strategy) -> Strategy:
        """Parse a strategy name.

        Raises:
            ControllerError: if it is not passive, regen, active or adaptive.
        """
        return parse_label(
            cls, label, "strategy", ControllerError, aliases={"regenerative": "regen"}
        )

    @property
    def fixed_mode(self) -> Mode | None:
        """The mode a fixed strategy holds (None for adaptive)."""
        return {
            Strategy.PASSIVE: Mode.PASSIVE,
            Strategy.REGEN: Mode.REGENERATIVE,
            Strategy.ACTIVE: Mode.ACTIVE,
        }.get(self)


@dataclass(frozen=True)
class ControllerParams:
    """Configuration of the harvest controller.

    Attributes:
        strategy: ``adaptive`` (the decision table) or a fixed mode.
        preference: The user's preference at the start.
        decision: Thresholds, hysteresis and dwell.
        roughness: Roughness estimator settings.
        vehicle: Vehicle parameters.
        mechanical_damping_ns_per_m: The mechanical damper in parallel with the machine
            (N·s/m), the car's (in the graph: from ``/suspension/vehicle``).
        dt_s: Sample interval of the accelerometer blocks, the physics time step (s).
        speed_mps: Speed assumed before the first block (s).
        chain: The power chain (machine force limit, the damping it can emulate, the
            battery's current limit), the converter's (in the graph: from
            ``/converter/chain``).
        regen_damping_ns_per_m: Damping the machine emulates in regenerative mode (N·s/m),
            for every preference; None chooses it by preference (:mod:`.laws`).
        active_law: ``lqr`` or ``skyhook``.
        skyhook_damping_ns_per_m: c_sky of the skyhook law (N·s/m).
        force_velocity_sigmas: Multiple of the predicted RMS damper velocity at which the
            battery current limit is applied (0: the coil loss alone).
        initial_mode: Mode of the adaptive strategy before the first decision.
    """

    strategy: Strategy = Strategy.ADAPTIVE
    preference: Preference = Preference.COMFORT
    decision: DecisionParams = field(default_factory=DecisionParams)
    roughness: RoughnessParams = field(default_factory=RoughnessParams)
    vehicle: VehicleParams = DEFAULT_VEHICLE
    mechanical_damping_ns_per_m: float = DEFAULT_MECHANICAL_DAMPING_NS_PER_M
    dt_s: float = 1e-3
    speed_mps: float = 60.0 / 3.6
    chain: PowerChainParams = field(default_factory=PowerChainParams)
    regen_damping_ns_per_m: float | None = None
    active_law: str = "lqr"
    skyhook_damping_ns_per_m: float = 2500.0
    force_velocity_sigmas: float = 1.0
    initial_mode: Mode = Mode.REGENERATIVE

    def __post_init__(self) -> None:
        object.__setattr__(self, "strategy", Strategy.from_label(self.strategy))
        object.__setattr__(self, "preference", Preference.from_label(self.preference))
        c = self.mechanical_damping_ns_per_m
        if not (isinstance(c, (int, float)) and math.isfinite(c) and c >= 0.0):
            raise ControllerError(f"mechanical_damping_ns_per_m must be >= 0 N·s/m, got {c!r}")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise ControllerError(f"dt_s must be > 0 s, got {self.dt_s!r}")
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0.0):
            raise ControllerError(f"speed_mps must be > 0 m/s, got {self.speed_mps!r}")
        if self.active_law not in ("lqr", "skyhook"):
            raise ControllerError(f"active_law must be lqr or skyhook, got {self.active_law!r}")
        sky = self.skyhook_damping_ns_per_m
        if not (math.isfinite(sky) and sky >= 0.0):
            raise ControllerError(f"skyhook_damping_ns_per_m must be >= 0 N·s/m, got {sky!r}")
        c_e = self.regen_damping_ns_per_m
        if c_e is not None and not (math.isfinite(c_e) and c_e >= 0.0):
            raise ControllerError(
                f"regen_damping_ns_per_m must be >= 0 N·s/m (or None: by preference), got {c_e!r}"
            )
        if not (math.isfinite(self.force_velocity_sigmas) and self.force_velocity_sigmas >= 0.0):
            raise ControllerError(
                f"force_velocity_sigmas must be >= 0, got {self.force_velocity_sigmas!r}"
            )


def linear_law_of(command: Command) -> LinearLaw:
    """The linear law a command makes the machine apply (what the car is modelled with)."""
    mode = Mode(command.mode)
    if mode is Mode.PASSIVE:
        return LinearLaw()
    if mode is Mode.REGENERATIVE:
        return LinearLaw(damping_ns_per_m=float(command.target_damping_ns_per_m))
    return LinearLaw(tuple(float(g) for g in command.gains))  # type: ignore[arg-type]


class HarvestController:
    """Roughness, state of charge and preference decide the mode and the command."""

    def __init__(self, params: ControllerParams | None = None, kernel: Kernel = COMPILED) -> None:
        """Configure the controller (designs the laws of every preference once).

        Args:
            params: The configuration.
            kernel: The roughness estimator's: ``compiled`` (default) or ``reference``.

        Raises:
            ControllerError: on inconsistent parameters.
            KernelError: for an unknown kernel.
        """
        self.params = params or ControllerParams()
        p = self.params
        self._estimator = RoughnessEstimator(
            p.vehicle, p.mechanical_damping_ns_per_m, p.dt_s, p.roughness, kernel
        )
        self._decider = ModeDecider(p.decision, p.preference, p.initial_mode)
        self._speed_mps = p.speed_mps
        self._chain = PowerChain(p.chain)  # for its limits only; it never steps here
        self._max_damping = max_emulated_damping_ns_per_m(p.chain)
        self._vd_unit: dict[tuple[Gains, float], float] = {}
        self._regen: dict[Preference, float] = {}
        self._active: dict[Preference, Gains] = {}
        for pref in Preference:
            self._regen[pref] = self._design_regen(pref)
            self._active[pref] = self._design_active(pref)
        # The passive and regenerative commands are the same object from block to block
        # (the converter then keeps its law); the linear law of the command in force.
        self._fixed_mode = p.strategy.fixed_mode
        self._commands: dict[tuple[Mode, Preference], Command] = {}
        self._command, self._base = self._command_for(self._start_mode())
        self._in_force = linear_law_of(self._command)
        self._linear_laws: dict[tuple[Mode, float, Gains], LinearLaw] = {}
        self._updates = 0

    # ---------------------------------------------------------------- design

    def _design_regen(self, preference: Preference) -> float:
        p = self.params
        if p.regen_damping_ns_per_m is not None:
            return float(min(p.regen_damping_ns_per_m, self._max_damping))
        if preference is Preference.BATTERY_SAVING:
            k = p.chain.machine.machine_constant_n_per_a
            return harvest_damping(
                p.vehicle,
                p.mechanical_damping_ns_per_m,
                self._max_damping,
                k * k / p.chain.loop_resistance_ohm,
            )
        return regen_damping(
            preference, p.vehicle, p.mechanical_damping_ns_per_m, self._max_damping
        )

    def _design_active(self, preference: Preference) -> Gains:
        p = self.params
        if p.active_law == "skyhook":
            return skyhook_gains(p.skyhook_damping_ns_per_m)
        return design_lqr(p.vehicle, p.mechanical_damping_ns_per_m, weights_for(preference)).gains

    def _start_mode(self) -> Mode:
        fixed = self.params.strategy.fixed_mode
        return fixed if fixed is not None else self._decider.mode

    # ---------------------------------------------------------------- commands

    def _damper_velocity_rms(self, gains: Gains, phi0: float) -> float:
        """Predicted RMS damper velocity (m/s) of an active law on a road of Φ0 (cached)."""
        key = (gains, round(self._speed_mps, 9))
        unit = self._vd_unit.get(key)
        if unit is None:
            p = self.params
            try:
                fig = predict(
                    p.vehicle,
                    p.mechanical_damping_ns_per_m,
                    LinearLaw(gains),
                    1.0,
                    self._speed_mps,
                    points=1500,
                )
                unit = fig.damper_velocity_rms_mps**2
            except PlantError:
                unit = 0.0
            if len(self._vd_unit) > 64:
                self._vd_unit.clear()
            self._vd_unit[key] = unit
        return math.sqrt(unit * phi0)

    def _active_force_limit(self, gains: Gains) -> float:
        p = self.params
        sigma = 0.0
        est = self._estimator.estimate
        if p.force_velocity_sigmas > 0.0 and est.phi0_m3_per_rad > 0.0:
            sigma = p.force_velocity_sigmas * self._damper_velocity_rms(gains, est.phi0_m3_per_rad)
        return min(p.chain.machine.force_limit_n, self._chain.battery_force_limit_n(sigma))

    def _command_for(self, mode: Mode) -> tuple[Command, Command]:
        """The command for a mode, and the one it is made from.

        They are the same but for an active command, made from the preference's own with
        the force limit of the block's prediction.
        """
        pref = self._decider.preference
        command = self._commands.get((mode, pref))
        if command is None:
            limit = self.params.chain.machine.force_limit_n
            if mode is Mode.PASSIVE:
                command = Command(mode, force_limit_n=limit)
            elif mode is Mode.REGENERATIVE:
                command = Command(mode, self._regen[pref], force_limit_n=limit)
            else:
                command = Command(mode, 0.0, *self._active[pref], force_limit_n=limit)
            self._commands[(mode, pref)] = command
        if mode is ACTIVE:
            return command.with_force_limit(self._active_force_limit(command.gains)), command
        return command, command

    def _set_command(self, command: Command, base: Command) -> None:
        if base is not self._base:
            # (an active command changes its force limit, not its law, from block to block)
            key = (command.mode, command.target_damping_ns_per_m, command.gains)
            law = self._linear_laws.get(key)
            if law is None:
                if len(self._linear_laws) >= 64:
                    self._linear_laws.clear()
                law = self._linear_laws[key] = linear_law_of(command)
            self._in_force = law
            self._base = base
        self._command = command

    def initial_command(self) -> Command:
        """The command for the first exchange period (before any measurement)."""
        return self._command

    @property
    def command(self) -> Command:
        """The last command returned (the one in force over the next block)."""
        return self._command

    @property
    def mode(self) -> Mode:
        """The current mode."""
        return Mode(self._command.mode)

    @property
    def preference(self) -> Preference:
        """The current preference."""
        return self._decider.preference

    @property
    def roughness(self) -> RoughnessEstimate:
        """The current roughness estimate (Φ0, class index, valid)."""
        return self._estimator.estimate

    @property
    def decider(self) -> ModeDecider:
        """The decision state (battery band, road level, switch count)."""
        return self._decider

    @property
    def max_damping_ns_per_m(self) -> float:
        """The largest damping the chain can emulate (N·s/m)."""
        return self._max_damping

    def regen_damping_ns_per_m(self, preference: Preference | str) -> float:
        """The damping emulated in regenerative mode for a preference (N·s/m)."""
        return self._regen[Preference.from_label(preference)]

    def active_gains(self, preference: Preference | str) -> Gains:
        """The active-mode gains for a preference."""
        return self._active[Preference.from_label(preference)]

    def set_preference(self, preference: Preference | str) -> None:
        """Change the preference at run time; it shapes the command from the next update."""
        self._decider.set_preference(preference)
        self.params = replace(self.params, preference=self._decider.preference)

    def update(
        self,
        block_times_s: npt.ArrayLike,
        body_acc_mps2: npt.ArrayLike,
        wheel_acc_mps2: npt.ArrayLike,
        speed_mps: float | npt.ArrayLike,
        soc: float,
    ) -> Command:
        """Take one block of measurements and return the command for the next period.

        Args:
            block_times_s: Sample times of the block (s); the decision is made at the last.
            body_acc_mps2: Body vertical acceleration samples (m/s², gravity removed).
            wheel_acc_mps2: Wheel vertical acceleration samples (m/s², gravity removed).
            speed_mps: Vehicle speed over the block (m/s), a number or per-sample values.
            soc: Battery state of charge (0-1) as last reported.

        Raises:
            ControllerError: for an empty or inconsistent block or a bad speed or SOC.
        """
        times = flat64(block_times_s)
        if times.size == 0:
            raise ControllerError("a block needs at least one sample time")
        body = np.asarray(body_acc_mps2)
        if body.size != times.size:
            raise ControllerError(f"{body.size} body samples for {times.size} sample times")
        return self.decide(float(times[-1]), body, wheel_acc_mps2, speed_mps, soc)

    def decide_block(
        self,
        time_s: float,
        body_acc_mps2: FloatArray,
        wheel_acc_mps2: FloatArray,
        speeds_mps: FloatArray,
        soc: float,
    ) -> Command:
        """:meth:`decide` on a block's 1-D float64 columns (a state block's views).

        The same decision; with the compiled estimator the block's mean speed, the
        estimator's update and the estimate's class are one kernel call. Anything that call
        refuses (and any other kernel) goes through :meth:`decide`, which raises as it does.
        """
        if _valid_soc(soc):
            estimator = self._estimator
            speed = estimator.update_speeds(
                body_acc_mps2, wheel_acc_mps2, speeds_mps, self._in_force
            )
            if speed is not None:
                self._speed_mps = speed
                return self._decided(time_s, estimator.estimate, soc)
        return self.decide(time_s, body_acc_mps2, wheel_acc_mps2, speeds_mps, soc)

    def decide(
        self,
        time_s: float,
        body_acc_mps2: npt.ArrayLike,
        wheel_acc_mps2: npt.ArrayLike,
        speed_mps: float | npt.ArrayLike,
        soc: float,
    ) -> Command:
        """:meth:`update` with the time of the decision instead of the block's sample times.

        Args:
            time_s: When the decision is made: the block's last sample time (s).
            body_acc_mps2: Body vertical acceleration samples (m/s², gravity removed).
            wheel_acc_mps2: Wheel vertical acceleration samples (m/s², as many).
            speed_mps: Vehicle speed over the block (m/s), a number or per-sample values.
            soc: Battery state of charge (0-1) as last reported.

        Raises:
            ControllerError: for a bad speed or SOC (the estimator refuses bad samples).
        """
        speeds = np.asarray(speed_mps, dtype=np.float64)
        n = speeds.size
        # np.mean is the (pairwise) sum over the count, as here (np.add.reduce without its
        # keywords: a block's speeds are 1-D, the reduction over their one axis)
        speed = (
            float(_sum(speeds if speeds.ndim == 1 else speeds.reshape(-1))) / n if n else math.nan
        )
        if not (math.isfinite(speed) and speed > 0.0):
            raise ControllerError(f"speed must be > 0 m/s, got {speed_mps!r}")
        if not _valid_soc(soc):
            raise ControllerError(f"soc must be in [0, 1], got {soc!r}")
        self._speed_mps = speed
        estimate = self._estimator.update(body_acc_mps2, wheel_acc_mps2, speed, self._in_force)
        return self._decided(time_s, estimate, soc)

    def _decided(self, time_s: float, estimate: RoughnessEstimate, soc: float) -> Command:
        """The mode and command after the block's estimate (the second half of decide)."""
        fixed = self._fixed_mode
        if fixed is None:
            mode = self._decider.update(time_s, estimate.phi0_m3_per_rad, estimate.valid, soc)
        else:
            mode = fixed
        self._set_command(*self._command_for(mode))
        self._updates += 1
        return self._command
