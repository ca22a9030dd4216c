"""Command and imposed-angle signals for the rig benchmark, as sums of simple parts.

One representation serves Python (vectorised evaluation for the recordings' `u`
column and the controller's samples) and the C reference (`components()`, six numbers
a part, evaluated by reference.c's `imposed`): a constant on a window, a sine on a
window, a linear chirp on a window, a step, a ramp. Every window edge, step and ramp
end is a breakpoint (the integrator restarts there).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CONSTANT, SINE, CHIRP, STEP, RAMP = 0, 1, 2, 3, 4
_INF = 1e30


@dataclass(frozen=True)
class Signal:
    """u(t) or theta(t) [rad] = sum of parts (type, a, b, c, t0, t1); 0 where no part acts."""

    parts: tuple = ()

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        for kind, a, b, c, t0, t1 in self.parts:
            inside = (t >= t0) & (t < t1)
            if kind == CONSTANT:
                out = out + np.where(inside, a, 0.0)
            elif kind == SINE:
                out = out + np.where(inside, a * np.sin(2 * np.pi * b * (t - t0) + c), 0.0)
            elif kind == CHIRP:
                tau = t - t0
                k = (c - b) / (t1 - t0)
                out = out + np.where(inside, a * np.sin(2 * np.pi * (b * tau + 0.5 * k * tau**2)), 0.0)
            elif kind == STEP:
                out = out + np.where(t >= t0, a, 0.0)
            elif kind == RAMP:
                out = out + a * np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        return out

    def __add__(self, other: Signal) -> Signal:
        return Signal(self.parts + other.parts)

    def components(self) -> np.ndarray:
        return np.array([list(p) for p in self.parts], dtype=float).reshape(-1, 6)

    def breakpoints(self) -> list[float]:
        out = set()
        for kind, _a, _b, _c, t0, t1 in self.parts:
            out.add(float(t0))
            if kind != STEP and t1 < _INF / 2:
                out.add(float(t1))
        return sorted(v for v in out if v > 0.0)

    def at_zero(self) -> float:
        return float(self(np.array([0.0]))[0])


def constant(value: float, t0: float = 0.0, t1: float = _INF) -> Signal:
    return Signal(((CONSTANT, float(value), 0.0, 0.0, float(t0), float(t1)),))


def sine(amplitude: float, frequency: float, phase: float = 0.0, t0: float = 0.0, t1: float = _INF) -> Signal:
    return Signal(((SINE, float(amplitude), float(frequency), float(phase), float(t0), float(t1)),))


def chirp(amplitude: float, f0: float, f1: float, t0: float, t1: float) -> Signal:
    return Signal(((CHIRP, float(amplitude), float(f0), float(f1), float(t0), float(t1)),))


def step(amplitude: float, t0: float) -> Signal:
    return Signal(((STEP, float(amplitude), 0.0, 0.0, float(t0), _INF),))


def ramp(change: float, t0: float, t1: float) -> Signal:
    return Signal(((RAMP, float(change), 0.0, 0.0, float(t0), float(t1)),))


def piecewise_linear(times, values) -> Signal:
    """Through the knots (t_i, v_i), held beyond the last: v_0 from t = 0 plus one ramp per
    interval."""
    times, values = np.asarray(times, float), np.asarray(values, float)
    out = constant(values[0]) if values[0] != 0.0 else Signal()
    for i in range(len(times) - 1):
        if values[i + 1] != values[i]:
            out = out + ramp(values[i + 1] - values[i], times[i], times[i + 1])
    return out


def from_command(command) -> Signal:
    """valve2d's Sine and Step (and a Signal) as a Signal (for the valve experiment in C)."""
    if isinstance(command, Signal):
        return command
    name = type(command).__name__
    if name == "Sine":
        return sine(command.amplitude, command.frequency)
    if name == "Step":
        return step(command.amplitude, command.start)
    if name == "Chirp":
        return chirp(command.amplitude, command.f0, command.f1, 0.0, command.sweep_time)
    raise TypeError(f"no Signal form for {command!r}")


def crest_factor(values) -> float:
    values = np.asarray(values, float)
    return float(np.max(np.abs(values)) / math.sqrt(np.mean(values**2)))
