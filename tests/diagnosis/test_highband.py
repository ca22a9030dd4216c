"""The high band's power comparison (sim/diagnosis/highband.py) against closed forms: a
sinusoid's Hann periodogram carries its mean square A^2/2 in the band that holds it, white
noise spreads sigma^2 evenly over frequency, and the periodogram reads the record's longest
FFT-friendly leading part, never more than 1 % short of it."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from valve2d.sim.diagnosis.highband import band_powers, high_band, periodogram_length

FS = 10_000.0
CUTOFF = 1_000.0


def _smooth(n: int, primes=(2, 3, 5, 7, 11)) -> bool:
    for p in primes:
        while n % p == 0:
            n //= p
    return n == 1


@given(st.integers(64, 2_000_000))
@settings(max_examples=300, deadline=None)
def test_the_periodogram_reads_at_least_99_percent_of_the_record(n):
    m = periodogram_length(n)
    assert m <= n
    assert m == n or (m >= 0.99 * n and _smooth(m))


@pytest.mark.parametrize("n", [4001, 4000, 3001, 1009, 20011])   # primes among them: the FFT's worst lengths
def test_a_line_mid_band_carries_its_mean_square(n):
    hb = high_band(CUTOFF, FS, n)
    t = np.arange(n) / FS
    amplitude = 1e-3
    f = 3125.0                                   # the middle of the band 3000-3250 Hz
    powers, dof = band_powers(hb, 0.2 + amplitude * np.sin(2 * math.pi * f * t + 0.3))   # an offset: removed
    band = int(np.searchsorted(hb.edges, f)) - 1
    assert hb.edges[band] < f < hb.edges[band + 1]
    assert powers[band] == pytest.approx(amplitude**2 / 2, rel=0.01)
    assert powers.sum() - powers[band] < 1e-3 * powers[band]
    assert np.all(dof >= 2.0)


def test_white_noise_spreads_its_variance_evenly_over_the_high_band():
    n = 40_001
    hb = high_band(CUTOFF, FS, n)
    sigma = 2e-3
    y = np.random.default_rng(7).normal(0.0, sigma, (3, n))
    powers, dof = band_powers(hb, y)                      # rows x bands
    share = (hb.edges[1:] - hb.edges[:-1]) / (FS / 2)      # each band's share of 0..fs/2
    expected = sigma**2 * share
    # each band's estimate is chi-square with `dof` degrees of freedom about its mean
    z = (powers - expected) / (expected * np.sqrt(2.0 / dof))
    assert np.abs(z).max() < 5.0
    assert powers.sum(axis=1) == pytest.approx(np.full(3, sigma**2 * (1 - CUTOFF / (FS / 2))), rel=0.02)
