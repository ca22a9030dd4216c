"""How large a residual the data allow without any missing physics: the noise
spectrum, the comparison band and the model-form tolerances.

1. Measurement noise: a spectrum, not only a white sigma. Rig noise is
   coloured (1/f, low-passed, hum; docs/recordings.md section 2), so every
   test that uses the noise uses its power spectral density S(f) (one-sided,
   unit^2/Hz) in the band it tests. S is estimated per recording and signal
   from the part of the residual r = recorded - simulated (offset and hum
   lines removed, nuisance.py) that no model can explain:

   - periodic recordings (sine dwells, periodic multisines): the residual of
     the steady window minus its period mean (the average over periods of the
     residual, i.e. every harmonic of the base frequency): what changes from
     one period to the next is noise, whatever the model's misfit, which is
     periodic (the classical periodic-excitation estimate of frequency-domain
     identification; Pintelon & Schoukens, System Identification, ch. 2). Its
     power is scaled by P/(P-1) for the share the period mean took;
   - rest stretches of the input (the valve at rest before, after or between
     motions): the residual minus its mean in each stretch;
   - otherwise the spectrum is borrowed from the recordings of the set that
     have one (the same sensor, unit^2/Hz), and if there are none it is taken
     as white at the level the residual has above the valve's response (the
     median Welch level in [0.3, 0.49] fs away from the PWM harmonics, and
     the robust fourth difference), and the report says it was assumed.

   S is the Welch spectrum of that noise-only residual, smoothed by medians
   over bands a sixth of a decade wide (lines cannot pull it up), with the
   chi-square median bias removed; it never falls below the quantization
   floor q^2/12 spread over [0, fs/2].

2. Model-form differences between two honest implementations of the same
   physics: integration scheme and step, PWM edge handling. The comparison is
   band-limited below f_c = 1/(2T) (1 kHz for T = 0.5 ms, half the PWM
   frequency: the ripple at 1/T and above is where implementations
   legitimately differ; zero-phase 4th-order Butterworth magnitude applied in
   the frequency domain). No time shift is fitted: the
   simulator's timing agrees with the independent tests/oracle.py to 0.6 us
   (first-harmonic phase within 0.05 deg at 250 Hz), a rig's sample is the
   value at its time stamp, and a delay is physics (sensor_delay, coil_lag),
   never a nuisance: a shift of even half a step absorbed part of a friction's
   phase lag and biased its fit. What is left must exceed a model-form
   tolerance before it is called a mismatch:
   MODEL_FORM_FLOOR = 0.5 % of signal RMS is the accuracy to which the
   simulator is certified (dt = 25 us: <= 0.34 % NRMSE at 300 Hz; measured
   against the independent tests/oracle.py at 0.02-0.16 % on dwells of 5-100 %
   stroke, 20-250 Hz, first-harmonic gain within 0.14 % and phase within 0.05
   deg); two implementations each within it can differ by sqrt(2) x 0.5 % =
   0.71 %, hence SET_TOLERANCE = 0.75 % for a signal over the whole set and
   RECORDING_TOLERANCE = 2 % for one recording, which is not averaged and can
   concentrate where implementations differ most (small amplitudes); each must
   also be Z_SIGNIFICANT standard errors above the noise.

These thresholds follow from the simulator's certified accuracy and from
statistics; they are not tuned to any campaign generator.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as _fft

from .spectral import mad_sigma, periodogram, psd

__all__ = ["MODEL_FORM_FLOOR", "SET_TOLERANCE", "RECORDING_TOLERANCE", "Z_SIGNIFICANT",
           "BandLimit", "band_limit", "NoiseSpectrum", "with_input_noise", "Excess", "pooled", "white_noise_sigma",
           "spectral_noise_sigma", "spectrum_from_segments", "white_spectrum", "mean_spectrum", "extend_low"]

MODEL_FORM_FLOOR = 0.005
SET_TOLERANCE = 0.0075
RECORDING_TOLERANCE = 0.02
Z_SIGNIFICANT = 4.0
_C84 = 70.0           # sum of squared coefficients of the 4th difference (1,4,6,4,1)
_FILTER_ORDER = 4
_SMOOTH_DECADE = 1.0 / 6.0
_MIN_BAND_BINS = 6
_GRID_POINTS = 4096
LOW_SLOPE_NODES = 3            # the lowest densities whose slope continues the spectrum below them,
LOW_SLOPE_SPAN = 3.0           # ... among those within a factor 3 (half a decade) of the lowest


@dataclass(frozen=True)
class BandLimit:
    """The comparison band: a zero-phase low-pass with the Butterworth magnitude

        |H(f)|^2 = 1 / (1 + (f/f_c)^(2N)),   N = 4,

    applied in the frequency domain (after an odd extension of the record at
    both ends, as filtfilt pads), so it delays nothing and costs one FFT."""

    cutoff_hz: float
    sample_rate_hz: float
    decimation: int         # keep every k-th sample of a band-limited residual (3 per cutoff period)
    pad: int                # samples of odd extension at each end

    def response(self, m: int) -> np.ndarray:
        return _response(m, self.sample_rate_hz, self.cutoff_hz)

    @property
    def white_noise_gain(self) -> float:
        """sigma through the band limit / sigma per sample, for white noise."""
        f = np.linspace(0.0, 0.5 * self.sample_rate_hz, 4001)
        return math.sqrt(float(np.mean(self.gain2(f))))

    def gain2(self, f: np.ndarray) -> np.ndarray:
        """|H(f)|^2 of the filter applied (the magnitude squared of the Butterworth)."""
        return (1.0 / (1.0 + (np.asarray(f) / self.cutoff_hz) ** (2 * _FILTER_ORDER))) ** 2

    def spectrum(self, y: np.ndarray) -> tuple[np.ndarray, int, int]:
        """(rfft of y's odd extension, its FFT length m, the pad used): filter it with
        any response on rfftfreq(m) and read it back with `back`."""
        y = np.asarray(y, dtype=float)
        n = y.shape[-1]
        pad = min(self.pad, n - 1)
        if pad < 1:
            pad = 0
            ext = y
        else:
            head = 2 * y[..., :1] - y[..., pad:0:-1]
            tail = 2 * y[..., -1:] - y[..., -2:-pad - 2:-1]
            ext = np.concatenate([head, y, tail], axis=-1)
        m = _fft.next_fast_len(ext.shape[-1], real=True)
        return _fft.rfft(ext, m, axis=-1), m, pad

    @staticmethod
    def back(spec: np.ndarray, m: int, pad: int, n: int) -> np.ndarray:
        return _fft.irfft(spec, m, axis=-1)[..., pad:pad + n]

    def fft_length(self, n: int) -> int:
        pad = min(self.pad, n - 1)
        return _fft.next_fast_len(n + 2 * max(pad, 0), real=True)

    def apply(self, y: np.ndarray) -> np.ndarray:
        """Band-limit y (1-D, or 2-D row by row)."""
        y = np.asarray(y, dtype=float)
        spec, m, pad = self.spectrum(y)
        return self.back(spec * self.response(m), m, pad, y.shape[-1])


@functools.lru_cache(maxsize=64)
def _response(m: int, fs: float, fc: float) -> np.ndarray:
    f = np.fft.rfftfreq(m, 1.0 / fs)
    return 1.0 / (1.0 + (f / fc) ** (2 * _FILTER_ORDER))


def band_limit(sample_rate_hz: float, controller_period_s: float) -> BandLimit:
    """The comparison band for recordings sampled at `sample_rate_hz`."""
    cutoff = min(0.5 / controller_period_s, 0.4 * sample_rate_hz)
    decimation = max(1, int(math.floor(sample_rate_hz / (3.0 * cutoff))))
    pad = int(math.ceil(4.0 * sample_rate_hz / cutoff))
    return BandLimit(cutoff, sample_rate_hz, decimation, pad)


# ------------------------------------------------------------------ noise spectrum
@dataclass(frozen=True)
class NoiseSpectrum:
    """A one-sided noise PSD S(f) [unit^2/Hz] on [0, fs/2], piecewise linear in
    log-log between `freqs` (flat beyond them), and where it came from."""

    freqs: np.ndarray
    density: np.ndarray
    sample_rate_hz: float
    source: str                 # "period average" | "rest stretches" | "borrowed" | "assumed white"
    dof: float = math.inf       # degrees of freedom of the in-band mean square it predicts
    floor: float = 0.0          # quantization floor [unit^2/Hz]
    band_dof: tuple = ()        # degrees of freedom of the density at each of `freqs`
    replay: tuple = (0.0, 0.0)  # (power, time constant): the replay's own uncertainty, a Lorentzian
    resolved_hz: float = 0.0    # the lowest frequency the estimate actually resolves (below: extrapolated)

    def with_replay(self, power: float, tau: float) -> NoiseSpectrum:
        """The same noise plus the replay's own uncertainty: `power` [unit^2] spread like the
        response of a first-order lag of time constant `tau` (a one-sided Lorentzian)."""
        return NoiseSpectrum(self.freqs, self.density, self.sample_rate_hz,
                             self.source + ", with the replay's uncertainty at the input's jumps", self.dof,
                             self.floor, self.band_dof, (power, tau), self.resolved_hz)

    def dof_at(self, f: float) -> float:
        """Degrees of freedom of the density estimate near f (inf when not estimated)."""
        if not self.band_dof:
            return math.inf if not math.isfinite(self.dof) else self.dof
        k = int(np.argmin(np.abs(np.log(np.maximum(self.freqs, 1e-9)) - math.log(max(f, 1e-9)))))
        return float(self.band_dof[k])

    @functools.cached_property
    def low_slope(self) -> float:
        """The log-log slope -d ln S / d ln f of the lowest LOW_SLOPE_NODES densities within
        LOW_SLOPE_SPAN of the lowest (a local slope; 0 when fewer than two), in [0, 2]: how
        the spectrum continues below its lowest node (0: flat; 1: 1/f; 2: a random walk, the
        reddest a sensor's drift is taken to be)."""
        near = self.freqs <= LOW_SLOPE_SPAN * float(self.freqs[0])
        k = min(LOW_SLOPE_NODES, int(np.count_nonzero(near)))
        if k < 2 or float(self.freqs[0]) <= 1e-3:
            return 0.0
        lf = np.log(np.maximum(self.freqs[:k], 1e-9))
        ld = np.log(np.maximum(self.density[:k], 1e-300))
        if np.ptp(lf) <= 0:
            return 0.0
        return float(np.clip(-np.polyfit(lf, ld, 1)[0], 0.0, 2.0))

    def nodes_at(self, f) -> np.ndarray:
        """The nodes' density alone at f: log-log interpolation between them, flat beyond them
        (no low-end slope, replay term or quantization floor)."""
        f = np.asarray(f, dtype=float)
        lf = np.log(np.maximum(self.freqs, 1e-9))
        ld = np.log(np.maximum(self.density, 1e-300))
        return np.exp(np.interp(np.log(np.maximum(f, 1e-9)), lf, ld))

    def measured_at(self, f) -> np.ndarray:
        """The measured density at f: the nodes (nodes_at) and, below the lowest node f0 down
        to resolved_hz, the low-end slope (at); without the replay term and the floor."""
        f = np.asarray(f, dtype=float)
        out = self.nodes_at(f)
        slope = self.low_slope
        if slope > 0 and 0.0 < self.resolved_hz < float(self.freqs[0]):
            f0 = float(self.freqs[0])
            fb = np.clip(f, self.resolved_hz, f0)
            out = np.where(f < f0, float(self.density[0]) * (fb / f0) ** (-slope), out)
        return out

    def at(self, f) -> np.ndarray:
        """S(f): log-log interpolation between the nodes; above the highest node flat; below
        the lowest node f0 (the centre of the lowest smoothing band), down to the lowest
        frequency the estimate resolves (resolved_hz, the segments' 1/T), the spectrum
        continues along its measured low-end slope (low_slope), then flat. Within that
        band the periodogram saw the noise, but the band's median sits at f0: a coloured
        spectrum read flat there would understate the noise of slow misfits (plateau
        levels, the lowest octave), and a control would be told of structure that is noise."""
        out = self.measured_at(f)
        power, tau = self.replay
        if power > 0:
            out = out + power * 4.0 * tau / (1.0 + (2 * np.pi * f * tau) ** 2)
        return np.maximum(out, self.floor)

    @functools.cached_property
    def _grid(self):
        f = np.linspace(0.0, 0.5 * self.sample_rate_hz, _GRID_POINTS)
        return f, self.at(f)

    def band_ms(self, band: BandLimit | None = None, lo: float = 0.0, hi: float | None = None) -> float:
        """Mean square of the noise through the band limit (or in [lo, hi] Hz)."""
        f, s = self._grid
        w = band.gain2(f) if band is not None else np.ones_like(f)
        hi = f[-1] if hi is None else hi
        m = (f >= lo) & (f <= hi)
        return float(_trapz((s * w)[m], f[m])) if m.sum() > 1 else 0.0

    def dof_of_ms(self, duration: float, band: BandLimit | None = None) -> float:
        """Degrees of freedom of a mean square of this noise over `duration`:
        2 T (int S |H|^2)^2 / int S^2 |H|^4 (2 T B for white noise in a band B)."""
        f, s = self._grid
        w = band.gain2(f) if band is not None else np.ones_like(f)
        num = float(_trapz(s * w, f)) ** 2
        den = float(_trapz((s * w) ** 2, f))
        return 2.0 * duration * num / den if den > 0 else 1.0

    @property
    def sigma_per_sample(self) -> float:
        return math.sqrt(self.band_ms())

    def whitening(self, band: BandLimit, m: int) -> tuple[np.ndarray, float]:
        """The band limit with the noise whitened, G(f) = H(f) sqrt(S_ref / S(f)) on
        rfftfreq(m), and S_ref, the mean density over the band (G = H for white noise):
        noise through G is white at S_ref within the band."""
        f = np.fft.rfftfreq(m, 1.0 / self.sample_rate_hz)
        s = self.at(f)
        inband = f <= band.cutoff_hz
        ref = float(np.mean(s[inband])) if inband.any() else float(np.mean(s))
        return band.response(m) * np.sqrt(ref / s), ref

    def colour(self, hi_hz: float) -> tuple[str, float]:
        """("white" | "coloured", ratio of the density at the low to the high end of [0, hi])."""
        lo_f = max(float(self.freqs[0]), hi_hz / 100.0)
        a = float(np.median(self.at(np.geomspace(lo_f, 3 * lo_f, 8))))
        b = float(np.median(self.at(np.linspace(0.5 * hi_hz, hi_hz, 8))))
        ratio = a / b if b > 0 else math.inf
        return ("white" if 0.5 <= ratio <= 2.0 else "coloured"), ratio



def _trapz(y: np.ndarray, x: np.ndarray) -> float:
    return float(0.5 * np.sum((y[1:] + y[:-1]) * np.diff(x)))


def white_spectrum(sigma: float, sample_rate_hz: float, source: str = "assumed white", dof: float = math.inf,
                   floor: float = 0.0) -> NoiseSpectrum:
    level = 2.0 * sigma**2 / sample_rate_hz
    f = np.array([1e-3, 0.5 * sample_rate_hz])
    return NoiseSpectrum(f, np.array([level, level]), sample_rate_hz, source, dof, floor)


def _median_bias(nu: float) -> float:
    """median / mean of a chi-square with nu degrees of freedom (Wilson-Hilferty)."""
    nu = max(nu, 1.0)
    return (1.0 - 2.0 / (9.0 * nu)) ** 3


def spectrum_from_segments(segments: list, sample_rate_hz: float, source: str, *,
                           floor: float = 0.0, cutoff_hz: float | None = None) -> NoiseSpectrum | None:
    """Noise PSD from noise-only segments, each `array` (a rest stretch: Hann
    periodogram) or `(array, P)` (a periodic record's P whole periods minus their
    period mean: the rectangular periodogram without the bins of the harmonics, the
    only ones the period mean changed). The periodograms are at the resolution of
    the segments themselves (so that a coloured spectrum is resolved at low
    frequencies), averaged on the frequency grid of the longest, then smoothed by
    medians over bands 1/6 decade wide that hold at least _MIN_BAND_BINS bins (a
    few lines cannot pull them up), with the chi-square median bias removed."""
    items = []
    for seg in segments:
        arr, P = (seg if isinstance(seg, tuple) else (seg, None))
        arr = np.asarray(arr, dtype=float)
        if len(arr) >= 32:
            items.append((arr, P))
    if not items:
        return None
    ref_len = max(len(a) for a, _ in items)
    f_ref = np.fft.rfftfreq(ref_len, 1.0 / sample_rate_hz)
    acc = np.zeros_like(f_ref)
    wsum = np.zeros_like(f_ref)
    nu = 0.0
    for arr, P in items:
        f, p = periodogram(arr, sample_rate_hz, window="boxcar" if P else "hann")
        keep = np.ones(len(f), dtype=bool)
        if P:
            keep[::P] = False
        pi = np.interp(f_ref, f[keep], p[keep])
        acc += pi * len(arr)
        wsum += len(arr)
        nu += 2.0 * len(arr) / ref_len
    p = acc / np.maximum(wsum, 1e-300)
    centres, dens, nus = [], [], []
    i, n = 1, len(f_ref)
    while i < n:
        hi = f_ref[i] * 10 ** _SMOOTH_DECADE
        j = min(max(i + _MIN_BAND_BINS, int(np.searchsorted(f_ref, hi))), n)
        if n - j < _MIN_BAND_BINS:
            j = n
        dens.append(float(np.median(p[i:j])) / _median_bias(nu))
        centres.append(float(np.exp(np.mean(np.log(f_ref[i:j])))))
        # a median of k chi-square values varies like a mean of 0.64 k, Hann bins are
        # correlated in about pairs; measured on coloured noise (tests/diagnosis) the two
        # roughly cancel against the averaging over neighbouring bands: nu k
        nus.append((nu * (j - i), float(f_ref[j - 1] - f_ref[i] + f_ref[1])))
        i = j
    # dof of the in-band mean square the spectrum predicts: its bands add as independent
    # chi-squares weighted by their share (the band limit's cutoff taken as 1/(2T) <= fs/2)
    fc = cutoff_hz or 0.5 * sample_rate_hz
    w = [d * width * (1.0 / (1.0 + (c / fc) ** 8)) ** 2 for d, (_, width), c in zip(dens, nus, centres)]
    den = sum(wi**2 / nu_i for wi, (nu_i, _) in zip(w, nus))
    dof = sum(w) ** 2 / den if den > 0 else 1.0
    return NoiseSpectrum(np.array(centres), np.array(dens), sample_rate_hz, source, dof, floor,
                         tuple(nu_i for nu_i, _ in nus), resolved_hz=float(f_ref[1]))


def mean_spectrum(spectra: list[NoiseSpectrum], sample_rate_hz: float, source: str = "borrowed",
                  floor: float = 0.0) -> NoiseSpectrum | None:
    """The average of several recordings' noise spectra (the same sensor), on the
    band the first covers, for a recording sampled at `sample_rate_hz`."""
    spectra = [s for s in spectra if s is not None]
    if not spectra:
        return None
    top = min(0.5 * sample_rate_hz, max(0.5 * s.sample_rate_hz for s in spectra))
    f = np.geomspace(max(min(float(s.freqs[0]) for s in spectra), 0.1), top, 48)
    dens = np.mean([s.at(f) for s in spectra], axis=0)
    dof = sum(s.dof for s in spectra)
    band_dof = tuple(float(sum(s.dof_at(fi) for s in spectra)) for fi in f)
    return NoiseSpectrum(f, dens, sample_rate_hz, source, dof, floor, band_dof,
                         resolved_hz=min(s.resolved_hz for s in spectra))


def with_input_noise(own: NoiseSpectrum, input_noise: NoiseSpectrum, gain: float, tau: float) -> NoiseSpectrum:
    """`own` (the x sensor's noise on the valve rig) plus the imposed input's sensor noise as
    x answers it: the rig imposes the true rotation, the replay the recorded one, so the
    theta sensor's noise S_theta reaches the residual of x through the valve,
    gain^2 S_theta(f) / (1 + (2 pi f tau)^2) (gain = R tan(beta), tau = tau_v: the servo
    screw's first-order response, docs/physics.md 3)."""
    lo = max(min(float(own.freqs[0]), float(input_noise.freqs[0])), 1e-3)
    hi = 0.5 * own.sample_rate_hz
    f = np.unique(np.concatenate([own.freqs[(own.freqs >= lo) & (own.freqs <= hi)],
                                  np.geomspace(lo, hi, 64)]))
    base = own.measured_at(f)          # its replay term and floor are carried over, added once by at()
    added = gain**2 * input_noise.at(f) / (1.0 + (2 * np.pi * f * tau) ** 2)
    band_dof = tuple(float(min(own.dof_at(fi), input_noise.dof_at(fi))) for fi in f)
    return NoiseSpectrum(f, base + added, own.sample_rate_hz, own.source + ", with the imposed theta's sensor noise",
                         min(own.dof, input_noise.dof), own.floor, band_dof, own.replay,
                         max(own.resolved_hz, input_noise.resolved_hz))


def extend_low(own: NoiseSpectrum, donors: list[NoiseSpectrum]) -> NoiseSpectrum:
    """`own` below its lowest resolved frequency completed from the set's spectra that
    resolve lower (the same sensor): a short noise-only segment cannot see the low end
    of a coloured spectrum, and extrapolating it flat would understate 1/f noise."""
    low = [d for d in donors if d is not None and d is not own and float(d.freqs[0]) < 0.7 * float(own.freqs[0])]
    if not low:
        return own
    lo = min(float(d.freqs[0]) for d in low)
    f = np.geomspace(lo, 0.7 * float(own.freqs[0]), 8)
    dens = np.mean([d.at(f) for d in low], axis=0)
    dofs = [float(sum(d.dof_at(fi) for d in low)) for fi in f]
    own_dof = own.band_dof if own.band_dof else tuple(own.dof for _ in own.freqs)
    return NoiseSpectrum(np.concatenate([f, own.freqs]), np.concatenate([dens, own.density]), own.sample_rate_hz,
                         own.source + ", below its resolution from the set", own.dof, own.floor,
                         tuple(dofs) + tuple(own_dof), resolved_hz=min(d.resolved_hz for d in low))


def white_noise_sigma(residual: np.ndarray) -> float:
    """Per-sample noise sigma from the 4th difference of a raw residual (robust MAD)."""
    if len(residual) < 16:
        return 0.0
    return mad_sigma(np.diff(residual, 4)) / math.sqrt(_C84)


def spectral_noise_sigma(residual: np.ndarray, sample_rate_hz: float, pwm_hz: float) -> float | None:
    """Per-sample white-noise sigma from the median Welch level of the residual in
    [0.3, 0.49] fs, away from the PWM harmonics k/T (+-min(600 Hz, 0.3/T));
    None when the band holds too few clean bins (low sampling rates)."""
    n = len(residual)
    if n < 256:
        return None
    f, p = psd(residual, sample_rate_hz, min(256, n // 4))
    keep = (f >= 0.3 * sample_rate_hz) & (f <= 0.49 * sample_rate_hz)
    guard = min(600.0, 0.3 * pwm_hz)
    k = np.round(f / pwm_hz)
    keep &= np.abs(f - k * pwm_hz) > guard
    if keep.sum() < 8:
        return None
    return float(math.sqrt(np.median(p[keep]) / _median_bias(2 * 0.9 * n / 128) * 0.5 * sample_rate_hz))


# ------------------------------------------------------------------ excess over noise
@dataclass(frozen=True)
class Excess:
    """Residual mean square of one signal against what noise alone explains: sizes
    in physical units (band-limited), significance on the noise-whitened residual
    when it is known (every frequency weighted by its own noise density)."""

    mean_square: float        # of the band-limited residual
    noise_mean_square: float  # expected from noise in the band
    reference_ms: float       # mean square of the recorded signal
    n_independent: float      # degrees of freedom of the residual's mean square
    noise_dof: float = math.inf   # degrees of freedom of the noise estimate
    samples: int = 0          # samples behind the mean square (weights a set's pooled NRMSE)
    white_ms: float | None = None         # the same residual, noise-whitened
    white_noise_ms: float | None = None
    white_dof: float | None = None

    @property
    def nrmse(self) -> float:
        return math.sqrt(self.mean_square / self.reference_ms) if self.reference_ms > 0 else 0.0

    @property
    def noise_nrmse(self) -> float:
        return math.sqrt(self.noise_mean_square / self.reference_ms) if self.reference_ms > 0 else 0.0

    @property
    def excess_nrmse(self) -> float:
        """sqrt(max(0, ms - noise ms)) / RMS(recorded): what noise does not explain."""
        if self.reference_ms <= 0:
            return 0.0
        return math.sqrt(max(0.0, self.mean_square - self.noise_mean_square) / self.reference_ms)

    @property
    def z(self) -> float:
        """Standard errors by which the mean square exceeds the noise's (chi-square of
        the residual and of the noise estimate), on the whitened residual if known."""
        if self.white_ms is not None:
            return _z(self.white_ms, self.white_noise_ms, self.white_dof, self.noise_dof)
        return _z(self.mean_square, self.noise_mean_square, self.n_independent, self.noise_dof)

    def exceeds(self, tolerance: float) -> bool:
        return self.excess_nrmse > tolerance and self.z > Z_SIGNIFICANT


def _z(ms: float, nms: float, dof: float, noise_dof: float) -> float:
    rel = 2.0 / max(dof, 1.0) + (2.0 / noise_dof if noise_dof > 0 else math.inf)
    se = nms * math.sqrt(rel)
    return (ms - nms) / se if se > 0 else math.inf


def _pooled_dof(values: list[tuple[float, float, float]]) -> float:
    """Degrees of freedom of a weighted sum of chi-square means [(weight, mean, dof)]."""
    num = sum(w * m for w, m, _ in values) ** 2
    den = sum((w * m) ** 2 / max(d, 1.0) for w, m, d in values)
    return num / den if den > 0 else sum(d for _, _, d in values)


def pooled(parts: list[Excess]) -> Excess:
    """The same over a set: sums of squares over all samples of all recordings
    (docs/recordings.md: RMS(recorded - simulated) / RMS(recorded) over the whole set),
    each recording weighted by its number of samples."""
    weights = [p.samples if p.samples > 0 else p.n_independent for p in parts]
    tot = sum(weights)
    if tot <= 0:
        return Excess(0.0, 0.0, 0.0, 0.0)
    avg = lambda get: sum(get(p) * w for p, w in zip(parts, weights)) / tot  # noqa: E731
    dof = _pooled_dof([(w, p.noise_mean_square, p.n_independent) for p, w in zip(parts, weights)])
    ndof = _pooled_dof([(w, p.noise_mean_square, p.noise_dof) for p, w in zip(parts, weights)]
                       ) if all(math.isfinite(p.noise_dof) for p in parts) else math.inf
    white = all(p.white_ms is not None for p in parts)
    return Excess(avg(lambda p: p.mean_square), avg(lambda p: p.noise_mean_square), avg(lambda p: p.reference_ms),
                  dof, ndof, int(sum(p.samples for p in parts)),
                  avg(lambda p: p.white_ms) if white else None,
                  avg(lambda p: p.white_noise_ms) if white else None,
                  _pooled_dof([(w, p.white_noise_ms, p.white_dof) for p, w in zip(parts, weights)]) if white else None)
