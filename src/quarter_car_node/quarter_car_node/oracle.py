"""The analytic oracle: exact statistics of the linear quarter car on a stationary road.

The road seen at speed v has the one-sided temporal PSD S(ω) = Φ(ω/v)/v on the band
v·Ω_min ≤ ω ≤ v·Ω_max (docs/model.md §1.8). The car is linear, so every output o has the variance

    σ_o² = ∫ |H_o(jω)|² · S(ω) dω

with H_o the output's response to the road elevation (:func:`model.frequency_response`),
and the expected damper power (docs/model.md §3.1) is

    E[P] = c · E[v_d²] = c · ∫ |jω·H_rel(jω)|² · S(ω) dω,     H_rel = (Y1 − Y2)/Y0

The damper velocity is Gaussian with zero mean, so E[P²] = 3·c²·σ_v⁴ and the RMS of P(t)
is √3·E[P].

The integrals are computed by composite 16-point Gauss-Legendre quadrature in log ω, on
panels of 0.05 in ln ω refined to a quarter of the damping ratio around each mode: the
integrands are smooth rational functions times a power law, and the result is accurate
to far better than 1e-6 relative (the tests check it against adaptive quadrature, the
closed form and a Lyapunov solution).

Two independent checks are provided: the closed form E[P] = (π/2)·k2·Φ0·v of w = 2 on an
unbounded band (:func:`white_noise_mean_power_w`), and the stationary covariance of a
Lyapunov equation driven by the white road velocity of w = 2 (:func:`lyapunov_covariance`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.signal

from quarter_car_node.iso2631 import wk_magnitude
from quarter_car_node.model import Output, frequency_response, modes, state_space
from quarter_car_node.vehicle import VehicleParams
from road_profile_node import iso8608
from road_profile_node.road import RoadSpec

FloatArray = npt.NDArray[np.float64]

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(16)
_BASE_STEP_LN = 0.05


class OracleError(ValueError):
    """A bad argument to the oracle (speed, road, output)."""


def _speed(speed_mps: float) -> float:
    if not (isinstance(speed_mps, (int, float)) and math.isfinite(speed_mps) and speed_mps > 0):
        raise OracleError(f"speed_mps must be a positive finite number (m/s), got {speed_mps!r}")
    return float(speed_mps)


def temporal_band_rad_s(road: RoadSpec, speed_mps: float) -> tuple[float, float]:
    """The road band seen in time, (v·Ω_min, v·Ω_max) (rad/s)."""
    v = _speed(speed_mps)
    return v * road.omega_min, v * road.omega_max


def _quadrature_nodes(
    vehicle: VehicleParams, lo: float, hi: float, damping_ns_per_m: float | None
) -> tuple[FloatArray, FloatArray]:
    """Nodes ω (rad/s) and weights for ∫ f(ω) dω = Σ w_i·ω_i·f(ω_i) over [lo, hi]."""
    a, b = math.log(lo), math.log(hi)
    edges = [np.linspace(a, b, max(2, math.ceil((b - a) / _BASE_STEP_LN) + 1))]
    m = modes(vehicle, damping_ns_per_m)
    for mode in (m.body, m.wheel):
        zeta = min(max(mode.damping_ratio, 1e-6), 1.0)
        centre = math.log(2.0 * math.pi * mode.natural_frequency_hz)
        half = max(0.5, 12.0 * zeta)
        step = min(_BASE_STEP_LN, zeta / 4.0)
        left, right = max(a, centre - half), min(b, centre + half)
        if right > left:
            edges.append(np.linspace(left, right, math.ceil((right - left) / step) + 1))
    grid = np.unique(np.concatenate(edges))
    width = np.diff(grid)
    mid = 0.5 * (grid[1:] + grid[:-1])
    ln_nodes = (mid[:, None] + 0.5 * width[:, None] * _GL_NODES[None, :]).ravel()
    weights = (0.5 * width[:, None] * _GL_WEIGHTS[None, :]).ravel()
    omega = np.exp(ln_nodes)
    return omega, weights * omega


def spectral_integral(
    vehicle: VehicleParams,
    road: RoadSpec,
    speed_mps: float,
    integrand: Callable[[FloatArray], FloatArray],
    damping_ns_per_m: float | None = None,
) -> float:
    """∫ integrand(ω)·S(ω) dω over the road band seen at speed v (rad/s).

    Args:
        vehicle: Vehicle (its modes place the quadrature refinement).
        road: Road PSD and band.
        speed_mps: Vehicle speed (m/s), > 0.
        integrand: Vectorised function of ω (rad/s), e.g. a squared frequency response.
        damping_ns_per_m: Suspension damping of the car (N·s/m); the vehicle's c1 if None.
    """
    v = _speed(speed_mps)
    lo, hi = temporal_band_rad_s(road, v)
    omega, weights = _quadrature_nodes(vehicle, lo, hi, damping_ns_per_m)
    s = road.psd(np.clip(omega / v, road.omega_min, road.omega_max)) / v
    return float(np.sum(weights * integrand(omega) * s))


def output_psd(
    vehicle: VehicleParams,
    output: str | Output,
    road: RoadSpec,
    speed_mps: float,
    omega_rad_s: npt.ArrayLike,
    damping_ns_per_m: float | None = None,
    weighted: bool = False,
) -> FloatArray:
    """One-sided PSD |H_o(jω)|²·S(ω) of an output (unit²·s/rad) at ω (rad/s).

    Args:
        vehicle: Vehicle parameters.
        output: One of :class:`~quarter_car_node.model.Output`.
        road: Road PSD.
        speed_mps: Vehicle speed (m/s).
        omega_rad_s: Angular frequencies (rad/s).
        damping_ns_per_m: Suspension damping (N·s/m); the vehicle's c1 if None.
        weighted: Apply the ISO 2631-1 W_k weighting (for body acceleration).
    """
    v = _speed(speed_mps)
    omega = np.asarray(omega_rad_s, dtype=np.float64)
    h2 = _squared_response(vehicle, output, damping_ns_per_m, weighted)(omega)
    out: FloatArray = h2 * road.psd(omega / v) / v
    return out


def _squared_response(
    vehicle: VehicleParams, output: str | Output, damping_ns_per_m: float | None, weighted: bool
) -> Callable[[FloatArray], FloatArray]:
    out = Output.parse(output)

    def h2(omega: FloatArray) -> FloatArray:
        h = frequency_response(vehicle, out, omega, "road", damping_ns_per_m)
        mag2: FloatArray = np.abs(h) ** 2
        if weighted:
            mag2 = mag2 * wk_magnitude(omega / (2.0 * math.pi)) ** 2
        return mag2

    return h2


def output_variance(
    vehicle: VehicleParams,
    output: str | Output,
    road: RoadSpec,
    speed_mps: float,
    damping_ns_per_m: float | None = None,
    weighted: bool = False,
) -> float:
    """Variance σ_o² of an output (unit²) over the road band; W_k-weighted if asked."""
    return spectral_integral(
        vehicle,
        road,
        speed_mps,
        _squared_response(vehicle, output, damping_ns_per_m, weighted),
        damping_ns_per_m,
    )


def expected_damper_power_w(
    vehicle: VehicleParams,
    road: RoadSpec,
    speed_mps: float,
    damping_ns_per_m: float | None = None,
) -> float:
    """E[P] = c·E[v_d²] (W), the mean power dissipated in the suspension damper.

    Args:
        vehicle: Vehicle parameters.
        road: Road PSD and band.
        speed_mps: Vehicle speed (m/s), > 0.
        damping_ns_per_m: Damping c (N·s/m) of the car and of the power; c1 if None.
    """
    c = vehicle.c1 if damping_ns_per_m is None else float(damping_ns_per_m)
    return c * output_variance(vehicle, Output.DAMPER_VELOCITY, road, speed_mps, c)


@dataclass(frozen=True)
class RideStatistics:
    """Stationary statistics of the passive quarter car on a road at a speed.

    Attributes:
        mean_power_w: E[P], mean damper power (W).
        rms_power_w: RMS of P(t) = √3·E[P] (W).
        rms_damper_velocity_mps: RMS of v_d (m/s).
        rms_body_acceleration_mps2: RMS body acceleration, unweighted (m/s²).
        rms_weighted_body_acceleration_mps2: RMS of the ISO 2631-1 W_k-weighted body
            acceleration (m/s²).
        rms_dynamic_tyre_load_n: RMS dynamic tyre load (N).
        relative_tyre_load: RMS dynamic tyre load over the static load (m1 + m2)·g.
        rms_travel_m: RMS suspension travel (m).
    """

    mean_power_w: float
    rms_power_w: float
    rms_damper_velocity_mps: float
    rms_body_acceleration_mps2: float
    rms_weighted_body_acceleration_mps2: float
    rms_dynamic_tyre_load_n: float
    relative_tyre_load: float
    rms_travel_m: float


def ride_statistics(
    vehicle: VehicleParams,
    road: RoadSpec,
    speed_mps: float,
    damping_ns_per_m: float | None = None,
) -> RideStatistics:
    """Every statistic of :class:`RideStatistics` from the spectral integrals.

    Args:
        vehicle: Vehicle parameters.
        road: Road PSD and band.
        speed_mps: Vehicle speed (m/s), > 0.
        damping_ns_per_m: Suspension damping c (N·s/m); the vehicle's c1 if None.

    Raises:
        OracleError: for a non-positive speed.
    """
    c = vehicle.c1 if damping_ns_per_m is None else float(damping_ns_per_m)

    def var(output: Output, weighted: bool = False) -> float:
        return output_variance(vehicle, output, road, speed_mps, c, weighted)

    var_vd = var(Output.DAMPER_VELOCITY)
    rms_load = math.sqrt(var(Output.DYNAMIC_TYRE_LOAD))
    return RideStatistics(
        mean_power_w=c * var_vd,
        rms_power_w=math.sqrt(3.0) * c * var_vd,
        rms_damper_velocity_mps=math.sqrt(var_vd),
        rms_body_acceleration_mps2=math.sqrt(var(Output.BODY_ACCELERATION)),
        rms_weighted_body_acceleration_mps2=math.sqrt(var(Output.BODY_ACCELERATION, True)),
        rms_dynamic_tyre_load_n=rms_load,
        relative_tyre_load=rms_load / vehicle.static_tyre_load_n,
        rms_travel_m=math.sqrt(var(Output.SUSPENSION_TRAVEL)),
    )


def damper_power_psd(
    vehicle: VehicleParams,
    road: RoadSpec,
    speed_mps: float,
    df_hz: float = 0.01,
    damping_ns_per_m: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """One-sided PSD of the fluctuation P(t) − E[P] of the damper power (W²/Hz).

    For a zero-mean Gaussian v_d with autocovariance R(τ), P = c·v_d² has autocovariance
    2·c²·R(τ)², so its two-sided PSD is 2·c²·(S_v ⋆ S_v) with S_v the two-sided PSD of v_d,
    and the one-sided one 4·c²·(S_v ⋆ S_v)(f) for f > 0 (the mean E[P] is a line at f = 0,
    not included). Its integral is Var(P) = 2·E[P]².

    Args:
        vehicle: Vehicle parameters.
        road: Road PSD and band.
        speed_mps: Vehicle speed (m/s), > 0.
        df_hz: Frequency step of the convolution grid (Hz), > 0.
        damping_ns_per_m: Damping c (N·s/m); the vehicle's c1 if None.

    Returns:
        (f, G): frequencies 0 ≤ f ≤ 2·v·Ω_max/(2π) (Hz) and the PSD (W²/Hz).

    Raises:
        OracleError: for a non-positive speed or frequency step.
    """
    v = _speed(speed_mps)
    if not (math.isfinite(df_hz) and df_hz > 0.0):
        raise OracleError(f"df_hz must be a positive finite number (Hz), got {df_hz!r}")
    c = vehicle.c1 if damping_ns_per_m is None else float(damping_ns_per_m)
    f_top = v * road.omega_max / (2.0 * math.pi)
    k = math.ceil(f_top / df_hz)
    f = df_hz * np.arange(-k, k + 1, dtype=np.float64)
    omega = 2.0 * math.pi * np.abs(f)
    s_omega = output_psd(vehicle, Output.DAMPER_VELOCITY, road, v, omega, c)
    two_sided = math.pi * s_omega  # per Hz, over −∞ < f < ∞
    conv = scipy.signal.fftconvolve(two_sided, two_sided) * df_hz  # at −2k..2k steps
    f_out = df_hz * np.arange(0, 2 * k + 1, dtype=np.float64)
    g = 4.0 * c * c * np.clip(conv[2 * k :], 0.0, None)
    return f_out, np.asarray(g, dtype=np.float64)


# --------------------------------------------------------------------------- checks


def white_noise_mean_power_w(vehicle: VehicleParams, phi0: float, speed_mps: float) -> float:
    """Closed form E[P] = (π/2)·k2·Φ0·Ω0²·v (W) for w = 2 on an unbounded band, c2 = 0.

    Independent of m1, m2, k1 and c1 (docs/model.md §3.2).

    Raises:
        OracleError: for a non-positive Φ0 or speed, or a tyre damping c2 ≠ 0.
    """
    if vehicle.c2 != 0.0:
        raise OracleError(
            f"the closed form holds for c2 = 0 only, got c2 = {vehicle.c2!r} N·s/m; "
            "use lyapunov_covariance"
        )
    if not (math.isfinite(phi0) and phi0 > 0.0):
        raise OracleError(f"phi0 must be a positive finite number (m³/rad), got {phi0!r}")
    v = _speed(speed_mps)
    return 0.5 * math.pi * vehicle.k2 * phi0 * iso8608.OMEGA0_RAD_PER_M**2 * v


def lyapunov_covariance(
    vehicle: VehicleParams,
    phi0: float,
    speed_mps: float,
    damping_ns_per_m: float | None = None,
) -> FloatArray:
    """Stationary covariance of z = [y1 − y0, y2 − y0, ẏ1, ẏ2] for w = 2, unbounded band.

    For w = 2 the road velocity ẏ0 is white noise with one-sided PSD Φ0·Ω0²·v per rad/s,
    i.e. intensity q = π·Φ0·Ω0²·v (E[ẏ0(t)·ẏ0(t+τ)] = q·δ(τ)). In relative coordinates
    ż = A·z + G·ẏ0 with the car's A and G = [−1, −1, 0, c2/m2], and the covariance solves
    A·P + P·Aᵀ + q·G·Gᵀ = 0.

    Raises:
        OracleError: for a non-positive Φ0 or speed.
    """
    if not (math.isfinite(phi0) and phi0 > 0.0):
        raise OracleError(f"phi0 must be a positive finite number (m³/rad), got {phi0!r}")
    v = _speed(speed_mps)
    ss = state_space(vehicle, damping_ns_per_m)
    g = np.array([-1.0, -1.0, 0.0, vehicle.c2 / vehicle.m2])
    q = math.pi * phi0 * iso8608.OMEGA0_RAD_PER_M**2 * v
    cov = scipy.linalg.solve_continuous_lyapunov(ss.A, -q * np.outer(g, g))
    return np.asarray(0.5 * (cov + cov.T), dtype=np.float64)


def lyapunov_mean_power_w(
    vehicle: VehicleParams,
    phi0: float,
    speed_mps: float,
    damping_ns_per_m: float | None = None,
) -> float:
    """E[P] = c·Var(ẏ2 − ẏ1) (W) from :func:`lyapunov_covariance` (w = 2, unbounded band)."""
    c = vehicle.c1 if damping_ns_per_m is None else float(damping_ns_per_m)
    cov = lyapunov_covariance(vehicle, phi0, speed_mps, c)
    e = np.array([0.0, 0.0, -1.0, 1.0])
    return float(c * e @ cov @ e)
