"""Sums of complex exponentials on uniform grids: Bluestein chirp-z and a factorised direct sum.

Both evaluate

    S(s) = Σ_{i<K} c_i · exp(j · Ω_i · s),     Ω_i = Ω_a + i · ΔΩ,

for K complex coefficients c_i on a uniform wavenumber grid (rad/m).

* :class:`ChirpPlan` does it on a uniform sample grid s_k = k·δ (k < M) in
  O((K + M) log(K + M)) with Bluestein's algorithm: i·k = (i² + k² − (k − i)²)/2 turns the
  sum into a convolution with the chirp exp(−jθm²/2), θ = ΔΩ·δ, done by FFT. The chirps are
  the plan (computed once per (ΔΩ, δ, K, M) and reused); their phases are reduced modulo
  2π in extended precision, so the plan adds no error growing with M or K.
* :func:`direct_sum` does it at arbitrary s in O(K) per sample but with three
  exponentials and O(√K) complex products per sample: Ω_i with i = p·B + q (B ≈ √K)
  splits exp(jΩ_i s) into exp(j(Ω_a + pBΔΩ)s) · exp(jqΔΩ s), two short tables of powers,
  and the sum over q becomes a matrix product (BLAS).

No rclpy, no state beyond the plan's arrays.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import scipy.fft

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

_TWO_PI_LD = np.longdouble(2.0) * np.longdouble(math.pi)
if np.finfo(np.longdouble).eps < np.finfo(np.float64).eps:  # pragma: no branch
    # 2π to extended precision where long double is wider than double (x86-64).
    _TWO_PI_LD = np.longdouble(8.0) * np.arctan(np.longdouble(1.0))


def _unit_phasor(theta_ld: npt.NDArray[np.longdouble]) -> ComplexArray:
    """exp(jθ) with θ reduced modulo 2π in extended precision before the float64 exp."""
    reduced = np.fmod(theta_ld, _TWO_PI_LD).astype(np.float64)
    return np.exp(1j * reduced)


class ChirpPlan:
    """Bluestein plan: Y_k = Σ_{i<K} x_i · exp(j·(Ω_a + i·ΔΩ)·k·δ) for k < M.

    The caller folds the offset of the sample block into x (x_i = c_i·exp(jΩ_i·s0)), so
    one plan serves every block of M samples with the same spacing δ.
    """

    def __init__(
        self, omega_a: float, d_omega: float, ds: float, n_terms: int, n_samples: int
    ) -> None:
        """Precompute the chirps and the FFT of the convolution kernel.

        Args:
            omega_a: First wavenumber Ω_a (rad/m).
            d_omega: Wavenumber step ΔΩ (rad/m).
            ds: Sample spacing δ (m).
            n_terms: Number of terms K (≥ 1).
            n_samples: Number of output samples M (≥ 1).
        """
        if n_terms < 1 or n_samples < 1:
            raise ValueError(f"need K ≥ 1 terms and M ≥ 1 samples, got {n_terms}, {n_samples}")
        self.n_terms = int(n_terms)
        self.n_samples = int(n_samples)
        self.nfft = scipy.fft.next_fast_len(self.n_terms + self.n_samples - 1)
        theta = np.longdouble(d_omega) * np.longdouble(ds)
        half_theta = theta / np.longdouble(2.0)
        i = np.arange(self.n_terms, dtype=np.longdouble)
        k = np.arange(self.n_samples, dtype=np.longdouble)
        self._pre = _unit_phasor(half_theta * i * i)
        post_phase = np.longdouble(omega_a) * np.longdouble(ds) * k + half_theta * k * k
        self._post = _unit_phasor(post_phase)
        # Kernel b_m = exp(−jθm²/2) for m = −(K−1) … M−1, wrapped into the FFT length.
        kernel = np.zeros(self.nfft, dtype=np.complex128)
        kernel[: self.n_samples] = np.conj(_unit_phasor(half_theta * k * k))
        kernel[self.nfft - self.n_terms + 1 :] = np.conj(self._pre[:0:-1])
        self._kernel_fft = scipy.fft.fft(kernel)

    def __call__(self, x: ComplexArray) -> ComplexArray:
        """Evaluate the sums for coefficients x of shape (..., K); returns shape (..., M)."""
        spectrum = scipy.fft.fft(x * self._pre, n=self.nfft, axis=-1)
        spectrum *= self._kernel_fft
        conv = scipy.fft.ifft(spectrum, axis=-1, overwrite_x=True)
        out: ComplexArray = conv[..., : self.n_samples] * self._post
        return out


def _powers(base: ComplexArray, count: int) -> ComplexArray:
    """base**q for q < count, shape (len(base), count), by doubling (≈log2(count) roundings).

    For unit-modulus bases this is as accurate as exp(j·q·θ) (whose phase q·θ rounds just
    the same) and about five times cheaper.
    """
    out = np.empty((base.size, count), dtype=np.complex128)
    out[:, 0] = 1.0
    if count > 1:
        out[:, 1] = base
    m = 2
    while m < count:
        out[:, m] = out[:, m - 1] * base
        k = min(m, count - m - 1)
        if k > 0:
            np.multiply(out[:, 1 : k + 1], out[:, m : m + 1], out=out[:, m + 1 : m + k + 1])
        m += k + 1
    return out


def _tables(
    omega_a: float, d_omega: float, b: int, p: int, s: FloatArray
) -> tuple[ComplexArray, ComplexArray]:
    """exp(j·q·ΔΩ·s) for q < B and exp(j·(Ω_a + p·B·ΔΩ)·s) for p < P, each (len(s), ·)."""
    inner = _powers(np.exp(1j * d_omega * s), b)
    outer = _powers(np.exp(1j * (b * d_omega) * s), p)
    outer *= np.exp(1j * omega_a * s)[:, None]
    return inner, outer


def split_size(n_terms: int) -> int:
    """Inner block size B ≈ √K of the factorised sum (at least 1)."""
    return max(1, math.isqrt(max(n_terms - 1, 0)) + 1)


def grid_phasors(omega_a: float, d_omega: float, n_terms: int, s: FloatArray) -> ComplexArray:
    """exp(j·Ω_i·s) for every s (m) and Ω_i = Ω_a + i·ΔΩ, shape (len(s), K).

    Computed as an outer product of two √K-long tables of powers per s, so it costs three
    exponentials per sample instead of K.
    """
    b = split_size(n_terms)
    p = -(-n_terms // b)
    s = np.asarray(s, dtype=np.float64).ravel()
    inner, outer = _tables(omega_a, d_omega, b, p, s)
    full = (outer[:, :, None] * inner[:, None, :]).reshape(s.size, p * b)
    out: ComplexArray = full[:, :n_terms]
    return out


def direct_sum(
    omega_a: float,
    d_omega: float,
    coefficients: ComplexArray,
    s: FloatArray,
    chunk: int = 2048,
) -> ComplexArray:
    """Σ_i c_i·exp(jΩ_i·s) at arbitrary distances s (m), exactly (no approximation).

    Args:
        omega_a: First wavenumber Ω_a (rad/m).
        d_omega: Wavenumber step ΔΩ (rad/m).
        coefficients: c of shape (R, K): R coefficient sets evaluated together.
        s: Distances (m), shape (N,).
        chunk: Samples per chunk (bounds the memory to O(chunk·(R + 2)·√K)).

    Returns:
        Array of shape (R, N).
    """
    coefficients = np.atleast_2d(np.asarray(coefficients, dtype=np.complex128))
    n_sets, n_terms = coefficients.shape
    b = split_size(n_terms)
    p = -(-n_terms // b)
    padded = np.zeros((n_sets, p * b), dtype=np.complex128)
    padded[:, :n_terms] = coefficients
    # C[q, (r, p)] so that one GEMM gives W[s, (r, p)] = Σ_q V[s, q] · c_r[p·B + q].
    table = padded.reshape(n_sets, p, b).transpose(2, 0, 1).reshape(b, n_sets * p)
    s = np.asarray(s, dtype=np.float64).ravel()
    out = np.empty((n_sets, s.size), dtype=np.complex128)
    for start in range(0, s.size, chunk):
        sc = s[start : start + chunk]
        inner, outer = _tables(omega_a, d_omega, b, p, sc)
        w = (inner @ table).reshape(sc.size, n_sets, p)
        out[:, start : start + sc.size] = np.einsum("np,nrp->rn", outer, w)
    return out
