"""The road node's parameters and its typed configuration, no rclpy.

:class:`RoadConfig` owns the defaults of the default scenario's road and timing (class C
at 60 km/h for 120 s, 1 kHz physics in blocks of 50 samples, two blocks ahead, lockstep):
the road node declares them, and the reference loop takes its defaults from here too.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from regen_graph.lockstep import (
    MAX_LOOKAHEAD_BLOCKS,
    MAX_PHYSICS_RATE_HZ,
    MAX_RECORDER_LAG_BLOCKS,
    Timing,
)
from regen_graph.parameters import ParamSpec, refusal, resolve
from road_profile_node.drive import (
    DriveError,
    RoadBlockSource,
    RoughnessSchedule,
    SpeedProfile,
    check_drive,
    speed_profile_from_lists,
)
from road_profile_node.iso8608 import CLASS_LETTERS, phi0_for_class
from road_profile_node.road import RoadSpec

TIME_MODES = ("lockstep", "paced")

_SPEC_DEFAULTS: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(RoadSpec)}


@dataclass(frozen=True)
class RoadConfig:
    """The road, the drive over it and the run's timing (the road node's parameters).

    Attributes:
        road_class: ISO 8608 class letter (used when ``phi0`` is 0).
        phi0: Φ0 at Ω0 = 1 rad/m (m³/rad); 0 uses ``road_class``.
        waviness: Waviness w of the PSD.
        omega_min: Lower end of the band (rad/m).
        omega_max: Upper end of the band (rad/m).
        d_omega: Wavenumber step of the sum of sinusoids (rad/m).
        seed: Seed of the realisation.
        speed_kmh: Constant speed (km/h), when no speed profile is given.
        speed_profile_times: Breakpoints of a piecewise-linear speed (s).
        speed_profile_kmh: Speeds at those breakpoints (km/h).
        segment_starts: Distances where the road changes class (m, the first 0).
        segment_classes: The class of each segment.
        duration: Simulated duration (s); 0 runs until stopped.
        physics_rate_hz: Physics sample rate (Hz).
        exchange_rate_hz: Blocks per simulated second (Hz).
        lookahead_blocks: Road blocks sent ahead of the loop's progress, W.
        clock_rate_hz: Rate of ``/clock`` in sim time (Hz).
        time_mode: ``lockstep`` (as fast as the loop goes) or ``paced`` (wall clock).
        rate_factor: Paced mode: sim seconds per wall second.
        shutdown_when_done: Exit once the whole duration is computed.
        recorder_lag_blocks: Blocks the road may send ahead of a recorder's progress on
            ``record/progress``, R; 0: no recorder holds the road.
    """

    road_class: str = "C"
    phi0: float = 0.0
    waviness: float = _SPEC_DEFAULTS["waviness"]
    omega_min: float = _SPEC_DEFAULTS["omega_min"]
    omega_max: float = _SPEC_DEFAULTS["omega_max"]
    d_omega: float = _SPEC_DEFAULTS["d_omega"]
    seed: int = 1
    speed_kmh: float = 60.0
    speed_profile_times: tuple[float, ...] = ()
    speed_profile_kmh: tuple[float, ...] = ()
    segment_starts: tuple[float, ...] = ()
    segment_classes: tuple[str, ...] = ()
    duration: float = 120.0
    physics_rate_hz: float = 1000.0
    exchange_rate_hz: float = 20.0
    lookahead_blocks: int = 2
    clock_rate_hz: float = 20.0
    time_mode: str = "lockstep"
    rate_factor: float = 1.0
    shutdown_when_done: bool = False
    recorder_lag_blocks: int = 0

    def __post_init__(self) -> None:
        for name in ("speed_profile_times", "speed_profile_kmh", "segment_starts"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        object.__setattr__(self, "segment_classes", tuple(str(c) for c in self.segment_classes))
        if self.time_mode not in TIME_MODES:
            raise ValueError(f"time_mode = {self.time_mode!r}: allowed are {TIME_MODES}")
        if not (math.isfinite(self.rate_factor) and self.rate_factor > 0.0):
            raise ValueError(f"rate_factor = {self.rate_factor!r} must be > 0")
        if not (math.isfinite(self.clock_rate_hz) and self.clock_rate_hz > 0.0):
            raise ValueError(f"clock_rate_hz = {self.clock_rate_hz!r} must be > 0 Hz")
        # The timing, the road, the drive and aliasing: cheap checks, no realisation.
        self.timing.blocks_in(self.duration)
        check_drive(self.spec, self.timing.dt_s, self.timing.samples, self.speed)
        self.schedule  # noqa: B018 (checked by building it)

    @property
    def timing(self) -> Timing:
        """The physics step and the blocks."""
        return Timing.from_rates(self.physics_rate_hz, self.exchange_rate_hz)

    @property
    def n_blocks(self) -> int | None:
        """Blocks of the run (None: until stopped)."""
        return self.timing.blocks_in(self.duration)

    @property
    def clock_every(self) -> int:
        """``/clock`` goes out every this many blocks."""
        return max(1, round(self.exchange_rate_hz / self.clock_rate_hz))

    @property
    def spec(self) -> RoadSpec:
        """The road's PSD (the first segment's Φ0 when the road changes class)."""
        if self.segment_classes:
            phi0 = phi0_for_class(self.segment_classes[0])
        else:
            phi0 = self.phi0 if self.phi0 > 0.0 else phi0_for_class(self.road_class)
        return RoadSpec(
            phi0=phi0,
            waviness=self.waviness,
            omega_min=self.omega_min,
            omega_max=self.omega_max,
            d_omega=self.d_omega,
        )

    @property
    def speed(self) -> SpeedProfile:
        """The speed against time."""
        return speed_profile_from_lists(
            self.speed_profile_times, self.speed_profile_kmh, self.speed_kmh
        )

    @property
    def schedule(self) -> RoughnessSchedule | None:
        """Φ0 by segment, or None for one class along the whole road."""
        if not (self.segment_starts or self.segment_classes):
            return None
        phis = tuple(phi0_for_class(c) for c in self.segment_classes)
        if len(phis) != len(self.segment_starts):
            raise DriveError(
                f"{len(self.segment_starts)} segment_starts for {len(phis)} segment_classes"
            )
        return RoughnessSchedule(self.segment_starts, phis)

    def source(self) -> RoadBlockSource:
        """The road core for this configuration (realises the road: takes a moment)."""
        t = self.timing
        return RoadBlockSource(self.spec, self.seed, t.dt_s, t.samples, self.speed, self.schedule)


_D = RoadConfig()

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "road_class",
        _D.road_class,
        "ISO 8608 class of the road (ignored when phi0 > 0)",
        choices=CLASS_LETTERS,
        read_only=True,
    ),
    ParamSpec(
        "phi0",
        _D.phi0,
        "Road roughness Φ0 at Ω0 = 1 rad/m; 0 uses road_class",
        "m³/rad",
        low=0.0,
        high=1.0,
        read_only=True,
    ),
    ParamSpec("waviness", _D.waviness, "Waviness w of the road PSD", "", 0.5, 5.0, read_only=True),
    ParamSpec(
        "omega_min",
        _D.omega_min,
        "Lower end of the road band",
        "rad/m",
        1e-4,
        10.0,
        read_only=True,
    ),
    ParamSpec(
        "omega_max",
        _D.omega_max,
        "Upper end of the road band",
        "rad/m",
        0.1,
        1000.0,
        read_only=True,
    ),
    ParamSpec(
        "d_omega",
        _D.d_omega,
        "Wavenumber step of the sum of sinusoids",
        "rad/m",
        1e-4,
        1.0,
        read_only=True,
    ),
    ParamSpec("seed", _D.seed, "Seed of the road realisation", "", 0, 2**31 - 1, read_only=True),
    ParamSpec(
        "speed_kmh",
        _D.speed_kmh,
        "Constant vehicle speed (when no speed profile is given)",
        "km/h",
        low=0.0,
        high=300.0,
        low_exclusive=True,
        read_only=True,
    ),
    ParamSpec(
        "speed_profile_times",
        [],
        "Times of the speed profile breakpoints",
        "s",
        low=0.0,
        array_type="double",
        read_only=True,
    ),
    ParamSpec(
        "speed_profile_kmh",
        [],
        "Speeds at the speed profile breakpoints",
        "km/h",
        low=0.0,
        high=300.0,
        low_exclusive=True,
        array_type="double",
        read_only=True,
    ),
    ParamSpec(
        "segment_starts",
        [],
        "Distances where the road changes class (first 0)",
        "m",
        low=0.0,
        array_type="double",
        read_only=True,
    ),
    ParamSpec(
        "segment_classes",
        [],
        "ISO 8608 class of each road segment",
        "",
        array_type="string",
        read_only=True,
    ),
    ParamSpec(
        "duration",
        _D.duration,
        "Simulated duration; 0 runs until stopped",
        "s",
        low=0.0,
        high=1e7,
        read_only=True,
    ),
    ParamSpec(
        "physics_rate_hz",
        _D.physics_rate_hz,
        "Physics sample rate of the road and the car",
        "Hz",
        low=10.0,
        high=MAX_PHYSICS_RATE_HZ,
        read_only=True,
    ),
    ParamSpec(
        "exchange_rate_hz",
        _D.exchange_rate_hz,
        "Blocks per simulated second exchanged in the loop",
        "Hz",
        low=0.1,
        high=100000.0,
        read_only=True,
    ),
    ParamSpec(
        "lookahead_blocks",
        _D.lookahead_blocks,
        "Road blocks sent ahead of the loop's progress",
        "",
        low=1,
        high=MAX_LOOKAHEAD_BLOCKS,
        read_only=True,
    ),
    ParamSpec(
        "clock_rate_hz",
        _D.clock_rate_hz,
        "Rate of /clock in sim time",
        "Hz",
        low=0.1,
        high=100000.0,
        read_only=True,
    ),
    ParamSpec(
        "time_mode",
        _D.time_mode,
        "lockstep: as fast as possible; paced: wall clock",
        choices=TIME_MODES,
    ),
    ParamSpec(
        "rate_factor",
        _D.rate_factor,
        "Paced mode: sim seconds per wall second",
        "",
        low=0.01,
        high=1000.0,
    ),
    ParamSpec(
        "shutdown_when_done", _D.shutdown_when_done, "Exit once the whole duration is computed"
    ),
    ParamSpec(
        "recorder_lag_blocks",
        _D.recorder_lag_blocks,
        "Blocks the road may send ahead of a recorder's progress on record/progress, so a "
        "recorder in another process that falls behind slows the run instead of losing "
        "messages (0: no recorder holds the road; simulate --record and record:= set it)",
        "",
        low=0,
        high=MAX_RECORDER_LAG_BLOCKS,
        read_only=True,
    ),
)


def from_params(values: Mapping[str, Any]) -> RoadConfig:
    """The configuration of a parameter set (missing names keep their defaults).

    Raises:
        ValueError: an unknown name, a value out of range, timing that does not give whole
            samples and blocks, a bad road, speed profile or schedule, an aliased road.
    """
    try:
        return RoadConfig(**resolve(PARAMS, values))
    except ValueError as exc:
        raise refusal(values, exc) from None
