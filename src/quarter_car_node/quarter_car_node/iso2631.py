"""ISO 2631-1 frequency weighting W_k (vertical whole-body vibration, seated comfort).

ISO 2631-1:1997, Annex A, defines each weighting as a product of analog filters in
s = j·2π·f:

    band limiting   H_h = s² / (s² + √2·ω1·s + ω1²)            (high-pass, Q = 1/√2)
                    H_l = ω2² / (s² + √2·ω2·s + ω2²)           (low-pass,  Q = 1/√2)
    a-v transition  H_t = (1 + s/ω3) / (1 + s/(Q4·ω4) + s²/ω4²)
    upward step     H_s = (s² + s·ω5/Q5 + ω5²) / (s² + s·ω6/Q6 + ω6²)

with, for W_k, f1 = 0.4 Hz, f2 = 100 Hz, f3 = f4 = 12.5 Hz, Q4 = 0.63, f5 = 2.37 Hz,
Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91 (ωi = 2π·fi). The step's gain rises from (f5/f6)² ≈ 0.5
below a few Hz to 1 above, which is why W_k is about 0.48 at 1 Hz and about 1.05 at 6.3 Hz.
Evaluated at the nominal one-third-octave frequencies, this product reproduces the W_k
column of the standard's Table 3 to its three printed digits (for example 0.482 at 1 Hz,
1.054 at 6.3 Hz, 0.988 at 10 Hz, 0.405 at 31.5 Hz): the unit tests check it.

For time series the analog filter is mapped to a digital one by the bilinear transform,
each second-order section pre-warped at its own corner frequency, so that every corner is
exact. The digital magnitude then differs from |W_k| by at most 0.005 (0.5 % of the peak)
anywhere below the Nyquist frequency for fs ≥ 1 kHz, and by at most about 0.012 below fs/10
for lower rates (measured in the unit tests). When the 100 Hz band limit is not below
0.45·fs it is left out: the sampling already limits the band.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.signal

FloatArray = npt.NDArray[np.float64]


class WeightingError(ValueError):
    """A bad argument to the frequency weighting (sampling rate, frequencies, signal)."""


@dataclass(frozen=True)
class WeightingConstants:
    """Constants of one ISO 2631-1 weighting (Hz and dimensionless quality factors)."""

    f1_hz: float
    f2_hz: float
    f3_hz: float
    f4_hz: float
    q4: float
    f5_hz: float
    q5: float
    f6_hz: float
    q6: float


WK = WeightingConstants(
    f1_hz=0.4,
    f2_hz=100.0,
    f3_hz=12.5,
    f4_hz=12.5,
    q4=0.63,
    f5_hz=2.37,
    q5=0.91,
    f6_hz=3.35,
    q6=0.91,
)
"""W_k of ISO 2631-1:1997 Table A.1 (vertical, z-axis, seated, standing and recumbent)."""

_SQRT2 = math.sqrt(2.0)


def _sections(c: WeightingConstants) -> list[tuple[list[float], list[float], float]]:
    """Analog sections (num, den, pre-warp frequency in Hz), polynomials highest first."""
    w1, w2, w3, w4 = (2 * math.pi * f for f in (c.f1_hz, c.f2_hz, c.f3_hz, c.f4_hz))
    w5, w6 = 2 * math.pi * c.f5_hz, 2 * math.pi * c.f6_hz
    return [
        ([1.0, 0.0, 0.0], [1.0, _SQRT2 * w1, w1 * w1], c.f1_hz),
        ([w2 * w2], [1.0, _SQRT2 * w2, w2 * w2], c.f2_hz),
        ([1.0 / w3, 1.0], [1.0 / (w4 * w4), 1.0 / (c.q4 * w4), 1.0], c.f4_hz),
        ([1.0, w5 / c.q5, w5 * w5], [1.0, w6 / c.q6, w6 * w6], math.sqrt(c.f5_hz * c.f6_hz)),
    ]


def weighting_response(
    f_hz: npt.ArrayLike, constants: WeightingConstants = WK
) -> npt.NDArray[np.complex128]:
    """Complex analog response W(j·2π·f) of the weighting.

    Args:
        f_hz: Frequencies (Hz), ≥ 0.
        constants: The weighting (W_k by default).

    Raises:
        WeightingError: if a frequency is negative or not finite.
    """
    f = np.asarray(f_hz, dtype=np.float64)
    if not (np.all(np.isfinite(f)) and np.all(f >= 0.0)):
        raise WeightingError("weighting frequencies must be finite and >= 0 (Hz)")
    s = 2j * np.pi * f
    h = np.ones(f.shape, dtype=np.complex128)
    for num, den, _ in _sections(constants):
        h = h * np.polyval(num, s) / np.polyval(den, s)
    return h


def wk_magnitude(f_hz: npt.ArrayLike) -> FloatArray:
    """|W_k(f)| (dimensionless) at frequencies f (Hz)."""
    return np.asarray(np.abs(weighting_response(f_hz, WK)), dtype=np.float64)


def digital_weighting_sos(fs_hz: float, constants: WeightingConstants = WK) -> FloatArray:
    """Second-order sections of the digital weighting filter at sampling rate fs (Hz).

    Bilinear transform, each section pre-warped at its corner frequency; the low-pass band
    limit is omitted when its corner is not below 0.45·fs.

    Raises:
        WeightingError: if fs is not positive and finite, or too low for the weighting
            (it must exceed 4 times the highest corner other than the band limit).
    """
    if not (isinstance(fs_hz, (int, float)) and math.isfinite(fs_hz) and fs_hz > 0.0):
        raise WeightingError(f"sampling rate fs_hz must be positive and finite, got {fs_hz!r}")
    highest = max(constants.f1_hz, constants.f4_hz, constants.f6_hz)
    if fs_hz <= 4.0 * highest:
        raise WeightingError(
            f"sampling rate {fs_hz!r} Hz is too low for the weighting: it must exceed "
            f"{4.0 * highest:g} Hz (4 × its highest corner {highest:g} Hz)"
        )
    sos_rows = []
    for index, (num, den, f_warp) in enumerate(_sections(constants)):
        if index == 1 and f_warp >= 0.45 * fs_hz:
            continue
        w_warp = 2 * math.pi * f_warp
        fs_eff = w_warp / (2.0 * math.tan(w_warp / (2.0 * fs_hz)))
        b, a = scipy.signal.bilinear(num, den, fs=fs_eff)  # both of length 3 (den of order 2)
        sos_rows.append(np.concatenate([b / a[0], a / a[0]]))
    return np.asarray(np.vstack(sos_rows), dtype=np.float64)


def weight_signal(
    acceleration_mps2: npt.ArrayLike, fs_hz: float, constants: WeightingConstants = WK
) -> FloatArray:
    """Frequency-weighted acceleration a_w(t) (m/s²), filtered along the last axis.

    Args:
        acceleration_mps2: Acceleration samples (m/s²), shape (..., N).
        fs_hz: Sampling rate (Hz).
        constants: The weighting (W_k by default).

    Raises:
        WeightingError: on a bad sampling rate or a non-finite signal.
    """
    a = np.asarray(acceleration_mps2, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise WeightingError("the acceleration signal must be finite")
    sos = digital_weighting_sos(fs_hz, constants)
    return np.asarray(scipy.signal.sosfilt(sos, a, axis=-1), dtype=np.float64)


def weighted_rms(
    acceleration_mps2: npt.ArrayLike,
    fs_hz: float,
    settle_s: float = 0.0,
    constants: WeightingConstants = WK,
) -> FloatArray:
    """RMS of the weighted acceleration a_w (m/s²) along the last axis (ISO 2631-1 eq. 1).

    Args:
        acceleration_mps2: Acceleration samples (m/s²), shape (..., N).
        fs_hz: Sampling rate (Hz).
        settle_s: Time at the start left out of the RMS, for the filter to settle (s).
        constants: The weighting (W_k by default).

    Raises:
        WeightingError: on a bad sampling rate, a bad settling time or a non-finite signal.
    """
    if not (math.isfinite(settle_s) and settle_s >= 0.0):
        raise WeightingError(f"settle_s must be finite and >= 0 (s), got {settle_s!r}")
    aw = weight_signal(acceleration_mps2, fs_hz, constants)
    skip = round(settle_s * fs_hz)
    if skip >= aw.shape[-1]:
        raise WeightingError(
            f"settle_s {settle_s!r} s leaves no samples of a {aw.shape[-1]}-sample signal"
        )
    return np.asarray(np.sqrt(np.mean(aw[..., skip:] ** 2, axis=-1)), dtype=np.float64)
