"""The simulator against independent truths: closed forms of docs/physics.md, linear
theory (python-control), and the physics of each effect of section 6.

Every expected value here is computed in the test from docs/physics.md's formulas,
not read from valve2d.sim.laws (whose values are checked against them).
"""
import math

import control
import numpy as np
import pytest
from scipy.optimize import brentq, curve_fit

from oracle import field_pieces, nrmse, rate_limited_command, segment_area, segment_chord
from valve2d import PAPER, PAPER_AS_PRINTED, Effect, Run, Sine, Step, simulate, simulate_batch
from valve2d.controllers.microstepping import RateLimitedMicrostepper
from valve2d.sim import laws

P = PAPER
STROKE = P.full_stroke
LEAD = P.R * math.tan(P.beta)
AREA_L = math.pi * P.R**2
TOOTH_PITCH = 2 * math.pi / P.Z


# ---------------------------------------------------------------------------
# closed forms of docs/physics.md section 3, written here from the text
# ---------------------------------------------------------------------------
def flow_gain(p):
    """K_q = 2 C_d * 2 sqrt(2 r_d h0 - h0^2) * sqrt(p_s / rho)."""
    return 2 * p.C_d * 2 * math.sqrt(2 * p.r_d * p.h0 - p.h0**2) * math.sqrt(p.p_s / p.rho)


def valve_tau(p):
    """tau_v = A_L / (K_q cos beta)."""
    return math.pi * p.R**2 / (flow_gain(p) * math.cos(p.beta))


def flow_pressure_coefficient(p):
    """K_c = -d(Q_A - Q_B)/dp_c at the null: 2 C_d A(h0) / (rho sqrt(p_s / rho))."""
    return 2 * p.C_d * segment_area(p.h0, p.r_d) / (p.rho * math.sqrt(p.p_s / p.rho))


def phasor(t, y, f):
    """Least-squares a*sin + b*cos + c at frequency f -> (amplitude, phase [rad])."""
    w = 2 * math.pi * f
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return math.hypot(a, b), math.atan2(b, a)


def whole_periods(t, f, start):
    """Mask of the samples in the last whole periods after `start`."""
    n = math.floor((t[-1] - start) * f)
    return (t >= t[-1] - n / f) & (t <= t[-1])


def settled(result, window=2e-3):
    return result.t >= result.t[-1] - window


# ---------------------------------------------------------------------------
# the crescent (circular segment)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("area, chord", [(laws.crescent_area, laws.crescent_chord),
                                         (segment_area, segment_chord)],
                         ids=["simulator-laws", "oracle"])
def test_circular_segment_area_limits_and_chord(area, chord):
    r = P.r_d
    assert area(0.0, r) == 0.0
    assert area(2 * r, r) == pytest.approx(math.pi * r**2, rel=1e-12)
    assert area(r, r) == pytest.approx(0.5 * math.pi * r**2, rel=1e-12)
    assert area(-1e-4, r) == 0.0 and area(3 * r, r) == pytest.approx(math.pi * r**2, rel=1e-12)
    # small opening: A ~ (4/3) sqrt(2 r_d) h^1.5
    h = 1e-4 * r
    assert area(h, r) == pytest.approx(4 / 3 * math.sqrt(2 * r) * h**1.5, rel=1e-3)
    for h in np.linspace(0.02, 1.98, 12) * r:
        step = 1e-6 * r
        fd = (area(h + step, r) - area(h - step, r)) / (2 * step)
        assert chord(h, r) == pytest.approx(2 * math.sqrt(2 * r * h - h * h), rel=1e-12)
        assert fd == pytest.approx(chord(h, r), rel=1e-6)


def test_laws_time_constant_matches_the_formula():
    # hand numbers: chord(h0) = 1.0038 mm, sqrt(p_s/rho) = 155.4 m/s -> K_q = 0.1903 m^2/s
    assert flow_gain(P) == pytest.approx(0.19026, rel=1e-4)
    assert laws.null_flow_gain(P) == pytest.approx(flow_gain(P), rel=1e-12)
    assert laws.valve_time_constant(P) == pytest.approx(valve_tau(P), rel=1e-12)
    assert valve_tau(P) == pytest.approx(8.526e-4, rel=1e-3)
    for ps in (5e6, 21e6, 35e6):
        q = P.replace(p_s=ps)
        assert laws.valve_time_constant(q) == pytest.approx(valve_tau(q), rel=1e-12)


# ---------------------------------------------------------------------------
# the valve experiment: first-order x/theta = R tan(beta) / (tau_v s + 1)
# ---------------------------------------------------------------------------
def _first_order_step_fit(t, x, target):
    def model(t, gain, tau, t0):
        return gain * target * (1 - np.exp(-np.clip(t - t0, 0, None) / tau))
    (gain, tau, t0), _ = curve_fit(model, t, x, p0=[1.0, 1e-3, 0.0])
    return gain, tau, t0


STEP_THETA_RAD = 1e-4   # e cos(beta) = 0.4 um << h0 = 110 um: small signal


def test_valve_small_step_time_constant():
    tau_v = valve_tau(P)
    r = simulate(Run(Step(STEP_THETA_RAD), duration=10 * tau_v, experiment="valve"))
    target = LEAD * STEP_THETA_RAD
    gain, tau, _ = _first_order_step_fit(r.t, r.x, target)
    assert tau == pytest.approx(tau_v, rel=0.02)
    assert gain == pytest.approx(1.0, rel=2e-3)     # k_a loads it by ~1e-4
    # 63 % time, interpolated on the samples
    t63 = np.interp(1 - math.exp(-1), r.x / r.x[-1], r.t)
    assert t63 == pytest.approx(tau_v, rel=0.02)


def test_valve_small_sine_at_the_corner_frequency():
    tau_v = valve_tau(P)
    f = 1 / (2 * math.pi * tau_v)            # 187 Hz: gain 1/sqrt(2), phase -45 deg
    r = simulate(Run(Sine(STEP_THETA_RAD, f), duration=0.06, experiment="valve"))
    m = whole_periods(r.t, f, 10 * tau_v)
    a_in, ph_in = phasor(r.t[m], LEAD * r.u[m], f)
    a_out, ph_out = phasor(r.t[m], r.x[m], f)
    assert a_out / a_in == pytest.approx(1 / math.sqrt(2), rel=0.02)
    assert math.degrees(ph_out - ph_in) == pytest.approx(-45.0, abs=1.0)


def test_supply_pressure_scales_tau_v_as_inverse_sqrt():
    ps = P.p_s / 4                           # tau_v doubles
    runs = [Run(Step(STEP_THETA_RAD), duration=0.02, experiment="valve", effects=effects)
            for effects in ((), (Effect("supply_pressure", {"p_s": ps}),))]
    taus = [_first_order_step_fit(r.t, r.x, LEAD * STEP_THETA_RAD)[1] for r in simulate_batch(runs)]
    assert taus[1] / taus[0] == pytest.approx(2.0, rel=0.02)
    assert taus[1] == pytest.approx(valve_tau(P.replace(p_s=ps)), rel=0.02)


# ---------------------------------------------------------------------------
# the stepper: w_m = sqrt(T_m Z / J_g), xi_m = (B_r + B_s) / (2 sqrt(J_g T_m Z))
# ---------------------------------------------------------------------------
def _second_order_step(t, gain, w, xi, t0, target):
    s = np.clip(t - t0, 0, None)
    wd = w * math.sqrt(1 - xi**2)
    return gain * target * (1 - np.exp(-xi * w * s) * (np.cos(wd * s) + xi / math.sqrt(1 - xi**2) * np.sin(wd * s)))


def _rotary_modes(p, k_t):
    """Natural frequencies [rad/s] and damping ratios of the linearised rotor + coupling +
    spool (magnetic stiffness T_m Z on the rotor, B_r, B_s, c_t), low mode first."""
    J = np.diag([p.J_g - p.J_s, p.J_s])
    K = np.array([[p.T_m * p.Z + k_t, -k_t], [-k_t, k_t]])
    C = np.array([[p.B_r + p.c_t, -p.c_t], [-p.c_t, p.c_t + p.B_s]])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(J, K), -np.linalg.solve(J, C)]])
    wn, zeta, poles = control.damp(control.ss(A, np.zeros((4, 1)), np.eye(4), 0), doprint=False)
    order = np.argsort(wn)[::2]
    return wn[order], zeta[order], poles[order]


@pytest.mark.parametrize("params", [P, PAPER_AS_PRINTED, P.replace(J_g=4e-6, B_r=4e-3)],
                         ids=["paper", "paper-as-printed", "other-inertia"])
def test_stepper_small_signal_resonance_and_damping(params):
    """w_m = sqrt(T_m Z / J_g) (390 Hz for the default set, 123 Hz as printed): the
    inertia written into the compiled model really is the one the dynamics see."""
    P = params
    w_m = math.sqrt(P.T_m * P.Z / P.J_g)                       # 2449 rad/s = 390 Hz
    xi_m = (P.B_r + P.B_s) / (2 * math.sqrt(P.J_g * P.T_m * P.Z))  # 0.35
    amp = 1e-4                                                 # Z amp = 0.005 rad: linear
    r = simulate(Run(Step(amp), duration=0.008 * math.sqrt(P.J_g / 1.5e-6), params=P, mode="smooth"))
    (gain, w, xi, _), _ = curve_fit(lambda t, g, w, xi, t0: _second_order_step(t, g, w, xi, t0, amp),
                                    r.t, r.theta, p0=[1.0, w_m, xi_m, 0.0])
    assert w == pytest.approx(w_m, rel=0.03)
    assert xi == pytest.approx(xi_m, rel=0.10)
    # the compliant coupling shifts the rigid-body mode slightly: the 2-DOF linear model
    wn, zeta, _ = _rotary_modes(P, P.k_t)
    assert w == pytest.approx(wn[0], rel=0.01)
    assert xi == pytest.approx(zeta[0], rel=0.05)
    assert gain == pytest.approx(1.0, rel=0.01)


# ---------------------------------------------------------------------------
# the controller: rate limiter and PWM
# ---------------------------------------------------------------------------
def _commands_mid_sample(r):
    """theta_c[k] read from the result in the middle of each sample."""
    T = r.run.params.T
    k = np.arange(int(r.t[-1] / T))
    return k * T, np.interp(k * T + 0.5 * T, r.t, r.command_angle)


def test_rate_limiter_passes_a_slow_sine_and_clips_a_fast_one():
    slow = Sine(0.25 * STROKE, 20.0)     # max slope 3.9 rad/s << theta_v/T = 31.4 rad/s
    fast = Sine(STROKE, 150.0)           # max slope 118 rad/s: clipped
    rs, rf = simulate_batch([Run(slow, duration=0.05), Run(fast, duration=0.05)])
    tk, cs = _commands_mid_sample(rs)
    np.testing.assert_allclose(cs, slow(tk), atol=1e-12)
    tk, cf = _commands_mid_sample(rf)
    increments = np.diff(np.concatenate([[0.0], cf]))
    assert np.max(np.abs(increments)) == pytest.approx(P.theta_v, rel=1e-9)
    assert np.mean(np.isclose(np.abs(increments), P.theta_v, rtol=1e-9)) > 0.5
    # where it clips, the slope is theta_v / T, and it never exceeds it
    assert np.max(np.abs(increments)) / P.T <= P.theta_v / P.T * (1 + 1e-9)
    # the simulator's controller equals the limiter re-derived from docs/physics.md 4
    np.testing.assert_allclose(cf, rate_limited_command(P, fast(tk)), atol=1e-12)
    # a command beyond the stroke is held at +-N_0 dtheta
    big = RateLimitedMicrostepper.from_parameters(P).rate_limited_command(2 * STROKE * np.ones(30))
    assert big[-1] == pytest.approx(STROKE) and big.max() <= STROKE


def test_pwm_schedule_realises_the_fractional_command():
    command = Sine(0.3 * STROKE, 70.0)
    sched = RateLimitedMicrostepper.from_parameters(P).schedule(command, 0.02)
    bp, vals = sched.breakpoints, sched.values
    steps = vals / P.dtheta
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)   # field only on step positions
    cumulative = np.concatenate([[0.0], np.cumsum(vals[:-1] * np.diff(bp))])
    tk = sched.command_times[:-1]
    mean = (np.interp(tk + P.T, bp, cumulative) - np.interp(tk, bp, cumulative)) / P.T
    np.testing.assert_allclose(mean, sched.command[:-1], atol=1e-12)
    # and equals the oracle's re-derived pieces
    pieces, _, _ = field_pieces(P, command, 0.02)
    mid = np.array([0.5 * (a + b) for a, b, _ in pieces])
    np.testing.assert_allclose(sched.at(mid), [v for *_, v in pieces], atol=1e-12)


def test_pwm_averaging_converges_in_the_timestep():
    command = Sine(0.25 * STROKE, 150.0)
    coarse, fine = simulate_batch([Run(command, duration=0.04),
                                   Run(command, duration=0.04, dt=5e-6)])
    assert coarse.dt == pytest.approx(10 * fine.dt)
    assert nrmse(coarse.theta, fine.theta[::10]) < 0.005
    assert nrmse(coarse.x, fine.x[::10]) < 0.005


# ---------------------------------------------------------------------------
# the numerics of docs/physics.md 8 against exact solutions
# ---------------------------------------------------------------------------
def test_coupling_torsion_runs_at_its_exact_frequency_at_the_certified_step():
    """Gautschi's twist armature (valve_step.h): the free torsional mode of the coupling,
    w_t = sqrt(k_t (1/J_r + 1/J_s)) (2.7 kHz, w_t h = 0.85 at 50 us), runs at w_t in the
    leapfrog step (plain symplectic Euler: 2 asin(w_t h/2)/h, 3 % fast), for a soft coupling
    too; undamped, no stepper torque (T_m = 1e-6), from a twist at rest."""
    import mujoco

    from valve2d.sim.model import DEFAULT_TIMESTEP_S, build_model

    for k_t in (P.k_t, 5.0):
        p = P.replace(T_m=1e-6, B_r=0.0, c_t=0.0, k_t=k_t)
        m, _ = build_model(p)
        h = m.opt.timestep
        assert h == DEFAULT_TIMESTEP_S
        d = mujoco.MjData(m)
        rotor, spool = m.joint("rotor").qposadr[0], m.joint("spool_rotation").qposadr[0]
        twist0 = 1e-4
        d.qpos[rotor], d.qpos[spool] = twist0 * p.J_s / p.J_g, -twist0 * p.J_r / p.J_g
        d.userdata[2:4] = 1.0, 0.0
        n = 4000
        twist = np.empty(n)
        for i in range(n):
            mujoco.mj_step(m, d)
            twist[i] = d.qpos[rotor] - d.qpos[spool]
        t = np.arange(1, n + 1) * h
        w_t = math.sqrt(k_t * (1 / p.J_r + 1 / p.J_s))
        w_fit = curve_fit(lambda tt, a, b, w: a * np.cos(w * tt) + b * np.sin(w * tt), t, twist,
                          p0=[twist0, 0.0, w_t])[0][2]
        assert w_fit == pytest.approx(w_t, rel=1e-6)


@pytest.mark.parametrize("tau_e", [0.0, 1e-4])
def test_drive_inputs_are_the_exact_hat_means_of_the_currents(tau_e):
    """laws.phase_current_hat_means (the plugin's input, docs/physics.md 8): the hat-weighted
    window means of (cos, sin)(Z theta_m) over a PWM schedule, and with coil_lag of the lagged
    currents i' = (i_cmd - i)/tau_e from the rest phasor at t = 0, against quadrature of the
    currents integrated here (scipy solve_ivp, piece by piece)."""
    from scipy.integrate import quad, solve_ivp

    command = Sine(0.3 * STROKE, 700.0)
    rest = 2 * P.dtheta + 0.4 * P.dtheta
    sched = RateLimitedMicrostepper.from_parameters(P).schedule(command, 0.004, rest)
    bp, values = sched.breakpoints, sched.values

    def field(t):
        return values[max(0, np.searchsorted(bp, t, side="right") - 1)]

    za = P.Z * rest
    rest_phasor = (math.cos(za), math.sin(za))
    pieces = [(max(a, 0.0), b, v) for a, b, v in zip(bp[:-1], bp[1:], values[:-1]) if b > 0.0]
    dense = []
    if tau_e > 0.0:
        y = np.array(rest_phasor)
        for a, b, v in pieces:
            if b <= a:
                continue
            cmd = np.array([math.cos(P.Z * v), math.sin(P.Z * v)])
            sol = solve_ivp(lambda t, i: (cmd - i) / tau_e, (a, b), y, rtol=1e-12, atol=1e-14, dense_output=True)
            dense.append((a, b, sol.sol))
            y = sol.y[:, -1]

    def current(t, k):
        if tau_e == 0.0:
            v = field(t)
            return math.cos(P.Z * v) if k == 0 else math.sin(P.Z * v)
        if t < 0.0:
            return rest_phasor[k]
        for a, b, sol in dense:
            if a <= t <= b:
                return sol(t)[k]
        return dense[-1][2](dense[-1][1])[k]

    h = 50e-6
    centres = np.array([0.0, 3.3e-4, 1.02e-3, 2.5e-3, 3.2e-3])
    got = laws.phase_current_hat_means(np.append(bp, np.inf), values, P.Z, tau_e, rest_phasor, centres, h)
    for c, row in zip(centres, got):
        kinks = [b for b in bp if c - h < b < c + h] + [c] + ([0.0] if c - h < 0.0 < c + h else [])
        for k in (0, 1):
            expected = quad(lambda t: (h - abs(t - c)) / h**2 * current(t, k), c - h, c + h, points=sorted(kinks),
                            epsabs=1e-13, epsrel=1e-11, limit=200)[0]
            assert row[k] == pytest.approx(expected, abs=1e-9)
        angle = quad(lambda t: (h - abs(t - c)) / h**2 * field(t), c - h, c + h, points=sorted(kinks),
                     epsabs=1e-14, limit=200)[0]
        assert row[2] == pytest.approx(angle, abs=1e-12)


# ---------------------------------------------------------------------------
# slip detection (|Z (theta_m - theta_r)| > pi)
# ---------------------------------------------------------------------------
def test_no_slip_for_the_nominal_set():
    runs = [Run(Step(STROKE), duration=0.02), Run(Step(-STROKE), duration=0.02),
            Run(Sine(STROKE, 150.0), duration=0.03), Run(Sine(0.25 * STROKE, 300.0), duration=0.03)]
    results = simulate_batch(runs)
    for r in results:
        assert r.slip_count == 0
        assert np.max(np.abs(P.Z * (r.field_angle - r.rotor_angle))) < math.pi
    for r in results[:2]:   # the steps come home
        assert r.theta[-1] == pytest.approx(r.u[-1], rel=1e-3)


def test_slips_detected_beyond_the_rate_bound():
    fast = P.replace(theta_v=10 * P.theta_v)       # 314 rad/s >> slew limit T_m/B_r = 70 rad/s
    step, sine = simulate_batch([Run(Step(0.75 * STROKE), duration=0.03, params=fast),
                                 Run(Sine(STROKE, 150.0), duration=0.03, params=fast)])
    assert step.slip_count > 0 and sine.slip_count > 0
    # a slipped rotor comes to rest a whole number of tooth pitches from the command
    teeth = (step.u[-1] - step.theta[-1]) / TOOTH_PITCH
    assert abs(teeth) >= 0.99 and teeth == pytest.approx(round(teeth), abs=0.01)
    assert abs(round(teeth)) == step.slip_count
    # and the nominal rate limit brings the same step home
    nominal = simulate(Run(Step(0.75 * STROKE), duration=0.03))
    assert nominal.slip_count == 0
    assert nominal.theta[-1] == pytest.approx(0.75 * STROKE, rel=1e-3)


# ---------------------------------------------------------------------------
# effects (docs/physics.md section 6)
# ---------------------------------------------------------------------------
def test_rotary_friction_adds_the_coulomb_lag():
    """While the spool turns (|theta'| >> 0.01 rad/s) the Coulomb torque T_f is held by the
    stepper lag asin(T_f/T_m)/Z plus the coupling twist T_f/k_t. Smooth mode: in PWM the
    field's 2 kHz dither reverses the spool speed within each sample and the mean friction
    torque is smaller (that case is checked against the ODE oracle in test_oracle.py)."""
    T_f, f = 0.02, 10.0
    command = Sine(0.25 * STROKE, f)          # spool speed up to 2 rad/s
    friction = (Effect("rotary_friction", {"T_f": T_f}),)
    base, fric, base_pwm, fric_pwm = simulate_batch([
        Run(command, duration=0.2, mode="smooth"), Run(command, duration=0.2, mode="smooth", effects=friction),
        Run(command, duration=0.2), Run(command, duration=0.2, effects=friction)])
    c = np.cos(2 * math.pi * f * base.t)
    moving = (np.abs(c) > 0.5) & (base.t > 0.05)
    lag = -np.mean((fric.theta - base.theta)[moving] * np.sign(c[moving]))
    expected = math.asin(T_f / P.T_m) / P.Z + T_f / P.k_t
    assert lag == pytest.approx(expected, rel=0.02)
    lag_pwm = -np.mean((fric_pwm.theta - base_pwm.theta)[moving] * np.sign(c[moving]))
    assert 0 < lag_pwm < 0.6 * lag
    # small motions are reduced: a 1 % stroke sine barely moves against the friction
    small = Sine(0.01 * STROKE, f)
    b, s = simulate_batch([Run(small, duration=0.2, mode="smooth"),
                           Run(small, duration=0.2, mode="smooth", effects=friction)])
    m = whole_periods(b.t, f, 0.05)
    assert phasor(s.t[m], s.theta[m], f)[0] < 0.9 * phasor(b.t[m], b.theta[m], f)[0]


def test_load_torque_static_offset():
    runs = []
    for T_L in (0.02, -0.02, 0.05):
        runs.append(Run(Step(2 * P.dtheta), duration=0.03, effects=(Effect("load_torque", {"T_L": T_L}),)))
    for r, T_L in zip(simulate_batch(runs), (0.02, -0.02, 0.05)):
        offset = np.mean((r.theta - 2 * P.dtheta)[settled(r)])
        expected = -(math.asin(T_L / P.T_m) / P.Z + T_L / P.k_t)   # ~ -T_L/(T_m Z) for small T_L
        assert offset == pytest.approx(expected, rel=0.01)
        assert np.sign(offset) == -np.sign(T_L)
        x_end = np.mean(r.x[settled(r)])
        assert x_end == pytest.approx(LEAD * (2 * P.dtheta + expected), rel=2e-3)


def test_detent_torque_periodic_static_error():
    T_d = 0.01
    period = 2 * math.pi / (4 * P.Z)                     # detent period of the rotor angle
    fields = np.linspace(0.0, 2 * period, 13)[1:]
    runs = [Run(Step(f), duration=0.03, mode="smooth", effects=(Effect("detent_torque", {"T_d": T_d}),))
            for f in fields]
    errors, expected = [], []
    for r, f in zip(simulate_batch(runs), fields):
        errors.append(np.mean((r.rotor_angle - f)[settled(r)]))
        # static torque balance T_m sin(Z (theta_m - theta_r)) = T_d sin(4 Z theta_r)
        rest = brentq(lambda th: P.T_m * math.sin(P.Z * (f - th)) - T_d * math.sin(4 * P.Z * th),
                      f - 0.5 / P.Z, f + 0.5 / P.Z)
        expected.append(rest - f)
    errors, expected = np.array(errors), np.array(expected)
    amplitude = np.max(np.abs(expected))
    assert amplitude == pytest.approx(T_d / (P.T_m * P.Z), rel=0.1)
    np.testing.assert_allclose(errors, expected, atol=0.02 * amplitude)
    # periodic in the rotor angle with period 2 pi / (4 Z): fields one period apart agree
    np.testing.assert_allclose(errors[6:], errors[:6], atol=0.02 * amplitude)


def test_coil_lag_adds_first_order_phase_lag():
    tau_e, f, amp = 2e-4, 200.0, 0.002          # Z amp = 0.1 rad: small signal
    command = Sine(amp, f)
    base, lag = simulate_batch([Run(command, duration=0.05, mode="smooth"),
                                Run(command, duration=0.05, mode="smooth",
                                    effects=(Effect("coil_lag", {"tau_e": tau_e}),))])
    m = whole_periods(base.t, f, 0.02)
    a0, ph0 = phasor(base.t[m], base.theta[m], f)
    a1, ph1 = phasor(lag.t[m], lag.theta[m], f)
    wt = 2 * math.pi * f * tau_e
    assert math.degrees(ph0 - ph1) == pytest.approx(math.degrees(math.atan(wt)), abs=0.5)   # 14.1 deg
    assert a1 / a0 == pytest.approx(1 / math.sqrt(1 + wt**2), rel=0.02)


def test_coupling_compliance_torsional_resonance():
    k_t = 20.0
    w_formula = math.sqrt(k_t * (1 / P.J_r + 1 / P.J_s))       # 7600 rad/s = 1210 Hz
    _, _, poles = _rotary_modes(P, k_t)
    w_damped = abs(poles[1].imag)                              # B_r damps it: xi = 0.09
    r = simulate(Run(Step(1e-4), duration=0.02, mode="smooth",
                     effects=(Effect("coupling_compliance", {"k_t": k_t}),)))
    twist = r.rotor_angle - r.theta_true
    sel = r.t > 2e-4
    y = twist[sel] - np.mean(twist[sel])
    n_fft = 1 << 20
    spectrum = np.abs(np.fft.rfft(y * np.hanning(len(y)), n_fft))
    freq = np.fft.rfftfreq(n_fft, r.dt)
    band = freq > 700.0
    f_peak = freq[band][np.argmax(spectrum[band])]
    assert 2 * math.pi * f_peak == pytest.approx(w_formula, rel=0.03)
    assert 2 * math.pi * f_peak == pytest.approx(w_damped, rel=0.01)
    # the nominal stiff coupling has no such mode near there: its twist is far smaller
    nominal = simulate(Run(Step(1e-4), duration=0.02, mode="smooth"))
    assert np.std((nominal.rotor_angle - nominal.theta_true)[sel]) < 0.2 * np.std(y)


def test_clearance_leakage_static_spool_offset():
    G_l = 2e-14                                        # m^3/(s Pa)
    r = simulate(Run(lambda t: np.zeros_like(np.asarray(t, dtype=float)), duration=0.01,
                     experiment="valve", effects=(Effect("clearance_leakage", {"G_l": G_l}),)))
    k = P.C_d * math.sqrt(2 / P.rho)

    def residual(x):   # theta = 0: e = -x; p_c from the spool's force balance at rest
        p_c = (0.5 * AREA_L * P.p_s + P.k_a * x) / AREA_L
        de = -x * math.cos(P.beta)
        q_a = k * segment_area(P.h0 + de, P.r_d) * math.sqrt(P.p_s - p_c)
        q_b = k * segment_area(P.h0 - de, P.r_d) * math.sqrt(p_c)
        return q_a - q_b - G_l * p_c

    x_rest = brentq(residual, -1e-4, 0.0, xtol=1e-15)
    # linear estimate: e = G_l (p_s/2) / (K_q cos beta) ~ 1.6 um
    assert -x_rest == pytest.approx(G_l * 0.5 * P.p_s / (flow_gain(P) * math.cos(P.beta)), rel=0.02)
    assert np.mean(r.x[settled(r)]) == pytest.approx(x_rest, rel=0.01)
    assert np.mean(r.chamber_pressure[settled(r)]) == pytest.approx(
        0.5 * P.p_s + P.k_a * x_rest / AREA_L, rel=1e-6)


def _compressible_valve_tf(p, bulk):
    """x/theta of the linearised pilot stage with oil compliance V_0/B:
    A_L s x = K_x (lead theta - x) - (K_c + V_0 s / B) p,  m s^2 x = A_L p - k_a x - b_x s x."""
    K_x = flow_gain(p) * math.cos(p.beta)
    K_c = flow_pressure_coefficient(p)
    V_0, A, m = AREA_L * p.L_V, AREA_L, p.m_s
    den = [V_0 * m / (bulk * A), K_c * m / A + V_0 * p.b_x / (bulk * A),
           A + K_c * p.b_x / A + V_0 * p.k_a / (bulk * A), K_x + K_c * p.k_a / A]
    return control.tf([K_x * LEAD], den)


OIL_BULK_PA = 3e8          # above the stability bound L_V K_x / K_c = 2.0e8 Pa


def test_oil_compressibility_hydraulic_resonance():
    """With soft oil, x rings at w_h = sqrt(B A_L^2 / (V_0 m_s)) (5.4 kHz at B = 3e8 Pa) on
    top of the first-order response; a fine timestep (w_h dt = 0.08) resolves it."""
    G = _compressible_valve_tf(P, OIL_BULK_PA)
    poles = control.poles(G)
    w_h = math.sqrt(OIL_BULK_PA * AREA_L**2 / (AREA_L * P.L_V * P.m_s))
    assert np.max(np.abs(poles.imag)) == pytest.approx(w_h, rel=0.01)
    oil = (Effect("oil_compressibility", {"bulk_modulus": OIL_BULK_PA}),)
    r, r0 = simulate_batch([Run(Step(STEP_THETA_RAD), duration=0.005, experiment="valve", effects=oil, dt=2.5e-6),
                            Run(Step(STEP_THETA_RAD), duration=0.005, experiment="valve", dt=2.5e-6)])
    _, linear = control.step_response(G * STEP_THETA_RAD, r.t)
    effect = nrmse(r0.x, linear)
    assert effect > 0.01
    assert nrmse(r.x, linear) < 0.1 * effect
    ringing = r.x - r0.x
    n_fft = 1 << 18
    freq = np.fft.rfftfreq(n_fft, r.dt)
    f_peak = freq[np.argmax(np.abs(np.fft.rfft(ringing * np.hanning(len(ringing)), n_fft)))]
    assert 2 * math.pi * f_peak == pytest.approx(w_h, rel=0.02)


def test_oil_compressibility_resolved_at_the_default_timestep():
    """With oil_compressibility on and no dt given, the timestep resolves the oil
    column (omega_h dt <= 0.2; at 25 us omega_h dt = 0.84 here and the x error exceeded
    the effect itself; the certified 50 us would be 1.7)."""
    G = _compressible_valve_tf(P, OIL_BULK_PA)
    oil = (Effect("oil_compressibility", {"bulk_modulus": OIL_BULK_PA}),)
    r, r0 = simulate_batch([Run(Step(STEP_THETA_RAD), duration=0.005, experiment="valve", effects=oil),
                            Run(Step(STEP_THETA_RAD), duration=0.005, experiment="valve")])
    w_h = math.sqrt(OIL_BULK_PA * AREA_L**2 / (AREA_L * P.L_V * P.m_s))
    assert w_h * r.dt <= 0.2 + 1e-12
    _, linear = control.step_response(G * STEP_THETA_RAD, r.t)
    effect = nrmse(np.interp(r.t, r0.t, r0.x), linear)
    assert effect > 0.01
    assert nrmse(r.x, linear) < 0.25 * effect


def test_oil_below_the_stability_bound_self_oscillates():
    """Routh on the cubic: stable iff B > L_V K_x / K_c (b_x = 0, k_a negligible)."""
    bound = P.L_V * flow_gain(P) * math.cos(P.beta) / flow_pressure_coefficient(P)
    assert bound == pytest.approx(1.98e8, rel=0.01)
    assert np.max(control.poles(_compressible_valve_tf(P, 0.5 * bound)).real) > 0
    assert np.max(control.poles(_compressible_valve_tf(P, 1.5 * bound)).real) < 0
    oil = (Effect("oil_compressibility", {"bulk_modulus": 0.5 * bound}),)
    r = simulate(Run(Step(STEP_THETA_RAD), duration=0.01, experiment="valve", effects=oil, dt=2.5e-6))
    err = r.x - LEAD * STEP_THETA_RAD
    early, late = (r.t > 2e-3) & (r.t < 3e-3), r.t > 9e-3
    assert np.std(err[late]) > 3 * np.std(err[early])


def test_spool_friction_adds_a_pressure_offset_lag():
    """Coulomb force F_c on the hydraulically stiff spool: the bridge holds it with
    dp = F_c/A_L, i.e. an extra servo-screw error K_c F_c / (A_L K_x) against the motion."""
    F_c = 50.0
    f = 20.0
    command = Sine(0.25 * STROKE, f)          # spool speed up to 0.02 m/s >> 1e-4 m/s
    base, fric = simulate_batch([Run(command, duration=0.1, experiment="valve"),
                                 Run(command, duration=0.1, experiment="valve",
                                     effects=(Effect("spool_friction", {"F_c": F_c}),))])
    direction = np.sign(np.cos(2 * math.pi * f * base.t))
    moving = (np.abs(np.cos(2 * math.pi * f * base.t)) > 0.5) & (base.t > 0.01)
    lag = -np.mean((fric.x - base.x)[moving] * direction[moving])
    expected = flow_pressure_coefficient(P) * F_c / (AREA_L * flow_gain(P) * math.cos(P.beta))
    assert lag == pytest.approx(expected, rel=0.05)     # 2.2 um


def test_sensor_delay_shifts_the_measured_signals():
    tau_x, tau_theta = 0.5e-3, 0.25e-3          # 20 and 10 samples at dt = 25 us
    command = Sine(0.25 * STROKE, 150.0)
    base, late = simulate_batch([Run(command, duration=0.02),
                                 Run(command, duration=0.02, effects=(Effect(
                                     "sensor_delay", {"tau_x": tau_x, "tau_theta": tau_theta}),))])
    nx, nth = round(tau_x / base.dt), round(tau_theta / base.dt)
    np.testing.assert_allclose(late.x[nx:], base.x[:-nx], rtol=0, atol=1e-12 * np.max(np.abs(base.x)))
    np.testing.assert_allclose(late.theta[nth:], base.theta[:-nth], rtol=0, atol=1e-12 * STROKE)
    np.testing.assert_array_equal(late.x_true, base.x_true)     # the valve itself is unchanged


def test_sensor_gain_scales_the_measured_signals():
    command = Sine(0.25 * STROKE, 150.0)
    base, scaled = simulate_batch([Run(command, duration=0.02),
                                   Run(command, duration=0.02, effects=(Effect(
                                       "sensor_gain", {"k_x": 1.1, "k_theta": 0.95}),))])
    np.testing.assert_allclose(scaled.x, 1.1 * base.x, rtol=1e-12)
    np.testing.assert_allclose(scaled.theta, 0.95 * base.theta, rtol=1e-12)
    np.testing.assert_array_equal(scaled.theta_true, base.theta_true)


# ---------------------------------------------------------------------------
# fidelity options of a real spool valve (docs/physics.md 6.2): closed forms, limits and
# physical signatures
# ---------------------------------------------------------------------------
def mid_step_error(r):
    """e = R tan(beta) theta - x at each step's middle (where the plugin evaluates the bridge)."""
    theta = 0.5 * (r.theta_true[:-1] + r.theta_true[1:])
    return LEAD * theta - 0.5 * (r.x_true[:-1] + r.x_true[1:])


def test_flow_force_is_a_stiffness_on_the_servo_error_and_loads_the_stepper():
    """In motion the force balance holds p_c at p_s/2, where the jets' net force is a
    stiffness on e, k_f 2 C_d cos(phi_j) cos(beta) c(h0) p_s (docs/physics.md 6.2), its torque
    -R sin(beta) (F_A - F_B) opposes the servo error, and the stepper supplies it: the
    field-rotor lag grows by exactly that torque (smooth mode, slow sine: inertia negligible)."""
    command = Sine(0.25 * STROKE, 20.0)
    base, ff = simulate_batch([Run(command, 0.1, mode="smooth"),
                               Run(command, 0.1, mode="smooth", effects=(Effect("flow_force", {}),))])
    jet = ff.extras["jet_force"][:-1]
    e = mid_step_error(ff)
    sel = ff.t[:-1] > 0.02
    stiffness = 2 * P.C_d * math.cos(1.2043) * math.cos(P.beta) * segment_chord(P.h0, P.r_d) * P.p_s
    assert np.polyfit(e[sel], jet[sel], 1)[0] == pytest.approx(stiffness, rel=1e-3)    # 6.4e3 N/m
    torque = -P.R * math.sin(P.beta) * jet[sel]
    assert np.corrcoef(torque, -e[sel])[0, 1] > 0.999                                    # opposes e
    stepper = [P.T_m * np.sin(P.Z * (r.field_angle - r.rotor_angle))[:-1][sel] for r in (base, ff)]
    extra = stepper[1] - stepper[0]
    assert np.sqrt(np.mean((extra + torque) ** 2)) < 0.05 * np.sqrt(np.mean(torque**2))
    assert np.std(ff.field_angle - ff.rotor_angle) > 1.03 * np.std(base.field_angle - base.rotor_angle)


def _laminar_flow(p, h, dp, Re_c):
    """docs/physics.md 6.2, written here: C_d A sqrt(2/rho) dp / (dp^2 + p_cr^2)^(1/4)."""
    area = segment_area(h, p.r_d)
    wetted = 2 * p.r_d * math.acos(1 - h / p.r_d) + segment_chord(h, p.r_d)
    p_cr = 0.5 * p.rho * (Re_c * (p.mu / p.rho) / (p.C_d * 4 * area / wetted)) ** 2
    return p.C_d * area * math.sqrt(2 / p.rho) * dp / (dp * dp + p_cr * p_cr) ** 0.25


@pytest.mark.parametrize("h0, Re_c", [(0.03e-3, 150.0), (0.03e-3, 12.0), (0.11e-3, 150.0)])
def test_laminar_transition_time_constant(h0, Re_c):
    """Linearised at the null the pilot stage is first order with tau_v = A_L / K_x, K_x the
    flow gain of the laminar-transition law (by differences of the formula written here).
    For the small spool (h0 = 0.03 mm, Re_c = 150: p_cr = 17 MPa at the null) the laminar
    crescents are 7 % faster than turbulent ones; at Re_c = 12 (p_cr = 0.1 MPa) nothing changes."""
    q = P.replace(h0=h0)
    dh = 1e-9
    K_x = 2 * math.cos(q.beta) * (_laminar_flow(q, h0 + dh, 0.5 * q.p_s, Re_c)
                                  - _laminar_flow(q, h0 - dh, 0.5 * q.p_s, Re_c)) / (2 * dh)
    tau = q.end_area / K_x
    amp = 2e-5
    r, base = simulate_batch([Run(Step(amp), 10 * tau, params=q, experiment="valve",
                                  effects=(Effect("laminar_transition", {"Re_c": Re_c}),)),
                              Run(Step(amp), 10 * tau, params=q, experiment="valve")])
    fitted = _first_order_step_fit(r.t, r.x / LEAD, amp)[1]
    assert fitted == pytest.approx(tau, rel=0.005)
    turbulent = _first_order_step_fit(base.t, base.x / LEAD, amp)[1]
    if h0 < 0.05e-3 and Re_c > 100:
        assert fitted < 0.95 * turbulent
    else:
        assert fitted == pytest.approx(turbulent, rel=0.01)


def test_clearance_geometry_leak_and_shear():
    """The annulus leak pi 2R delta^3/(12 mu l_land) offsets the spool at rest exactly as the
    same G_l of clearance_leakage does; b_x and B_s take the Couette values (Merritt 4-5)."""
    from valve2d.sim.model import physics_setup

    l_land = 1e-3
    G = math.pi * 2 * P.R * P.delta**3 / (12 * P.mu * l_land)
    setup = physics_setup(P, (Effect("clearance_geometry", {"l_land": l_land}),))
    assert setup.numerics["G_l"] == pytest.approx(G, rel=1e-12)
    assert setup.params.b_x == pytest.approx(P.mu * math.pi * 2 * P.R * l_land / P.delta, rel=1e-12)
    assert setup.params.B_s == pytest.approx(setup.params.b_x * P.R**2, rel=1e-12)
    # clearance_leakage's G_l adds to the film's
    both = physics_setup(P, (Effect("clearance_geometry", {"l_land": l_land}),
                             Effect("clearance_leakage", {"G_l": 1e-14})))
    assert both.numerics["G_l"] == pytest.approx(G + 1e-14, rel=1e-12)
    zero = lambda t: np.zeros_like(np.asarray(t, dtype=float))  # noqa: E731
    geom, leak = simulate_batch([
        Run(zero, 0.005, experiment="valve", effects=(Effect("clearance_geometry", {"l_land": l_land}),)),
        Run(zero, 0.005, experiment="valve", params=P.replace(b_x=setup.params.b_x, B_s=setup.params.B_s),
            effects=(Effect("clearance_leakage", {"G_l": G}),))])
    assert geom.x[0] < 0 and geom.x[0] == pytest.approx(leak.x[0], rel=1e-9)


def test_voltage_drive_tends_to_coil_lag_without_back_emf():
    R_ph, L_ph, K_e = 2.0, 1e-3, 9.0          # tau_e = L/(R (1 + K_e)) = 50 us
    command = Sine(0.25 * STROKE, 150.0)
    vd, lag = simulate_batch([
        Run(command, 0.02, effects=(Effect("voltage_drive", {"R_ph": R_ph, "L_ph": L_ph, "K_e": K_e, "K_b": 1e-4}),)),
        Run(command, 0.02, effects=(Effect("coil_lag", {"tau_e": L_ph / (R_ph * (1 + K_e))}),))])
    # the EMF left at K_b = 1e-4: B_emf = 5e-10 N m s/rad, 2e-7 of B_r
    assert nrmse(vd.theta, lag.theta) < 1e-6
    assert nrmse(vd.x, lag.x) < 1e-6


def _stepper_with_back_emf(p, R_ph, L_ph, K_b, K_e):
    """Linearised rotor + coupling + spool with the phase-B current perturbation of voltage_drive
    (docs/physics.md 2, 6.2), input theta_m, output theta."""
    tau, gain = L_ph / (R_ph * (1 + K_e)), K_b**2 / (L_ph * p.T_m)
    A = np.zeros((5, 5))
    A[0, 2] = A[1, 3] = 1.0
    A[2] = [-(p.T_m * p.Z + p.k_t) / p.J_r, p.k_t / p.J_r, -(p.B_r + p.c_t) / p.J_r, p.c_t / p.J_r, p.T_m / p.J_r]
    A[3] = [p.k_t / p.J_s, -p.k_t / p.J_s, p.c_t / p.J_s, -(p.c_t + p.B_s) / p.J_s, 0.0]
    A[4, 2], A[4, 4] = -gain, -1.0 / tau          # i_B' = (Z theta_m - i_B)/tau - gain theta_r'
    B = np.zeros((5, 1))
    B[4, 0] = p.Z / tau
    return control.ss(A, B, [[0, 1, 0, 0, 0]], 0)


def test_back_emf_damping_matches_the_linear_model_and_B_emf():
    """A small step in smooth mode: the simulated response is the 5-state linear model's; the
    damping ratio grows by B_emf/(2 sqrt(J_g T_m Z)), B_emf = K_b^2/(R_ph (1 + K_e)); the
    resonance peak drops."""
    R_ph, L_ph, K_b, K_e = 1.5, 1e-5, 0.05, 0.0
    B_emf = K_b**2 / (R_ph * (1 + K_e))                       # 1.7e-3 N m s/rad (B_r: 2.6e-3)
    amp = 1e-4
    effect = (Effect("voltage_drive", {"R_ph": R_ph, "L_ph": L_ph, "K_b": K_b, "K_e": K_e}),)
    base, emf = simulate_batch([Run(Step(amp), 0.008, mode="smooth"), Run(Step(amp), 0.008, mode="smooth",
                                                                           effects=effect)])
    model = _stepper_with_back_emf(P, R_ph, L_ph, K_b, K_e)
    _, linear = control.step_response(model * amp, emf.t)
    assert nrmse(emf.theta, linear) < 0.005
    xis = []
    for r in (base, emf):
        (_, _, xi, _), _ = curve_fit(lambda t, g, w, xi, t0: _second_order_step(t, g, w, xi, t0, amp),
                                     r.t, r.theta, p0=[1.0, 2449.0, 0.4, 0.0])
        xis.append(xi)
    assert xis[1] - xis[0] == pytest.approx(B_emf / (2 * math.sqrt(P.J_g * P.T_m * P.Z)), rel=0.05)
    # the resonance peak of the small-signal response drops
    w = np.linspace(1000, 4000, 3001)
    nominal = _stepper_with_back_emf(P, R_ph, L_ph, 1e-8, K_e)
    peak = [np.max(np.abs(control.frequency_response(s, w).complex.ravel())) for s in (nominal, model)]
    assert peak[1] < 0.7 * peak[0]
    # and the simulation at the nominal peak (gain against the first harmonic of the held field)
    w_peak = w[np.argmax(np.abs(control.frequency_response(nominal, w).complex.ravel()))]
    f_peak = w_peak / (2 * math.pi)
    d0, d1 = simulate_batch([Run(Sine(amp, f_peak), 0.06, mode="smooth"),
                             Run(Sine(amp, f_peak), 0.06, mode="smooth", effects=effect)])
    m = whole_periods(d0.t, f_peak, 0.03)
    gains = [phasor(r.t[m], r.theta[m], f_peak)[0] / phasor(r.t[m], r.field_angle[m], f_peak)[0] for r in (d0, d1)]
    at_peak = [abs(control.frequency_response(s, [w_peak]).complex.ravel()[0]) for s in (nominal, model)]
    assert gains[0] == pytest.approx(at_peak[0], rel=0.01)
    assert gains[1] / gains[0] == pytest.approx(at_peak[1] / at_peak[0], rel=0.01)


@pytest.mark.parametrize("speed", [5.0, 15.0])
def test_back_emf_torque_grows_with_speed(speed):
    """At a steady rotor speed w the EMF torque is B_emf w: the field-rotor lag satisfies
    T_m sin(Z lag) sinc = (B_r + B_s + B_emf) w (smooth-mode ramp, below the rate limit), where
    sinc = sin(Z w T/2)/(Z w T/2) because the rotor sweeps Z (theta_m - theta_r) uniformly
    over Z w T during each sample of the held field. A fast coil (tau_e = 0.7 us): on the
    staircase the current lag delays each jump's torque by tau_e, an extra damping
    tau_e T_m Z (measured 3.6 % of B_emf at tau_e = 6.7 us)."""
    R_ph, L_ph, K_b = 1.5, 1e-6, 0.05
    B_emf = K_b**2 / R_ph
    duration = 0.9 * STROKE / speed
    ramp = lambda t: speed * np.clip(np.asarray(t, dtype=float), 0.0, None)  # noqa: E731
    r = simulate(Run(ramp, duration, mode="smooth",
                     effects=(Effect("voltage_drive", {"R_ph": R_ph, "L_ph": L_ph, "K_b": K_b, "K_e": 0.0}),)))
    # the field the stepper feels over each step (its mean over the step's window: at a sample
    # instant half the jump), over the last whole samples
    field = RateLimitedMicrostepper.from_parameters(P, "smooth").schedule(ramp, duration + r.dt).window_means(
        r.t, r.dt, P.Z)[2]
    n = int(0.5 * duration / P.T)
    late = (r.t > duration - n * P.T) & (r.t <= duration)
    lag = np.mean((field - r.rotor_angle)[late])
    sweep = 0.5 * P.Z * speed * P.T
    expected = math.asin((P.B_r + P.B_s + B_emf) * speed / (P.T_m * math.sin(sweep) / sweep)) / P.Z
    assert lag == pytest.approx(expected, rel=0.002)


def test_breakaway_friction_makes_a_dead_band_at_slow_sines():
    """A slow sine whose field motion stays within the breakaway band
    asin(T_s/T_m)/Z + T_s/k_t barely moves the spool; well above it the spool follows.
    The band is set by T_s, wider than Coulomb friction's at T_f. Smooth mode: PWM's 2 kHz
    field dither (a whole step at a time) breaks the stiction (measured: no dead band)."""
    T_s, T_f, f = 7.5e-3, 5e-3, 20.0
    band = math.asin(T_s / P.T_m) / P.Z + T_s / P.k_t           # 0.91 mrad = 0.7 % of the stroke
    breakaway = (Effect("breakaway_friction", {"T_s": T_s, "T_f": T_f}),)
    coulomb = (Effect("rotary_friction", {"T_f": T_f}),)
    ratios = {}
    for k in (0.6, 0.8, 3.0):
        runs = [Run(Sine(k * band, f), 0.15, mode="smooth", effects=e) for e in ((), breakaway, coulomb)]
        rs = simulate_batch(runs)
        m = whole_periods(rs[0].t, f, 0.05)
        a = [phasor(r.t[m], r.theta[m], f)[0] for r in rs]
        ratios[k] = (a[1] / a[0], a[2] / a[0])
    assert ratios[0.6][0] < 0.15                       # inside the band: stuck (creep only)
    assert ratios[0.8][0] < 0.5 * ratios[0.8][1]       # between T_f's band and T_s's
    assert ratios[3.0][0] > 0.8                        # well outside: it follows


def test_coupling_backlash_is_a_dead_band_of_width_b_l_between_rotor_and_spool():
    """With a Coulomb friction holding the spool, the coupling carries T_f while the spool
    turns: the twist sits at +-(b_l/2 + T_f/k_t); at each reversal the rotor crosses the play
    while the spool waits (lost motion b_l + 2 T_f/k_t between their swings)."""
    b_l, T_f = 0.01, 2e-3
    effects = (Effect("coupling_backlash", {"b_l": b_l}), Effect("rotary_friction", {"T_f": T_f}))
    r = simulate(Run(Sine(0.25 * STROKE, 10.0), 0.2, mode="smooth", effects=effects))
    twist = r.rotor_angle - r.theta_true
    speed = np.gradient(r.theta_true, r.t)
    late = r.t > 0.05
    moving = late & (np.abs(speed) > 0.5)
    assert np.mean(twist[moving] * np.sign(speed[moving])) == pytest.approx(0.5 * b_l + T_f / P.k_t, rel=0.01)
    lost = np.ptp(r.rotor_angle[late]) - np.ptp(r.theta_true[late])
    assert lost == pytest.approx(b_l + 2 * T_f / P.k_t, rel=0.02)


@pytest.mark.parametrize("corner", [200.0, 1000.0])
def test_sensor_lowpass_bode_point(corner):
    """At its corner the first-order sensor gives gain 1/sqrt(2) and -45 deg (docs/physics.md
    6.2), on the valve experiment where the true theta is the imposed sine. The filter is exact
    for the signal linear between samples, whose first harmonic is sinc^2(pi f h) of the sine's
    (to 1e-5 at h = 25 us; the images of the interpolation alias back at larger steps)."""
    command = Sine(0.1 * STROKE, corner)
    r = simulate(Run(command, 0.05, experiment="valve", dt=25e-6,
                     effects=(Effect("sensor_lowpass", {"f_theta": corner, "f_x": corner}),)))
    m = whole_periods(r.t, corner, 0.02)
    a_true, ph_true = phasor(r.t[m], r.theta_true[m], corner)
    a, ph = phasor(r.t[m], r.theta[m], corner)
    interpolation = np.sinc(corner * r.dt) ** 2          # np.sinc(z) = sin(pi z)/(pi z)
    assert a / a_true == pytest.approx(interpolation / math.sqrt(2), rel=1e-5)
    assert math.degrees(ph - ph_true) == pytest.approx(-45.0, abs=0.01)
    ax, phx = phasor(r.t[m], r.x[m], corner)
    ax_true, phx_true = phasor(r.t[m], r.x_true[m], corner)
    assert ax / ax_true == pytest.approx(interpolation / math.sqrt(2), rel=1e-4)
    assert math.degrees(phx - phx_true) == pytest.approx(-45.0, abs=0.01)


def test_sensor_lowpass_starts_at_the_rest_value_and_composes_with_delay_and_gain():
    from scipy.integrate import solve_ivp

    f, tau, k = 500.0, 2e-4, 1.1
    command = Step(0.25 * STROKE)
    base, r = simulate_batch([Run(command, 0.01), Run(command, 0.01, effects=(
        Effect("sensor_lowpass", {"f_theta": f}), Effect("sensor_delay", {"tau_theta": tau}),
        Effect("sensor_gain", {"k_theta": k})))])
    # y_f' = 2 pi f (y - y_f), y linear between samples, integrated tightly here
    y = lambda t: np.interp(t, base.t, base.theta_true)  # noqa: E731
    sol = solve_ivp(lambda t, z: [2 * math.pi * f * (y(t) - z[0])], (0, 0.01), [0.0], max_step=base.dt / 20,
                    rtol=1e-11, atol=1e-16, dense_output=True)
    expected = k * np.where(base.t >= tau, sol.sol(np.clip(base.t - tau, 0, None))[0], 0.0)
    np.testing.assert_allclose(r.theta, expected, rtol=0, atol=1e-8 * STROKE)
    np.testing.assert_array_equal(r.x, base.x)            # the x sensor is unfiltered (f_x = 0)


def _abrupt_reversal(t):
    """Imposed spool angle: full stroke, then at 0.3 ms the opposite full stroke."""
    t = np.asarray(t, dtype=float)
    return np.where(t < 0.3e-3, STROKE, -STROKE)


def test_cavitation_clamps_the_chamber_and_keeps_the_volumes():
    """The spool, flying outwards at 0.8 m/s when the imposed angle reverses, would suck the
    chamber to -2.6 MPa through hole B; with cavitation p_c holds at p_v and a vapour cavity
    takes the volume, then refills and closes. Each step conserves the chamber's volume:
    A_L (x_{i+1} - x_i) = h (Q_A - Q_B)(e_mid, p_c) + V_cav,i+1 - V_cav,i."""
    p_v, dt = -1e5, 1e-6
    cav = (Effect("cavitation", {"p_v": p_v}),)
    free, r = simulate_batch([Run(_abrupt_reversal, 0.002, experiment="valve", dt=dt),
                              Run(_abrupt_reversal, 0.002, experiment="valve", dt=dt, effects=cav)])
    assert free.chamber_pressure.min() < 10 * p_v                 # it would pull far below p_v
    assert r.chamber_pressure.min() == pytest.approx(p_v, rel=1e-12)   # held at p_v, never below
    volume = r.extras["cavity_volume"]
    opened = volume > 0
    assert opened.any() and volume.max() > 1e-10 and volume[-1] == 0.0   # opened, refilled, closed
    assert np.all(r.chamber_pressure[:-1][opened[1:]] == p_v)     # the step that leaves a cavity is at p_v
    x = r.x_true
    e = LEAD * _abrupt_reversal(r.t[:-1] + 0.5 * dt) - 0.5 * (x[:-1] + x[1:])
    net = np.array([laws.chamber_net_inflow(P, ei, pi) for ei, pi in zip(e, r.chamber_pressure[:-1])])
    balance = P.end_area * np.diff(x) - dt * net - np.diff(volume)
    assert np.max(np.abs(np.cumsum(balance))) < 1e-9 * P.end_area * np.ptp(x)


@pytest.mark.parametrize("command", [Sine(STROKE, 150.0), Step(STROKE), Sine(0.25 * STROKE, 300.0)],
                         ids=["sine-100pct-150Hz", "step-100pct", "sine-25pct-300Hz"])
def test_digital_runs_never_cavitate(command):
    """The force balance holds A_L p_c near A_R p_s: p_c stays within 1.5 % of p_s/2 in any
    digital run (docs/physics.md 3), far above any vapour pressure; cavitation changes nothing."""
    base, cav = simulate_batch([Run(command, 0.03), Run(command, 0.03, effects=(Effect("cavitation", {}),))])
    assert np.max(np.abs(base.chamber_pressure / (0.5 * P.p_s) - 1)) < 0.015
    np.testing.assert_array_equal(cav.theta, base.theta)
    np.testing.assert_array_equal(cav.x, base.x)
    assert not cav.extras["cavity_volume"].any()


def _slips(r, speed):
    """Sizes of the slips (spool displacement between stick phases) after the first 30 ms."""
    w = np.gradient(r.theta_true, r.t)
    moving = np.abs(w) > 0.05 * speed
    starts = np.nonzero(moving[1:] & ~moving[:-1])[0] + 1
    ends = np.nonzero(~moving[1:] & moving[:-1])[0] + 1
    jumps = [r.theta_true[ends[ends > s][0]] - r.theta_true[s] for s in starts if r.t[s] > 0.03 and (ends > s).any()]
    return np.array([j for j in jumps if j > 1e-3])


def test_breakaway_friction_stick_slip_against_a_soft_drive():
    """Dragged through a soft coupling at a steady speed, a spool with breakaway friction
    sticks and slips (the falling Stribeck branch meeting the spring): the spring torque peaks
    at T_s and each slip carries the spool about 2 (T_s - T_f)/k_t (the kinetic overshoot of a
    mass on a spring); with T_s = T_f it slides steadily. The falling branch is integrated
    explicitly: the slips are the same at 25 us and 5 us."""
    speed, k_t, T_s, T_f = 0.5, 0.5, 0.01, 0.005
    ramp = lambda t: speed * np.clip(np.asarray(t, dtype=float), 0.0, None)  # noqa: E731
    soft = Effect("coupling_compliance", {"k_t": k_t})
    stribeck = (soft, Effect("breakaway_friction", {"T_s": T_s, "T_f": T_f}))
    coulomb = (soft, Effect("breakaway_friction", {"T_s": T_f, "T_f": T_f}))
    r, fine, smooth = simulate_batch([Run(ramp, 0.24, mode="smooth", effects=stribeck),
                                      Run(ramp, 0.24, mode="smooth", effects=stribeck, dt=5e-6),
                                      Run(ramp, 0.24, mode="smooth", effects=coulomb)])
    slips = _slips(r, speed)
    assert len(slips) >= 4
    np.testing.assert_allclose(slips, 2 * (T_s - T_f) / k_t, rtol=0.06)
    late = r.t > 0.03
    assert k_t * np.max((r.rotor_angle - r.theta_true)[late]) == pytest.approx(T_s, rel=0.03)
    np.testing.assert_allclose(_slips(fine, speed)[:4], slips[:4], rtol=0.01)
    w = np.gradient(smooth.theta_true, smooth.t)
    assert np.std(w[smooth.t > 0.1]) < 0.01 * speed and len(_slips(smooth, speed)) == 0
