"""noise.py: the noise spectrum, its degrees of freedom, the band limit, whitening."""
import math

import numpy as np
import pytest

from valve2d.sim.campaign import RigNuisances
from valve2d.sim.diagnosis.noise import (
    Excess,
    band_limit,
    extend_low,
    pooled,
    spectrum_from_segments,
    white_noise_sigma,
    white_spectrum,
)

FS = 10000.0
RED = RigNuisances(white_frac=0.002, red_frac=0.003, red_corner_hz=80.0)


def _band_ms_of_estimates(n, P, seeds):
    band = band_limit(FS, 0.5e-3)
    ratios, dofs = [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        y = RED.noise(np.arange(n) / FS, 1.0, rng)
        actual = float(np.mean(band.apply(y) ** 2))
        if P:
            seg = y.reshape(P, -1)
            spec = spectrum_from_segments([((seg - seg.mean(axis=0)).ravel(), P)], FS, "period average",
                                          cutoff_hz=band.cutoff_hz)
        else:
            spec = spectrum_from_segments([y - y.mean()], FS, "rest", cutoff_hz=band.cutoff_hz)
        ratios.append(spec.band_ms(band) / actual)
        dofs.append(spec.dof)
    return np.array(ratios), np.median(dofs)


@pytest.mark.parametrize("n, P", [(750, 3), (3000, 12), (3000, None)])
def test_coloured_noise_level_in_band_is_unbiased_and_its_spread_is_predicted(n, P):
    """The period average (P periods) and a rest stretch estimate the in-band noise of low-passed
    plus white noise within 10 %, and the estimate's own dof predicts its scatter (within 1.5x)."""
    ratios, dof = _band_ms_of_estimates(n, P, range(40))
    assert abs(np.mean(ratios) - 1.0) < 0.1
    predicted = math.sqrt(2.0 / dof)
    assert predicted / 1.5 < np.std(ratios) < 1.5 * predicted


def test_spectrum_is_coloured_for_red_noise_and_white_for_white():
    rng = np.random.default_rng(1)
    red = spectrum_from_segments([RED.noise(np.arange(4000) / FS, 1.0, rng)], FS, "rest", cutoff_hz=1000.0)
    assert red.colour(1000.0)[0] == "coloured"
    white = spectrum_from_segments([rng.normal(0, 1e-3, 4000)], FS, "rest", cutoff_hz=1000.0)
    assert white.colour(1000.0)[0] == "white"
    assert white.sigma_per_sample == pytest.approx(1e-3, rel=0.1)


def test_a_line_does_not_pull_the_spectrum_up():
    rng = np.random.default_rng(2)
    t = np.arange(4000) / FS
    y = rng.normal(0, 1e-3, len(t))
    spec0 = spectrum_from_segments([y], FS, "rest", cutoff_hz=1000.0)
    spec1 = spectrum_from_segments([y + 5e-3 * np.sin(2 * np.pi * 300.0 * t)], FS, "rest", cutoff_hz=1000.0)
    assert spec1.at(300.0) == pytest.approx(spec0.at(300.0), rel=0.3)


def test_whitening_makes_coloured_noise_white_in_band():
    rng = np.random.default_rng(3)
    n = 8000
    y = RED.noise(np.arange(n) / FS, 1.0, rng)
    band = band_limit(FS, 0.5e-3)
    spec = spectrum_from_segments([y], FS, "rest", cutoff_hz=band.cutoff_hz)
    G, ref = spec.whitening(band, band.fft_length(n))
    sp, m, pad = band.spectrum(y)
    w = band.back(sp * G, m, pad, n)
    f = np.fft.rfftfreq(n, 1 / FS)
    p = np.abs(np.fft.rfft(w * np.hanning(n))) ** 2
    low = np.median(p[(f > 20) & (f < 100)])
    high = np.median(p[(f > 500) & (f < 900)])
    assert 0.5 < low / high < 2.0                 # flat within the band
    before = np.abs(np.fft.rfft(y * np.hanning(n))) ** 2
    assert np.median(before[(f > 20) & (f < 100)]) / np.median(before[(f > 500) & (f < 900)]) > 5


def test_the_low_end_of_a_short_segment_comes_from_the_set():
    rng = np.random.default_rng(4)
    long = spectrum_from_segments([RED.noise(np.arange(8000) / FS, 1.0, rng)], FS, "period average")
    short = spectrum_from_segments([RED.noise(np.arange(150) / FS, 1.0, rng)], FS, "rest")
    merged = extend_low(short, [long, short])
    assert merged.freqs[0] < short.freqs[0]
    assert merged.at(20.0) == pytest.approx(long.at(20.0), rel=0.05)
    assert "from the set" in merged.source


def test_band_limit_noise_gain_and_ripple_rejection():
    band = band_limit(20000.0, 0.5e-3)
    assert band.cutoff_hz == pytest.approx(1000.0)
    rng = np.random.default_rng(3)
    w = rng.normal(0, 1.0, (40, 4000))
    measured = np.sqrt(np.mean(band.apply(w)[:, 200:-200] ** 2))
    assert measured == pytest.approx(band.white_noise_gain, rel=0.03)
    t = np.arange(4000) / 20000.0
    assert np.std(band.apply(np.sin(2 * np.pi * 2000 * t))[200:-200]) < 0.005
    assert np.std(band.apply(np.sin(2 * np.pi * 200 * t))[200:-200]) == pytest.approx(1 / math.sqrt(2), rel=1e-3)
    # the white spectrum of sigma integrates to sigma^2 and through the band to (gain sigma)^2
    spec = white_spectrum(2e-3, 20000.0)
    assert spec.sigma_per_sample == pytest.approx(2e-3, rel=1e-3)
    assert math.sqrt(spec.band_ms(band)) == pytest.approx(band.white_noise_gain * 2e-3, rel=2e-3)


def test_fourth_difference_sigma_under_a_sine_and_a_step():
    rng = np.random.default_rng(7)
    t = np.arange(8000) / 20000.0
    clean = 0.05 * np.sin(2 * np.pi * 300 * t) + 0.02 * (t > 0.2)
    for sigma in (1e-5, 1e-4, 1e-3):
        assert white_noise_sigma(clean + rng.normal(0, sigma, t.shape)) == pytest.approx(sigma, rel=0.06)


def test_excess_test_and_pooling():
    quiet = Excess(1.0e-6, 1.0e-6, 1.0, 400.0, 200.0, 1000, 1.0, 1.0, 400.0)
    assert abs(quiet.z) < 1e-9 and not quiet.exceeds(0.0)
    loud = Excess(2.0e-4, 1.0e-6, 1.0, 400.0, 200.0, 1000, 2.0, 1.0, 400.0)
    assert loud.z > 4 and loud.exceeds(0.01) and not loud.exceeds(0.02)
    assert loud.excess_nrmse == pytest.approx(math.sqrt(2.0e-4 - 1.0e-6))
    both = pooled([quiet, loud])
    assert both.mean_square == pytest.approx(0.5 * (1.0e-6 + 2.0e-4)) and both.samples == 2000


def test_valve_rig_x_noise_includes_the_imposed_thetas_sensor_noise():
    """On the valve rig the replay imposes the recorded theta: its sensor noise reaches x
    through the servo screw's first-order response, gain^2 S_theta / (1 + (2 pi f tau)^2)
    (docs/physics.md 3), added to the x sensor's own noise."""
    import math

    from valve2d.sim.diagnosis.noise import white_spectrum, with_input_noise

    fs = 20000.0
    s_x = white_spectrum(1e-6, fs)
    s_theta = white_spectrum(2e-4, fs)
    gain, tau = 6e-3 * math.tan(0.8), 0.853e-3
    total = with_input_noise(s_x, s_theta, gain, tau)
    for f in (1.0, 30.0, 187.0, 1000.0, 5000.0):
        want = 2 * 1e-6**2 / fs + gain**2 * 2 * 2e-4**2 / fs / (1 + (2 * math.pi * f * tau) ** 2)
        assert float(total.at(f)) == pytest.approx(want, rel=0.02)


def _ou(n, f_c, sigma, white, rng):
    a = math.exp(-2 * math.pi * f_c / FS)
    x = np.empty(n)
    x[0] = rng.normal(0, sigma)
    kick = rng.normal(0, sigma * math.sqrt(1 - a * a), n)
    for k in range(1, n):
        x[k] = a * x[k - 1] + kick[k]
    return x + rng.normal(0, white, n)


def test_a_red_spectrum_continues_along_its_slope_below_its_lowest_node():
    """Drift-like noise (Ornstein-Uhlenbeck with a 0.1 Hz corner: S ~ 1/f^2 in the band)
    plus white noise. A recording's short rests are completed below their resolution from
    the set's longer ones (extend_low); between the lowest frequency those resolve (1/T)
    and the lowest node the estimate follows the measured slope: within a factor 1.6 of the
    true density on average, where read flat it would be several times too low."""
    f_c, sigma, white = 0.1, 1.0, 2e-3
    true = lambda f: (2 * sigma**2 / (math.pi * f_c)) / (1 + (f / f_c) ** 2) + 2 * white**2 / FS  # noqa: E731
    logs, flat = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        own = spectrum_from_segments([s - s.mean() for s in _ou(1200, f_c, sigma, white, rng).reshape(4, -1)],
                                     FS, "rest", cutoff_hz=1000.0)
        donor = spectrum_from_segments([s - s.mean() for s in _ou(6000, f_c, sigma, white, rng).reshape(3, -1)],
                                       FS, "rest", cutoff_hz=1000.0)
        spec = extend_low(own, [donor])
        f = spec.resolved_hz
        assert f < float(spec.freqs[0]) and spec.low_slope > 1.0
        logs.append(math.log(float(spec.at(f)) / true(f)))
        flat.append(math.log(float(spec.density[0]) / true(f)))
    assert abs(np.mean(logs)) < math.log(1.6), np.exp(np.mean(logs))
    assert np.mean(flat) < math.log(1 / 3.0), np.exp(np.mean(flat))   # what reading it flat would say


def test_the_valve_rigs_x_noise_keeps_the_x_sensors_low_end():
    """noise.with_input_noise with no path from the imposed theta (gain 0) is the x sensor's own
    spectrum, its low-end slope below the lowest node included (a 1/f^2 drift read flat
    there would understate the noise of the slowest misfits on the valve rig)."""
    from valve2d.sim.diagnosis.noise import NoiseSpectrum, with_input_noise

    f = np.geomspace(2.0, 2000.0, 12)
    own = NoiseSpectrum(f, 1e-12 * (f / 2.0) ** -2.0, 10000.0, "rest stretches", 40.0, resolved_hz=0.25)
    # the theta sensor's estimate starts lower (a longer rest): the sum's nodes begin at 0.5 Hz
    ft = np.geomspace(0.5, 2000.0, 14)
    theta = NoiseSpectrum(ft, np.full(len(ft), 1e-8), 10000.0, "rest stretches", 40.0, resolved_hz=0.25)
    both = with_input_noise(own, theta, 0.0, 1e-3)
    low = np.array([0.6, 1.0, 1.6])
    assert own.low_slope == pytest.approx(2.0)
    assert np.allclose(both.at(low), own.at(low), rtol=1e-9, atol=0.0)
    assert np.all(own.at(low) > 1.5 * own.nodes_at(low))         # the slope, not the flat read
