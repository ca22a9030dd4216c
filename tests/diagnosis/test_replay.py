"""replay.py: the recorded command as the controller saw it, the rest start, sensors."""
import numpy as np
import pytest

from valve2d import PAPER, Effect, Run, simulate_batch
from valve2d.sim.diagnosis.replay import (
    REST_SETTLE_S,
    RecordedCommand,
    Spec,
    ambiguous_jumps,
    measure_signal,
    rest_started,
)


def test_recorded_command_is_exact_at_samples_and_third_order_between():
    fs, f = 7300.0, 250.0
    t = np.arange(0, 0.05, 1 / fs)
    u = np.sin(2 * np.pi * f * t)
    cmd = RecordedCommand(t, u)
    assert np.allclose(cmd(t), u)
    x = np.linspace(t[2], t[-3], 5000)
    cubic = np.max(np.abs(cmd(x) - np.sin(2 * np.pi * f * x)))
    linear = np.max(np.abs(np.interp(x, t, u) - np.sin(2 * np.pi * f * x)))
    assert linear > 0.004 and cubic < 0.1 * linear


def test_a_jump_is_a_step_that_never_rings_and_its_reading_is_a_choice():
    t = np.arange(11) * 1e-4
    u = np.where(np.arange(11) >= 5, 1.0, 0.0)
    x = np.linspace(0, 1e-3, 1001)
    late, early = RecordedCommand(t, u, (5,), (False,)), RecordedCommand(t, u, (5,), (True,))
    for c in (late, early):
        y = c(x)
        assert y.min() >= 0.0 and y.max() <= 1.0
    mid = (x > 4e-4) & (x < 5e-4)
    assert np.all(late(x)[mid] == 0.0) and np.all(early(x)[mid] == 1.0)
    half = RecordedCommand(t, u, (5,), midpoint=True)
    assert half(np.array([4.4e-4]))[0] == 0.0 and half(np.array([4.6e-4]))[0] == 1.0


def test_ambiguous_jumps_are_those_whose_interval_holds_a_controller_instant():
    T = 0.5e-3
    t = np.arange(0, 0.01, 1e-4)
    assert ambiguous_jumps(t, (5e-3,), T) == (50,)            # sample 50 sits on the instant 10 T
    assert ambiguous_jumps(t, (5.2e-3,), T) == ()             # (5.1, 5.2] ms holds no k T


def test_rest_start_holds_the_initial_command_for_whole_controller_periods():
    u0 = 0.25 * PAPER.full_stroke          # two whole steps: a still rest (between steps PWM dithers)
    run = Run(lambda tt: u0 + 0.01 * np.sin(2 * np.pi * 50 * np.asarray(tt)), 0.05)
    started, lead = rest_started(run)
    if lead == 0.0:                               # the simulator knows Run(rest_command=...)
        assert started.rest_command == pytest.approx(u0)
        return
    assert lead >= REST_SETTLE_S and abs(lead / PAPER.T - round(lead / PAPER.T)) < 1e-9
    assert started.duration == pytest.approx(run.duration + lead)
    assert np.allclose(started.command(np.linspace(0, lead, 7)), u0)
    # the valve is still when the recording starts
    res = simulate_batch([started])[0]
    k0 = int(round(lead / res.dt))
    assert abs(res.theta[k0] - u0) < 0.01 * PAPER.full_stroke
    assert np.std(res.theta[k0 - 20:k0 + 1]) < 1e-4 * PAPER.full_stroke


def test_sensor_effects_on_cached_signals():
    spec = Spec(PAPER).with_effect(Effect("sensor_delay", {"tau_x": 1e-3, "tau_theta": 0.0}))
    spec = spec.with_effect(Effect("sensor_gain", {"k_x": 2.0, "k_theta": 1.0}))
    assert spec.sensor_of("x") == {"tau": 1e-3, "k": 2.0, "f": 0.0}
    t = np.arange(0, 0.01, 1e-4)
    y = np.sin(2 * np.pi * 100 * t)
    out = measure_signal(t, y, spec.sensor_of("x"))
    assert out[20] == pytest.approx(2.0 * y[10])
    assert spec.physics_key() == Spec(PAPER).physics_key()       # sensors need no new rollout
