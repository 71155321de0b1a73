"""ISO 2631-1 W_k weighting: the standard's table, the digital filter, weighted RMS."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from quarter_car_node import iso2631
from quarter_car_node.iso2631 import WeightingError

# ISO 2631-1:1997 Table 3, W_k column (factor ×1000 in the standard), at the nominal
# one-third-octave band centres.
TABLE_WK = {
    0.5: 0.418,
    1.0: 0.482,
    2.0: 0.531,
    2.5: 0.631,
    4.0: 0.967,
    5.0: 1.039,
    6.3: 1.054,
    8.0: 1.036,
    10.0: 0.988,
    16.0: 0.768,
    31.5: 0.405,
    63.0: 0.186,
}


@pytest.mark.parametrize(("f_hz", "expected"), sorted(TABLE_WK.items()))
def test_wk_reproduces_the_standards_table(f_hz, expected):
    # Three printed digits: within rounding plus a little.
    assert iso2631.wk_magnitude(f_hz) == pytest.approx(expected, rel=2.5e-3)


def test_wk_shape():
    f = np.logspace(-1, 2.5, 2000)
    w = iso2631.wk_magnitude(f)
    peak = f[np.argmax(w)]
    assert 5.0 < peak < 7.5
    assert 1.04 < w.max() < 1.07
    assert iso2631.wk_magnitude(0.0) == 0.0


@pytest.mark.parametrize("fs_hz", [1000.0, 2000.0, 5000.0])
def test_digital_filter_matches_the_analog_weighting_at_high_rates(fs_hz):
    sos = iso2631.digital_weighting_sos(fs_hz)
    f = np.logspace(-1, np.log10(0.499 * fs_hz), 800)
    _, h = scipy.signal.sosfreqz(sos, worN=f, fs=fs_hz)
    assert np.max(np.abs(np.abs(h) - iso2631.wk_magnitude(f))) < 0.005


@pytest.mark.parametrize("fs_hz", [60.0, 100.0, 200.0, 500.0])
def test_digital_filter_below_a_tenth_of_the_rate(fs_hz):
    sos = iso2631.digital_weighting_sos(fs_hz)
    f = np.logspace(-1, np.log10(fs_hz / 10), 400)
    _, h = scipy.signal.sosfreqz(sos, worN=f, fs=fs_hz)
    assert np.max(np.abs(np.abs(h) - iso2631.wk_magnitude(f))) < 0.012


def test_weighted_rms_of_sinusoids():
    fs = 1000.0
    t = np.arange(int(40 * fs)) / fs
    for f in (1.0, 6.3, 20.0):
        a = 2.0 * np.sin(2 * np.pi * f * t)
        rms = iso2631.weighted_rms(a, fs, settle_s=10.0)
        assert rms == pytest.approx(2.0 / np.sqrt(2) * iso2631.wk_magnitude(f), rel=3e-3)


def test_weighted_rms_along_the_last_axis():
    fs = 500.0
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 5000))
    rms = iso2631.weighted_rms(a, fs)
    assert rms.shape == (3,)
    np.testing.assert_allclose(rms[1], iso2631.weighted_rms(a[1], fs))


def test_bad_arguments_are_rejected():
    with pytest.raises(WeightingError, match=r"50\.0 Hz is too low.*must exceed 50 Hz"):
        iso2631.digital_weighting_sos(50.0)
    with pytest.raises(WeightingError, match="-1"):
        iso2631.digital_weighting_sos(-1.0)
    with pytest.raises(WeightingError, match=">= 0"):
        iso2631.wk_magnitude(-1.0)
    with pytest.raises(WeightingError, match="finite"):
        iso2631.weighted_rms(np.array([0.0, np.nan]), 1000.0)
    with pytest.raises(WeightingError, match="leaves no samples"):
        iso2631.weighted_rms(np.zeros(100), 1000.0, settle_s=1.0)
