"""Benchmark of road generation: the direct sum of sinusoids against the chirp-z method.

One process, one road (class C, the band 0.01-100 rad/m of docs/model.md §1.3 cut into
``n_components`` cells, seed 1), ``n_samples`` elevations at 100 samples per metre. Three
ways of computing the same sum for the same amplitudes and phases:

* **direct**: the vectorised textbook sum z_k = Σ_i A_i·sin(Ω_i·s_k − ψ_i), chunked numpy
  (one sine per sample and component); the reference of the speed-up goal (≥ 100×);
* **factorised**: the exact direct sum the road core uses at arbitrary distances
  (:meth:`RoadRealisation.elevation`: three exponentials per sample, then BLAS);
* **fast**: the chirp-z transform on the uniform grid
  (:meth:`RoadRealisation.elevation_uniform`), timed cold (its plan built in the timing).

Both others must equal the direct sum to 1e-9 of the road's RMS.
"""

from __future__ import annotations

import math
import time

import numpy as np
import numpy.typing as npt

from road_profile_node.road import RoadRealisation, RoadSpec

FloatArray = npt.NDArray[np.float64]

TOLERANCE: float = 1e-9
"""Largest allowed |z_method − z_direct| relative to the road's RMS."""

SAMPLES_PER_M: float = 100.0


def _direct(road: RoadRealisation, s: FloatArray, chunk_elements: int = 1 << 16) -> FloatArray:
    """z(s) = Σ A_i sin(Ω_i s − ψ_i) + offset, in chunks of ``chunk_elements`` terms."""
    omega, amp, psi = road.wavenumbers, road.amplitudes, road.phases
    rows = max(1, chunk_elements // omega.size)
    z = np.empty(s.size, dtype=np.float64)
    for start in range(0, s.size, rows):
        phase = np.multiply.outer(s[start : start + rows], omega)
        phase -= psi
        np.sin(phase, out=phase)
        z[start : start + rows] = phase @ amp
    z += road.offset_m
    return z


def run(n_samples: int = 1_000_000, n_components: int = 10_000) -> dict[str, float]:
    """Time the direct sum, the factorised direct sum and the chirp-z method; print a table.

    Args:
        n_samples: Road samples (at 100 per metre).
        n_components: Sinusoids (wavenumber cells of the 0.01-100 rad/m band).

    Returns:
        Times (s), speed-ups and the largest relative deviations from the direct sum.

    Raises:
        ValueError: for fewer than one sample or component.
        RuntimeError: if a method deviates from the direct sum by more than 1e-9.
    """
    if n_samples < 1 or n_components < 1:
        raise ValueError(
            f"need n_samples ≥ 1 and n_components ≥ 1, got {n_samples}, {n_components}"
        )
    omega_min, omega_max = 0.01, 100.0
    spec = RoadSpec.from_class("C", d_omega=(omega_max - omega_min) / n_components)
    ds = 1.0 / SAMPLES_PER_M
    s = ds * np.arange(n_samples, dtype=np.float64)
    rms = math.sqrt(0.5 * float(np.sum(spec.amplitudes() ** 2)))

    road = RoadRealisation(spec, seed=1)
    t0 = time.perf_counter()
    z_fast = road.elevation_uniform(0.0, ds, n_samples)
    fast_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    z_fact = road.elevation(s)
    factorised_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    z_direct = _direct(road, s)
    direct_s = time.perf_counter() - t0

    err_fast = float(np.max(np.abs(z_fast - z_direct))) / rms
    err_fact = float(np.max(np.abs(z_fact - z_direct))) / rms
    result = {
        "n_samples": float(n_samples),
        "n_components": float(spec.n_components),
        "direct_s": direct_s,
        "factorised_s": factorised_s,
        "fast_s": fast_s,
        "speedup": direct_s / fast_s,
        "speedup_vs_factorised": factorised_s / fast_s,
        "max_rel_error": err_fast,
        "max_rel_error_factorised": err_fact,
    }
    print(
        f"road generation: {n_samples} samples, {spec.n_components} components "
        f"(class C, RMS {rms * 1e3:.3f} mm)"
    )
    print(f"{'method':<52} {'time (s)':>10} {'speed-up':>9} {'max |Δz|/RMS':>13}")
    rows = (
        ("direct sum, A·sin(Ω·s − ψ), chunked numpy", direct_s, 0.0),
        ("factorised direct sum (RoadRealisation.elevation)", factorised_s, err_fact),
        ("chirp-z (RoadRealisation.elevation_uniform)", fast_s, err_fast),
    )
    for name, t, err in rows:
        print(f"{name:<52} {t:>10.3f} {direct_s / t:>8.1f}× {err:>13.2e}")
    print(
        f"chirp-z is {result['speedup']:.0f}× faster than the direct sum (goal ≥ 100×) and "
        f"{result['speedup_vs_factorised']:.0f}× faster than the factorised one"
    )
    for name, err in (("chirp-z", err_fast), ("factorised direct sum", err_fact)):
        if not err <= TOLERANCE:
            raise RuntimeError(
                f"{name} deviates from the direct sum by {err:.3g} of the RMS "
                f"(allowed {TOLERANCE:g})"
            )
    return result


if __name__ == "__main__":
    run()
