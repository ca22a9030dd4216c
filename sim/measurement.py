"""What the rig's sensors report: the sensor_delay and sensor_gain effects
(docs/physics.md section 6). A measured signal is the true one delayed by tau and
scaled by k:  y_meas(t) = k * y_true(t - tau)  (y_true held at its initial value
before t = 0)."""
from __future__ import annotations

import numpy as np


def measured(t: np.ndarray, signal: np.ndarray, delay: float = 0.0, gain: float = 1.0) -> np.ndarray:
    if delay > 0.0:
        signal = np.interp(t - delay, t, signal, left=signal[0])
    return gain * signal
