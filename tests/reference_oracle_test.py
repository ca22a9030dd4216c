"""The rig benchmark's C reference (benchmarks/blind/reference/reference.c) against the
oracle (tests/oracle.py): two independent implementations of docs/physics.md.

Each effect of section 6 alone, on a 25 % sine at 150 Hz and a 25 % step (digital
valve, from its rest state), the valve experiment (an abrupt imposed square wave that
cavitates, sensor low-pass, laminar holes, soft oil), starts at rest off the null under
every effect together, and the smooth controller: NRMSE <= 0.05 % on theta and x
(measured: 1e-8 .. 1e-10 for all but backlash, 6e-8). The C reference is what writes
the rig benchmark's recordings (benchmarks/blind/generate_rig.py); the oracle is too
slow for that (about 40 s of CPU per simulated second against 2.6 s).
"""
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from oracle import nrmse, oracle_simulate
from test_oracle import EVERY_EFFECT

from valve2d import PAPER as P
from valve2d import Sine, Step

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks" / "blind" / "reference"))
from reference import play_operator, reference_simulate  # noqa: E402
from signals import constant, sine, step  # noqa: E402

STROKE = P.full_stroke
TOLERANCE = 5e-4          # 0.05 % NRMSE
DURATION = 0.008
T_OUT = np.arange(0.0, DURATION + 1e-12, 25e-6)
COMMANDS = {"sine": Sine(0.25 * STROKE, 150.0), "step": Step(0.25 * STROKE, 0.00123)}

# test_oracle's values, with a stronger leak, flow force and laminar law so that each shows
EFFECTS = {**EVERY_EFFECT, "clearance_leakage": {"G_l": 2e-13}, "flow_force": {"k_f": 3.0},
           "laminar_transition": {"Re_c": 1000.0}}
ALL_TOGETHER = {k: v for k, v in EFFECTS.items() if k != "coil_lag"}


def _agree(c, o, nominal=None):
    for signal in ("theta", "x"):
        error = nrmse(getattr(c, signal), getattr(o, signal))
        assert error < TOLERANCE, signal
        if nominal is not None:   # the effect itself is reproduced, not lost in the error
            size = nrmse(getattr(nominal, signal), getattr(o, signal))
            if size > 1e-6:
                assert error < 0.01 * size, signal


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("effect", list(EFFECTS))
def test_each_effect_alone_matches_the_oracle(effect, command):
    cmd = COMMANDS[command]
    effects = {effect: EFFECTS[effect]}
    c = reference_simulate(P, cmd, DURATION, T_OUT, effects=effects)
    o = oracle_simulate(P, cmd, DURATION, T_OUT, effects=effects)
    _agree(c, o, reference_simulate(P, cmd, DURATION, T_OUT))
    assert c.stats["max_slip_fraction"] < 1.0


def _square(high, until):
    return lambda tt: np.where(np.asarray(tt, float) < until, high, 0.0)


VALVE_CASES = {
    "square-cavitates": (step(0.5 * STROKE, 0.0) + step(-0.5 * STROKE, 1e-3), _square(0.5 * STROKE, 1e-3),
                         {"cavitation": {}}, [1e-3]),
    "square-cavitates-compressible": (step(0.5 * STROKE, 0.0) + step(-0.5 * STROKE, 1e-3),
                                      _square(0.5 * STROKE, 1e-3),
                                      {"cavitation": {"p_v": 6e6}, "oil_compressibility": {}}, [1e-3]),
    "lowpass": (sine(0.1 * STROKE, 300.0), Sine(0.1 * STROKE, 300.0),
                {"sensor_lowpass": {"f_theta": 300.0, "f_x": 500.0}}, []),
    "laminar-leak": (sine(0.25 * STROKE, 200.0), Sine(0.25 * STROKE, 200.0),
                     {"laminar_transition": {"Re_c": 1000.0}, "clearance_leakage": {"G_l": 1e-13}}, []),
    "soft-oil-step": (step(1e-3, 0.0), Step(1e-3), {"oil_compressibility": {"bulk_modulus": 3e8}}, []),
}


@pytest.mark.parametrize("case", list(VALVE_CASES))
def test_valve_experiment_matches_the_oracle(case):
    signal, command, effects, breaks = VALVE_CASES[case]
    t = np.linspace(0.0, 0.005, 1001)
    c = reference_simulate(P, signal, 0.005, t, experiment="valve", effects=effects)
    o = oracle_simulate(P, command, 0.005, t, experiment="valve", effects=effects, breakpoints=breaks)
    _agree(c, o)
    assert nrmse(c.chamber_pressure, o.chamber_pressure) < TOLERANCE


@pytest.mark.parametrize("mode", ["pwm", "smooth"])
def test_every_effect_together_from_rest_off_the_null(mode):
    rest = 2.3 * P.dtheta

    def command(tt):
        return rest + 0.2 * STROKE * np.sin(2 * np.pi * 80.0 * np.asarray(tt, float))

    c = reference_simulate(P, command, DURATION, T_OUT, effects=ALL_TOGETHER, rest_command=rest, mode=mode)
    o = oracle_simulate(P, command, DURATION, T_OUT, effects=ALL_TOGETHER, rest_command=rest, mode=mode)
    _agree(c, o)


def test_a_zero_command_stays_still_and_the_preroll_changes_nothing():
    rest = 3 * P.dtheta
    c = reference_simulate(P, lambda tt: rest + 0 * np.asarray(tt, float), 0.01, np.linspace(-0.005, 0.01, 31),
                           effects=ALL_TOGETHER, rest_command=rest, preroll=0.005)
    for sig, full in (("theta", STROKE), ("x", P.screw_lead * STROKE), ("rotor_angle", STROKE)):
        assert np.ptp(getattr(c, sig)) < 1e-9 * full


# ---- the benchmark's additions beyond docs/physics.md (all zero in the checks above) ----
def test_out_of_vocabulary_terms_and_model_form_leave_their_marks():
    cmd, t = COMMANDS["sine"], T_OUT
    base = reference_simulate(P, cmd, DURATION, t)
    # a body vibration at 730 Hz puts a line at 730 Hz into x
    vib = reference_simulate(P, cmd, DURATION, t, oov={"body_vibration": {"F": 5.0, "f": 730.0}}, preroll=0.004)
    d = vib.x - base.x
    w = 2 * np.pi * 730.0
    fit = np.linalg.lstsq(np.column_stack([np.sin(w * t), np.cos(w * t)]), d, rcond=None)[0]
    assert math.hypot(*fit) > 0.9 * np.sqrt(2) * np.std(d)
    # the supply line's droop slows the valve like a lower supply would
    droop = reference_simulate(P, cmd, DURATION, t, oov={"supply_droop": {"R_sup": 2e11}})
    low = reference_simulate(P, cmd, DURATION, t, effects={"supply_pressure": {"p_s": 0.9 * P.p_s}})
    assert nrmse(droop.x, base.x) > 1e-3 and nrmse(low.x, base.x) > 1e-3
    # latency of the field schedule is a delay of the response
    late = reference_simulate(P, cmd, DURATION, t, model_form={"pwm_delay": 20e-6})
    assert 0 < nrmse(late.theta, base.theta) < 0.05
    # the play operator: no output change inside the band, then it follows
    y = np.concatenate([np.linspace(0, 1, 11), np.linspace(1, 0.7, 4)])
    np.testing.assert_allclose(play_operator(y, 0.4)[-4:], 0.8)
    # a constant signal part and a step agree with the values they name
    assert (constant(2.0) + step(1.0, 0.5))(np.array([0.1, 0.6])).tolist() == [2.0, 3.0]
