"""Online estimate of the road roughness Φ0 and its ISO 8608 class from the accelerometers.

Signal. The two accelerometers give the total vertical force on the quarter car,

    F(t) = m1·ÿ1 + m2·ÿ2 = −(k2·(y2 − y0) + c2·(ẏ2 − ẏ0)),

the dynamic tyre load: suspension spring, damper and actuator forces are internal and
cancel. Above the wheel-hop frequency (≈ 11 Hz) the wheel cannot follow the road, so
F ≈ −k2·y0 there whatever the suspension does. The estimator band-passes F over
``band_hz`` (25-100 Hz by default, a digital Butterworth filter run block by block with
its state carried over) and keeps the mean square over a sliding window.

Model. At speed v the road's temporal PSD is S(ω) = Φ0 · Ω0^w · v^(w−1) · ω^(−w)
(docs/model.md §1.8), so the band-passed variance is Φ0 times

    σ²₁(v, law) = ∫ |H_bp(e^{jωΔt})|² · |H_F(jω)|² · S(ω)/Φ0 dω

with H_F the closed-loop response of F to the road for the law in force (the mechanical
damper plus the linear part of the actuator law). Each block adds its sum of squares and
its number of samples times σ²₁ of its own speed and law, so a window that spans a mode
switch or a change of speed is weighed right; Φ0 = Σ F_bp² / Σ σ²₁.

Why this signal. The estimator sees the closed-loop car, whose damping and gains change
with the mode. Over 25-100 Hz the model's σ²₁ changes by under 3 % between the open
machine on a 300 N·s/m damper, the default passive car (1388 N·s/m) and a skyhook law,
and by about 10 % for an extreme 8300 N·s/m damper, against a factor 2 for the wheel
acceleration alone in the same band and a factor 3.6 for F over 2-40 Hz. So the
estimate hardly depends on knowing the law exactly (dead band, saturation and the
converter's deviation from the commanded damping are not modelled), and the model
with the commanded law removes most of what is left.

The estimate is valid once the window is full (after ``settle_s`` of start-up, left out
of the window so that the car's and the filter's start transients do not count).

The block update runs compiled (:mod:`harvest_controller.roughness_kernel`); the numpy and
scipy code it was checked against is ``kernel="reference"``.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy import signal

from harvest_controller import roughness_kernel
from harvest_controller.plant import (
    TOTAL_FORCE,
    ClosedLoop,
    LinearLaw,
    PlantError,
    frequency_grid,
    road_psd_per_phi0,
)
from quarter_car_node.vehicle import VehicleParams
from regen_graph.kernels import COMPILED, Kernel, check_kernel, flat64, is_flat64
from road_profile_node.iso8608 import CLASS_LETTERS, DEFAULT_WAVINESS, class_index

FloatArray = npt.NDArray[np.float64]


class RoughnessError(ValueError):
    """An invalid estimator parameter or input block."""


@dataclass(frozen=True)
class RoughnessParams:
    """Settings of the roughness estimator.

    Attributes:
        window_s: Length of the sliding window (s).
        band_hz: Pass band (low, high) of the tyre-load signal (Hz).
        filter_order: Order of the Butterworth band-pass prototype.
        settle_s: Start-up time left out of the window (s).
        waviness: Road waviness w assumed by the model.
        road_band_rad_per_m: Road wavenumber band (Ω_min, Ω_max) assumed (rad/m).
    """

    window_s: float = 5.0
    band_hz: tuple[float, float] = (25.0, 100.0)
    filter_order: int = 4
    settle_s: float = 0.25
    waviness: float = DEFAULT_WAVINESS
    road_band_rad_per_m: tuple[float, float] = (0.01, 100.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.window_s) and self.window_s > 0.0):
            raise RoughnessError(f"window_s must be > 0 s, got {self.window_s!r}")
        lo, hi = self.band_hz
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
            raise RoughnessError(f"band_hz must be 0 < low < high (Hz), got {self.band_hz!r}")
        if not (1 <= self.filter_order <= 8):
            raise RoughnessError(f"filter_order must be in 1..8, got {self.filter_order!r}")
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0.0):
            raise RoughnessError(f"settle_s must be >= 0 s, got {self.settle_s!r}")
        if not (math.isfinite(self.waviness) and self.waviness > 0.0):
            raise RoughnessError(f"waviness must be > 0, got {self.waviness!r}")
        a, b = self.road_band_rad_per_m
        if not (0.0 < a < b and math.isfinite(b)):
            raise RoughnessError(
                f"road_band_rad_per_m must be 0 < low < high (rad/m), got {(a, b)!r}"
            )

    def check_sample_interval(self, dt_s: float) -> None:
        """Refuse accelerometer samples too far apart for the pass band.

        Raises:
            RoughnessError: dt_s not > 0, or the band's high edge not below 0.9 × the
                Nyquist frequency 1/(2·dt_s) (the band-pass filter needs room below it).
        """
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise RoughnessError(f"dt_s must be > 0 s, got {dt_s!r}")
        nyquist = 0.5 / dt_s
        if self.band_hz[1] >= 0.9 * nyquist:
            raise RoughnessError(
                f"band_hz high edge {self.band_hz[1]} Hz must be below 0.9 × the Nyquist "
                f"frequency ({0.9 * nyquist:g} Hz at dt = {dt_s} s)"
            )


class RoughnessEstimate(NamedTuple):
    """The estimate after a block (a named tuple: the estimator makes one every block).

    Attributes:
        phi0_m3_per_rad: Estimated Φ0 (m³/rad); 0 before any sample was counted.
        class_index: ISO 8608 class, 0 = A ... 7 = H (0 before any sample).
        valid: True once the window is full.
        window_s: Time the estimate covers (s).
    """

    phi0_m3_per_rad: float
    class_index: int
    valid: bool
    window_s: float

    @property
    def class_letter(self) -> str:
        """ISO 8608 class letter."""
        return CLASS_LETTERS[self.class_index]

    def as_values(self) -> list[float]:
        """Values in the order of ``graph.ROUGHNESS_CHANNELS``."""
        return [self.phi0_m3_per_rad, float(self.class_index), 1.0 if self.valid else 0.0]


def class_index_of(phi0: float) -> int:
    """ISO 8608 class index (0 = A) of a Φ0 (m³/rad); 0 for Φ0 ≤ 0."""
    return class_index(phi0) if (math.isfinite(phi0) and phi0 > 0.0) else 0


@functools.lru_cache(maxsize=16)
def _band_pass(order: int, band_hz: tuple[float, float], fs_hz: float) -> FloatArray:
    """The estimator's Butterworth band-pass as second-order sections (kept: copy to own)."""
    sos: FloatArray = signal.butter(order, band_hz, btype="bandpass", fs=fs_hz, output="sos")
    return sos


@functools.lru_cache(maxsize=256)
def _unit_variance(
    vehicle: VehicleParams,
    mechanical_damping_ns_per_m: float,
    dt_s: float,
    params: RoughnessParams,
    speed_mps: float,
    law: LinearLaw,
) -> float:
    """:meth:`RoughnessEstimator.unit_variance` of these exact arguments, kept per process.

    A study's or a sweep's runs of one car share it; the exact speed is the key, so that
    what a run gets does not depend on the runs before it.
    """
    loop = ClosedLoop(vehicle, mechanical_damping_ns_per_m, law)
    omega = frequency_grid(speed_mps, params.road_band_rad_per_m, math.pi / dt_s)
    # The sampled car: the road is a straight line between samples (the integrator's
    # first-order hold), the accelerations take the road sample itself.
    h = loop.road_response(TOTAL_FORCE, omega, hold_dt_s=dt_s)
    sos = _band_pass(params.filter_order, params.band_hz, 1.0 / dt_s)
    _, hbp = signal.sosfreqz(sos, worN=omega * dt_s)
    psd = road_psd_per_phi0(omega, speed_mps, params.waviness, params.road_band_rad_per_m)
    return float(np.trapezoid(np.abs(hbp) ** 2 * np.abs(h) ** 2 * psd, omega))


class RoughnessEstimator:
    """Sliding-window estimate of Φ0 from body and wheel accelerometer blocks."""

    def __init__(
        self,
        vehicle: VehicleParams,
        mechanical_damping_ns_per_m: float,
        dt_s: float,
        params: RoughnessParams | None = None,
        kernel: Kernel = COMPILED,
    ) -> None:
        """Build the estimator.

        Args:
            vehicle: Vehicle parameters (masses for the tyre-load signal, and the model).
            mechanical_damping_ns_per_m: The car's mechanical damper (N·s/m).
            dt_s: Sample interval of the accelerometer blocks (s).
            params: Estimator settings.
            kernel: ``compiled`` (default) or ``reference`` (numpy and scipy).

        Raises:
            RoughnessError: for a bad time step or a band above the Nyquist frequency.
            KernelError: for an unknown kernel.
        """
        self.kernel = check_kernel(kernel)
        if self.kernel == COMPILED:
            roughness_kernel.preload()
        self.params = params or RoughnessParams()
        self.params.check_sample_interval(dt_s)
        self.vehicle = vehicle
        self._m1, self._m2 = float(vehicle.m1), float(vehicle.m2)  # (for the kernel)
        self.mechanical_damping_ns_per_m = float(mechanical_damping_ns_per_m)
        self.dt_s = float(dt_s)
        self._sos = _band_pass(self.params.filter_order, self.params.band_hz, 1.0 / dt_s).copy()
        self._window_n = max(1, round(self.params.window_s / dt_s))
        self._settle_n = round(self.params.settle_s / dt_s)
        self._cache: dict[tuple[float, ...], float] = {}
        self.reset()

    def reset(self) -> None:
        """Forget every sample (a new run)."""
        self._zi = np.zeros((self._sos.shape[0], 2))
        self._seen = 0
        self._blocks: deque[tuple[int, float, float]] = deque()
        self._estimate = RoughnessEstimate(0.0, 0, False, 0.0)
        # The compiled update's window: a ring of blocks (at most window_n + 1 at once),
        # its integer state and the kernel's outputs.
        self._ring = np.zeros((3, self._window_n + 2))
        self._io = np.zeros(roughness_kernel.IO)
        self._io[roughness_kernel.UNIT_SPEED] = math.nan  # (no σ²₁ yet)
        # σ²₁ of the last block's law and speed: (law, speed, σ²₁, whether it exists)
        self._last_unit: tuple[LinearLaw | None, float, float, bool] = (None, 0.0, 0.0, False)

    @property
    def estimate(self) -> RoughnessEstimate:
        """The estimate after the last block."""
        return self._estimate

    def unit_variance(self, speed_mps: float, law: LinearLaw) -> float:
        """Model variance of the band-passed tyre-load signal per unit Φ0 (N² per m³/rad).

        Args:
            speed_mps: Vehicle speed (m/s).
            law: The linear actuator law in force.
        """
        key = (round(float(speed_mps), 9), *law.gains, law.damping_ns_per_m)
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        value = _unit_variance(
            self.vehicle,
            self.mechanical_damping_ns_per_m,
            self.dt_s,
            self.params,
            float(speed_mps),
            law,
        )
        if len(self._cache) > 256:
            self._cache.clear()
        self._cache[key] = value
        return value

    def update_speeds(
        self, body: FloatArray, wheel: FloatArray, speeds: FloatArray, law: LinearLaw
    ) -> float | None:
        """:meth:`update` of a block with its speed per sample, in one compiled call.

        For 1-D float64 blocks (a controller's views of a state block; others return None):
        the block's mean speed as ``np.mean`` takes it, then :meth:`update` at that speed,
        the estimate's class with it. Returns the mean speed, or None when it did nothing:
        not the compiled kernel, a block of more than 128 samples, or a speed or samples
        :meth:`update` would refuse (the caller's own checks then raise, in their order).
        """
        if self.kernel != COMPILED or not (
            is_flat64(body) and is_flat64(wheel) and is_flat64(speeds)
        ):
            return None
        io = self._io
        if law is not self._last_unit[0]:
            io[roughness_kernel.UNIT_SPEED] = math.nan  # (σ²₁ is another law's)
        for _ in range(2):  # (a second time when σ²₁ had to be made for the block's speed)
            status = roughness_kernel.update_speeds(
                self._sos, self._zi, body, wheel, speeds, self._m1, self._m2, self._settle_n,
                self._window_n, io, self._ring,
            )  # fmt: skip
            if status != roughness_kernel.NEW_SPEED:
                break
            self._weigh(io.item(roughness_kernel.SPEED), law)
        if status != roughness_kernel.OK:
            return None
        phi0, samples, changed, index, speed = io.tolist()[
            roughness_kernel.PHI0 : roughness_kernel.UNIT
        ]
        if changed:
            total = int(samples)
            # (tuple.__new__: the named tuple without its Python-level __new__)
            self._estimate = tuple.__new__(
                RoughnessEstimate,
                (phi0, int(index), total >= self._window_n, total * self.dt_s),
            )
        return speed

    def _weigh(self, speed_mps: float, law: LinearLaw) -> None:
        """σ²₁ of the law and speed for the compiled update (its ``io`` inputs too)."""
        try:
            unit = self.unit_variance(speed_mps, law)
            counted = True
        except PlantError:
            # No stationary model (see the reference update): the block is filtered
            # but left out of the window.
            unit, counted = 0.0, False
        self._last_unit = (law, speed_mps, unit, counted)
        io = self._io
        io[roughness_kernel.UNIT] = unit
        io[roughness_kernel.COUNTED] = 1.0 if counted else 0.0
        io[roughness_kernel.UNIT_SPEED] = speed_mps

    def update(
        self,
        body_acc_mps2: npt.ArrayLike,
        wheel_acc_mps2: npt.ArrayLike,
        speed_mps: float,
        law: LinearLaw,
    ) -> RoughnessEstimate:
        """Take one block of accelerometer samples and return the new estimate.

        Args:
            body_acc_mps2: Body vertical acceleration samples (m/s², gravity removed).
            wheel_acc_mps2: Wheel vertical acceleration samples (m/s², gravity removed).
            speed_mps: Vehicle speed over the block (m/s).
            law: The linear actuator law in force over the block.

        Raises:
            RoughnessError: for blocks of different lengths, non-finite samples or a
                non-positive speed.
        """
        a1 = flat64(body_acc_mps2)
        a2 = flat64(wheel_acc_mps2)
        if a1.shape != a2.shape:
            raise RoughnessError(
                f"body and wheel blocks must have the same length, got {a1.size} and {a2.size}"
            )
        if self.kernel == COMPILED:
            if not (math.isfinite(speed_mps) and speed_mps > 0.0):
                if not (np.all(np.isfinite(a1)) and np.all(np.isfinite(a2))):
                    raise RoughnessError("accelerometer samples must be finite")
                raise RoughnessError(f"speed must be > 0 m/s, got {speed_mps!r}")
            last_law, last_speed, unit, counted = self._last_unit
            if law is not last_law or speed_mps != last_speed:
                self._weigh(speed_mps, law)
                _, _, unit, counted = self._last_unit
            io = self._io
            status = roughness_kernel.update(
                self._sos,
                self._zi,
                a1,
                a2,
                self._m1,
                self._m2,
                self._settle_n,
                unit,
                counted,
                self._window_n,
                io,
                self._ring,
            )
            if status != roughness_kernel.OK:
                raise RoughnessError("accelerometer samples must be finite")
            phi0, samples, changed = io.tolist()[roughness_kernel.PHI0 : roughness_kernel.CLASS]
            if changed:
                total = int(samples)
                # (tuple.__new__: the named tuple without its Python-level __new__)
                self._estimate = tuple.__new__(
                    RoughnessEstimate,
                    (phi0, class_index_of(phi0), total >= self._window_n, total * self.dt_s),
                )
            return self._estimate
        if not (np.all(np.isfinite(a1)) and np.all(np.isfinite(a2))):
            raise RoughnessError("accelerometer samples must be finite")
        if not (math.isfinite(speed_mps) and speed_mps > 0.0):
            raise RoughnessError(f"speed must be > 0 m/s, got {speed_mps!r}")
        if a1.size == 0:
            return self._estimate
        force = self.vehicle.m1 * a1 + self.vehicle.m2 * a2
        filtered, self._zi = signal.sosfilt(self._sos, force, zi=self._zi)
        start = max(0, self._settle_n - self._seen)
        self._seen += a1.size
        kept = filtered[start:]
        try:
            unit = self.unit_variance(speed_mps, law)
        except PlantError:
            # No stationary model (an undamped car: the machine open with no mechanical
            # damper): the block cannot be weighed, so it is left out of the window.
            kept = kept[:0]
        if kept.size:
            self._blocks.append((kept.size, float(np.dot(kept, kept)), unit * kept.size))
            total = sum(b[0] for b in self._blocks)
            while total - self._blocks[0][0] >= self._window_n:
                total -= self._blocks.popleft()[0]
            sumsq = sum(b[1] for b in self._blocks)
            expected = sum(b[2] for b in self._blocks)
            phi0 = sumsq / expected if expected > 0.0 else 0.0
            self._estimate = RoughnessEstimate(
                phi0, class_index_of(phi0), total >= self._window_n, total * self.dt_s
            )
        return self._estimate
