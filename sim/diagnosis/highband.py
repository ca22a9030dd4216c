"""Above the comparison band: what the valve does that the model lacks, phase-free.

Above f_c (noise.py) a time-domain comparison is meaningless twice over:
implementations differ honestly in PWM ripple there, and what matters
physically there, a self-excited oscillation (oil column against the spool,
a coupling resonance rung by the PWM), has a phase no model can reproduce
sample by sample (a 0.1 % change of the bulk modulus shifts such an
oscillation by a third of its RMS). So the high band is compared by power:
Hann periodograms of the recorded and the predicted signal (one FFT each, over
the record's longest leading part of a length the FFT factors well, at most 1 %
shorter: usually all but its last sample), summed over bands of HF_BAND_HZ from f_c to fs/2,

    d_j = sqrt(P_rec,j) - sqrt(P_pred,j + P_noise,j),

with P_noise,j the noise spectrum (noise.py) integrated over band j. A block's
cost is sum_j d_j^2 over (the nominal model's own high-band
power, i.e. its PWM ripple, + (floor * RMS)^2 + noise power): ripple
differences between implementations stay near 1, an oscillation the model
lacks does not.

A high-band mismatch is recorded power beyond noise, beyond four times the
nominal model's power in that band (twice its ripple amplitude: no honest
PWM implementation differs by more) and beyond four standard errors of the
Welch estimate, summed over bands; above RECORDING_TOLERANCE of the signal
RMS (set: SET_TOLERANCE) it is reported.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as _fft

from .noise import MODEL_FORM_FLOOR

__all__ = ["HF_BAND_HZ", "HighBand", "HFBlock", "high_band", "band_powers", "noise_powers", "hf_block",
           "extra_band_words"]

HF_BAND_HZ = 250.0
_RIPPLE_POWER_ALLOWANCE = 4.0
_PERIODOGRAM_MAX_DROP = 0.01   # share of a record a periodogram may leave out for an FFT-friendly length


@dataclass(frozen=True)
class HighBand:
    """Band edges for one sampling rate and record length."""

    edges: np.ndarray       # [Hz], from f_c to fs/2
    sample_rate_hz: float
    n_samples: int

    @property
    def centres(self) -> np.ndarray:
        return 0.5 * (self.edges[1:] + self.edges[:-1])


def high_band(cutoff_hz: float, sample_rate_hz: float, n_samples: int) -> HighBand | None:
    nyq = 0.5 * sample_rate_hz
    if nyq <= cutoff_hz * 1.5 or n_samples < 64:
        return None
    edges = np.append(np.arange(cutoff_hz, nyq - 0.5 * HF_BAND_HZ, HF_BAND_HZ), nyq)
    return HighBand(edges, sample_rate_hz, n_samples)


@functools.lru_cache(maxsize=64)
def _bands(n: int, fs: float, edges: tuple) -> tuple:
    f = np.fft.rfftfreq(n, 1.0 / fs)
    e = np.asarray(edges)
    idx = np.searchsorted(e, f, side="right") - 1
    inside = (idx >= 0) & (idx < len(e) - 1) & (f >= e[0])
    bins = np.bincount(idx[inside], minlength=len(e) - 1).astype(float)
    w = np.hanning(n)
    return idx[inside], inside, bins, w, float(np.sum(w**2))


def periodogram_length(n: int) -> int:
    """The samples a high-band periodogram reads of a record of n: the longest leading part
    whose length the FFT factors into primes up to 11 (scipy.fft.prev_fast_len), if that
    drops at most 1 % of the record (a record of k fs + 1 samples loses its last one), else
    all n. A record's own length is often prime (3001, 4001 samples), where the exact FFT
    costs 3-6x as much."""
    fast = _fft.prev_fast_len(int(n))
    return fast if n - fast <= _PERIODOGRAM_MAX_DROP * n else int(n)


def band_powers(hb: HighBand, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(power per band [unit^2], degrees of freedom per band) of the Hann periodogram of y's
    first periodogram_length samples; y 2-D: the powers of each row (one FFT call), rows x
    bands."""
    y = np.asarray(y, dtype=float)
    n = periodogram_length(y.shape[-1])
    band_of, inside, bins, w, w2 = _bands(n, hb.sample_rate_hz, tuple(hb.edges))
    rows = y.reshape(-1, y.shape[-1])[:, :n]
    centred = (rows - rows.mean(axis=1, keepdims=True)) * w
    spec = np.abs(_fft.rfft(centred, axis=-1)) ** 2 * (2.0 / (w2 * n))
    out = np.vstack([np.bincount(band_of, weights=s[inside], minlength=len(hb.edges) - 1) for s in spec])
    out = out[0] if y.ndim == 1 else out
    # Hann bins overlap: about 2 degrees of freedom per 1.5 bins
    return out, np.maximum(2.0 * bins / 1.5, 2.0)


def noise_powers(hb: HighBand, noise) -> np.ndarray:
    """The noise spectrum (noise.NoiseSpectrum) integrated over each band [unit^2]."""
    if noise is None:
        return np.zeros(len(hb.edges) - 1)
    return np.array([noise.band_ms(lo=a, hi=b) for a, b in zip(hb.edges[:-1], hb.edges[1:])])


@dataclass
class HFBlock:
    index: int
    signal: str
    d: np.ndarray              # sqrt(P_rec) - sqrt(P_pred + P_noise), per band
    weight: float
    extra_power: float         # recorded power beyond noise, ripple allowance and fluctuation
    extra_by_band: np.ndarray
    reference_ms: float

    @property
    def cost(self) -> float:
        return float(np.sum(self.d**2)) * self.weight**2

    @property
    def excess_nrmse(self) -> float:
        return math.sqrt(self.extra_power / self.reference_ms) if self.reference_ms > 0 else 0.0


def hf_block(index, sig, *, p_rec, dof, p_pred, p_noise, p_ripple_nominal, rms) -> HFBlock:
    d = np.sqrt(p_rec) - np.sqrt(p_pred + p_noise)
    weight = 1.0 / math.sqrt(float(np.sum(p_ripple_nominal)) + (MODEL_FORM_FLOOR * rms) ** 2
                             + float(np.sum(p_noise)) + 1e-300)
    std = (p_noise + p_pred) * np.sqrt(2.0 / dof)
    extra = np.maximum(0.0, p_rec - p_noise - _RIPPLE_POWER_ALLOWANCE * p_pred - 4.0 * std)
    return HFBlock(index, sig, d, weight, float(np.sum(extra)), extra, rms**2)


def extra_band_words(hb: HighBand, extra: np.ndarray) -> tuple[float, float]:
    """Band [Hz] holding 10..90 % of the extra power."""
    c = np.cumsum(extra)
    if c[-1] <= 0:
        return (float(hb.edges[0]), float(hb.edges[-1]))
    c /= c[-1]
    lo = hb.edges[int(np.searchsorted(c, 0.1))]
    hi = hb.edges[min(int(np.searchsorted(c, 0.9)) + 1, len(hb.edges) - 1)]
    return (float(lo), float(hi))
