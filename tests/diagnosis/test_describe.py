"""describe.py: what a recording is comes from its input, never from its name."""
from pathlib import Path

import numpy as np
import pytest

from valve2d import PAPER, Sine, Step
from valve2d.sim import campaign as C
from valve2d.sim.diagnosis.describe import describe, steady_window
from valve2d.sim.recording import Recording

S = PAPER.full_stroke


def _rec(command, duration=0.2, fs=10000.0, name="whatever", experiment="digital", jitter=0.0, seed=0):
    t = np.arange(int(duration * fs) + 1) / fs
    if jitter:
        t[1:-1] += np.random.default_rng(seed).uniform(-jitter, jitter, len(t) - 2) / fs
    u = np.asarray(command(t), dtype=float)
    zero = np.zeros_like(t)
    if experiment == "valve":
        return Recording(Path(f"{name}.csv"), t, u, zero, None, experiment)
    return Recording(Path(f"{name}.csv"), t, zero, zero, u, experiment)


def test_sine_amplitude_and_frequency_from_the_input():
    info = describe(_rec(Sine(0.25 * S, 120.0), fs=7300.0), S)
    assert info.kind == "sine" and info.periodic
    assert info.frequency_hz == pytest.approx(120.0, rel=1e-4)
    assert info.amplitude_frac == pytest.approx(0.25, rel=1e-3)
    assert info.lines_hz == (info.frequency_hz,)


def test_the_name_says_nothing():
    a = describe(_rec(Sine(0.1 * S, 40.0), name="step_a050"), S)
    b = describe(_rec(Sine(0.1 * S, 40.0), name="chirp"), S)
    assert (a.kind, a.label, a.content_key) == (b.kind, b.label, b.content_key)


def test_multisine_lines_and_base_frequency():
    cmd = C.Multisine((0.1 * S, 0.05 * S, 0.05 * S), (20.0, 60.0, 140.0), (0.0, 1.0, 2.0))
    info = describe(_rec(cmd, duration=0.2), S)
    assert info.kind == "multisine" and info.periodic
    assert info.frequency_hz == pytest.approx(20.0, rel=1e-3)
    assert info.lines_hz == pytest.approx((20.0, 60.0, 140.0), rel=1e-3)


def test_step_staircase_rest_and_ramp():
    step = describe(_rec(Step(0.5 * S, 0.03), duration=0.08), S)
    assert step.kind == "step" and step.amplitude_frac == pytest.approx(0.5, rel=1e-3)
    assert step.jumps == pytest.approx((0.03,), abs=1e-4) and len(step.rests) == 2
    stairs = describe(_rec(C.Staircase((0.0, 0.1 * S, 0.3 * S, -0.2 * S), 0.025), duration=0.1), S)
    assert stairs.kind == "staircase" and len(stairs.jumps) == 3 and len(stairs.rests) == 4
    rest = describe(_rec(lambda t: np.full_like(t, 0.2 * S), duration=0.05), S)
    assert rest.kind == "rest" and rest.initial_frac == pytest.approx(0.2)
    ramp = describe(_rec(C.Ramp((0.0, 0.02, 0.06, 0.08), (0.0, 0.3 * S, -0.3 * S, 0.0)), duration=0.08), S)
    assert ramp.kind == "ramp"


def test_chirp_and_a_periodic_square_wave():
    chirp = describe(_rec(lambda t: 0.2 * S * np.sin(2 * np.pi * (10 * t + 0.5 * 700 * t**2)), duration=0.4), S)
    assert chirp.kind == "chirp" and chirp.band_hz[0] < 30 and chirp.band_hz[1] > 200
    square = describe(_rec(lambda t: 0.2 * S * np.sign(np.sin(2 * np.pi * 50.0 * t + 0.3)), duration=0.2), S)
    assert square.periodic and square.frequency_hz == pytest.approx(50.0, rel=1e-3)


def test_rest_before_and_after_the_motion_and_an_offset_start():
    cmd = C.Windowed(Sine(0.2 * S, 80.0), 0.03, 0.13, rest=0.0)
    info = describe(_rec(cmd, duration=0.18), S)
    assert info.kind == "sine" and info.frequency_hz == pytest.approx(80.0, rel=1e-3)
    assert info.motion[0] == pytest.approx(0.03, abs=2e-4) and info.motion[1] == pytest.approx(0.13, abs=2e-4)
    t = np.arange(0, 0.18, 1e-4)
    m = steady_window(info, t)
    assert t[m][0] >= 0.03 + 0.0125 - 1e-9 and t[m][-1] <= 0.13 + 1e-9
    assert (t[m][-1] - t[m][0] + 1e-4) * 80.0 == pytest.approx(round((t[m][-1] - t[m][0] + 1e-4) * 80.0), abs=0.02)
    off = describe(_rec(lambda t: 0.3 * S + 0.1 * S * np.sin(2 * np.pi * 50 * t + 1.0)), S)
    assert off.kind == "sine" and off.mean_frac == pytest.approx(0.3, abs=1e-3)
    assert off.initial_frac == pytest.approx(0.3 + 0.1 * np.sin(1.0), abs=1e-3)


def test_irregular_sampling_is_noticed():
    info = describe(_rec(Sine(0.25 * S, 100.0), jitter=0.2), S)
    assert not info.uniform and info.kind == "sine"
    assert describe(_rec(Sine(0.25 * S, 100.0)), S).uniform


def test_valve_rig_input_is_the_imposed_rotation():
    info = describe(_rec(Sine(0.5 * S, 200.0), duration=0.05, experiment="valve"), S)
    assert info.experiment == "valve" and info.kind == "sine" and "valve rig" in info.label
