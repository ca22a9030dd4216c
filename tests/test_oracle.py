"""The MuJoCo simulator against the independent ODE oracle (tests/oracle.py).

The oracle integrates docs/physics.md sections 2-4 and 6 with scipy (LSODA or Radau,
rtol 1e-9, restarted at every PWM edge, the spool mass kept and the
incompressible chamber pressure found by brentq at every RHS call). Agreement
is NRMSE = RMS(sim - oracle) / RMS(oracle) over the run.

Measured (this commit, default dt = 25 us, 50 ms of valve time):
25 % sine at 150 Hz: theta 1.3e-3, x 4.0e-4; 25 % step: theta 1.4e-4, x 5.7e-5.
"""
import math

import control
import numpy as np
import pytest

from oracle import nrmse, oracle_simulate, segment_area
from valve2d import PAPER, Effect, Run, Sine, Step, simulate, simulate_batch

P = PAPER
STROKE = P.full_stroke
WINDOW_S = 0.05
SINE = Sine(0.25 * STROKE, 150.0)
STEP = Step(0.25 * STROKE)


@pytest.mark.parametrize("command", [SINE, STEP], ids=["sine-25pct-150Hz", "step-25pct"])
def test_simulator_matches_the_oracle(command):
    r = simulate(Run(command, duration=WINDOW_S))
    o = oracle_simulate(P, command, WINDOW_S, r.t)
    assert r.slip_count == 0
    # the simulator's controller and the oracle's re-derived limiter give the same theta_c[k]
    n = len(o.command_times) - 1
    mid = o.command_times[:n] + 0.5 * P.T
    np.testing.assert_allclose(np.interp(mid, r.t, r.command_angle), o.command_angle[:n], atol=1e-12)
    assert nrmse(r.theta, o.theta) < 0.01
    assert nrmse(r.x, o.x) < 0.01


def test_oracle_radau_and_lsoda_agree():
    t = np.arange(0.0, 0.01 + 1e-12, 25e-6)
    a = oracle_simulate(P, SINE, 0.01, t, method="Radau")
    b = oracle_simulate(P, SINE, 0.01, t, method="LSODA")
    assert nrmse(a.theta, b.theta) < 1e-6
    assert nrmse(a.x, b.x) < 1e-6


def _linear_valve(p, bulk=None):
    """x/theta of the linearised pilot stage (docs/physics.md 3), oil compliance V_0/B optional."""
    area = math.pi * p.R**2
    sq = math.sqrt(p.p_s / p.rho)
    K_x = 2 * p.C_d * 2 * math.sqrt(2 * p.r_d * p.h0 - p.h0**2) * sq * math.cos(p.beta)
    K_c = 2 * p.C_d * segment_area(p.h0, p.r_d) / (p.rho * sq)
    c = 0.0 if bulk is None else area * p.L_V / bulk
    m = p.m_s
    den = [c * m / area, K_c * m / area + c * p.b_x / area, area + K_c * p.b_x / area + c * p.k_a / area,
           K_x + K_c * p.k_a / area]
    return control.tf([K_x * p.R * math.tan(p.beta)], den)


@pytest.mark.parametrize("bulk", [None, 3e8], ids=["incompressible", "bulk-3e8Pa"])
def test_oracle_small_signal_is_the_linear_valve(bulk):
    amp = 1e-4
    t = np.linspace(0.0, 0.005, 2001)
    effects = {} if bulk is None else {"oil_compressibility": {"bulk_modulus": bulk}}
    o = oracle_simulate(P, Step(amp), 0.005, t, experiment="valve", effects=effects)
    _, linear = control.step_response(_linear_valve(P, bulk) * amp, t)
    assert nrmse(o.x, linear) < 1e-3


# effect cases: (effect, experiment, command, duration, dt, signals the effect moves)
EFFECT_CASES = {
    "rotary_friction": (Effect("rotary_friction", {"T_f": 0.005}), "digital", SINE, 0.02, None, ("theta", "x")),
    "load_torque": (Effect("load_torque", {"T_L": 0.02}), "digital", SINE, 0.02, None, ("theta", "x")),
    "detent_torque": (Effect("detent_torque", {"T_d": 0.01}), "digital", SINE, 0.02, None, ("theta", "x")),
    "coil_lag": (Effect("coil_lag", {"tau_e": 1e-4}), "digital", SINE, 0.02, None, ("theta", "x")),
    "coupling_compliance": (Effect("coupling_compliance", {"k_t": 5.0}), "digital", SINE, 0.02, None,
                            ("theta", "x")),
    "clearance_leakage": (Effect("clearance_leakage", {"G_l": 2e-14}), "digital", SINE, 0.02, None, ("x",)),
    "supply_pressure": (Effect("supply_pressure", {"p_s": 7e6}), "digital", SINE, 0.02, None, ("x",)),
    "spool_friction": (Effect("spool_friction", {"F_c": 20.0}), "digital", SINE, 0.02, None, ("x",)),
    # the oil-column resonance (5.4 kHz at 3e8 Pa) needs a fine step (see test_physics.py);
    # a small imposed step rings it
    "oil_compressibility": (Effect("oil_compressibility", {"bulk_modulus": 3e8}), "valve", Step(1e-3), 0.005,
                            2.5e-6, ("x",)),
    "valve_experiment": (None, "valve", SINE, 0.02, None, ()),
    "smooth_mode": ("smooth", "digital", SINE, 0.02, None, ()),
    "strong_rotary_friction_pwm": pytest.param(
        Effect("rotary_friction", {"T_f": 0.02}), "digital", Sine(0.25 * STROKE, 10.0), 0.03, None, ("theta", "x"),
        marks=pytest.mark.xfail(strict=True, reason=(
            "at dt = 25 us the PWM dither reverses the spool speed within each step and the "
            "regularised Coulomb torque is not resolved: theta NRMSE 1.2 % against an effect of "
            "3.2 %; converges (0.35 % at 12.5 us, 0.04 % at 2.5 us)"))),
}


@pytest.mark.parametrize("effect, experiment, command, duration, dt, moved", list(EFFECT_CASES.values()),
                         ids=list(EFFECT_CASES))
def test_effects_match_the_oracle(effect, experiment, command, duration, dt, moved):
    mode = "smooth" if effect == "smooth" else "pwm"
    effects = (effect,) if isinstance(effect, Effect) else ()
    r, base = simulate_batch([Run(command, duration=duration, effects=effects, experiment=experiment,
                                  mode=mode, dt=dt),
                              Run(command, duration=duration, experiment=experiment, mode=mode, dt=dt)])
    o = oracle_simulate(P, command, duration, r.t, experiment=experiment, effects=effects, mode=mode)
    for signal in ("theta", "x"):
        if experiment == "valve" and signal == "theta":
            continue
        error = nrmse(getattr(r, signal), getattr(o, signal))
        assert error < 0.01, signal
        if signal in moved:
            # the effect itself must be reproduced, not only drowned in a small error
            effect_size = nrmse(getattr(base, signal), getattr(o, signal))
            assert error < 0.2 * effect_size, signal


# Imposed steps far beyond the opening (e cos(beta) > h0: one hole shut, p_c at p_s)
# used to overshoot when the implicit damping was linearised at the old velocity;
# the plugin now solves the slide's implicit step exactly.
@pytest.mark.parametrize("fraction", [0.02, 0.05, 0.2, 0.5], ids=["2pct", "5pct", "20pct", "50pct"])
def test_valve_experiment_step_matches_the_oracle(fraction):
    command = Step(fraction * STROKE)
    r = simulate(Run(command, duration=0.005, experiment="valve"))
    o = oracle_simulate(P, command, 0.005, r.t, experiment="valve")
    assert nrmse(r.x, o.x) < 0.01


def test_valve_experiment_large_step_converges_in_dt():
    command = Step(0.2 * STROKE)
    r = simulate(Run(command, duration=0.005, experiment="valve", dt=2.5e-6))
    o = oracle_simulate(P, command, 0.005, r.t, experiment="valve")
    assert nrmse(r.x, o.x) < 0.002
