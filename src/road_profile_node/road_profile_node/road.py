"""ISO 8608 random road profiles: PSD model, realisation, evaluation under a moving wheel.

Pure core (no rclpy), docs/model.md §1. Units: distance s (m), angular wavenumber Ω (rad/m),
displacement PSD Φ (m³/rad, one-sided in Ω), elevation z (m), slope dz/ds (m/m).

The road is the sum of sinusoids with random phases (G. Rill, *Road Vehicle Dynamics*)

    z(s) = Σ_i A_i · sin(Ω_i·s − ψ_i) − Σ_i A_i · sin(−ψ_i),   ψ_i ~ U[0, 2π),

shifted so that z(0) = 0, on the uniform grid of cell midpoints Ω_i of the band. Because
both the wavenumber grid and a uniform sample grid are arithmetic progressions, the sum on
a uniform grid is a chirp-z transform: :meth:`RoadRealisation.elevation_uniform` evaluates
it in O(N log N) and equals the direct sum to rounding (≈1e-12 of the RMS).

The realisation repeats itself: after L = 2π/ΔΩ (628 m for the default ΔΩ = 0.01 rad/m)
every component has advanced by the same phase 2π·(Ω_min/ΔΩ + ½), so the road there is
the same road with all phases rotated by one angle; when Ω_min/ΔΩ is an integer (the
default band) it is exactly −z, and the profile is periodic with period 2L. Anything
quadratic in z (power, variance, PSD) therefore gains no new information beyond 2π/ΔΩ
of road: use a finer ``d_omega`` (or more seeds) for longer independent runs.

The reverse check (:func:`welch_psd`, :func:`classify_profile`, :func:`check_profile_psd`)
estimates Φ and the ISO 8608 class of any profile, generated or measured.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt
import scipy.optimize
import scipy.signal
import scipy.special

from road_profile_node import iso8608
from road_profile_node.road_czt import ChirpPlan, direct_sum, grid_phasors

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

MAX_COMPONENTS: int = 10_000_000
"""Largest number of sinusoids a spec may ask for (memory guard)."""

ISO_BAND_RAD_PER_M: tuple[float, float] = (2.0 * math.pi * 0.01, 2.0 * math.pi * 10.0)
"""0.0628 to 62.8 rad/m: the band ISO 8608 suggests for suspension work (docs/model.md §1.3)."""

DEFAULT_SEGMENT_LENGTH_M: float = 100.0
"""Default Welch segment: resolves 2π/100 = 0.0628 rad/m, the low end of the ISO band."""


class RoadParameterError(ValueError):
    """An invalid road parameter; the message names the value and what is allowed."""


def _positive_finite(name: str, value: float, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise RoadParameterError(f"{name} must be a number ({unit}), got {value!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise RoadParameterError(f"{name} must be a finite number > 0 {unit}, got {x!r}")
    return x


def _power_integral(a: FloatArray | float, width: FloatArray | float, w: float) -> FloatArray:
    """∫_a^(a+width) Ω^(−w) dΩ for a > 0, computed without cancellation for any w."""
    a_arr = np.asarray(a, dtype=np.float64)
    log_ratio = np.log1p(np.asarray(width, dtype=np.float64) / a_arr)
    e = 1.0 - w
    if abs(e) * float(np.max(log_ratio, initial=0.0)) < 1e-12:
        # w → 1 limit (and an expansion good to ~1e-24 beside it).
        out: FloatArray = a_arr**e * log_ratio * (1.0 + 0.5 * e * log_ratio)
        return out
    out = a_arr**e * np.expm1(e * log_ratio) / e
    return out


@dataclass(frozen=True)
class RoadSpec:
    """Displacement PSD Φ(Ω) = Φ0·(Ω/Ω0)^(−w) on a band, and its sinusoid grid.

    The PSD is docs/model.md §1.1, the grid and the amplitudes §1.4.

    Attributes:
        phi0: Φ0, the PSD at Ω0 = 1 rad/m (m³/rad), > 0.
        waviness: Waviness w (dimensionless), finite (ISO 8608: 2).
        omega_min: Lower end of the band (rad/m), > 0.
        omega_max: Upper end of the band (rad/m), > omega_min.
        d_omega: Requested wavenumber step ΔΩ (rad/m). The band is cut into
            K = round((Ω_max − Ω_min)/ΔΩ) equal cells, so the step actually used
            (:attr:`step`) is within half a cell of the request and the grid covers the
            band exactly.
        amplitude_rule: ``"cell"`` (default): A_i = sqrt(2·Φ̄_i·ΔΩ) with Φ̄_i the mean of
            Φ over cell i (analytic), so ½·ΣA_i² equals :meth:`variance` exactly
            (docs/model.md §1.4). ``"midpoint"``: A_i = sqrt(2·Φ(Ω_i)·ΔΩ) literally; the
            two differ only in the lowest cells (by w(w+1)/24·(ΔΩ/Ω_i)²), but there by up
            to 11 %, and for w = 2 on the default band the midpoint variance is 6.5 % below
            ∫Φ dΩ.
    """

    phi0: float
    waviness: float = iso8608.DEFAULT_WAVINESS
    omega_min: float = 0.01
    omega_max: float = 100.0
    d_omega: float = 0.01
    amplitude_rule: Literal["cell", "midpoint"] = "cell"
    n_components: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        phi0 = _positive_finite("phi0", self.phi0, "m³/rad")
        try:
            w = float(self.waviness)
        except (TypeError, ValueError):
            raise RoadParameterError(
                f"waviness must be a finite number, got {self.waviness!r}"
            ) from None
        if not math.isfinite(w):
            raise RoadParameterError(f"waviness must be a finite number, got {w!r}")
        lo = _positive_finite("omega_min", self.omega_min, "rad/m")
        try:
            hi = float(self.omega_max)
        except (TypeError, ValueError):
            hi = math.nan
        if not (math.isfinite(hi) and hi > lo):
            raise RoadParameterError(
                f"omega_max must be a finite number > omega_min = {lo!r} rad/m, "
                f"got {hi if not math.isnan(hi) else self.omega_max!r} "
                "(the band needs omega_min < omega_max)"
            )
        step = _positive_finite("d_omega", self.d_omega, "rad/m")
        k = round((hi - lo) / step)
        if k < 1:
            raise RoadParameterError(
                f"d_omega must be at most twice the band width {hi - lo!r} rad/m, got {step!r}"
            )
        if k > MAX_COMPONENTS:
            raise RoadParameterError(
                f"d_omega = {step!r} rad/m gives {k} components on the band "
                f"[{lo!r}, {hi!r}] rad/m; at most {MAX_COMPONENTS} are allowed"
            )
        if self.amplitude_rule not in ("cell", "midpoint"):
            raise RoadParameterError(
                f"amplitude_rule must be 'cell' or 'midpoint', got {self.amplitude_rule!r}"
            )
        for name, value in (
            ("phi0", phi0),
            ("waviness", w),
            ("omega_min", lo),
            ("omega_max", hi),
            ("d_omega", step),
        ):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "n_components", int(k))

    @classmethod
    def from_class(cls, letter: str, **kwargs: float | str) -> RoadSpec:
        """The spec of an ISO 8608 class (geometric-mean Φ0); other fields by keyword.

        Raises:
            RoadParameterError: for a letter outside A-H or a bad keyword value.
        """
        try:
            phi0 = iso8608.phi0_for_class(letter)
        except iso8608.RoadClassError as exc:
            raise RoadParameterError(str(exc)) from exc
        return cls(phi0, **kwargs)  # type: ignore[arg-type]

    @property
    def step(self) -> float:
        """Wavenumber step ΔΩ actually used (rad/m): the band width over K."""
        return (self.omega_max - self.omega_min) / self.n_components

    @property
    def first_wavenumber(self) -> float:
        """Ω_0, the midpoint of the first cell (rad/m)."""
        return self.omega_min + 0.5 * self.step

    def psd(self, omega: npt.ArrayLike) -> FloatArray:
        """Φ(Ω) (m³/rad) at angular wavenumbers Ω (rad/m); 0 outside [omega_min, omega_max]."""
        om = np.asarray(omega, dtype=np.float64)
        inside = (om >= self.omega_min) & (om <= self.omega_max)
        safe = np.where(inside, om, 1.0)
        ratio = safe / iso8608.OMEGA0_RAD_PER_M
        out: FloatArray = np.where(inside, self.phi0 * ratio ** (-self.waviness), 0.0)
        return out

    def variance(self) -> float:
        """σ² = ∫ Φ dΩ over the band (m²), analytic."""
        width = self.omega_max - self.omega_min
        scale = self.phi0 * iso8608.OMEGA0_RAD_PER_M**self.waviness
        return float(scale * _power_integral(self.omega_min, width, self.waviness))

    def wavenumbers(self) -> FloatArray:
        """Ω_i (rad/m): midpoints of the K equal cells of the band, Ω_0 + i·ΔΩ."""
        out: FloatArray = self.first_wavenumber + self.step * np.arange(
            self.n_components, dtype=np.float64
        )
        return out

    def amplitudes(self) -> FloatArray:
        """A_i (m) = sqrt(2·Φ_i·ΔΩ) with Φ_i per :attr:`amplitude_rule`."""
        step = self.step
        if self.amplitude_rule == "midpoint":
            power = self.psd(self.wavenumbers()) * step
        else:
            edges = self.omega_min + step * np.arange(self.n_components, dtype=np.float64)
            scale = self.phi0 * iso8608.OMEGA0_RAD_PER_M**self.waviness
            power = scale * _power_integral(edges, step, self.waviness)
        out: FloatArray = np.sqrt(2.0 * power)
        return out


def temporal_psd(spec: RoadSpec, omega_t: npt.ArrayLike, speed_mps: float) -> FloatArray:
    """Temporal PSD S(ω) = Φ(ω/v)/v (m²·s/rad) seen by a wheel at speed v (docs/model.md §1.8).

    Args:
        spec: Road PSD.
        omega_t: Temporal angular frequencies ω (rad/s).
        speed_mps: Vehicle speed v (m/s), > 0.
    """
    v = _positive_finite("speed_mps", speed_mps, "m/s")
    out: FloatArray = spec.psd(np.asarray(omega_t, dtype=np.float64) / v) / v
    return out


def check_sampling(spec: RoadSpec, samples_per_m: float) -> float:
    """Reject a spatial sampling too coarse for the band; return it as a float.

    The Nyquist wavenumber π·samples_per_m (rad/m) must exceed ``spec.omega_max``.

    Raises:
        RoadParameterError: naming both values when it does not.
    """
    rate = _positive_finite("samples_per_m", samples_per_m, "samples/m")
    nyquist = math.pi * rate
    if not nyquist > spec.omega_max:
        raise RoadParameterError(
            f"samples_per_m = {rate!r} aliases the road: its Nyquist wavenumber "
            f"π·samples_per_m = {nyquist:.6g} rad/m must exceed omega_max = "
            f"{spec.omega_max!r} rad/m, so samples_per_m must be > "
            f"{spec.omega_max / math.pi:.6g}"
        )
    return rate


class RoadRealisation:
    """One seeded realisation of a road spec: elevation and slope anywhere (docs/model.md §1.4).

    Phases ψ_i ~ U[0, 2π) come from ``numpy.random.default_rng(seed)``, so a seed makes
    the road reproducible, and two specs that differ only in Φ0 give the same road scaled
    by sqrt(Φ0). The chirp-z plans depend on the grids only (not on the seed or Φ0), so
    every realisation shares them (:func:`_shared_plan`).
    """

    def __init__(
        self, spec: RoadSpec, seed: int | None = 0, block_samples: int | None = None
    ) -> None:
        """Draw the phases.

        Args:
            spec: Road PSD and sinusoid grid.
            seed: Seed of ``numpy.random.default_rng`` (None: fresh entropy).
            block_samples: Samples per chirp-z block of long uniform runs (default
                max(4096, 8·K): an FFT of about 9·K points per block, near the optimum).
        """
        if not isinstance(spec, RoadSpec):
            raise RoadParameterError(f"spec must be a RoadSpec, got {type(spec).__name__}")
        self.spec = spec
        self.seed = seed
        rng = np.random.default_rng(seed)
        self.wavenumbers: FloatArray = spec.wavenumbers()
        self.amplitudes: FloatArray = spec.amplitudes()
        self.phases: FloatArray = rng.uniform(0.0, 2.0 * math.pi, spec.n_components)
        rotor = np.exp(-1j * self.phases)
        # Row 0: elevation coefficients A·e^(−jψ) (take Im); row 1: slope A·Ω·e^(−jψ) (Re).
        self._coefficients: ComplexArray = np.vstack(
            (self.amplitudes * rotor, self.amplitudes * self.wavenumbers * rotor)
        )
        self.offset_m: float = float(np.dot(self.amplitudes, np.sin(self.phases)))
        """Shift (m) added so that z(0) = 0: Σ A_i·sin(ψ_i)."""
        self._plans: OrderedDict[tuple[float, int], ChirpPlan] = OrderedDict()
        if block_samples is None:
            block_samples = max(4096, 8 * spec.n_components)
        if (
            isinstance(block_samples, bool)
            or int(block_samples) != block_samples
            or (block_samples < 1)
        ):
            raise RoadParameterError(
                f"block_samples must be an integer ≥ 1, got {block_samples!r}"
            )
        self._block = int(block_samples)

    # ----------------------------------------------------------------- arbitrary s

    def _rows(self, want_elevation: bool, want_slope: bool) -> ComplexArray:
        if want_elevation and want_slope:
            return self._coefficients
        return self._coefficients[0:1] if want_elevation else self._coefficients[1:2]

    def _direct(
        self, s: npt.ArrayLike, want_elevation: bool, want_slope: bool
    ) -> tuple[FloatArray, FloatArray]:
        arr = np.asarray(s, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            raise RoadParameterError("distances s must be finite numbers (m)")
        rows = self._rows(want_elevation, want_slope)
        sums = direct_sum(self.spec.first_wavenumber, self.spec.step, rows, arr.ravel())
        return self._split(sums, arr.shape, want_elevation, want_slope)

    def _split(
        self, sums: ComplexArray, shape: tuple[int, ...], want_elevation: bool, want_slope: bool
    ) -> tuple[FloatArray, FloatArray]:
        empty = np.empty(0, dtype=np.float64)
        z = (sums[0].imag + self.offset_m).reshape(shape) if want_elevation else empty
        slope = sums[-1].real.reshape(shape) if want_slope else empty
        return z, slope

    def elevation(self, s: npt.ArrayLike) -> FloatArray:
        """Elevation z (m) at distances s (m), any shape, by the direct sum (exact)."""
        return self._direct(s, True, False)[0]

    def slope(self, s: npt.ArrayLike) -> FloatArray:
        """Slope dz/ds (m/m) at distances s (m), any shape, by the direct sum (exact)."""
        return self._direct(s, False, True)[1]

    def elevation_and_slope(self, s: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Elevation (m) and slope (m/m) at distances s (m) by the direct sum."""
        return self._direct(s, True, True)

    # ----------------------------------------------------------------- uniform grid

    def _plan(self, ds: float, n: int) -> ChirpPlan:
        plan = _shared_plan(
            self.spec.first_wavenumber, self.spec.step, ds, self.spec.n_components, n
        )
        # (the plans this realisation used, most recent last)
        self._plans[(ds, n)] = plan
        self._plans.move_to_end((ds, n))
        if len(self._plans) > PLAN_CACHE_SIZE:
            self._plans.popitem(last=False)
        return plan

    def _uniform(
        self, s0: float, ds: float, n: int, want_elevation: bool, want_slope: bool
    ) -> tuple[FloatArray, FloatArray]:
        try:
            s0 = float(s0)
        except (TypeError, ValueError):
            s0 = math.nan
        if not math.isfinite(s0):
            raise RoadParameterError(f"s0 must be a finite distance (m), got {s0!r}")
        ds = _positive_finite("ds", ds, "m")
        if isinstance(n, bool) or int(n) != n or n < 0:
            raise RoadParameterError(f"n must be an integer ≥ 0 samples, got {n}")
        n = int(n)
        rows = self._rows(want_elevation, want_slope)
        out = np.empty((rows.shape[0], n), dtype=np.complex128)
        if n:
            m = min(n, self._block)
            plan = self._plan(ds, m)
            starts = s0 + ds * np.arange(0, n, m, dtype=np.float64)
            shift = grid_phasors(
                self.spec.first_wavenumber, self.spec.step, self.spec.n_components, starts
            )
            if m == n:  # one block: the transform's output is the result
                out = plan(rows * shift[0])
            for b, start in enumerate(range(0, n, m) if m < n else ()):
                block = plan(rows * shift[b])
                out[:, start : start + m] = block[:, : n - start]
        return self._split(out, (n,), want_elevation, want_slope)

    def elevation_uniform(self, s0: float, ds: float, n: int) -> FloatArray:
        """Elevation z (m) at s_k = s0 + k·ds, k < n, by chirp-z transform (O(n log n)).

        Long runs are cut into blocks of about 8K samples, each one CZT sharing a plan.

        Args:
            s0: First distance (m).
            ds: Spacing (m), > 0.
            n: Number of samples, ≥ 0.
        """
        return self._uniform(s0, ds, n, True, False)[0]

    def slope_uniform(self, s0: float, ds: float, n: int) -> FloatArray:
        """Slope dz/ds (m/m) at s_k = s0 + k·ds, k < n, by chirp-z transform."""
        return self._uniform(s0, ds, n, False, True)[1]

    def elevation_and_slope_uniform(
        self, s0: float, ds: float, n: int
    ) -> tuple[FloatArray, FloatArray]:
        """Elevation (m) and slope (m/m) at s_k = s0 + k·ds, k < n (one batched CZT)."""
        return self._uniform(s0, ds, n, True, True)


PLAN_CACHE_SIZE: int = 8
"""Chirp-z plans kept (each about 1 MB for 10⁴ components and 2·10⁴ samples)."""
_PLANS: OrderedDict[tuple[float, float, float, int, int], ChirpPlan] = OrderedDict()
_PLANS_LOCK = threading.Lock()


def _shared_plan(omega_a: float, d_omega: float, ds: float, n_terms: int, n: int) -> ChirpPlan:
    """The chirp-z plan of a grid, kept for every realisation (a study's cells share it).

    A plan is a deterministic function of its grids, so a shared one gives every
    realisation the same numbers as one of its own.
    """
    key = (omega_a, d_omega, ds, n_terms, n)
    with _PLANS_LOCK:
        plan = _PLANS.get(key)
        if plan is not None:
            _PLANS.move_to_end(key)
            return plan
    plan = ChirpPlan(omega_a, d_omega, ds, n_terms, n)
    with _PLANS_LOCK:
        _PLANS[key] = plan
        while len(_PLANS) > PLAN_CACHE_SIZE:
            _PLANS.popitem(last=False)
    return plan


def generate_profile(
    spec: RoadSpec,
    length_m: float,
    samples_per_m: float = 100.0,
    seed: int | None = 0,
    method: Literal["fast", "direct"] = "fast",
) -> tuple[FloatArray, FloatArray]:
    """A road profile z(s) on 0 ≤ s ≤ length_m at ``samples_per_m`` points per metre.

    Args:
        spec: Road PSD.
        length_m: Length (m), > 0.
        samples_per_m: Spatial sampling (1/m); π·samples_per_m must exceed omega_max.
        seed: Realisation seed.
        method: ``"fast"`` (chirp-z) or ``"direct"`` (direct sum); same result to ~1e-12.

    Returns:
        (s, z): distances (m) s_k = k/samples_per_m and elevations (m), z[0] = 0.

    Raises:
        RoadParameterError: for a non-positive length or sampling, aliasing, or an
            unknown method.
    """
    length = _positive_finite("length_m", length_m, "m")
    rate = check_sampling(spec, samples_per_m)
    if method not in ("fast", "direct"):
        raise RoadParameterError(f"method must be 'fast' or 'direct', got {method!r}")
    n = math.floor(length * rate * (1.0 + 1e-12)) + 1
    ds = 1.0 / rate
    s = np.arange(n, dtype=np.float64) * ds
    road = RoadRealisation(spec, seed)
    z = road.elevation_uniform(0.0, ds, n) if method == "fast" else road.elevation(s)
    return s, z


def distances_for_speed(speed_mps: npt.ArrayLike, dt_s: float, s0: float = 0.0) -> FloatArray:
    """Distances s_k (m) of samples dt apart at speeds v_k: s = s0 + ∫ v dt (trapezoid).

    Args:
        speed_mps: Speeds v_k (m/s) at times t0 + k·dt, each ≥ 0.
        dt_s: Time step (s), > 0.
        s0: Distance (m) at the first sample.

    Returns:
        s with s[0] = s0 and s[k] = s[k−1] + (v[k−1] + v[k])/2·dt.
    """
    v = np.asarray(speed_mps, dtype=np.float64).ravel()
    dt = _positive_finite("dt_s", dt_s, "s")
    if not np.all(np.isfinite(v)) or np.any(v < 0.0):
        bad = float(v[~(np.isfinite(v) & (v >= 0.0))][0])
        raise RoadParameterError(f"speeds must be finite and ≥ 0 m/s, got {bad!r}")
    if not math.isfinite(float(s0)):
        raise RoadParameterError(f"s0 must be a finite distance (m), got {s0!r}")
    out = np.empty(v.size, dtype=np.float64)
    if v.size:
        out[0] = 0.0
        np.cumsum(0.5 * (v[1:] + v[:-1]) * dt, out=out[1:])
        out += float(s0)
    return out


class RoadSamples(NamedTuple):
    """Road under the wheel at successive samples."""

    distance_m: FloatArray
    elevation_m: FloatArray
    slope: FloatArray
    """dz/ds (m/m); the elevation rate is speed × slope (m/s)."""


class RoadTrack:
    """A realisation evaluated along a moving vehicle, chunk by chunk, never materialised.

    Uniform chunks (constant speed) go through the cached chirp-z path; others through
    the exact direct sum (three exponentials and a small matrix product per sample).
    """

    distances_for_speed = staticmethod(distances_for_speed)

    def __init__(self, realisation: RoadRealisation, s0_m: float = 0.0) -> None:
        """Start the track.

        Args:
            realisation: The road.
            s0_m: Distance (m) of the vehicle at the start, for :meth:`advance`.
        """
        if not isinstance(realisation, RoadRealisation):
            raise RoadParameterError(
                f"realisation must be a RoadRealisation, got {type(realisation).__name__}"
            )
        self.realisation = realisation
        self.distance_m = float(s0_m)
        """Distance (m) reached by the last :meth:`advance`."""
        self.speed_mps: float | None = None
        """Speed (m/s) at the last :meth:`advance` sample (None before the first)."""

    def _uniform_step(self, s: FloatArray) -> float | None:
        """The spacing ds (m) if s is uniform to within the road's rounding, else None."""
        if s.size < 2:
            return None
        ds = (s[-1] - s[0]) / (s.size - 1)
        if not ds > 0.0:
            return None
        # A deviation δs changes z by at most |slope|·δs, i.e. by Ω_max·δs relative to
        # the RMS of the slope: accept 1e-10 of that, or the rounding of s itself.
        scale = float(np.max(np.abs(s[[0, -1]])))
        tol = max(1e-10 / self.realisation.spec.omega_max, 16.0 * np.finfo(float).eps * scale)
        k = np.arange(s.size, dtype=np.float64)
        if float(np.max(np.abs(s - (s[0] + ds * k)))) <= tol:
            return float(ds)
        return None

    def sample(self, distances: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Elevation (m) and slope (m/m) at non-decreasing distances (m).

        Raises:
            RoadParameterError: if the distances are not finite or decrease.
        """
        s = np.asarray(distances, dtype=np.float64).ravel()
        if not np.all(np.isfinite(s)):
            raise RoadParameterError("distances must be finite numbers (m)")
        if s.size > 1 and np.any(np.diff(s) < 0.0):
            i = int(np.argmax(np.diff(s) < 0.0))
            raise RoadParameterError(
                f"distances must not decrease: s[{i + 1}] = {float(s[i + 1])!r} m after "
                f"s[{i}] = {float(s[i])!r} m"
            )
        ds = self._uniform_step(s)
        if ds is not None:
            return self.realisation.elevation_and_slope_uniform(float(s[0]), ds, s.size)
        return self.realisation.elevation_and_slope(s)

    def advance(self, speed_mps: npt.ArrayLike, dt_s: float) -> RoadSamples:
        """Move on by len(speed) samples dt apart and return the road at each.

        The samples are at t + dt, …, t + N·dt after the previous call (a block covers
        (t, t + N·dt]); speeds are the vehicle's at those times, and the distance is
        integrated by the trapezoid from the last speed of the previous call (at the first
        call the vehicle is taken to have moved at speed[0]). A constant speed gives an
        exactly uniform grid (chirp-z path).
        """
        v = np.asarray(speed_mps, dtype=np.float64).ravel()
        dt = _positive_finite("dt_s", dt_s, "s")
        if v.size == 0:
            empty = np.empty(0, dtype=np.float64)
            return RoadSamples(empty, empty, empty)
        v_prev = float(v[0]) if self.speed_mps is None else self.speed_mps
        speeds = np.concatenate(([v_prev], v))
        if np.all(speeds == speeds[0]) and speeds[0] > 0.0:
            ds = float(speeds[0]) * dt
            s = self.distance_m + ds * np.arange(1, v.size + 1, dtype=np.float64)
            z, slope = self.realisation.elevation_and_slope_uniform(
                self.distance_m + ds, ds, v.size
            )
        else:
            s = distances_for_speed(speeds, dt, self.distance_m)[1:]
            z, slope = self.realisation.elevation_and_slope(s)
        self.distance_m = float(s[-1])
        self.speed_mps = float(v[-1])
        return RoadSamples(s, z, slope)


# --------------------------------------------------------------------- reverse check


def welch_psd(
    z: npt.ArrayLike,
    samples_per_m: float,
    segment_length_m: float = DEFAULT_SEGMENT_LENGTH_M,
) -> tuple[FloatArray, FloatArray]:
    """Welch estimate of the displacement PSD of a profile, in m³/rad (docs/model.md §1.6).

    Hann segments of ``segment_length_m`` (the whole profile if shorter), 50 % overlap,
    mean removed. scipy's one-sided G(n) in m²/(cycles/m) at n (cycles/m) becomes
    Φ(Ω) = G(n)/(2π) at Ω = 2π·n, so that ∫Φ dΩ = ∫G dn = variance.

    Args:
        z: Elevations (m) at uniform spacing 1/samples_per_m, at least 8 samples.
        samples_per_m: Spatial sampling (1/m).
        segment_length_m: Segment length (m); sets the resolution 2π/segment (rad/m).

    Returns:
        (omega, phi): angular wavenumbers Ω > 0 (rad/m) and Φ estimates (m³/rad).
    """
    omega, phi, _ = _welch(z, samples_per_m, segment_length_m)
    return omega, phi


def _welch(
    z: npt.ArrayLike, samples_per_m: float, segment_length_m: float
) -> tuple[FloatArray, FloatArray, float]:
    """Welch estimate and its equivalent degrees of freedom ν."""
    x = np.asarray(z, dtype=np.float64).ravel()
    rate = _positive_finite("samples_per_m", samples_per_m, "samples/m")
    seg = _positive_finite("segment_length_m", segment_length_m, "m")
    if x.size < 8:
        raise RoadParameterError(f"a profile needs at least 8 samples, got {x.size}")
    if not np.all(np.isfinite(x)):
        raise RoadParameterError("profile elevations must be finite numbers (m)")
    nperseg = int(min(x.size, max(8, round(seg * rate))))
    noverlap = nperseg // 2
    f, g = scipy.signal.welch(
        x, fs=rate, window="hann", nperseg=nperseg, noverlap=noverlap, detrend="constant"
    )
    keep = f > 0.0
    omega = 2.0 * math.pi * f[keep]
    phi = g[keep] / (2.0 * math.pi)
    n_seg = 1 + (x.size - nperseg) // (nperseg - noverlap)
    window = scipy.signal.get_window("hann", nperseg)
    return omega, phi, _welch_dof(window, nperseg - noverlap, n_seg)


def _log_bias(residuals: FloatArray, n_params: int, welch_dof: float) -> float:
    """E[log(Φ̂/Φ)] of the bins: ψ(ν/2) − log(ν/2) for a χ²_ν/ν estimate.

    ν is taken from the scatter of the log residuals (var = ψ′(ν/2)), but no smaller than
    the Welch equivalent degrees of freedom: a Gaussian road scatters as χ²_ν with the
    Welch ν, a sum of sinusoids far less (its Welch bins average many fixed lines), and a
    misfit of the power law only adds scatter, which must not be read as more bias.
    """
    dof = welch_dof
    if residuals.size > n_params:
        var = float(np.sum(residuals**2)) / (residuals.size - n_params)
        if var <= 0.0:
            return 0.0
        if var < float(scipy.special.polygamma(1, dof / 2.0)):
            # ψ′ decreases monotonically from +inf to 0: bracket and solve for ν/2.
            half = scipy.optimize.brentq(
                lambda h: float(scipy.special.polygamma(1, h)) - var, dof / 2.0, 1e12
            )
            dof = 2.0 * float(half)
    return float(scipy.special.digamma(dof / 2.0)) - math.log(dof / 2.0)


def _welch_dof(window: FloatArray, step: int, n_seg: int) -> float:
    """Equivalent χ² degrees of freedom of a Welch average (Percival & Walden eq. 292b)."""
    energy = float(np.dot(window, window))
    total = float(n_seg)
    for lag in range(1, n_seg):
        shift = lag * step
        if shift >= window.size:
            break
        rho = float(np.dot(window[: window.size - shift], window[shift:])) / energy
        total += 2.0 * (n_seg - lag) * rho**2
    return 2.0 * n_seg**2 / total


class ProfileClass(NamedTuple):
    """Fitted roughness of a profile."""

    phi0: float
    """Fitted Φ0 (m³/rad) at Ω0 = 1 rad/m."""
    road_class: str
    """ISO 8608 class letter whose limits contain the fitted Φ0."""
    waviness: float
    """Waviness w: fixed (default 2) or fitted."""
    n_bins: int
    """Number of Welch bins in the fit."""


def classify_profile(
    z: npt.ArrayLike,
    samples_per_m: float,
    band: tuple[float, float] = ISO_BAND_RAD_PER_M,
    waviness: float | None = iso8608.DEFAULT_WAVINESS,
    segment_length_m: float = DEFAULT_SEGMENT_LENGTH_M,
) -> ProfileClass:
    """Fit Φ0 (and optionally w) to a profile's Welch PSD and name its ISO 8608 class.

    Least squares on log Φ̂ = log Φ0 − w·log(Ω/Ω0) over the Welch bins inside ``band``,
    with the bias of the log of a χ²_ν/ν estimate (ψ(ν/2) − log(ν/2)) removed: ν from the
    scatter of the residuals, no smaller than the equivalent degrees of freedom of the
    Welch average (for a Gaussian road the bias is −2.8 % with 100 m segments on 1 km;
    for a sum of sinusoids, whose estimate scatters much less, about −0.5 %).

    Args:
        z: Elevations (m) at uniform spacing 1/samples_per_m.
        samples_per_m: Spatial sampling (1/m).
        band: (low, high) wavenumbers (rad/m) of the fit; default the ISO band 0.0628-62.8.
        waviness: Fixed w, or None to fit it.
        segment_length_m: Welch segment length (m).

    Raises:
        RoadParameterError: for a bad band or too few bins in it.
    """
    lo, hi = (float(b) for b in band)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
        raise RoadParameterError(
            f"band must be (low, high) rad/m with 0 < low < high, got {band!r}"
        )
    omega, phi, dof = _welch(z, samples_per_m, segment_length_m)
    inside = (omega >= lo) & (omega <= hi) & (phi > 0.0)
    need = 2 if waviness is None else 1
    if int(np.count_nonzero(inside)) < need:
        raise RoadParameterError(
            f"band {band!r} rad/m holds {int(np.count_nonzero(inside))} Welch bins "
            f"(resolution {omega[0]:.4g} rad/m, Nyquist {math.pi * float(samples_per_m):.4g} "
            f"rad/m); at least {need} needed: widen the band or lengthen the profile"
        )
    x = np.log(omega[inside] / iso8608.OMEGA0_RAD_PER_M)
    y = np.log(phi[inside])
    if waviness is None:
        slope, intercept = np.polyfit(x, y, 1)
        w = -float(slope)
        log_phi0 = float(intercept)
    else:
        w = float(waviness)
        if not math.isfinite(w):
            raise RoadParameterError(f"waviness must be finite or None, got {waviness!r}")
        log_phi0 = float(np.mean(y + w * x))
    residuals = y - (log_phi0 - w * x)
    log_phi0 -= _log_bias(residuals, need, dof)
    phi0 = math.exp(log_phi0)
    return ProfileClass(phi0, iso8608.classify_phi0(phi0), w, int(np.count_nonzero(inside)))


@dataclass(frozen=True)
class PsdCheck:
    """The reverse check of a profile against its target PSD (docs/model.md §1.6)."""

    omega: FloatArray
    """Welch bins Ω (rad/m) inside the checked band."""
    phi_estimate: FloatArray
    """Welch estimate Φ̂ (m³/rad)."""
    phi_target: FloatArray
    """Target Φ (m³/rad)."""
    median_ratio: float
    """Median of Φ̂/Φ over the bins (1 for a perfect match)."""
    max_log_deviation: float
    """Largest |log10(Φ̂/Φ)| of a bin smoothed over a tenth of a decade (decades)."""


def check_profile_psd(
    spec: RoadSpec,
    z: npt.ArrayLike,
    samples_per_m: float,
    segment_length_m: float = DEFAULT_SEGMENT_LENGTH_M,
) -> PsdCheck:
    """Compare a profile's Welch PSD with ``spec.psd`` over the resolvable part of its band.

    The checked bins lie in the spec's band, above two Welch resolutions (the lowest bins
    carry the leakage of the Hann window on a steep spectrum) and below the Nyquist
    wavenumber.
    """
    omega, phi = welch_psd(z, samples_per_m, segment_length_m)
    lo = max(spec.omega_min, 2.0 * float(omega[0]))
    hi = min(spec.omega_max, math.pi * float(samples_per_m))
    inside = (omega >= lo) & (omega <= hi)
    if not np.any(inside):
        raise RoadParameterError(
            f"no Welch bin lies in [{lo:.4g}, {hi:.4g}] rad/m: lengthen the profile or "
            f"the segment ({segment_length_m!r} m)"
        )
    om, est = omega[inside], phi[inside]
    target = spec.psd(om)
    ratio = est / target
    log_ratio = np.log10(ratio)
    # Smooth the log ratio over 0.1 decade to see bias rather than estimator scatter.
    centres = np.log10(om)
    smooth = np.array(
        [np.mean(log_ratio[np.abs(centres - c) <= 0.05]) for c in centres], dtype=np.float64
    )
    return PsdCheck(om, est, target, float(np.median(ratio)), float(np.max(np.abs(smooth))))
