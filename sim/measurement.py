"""What the rig's sensors report: the sensor effects sensor_delay, sensor_gain and
sensor_lowpass (docs/physics.md sections 6.1, 6.2). A measured signal is the true one
through a first-order low-pass of corner f, delayed by tau and scaled by k:

    y_meas(t) = k * y_f(t - tau),    y_f' = 2 pi f (y - y_f)

with y_f starting at the rest value of y and the delayed signal held at the rest value
before t = 0 (docs/physics.md 7). The rest value defaults to the signal's first sample
(a run starts at rest)."""
from __future__ import annotations

import math

import numpy as np


def measured(t: np.ndarray, signal: np.ndarray, delay: float = 0.0, gain: float = 1.0,
             corner: float = 0.0, rest: float | None = None) -> np.ndarray:
    rest = signal[0] if rest is None else rest
    if corner > 0.0:
        signal = lowpass(t, signal, corner, rest)
    if delay > 0.0:
        signal = np.interp(t - delay, t, signal, left=rest)
    return gain * signal


def lowpass(t: np.ndarray, signal: np.ndarray, corner: float, rest: float) -> np.ndarray:
    """y_f' = 2 pi f (y - y_f), y_f(t_0) = rest, integrated exactly for a y linear between
    the uniform samples t_k (docs/physics.md 6.2), with a = exp(-2 pi f h):

        y_f[k+1] = a y_f[k] + (1 - a) y[k] + (y[k+1] - y[k]) (1 - (1 - a)/(2 pi f h))
    """
    from scipy.signal import lfilter

    signal = np.asarray(signal, dtype=float)
    if len(signal) < 2:
        return np.full_like(signal, rest)
    wh = 2.0 * math.pi * corner * (t[1] - t[0])
    one_minus_a = -math.expm1(-wh)
    new = 1.0 - one_minus_a / wh          # weight of y[k+1]
    old = one_minus_a - new               # weight of y[k]
    # y_f[k] - a y_f[k-1] = new y[k] + old y[k-1], started so that y_f[0] = rest
    out, _ = lfilter([new, old], [1.0, one_minus_a - 1.0], signal, zi=[rest - new * signal[0]])
    return out
