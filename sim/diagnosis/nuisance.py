"""Measurement nuisances (docs/recordings.md section 2): what a rig adds to a
signal that says nothing about the valve's physics, estimated from the data,
reported per recording and signal, and constrained so that it cannot swallow
physics.

- Offset: a constant per recording and signal. It is a linear nuisance,
  refitted (profiled out) in every comparison of a model with the data
  (residuals.py), so it is estimated jointly with the model.
- Mains hum: lines at k f_mains, f_mains near 50 or 60 Hz, found in the
  nominal model's residual. A line at f counts when its power |c|^2 exceeds
  HUM_DETECTION times what the local noise would give, 2 S(f)/T, with S the
  median periodogram level within +-HUM_NEIGHBOURHOOD_HZ around it (a narrow
  line, not a broad misfit), on one recording, or when the ratio summed over
  the set's recordings exceeds what noise reaches (hum is the rig's: one mains
  on every recording); the mains frequency itself is refined over the set
  within +-MAINS_RANGE_HZ on records long enough to resolve it. A hum line within two frequency resolutions of
  a line the input excites (any harmonic of a dwell, any line of a multisine:
  closer than one frequency resolution 1/T, where the two correlate by more
  than sinc(1) over the record) is not separable from the valve's response on that recording and is left
  out there (and said so). The lines' amplitudes and phases are linear
  nuisances like the offset, refitted in every comparison; their frequencies
  stay fixed: hum is a few narrow lines at mains frequencies, nothing else.
- Quantization: the step q of an ADC, from the spacing of the recorded values
  (every difference between distinct values a multiple of the smallest);
  its noise q^2/12 is a floor under the noise spectrum (noise.py).
- A sensor gain, delay or bandwidth is physics (sensor_gain, sensor_delay,
  sensor_lowpass), never a nuisance.

A recording or signal that is mostly nuisance (offset larger than the
response's amplitude, hum larger than the response's RMS, or no motion at
all) is not compared: `mostly_nuisance` says why, the report states it, and
nothing is fitted to it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["MAINS_HZ", "HUM_DETECTION", "HumSearch", "find_mains", "hum_lines", "quantization_step",
           "line_basis", "mostly_nuisance", "BlockNuisances"]

MAINS_HZ = (50.0, 60.0)
MAINS_RANGE_HZ = 0.5            # mains frequency within 1 % of nominal
HUM_DETECTION = 30.0            # line power over the local noise's: chi-square(2) p ~ 1e-13 per line
HUM_FALSE_ALARM = 1e-6          # of a harmonic found from the whole set's residuals
HUM_NEIGHBOURHOOD_HZ = 20.0
_MAX_HARMONIC = 20
_FAMILY_SPAN_S = 0.15          # records that resolve 50 from 60 Hz (1.5 resolutions)


@dataclass
class BlockNuisances:
    """What section 2 estimated for one recording and signal."""

    offset: float = 0.0
    quantization_step: float | None = None
    hum: list = field(default_factory=list)          # [{"frequency_hz", "amplitude", "phase"}]
    hum_not_separable: list = field(default_factory=list)   # mains lines on excited lines [Hz]
    noise: dict = field(default_factory=dict)        # sigma_per_sample, spectrum, source, ...
    mostly_nuisance: str | None = None               # why the block is not compared

    def to_json(self) -> dict:
        out = {"offset": self.offset}
        if self.quantization_step:
            out["quantization_step"] = self.quantization_step
        if self.hum:
            out["hum"] = self.hum
        if self.hum_not_separable:
            out["hum_not_separable_hz"] = self.hum_not_separable
        out["noise"] = self.noise
        if self.mostly_nuisance:
            out["mostly_nuisance"] = self.mostly_nuisance
        return out


def _periodogram(t: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Hann periodogram of r on a uniform reading of t: (f, one-sided PSD, record length)."""
    n = len(r)
    dt = float((t[-1] - t[0]) / (n - 1))
    w = np.hanning(n)
    spec = np.abs(np.fft.rfft((r - np.mean(r)) * w)) ** 2
    psd = 2.0 * spec * dt / np.sum(w**2)
    return np.fft.rfftfreq(n, dt), psd, float(t[-1] - t[0])


def _line_power(t: np.ndarray, r: np.ndarray, f: float) -> float:
    """|c|^2 of the line at f (single-line least squares with a constant)."""
    w = 2 * np.pi * f * t
    X = np.column_stack([np.ones_like(t), np.cos(w), np.sin(w)])
    coef, *_ = np.linalg.lstsq(X, r, rcond=None)
    return float(coef[1] ** 2 + coef[2] ** 2)


@dataclass
class HumSearch:
    """One residual searched for mains lines."""

    t: np.ndarray
    r: np.ndarray
    excited: tuple           # frequencies the input excites (the response lives there)
    top_hz: float            # highest frequency searched
    exclude_neighbours: bool = True   # keep the local noise reference away from excited lines
    record_s: float | None = None     # the whole record's length (separability of a line)

    def excluded(self, f: float) -> bool:
        span = self.record_s or float(self.t[-1] - self.t[0])
        return any(abs(f - g) < 1.0 / span for g in self.excited)

    def significance(self, f: float, f_psd=None) -> float:
        """Line power at f over what the local noise gives there (2 S(f)/T)."""
        freqs, p, span = f_psd if f_psd is not None else _periodogram(self.t, self.r)
        df = freqs[1] - freqs[0]
        near = (np.abs(freqs - f) <= max(HUM_NEIGHBOURHOOD_HZ, 10 * df)) & (np.abs(freqs - f) > 3 * df)
        if self.exclude_neighbours:
            for g in self.excited:
                near &= np.abs(freqs - g) > 3 * df
        if near.sum() < 4:
            return 0.0
        local = float(np.median(p[near])) / (1.0 - 2.0 / 9.0) ** 3    # chi-square(2) median bias
        expected = 2.0 * local / span
        return _line_power(self.t, self.r, f) / expected if expected > 0 else 0.0


def _set_threshold(n: int) -> float:
    """Sum over n residuals of the line-power ratio (each ~ Exp(1) under noise) that noise
    exceeds with probability HUM_FALSE_ALARM."""
    from scipy.stats import gamma

    return float(gamma.isf(HUM_FALSE_ALARM, n))


def find_mains(searches: list[HumSearch]) -> tuple[float | None, dict]:
    """The mains frequency of a set (the 50 or 60 Hz family, refined on long records) and
    the harmonics it carries, {k: summed significance}: a harmonic counts when one
    residual shows it beyond HUM_DETECTION, or when its significance summed over the
    residuals that can separate it exceeds what noise reaches (Gamma(n, 1) at
    HUM_FALSE_ALARM): hum is the rig's, the same mains on every recording. The family
    is the one with the larger summed significance on the records that resolve 10 Hz
    (all records when none does)."""
    specs = [_periodogram(s.t, s.r) for s in searches]
    spans = [float(s.t[-1] - s.t[0]) for s in searches]
    resolving = [k for k, sp in enumerate(spans) if sp >= _FAMILY_SPAN_S] or list(range(len(searches)))
    by_family = {}
    for base in MAINS_HZ:
        found, total = {}, 0.0
        for k in range(1, _MAX_HARMONIC + 1):
            f = k * base
            zs = [(j, s.significance(f, sp)) for j, (s, sp) in enumerate(zip(searches, specs))
                  if f <= s.top_hz and not s.excluded(f)]
            if not zs:
                continue
            values = [z for _, z in zs]
            if max(values) > HUM_DETECTION or sum(values) > _set_threshold(len(values)):
                found[k] = float(sum(values))
                total += sum(z for j, z in zs if j in resolving)
        by_family[base] = (found, total)
    base = max(by_family, key=lambda b: by_family[b][1])
    found = by_family[base][0]
    if not found or by_family[base][1] <= 0:
        return None, {}
    longest = max(range(len(searches)), key=lambda k: spans[k])
    span = spans[longest]
    if span * MAINS_RANGE_HZ > 0.25:            # a long record resolves the mains frequency
        grid = np.linspace(base - MAINS_RANGE_HZ, base + MAINS_RANGE_HZ, 41)
        long = [s for s, sp in zip(searches, spans) if sp > 0.5 * span]
        score = [sum(_line_power(s.t, s.r, k * g) for s in long for k in found) for g in grid]
        base = float(grid[int(np.argmax(score))])
    return base, found


def hum_lines(search: HumSearch, mains_hz: float, harmonics) -> tuple[list[float], list[float]]:
    """(the set's mains lines this residual can separate, those it cannot: on excited lines)."""
    found, blocked = [], []
    for k in sorted(harmonics):
        f = k * mains_hz
        if f > search.top_hz:
            continue
        (blocked if search.excluded(f) else found).append(f)
    return found, blocked


def quantization_step(y: np.ndarray) -> float | None:
    """The step q when every difference between distinct recorded values is a whole
    multiple of the smallest one (to 1 % of q), else None."""
    v = np.unique(np.asarray(y, dtype=float))
    if len(v) < 20:
        return None
    d = np.diff(v)
    q = float(np.min(d))
    scale = float(np.max(np.abs(v)))
    if q <= 1e-8 * scale:
        return None
    ratio = d / q
    if np.mean(np.abs(ratio - np.round(ratio)) <= 0.01) < 0.99:
        return None
    return q


def line_basis(t: np.ndarray, freqs) -> np.ndarray:
    """Columns [1, cos(2 pi f t), sin(2 pi f t), ...] of the offset and hum lines."""
    cols = [np.ones_like(t)]
    for f in freqs:
        w = 2 * np.pi * f * t
        cols += [np.cos(w), np.sin(w)]
    return np.column_stack(cols)


def mostly_nuisance(offset: float, hum_rms: float, response: np.ndarray, unit: str = "") -> str | None:
    """Why a signal is mostly nuisance (None when it is not): no motion, an offset larger than
    the response's amplitude, or hum larger than its RMS."""
    amp = 0.5 * float(np.ptp(response)) if len(response) else 0.0
    rms = float(np.std(response)) if len(response) else 0.0
    if amp <= 0.0:
        return "no motion"
    if abs(offset) > amp:
        return f"the offset {offset:.3g} {unit} is larger than the response's amplitude {amp:.3g} {unit}"
    if hum_rms > rms:
        return f"the mains hum (RMS {hum_rms:.3g} {unit}) is larger than the response (RMS {rms:.3g} {unit})"
    return None
