"""Signal helpers the diagnosis shares (one home for each): line fits at given
frequencies, the dominant frequency of a record, one-sided power spectra.

Line fit: y(t) ~ c_0 + sum_j Re(c_j exp(i 2 pi f_j t)) by least squares at the
samples' own times (any sampling), so |c_j| is the amplitude of line j and
arg(c_j) its phase; for the harmonics of a dwell f_j = j f.

Power spectral density: one-sided, in unit^2/Hz, so that the mean square of a
signal is the integral of its PSD over [0, fs/2] (scipy.signal.welch, Hann
segments, 50 % overlap).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

__all__ = ["line_fit", "harmonic_fit", "harmonics", "dominant_frequency", "sine_fit_sse", "psd", "periodogram",
           "nice_frequency", "mad_sigma"]

_MAD_TO_SIGMA = 1.0 / 0.6744897501960817


def line_fit(t: np.ndarray, y: np.ndarray, freqs, constant: bool = True) -> tuple[float, np.ndarray]:
    """(c_0, [c_j]) of y ~ c_0 + sum_j Re(c_j e^{i 2 pi f_j t}) (least squares).

    `y` may be 2-D (signals as columns): then c_0 is a row and [c_j] a matrix
    (lines x signals)."""
    t = np.asarray(t, dtype=float)
    freqs = np.atleast_1d(np.asarray(freqs, dtype=float))
    k = 1 if constant else 0
    X = np.empty((len(t), k + 2 * len(freqs)))
    if constant:
        X[:, 0] = 1.0
    w = np.outer(t, 2 * np.pi * freqs)
    X[:, k::2] = np.cos(w)
    X[:, k + 1::2] = np.sin(w)
    y = np.asarray(y, dtype=float)
    G = X.T @ X
    try:           # normal equations: the lines are well separated over the records fitted
        coef = np.linalg.solve(G, X.T @ y)
        if not np.all(np.isfinite(coef)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    c0 = coef[0] if constant else 0.0
    return c0, coef[k::2] - 1j * coef[k + 1::2]


def harmonic_fit(t: np.ndarray, y: np.ndarray, f: float, ks) -> np.ndarray:
    """Complex amplitudes at the harmonics ks * f of y (1-D or signals as columns) over
    a window of whole periods: by one FFT when the samples are uniform and a period
    holds a whole number of them (the harmonics are then exactly orthogonal DFT bins
    and the least-squares fit is the DFT), else by least squares (line_fit)."""
    t = np.asarray(t, dtype=float)
    ks = np.asarray(ks, dtype=int)
    n = len(t)
    if n > 2:
        dt = (t[-1] - t[0]) / (n - 1)
        m = 1.0 / (f * dt)
        uniform = np.max(np.abs(np.diff(t) - dt)) <= 1e-6 * dt
        if uniform and abs(m - round(m)) < 1e-6 * m:
            m = int(round(m))
            P = n // m
            if P >= 1 and ks.max() * P < (P * m) // 2:
                seg = np.asarray(y, dtype=float)[-P * m:]
                spec = np.fft.rfft(seg, axis=0) * (2.0 / (P * m))
                phase = np.exp(-2j * np.pi * f * np.outer(ks, [t[-P * m]])) if spec.ndim > 1 else \
                    np.exp(-2j * np.pi * f * ks * t[-P * m])
                return spec[ks * P] * phase
    return line_fit(t, y, ks * f)[1]


def harmonics(t: np.ndarray, y: np.ndarray, f: float, n: int = 7) -> np.ndarray:
    """Complex amplitudes c_0..c_n of y at multiples of f (c_0 real: the mean)."""
    c0, c = line_fit(t, y, f * np.arange(1, n + 1))
    return np.concatenate([[complex(c0)], c])


def sine_fit_sse(t, y, f) -> tuple[float, complex, float]:
    """(mean, amplitude c, sum of squared residuals) of the best sine at f."""
    c0, c = line_fit(t, y, [f])
    fitted = c0 + np.real(c[0] * np.exp(2j * np.pi * f * t))
    return float(c0), complex(c[0]), float(np.sum((y - fitted) ** 2))


def periodogram(y: np.ndarray, sample_rate_hz: float, *, window: str = "hann", pad: int = 1
                ) -> tuple[np.ndarray, np.ndarray]:
    """One-sided periodogram [unit^2/Hz] of y (mean removed; `window` "hann" or "boxcar"),
    scaled so that noise of density S(f) gives S(f) in every bin on average; with pad > 1
    zero-padded to the power of two at least pad x len(y) (interpolated bins, for peaks)."""
    y = np.asarray(y, dtype=float)
    n = len(y)
    w = np.hanning(n) if window == "hann" else np.ones(n)
    m = n if pad <= 1 else 1 << int(math.ceil(math.log2(n * pad)))
    spec = np.abs(np.fft.rfft((y - np.mean(y)) * w, m)) ** 2
    return np.fft.rfftfreq(m, 1.0 / sample_rate_hz), 2.0 * spec / (sample_rate_hz * np.sum(w**2))


def dominant_frequency(t: np.ndarray, y: np.ndarray, exclude: tuple = ()) -> float:
    """Peak of the zero-padded Hann spectrum (bins within 2 resolutions of a
    frequency in `exclude` skipped), refined on the sine-fit residual."""
    dt = float(np.median(np.diff(t)))
    freqs, spec = periodogram(y, 1.0 / dt, pad=8)
    span = float(t[-1] - t[0])
    for f_ex in exclude:
        spec[np.abs(freqs - f_ex) < 2.0 / span] = 0.0
    k = int(np.argmax(spec[1:])) + 1
    f0 = freqs[k]
    df = freqs[1] - freqs[0]
    grid = np.linspace(max(f0 - 2 * df, df / 4), f0 + 2 * df, 21)
    sse = [sine_fit_sse(t, y, f)[2] for f in grid]
    k = int(np.argmin(sse))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    best = minimize_scalar(lambda f: sine_fit_sse(t, y, f)[2], bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-6 * f0})
    return float(best.x)


def nice_frequency(f: float) -> float:
    """A detected frequency, rounded to 4 significant digits (200.0, not 199.98)."""
    return float(f"{f:.4g}")


def psd(y: np.ndarray, sample_rate_hz: float, nperseg: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD [unit^2/Hz] (Hann, 50 % overlap, mean removed)."""
    from scipy.signal import welch

    n = len(y)
    if nperseg is None:
        nperseg = min(n, 1024)
    nperseg = max(8, min(nperseg, n))
    return welch(y, fs=sample_rate_hz, nperseg=nperseg, detrend="constant")


def mad_sigma(v: np.ndarray) -> float:
    """Robust standard deviation (median absolute deviation / 0.6745)."""
    v = np.asarray(v, dtype=float)
    if v.size == 0:
        return 0.0
    return float(np.median(np.abs(v - np.median(v))) * _MAD_TO_SIGMA)
