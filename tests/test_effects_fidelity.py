"""The fidelity options of docs/physics.md 6.2 against the independent oracle, and their
refusal of unphysical values.

Each new effect alone, on a sine and a step at the certified timestep, is compared with
tests/oracle.py (an implementation of docs/physics.md written without valve2d's laws,
scipy LSODA at rtol 1e-9): NRMSE = RMS(sim - oracle)/RMS(oracle) within 0.5 %, and the
error well below what the effect itself changes (so the effect is reproduced, not only
drowned in a small error).
"""
import functools
import math

import numpy as np
import pytest
from oracle import Valve, nrmse, oracle_simulate

from valve2d import PAPER, Effect, Run, Sine, Step, simulate, simulate_batch
from valve2d.sim.cli import main
from valve2d.sim.errors import Valve2dError
from valve2d.sim.model import DEFAULT_TIMESTEP_S, physics_setup
from valve2d.sim.rest import rest_state

P = PAPER
STROKE = P.full_stroke
DURATION_S = 0.02
COMMANDS = {"sine-25pct-150Hz": Sine(0.25 * STROKE, 150.0), "step-25pct": Step(0.25 * STROKE)}
TOLERANCE = 0.005           # NRMSE against the oracle at the certified timestep
EFFECT_TOLERANCE = 0.10     # the effect's own change, reproduced to this fraction of its size

# each new effect at a typical value
CASES = {
    "flow_force": Effect("flow_force", {}),
    "laminar_transition": Effect("laminar_transition", {"Re_c": 150.0}),
    "clearance_geometry": Effect("clearance_geometry", {"l_land": 5e-3}),
    "voltage_drive-constant-voltage": Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0.0}),
    "voltage_drive-current-feedback": Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 50.0}),
    "breakaway_friction": Effect("breakaway_friction", {"T_s": 7.5e-3, "T_f": 5e-3}),
    "sensor_lowpass": Effect("sensor_lowpass", {"f_x": 2000.0, "f_theta": 3000.0}),
    "cavitation": Effect("cavitation", {}),
}


@functools.cache
def oracle_run(command_id, effect_key, t_key, mode="pwm"):
    effects = dict(effect_key)
    t = np.frombuffer(t_key)
    return oracle_simulate(P, COMMANDS[command_id], DURATION_S, t, effects=effects, mode=mode)


def compare(r, base, command_id, effect, mode="pwm"):
    """NRMSE against the oracle, and the effect's change against the oracle's change."""
    t_key = r.t.tobytes()
    o = oracle_run(command_id, ((effect.name, tuple(effect.params.items())),), t_key, mode)
    o_base = oracle_run(command_id, (), t_key, mode)
    for signal in ("theta", "x"):
        sim, ref = getattr(r, signal), getattr(o, signal)
        assert nrmse(sim, ref) < TOLERANCE, f"{signal}: NRMSE {nrmse(sim, ref):.4f}"
        change = ref - getattr(o_base, signal)
        if np.sqrt(np.mean(change**2)) > 1e-3 * np.sqrt(np.mean(ref**2)):   # the effect moves it
            sim_change = sim - np.interp(r.t, base.t, getattr(base, signal))
            assert nrmse(sim_change, change) < EFFECT_TOLERANCE, \
                f"{signal}: the effect's change off by {nrmse(sim_change, change):.3f} of its size"


@pytest.mark.parametrize("case, command_id", [(c, k) for c in CASES for k in COMMANDS],
                         ids=[f"{c}-{k}" for c in CASES for k in COMMANDS])
def test_each_new_effect_alone_matches_the_oracle(case, command_id):
    """At the certified step (breakaway friction's stop after the step included: the spool's
    frictions are averaged over each substep's velocity ramp, docs/physics.md 8)."""
    effect = CASES[case]
    r, base = simulate_batch([Run(COMMANDS[command_id], DURATION_S, effects=(effect,)),
                              Run(COMMANDS[command_id], DURATION_S)])
    assert r.dt == DEFAULT_TIMESTEP_S and r.slip_count == 0
    compare(r, base, command_id, effect)


@pytest.mark.parametrize("b_l", [0.1 * math.pi / 180, 0.5 * math.pi / 180], ids=["0.1deg", "0.5deg"])
def test_backlash_step_matches_the_oracle(b_l):
    """A step crosses the play once each way and settles (in the 0.1 deg play the spool rebounds
    several times): regular dynamics, compared trace by trace at the certified step, whose rotation
    substeps resolve the coupling's torsion (omega h_s <= 0.2; the kink of each crossing averaged
    over the substep's hat window)."""
    effect = Effect("coupling_backlash", {"b_l": b_l})
    r, base = simulate_batch([Run(COMMANDS["step-25pct"], DURATION_S, effects=(effect,)),
                              Run(COMMANDS["step-25pct"], DURATION_S)])
    assert r.dt == DEFAULT_TIMESTEP_S
    compare(r, base, "step-25pct", effect)


def test_backlash_sine_with_the_field_held_matches_the_oracle():
    """In smooth mode the play is crossed twice a period without rattling (measured: 1 us and
    0.5 us runs agree to 2e-4): trace by trace at the certified step."""
    effect = Effect("coupling_backlash", {"b_l": 0.5 * math.pi / 180})
    command = COMMANDS["sine-25pct-150Hz"]
    r, base = simulate_batch([Run(command, DURATION_S, effects=(effect,), mode="smooth"),
                              Run(command, DURATION_S, mode="smooth")])
    compare(r, base, "sine-25pct-150Hz", effect, mode="smooth")


def first_harmonic(t, y, f, start):
    n = math.floor((t[-1] - start) * f)
    m = t >= t[-1] - n / f
    w = 2 * math.pi * f
    basis = np.column_stack([np.sin(w * t[m]), np.cos(w * t[m]), np.ones(m.sum())])
    a, b, _ = np.linalg.lstsq(basis, y[m], rcond=None)[0]
    return complex(a, b)


def test_backlash_pwm_sine_first_harmonic_matches_the_oracle():
    """Under PWM the field's 2 kHz dither makes the nearly free spool (B_s = 0) rattle in the
    play. With 0.1 deg of play the motion stays regular and the response is compared through
    its first harmonics. With more play it is chaotic (nearby trajectories separate about
    e-fold per ms): measured against the oracle at 0.3 deg, the first harmonic's amplitude
    scatters by +-0.5-0.8 % and its phase by up to 0.6 deg at every step down to 1 us, and at
    0.5 deg traces differ by 3.8 % NRMSE even at 1 us; no tolerance is claimed there."""
    f, duration = 150.0, 0.04
    effect = Effect("coupling_backlash", {"b_l": 0.1 * math.pi / 180})
    command = Sine(0.25 * STROKE, f)
    r, base = simulate_batch([Run(command, duration, effects=(effect,)), Run(command, duration)])
    o = oracle_simulate(P, command, duration, r.t, effects=(effect,))
    for signal in ("theta", "x"):
        h_sim, h_or = (first_harmonic(r.t, getattr(x, signal), f, 0.01) for x in (r, o))
        h_base = first_harmonic(base.t, getattr(base, signal), f, 0.01)
        assert abs(h_sim) / abs(h_or) == pytest.approx(1.0, abs=0.005)
        assert abs(math.degrees(np.angle(h_sim / h_or))) < 1.0
        # the effect on the amplitude (+0.7 %) is reproduced
        effect_size = abs(h_or) / abs(h_base) - 1
        assert abs(abs(h_sim) / abs(h_base) - 1 - effect_size) < 0.25 * abs(effect_size)


def test_cavitation_on_an_abrupt_imposed_reversal_matches_the_oracle():
    """The ~20 us suction through hole B needs a fine step to be resolved (at 25 us the chamber
    pressure at the step ends never falls below 0.85 MPa): at 1 us the clamped
    pressure, the cavity and the spool's motion agree with the oracle."""
    command = lambda t: np.where(np.asarray(t, dtype=float) < 0.3e-3, STROKE, -STROKE)  # noqa: E731
    cav = (Effect("cavitation", {}),)
    r, base = simulate_batch([Run(command, 0.002, experiment="valve", effects=cav, dt=1e-6),
                              Run(command, 0.002, experiment="valve", dt=1e-6)])
    o = oracle_simulate(P, command, 0.002, r.t, experiment="valve", effects=cav, breakpoints=[0.3e-3])
    o_base = oracle_simulate(P, command, 0.002, r.t, experiment="valve", breakpoints=[0.3e-3])
    assert nrmse(r.x, o.x) < 0.001
    assert r.chamber_pressure.min() == o.chamber_pressure.min() == -1e5
    assert r.extras["cavity_volume"].max() == pytest.approx(o.cavity_volume.max(), rel=0.1)
    assert nrmse(r.x - base.x, o.x - o_base.x) < 0.2      # the effect on x (0.17 % of it)


@pytest.mark.parametrize("theta_c0", [0.0, 2 * P.dtheta, -0.37 * STROKE])
def test_rest_state_equals_the_oracles(theta_c0):
    """Section 7 solved by both implementations, with every effect that shapes it."""
    effects = {"load_torque": {"T_L": -0.015}, "detent_torque": {"T_d": 0.005},
               "clearance_geometry": {"l_land": 5e-3}, "clearance_leakage": {"G_l": 1e-14},
               "flow_force": {"phi_j": 1.2043, "k_f": 2.0}, "coupling_backlash": {"b_l": 3e-3},
               "laminar_transition": {"Re_c": 150.0},
               "voltage_drive": {"R_ph": 1.5, "L_ph": 3e-3, "K_b": 0.09, "K_e": 10.0}}
    mine = rest_state(physics_setup(P, tuple(Effect(n, v) for n, v in effects.items())), "digital", theta_c0)
    theirs = Valve.build(P, effects).rest_digital(theta_c0)
    assert mine.rotor_angle == pytest.approx(theirs["theta_r"], abs=1e-12)
    assert mine.spool_angle == pytest.approx(theirs["theta"], abs=1e-12)
    assert mine.x == pytest.approx(theirs["x"], abs=1e-14)
    assert mine.currents == pytest.approx((theirs["i_a"], theirs["i_b"]), abs=1e-12)


def test_load_torque_converges_to_the_oracle_like_the_unloaded_valve():
    """Issue 9: from zeros, a 10 mN m load left 1.0-1.2 % on theta at every step; from the rest
    state the loaded valve converges as the unloaded one (10 % sine at 150 Hz; measured
    0.61 / 0.17 / 0.034 % at 25 / 12.5 / 5 us for both)."""
    command, duration = Sine(0.1 * STROKE, 150.0), 0.03
    load = (Effect("load_torque", {"T_L": 0.01}),)
    errors = {}
    for effects in ((), load):
        rs = simulate_batch([Run(command, duration, effects=effects, dt=dt) for dt in (25e-6, 5e-6)])
        o = oracle_simulate(P, command, duration, rs[1].t, effects=effects)
        errors[bool(effects)] = [nrmse(np.interp(o.t, r.t, r.theta), o.theta) for r in rs]
    assert errors[True][1] < 0.001 and errors[True][1] < 0.1 * errors[True][0]
    assert errors[True] == pytest.approx(errors[False], rel=0.1)


# ---------------------------------------------------------------------------
# unphysical values: one clear line, never a traceback
# ---------------------------------------------------------------------------
REFUSED = [
    ("flow_force", {"phi_j": 2.0}, "phi_j = 2.0 rad is outside its physical range"),
    ("flow_force", {"k_f": -0.1}, "k_f = -0.1  is outside"),
    ("laminar_transition", {"Re_c": 0.05}, "Re_c = 0.05  is outside"),
    ("clearance_geometry", {}, "needs l_land"),
    ("clearance_geometry", {"l_land": 0.0}, "l_land = 0.0 m is outside"),
    ("voltage_drive", {"R_ph": 0.001, "L_ph": 3e-3, "K_e": 0}, "R_ph = 0.001 ohm is outside"),
    ("voltage_drive", {"R_ph": 1.5, "L_ph": 0.0, "K_e": 0}, "L_ph = 0.0 H is outside"),
    ("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3}, "needs K_e"),
    ("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0, "K_b": 20.0}, "K_b = 20.0 V s/rad is outside"),
    ("breakaway_friction", {"T_s": 2e-3, "T_f": 5e-3}, r"T_f = 0.005 N m must not exceed the breakaway torque"),
    ("breakaway_friction", {"T_s": 2e-3, "T_f": 1e-3, "w_s": 0.0}, "w_s = 0.0 rad/s is outside"),
    ("coupling_backlash", {"b_l": 0.2}, "b_l = 0.2 rad is outside"),
    ("sensor_lowpass", {"f_x": 0.5}, r"f_x = 0.5 Hz must be 0 \(unfiltered\) or within"),
    ("sensor_lowpass", {"f_theta": 2e6}, "f_theta = 2000000.0 Hz is outside"),
    ("cavitation", {"p_v": -2e6}, "p_v = -2000000.0 Pa is outside"),
]


@pytest.mark.parametrize("name, params, message", REFUSED, ids=[f"{n}-{'-'.join(p) or 'missing'}"
                                                                 for n, p, _ in REFUSED])
def test_unphysical_effect_values_are_refused(name, params, message):
    with pytest.raises(Valve2dError, match=message) as err:
        Effect(name, params)
    assert "\n" not in str(err.value) and str(err.value).startswith(f"effect {name}")


@pytest.mark.parametrize("effects, params, message", [
    ((Effect("coil_lag", {"tau_e": 1e-4}), Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0})), P,
     "coil_lag and voltage_drive cannot be on together"),
    ((Effect("cavitation", {"p_v": 1.1e7}),), P, r"p_v = 1.1e\+07 Pa must be below half the supply pressure"),
    ((Effect("cavitation", {"p_v": 2e6}), Effect("supply_pressure", {"p_s": 3e6})), P,
     r"p_s/2 = 1.5e\+06 Pa"),
    ((Effect("clearance_geometry", {"l_land": 5e-3}),), P.replace(delta=0.0), "needs a radial clearance delta > 0"),
    ((Effect("clearance_geometry", {"l_land": 0.1}),), P.replace(delta=1e-8, mu=10.0),
     "gives a shear outside the parameter ranges"),
], ids=["coil_lag+voltage_drive", "p_v-above-p_s/2", "p_v-with-supply_pressure", "delta-0", "film-too-viscous"])
def test_inconsistent_effects_are_refused(effects, params, message):
    with pytest.raises(Valve2dError, match=message) as err:
        simulate(Run(Step(0.1 * STROKE), 0.002, params=params, effects=effects))
    assert "\n" not in str(err.value)


def test_the_command_line_refuses_with_one_line(capsys, tmp_path):
    code = main(["simulate", "--step", "0.1", "--duration", "0.002", "--out", str(tmp_path / "r.csv"),
                 "--effect", "breakaway_friction:T_s=0.002,T_f=0.003"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("valve2d: error: effect breakaway_friction: T_f = 0.003 N m must not exceed")
    assert not (tmp_path / "r.csv").exists()


def test_effect_defaults_are_those_of_the_doc():
    assert Effect("flow_force").params == {"phi_j": 1.2043, "k_f": 1.0}
    assert math.degrees(Effect("flow_force").params["phi_j"]) == pytest.approx(69.0, abs=0.01)
    assert Effect("laminar_transition").params == {"Re_c": 12.0}
    assert Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0}).params["K_b"] == pytest.approx(
        P.T_m / 2.0)                                   # T_m / i_0 with i_0 = 2 A
    assert Effect("breakaway_friction", {"T_s": 1e-3, "T_f": 1e-3}).params["w_s"] == 0.1
    assert Effect("sensor_lowpass").params == {"f_x": 0.0, "f_theta": 0.0}
    assert Effect("cavitation").params == {"p_v": -1e5}
