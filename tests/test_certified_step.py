"""The certified step against the independent oracle (issue 10 item 1).

The step valve2d takes when none is given (sim/model.py default_timestep: DEFAULT_TIMESTEP_S,
at least 50 us) must hold NRMSE = RMS(sim - oracle)/RMS(oracle) <= 0.5 % on the measured
theta and x over the whole run, and the first harmonic's phase within 1 deg, against
tests/oracle.py (docs/physics.md integrated by scipy at rtol 1e-9 from the rest state, with
none of valve2d's laws) for the nominal valve and with each effect of docs/physics.md 6 at a
typical value, the strong frictions included. Short runs (20 ms); the full table per dt is
benchmarks/accuracy_benchmark.py (benchmarks/README.md).
"""
import math

import numpy as np
import pytest
from oracle import nrmse, oracle_simulate
from test_rest_state import TYPICAL  # every effect of docs/physics.md 6 at a typical value

from valve2d import PAPER, Effect, Run, Sine, Step, simulate_batch
from valve2d.sim.effects import VOCABULARY
from valve2d.sim.model import DEFAULT_TIMESTEP_S, default_timestep, physics_setup

P = PAPER
STROKE = P.full_stroke
TOLERANCE = 0.005
PHASE_TOLERANCE_DEG = 1.0
DURATION_S = 0.02

SINE = Sine(0.25 * STROKE, 300.0)
STEP = Step(0.25 * STROKE)


def first_harmonic(t, y, f, start=0.01):
    n = math.floor((t[-1] - start) * f + 1e-9)
    m = t >= t[-1] - n / f - 1e-12
    w = 2 * math.pi * f
    basis = np.column_stack([np.sin(w * t[m]), np.cos(w * t[m]), np.ones(m.sum())])
    a, b, _ = np.linalg.lstsq(basis, y[m], rcond=None)[0]
    return complex(a, b)


def check_against_the_oracle(r, command, effects, frequency=None, experiment="digital"):
    o = oracle_simulate(P, command, r.run.duration, r.t, effects=effects, experiment=experiment)
    for signal in ("theta", "x") if experiment == "digital" else ("x",):
        sim, ref = getattr(r, signal), getattr(o, signal)
        assert nrmse(sim, ref) <= TOLERANCE, f"{signal}: NRMSE {100 * nrmse(sim, ref):.3f} %"
        if frequency:
            phase = math.degrees(np.angle(first_harmonic(r.t, sim, frequency) / first_harmonic(r.t, ref, frequency)))
            assert abs(phase) <= PHASE_TOLERANCE_DEG, f"{signal}: phase {phase:+.3f} deg"


def test_the_certified_step_is_at_least_50_us_and_the_default():
    assert DEFAULT_TIMESTEP_S >= 50e-6
    assert default_timestep(physics_setup(P)) == DEFAULT_TIMESTEP_S
    assert set(TYPICAL) == set(VOCABULARY)


@pytest.mark.parametrize("command, frequency", [
    (Sine(0.1 * STROKE, 300.0), 300.0), (SINE, 300.0), (Sine(STROKE, 300.0), 300.0),
    (Sine(0.1 * STROKE, 150.0), 150.0), (Step(0.1 * STROKE), None), (STEP, None), (Step(STROKE), None)],
    ids=["sine-10pct-300Hz", "sine-25pct-300Hz", "sine-100pct-300Hz", "sine-10pct-150Hz", "step-10pct",
         "step-25pct", "step-100pct"])
def test_nominal_valve_at_the_certified_step(command, frequency):
    r = simulate_batch([Run(command, DURATION_S)])[0]
    assert r.dt == DEFAULT_TIMESTEP_S
    check_against_the_oracle(r, command, (), frequency)


# each effect on its 25 % sine at 300 Hz; backlash on a step (under a PWM sine the spool rattles
# in the play and the oracle's own trace moves by 2.9 % for 0.1 % of b_l: benchmarks/README.md)
EFFECT_RUNS = [(name, STEP if name == "coupling_backlash" else SINE) for name in TYPICAL
               if name != "oil_compressibility"]


@pytest.mark.parametrize("name, command", EFFECT_RUNS, ids=[n for n, _ in EFFECT_RUNS])
def test_each_effect_at_the_certified_step(name, command):
    effect = Effect(name, TYPICAL[name])
    r = simulate_batch([Run(command, DURATION_S, effects=(effect,))])[0]
    assert r.dt == DEFAULT_TIMESTEP_S
    check_against_the_oracle(r, command, (effect,), 300.0 if command is SINE else None)


@pytest.mark.parametrize("effect, command, frequency", [
    (Effect("rotary_friction", {"T_f": 0.016}), Sine(0.1 * STROKE, 150.0), 150.0),
    (Effect("breakaway_friction", {"T_s": 0.02, "T_f": 0.01, "w_s": 0.05}), Sine(0.1 * STROKE, 150.0), 150.0)],
    ids=["rotary-16mNm", "breakaway-20mNm"])
def test_strong_frictions_at_the_certified_step(effect, command, frequency):
    """Stick-slip under the PWM dither (the spool's speed reverses within a step): the frictions
    averaged over each substep's velocity ramp (docs/physics.md 8). The 20 mN m rotary friction
    at 10 Hz is tests/test_oracle.py's strong_rotary_friction_pwm."""
    r = simulate_batch([Run(command, DURATION_S, effects=(effect,))])[0]
    assert r.dt == DEFAULT_TIMESTEP_S
    check_against_the_oracle(r, command, (effect,), frequency)


def test_oil_compressibility_says_it_needs_a_finer_step_and_holds_there():
    """The oil column (5.4 kHz at 3e8 Pa, 2.5 times faster at the smallest chamber) is the one
    effect whose automatic step is finer than the certified one (omega_h dt <= 0.2): a small
    imposed step rings it on the valve rig."""
    effect = Effect("oil_compressibility", {"bulk_modulus": 3e8})
    dt = default_timestep(physics_setup(P, (effect,), "valve"))
    assert dt < DEFAULT_TIMESTEP_S and (P.T / dt) == pytest.approx(round(P.T / dt))
    command = Step(1e-3)
    r = simulate_batch([Run(command, 0.005, effects=(effect,), experiment="valve")])[0]
    assert r.dt == dt
    check_against_the_oracle(r, command, (effect,), experiment="valve")
