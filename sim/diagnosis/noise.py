"""How large a residual the data allow without any missing physics.

Two things make a recording differ from an honest simulation of the same valve:

1. Measurement noise. It is estimated from the data themselves, as the
   smaller of two estimates that any content other than white noise can only
   inflate: the median Welch level of the raw residual r = recorded -
   simulated between 0.3 and 0.49 fs away from the PWM harmonics (blind to a
   narrow-band oscillation), and the fourth difference of r,

       d4[i] = r[i] - 4 r[i+1] + 6 r[i+2] - 4 r[i+3] + r[i+4],

   removes everything the valve can do at the sampling rate (a 1 kHz sine at
   20 kHz is attenuated by (2 sin(pi f/fs))^4 = 0.01) and leaves white noise
   with variance C(8,4) sigma^2 = 70 sigma^2. The MAD (median absolute
   deviation / 0.6745) makes it blind to the few samples of a step edge.

2. Model-form differences between two honest implementations of the same
   physics: integration scheme and step, PWM edge handling, which instant a
   sample belongs to. The comparison is therefore band-limited and aligned:

   - Both signals are compared below f_c = 1/(2T) (1 kHz for T = 0.5 ms), half
     the controller's PWM frequency: the ripple at 1/T = 2 kHz and above is
     where implementations legitimately differ, and the valve itself (first-
     order bridge, stepper at w_m/2pi ~ 390 Hz) carries nothing there that the
     band-limited comparison needs. A zero-phase 4th-order Butterworth
     (its magnitude squared applied in the frequency domain, so no delay is
     introduced) attenuates 2 kHz by a factor 257.
   - A common time shift of at most half a sample period is a nuisance
     parameter, fitted and reported but never called an effect: whether a
     sample stands for the start, the middle or the end of its interval moves
     it by up to half a sample against the centred reading, and such a
     half-sample shift of a 300 Hz dwell alone is a 4.7 % NRMSE. A longer
     delay is physics (coil_lag, sensor_delay) and is left to the hypotheses.
   - What is left must exceed a model-form tolerance before it is called a
     mismatch: MODEL_FORM_FLOOR = 0.5 % of signal RMS is the accuracy to which
     the simulator itself is certified (dt = 25 us: 0.5 % NRMSE at 300 Hz);
     two independent implementations each within it can differ by
     sqrt(2) * 0.5 % = 0.71 %, hence SET_TOLERANCE = 0.75 % for a signal over
     the whole set. A single recording is not averaged over the set and its
     residual can concentrate where implementations differ most (small
     amplitudes, where PWM between two steps is the whole motion), hence
     RECORDING_TOLERANCE = 2 %, and it must also be statistically significant
     against the noise (Z_SIGNIFICANT standard errors of a mean square).

These thresholds follow from the simulator's certified accuracy and from
statistics; they are not tuned to any campaign generator.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.fft import next_fast_len

MODEL_FORM_FLOOR = 0.005
MAX_SHIFT_SAMPLES = 0.5
SET_TOLERANCE = 0.0075
RECORDING_TOLERANCE = 0.02
Z_SIGNIFICANT = 4.0
_C84 = 70.0           # sum of squared coefficients of the 4th difference (1,4,6,4,1)
_MAD_TO_SIGMA = 1.0 / 0.6744897501960817
_FILTER_ORDER = 4


@dataclass(frozen=True)
class BandLimit:
    """The comparison band: a zero-phase low-pass with the Butterworth magnitude

        |H(f)|^2 = 1 / (1 + (f/f_c)^(2N)),   N = 4,

    applied in the frequency domain (after an odd extension of the record at
    both ends, as filtfilt pads), so it delays nothing and costs one FFT."""

    cutoff_hz: float
    sample_rate_hz: float
    noise_gain: float       # sigma_band / sigma_white for white noise
    decimation: int         # keep every k-th sample of a band-limited residual (3 per cutoff period)
    bandwidth_share: float  # equivalent noise bandwidth / (fs/2): independent samples per sample
    pad: int                # samples of odd extension at each end

    def response(self, m: int) -> np.ndarray:
        return _response(m, self.sample_rate_hz, self.cutoff_hz)

    def apply(self, y: np.ndarray) -> np.ndarray:
        """Band-limit y (1-D, or 2-D row by row)."""
        y = np.asarray(y, dtype=float)
        n = y.shape[-1]
        pad = min(self.pad, n - 1)
        if pad < 1:
            return y.copy()
        head = 2 * y[..., :1] - y[..., pad:0:-1]
        tail = 2 * y[..., -1:] - y[..., -2:-pad - 2:-1]
        ext = np.concatenate([head, y, tail], axis=-1)
        m = next_fast_len(ext.shape[-1], real=True)
        spec = np.fft.rfft(ext, m, axis=-1) * self.response(m)
        return np.fft.irfft(spec, m, axis=-1)[..., pad:pad + n]


@functools.lru_cache(maxsize=64)
def _response(m: int, fs: float, fc: float) -> np.ndarray:
    f = np.fft.rfftfreq(m, 1.0 / fs)
    return 1.0 / (1.0 + (f / fc) ** (2 * _FILTER_ORDER))


def band_limit(sample_rate_hz: float, controller_period_s: float) -> BandLimit:
    """The comparison band for recordings sampled at `sample_rate_hz`."""
    cutoff = min(0.5 / controller_period_s, 0.4 * sample_rate_hz)
    f = np.linspace(0.0, 0.5 * sample_rate_hz, 20001)
    power = (1.0 / (1.0 + (f / cutoff) ** (2 * _FILTER_ORDER))) ** 2   # |H|^2 on the amplitude
    share = float(np.mean(power))   # of the white-noise power over [0, fs/2]
    decimation = max(1, int(math.floor(sample_rate_hz / (3.0 * cutoff))))
    pad = int(math.ceil(4.0 * sample_rate_hz / cutoff))
    return BandLimit(cutoff, sample_rate_hz, math.sqrt(share), decimation, share, pad)


def white_noise_sigma(residual: np.ndarray) -> float:
    """Per-sample noise sigma from the 4th difference of a raw residual (robust MAD)."""
    if len(residual) < 16:
        return 0.0
    d4 = np.diff(residual, 4)
    mad = np.median(np.abs(d4 - np.median(d4)))
    return float(mad * _MAD_TO_SIGMA / math.sqrt(_C84))


def spectral_noise_sigma(residual: np.ndarray, sample_rate_hz: float, pwm_hz: float) -> float | None:
    """Per-sample white-noise sigma from the median Welch level of the residual in
    [0.3, 0.49] fs, away from the PWM harmonics k/T (+-min(600 Hz, 0.3/T)).

    The median over frequency bins is blind to narrow-band content (an
    oscillation the model lacks), which inflates the 4th-difference estimate;
    None when the band holds too few clean bins (low sampling rates)."""
    from scipy.signal import welch

    n = len(residual)
    if n < 256:
        return None
    f, p = welch(residual, fs=sample_rate_hz, nperseg=min(256, n // 4), detrend="constant")
    keep = (f >= 0.3 * sample_rate_hz) & (f <= 0.49 * sample_rate_hz)
    guard = min(600.0, 0.3 * pwm_hz)
    k = np.round(f / pwm_hz)
    keep &= np.abs(f - k * pwm_hz) > guard
    if keep.sum() < 8:
        return None
    return float(math.sqrt(np.median(p[keep]) * 0.5 * sample_rate_hz))


@dataclass(frozen=True)
class Excess:
    """Residual mean square of one signal against what noise alone explains."""

    mean_square: float        # of the band-limited residual
    noise_mean_square: float  # expected from noise in the band
    reference_ms: float       # mean square of the recorded signal
    n_independent: float      # independent samples in the band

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
        """Standard errors by which ms exceeds the noise ms (chi-square, n_independent dof)."""
        se = self.noise_mean_square * math.sqrt(2.0 / max(self.n_independent, 1.0))
        return (self.mean_square - self.noise_mean_square) / se if se > 0 else math.inf

    def exceeds(self, tolerance: float) -> bool:
        return self.excess_nrmse > tolerance and self.z > Z_SIGNIFICANT


def pooled(parts: list[Excess]) -> Excess:
    """The same over a set: sums of squares over all samples of all recordings
    (docs/recordings.md: RMS(recorded - simulated) / RMS(recorded) over the whole set)."""
    tot = sum(p.n_independent for p in parts)
    if tot <= 0:
        return Excess(0.0, 0.0, 0.0, 0.0)
    # weight each recording by its number of samples (n_independent is proportional to it)
    ms = sum(p.mean_square * p.n_independent for p in parts) / tot
    nms = sum(p.noise_mean_square * p.n_independent for p in parts) / tot
    ref = sum(p.reference_ms * p.n_independent for p in parts) / tot
    return Excess(ms, nms, ref, tot)
