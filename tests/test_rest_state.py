"""The valve at rest (docs/physics.md section 7): every run starts from the static
equilibrium under the effects that are on, so a zero command leaves the valve still.

The equilibrium is checked against the section's equations solved here from scratch
(scipy's root on rotor, spool, slide and continuity, with the laws written from the doc),
against the closed forms it names (paper Eq. 10 for a load torque), and by running the
simulator: a still valve stays still under every effect of docs/physics.md 6.
"""
import math

import numpy as np
import pytest
from oracle import segment_area, segment_chord
from scipy.optimize import root

from valve2d import PAPER, Effect, Run, Step, simulate, simulate_batch
from valve2d.controllers.microstepping import RateLimitedMicrostepper
from valve2d.sim.effects import VOCABULARY
from valve2d.sim.errors import Valve2dError
from valve2d.sim.model import physics_setup
from valve2d.sim.rest import rest_state

P = PAPER
STROKE = P.full_stroke
LEAD = P.R * math.tan(P.beta)

# every effect of docs/physics.md 6 at a typical value
TYPICAL = {
    "rotary_friction": {"T_f": 5e-3}, "load_torque": {"T_L": 0.01}, "detent_torque": {"T_d": 0.01},
    "coil_lag": {"tau_e": 1e-4}, "coupling_compliance": {"k_t": 5.0}, "clearance_leakage": {"G_l": 2e-14},
    "supply_pressure": {"p_s": 7e6}, "oil_compressibility": {"bulk_modulus": 1.4e9},
    "spool_friction": {"F_c": 5.0}, "sensor_delay": {"tau_x": 1e-4, "tau_theta": 2e-4},
    "sensor_gain": {"k_x": 1.05, "k_theta": 0.97}, "flow_force": {}, "laminar_transition": {"Re_c": 150.0},
    "clearance_geometry": {"l_land": 5e-3}, "voltage_drive": {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0.0},
    "breakaway_friction": {"T_s": 7.5e-3, "T_f": 5e-3}, "coupling_backlash": {"b_l": 5e-3},
    "sensor_lowpass": {"f_x": 2000.0, "f_theta": 3000.0}, "cavitation": {},
}


def constant(value):
    return lambda t: np.full_like(np.asarray(t, dtype=float), value)


def test_every_effect_has_a_typical_value_here():
    assert set(TYPICAL) == set(VOCABULARY)


@pytest.mark.parametrize("experiment", ["digital", "valve"])
def test_a_zero_command_leaves_the_valve_still_under_every_effect(experiment):
    names = list(TYPICAL)
    runs = [Run(constant(0.0), 0.02, effects=(Effect(n, TYPICAL[n]),), experiment=experiment) for n in names]
    # and all the model's effects at once (coil_lag and voltage_drive exclude each other)
    together = tuple(Effect(n, v) for n, v in TYPICAL.items() if n != "coil_lag")
    runs.append(Run(constant(0.0), 0.02, effects=together, experiment=experiment))
    for name, r in zip(names + ["all together"], simulate_batch(runs)):
        for signal, scale in (("theta", STROKE), ("x", LEAD * STROKE), ("rotor_angle", STROKE),
                              ("chamber_pressure", P.p_s)):
            values = getattr(r, signal)
            assert np.ptp(values) <= 1e-12 * scale, f"{name}: {signal} moves by {np.ptp(values):g}"
        assert r.slip_count == 0


def test_load_torque_rest_is_paper_eq_10():
    T_L = 0.01
    r = simulate(Run(constant(0.0), 0.01, effects=(Effect("load_torque", {"T_L": T_L}),)))
    rotor = -math.asin(T_L / P.T_m) / P.Z
    assert r.rotor_angle[0] == pytest.approx(rotor, rel=1e-12)
    assert r.theta[0] == pytest.approx(rotor - T_L / P.k_t, rel=1e-12)
    assert np.ptp(r.theta) < 1e-15


@pytest.mark.parametrize("T_L", [0.01, -0.02, 0.0])
def test_backlash_takes_up_the_play_in_the_direction_of_the_torque(T_L):
    b_l = 4e-3
    effects = (Effect("coupling_backlash", {"b_l": b_l}), Effect("load_torque", {"T_L": T_L}))
    rest = rest_state(physics_setup(P, effects), "digital", 2 * P.dtheta)
    twist = rest.rotor_angle - rest.spool_angle
    assert rest.rotor_angle == pytest.approx(2 * P.dtheta - math.asin(T_L / P.T_m) / P.Z, rel=1e-12)
    assert twist == pytest.approx(T_L / P.k_t + math.copysign(0.5 * b_l, T_L) * (T_L != 0), abs=1e-16)


# ---------------------------------------------------------------------------
# section 7 solved independently: the four equations with laws written from the doc
# ---------------------------------------------------------------------------
def flows(p, e, p_c, Re_c):
    """Q_A, Q_B [m^3/s], turbulent or with laminar_transition (docs/physics.md 3, 6.2)."""
    out = []
    for h, dp in ((p.h0 + e * math.cos(p.beta), p.p_s - p_c), (p.h0 - e * math.cos(p.beta), p_c)):
        h = min(max(h, 0.0), 2 * p.r_d)
        area = segment_area(h, p.r_d)
        k = p.C_d * area * math.sqrt(2 / p.rho)
        if Re_c and area > 0:
            wetted = 2 * p.r_d * math.acos(1 - h / p.r_d) + segment_chord(h, p.r_d)
            p_cr = 0.5 * p.rho * (Re_c * (p.mu / p.rho) / (p.C_d * 4 * area / wetted)) ** 2
            out.append(k * dp / (dp * dp + p_cr * p_cr) ** 0.25)
        else:
            out.append(k * math.copysign(math.sqrt(abs(dp)), dp))
    return out[0], out[1]


def jet(p, e, p_c, phi_j, k_f):
    """F_A - F_B (docs/physics.md 6.2)."""
    a_a = segment_area(p.h0 + e * math.cos(p.beta), p.r_d)
    a_b = segment_area(p.h0 - e * math.cos(p.beta), p.r_d)
    return k_f * 2 * p.C_d * math.cos(phi_j) * (a_a * abs(p.p_s - p_c) - a_b * abs(p_c))


def section7(p, theta_m0, T_L=0.0, T_d=0.0, G_l=0.0, Re_c=0.0, flow=None, b_l=0.0):
    """(theta_r, theta, x, p_c) by scipy's hybrid Powell root, started from the load-free guess."""
    def spring(phi):
        a = 0.5 * b_l
        return p.k_t * (phi - a if phi > a else phi + a if phi < -a else 0.0)

    def residual(z):
        th_r, th, x, pc_scaled = z
        p_c = pc_scaled * p.p_s
        e = LEAD * th - x
        jf = jet(p, e, p_c, *flow) if flow else 0.0
        q_a, q_b = flows(p, e, p_c, Re_c)
        return [(p.T_m * math.sin(p.Z * (theta_m0 - th_r)) - T_d * math.sin(4 * p.Z * th_r)
                 - spring(th_r - th)) / p.T_m,
                (spring(th_r - th) - T_L - p.R * math.sin(p.beta) * jf) / p.T_m,
                (p.end_area * p_c - 0.5 * p.end_area * p.p_s - p.k_a * x + math.cos(p.beta) * jf)
                / (p.end_area * p.p_s),
                (q_a - q_b - G_l * p_c) / (p.C_d * segment_area(p.h0, p.r_d) * math.sqrt(p.p_s / p.rho))]

    guess_theta = theta_m0 - math.asin(T_L / p.T_m) / p.Z
    guess = [guess_theta, guess_theta - T_L / p.k_t - math.copysign(0.5 * b_l, T_L) * (T_L != 0),
             LEAD * guess_theta, 0.5]
    sol = root(residual, guess, method="hybr", tol=1e-15)
    assert np.max(np.abs(residual(sol.x))) < 1e-13, sol.message
    return sol.x[0], sol.x[1], sol.x[2], sol.x[3] * p.p_s


@pytest.mark.parametrize("case", [
    {"load_torque": {"T_L": 0.01}},
    {"detent_torque": {"T_d": 0.01}},
    {"clearance_leakage": {"G_l": 2e-14}},
    {"flow_force": {"phi_j": 1.2043, "k_f": 1.0}},
    {"laminar_transition": {"Re_c": 150.0}, "clearance_leakage": {"G_l": 2e-14}},
    {"load_torque": {"T_L": -0.02}, "detent_torque": {"T_d": 0.005}, "clearance_geometry": {"l_land": 5e-3},
     "flow_force": {"phi_j": 1.2043, "k_f": 3.0}, "coupling_backlash": {"b_l": 3e-3}},
], ids=["load", "detent", "leak", "flow_force", "laminar+leak", "together"])
@pytest.mark.parametrize("theta_m0", [0.0, 2 * P.dtheta, -5.5 * P.dtheta])
def test_rest_state_solves_section_7(case, theta_m0):
    effects = tuple(Effect(n, v) for n, v in case.items())
    setup = physics_setup(P, effects)
    rest = rest_state(setup, "digital", theta_m0)
    G_l = setup.numerics["G_l"]
    flow = (case["flow_force"]["phi_j"], case["flow_force"]["k_f"]) if "flow_force" in case else None
    th_r, th, x, p_c = section7(setup.params, theta_m0, T_L=case.get("load_torque", {}).get("T_L", 0.0),
                                T_d=case.get("detent_torque", {}).get("T_d", 0.0), G_l=G_l,
                                Re_c=case.get("laminar_transition", {}).get("Re_c", 0.0), flow=flow,
                                b_l=case.get("coupling_backlash", {}).get("b_l", 0.0))
    assert rest.rotor_angle == pytest.approx(th_r, abs=1e-13)
    assert rest.spool_angle == pytest.approx(th, abs=1e-13)
    assert rest.x == pytest.approx(x, abs=1e-15)
    assert rest.chamber_pressure == pytest.approx(p_c, rel=1e-9)
    assert abs(P.Z * (theta_m0 - rest.rotor_angle)) < math.pi      # within half a tooth pitch
    assert rest.currents == pytest.approx((math.cos(P.Z * theta_m0), math.sin(P.Z * theta_m0)), abs=1e-15)
    if G_l > 0:   # the spool rests off the groove so that the holes feed the leak
        assert LEAD * rest.spool_angle - rest.x > 1e-7


def test_a_rest_asked_again_is_the_rest_of_the_valve_asked_about():
    """rest_state keeps what it solved (a fit asks for the same valve on every recording):
    asked in turn about valves that differ in one parameter, in the rest command, in a
    numeric or in the experiment, every answer is still section 7 of the valve asked about."""
    asks = []
    for T_L in (0.01, 0.02, 0.01):
        for theta_m0 in (2 * P.dtheta, -3 * P.dtheta, 2 * P.dtheta):
            asks.append((T_L, 0.0, theta_m0))
        asks.append((T_L, 2e-14, 2 * P.dtheta))          # the same but for a leak
    for T_L, G_l, theta_m0 in asks + asks[::-1]:
        effects = (Effect("load_torque", {"T_L": T_L}),) + ((Effect("clearance_leakage", {"G_l": G_l}),) if G_l else ())
        setup = physics_setup(P, effects)
        rest = rest_state(setup, "digital", theta_m0)
        th_r, th, x, p_c = section7(setup.params, theta_m0, T_L=T_L, G_l=setup.numerics["G_l"])
        assert (rest.rotor_angle, rest.spool_angle) == pytest.approx((th_r, th), abs=1e-13)
        assert rest.x == pytest.approx(x, abs=1e-15)
        valve = rest_state(physics_setup(P, effects, "valve"), "valve", theta_m0)
        assert valve.spool_angle == theta_m0 and valve.rotor_angle == 0.0


def test_the_null_is_the_rest_of_every_effect_that_vanishes_there():
    """The exact null (zeros, p_c = p_s/2) taken without solving equals the solver's answer."""
    from valve2d.sim import rest as rest_module

    for name in ("flow_force", "laminar_transition", "detent_torque", "coupling_backlash", "supply_pressure"):
        setup = physics_setup(P, (Effect(name, TYPICAL[name]),))
        exact = rest_state(setup, "digital", 0.0)
        th_r, th, x, p_c = section7(setup.params, 0.0, T_d=setup.numerics["T_d"], Re_c=setup.numerics["Re_c"],
                                    flow=(1.2043, 1.0) if name == "flow_force" else None,
                                    b_l=setup.backlash)
        assert (exact.rotor_angle, exact.spool_angle, exact.x) == pytest.approx((th_r, th, x), abs=1e-15)
        assert exact.chamber_pressure == pytest.approx(p_c, rel=1e-12)
        assert rest_module._NULL_SHIFTING == ("T_L", "G_l")


# ---------------------------------------------------------------------------
# starting off the null: rest_command
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("rest", [2 * P.dtheta, -0.37 * STROKE])
def test_a_run_resting_off_the_null_stays_there(rest):
    """smooth mode (the field stands exactly at theta_c0) and PWM at a step position (no
    dither): still to the solver's tolerance, with load torque, leakage and flow force on."""
    effects = (Effect("load_torque", {"T_L": 0.01}), Effect("clearance_leakage", {"G_l": 2e-14}),
               Effect("flow_force", {}))
    modes = ["smooth"] + (["pwm"] if abs(rest / P.dtheta - round(rest / P.dtheta)) < 1e-12 else [])
    for mode in modes:
        r = simulate(Run(constant(rest), 0.02, effects=effects, mode=mode, rest_command=rest))
        assert np.ptp(r.theta) < 1e-11 * STROKE and np.ptp(r.x) < 1e-11 * LEAD * STROKE, mode
        assert r.command_angle[0] == pytest.approx(rest, abs=1e-15)
        assert np.ptp(r.command_angle) < 1e-15


def test_a_step_from_a_rest_command_equals_the_same_step_from_the_null_shifted():
    """The valve is symmetric about any step position (no spring load: k_a = 0): a 2-step
    move from rest at 3 steps is the 2-step move from the null, shifted by 3 steps."""
    q = P.replace(k_a=0.0)
    base = 3 * P.dtheta
    a = simulate(Run(Step(2 * P.dtheta), 0.02, params=q))
    b = simulate(Run(lambda t: base + Step(2 * P.dtheta)(t), 0.02, params=q, rest_command=base))
    # (the slide's Newton stops at 1e-7 m/s: x drifts by 1e-11 m between such runs)
    np.testing.assert_allclose(b.theta - base, a.theta, rtol=0, atol=1e-7 * STROKE)
    np.testing.assert_allclose(b.x - LEAD * base, a.x, rtol=0, atol=1e-6 * LEAD * STROKE)


def test_the_limiter_and_the_field_start_at_the_rest_command():
    c = RateLimitedMicrostepper.from_parameters(P)
    u = np.full(5, 0.0)
    np.testing.assert_allclose(c.rate_limited_command(u, rest=2.5 * P.theta_v),
                               [1.5 * P.theta_v, 0.5 * P.theta_v, 0, 0, 0], atol=1e-15)
    # before t = 0 the field is theta_c0 on its PWM schedule: its mean over the sample is theta_c0
    rest = 2.3 * P.dtheta
    s = c.schedule(constant(rest), 0.01, rest=rest)
    t = np.linspace(-P.T, 0.0, 200001)[:-1]
    assert np.mean(s.at(t)) == pytest.approx(rest, rel=1e-5)
    assert set(np.round(s.at(t) / P.dtheta, 9)) == {2.0, 3.0}
    # the first step's window [-50, 50] us: 2 steps before t = 0 (the PWM edge of the rest sample
    # is at -0.7 T), 3 steps after (the first sample starts on its upper step)
    _, _, mean = s.window_means(np.array([0.0]), 1e-4, P.Z)
    assert mean[0] == pytest.approx(2.5 * P.dtheta, rel=1e-12)


def test_valve_experiment_rests_at_the_imposed_rest_angle():
    rest = 0.2 * STROKE
    r = simulate(Run(constant(rest), 0.01, experiment="valve", rest_command=rest,
                     effects=(Effect("clearance_leakage", {"G_l": 2e-14}),)))
    assert np.ptp(r.x) < 1e-12 * LEAD * STROKE
    # x = lead theta - e with the leak fed through the holes and k_a x on the end forces
    setup = physics_setup(P, (Effect("clearance_leakage", {"G_l": 2e-14}),), "valve")
    assert r.x[0] == pytest.approx(rest_state(setup, "valve", rest).x, rel=1e-12)
    assert LEAD * rest - r.x[0] > 1e-7


@pytest.mark.parametrize("value, message", [(0.2, "beyond the full stroke"), (math.nan, "finite angle"),
                                            (math.inf, "finite angle")])
def test_rest_command_refused_with_one_line(value, message):
    with pytest.raises(Valve2dError, match=message) as err:
        simulate(Run(Step(0.1), 0.01, rest_command=value))
    assert "\n" not in str(err.value)


def test_no_rest_state_beyond_the_holding_torque():
    with pytest.raises(Valve2dError, match="holding torque") as err:
        simulate(Run(Step(0.1), 0.01, effects=(Effect("load_torque", {"T_L": 0.5}),)))
    assert "\n" not in str(err.value)


def test_discovered_rate_terms_exert_nothing_at_rest():
    """A discovered term in a velocity (a windage c theta'|theta'|, a slide damping in x') is 0 on
    the still valve, so the valve rests where it rests without it (the equilibrium of
    section 7 with every velocity zero); a term in a position (a spring c theta^3) moves it."""
    from valve2d.sim.discovery import Term
    from valve2d.sim.model import discrepancy_table

    setup = physics_setup(P, ())
    theta_m0 = 2 * P.dtheta
    bare = rest_state(setup, "digital", theta_m0)
    rates = discrepancy_table([Term("spool_torque", "signed_square", "theta_dot", -8e-6),
                               Term("slide_force", "linear", "x_dot", 500.0)])
    assert rest_state(setup, "digital", theta_m0, rates) == bare
    assert rest_state(setup, "digital", 0.0, rates) == rest_state(setup, "digital", 0.0)
    spring = discrepancy_table([Term("spool_torque", "cube", "theta", -80.0)])
    moved = rest_state(setup, "digital", theta_m0, spring)
    assert moved.spool_angle != bare.spool_angle
    # the spring's torque -80 theta^3 is carried by the coupling: the twist grows by it / k_t
    twist = (moved.rotor_angle - moved.spool_angle) - (bare.rotor_angle - bare.spool_angle)
    assert twist == pytest.approx(80.0 * moved.spool_angle**3 / P.k_t, rel=0.05)
