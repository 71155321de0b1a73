"""Road core: PSD spec, realisation, chirp-z fast path and evaluation under a moving wheel.

The reference everywhere is the literal sum of docs/model.md §1.4, written out here
independently of the library: z(s) = Σ A_i sin(Ω_i s − ψ_i) + Σ A_i sin ψ_i.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import pytest
import scipy.integrate
from hypothesis import given, settings
from hypothesis import strategies as st

from road_profile_node import iso8608
from road_profile_node.road import (
    RoadParameterError,
    RoadRealisation,
    RoadSpec,
    RoadTrack,
    check_sampling,
    distances_for_speed,
    generate_profile,
)

SETTINGS = settings(max_examples=20, deadline=None)


def literal_sum(road: RoadRealisation, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The elevation of docs/model.md §1.4 and its derivative, term by term (sin and cos)."""
    phase = np.multiply.outer(np.asarray(s, dtype=float), road.wavenumbers) - road.phases
    z = np.sin(phase) @ road.amplitudes + road.amplitudes @ np.sin(road.phases)
    slope = np.cos(phase) @ (road.amplitudes * road.wavenumbers)
    return z, slope


def rms(road: RoadRealisation) -> tuple[float, float]:
    """Theoretical RMS of elevation (m) and slope of the realisation."""
    a, om = road.amplitudes, road.wavenumbers
    return math.sqrt(0.5 * np.sum(a**2)), math.sqrt(0.5 * np.sum((a * om) ** 2))


def small_spec(**kw: float) -> RoadSpec:
    """A spec with ~1000 components, cheap for the literal sum."""
    base = {"omega_min": 0.05, "omega_max": 50.0, "d_omega": 0.05}
    base.update(kw)
    return RoadSpec.from_class("C", **base)


# ------------------------------------------------------------------------ RoadSpec


def test_from_class_gives_the_iso_geometric_means() -> None:
    for i, letter in enumerate("ABCDEFGH"):
        assert RoadSpec.from_class(letter).phi0 == pytest.approx(1e-6 * 4**i, rel=1e-15)
    assert RoadSpec.from_class("c", waviness=2.5).waviness == 2.5


@pytest.mark.parametrize("letter", ["Z", "", "AB", "1"])
def test_unknown_class_is_rejected_with_the_allowed_letters(letter: str) -> None:
    with pytest.raises(RoadParameterError, match=r"A, B, C, D, E, F, G, H") as info:
        RoadSpec.from_class(letter)
    assert repr(letter) in str(info.value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"phi0": 0.0}, r"phi0 must be .*> 0 m³/rad, got 0\.0"),
        ({"phi0": -1e-6}, r"phi0 .*got -1e-06"),
        ({"phi0": math.nan}, r"phi0 .*got nan"),
        ({"phi0": math.inf}, r"phi0 .*got inf"),
        ({"phi0": "rough"}, r"phi0 must be a number"),
        ({"phi0": 1e-6, "omega_min": 0.0}, r"omega_min .*> 0 rad/m, got 0\.0"),
        ({"phi0": 1e-6, "omega_min": 5.0, "omega_max": 5.0}, r"omega_max .*> omega_min = 5\.0"),
        ({"phi0": 1e-6, "omega_min": 5.0, "omega_max": 1.0}, r"got 1\.0 .*omega_min < omega_max"),
        ({"phi0": 1e-6, "d_omega": 0.0}, r"d_omega .*> 0 rad/m, got 0\.0"),
        ({"phi0": 1e-6, "d_omega": -0.01}, r"d_omega .*got -0\.01"),
        ({"phi0": 1e-6, "d_omega": 500.0}, r"d_omega must be at most twice the band"),
        ({"phi0": 1e-6, "d_omega": 1e-6}, r"at most 10000000 are allowed"),
        ({"phi0": 1e-6, "waviness": math.nan}, r"waviness must be a finite number"),
        ({"phi0": 1e-6, "amplitude_rule": "trapezoid"}, r"'cell' or 'midpoint'"),
    ],
)
def test_bad_spec_values_are_named(kwargs: dict[str, object], pattern: str) -> None:
    with pytest.raises(RoadParameterError, match=pattern):
        RoadSpec(**kwargs)  # type: ignore[arg-type]


def test_psd_is_the_power_law_inside_the_band_and_zero_outside() -> None:
    spec = RoadSpec(phi0=3e-6, waviness=2.3, omega_min=0.1, omega_max=20.0)
    om = np.array([0.05, 0.1, 1.0, 2.0, 20.0, 20.1, -1.0])
    phi = spec.psd(om)
    expected = [0.0, 3e-6 * 0.1**-2.3, 3e-6, 3e-6 * 2.0**-2.3, 3e-6 * 20.0**-2.3, 0.0, 0.0]
    # numpy's vectorised power is within 4 ULP of the correctly rounded value on any x86-64
    # CPU (SVML on AVX-512, libm below), the scalar ** within 1: 1e-14 is ~45 ULP.
    np.testing.assert_allclose(phi, expected, rtol=1e-14)


@SETTINGS
@given(
    w=st.floats(0.5, 4.0) | st.sampled_from([1.0, 1.0 + 1e-13, 2.0]),
    lo=st.floats(0.005, 1.0),
    span=st.floats(0.5, 200.0),
)
def test_variance_is_the_integral_of_the_psd(w: float, lo: float, span: float) -> None:
    spec = RoadSpec(phi0=1e-5, waviness=w, omega_min=lo, omega_max=lo + span, d_omega=span / 7)
    numeric, _ = scipy.integrate.quad(
        lambda x: float(spec.psd(x)), lo, lo + span, points=[lo * 10], limit=200, epsabs=0
    )
    assert spec.variance() == pytest.approx(numeric, rel=1e-9)


def test_default_grid_is_midpoints_of_equal_cells_covering_the_band() -> None:
    spec = RoadSpec.from_class("C")
    om = spec.wavenumbers()
    assert spec.n_components == om.size == 9999
    assert spec.step == pytest.approx(0.01, rel=1e-12)
    assert om[0] == pytest.approx(0.015, rel=1e-12)
    assert om[-1] == pytest.approx(99.995, rel=1e-12)
    np.testing.assert_allclose(np.diff(om), spec.step, rtol=1e-9)
    # A request that does not divide the band: cells stay equal and cover it exactly.
    odd = RoadSpec(phi0=1e-6, omega_min=0.0628, omega_max=62.8, d_omega=0.01)
    assert odd.n_components == round((62.8 - 0.0628) / 0.01)
    assert odd.step * odd.n_components == pytest.approx(62.8 - 0.0628, rel=1e-14)
    assert abs(odd.step - 0.01) <= 0.005


def test_cell_amplitudes_carry_exactly_the_band_variance() -> None:
    for w in (1.0, 2.0, 3.0):
        spec = RoadSpec(phi0=2e-5, waviness=w)
        half_sum = 0.5 * float(np.sum(spec.amplitudes() ** 2))
        assert half_sum == pytest.approx(spec.variance(), rel=1e-11)


def test_midpoint_amplitudes_are_the_literal_spec_formula() -> None:
    spec = RoadSpec(phi0=2e-5, amplitude_rule="midpoint")
    om = spec.wavenumbers()
    literal = np.sqrt(2.0 * 2e-5 * om**-2.0 * spec.step)
    # The same few operations in another order, power within 4 ULP (see above): 1e-13.
    np.testing.assert_allclose(spec.amplitudes(), literal, rtol=1e-13)
    cell = RoadSpec(phi0=2e-5).amplitudes()
    # They differ in the lowest cells only: by w(w+1)/24·(ΔΩ/Ω)² in power.
    ratio = (cell / literal) ** 2
    np.testing.assert_allclose(ratio[100:], 1.0 + 0.25 * (spec.step / om[100:]) ** 2, rtol=1e-6)
    assert ratio[0] > 1.05


# ------------------------------------------------------------------------ realisation


def test_profile_starts_at_zero_and_is_reproducible_by_seed() -> None:
    spec = small_spec()
    a, b, c = RoadRealisation(spec, 7), RoadRealisation(spec, 7), RoadRealisation(spec, 8)
    s = np.linspace(0.0, 300.0, 501)
    assert abs(float(a.elevation(0.0))) < 1e-15
    assert a.elevation_uniform(0.0, 0.5, 3)[0] == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_array_equal(a.elevation(s), b.elevation(s))
    assert np.max(np.abs(a.elevation(s) - c.elevation(s))) > 0.1 * rms(a)[0]
    np.testing.assert_array_equal(a.phases, np.random.default_rng(7).uniform(0, 2 * np.pi, 999))


def test_direct_sum_equals_the_literal_sum_at_arbitrary_distances() -> None:
    road = RoadRealisation(RoadSpec.from_class("D", omega_min=0.02, d_omega=0.02), 3)
    s = np.random.default_rng(0).uniform(-50.0, 4000.0, 700)
    z_ref, slope_ref = literal_sum(road, s)
    z, slope = road.elevation_and_slope(s)
    z_rms, slope_rms = rms(road)
    assert np.max(np.abs(z - z_ref)) < 1e-11 * z_rms
    assert np.max(np.abs(slope - slope_ref)) < 1e-10 * slope_rms
    np.testing.assert_allclose(road.elevation(s.reshape(35, 20)), z.reshape(35, 20), 1e-12)
    np.testing.assert_allclose(road.slope(s), slope, rtol=1e-12, atol=1e-15 * slope_rms)


def test_slope_is_the_derivative_of_the_elevation() -> None:
    road = RoadRealisation(small_spec(), 11)
    s = np.linspace(10.0, 60.0, 200)
    h = 1e-4
    numeric = (road.elevation(s + h) - road.elevation(s - h)) / (2 * h)
    # Central difference error ≈ h²/6·z''' ≤ h²/6·Σ A Ω³.
    bound = h**2 / 6 * float(np.sum(road.amplitudes * road.wavenumbers**3))
    assert np.max(np.abs(road.slope(s) - numeric)) < bound + 1e-9


@SETTINGS
@given(
    s0=st.floats(-1000.0, 10_000.0),
    ds=st.floats(1e-3, 0.5),
    n=st.integers(1, 2500),
    block=st.sampled_from([None, 1, 97, 1000]),
    w=st.floats(1.0, 3.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_chirp_z_equals_the_direct_sum(
    s0: float, ds: float, n: int, block: int | None, w: float, seed: int
) -> None:
    spec = RoadSpec(phi0=1e-5, waviness=w, omega_min=0.03, omega_max=80.0, d_omega=0.1)
    road = RoadRealisation(spec, seed, block_samples=block)
    z, slope = road.elevation_and_slope_uniform(s0, ds, n)
    z_ref, slope_ref = literal_sum(road, s0 + ds * np.arange(n))
    z_rms, slope_rms = rms(road)
    assert z.shape == slope.shape == (n,)
    assert np.max(np.abs(z - z_ref)) <= 1e-9 * z_rms
    assert np.max(np.abs(slope - slope_ref)) <= 1e-9 * slope_rms
    np.testing.assert_allclose(road.elevation_uniform(s0, ds, n), z, 0, 1e-13 * z_rms)
    np.testing.assert_allclose(road.slope_uniform(s0, ds, n), slope, 0, 1e-13 * slope_rms)


def test_chirp_z_on_the_default_spec_over_many_blocks() -> None:
    road = RoadRealisation(RoadSpec.from_class("C"), 5)
    n = 200_000  # 3 blocks of 8·K samples, the last one partial
    z = road.elevation_uniform(2500.0, 0.01, n)
    pick = np.random.default_rng(1).choice(n, 300, replace=False)
    z_ref, _ = literal_sum(road, 2500.0 + 0.01 * pick)
    assert np.max(np.abs(z[pick] - z_ref)) <= 1e-9 * rms(road)[0]


def test_uniform_grid_arguments_are_checked() -> None:
    road = RoadRealisation(small_spec(), 0)
    assert road.elevation_uniform(0.0, 0.1, 0).shape == (0,)
    with pytest.raises(RoadParameterError, match=r"ds must be .*> 0 m, got 0\.0"):
        road.elevation_uniform(0.0, 0.0, 10)
    with pytest.raises(RoadParameterError, match=r"n must be an integer ≥ 0 samples, got -1"):
        road.elevation_uniform(0.0, 0.1, -1)
    with pytest.raises(RoadParameterError, match=r"s0 must be a finite distance"):
        road.elevation_uniform(math.inf, 0.1, 3)
    with pytest.raises(RoadParameterError, match=r"distances s must be finite"):
        road.elevation([0.0, math.nan])
    with pytest.raises(RoadParameterError, match=r"block_samples must be an integer ≥ 1"):
        RoadRealisation(small_spec(), 0, block_samples=0)
    with pytest.raises(RoadParameterError, match=r"spec must be a RoadSpec"):
        RoadRealisation(1e-6, 0)  # type: ignore[arg-type]


@SETTINGS
@given(factor=st.floats(1e-3, 1e3), seed=st.integers(0, 1000))
def test_elevation_scales_with_the_square_root_of_phi0(factor: float, seed: int) -> None:
    base = small_spec()
    scaled = RoadSpec(base.phi0 * factor, omega_min=0.05, omega_max=50.0, d_omega=0.05)
    z1 = RoadRealisation(base, seed).elevation_uniform(3.0, 0.02, 400)
    z2 = RoadRealisation(scaled, seed).elevation_uniform(3.0, 0.02, 400)
    np.testing.assert_allclose(z2, math.sqrt(factor) * z1, rtol=1e-12, atol=1e-15 * factor)


def test_variance_over_one_period_is_the_spec_variance() -> None:
    # Ω_i are odd multiples of ΔΩ/2, so z repeats after 4π/ΔΩ and its sampled variance over
    # one period is exactly ½ΣA² = ∫Φ dΩ (discrete orthogonality, indices below N/2).
    spec = RoadSpec.from_class("C")
    road = RoadRealisation(spec, 2)
    period = 4 * math.pi / spec.step
    n = 1 << 17
    z = road.elevation_uniform(0.0, period / n, n)
    assert float(np.var(z)) == pytest.approx(spec.variance(), rel=1e-9)
    # ...and half a period on, the road is exactly the negated road.
    z_half = road.elevation_uniform(period / 2, period / n, 1000)
    np.testing.assert_allclose(z_half - z_half[0], -(z[:1000] - z[0]), atol=1e-12)


def test_variance_of_a_long_independent_realisation_is_the_spec_variance() -> None:
    # A finer grid (no repeat within 6 km): the spatial variance is a random estimate.
    spec = RoadSpec.from_class("B", omega_max=20.0, d_omega=0.001)
    ratios = [
        np.var(generate_profile(spec, 6000.0, 10.0, seed=k)[1]) / spec.variance() for k in range(4)
    ]
    assert float(np.mean(ratios)) == pytest.approx(1.0, abs=0.1)


# ------------------------------------------------------------------------ profiles


def test_generate_profile_grid_fast_equals_direct() -> None:
    spec = small_spec()
    s, z = generate_profile(spec, 25.0, samples_per_m=40.0, seed=4)
    assert s.size == z.size == 1001
    assert s[0] == 0.0 and s[-1] == pytest.approx(25.0)
    np.testing.assert_allclose(np.diff(s), 1 / 40.0, rtol=1e-9)
    assert z[0] == pytest.approx(0.0, abs=1e-15)
    _, z_direct = generate_profile(spec, 25.0, samples_per_m=40.0, seed=4, method="direct")
    assert np.max(np.abs(z - z_direct)) < 1e-11 * rms(RoadRealisation(spec, 4))[0]


def test_aliasing_is_rejected_naming_both_wavenumbers() -> None:
    spec = RoadSpec.from_class("C")  # omega_max = 100 rad/m: needs > 31.83 samples/m
    with pytest.raises(RoadParameterError, match=r"94\.24.* rad/m must exceed omega_max = 100"):
        generate_profile(spec, 10.0, samples_per_m=30.0)
    with pytest.raises(RoadParameterError, match=r"must be > 31\.83"):
        check_sampling(spec, 31.8)
    assert check_sampling(spec, 31.9) == 31.9


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"length_m": 0.0}, r"length_m must be .*> 0 m, got 0\.0"),
        ({"length_m": -5.0}, r"length_m .*got -5\.0"),
        ({"samples_per_m": 0.0}, r"samples_per_m must be .*> 0 samples/m, got 0\.0"),
        ({"samples_per_m": -100.0}, r"samples_per_m .*got -100\.0"),
        ({"method": "fft"}, r"method must be 'fast' or 'direct', got 'fft'"),
    ],
)
def test_bad_profile_arguments_are_named(kwargs: dict[str, object], pattern: str) -> None:
    args: dict[str, object] = {"length_m": 10.0, "samples_per_m": 100.0}
    args.update(kwargs)
    with pytest.raises(RoadParameterError, match=pattern):
        generate_profile(RoadSpec.from_class("A"), **args)  # type: ignore[arg-type]


# ------------------------------------------------------------------------ moving wheel


def test_distances_for_speed_is_the_trapezoidal_integral() -> None:
    np.testing.assert_allclose(distances_for_speed([10.0] * 5, 0.1, 2.0), [2, 3, 4, 5, 6])
    # Linear ramp v = t: the trapezoid is exact, s = s0 + t²/2.
    t = np.arange(11) * 0.5
    np.testing.assert_allclose(distances_for_speed(t, 0.5, 1.0), 1.0 + t**2 / 2, rtol=1e-14)
    assert RoadTrack.distances_for_speed([], 0.1).shape == (0,)
    with pytest.raises(RoadParameterError, match=r"speeds must be finite and ≥ 0 m/s, got -1"):
        distances_for_speed([1.0, -1.0], 0.1)
    with pytest.raises(RoadParameterError, match=r"dt_s must be .*> 0 s, got 0\.0"):
        distances_for_speed([1.0], 0.0)


def test_track_samples_uniform_and_nonuniform_distances_exactly() -> None:
    road = RoadRealisation(small_spec(), 9)
    track = RoadTrack(road)
    uniform = 123.0 + 0.0167 * np.arange(300, dtype=np.float64)
    steps = np.random.default_rng(2).uniform(0.0, 0.03, 300)
    ragged = np.asarray(np.cumsum(steps) + 40.0, dtype=np.float64)
    z_rms, slope_rms = rms(road)
    for s in (uniform, ragged, np.array([5.0]), np.array([5.0, 5.0, 5.0])):
        z, slope = track.sample(s)
        z_ref, slope_ref = literal_sum(road, s)
        assert np.max(np.abs(z - z_ref)) <= 1e-9 * z_rms
        assert np.max(np.abs(slope - slope_ref)) <= 1e-9 * slope_rms
    assert track._uniform_step(uniform) == pytest.approx(0.0167)
    assert track._uniform_step(ragged) is None
    # Nearly uniform (1 nm jitter) is not uniform: the chirp-z grid would miss it by 1e-7.
    jitter = uniform + 1e-9 * np.random.default_rng(3).standard_normal(300)
    assert track._uniform_step(jitter) is None
    _, slope = track.sample(jitter)
    assert np.max(np.abs(slope - literal_sum(road, jitter)[1])) <= 1e-9 * slope_rms
    with pytest.raises(RoadParameterError, match=r"must not decrease: s\[2\] = 0\.5 m after"):
        track.sample([0.0, 1.0, 0.5])
    with pytest.raises(RoadParameterError, match=r"distances must be finite"):
        track.sample([0.0, math.inf])


def test_track_advance_follows_the_vehicle_block_by_block() -> None:
    road = RoadRealisation(small_spec(), 9)
    dt = 1e-3
    v = np.concatenate((np.full(40, 15.0), np.linspace(15.0, 25.0, 60), np.full(50, 25.0)))
    s_all = distances_for_speed(np.concatenate(([15.0], v)), dt, 7.0)[1:]
    track = RoadTrack(road, s0_m=7.0)
    parts = [track.advance(v[i : i + 20], dt) for i in range(0, v.size, 20)]
    s = np.concatenate([p.distance_m for p in parts])
    z = np.concatenate([p.elevation_m for p in parts])
    np.testing.assert_allclose(s, s_all, rtol=0, atol=1e-12)
    z_ref, slope_ref = literal_sum(road, s)
    assert np.max(np.abs(z - z_ref)) <= 1e-9 * rms(road)[0]
    assert np.max(np.abs(np.concatenate([p.slope for p in parts]) - slope_ref)) <= (
        1e-9 * rms(road)[1]
    )
    assert track.distance_m == s[-1] and track.speed_mps == 25.0
    assert track.advance([], dt).distance_m.shape == (0,)


def test_track_call_of_1000_uniform_samples_costs_a_fraction_of_the_direct_sum() -> None:
    """At constant speed a block is a uniform grid and goes the chirp-z way; the baseline
    (same process) is the direct sum at the same distances, which gives the same road."""
    road = RoadRealisation(RoadSpec.from_class("C"), 1)  # 10⁴ components
    track = RoadTrack(road)
    speed = np.full(1000, 60 / 3.6)
    track.advance(speed, 1e-3)  # builds and caches the chirp-z plan

    def best_of(n: int, work: Callable[[], object]) -> float:
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            work()
            times.append(time.perf_counter() - t0)
        return min(times)

    samples = track.advance(speed, 1e-3)
    z, slope = road.elevation_and_slope(samples.distance_m)
    assert np.max(np.abs(samples.elevation_m - z)) <= 1e-9 * rms(road)[0]
    assert np.max(np.abs(samples.slope - slope)) <= 1e-9 * rms(road)[1]
    fast = best_of(7, lambda: track.advance(speed, 1e-3))
    direct = best_of(3, lambda: road.elevation_and_slope(samples.distance_m))
    print(f"track block: {fast / direct:.4f} of the direct sum ({direct * 1e3:.0f} ms)")
    # Measured on 2 cores: ~1.1 ms against ~6 ms (0.18). At 10⁴ samples it is 0.02; below
    # ~100 samples the direct sum is cheaper, which is why the road node asks for a chunk of
    # many samples at a time (drive.CHUNK_S), not for each 50-sample block.
    assert fast < 0.5 * direct
    assert len(road._plans) == 1


def test_realisation_and_track_reject_other_types() -> None:
    with pytest.raises(RoadParameterError, match=r"realisation must be a RoadRealisation"):
        RoadTrack(RoadSpec.from_class("A"))  # type: ignore[arg-type]
    assert iso8608.classify_phi0(RoadSpec.from_class("E").phi0) == "E"
