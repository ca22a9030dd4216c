"""Command signals u(t) for the controller (desired spool angle, rad).

Amplitudes are given as fractions of the full stroke N_0*dtheta (docs/physics.md 5).
Each command is a callable on time arrays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import Valve2dError

__all__ = ["Sine", "Step", "Chirp", "Sampled", "check_amplitude", "check_frequency"]


@dataclass(frozen=True)
class Sine:
    amplitude: float   # rad
    frequency: float   # Hz

    def __call__(self, t):
        return self.amplitude * np.sin(2 * np.pi * self.frequency * np.asarray(t))

    def rate(self, t):
        return self.amplitude * 2 * np.pi * self.frequency * np.cos(2 * np.pi * self.frequency * np.asarray(t))


@dataclass(frozen=True)
class Step:
    amplitude: float   # rad
    start: float = 0.0  # s

    def __call__(self, t):
        return np.where(np.asarray(t) >= self.start, self.amplitude, 0.0)


@dataclass(frozen=True)
class Chirp:
    """Linear chirp from f0 to f1 over `sweep_time` seconds."""

    amplitude: float
    f0: float
    f1: float
    sweep_time: float

    def __call__(self, t):
        t = np.asarray(t)
        k = (self.f1 - self.f0) / self.sweep_time
        return self.amplitude * np.sin(2 * np.pi * (self.f0 * t + 0.5 * k * t**2))


@dataclass(frozen=True)
class Sampled:
    """A recorded command u(t_i), linearly interpolated, held beyond its ends."""

    t: np.ndarray
    u: np.ndarray

    def __call__(self, t):
        return np.interp(np.asarray(t), self.t, self.u)


def check_amplitude(frac: float, what: str = "amplitude", stroke: float | None = None) -> float:
    """An amplitude as a fraction of the full stroke, in (0, 1]: the one rule of
    `scale.check_command_fraction` (beyond the stroke is refused, never clipped)."""
    from .parameters import PAPER
    from .scale import check_command_fraction

    return check_command_fraction(float(frac), PAPER.full_stroke if stroke is None else stroke, what)


def check_frequency(f: float, nyquist: float, what: str = "frequency") -> float:
    if not np.isfinite(f) or f <= 0.0:
        raise Valve2dError(f"{what} = {f} Hz must be positive")
    if f >= nyquist:
        raise Valve2dError(
            f"{what} = {f:g} Hz is at or beyond the controller's Nyquist limit 1/(2T) = {nyquist:g} Hz")
    return float(f)
