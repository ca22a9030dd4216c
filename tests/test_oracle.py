"""The independent ODE oracle (tests/oracle.py): the MuJoCo simulator against it, and the
oracle itself against closed forms and limits of docs/physics.md.

The oracle integrates docs/physics.md sections 2-4, 6 and 7 with scipy (LSODA or Radau,
rtol 1e-9, restarted at every PWM edge and at events: backlash edges, the vapour cavity
opening and closing; the spool mass kept and the incompressible chamber pressure found
by brentq at every RHS call), starting at the rest state of section 7. Agreement is
NRMSE = RMS(sim - oracle) / RMS(oracle) over the run.

Measured (default dt = 25 us, 50 ms of valve time):
25 % sine at 150 Hz: theta 1.3e-3, x 4.0e-4; 25 % step: theta 1.4e-4, x 5.7e-5.

The second half checks the oracle alone, without the simulator: the flow force at a held
opening, the laminar law and its turbulent limit, the annulus leak and Couette shear,
voltage_drive -> coil_lag as K_b -> 0 and its back-EMF damping, the low-pass Bode point,
breakaway friction's peak, backlash edges, the cavity's volume accounting, and the rest
state (a zero command stays still under every effect; paper Eq. 10 with a load torque).
"""
import math

import control
import numpy as np
import pytest

from scipy.optimize import brentq

from oracle import (Valve, breakaway_torque, field_pieces, nrmse, oracle_simulate, rate_limited_command,
                    segment_area, segment_chord)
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


def _simulator_starts_at_rest() -> bool:
    """Whether the simulator implements docs/physics.md 7 (a load torque twists the valve at t = 0)."""
    r = simulate(Run(Step(0.0), duration=0.001, effects=(Effect("load_torque", {"T_L": 0.02}),)))
    return abs(r.theta[0]) > 1e-6


# effect cases: (effect, experiment, command, duration, dt, signals the effect moves)
EFFECT_CASES = {
    "rotary_friction": (Effect("rotary_friction", {"T_f": 0.005}), "digital", SINE, 0.02, None, ("theta", "x")),
    # the oracle starts at the rest state of docs/physics.md 7 (rotor and coupling twisted by
    # the load); a simulator that starts from zeros differs by a transient that no timestep removes
    "load_torque": pytest.param(
        Effect("load_torque", {"T_L": 0.02}), "digital", SINE, 0.02, None, ("theta", "x"),
        marks=pytest.mark.xfail(condition=not _simulator_starts_at_rest(), strict=True, reason=(
            "the simulator starts from zeros, the oracle from the rest state of docs/physics.md 7"))),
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


# ===========================================================================
# The oracle itself against closed forms and limits of docs/physics.md
# (sections 6.2 and 7), independent of the simulator. Every expected value is
# computed here from the doc's formulas.
# ===========================================================================
COS_B, SIN_B = math.cos(P.beta), math.sin(P.beta)
LEAD = P.R * math.tan(P.beta)
AREA_L = math.pi * P.R**2
EQUILIBRIUM_TOL = 1e-8   # "still": drift over the run, relative to the signal's full scale


def _phasor(t, y, f):
    """Least-squares a sin + b cos + c at f -> complex amplitude (a - 1j b ~ gain e^{j phase})."""
    w = 2 * math.pi * f
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(a, b)


def _held_opening(e, p=P, k_f=1.0, phi_j=1.2043):
    """Spool still, no leak, turbulent holes: Q_A = Q_B gives p_c = A_A^2 p_s / (A_A^2 + A_B^2);
    the jets then push with F_A - F_B (docs/physics.md 6.2). Returns (p_c, F_x, T_theta)."""
    a_a = segment_area(p.h0 + e * math.cos(p.beta), p.r_d)
    a_b = segment_area(p.h0 - e * math.cos(p.beta), p.r_d)
    p_c = a_a**2 * p.p_s / (a_a**2 + a_b**2)
    jets = k_f * 2 * p.C_d * math.cos(phi_j) * (a_a * (p.p_s - p_c) - a_b * p_c)
    return p_c, math.cos(p.beta) * jets, -p.R * math.sin(p.beta) * jets


def test_flow_force_static_force_at_a_held_opening():
    """A stiff centring spring (k_a = 5e6 N/m) holds the resting spool off the groove at a
    rest command of two steps, so the still spool sits at a finite opening e. There the oracle's
    pressure, slide balance and coupling twist must be the held-opening closed forms of e."""
    p = P.replace(k_a=5e6)
    theta_c0 = 2 * P.dtheta
    effects = {"flow_force": {}, "coupling_compliance": {"k_t": 1.0}}
    t = np.linspace(0.0, 0.005, 51)
    o = oracle_simulate(p, lambda tt: theta_c0 * np.ones_like(np.asarray(tt, float)), 0.005, t,
                        effects=effects, rest_command=theta_c0, method="Radau")
    e = LEAD * o.theta[0] - o.x[0]
    assert e * COS_B > 0.2 * P.h0          # a real opening, not the null
    p_c, f_x, t_flow = _held_opening(e, p)
    assert o.chamber_pressure[0] == pytest.approx(p_c, rel=1e-9)
    slide = AREA_L * p_c - 0.5 * AREA_L * p.p_s - p.k_a * o.x[0] + f_x
    assert abs(slide) < 1e-9 * AREA_L * p.p_s
    assert 1.0 * (o.rotor_angle[0] - o.theta[0]) == pytest.approx(-t_flow, rel=1e-7)
    assert t_flow > 0.0   # equal flows: the smaller hole B has the faster jet and wins
    # the rotor carries the same torque through its field
    assert p.T_m * math.sin(P.Z * (theta_c0 - o.rotor_angle[0])) == pytest.approx(-t_flow, rel=1e-7)
    # and it stays there
    for sig, full in (("theta", STROKE), ("x", LEAD * STROKE), ("rotor_angle", STROKE)):
        assert np.ptp(getattr(o, sig)) < EQUILIBRIUM_TOL * full, sig
    # without the flow force the coupling carries nothing
    o0 = oracle_simulate(p, lambda tt: theta_c0 * np.ones_like(np.asarray(tt, float)), 0.005, t[:2],
                         effects={"coupling_compliance": {"k_t": 1.0}}, rest_command=theta_c0, method="Radau")
    assert abs(o0.rotor_angle[0] - o0.theta[0]) < 1e-12


def test_flow_force_null_stiffness_at_half_supply():
    """At p_c = p_s/2 the torque opposes e with the doc's stiffness
    -R sin(beta) cos(beta) k_f 2 C_d c(h0) p_s cos(phi_j) (docs/physics.md 6.2); the jets cancel at
    the null."""
    valve = Valve.build(P, {"flow_force": {"phi_j": 1.2, "k_f": 1.5}})
    stiffness = -P.R * SIN_B * COS_B * 1.5 * 2 * P.C_d * segment_chord(P.h0, P.r_d) * P.p_s * math.cos(1.2)
    assert valve.flow_force(0.0, 0.5 * P.p_s) == (0.0, 0.0)
    for e in (1e-8, -1e-8, 1e-7):
        f_x, t_flow = valve.flow_force(e, 0.5 * P.p_s)
        assert t_flow / e == pytest.approx(stiffness, rel=1e-4)
        assert f_x == pytest.approx(-t_flow * COS_B / (P.R * SIN_B), rel=1e-12)


def _laminar_conductance(h, p=P, Re_c=12.0):
    """The linear law Q/dp = 2 C_d^2 D_H A / (Re_c mu), D_H = 4 A / P (docs/physics.md 6.2)."""
    area = segment_area(h, p.r_d)
    perimeter = 2 * p.r_d * math.acos(1 - h / p.r_d) + segment_chord(h, p.r_d)
    return 2 * p.C_d**2 * (4 * area / perimeter) * area / (Re_c * p.mu)


def test_laminar_transition_limits_of_the_orifice_law():
    laminar = Valve.build(P, {"laminar_transition": {"Re_c": 12.0}})
    turbulent = Valve.build(P, {"laminar_transition": {"Re_c": 0.1}})
    nominal = Valve.build(P)
    for h in (1e-6, 1e-5, P.h0, 1e-3):
        # dp << p_cr: the linear law
        assert laminar.orifice_flow(h, 1e-3) == pytest.approx(_laminar_conductance(h) * 1e-3, rel=1e-6)
        # Re_c -> 0: the turbulent law of section 3
        for dp in (1e5, 1e7):
            assert turbulent.orifice_flow(h, dp) == pytest.approx(nominal.orifice_flow(h, dp), rel=1e-9)
        assert laminar.orifice_flow(h, -1e5) == -laminar.orifice_flow(h, 1e5)
    # the doc's number: p_cr ~ 8 kPa at the null for the default valve
    area = segment_area(P.h0, P.r_d)
    d_h = 4 * area / (2 * P.r_d * math.acos(1 - P.h0 / P.r_d) + segment_chord(P.h0, P.r_d))
    p_cr = 0.5 * P.rho * (12.0 * P.mu / P.rho / (P.C_d * d_h)) ** 2
    assert 7e3 < p_cr < 9e3
    assert d_h == pytest.approx(4 * P.h0 / 3, rel=0.02)


def _linear_valve_of(K_x, K_c, p=P):
    """x/theta of the pilot stage linearised at the null with flow gain K_x (per e) and
    pressure coefficient K_c, spool mass kept, incompressible (docs/physics.md 3)."""
    area, m = math.pi * p.R**2, p.m_s
    return control.tf([K_x * p.R * math.tan(p.beta)], [K_c * m / area, area + K_c * p.b_x / area,
                                                        K_x + K_c * p.k_a / area])


def test_laminar_transition_small_signal_is_the_linear_laminar_valve():
    """Re_c = 1e4 makes p_cr ~ 6 GPa >> p_s/2: the bridge is laminar at the null, and a small
    imposed step follows the linear valve with the laminar flow gain and pressure coefficient."""
    Re_c, amp = 1e4, 2e-5
    g0 = _laminar_conductance(P.h0, Re_c=Re_c)
    dh = 1e-9
    g_prime = (_laminar_conductance(P.h0 + dh, Re_c=Re_c) - _laminar_conductance(P.h0 - dh, Re_c=Re_c)) / (2 * dh)
    K_x, K_c = g_prime * COS_B * P.p_s, 2 * g0
    t = np.linspace(0.0, 0.004, 801)
    o = oracle_simulate(P, Step(amp), 0.004, t, experiment="valve", effects={"laminar_transition": {"Re_c": Re_c}})
    _, linear = control.step_response(_linear_valve_of(K_x, K_c) * amp, t)
    assert nrmse(o.x, linear) < 2e-3
    # and it is not the turbulent valve (the laminar one is several times slower)
    o_turb = oracle_simulate(P, Step(amp), 0.004, t, experiment="valve")
    assert nrmse(o_turb.x, linear) > 0.1


def test_laminar_transition_is_turbulent_as_Re_c_goes_to_zero():
    t = np.arange(0.0, 0.01 + 1e-12, 25e-6)
    a = oracle_simulate(P, SINE, 0.01, t, effects={"laminar_transition": {"Re_c": 0.1}})
    b = oracle_simulate(P, SINE, 0.01, t)
    assert nrmse(a.theta, b.theta) < 1e-6 and nrmse(a.x, b.x) < 1e-6


def test_clearance_geometry_annulus_leak_and_couette_shear():
    """Merritt 4-5 and Couette values of docs/physics.md 6.2, and the doc's printed numbers
    for spool 3 with l_land = 5 mm."""
    l_land = 5e-3
    valve = Valve.build(P, {"clearance_geometry": {"l_land": l_land}})
    circumference = 2 * math.pi * P.R
    G = circumference * P.delta**3 / (12 * P.mu * l_land)
    assert valve.G_leak == pytest.approx(G, rel=1e-12)
    assert valve.b_x == pytest.approx(P.mu * circumference * l_land / P.delta, rel=1e-12)
    assert valve.B_s == pytest.approx(P.mu * circumference * l_land * P.R**2 / P.delta, rel=1e-12)
    # the doc's rounded numbers (b_x = 1.0350 N s/m is printed as 1.04)
    assert valve.G_leak == pytest.approx(3.0e-15, rel=0.01)
    assert valve.b_x == pytest.approx(1.04, rel=0.005)
    assert valve.B_s == pytest.approx(3.7e-5, rel=0.01)
    assert valve.B_s / P.B_r == pytest.approx(0.014, abs=5e-4)
    # clearance_leakage's G_l adds to the geometric leak
    both = Valve.build(P, {"clearance_geometry": {"l_land": l_land}, "clearance_leakage": {"G_l": 1e-14}})
    assert both.G_leak == pytest.approx(G + 1e-14, rel=1e-12)
    # the effect is the same valve as the free constants set to those values
    t = np.arange(0.0, 0.01 + 1e-12, 25e-6)
    a = oracle_simulate(P, SINE, 0.01, t, effects={"clearance_geometry": {"l_land": l_land}})
    b = oracle_simulate(P.replace(b_x=valve.b_x, B_s=valve.B_s), SINE, 0.01, t,
                        effects={"clearance_leakage": {"G_l": G}})
    assert nrmse(a.theta, b.theta) < 1e-7 and nrmse(a.x, b.x) < 1e-7


def test_leak_rest_state_off_the_groove():
    """With a leak the still spool rests off the groove so that Q_A - Q_B = G p_c, while the
    slide balances A_L p_c = A_R p_s + k_a x (docs/physics.md 7); solved here from the closed forms."""
    G = 2e-13
    k = P.C_d * math.sqrt(2 / P.rho)

    def rest(e):
        a_a, a_b = segment_area(P.h0 + e * COS_B, P.r_d), segment_area(P.h0 - e * COS_B, P.r_d)
        p_c = brentq(lambda pc: k * (a_a * math.sqrt(P.p_s - pc) - a_b * math.sqrt(pc)) - G * pc, 0, P.p_s,
                     xtol=1e-9, rtol=1e-15)
        return p_c

    x_rest = brentq(lambda x: AREA_L * rest(-x) - 0.5 * AREA_L * P.p_s - P.k_a * x, -1e-4, 1e-4,
                    xtol=1e-20, rtol=1e-15)
    t = np.linspace(0.0, 0.005, 21)
    o = oracle_simulate(P, Step(0.0), 0.005, t, effects={"clearance_leakage": {"G_l": G}}, method="Radau")
    assert o.x[0] == pytest.approx(x_rest, rel=1e-9)
    assert x_rest < 0   # e = -x > 0: hole A open wider than B, feeding the leak
    assert np.ptp(o.x) < EQUILIBRIUM_TOL * LEAD * STROKE


VOLTAGE = {"R_ph": 2.0, "L_ph": 2e-3, "K_e": 10.0}     # tau_e = L/(R (1 + K_e)) = 91 us


def test_voltage_drive_is_coil_lag_as_the_back_emf_vanishes():
    tau_e = VOLTAGE["L_ph"] / (VOLTAGE["R_ph"] * (1 + VOLTAGE["K_e"]))
    t = np.arange(0.0, 0.015 + 1e-12, 25e-6)
    a = oracle_simulate(P, SINE, 0.015, t, effects={"voltage_drive": {**VOLTAGE, "K_b": 1e-4}})
    b = oracle_simulate(P, SINE, 0.015, t, effects={"coil_lag": {"tau_e": tau_e}})
    c = oracle_simulate(P, SINE, 0.015, t, effects={"voltage_drive": {**VOLTAGE, "K_b": 0.09}})
    assert nrmse(a.theta, b.theta) < 1e-6 and nrmse(a.x, b.x) < 1e-6
    assert nrmse(c.theta, b.theta) > 1e-3     # the nominal back-EMF is not negligible


def test_voltage_drive_back_emf_is_the_viscous_damping_K_b2_over_R():
    """With fast currents (tau_e = 1 us) the back-EMF is the rotor damping
    B_emf = K_b^2 / (R_ph (1 + K_e)) (docs/physics.md 6.2), here 3x B_r."""
    drive = {"R_ph": 1.0, "L_ph": 1e-6, "K_e": 0.0, "K_b": 0.09}
    b_emf = 0.09**2 / 1.0
    t = np.arange(0.0, 0.01 + 1e-12, 25e-6)
    command = Sine(0.25 * STROKE, 60.0)
    emf = oracle_simulate(P, command, 0.01, t, effects={"voltage_drive": drive})
    damped = oracle_simulate(P.replace(B_r=P.B_r + b_emf), command, 0.01, t, effects={"coil_lag": {"tau_e": 1e-6}})
    undamped = oracle_simulate(P, command, 0.01, t, effects={"coil_lag": {"tau_e": 1e-6}})
    size = nrmse(undamped.theta, damped.theta)
    assert size > 0.02
    assert nrmse(emf.theta, damped.theta) < 0.02 * size
    assert nrmse(emf.x, damped.x) < 0.02 * nrmse(undamped.x, damped.x)


@pytest.mark.parametrize("signal", ["theta", "x"])
def test_sensor_lowpass_bode_point_and_composition(signal):
    """At its corner f the filter has gain 1/sqrt(2) and phase -45 deg; with sensor_gain and
    sensor_delay it composes as y_meas(t) = k y_f(t - tau) (docs/physics.md 6.2)."""
    f = 200.0
    key = "f_theta" if signal == "theta" else "f_x"
    k, tau = 1.03, 1e-4
    t = np.arange(0.0, 0.06 + 1e-12, 10e-6)
    command = Sine(0.05 * STROKE, f)
    effects = {"sensor_lowpass": {key: f},
               "sensor_gain": {"k_" + signal: k}, "sensor_delay": {"tau_" + signal: tau}}
    o = oracle_simulate(P, command, 0.06, t, experiment="valve", effects=effects)
    keep = t >= 0.02 + 1e-9
    ratio = _phasor(t[keep], getattr(o, signal)[keep], f) / _phasor(t[keep], getattr(o, signal + "_true")[keep], f)
    assert abs(ratio) == pytest.approx(k / math.sqrt(2), rel=1e-5)
    expected_phase = -45.0 - 360.0 * f * tau
    assert math.degrees(np.angle(ratio)) == pytest.approx(expected_phase, abs=1e-3)


def test_breakaway_friction_peak_and_stribeck_branch():
    T_s, T_f, w_s = 0.01, 0.004, 0.1
    w = np.linspace(1e-4, 5 * w_s, 200001)
    torque = -np.array([breakaway_torque(v, T_s, T_f, w_s) for v in w])
    assert torque.max() == pytest.approx(T_s, rel=1e-4)
    assert w[torque.argmax()] == pytest.approx(w_s / math.sqrt(2), rel=0.02)
    assert breakaway_torque(5 * w_s, T_s, T_f, w_s) == pytest.approx(-T_f, rel=1e-6)
    assert breakaway_torque(-0.3, T_s, T_f, w_s) == -breakaway_torque(0.3, T_s, T_f, w_s)


def test_backlash_edges_are_restarts_and_the_solution_converges():
    """The dead-band edges are events (the integration restarts there), and the solution
    converges with the tolerance (measured: 1.1e-6 at rtol 1e-9 against 1e-11)."""
    effects = {"coupling_backlash": {"b_l": 0.004}, "load_torque": {"T_L": 0.003}}
    t = np.arange(0.0, 0.01 + 1e-12, 25e-6)
    a = oracle_simulate(P, Sine(0.25 * STROKE, 100.0), 0.01, t, effects=effects)
    b = oracle_simulate(P, Sine(0.25 * STROKE, 100.0), 0.01, t, effects=effects, rtol=1e-10)
    edges = [te for te, what in a.events if what == "backlash edge"]
    assert len(edges) >= 2
    at_edges = oracle_simulate(P, Sine(0.25 * STROKE, 100.0), 0.01, np.array(edges), effects=effects,
                               method="Radau")
    np.testing.assert_allclose(np.abs(at_edges.rotor_angle - at_edges.theta), 0.002, rtol=1e-9)
    assert nrmse(a.theta, b.theta) < 1e-5 and nrmse(a.x, b.x) < 1e-5


def _square(high, until):
    return lambda tt: np.where(np.asarray(tt, float) < until, high, 0.0)


def test_cavitation_volume_accounting_on_an_abrupt_imposed_step():
    """An imposed step of half the stroke drives the spool hard; when the step falls back, the
    moving spool would need p_c ~ -4 MPa: a cavity opens at p_v, takes the volume the holes do not
    deliver and closes again. Throughout, A_L (x - x0) = integral(Q_A - Q_B - Q_leak) + V_cav."""
    t = np.linspace(0.0, 0.006, 1201)
    command = _square(0.5 * STROKE, 1e-3)
    o = oracle_simulate(P, command, 0.006, t, experiment="valve", effects={"cavitation": {}}, breakpoints=[1e-3])
    kinds = [what for _, what in o.events]
    assert kinds[:2] == ["cavity opens", "cavity closes"]
    assert o.chamber_pressure.min() >= -1e5 - 1e-6
    assert o.cavity_volume.max() > 1e-12
    balance = AREA_L * (o.x - o.x[0]) - o.delivered_volume - o.cavity_volume
    assert np.abs(balance).max() < 1e-9 * AREA_L * np.abs(o.x).max()
    # the cavity is a real change: without it the chamber would be pulled to about -4 MPa
    free = oracle_simulate(P, command, 0.006, t, experiment="valve", breakpoints=[1e-3])
    assert free.chamber_pressure.min() < -1e6
    assert nrmse(o.x, free.x) > 1e-4
    # while it is open the pressure is p_v; after it closes, continuity again
    open_ = o.cavity_volume > 0
    np.testing.assert_allclose(o.chamber_pressure[open_], -1e5, rtol=1e-12)


def test_cavitation_with_compressible_oil_holds_p_v():
    effects = {"cavitation": {"p_v": 6e6}, "oil_compressibility": {"bulk_modulus": 1.4e9}}
    t = np.linspace(0.0, 0.004, 801)
    o = oracle_simulate(P, _square(0.5 * STROKE, 1e-3), 0.004, t, experiment="valve", effects=effects,
                        breakpoints=[1e-3])
    kinds = [what for _, what in o.events]
    assert "cavity opens" in kinds and "cavity closes" in kinds
    assert o.chamber_pressure.min() >= 6e6 * (1 - 1e-9)


def test_cavitation_changes_nothing_in_a_digital_run():
    """p_c stays near p_s/2 in a digital run (docs/physics.md 3): the default p_v never binds."""
    t = np.arange(0.0, 0.01 + 1e-12, 25e-6)
    a = oracle_simulate(P, SINE, 0.01, t, effects={"cavitation": {}}, method="LSODA")
    b = oracle_simulate(P, SINE, 0.01, t, method="LSODA")
    assert not a.events
    assert nrmse(a.theta, b.theta) < 1e-9 and nrmse(a.x, b.x) < 1e-9
    assert np.abs(a.chamber_pressure / (0.5 * P.p_s) - 1).max() < 0.02


# ---- the rest state (docs/physics.md 7) -------------------------------------------
EVERY_EFFECT = {
    "rotary_friction": {"T_f": 0.005},
    "load_torque": {"T_L": 0.02},
    "detent_torque": {"T_d": 0.01},
    "coil_lag": {"tau_e": 1e-4},
    "coupling_compliance": {"k_t": 5.0},
    "clearance_leakage": {"G_l": 2e-14},
    "supply_pressure": {"p_s": 7e6},
    "oil_compressibility": {"bulk_modulus": 3e8},
    "spool_friction": {"F_c": 20.0},
    "sensor_delay": {"tau_x": 1e-4, "tau_theta": 2e-4},
    "sensor_gain": {"k_x": 1.02, "k_theta": 0.97},
    "flow_force": {},
    "laminar_transition": {},
    "clearance_geometry": {"l_land": 5e-3},
    "voltage_drive": {"R_ph": 2.0, "L_ph": 2e-3, "K_e": 10.0},
    "breakaway_friction": {"T_s": 0.01, "T_f": 0.005},
    "coupling_backlash": {"b_l": 0.004},
    "sensor_lowpass": {"f_x": 2000.0, "f_theta": 1500.0},
    "cavitation": {},
}
ALL_TOGETHER = {k: v for k, v in EVERY_EFFECT.items() if k != "coil_lag"}


def _assert_still(o):
    for sig, full in (("theta", STROKE), ("x", LEAD * STROKE), ("rotor_angle", STROKE),
                      ("theta_true", STROKE), ("x_true", LEAD * STROKE)):
        assert np.ptp(getattr(o, sig)) < EQUILIBRIUM_TOL * full, sig


@pytest.mark.parametrize("name", list(EVERY_EFFECT))
def test_a_zero_command_stays_still_under_every_effect(name):
    t = np.linspace(0.0, 0.01, 41)
    o = oracle_simulate(P, Step(0.0), 0.01, t, effects={name: EVERY_EFFECT[name]}, method="Radau")
    _assert_still(o)


@pytest.mark.parametrize("rest_steps", [0, 3])
def test_the_valve_rests_under_all_effects_together(rest_steps):
    theta_c0 = rest_steps * P.dtheta
    t = np.linspace(0.0, 0.01, 41)
    o = oracle_simulate(P, lambda tt: theta_c0 * np.ones_like(np.asarray(tt, float)), 0.01, t,
                        effects=ALL_TOGETHER, rest_command=theta_c0, method="Radau")
    _assert_still(o)
    assert o.theta_true[0] == pytest.approx(theta_c0, abs=0.1 * STROKE)


@pytest.mark.parametrize("T_L, b_l", [(0.02, 0.0), (-0.05, 0.0), (0.02, 0.004)], ids=["load", "negative", "backlash"])
def test_load_torque_rest_angles_are_paper_eq10(T_L, b_l):
    """theta_r = theta_m0 - asin(T_L/T_m)/Z (paper Eq. 10), theta = theta_r - T_L/k_t, and with
    backlash the play taken up in the direction of the load (docs/physics.md 7)."""
    theta_c0 = 3 * P.dtheta
    effects = {"load_torque": {"T_L": T_L}, "coupling_compliance": {"k_t": 5.0}}
    if b_l:
        effects["coupling_backlash"] = {"b_l": b_l}
    t = np.linspace(0.0, 0.01, 41)
    o = oracle_simulate(P, lambda tt: theta_c0 * np.ones_like(np.asarray(tt, float)), 0.01, t,
                        effects=effects, rest_command=theta_c0, method="Radau")
    theta_r = theta_c0 - math.asin(T_L / P.T_m) / P.Z
    theta = theta_r - T_L / 5.0 - math.copysign(b_l / 2, T_L)
    assert o.rotor_angle[0] == pytest.approx(theta_r, rel=1e-12)
    assert o.theta[0] == pytest.approx(theta, rel=1e-12)
    _assert_still(o)


def test_rest_command_starts_the_rate_limiter_there():
    """theta_c[-1] = theta_c0: a constant command at theta_c0 never moves the limiter, and a step
    away from it is rate-limited from theta_c0 (docs/physics.md 4)."""
    theta_c0 = 2.5 * P.dtheta
    _, _, theta_c = field_pieces(P, lambda tt: np.full_like(np.asarray(tt, float), -theta_c0), 0.003,
                                 theta_c0=theta_c0)
    np.testing.assert_allclose(theta_c[:6], theta_c0 - P.theta_v * np.arange(1, 7)[:6].clip(max=5), atol=1e-15)
    np.testing.assert_allclose(rate_limited_command(P, [theta_c0] * 4, theta_c0), theta_c0)
