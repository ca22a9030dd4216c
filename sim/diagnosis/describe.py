"""What each recording of a campaign is: sine dwell, step or chirp, at which
amplitude (fraction of the full stroke N_0*dtheta) and frequency.

The diagnosis reads this from the input signal itself (u for a `digital`
experiment, the imposed theta for a `valve` one), never from the free-text
description, so that a recording set written by any rig or generator is
described the same way.

Harmonic analysis: a steady sine dwell at f is fitted by least squares as

    y(t) ~ c_0 + sum_k Re(c_k exp(i 2 pi k f t)),   k = 1..n

over whole periods after the start-up transient; c_1 of an output over c_1 of
the command is the first-harmonic (describing-function) response.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

# a sine fit explaining less than this share of the input's variance is not a dwell
_SINE_FIT_MIN_R2 = 0.98
# an input whose largest sample-to-sample jump exceeds this share of its range is a step
_STEP_JUMP_SHARE = 0.3
# start-up skipped before a dwell counts as steady: the stepper settles in a few
# ms (w_m ~ 2 pi 390 Hz, xi_m = 0.35); at least one period and 10 ms
_SETTLE_S = 0.010


@dataclass(frozen=True)
class RecordingInfo:
    """How a recording excites the valve."""

    name: str
    experiment: str                 # "digital" | "valve"
    kind: str                       # "sine" | "step" | "chirp" | "other"
    amplitude_frac: float           # peak input / full stroke (step: its height)
    frequency_hz: float | None      # sine dwells only
    band_hz: tuple[float, float]    # frequencies the input covers
    sample_rate_hz: float
    duration: float

    @property
    def label(self) -> str:
        a = f"{100 * self.amplitude_frac:.0f} % stroke"
        exp = "" if self.experiment == "digital" else " (valve rig)"
        if self.kind == "sine":
            return f"sine {a}, {self.frequency_hz:g} Hz{exp}"
        if self.kind == "chirp":
            return f"chirp {a}, {self.band_hz[0]:.0f}-{self.band_hz[1]:.0f} Hz{exp}"
        if self.kind == "step":
            return f"step {a}{exp}"
        return f"{self.name}{exp}"

    @property
    def settle_time(self) -> float:
        if self.kind == "sine" and self.frequency_hz:
            return max(_SETTLE_S, 1.0 / self.frequency_hz)
        return _SETTLE_S


def _sine_fit(t, y, f):
    X = np.column_stack([np.ones_like(t), np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t)])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ coef
    return coef, float(np.sum(resid**2))


def _dominant_frequency(t, y):
    """Peak of the zero-padded spectrum, refined by a local search on the sine-fit residual."""
    yc = y - np.mean(y)
    dt = float(np.median(np.diff(t)))
    n = int(2 ** math.ceil(math.log2(len(yc) * 8)))
    spec = np.abs(np.fft.rfft(yc * np.hanning(len(yc)), n))
    freqs = np.fft.rfftfreq(n, dt)
    k = int(np.argmax(spec[1:])) + 1
    f0 = freqs[k]
    df = freqs[1] - freqs[0]
    grid = np.linspace(max(f0 - 2 * df, df / 4), f0 + 2 * df, 21)
    sse = [_sine_fit(t, y, f)[1] for f in grid]
    k = int(np.argmin(sse))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    best = minimize_scalar(lambda f: _sine_fit(t, y, f)[1], bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-6 * f0})
    return float(best.x)


def _nice(f: float) -> float:
    """A detected frequency, rounded to 4 significant digits (200.0, not 199.98)."""
    return float(f"{f:.4g}")


def _zero_crossing_band(t, y):
    yc = y - np.median(y)
    s = np.signbit(yc)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    if len(idx) < 4:
        return (0.0, 0.0)
    gaps = np.diff(t[idx])
    inst = 0.5 / gaps
    order = np.argsort(inst)
    share = np.cumsum(gaps[order]) / np.sum(gaps)     # weighted by time, not by crossing count
    pick = lambda q: float(inst[order][min(np.searchsorted(share, q), len(order) - 1)])  # noqa: E731
    return (pick(0.02), pick(0.98))


def describe(rec, full_stroke: float) -> RecordingInfo:
    """Kind, amplitude and frequency of one recording (from its input signal)."""
    t = rec.t - rec.t[0]
    y = rec.theta if rec.experiment == "valve" else rec.u
    fs = 1.0 / float(np.median(np.diff(t)))
    duration = float(t[-1])
    span = float(np.ptp(y))
    base = dict(name=rec.name, experiment=rec.experiment, sample_rate_hz=fs, duration=duration)
    if span <= 0:
        return RecordingInfo(kind="other", amplitude_frac=0.0, frequency_hz=None, band_hz=(0.0, 0.0), **base)
    if np.max(np.abs(np.diff(y))) > _STEP_JUMP_SHARE * span:
        height = float(np.median(y[-max(3, len(y) // 10):]) - np.median(y[:3]))
        return RecordingInfo(kind="step", amplitude_frac=abs(height) / full_stroke, frequency_hz=None,
                             band_hz=(0.0, 0.5 * fs), **base)
    f = _dominant_frequency(t, y)
    coef, sse = _sine_fit(t, y, f)
    var = float(np.sum((y - np.mean(y)) ** 2))
    amp = math.hypot(coef[1], coef[2])
    if var > 0 and 1.0 - sse / var >= _SINE_FIT_MIN_R2:
        return RecordingInfo(kind="sine", amplitude_frac=amp / full_stroke, frequency_hz=_nice(f),
                             band_hz=(f, f), **base)
    band = _zero_crossing_band(t, y)
    kind = "chirp" if band[1] > 1.5 * max(band[0], 1e-9) else "other"
    peak = 0.5 * span
    return RecordingInfo(kind=kind, amplitude_frac=peak / full_stroke, frequency_hz=None, band_hz=band, **base)


def steady_window(info: RecordingInfo, t: np.ndarray) -> np.ndarray:
    """Boolean mask of the steady part of a dwell: after settling, whole periods to the end."""
    t = t - t[0]
    if info.kind != "sine" or not info.frequency_hz:
        return t >= info.settle_time
    period = 1.0 / info.frequency_hz
    n_periods = math.floor((t[-1] - info.settle_time) / period)
    if n_periods < 1:
        return t >= 0.0
    start = t[-1] - n_periods * period
    return t >= start - 1e-12


def harmonics(t: np.ndarray, y: np.ndarray, f: float, n: int = 7) -> np.ndarray:
    """Complex harmonic amplitudes c_0..c_n of y at multiples of f (least squares).

    y ~ Re(c_0) + sum_k Re(c_k exp(i 2 pi k f t)); |c_k| is the amplitude of harmonic k."""
    cols = [np.ones_like(t)]
    for k in range(1, n + 1):
        w = 2 * np.pi * k * f * t
        cols += [np.cos(w), np.sin(w)]
    X = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    c = np.empty(n + 1, dtype=complex)
    c[0] = coef[0]
    c[1:] = coef[1::2] - 1j * coef[2::2]
    return c
