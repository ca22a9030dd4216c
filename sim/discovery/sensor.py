"""Sensor-port terms: the true-to-measured map of theta or x (docs/physics.md 12.3).

A sensor port acts on the signal the vocabulary's sensor model reports,
y_v = k*y(t - tau) (sensor_gain, sensor_delay), additively over its terms:

    y_meas = y_v + sum_k c_k * b_k(y_v)

with a static basis of terms.KINDS (e.g. c*y^2, an even nonlinearity), a line
the sensor picks up (c*sin(2 pi f t + phi), variable time), or a sensor dynamic:

    lowpass:  b(y) = y_f - y,    y_f' = 2 pi f (y - y_f), y_f(0) = y(0), integrated
              exactly for y linear between samples (the discretisation of
              docs/physics.md 6.2, sensor_lowpass)
    play:     b(y) = play_b(y) - y,  play_b: out_i = clip(out_{i-1}, y_i - b, y_i + b),
              out_0 = y_0 (backlash in the sensor's linkage; total width 2b)

so c = 1 is the pure filter or the pure play, and a small c its linearisation.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from .terms import KINDS


def play(y: np.ndarray, half_width: float) -> np.ndarray:
    """Play (backlash) operator of half-width b."""
    out = np.empty(len(y))
    v = float(y[0])
    lo_hi = zip((y - half_width).tolist(), (y + half_width).tolist())
    for i, (lo, hi) in enumerate(lo_hi):
        if v < lo:
            v = lo
        elif v > hi:
            v = hi
        out[i] = v
    return out


def lowpass(t: np.ndarray, y: np.ndarray, corner_hz: float) -> np.ndarray:
    """First-order low-pass of a uniformly sampled y, exact for y linear between samples."""
    h = float(t[1] - t[0]) if len(t) > 1 else 1.0
    wh = 2.0 * math.pi * corner_hz * h
    a = math.exp(-wh)
    b0 = 1.0 - (1.0 - a) / wh
    b1 = (1.0 - a) - b0
    out, _ = lfilter([b0, b1], [1.0, -a], y, zi=[y[0] * (1.0 - b0)])
    return out


def sensor_basis(term, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    if term.variable == "time":           # a line picked up by the sensor (kind sine)
        return KINDS[term.kind].basis(t, term.p1, term.p2)
    if term.kind == "lowpass":
        return lowpass(t, y, term.p1) - y
    if term.kind == "play":
        return play(y, term.p1) - y
    return KINDS[term.kind].basis(y, term.p1, term.p2)


def measured_with_terms(terms, signal: str, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """y_meas of the sensor of `signal` ("theta" or "x") under the sensor-port terms."""
    own = [term for term in terms if term.port == f"sensor_{signal}"]
    if not own:
        return y
    return y + sum(term.coefficient * sensor_basis(term, t, y) for term in own)


def true_from_measured(terms, signal: str, t: np.ndarray, y_meas: np.ndarray) -> np.ndarray:
    """The true signal from a measured one, to first order in the coefficients:
    y = y_meas - sum_k c_k b_k(y_meas) (used where a recorded signal is an input,
    theta on the `valve` rig)."""
    own = [term for term in terms if term.port == f"sensor_{signal}"]
    if not own:
        return y_meas
    return y_meas - sum(term.coefficient * sensor_basis(term, t, y_meas) for term in own)
