"""The road under a moving wheel, block by block: speed profile and roughness schedule.

Pure core of the road node (no rclpy). The node and the reference closed loop both
draw their blocks from :class:`RoadBlockSource`, so they see the same road to the bit.

The vehicle speed is constant or piecewise linear in time; the distance s = ∫ v dt is
integrated exactly (trapezoid on a piecewise-linear v). The roughness may change along
the road: the profile is one realisation of unit spectral shape scaled by
a(s) = sqrt(Φ0(s) / Φ0_ref), where Φ0(s) steps between segments through a raised-cosine
transition of ``transition_m`` metres (its spectrum is that of each segment away from
the transitions).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from regen_graph.contract import ROAD_CHANNELS
from road_profile_node.road import (
    RoadParameterError,
    RoadRealisation,
    RoadSpec,
    RoadTrack,
    check_sampling,
)

FloatArray = npt.NDArray[np.float64]

DRIVE_CHANNELS: tuple[str, ...] = ("elevation_m", "distance_m", "speed_mps")
"""The columns of a :class:`RoadBlockSource` made without the slope: what the car and the
reference closed loop use of a road block (``ROAD_CHANNELS`` less the slope and the
elevation rate, which the road node publishes)."""

CHUNK_S: float = 30.0
"""Simulated time whose road samples are computed at once (s): one chirp-z transform per
chunk. Its FFT has about K + M points (K sinusoids, M samples), so its cost per sample falls
as the chunk grows, until the transform's arrays outgrow the processor's cache: at
K = 10⁴ and 1 kHz, 20 s cost about a seventh per sample of what 1 s did, 30 s (a
4·10⁴-point FFT of two rows, 1.3 MB an array) a sixth less again, and 60 s more than
30 s did (its 2.2 MB arrays no longer fit a 4 MB L2 cache beside their output)."""


class DriveError(ValueError):
    """An invalid speed profile, roughness schedule or block layout."""


@dataclass(frozen=True)
class SpeedProfile:
    """Vehicle speed against time: piecewise linear through (times_s, speeds_mps).

    Constant before the first and after the last breakpoint. One point is a constant
    speed.
    """

    times_s: tuple[float, ...]
    speeds_mps: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.times_s) != len(self.speeds_mps) or not self.times_s:
            raise DriveError(
                f"speed profile needs as many times as speeds (≥ 1), got "
                f"{len(self.times_s)} times and {len(self.speeds_mps)} speeds"
            )
        if any(b <= a for a, b in zip(self.times_s, self.times_s[1:], strict=False)):
            raise DriveError(f"speed profile times must increase, got {list(self.times_s)}")
        for v in self.speeds_mps:
            if not (math.isfinite(v) and v > 0.0):
                raise DriveError(f"speed must be > 0 m/s, got {v!r}")

    @classmethod
    def constant(cls, speed_mps: float) -> SpeedProfile:
        """A constant speed (m/s)."""
        return cls((0.0,), (float(speed_mps),))

    def speed(self, t_s: npt.ArrayLike) -> FloatArray:
        """Speed (m/s) at times t (s)."""
        return np.interp(np.asarray(t_s, dtype=np.float64), self.times_s, self.speeds_mps)

    def distance(self, t_s: npt.ArrayLike) -> FloatArray:
        """Distance (m) travelled from t = 0 to t (exact for the piecewise-linear speed)."""
        t = np.asarray(t_s, dtype=np.float64)
        if len(self.times_s) == 1:
            # The trapezoid below at one speed v: 0 + (t − 0)·0.5·(v + v), which is t·v to
            # the bit (the halving and the doubling are exact).
            return t * self.speeds_mps[0]
        knots = np.array(self.times_s, dtype=np.float64)
        v = np.array(self.speeds_mps, dtype=np.float64)
        # Breakpoints with t = 0 prepended; distance at each knot by the trapezoid rule.
        kt = np.concatenate(([0.0], knots[knots > 0.0]))
        kv = np.interp(kt, knots, v)
        ks = np.concatenate(([0.0], np.cumsum(np.diff(kt) * 0.5 * (kv[1:] + kv[:-1]))))
        idx = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 1)
        t0 = kt[idx]
        v0 = kv[idx]
        vt = np.interp(t, knots, v)
        return ks[idx] + (t - t0) * 0.5 * (v0 + vt)


@dataclass(frozen=True)
class RoughnessSchedule:
    """Φ0 by road segment: segment i starts at ``starts_m[i]`` (the first at 0)."""

    starts_m: tuple[float, ...]
    phi0s: tuple[float, ...]
    transition_m: float = 5.0

    def __post_init__(self) -> None:
        if len(self.starts_m) != len(self.phi0s) or not self.starts_m:
            raise DriveError("roughness schedule needs as many segment starts as Φ0 values")
        if self.starts_m[0] != 0.0:
            raise DriveError(f"the first road segment must start at 0 m, got {self.starts_m[0]}")
        if any(b <= a for a, b in zip(self.starts_m, self.starts_m[1:], strict=False)):
            raise DriveError(f"segment starts must increase, got {list(self.starts_m)}")
        for p in self.phi0s:
            if not (math.isfinite(p) and p > 0.0):
                raise DriveError(f"phi0 must be > 0 m³/rad, got {p!r}")
        if not (self.transition_m > 0.0):
            raise DriveError(f"transition_m must be > 0 m, got {self.transition_m!r}")

    @classmethod
    def uniform(cls, phi0: float) -> RoughnessSchedule:
        """One Φ0 along the whole road."""
        return cls((0.0,), (float(phi0),))

    def scale(self, s_m: FloatArray, phi0_ref: float) -> tuple[FloatArray, FloatArray]:
        """Amplitude factor a(s) and its derivative da/ds (1/m)."""
        amp = np.sqrt(np.asarray(self.phi0s) / phi0_ref)
        a = np.full_like(s_m, amp[0])
        da = np.zeros_like(s_m)
        half = 0.5 * self.transition_m
        for i in range(1, len(amp)):
            x = np.clip((s_m - (self.starts_m[i] - half)) / self.transition_m, 0.0, 1.0)
            w = 0.5 - 0.5 * np.cos(math.pi * x)
            dw = np.where((x > 0.0) & (x < 1.0), 0.5 * math.pi * np.sin(math.pi * x), 0.0)
            a = a + (amp[i] - amp[i - 1]) * w
            da = da + (amp[i] - amp[i - 1]) * dw / self.transition_m
        return a, da

    def phi0_at(self, s_m: float) -> float:
        """Φ0 (m³/rad) of the segment that contains s (m)."""
        i = int(np.searchsorted(self.starts_m, s_m, side="right")) - 1
        return self.phi0s[max(i, 0)]


def check_drive(spec: RoadSpec, dt_s: float, samples_per_block: int, speed: SpeedProfile) -> None:
    """Check that a road can be driven at this step and speed, without realising it.

    Sampled in time at dt while moving at up to v_max, the road is sampled in space every
    v_max·dt: that must resolve the band, or the wheel sees an aliased road.

    Raises:
        DriveError: a step that is not > 0, no sample per block, or an aliased road.
    """
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise DriveError(f"physics time step must be > 0 s, got {dt_s!r}")
    if samples_per_block < 1:
        raise DriveError(f"samples per block must be ≥ 1, got {samples_per_block}")
    v_max = max(speed.speeds_mps)
    try:
        check_sampling(spec, 1.0 / (v_max * dt_s))
    except RoadParameterError as exc:
        raise DriveError(
            f"at {3.6 * v_max:g} km/h and a {dt_s * 1e3:g} ms physics step the road "
            f"is sampled every {v_max * dt_s * 1e3:.3g} mm and aliases: raise the "
            f"physics rate above {v_max * spec.omega_max / math.pi:.0f} Hz or lower "
            f"omega_max ({exc})"
        ) from exc


class RoadBlockSource:
    """The road samples of each exchange block, at the physics time step.

    Block k covers (t_k, t_k + N·dt] with t_k = k·N·dt; its samples are the
    ``ROAD_CHANNELS``: elevation, elevation rate, slope, distance, speed; or, made
    with ``slope=False``, the :data:`DRIVE_CHANNELS` (elevation, distance, speed): the
    same elevations to the bit, for half the transforms (at a constant speed the slope is
    a second chirp-z transform as costly as the elevation's). ``channels`` names the
    columns.
    """

    def __init__(
        self,
        spec: RoadSpec,
        seed: int,
        dt_s: float,
        samples_per_block: int,
        speed: SpeedProfile,
        schedule: RoughnessSchedule | None = None,
        *,
        slope: bool = True,
    ) -> None:
        """Build the source.

        Args:
            spec: Road PSD; its Φ0 is the reference of the schedule.
            seed: Realisation seed.
            dt_s: Physics time step (s).
            samples_per_block: Samples per block N.
            speed: Speed profile.
            schedule: Roughness by segment (default: spec.phi0 everywhere).
            slope: Compute the slope and the elevation rate (``ROAD_CHANNELS``); without
                them the blocks hold the ``DRIVE_CHANNELS``.
        """
        check_drive(spec, dt_s, samples_per_block, speed)
        self.spec = spec
        self.dt_s = float(dt_s)
        self.n = int(samples_per_block)
        self.speed = speed
        self.schedule = schedule or RoughnessSchedule.uniform(spec.phi0)
        self.slope = bool(slope)
        self.channels = ROAD_CHANNELS if self.slope else DRIVE_CHANNELS
        self.track = RoadTrack(RoadRealisation(spec, seed))
        # Blocks are computed a chunk (about CHUNK_S) at a time: one chirp-z transform per
        # chunk instead of one per block.
        self.chunk_blocks = max(1, round(CHUNK_S / (self.n * self.dt_s)))
        # At a constant speed every chunk is the same uniform grid in distance: one
        # chirp-z plan serves them all (the spacing taken from each chunk's end points
        # differed in its last bits from chunk to chunk, and each spacing made a plan).
        self._spacing_m = speed.speeds_mps[0] * self.dt_s if len(speed.speeds_mps) == 1 else None
        self._chunk_index = -1
        self._chunk: FloatArray = np.empty((0, len(self.channels)))

    def times(self, k: int) -> FloatArray:
        """Sample times (s) of block k."""
        return (k * self.n + np.arange(1, self.n + 1, dtype=np.float64)) * self.dt_s

    def block(self, k: int) -> FloatArray:
        """Samples of block k, shape (N, len(``channels``)), columns as ``channels``.

        A view into the chunk the block lies in (not to be written: the next blocks of the
        chunk come from it).
        """
        c, i = divmod(k, self.chunk_blocks)
        if c != self._chunk_index:
            self._chunk = self._samples(c * self.chunk_blocks, self.chunk_blocks)
            self._chunk_index = c
        # (a view: each chunk is a new array, never written after it is made)
        return self._chunk[i * self.n : (i + 1) * self.n]

    def _samples(self, k0: int, n_blocks: int) -> FloatArray:
        t = (k0 * self.n + np.arange(1, n_blocks * self.n + 1, dtype=np.float64)) * self.dt_s
        s = self.speed.distance(t)
        v = self.speed.speed(t)
        realisation = self.track.realisation
        ds = self._spacing_m
        # One segment of the spec's own Φ0: a = 1 and da/ds = 0 exactly, so a·z is z and
        # a·dz + da·z is dz (up to the sign of a zero).
        one_segment = self.schedule.phi0s == (self.spec.phi0,)
        if not self.slope:
            if ds is not None:  # (its own transform: the numbers of the batched one)
                z = realisation.elevation_uniform(float(s[0]), ds, s.size)
            else:
                # (the direct sum's matrix product takes both rows either way: the
                # elevation of a product of one row could differ in its last bits)
                z = self.track.sample(s)[0]
            elevation = z if one_segment else self.schedule.scale(s, self.spec.phi0)[0] * z
            return np.column_stack((elevation, s, v))
        if ds is not None:
            z, dz = realisation.elevation_and_slope_uniform(float(s[0]), ds, s.size)
        else:
            z, dz = self.track.sample(s)
        if one_segment:
            elevation, slope = z, dz
        else:
            a, da = self.schedule.scale(s, self.spec.phi0)
            elevation = a * z
            slope = a * dz + da * z
        return np.column_stack((elevation, v * slope, slope, s, v))


def speed_profile_from_lists(
    times_s: Sequence[float], speeds_kmh: Sequence[float], constant_kmh: float
) -> SpeedProfile:
    """A speed profile from parameter lists (km/h), or a constant when the lists are empty."""
    if len(times_s) == 0 and len(speeds_kmh) == 0:
        return SpeedProfile.constant(constant_kmh / 3.6)
    return SpeedProfile(
        tuple(float(t) for t in times_s), tuple(float(v) / 3.6 for v in speeds_kmh)
    )
