"""The reverse check: Welch PSD, ISO 8608 classifier, PSD check; and the temporal PSD."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
from hypothesis import given, settings
from hypothesis import strategies as st

from road_profile_node import iso8608
from road_profile_node.road import (
    ISO_BAND_RAD_PER_M,
    RoadParameterError,
    RoadSpec,
    check_profile_psd,
    classify_profile,
    generate_profile,
    temporal_psd,
    welch_psd,
)

SETTINGS = settings(max_examples=15, deadline=None)


# ------------------------------------------------------------------------ welch_psd


def test_welch_of_white_noise_has_the_angular_wavenumber_normalisation() -> None:
    # White noise of variance σ² at fs samples/m: Φ = σ²/(π·fs) on 0 < Ω < π·fs.
    rng = np.random.default_rng(0)
    sigma, fs = 0.01, 50.0
    z = sigma * rng.standard_normal(200_000)
    omega, phi = welch_psd(z, fs, segment_length_m=40.0)
    assert omega[0] == pytest.approx(2 * math.pi / 40.0)
    assert omega[-1] == pytest.approx(math.pi * fs)
    assert float(np.mean(phi)) == pytest.approx(sigma**2 / (math.pi * fs), rel=0.02)
    assert float(np.sum(phi) * (omega[1] - omega[0])) == pytest.approx(np.var(z), rel=0.02)


def test_welch_puts_a_sinusoid_power_at_its_wavenumber() -> None:
    fs, amp, om_s = 20.0, 0.03, 2 * math.pi * 1.25  # exactly on a bin of 20 m segments
    s = np.arange(40_000) / fs
    omega, phi = welch_psd(amp * np.sin(om_s * s + 0.3), fs, segment_length_m=20.0)
    peak = int(np.argmax(phi))
    assert omega[peak] == pytest.approx(om_s)
    d_om = omega[1] - omega[0]
    assert float(np.sum(phi[peak - 2 : peak + 3]) * d_om) == pytest.approx(amp**2 / 2, rel=1e-3)


def test_welch_estimate_of_a_class_c_road_lands_on_its_psd() -> None:
    spec = RoadSpec.from_class("C")
    _, z = generate_profile(spec, 1000.0, 100.0, seed=21)
    omega, phi = welch_psd(z, 100.0)
    lo, hi = ISO_BAND_RAD_PER_M
    inside = (omega >= lo) & (omega <= hi)
    ratio = phi[inside] / spec.psd(omega[inside])
    assert float(np.median(ratio)) == pytest.approx(1.0, abs=0.15)
    # Per decade too, not only on the median over the (high-wavenumber heavy) bins.
    for a, b in ((0.1, 1.0), (1.0, 10.0), (10.0, 62.8)):
        band = (omega[inside] >= a) & (omega[inside] < b)
        assert float(np.median(ratio[band])) == pytest.approx(1.0, abs=0.2), (a, b)


def test_welch_rejects_bad_profiles() -> None:
    with pytest.raises(RoadParameterError, match=r"at least 8 samples, got 5"):
        welch_psd(np.zeros(5), 100.0)
    with pytest.raises(RoadParameterError, match=r"elevations must be finite"):
        welch_psd(np.array([0.0] * 9 + [math.nan]), 100.0)
    with pytest.raises(RoadParameterError, match=r"samples_per_m .*got 0\.0"):
        welch_psd(np.zeros(100), 0.0)
    with pytest.raises(RoadParameterError, match=r"segment_length_m .*got -1\.0"):
        welch_psd(np.zeros(100), 10.0, segment_length_m=-1.0)


# ------------------------------------------------------------------------ classifier


@pytest.mark.parametrize("letter", list("ABCDE"))
def test_classifier_names_the_class_of_generated_roads(letter: str) -> None:
    spec = RoadSpec.from_class(letter)
    _, z = generate_profile(spec, 1000.0, 100.0, seed=ord(letter))
    fit = classify_profile(z, 100.0)
    assert fit.road_class == letter
    assert fit.phi0 == pytest.approx(spec.phi0, rel=0.05)
    assert fit.waviness == 2.0
    assert fit.n_bins == 1000  # 0.0628 … 62.8 rad/m at 2π/100 m resolution


def gaussian_road(spec: RoadSpec, n: int, fs: float, seed: int) -> np.ndarray:
    """A Gaussian road of PSD Φ by random complex Fourier amplitudes (not a sinusoid sum)."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    g = 2 * math.pi * spec.psd(2 * math.pi * f)  # one-sided Gd(n) (m³)
    coeff = rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)
    return np.fft.irfft(coeff * np.sqrt(g * f[1] / 4) * n, n)


def test_classifier_is_unbiased_on_gaussian_roads_too() -> None:
    # The log of a Welch estimate of a Gaussian road is biased by ψ(ν/2) − log(ν/2) (−2.8 %
    # here); the fit removes it, so the mean over a few roads lands within ~1 %.
    spec = RoadSpec.from_class("C")
    ratios = [
        classify_profile(gaussian_road(spec, 100_000, 100.0, k), 100.0).phi0 / spec.phi0
        for k in range(6)
    ]
    assert float(np.mean(ratios)) == pytest.approx(1.0, abs=0.012)


def test_classifier_near_a_class_limit_follows_the_fitted_phi0() -> None:
    # 1.6 × the C mean is inside C, 2.5 × is inside D (limits at a factor 2).
    for factor, expected in ((1.6, "C"), (2.5, "D"), (0.4, "B")):
        spec = RoadSpec(phi0=factor * iso8608.phi0_for_class("C"))
        _, z = generate_profile(spec, 1000.0, 100.0, seed=5)
        assert classify_profile(z, 100.0).road_class == expected


@SETTINGS
@given(w=st.floats(1.5, 3.0), seed=st.integers(0, 10_000))
def test_classifier_fits_the_waviness_on_request(w: float, seed: int) -> None:
    spec = RoadSpec(phi0=5e-6, waviness=w, omega_min=0.05, omega_max=40.0, d_omega=0.01)
    _, z = generate_profile(spec, 800.0, 40.0, seed=seed)
    fit = classify_profile(z, 40.0, band=(0.1, 30.0), waviness=None)
    assert fit.waviness == pytest.approx(w, abs=0.08)
    assert fit.phi0 == pytest.approx(5e-6, rel=0.15)


def test_classifier_with_a_wrong_fixed_waviness_misses() -> None:
    # The fixed w is really used: forcing w = 2 on a w = 3 road shifts Φ0 by a lot.
    spec = RoadSpec(phi0=1e-5, waviness=3.0)
    _, z = generate_profile(spec, 500.0, 100.0, seed=1)
    assert classify_profile(z, 100.0, waviness=3.0).phi0 == pytest.approx(1e-5, rel=0.1)
    assert classify_profile(z, 100.0, waviness=2.0).phi0 < 0.3e-5


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"band": (5.0, 1.0)}, r"0 < low < high, got \(5\.0, 1\.0\)"),
        ({"band": (0.0, 1.0)}, r"0 < low < high"),
        ({"band": (400.0, 500.0)}, r"holds 0 Welch bins .*Nyquist 314\.2"),
        ({"waviness": math.inf}, r"waviness must be finite or None"),
    ],
)
def test_classifier_rejects_bad_bands(kwargs: dict[str, object], pattern: str) -> None:
    _, z = generate_profile(RoadSpec.from_class("B"), 50.0, 100.0)
    with pytest.raises(RoadParameterError, match=pattern):
        classify_profile(z, 100.0, **kwargs)  # type: ignore[arg-type]


# ------------------------------------------------------------------------ PSD check


def test_psd_check_passes_the_right_target_and_fails_a_wrong_one() -> None:
    spec = RoadSpec.from_class("D")
    _, z = generate_profile(spec, 1200.0, 100.0, seed=8)
    good = check_profile_psd(spec, z, 100.0)
    assert good.median_ratio == pytest.approx(1.0, abs=0.15)
    assert good.max_log_deviation < 0.3
    assert good.omega[0] >= 2 * 2 * math.pi / 100.0
    assert good.omega[-1] <= spec.omega_max
    np.testing.assert_allclose(good.phi_target, spec.psd(good.omega))
    wrong = check_profile_psd(RoadSpec.from_class("E"), z, 100.0)
    assert wrong.median_ratio == pytest.approx(0.25, rel=0.15)
    steeper = check_profile_psd(RoadSpec(spec.phi0, waviness=2.5), z, 100.0)
    assert steeper.max_log_deviation > 0.5


# ------------------------------------------------------------------------ temporal PSD


def test_temporal_psd_is_the_spatial_psd_seen_at_speed() -> None:
    spec = RoadSpec.from_class("C")
    v = 60 / 3.6
    omega_t = np.array([0.1, 1.0, 10.0, 100.0, 1000.0, 2000.0])
    expected = spec.psd(omega_t / v) / v
    np.testing.assert_allclose(temporal_psd(spec, omega_t, v), expected, rtol=1e-15)
    # w = 2: the road velocity is white, ω²·S(ω) = Φ0·Ω0²·v inside the band.
    inside = (omega_t / v >= spec.omega_min) & (omega_t / v <= spec.omega_max)
    white = omega_t[inside] ** 2 * temporal_psd(spec, omega_t[inside], v)
    # ω²·Φ0·(ω/v)^−2/v in floating point: a vectorised power (≤ 4 ULP on any x86-64 CPU)
    # and four roundings, against Φ0·v: 1e-13 is ~450 ULP.
    np.testing.assert_allclose(white, spec.phi0 * v, rtol=1e-13)
    assert temporal_psd(spec, 2000.0, v) == 0.0  # above v·Ω_max


@SETTINGS
@given(v=st.floats(0.5, 50.0), w=st.floats(1.0, 3.0))
def test_temporal_psd_keeps_the_variance(v: float, w: float) -> None:
    spec = RoadSpec(phi0=1e-5, waviness=w, omega_min=0.1, omega_max=50.0, d_omega=0.1)
    total, _ = scipy.integrate.quad(
        lambda x: float(temporal_psd(spec, x, v)),
        0.1 * v,
        50.0 * v,
        points=[v, 10 * v],
        limit=200,
    )
    assert total == pytest.approx(spec.variance(), rel=1e-7)


@pytest.mark.parametrize("speed", [0.0, -3.0, math.nan])
def test_temporal_psd_rejects_non_positive_speed(speed: float) -> None:
    with pytest.raises(RoadParameterError, match=r"speed_mps must be .*> 0 m/s"):
        temporal_psd(RoadSpec.from_class("A"), [1.0], speed)


# ------------------------------------------------------------------------ iso8608


def test_iso_spatial_frequency_form_agrees_with_the_angular_one() -> None:
    # ISO 8608 states the classes as Gd(n0 = 0.1 cycles/m) = 16, 64, 256 … ×1e-6 m³.
    for i, letter in enumerate("ABCDEFGH"):
        gd = iso8608.gd_n0_from_phi0(iso8608.phi0_for_class(letter))
        assert gd == pytest.approx(16e-6 * 4**i, rel=0.01)
        assert iso8608.phi0_from_gd_n0(gd) == pytest.approx(1e-6 * 4**i, rel=1e-14)
    spec = RoadSpec(phi0=2e-6, waviness=2.7)
    n0 = iso8608.N0_CYCLES_PER_M
    gd_direct = 2 * math.pi * float(spec.psd(2 * math.pi * n0))
    assert iso8608.gd_n0_from_phi0(2e-6, 2.7) == pytest.approx(gd_direct, rel=1e-14)
