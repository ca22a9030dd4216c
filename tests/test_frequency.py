"""Sine-dwell frequency response (sim/frequency.py) against independent truths.

* Small signal (2 % stroke, smooth and pwm): python-control's linear chain
  (Eq. 7 stepper, Eq. 1 valve; and the same mechanics with the elastic coupling
  of docs/physics.md section 2) driven by the controller's exact sampled drive, as
  docs/physics.md section 4 defines it (re-derived in tests/oracle.py). The drive is
  what the continuous Eq. 14 leaves out: the held command (phase -w T/2, gain
  sinc(w T/2)) and, in pwm, the duty-cycle average of the torque between two
  steps Z dtheta = 45 deg electrical apart, which is not linear in the duty:
  the drive is the quadrature phase current sin(Z theta_m) and the magnetic
  stiffness T_m Z cos(Z theta_m) is modulated by the duty (harmonic balance
  of J theta'' + B theta' + K(t) theta = T_m sin(Z theta_m(t))).
* The controller's rate limiter (u -> theta_c) against the analytic describing
  function of a continuous rate limiter, with T small against the period.
* The valve experiment's corner against 1/(2 pi tau_v) (docs/physics.md section 3).
* Bandwidths against the corrected linear theory (sim/theory.py).
"""
import math
import re
from fractions import Fraction

import control
import numpy as np
import pytest
from oracle import field_pieces
from scipy.optimize import brentq

from valve2d.sim import frequency as fr
from valve2d.sim.cli import main
from valve2d.sim.commands import Sine
from valve2d.sim.errors import Valve2dError
from valve2d.sim.parameters import PAPER, PAPER_AS_PRINTED
from valve2d.sim.simulate import Run, simulate_batch

SMALL_FRAC = 0.02
SMALL_FREQS_HZ = (5.0, 20.0, 50.0, 100.0, 200.0, 300.0, 400.0, 500.0)


# ---------------------------------------------------------------------------
# independent references
# ---------------------------------------------------------------------------
def valve_time_constant(p):
    """tau_v = A_L / (K_q cos beta), K_q = 2 C_d 2 sqrt(2 r_d h0 - h0^2) sqrt(p_s/rho) (docs/physics.md 3)."""
    chord = 2.0 * math.sqrt(2.0 * p.r_d * p.h0 - p.h0**2)
    k_q = 2.0 * p.C_d * chord * math.sqrt(p.p_s / p.rho)
    return math.pi * p.R**2 / (k_q * math.cos(p.beta))


def drive_harmonics(p, amplitude, f, mode):
    """Exact harmonics of the drive over whole periods (and whole samples), with
    theta_m(t) from the oracle's re-derived controller: I_b (first harmonic of the
    quadrature phase current), a0 and a2 (mean and second harmonic of the in-phase
    current, which sets the magnetic stiffness).

    smooth: the held field moves by tiny amounts, so the drive is linear in it:
    i_b = Z theta_m, i_a = 1 (the exact linearisation; I_b/Z is the zero-order hold
    of the command). pwm: the field jumps by a whole step, Z dtheta = 45 deg
    electrical, so the currents are sin(Z theta_m), cos(Z theta_m) themselves."""
    ratio = Fraction(f * p.T).limit_denominator(100000)   # f T = N / M
    window = ratio.denominator * p.T
    t0 = 4 * window                                         # after any start-up
    pieces, _, _ = field_pieces(p, Sine(amplitude, f), t0 + window + p.T, mode)
    a = np.clip(np.array([q[0] for q in pieces]), t0, t0 + window)
    b = np.clip(np.array([q[1] for q in pieces]), t0, t0 + window)
    field = np.array([q[2] for q in pieces])
    w = 2 * np.pi * f

    def harmonic(values, k):
        if k == 0:
            return np.sum(values * (b - a)) / window
        return 2 * np.sum(values * (np.exp(-1j * k * w * b) - np.exp(-1j * k * w * a)) / (-1j * k * w)) / window

    if mode == "smooth":
        return p.Z * harmonic(field, 1), 1.0, 0.0
    i_b, i_a = np.sin(p.Z * field), np.cos(p.Z * field)
    return harmonic(i_b, 1), harmonic(i_a, 0).real, harmonic(i_a, 2)


def mechanics(p, stiffness, coupling):
    """python-control model from the electromagnetic torque to (rotor, spool) angle:
    rigid (Eq. 7: J_g, B_r + B_s, one body) or with the elastic coupling k_t, c_t."""
    if not coupling:
        rigid = control.tf([1.0], [p.J_g, p.B_r + p.B_s, stiffness])
        return rigid, rigid
    A = np.array([
        [0, 1, 0, 0],
        [-(stiffness + p.k_t) / p.J_r, -(p.B_r + p.c_t) / p.J_r, p.k_t / p.J_r, p.c_t / p.J_r],
        [0, 0, 0, 1],
        [p.k_t / p.J_s, p.c_t / p.J_s, -p.k_t / p.J_s, -(p.c_t + p.B_s) / p.J_s]])
    B = np.array([[0.0], [1.0 / p.J_r], [0.0], [0.0]])
    sys = control.ss(A, B, np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]]), np.zeros((2, 1)))
    return sys[0, 0], sys[1, 0]


def linear_response(p, amplitude, f, mode, coupling):
    """x / (R tan(beta) u) of the linearised valve under the sampled drive.

    J theta_r'' + B theta_r' + K(t) theta_r = T_m i_b(t), K(t) = T_m Z i_a(t);
    first harmonics: D Theta + (K2/2) conj(Theta) = F with D = 1/G(jw) at the
    mean stiffness K0, F = T_m I_b (harmonic balance, K(t) = K0 + Re(K2 e^{2jwt}))."""
    w = 2 * np.pi * f
    i_b1, a0, a2 = drive_harmonics(p, amplitude, f, mode)
    k0, k2 = p.T_m * p.Z * a0, p.T_m * p.Z * a2
    rotor, spool = mechanics(p, k0, coupling)
    g_r = complex(control.frequency_response(rotor, [w]).complex.ravel()[0])
    g_s = complex(control.frequency_response(spool, [w]).complex.ravel()[0])
    d = 1.0 / g_r
    force = p.T_m * i_b1
    theta_r = (np.conj(d) * force - 0.5 * k2 * np.conj(force)) / (abs(d) ** 2 - 0.25 * abs(k2) ** 2)
    valve = control.tf([1.0], [valve_time_constant(p), 1.0])
    g_v = complex(control.frequency_response(valve, [w]).complex.ravel()[0])
    return theta_r * (g_s / g_r) * g_v / (-1j * amplitude)


def continuous_chain(p, f):
    """The paper's small-signal Eq. 14 without rate limit: no sampling, rigid coupling."""
    w_m = math.sqrt(p.T_m * p.Z / p.J_g)
    xi_m = (p.B_r + p.B_s) / (2 * math.sqrt(p.J_g * p.T_m * p.Z))
    chain = control.tf([1.0], [1 / w_m**2, 2 * xi_m / w_m, 1.0]) * control.tf([1.0], [valve_time_constant(p), 1.0])
    return np.asarray(control.frequency_response(chain, 2 * np.pi * np.asarray(f)).complex).ravel()


def phase_error_deg(a, b):
    return float(np.degrees(np.angle(a / b)))


def gain_error_db(a, b):
    return float(20 * np.log10(abs(a / b)))


# the analytic describing function of a continuous rate limiter, lambda = A w / S
def _leave_and_catch(lam):
    """Phases where the output leaves the sine (slope reaches the limit after the
    crest) and where the ramp at slope -1/lambda (per radian, normalised) meets it again."""
    leave = math.pi - math.acos(1.0 / lam)

    def gap(th):
        return math.sin(th) - (math.sin(leave) - (th - leave) / lam)

    # the sine falls faster than the ramp until its slope is -1/lambda again at
    # 2 pi - leave, then slower: the meeting point lies in [2 pi - leave, leave + pi]
    lo, hi = 2 * math.pi - leave, leave + math.pi
    if gap(hi) <= 0:
        return leave, hi
    return leave, brentq(gap, lo, hi, xtol=1e-14)


def rate_limiter_df(lam, n=200001):
    """First harmonic over A of the limiter's steady output, by quadrature of its exact waveform."""
    if lam <= 1.0:
        return 1.0 + 0j
    onset = math.sqrt(1 + math.pi**2 / 4)
    phi = np.linspace(0.0, 2 * np.pi, n)
    if lam >= onset:   # triangle of amplitude pi/(2 lambda), crests on the sine
        crest = math.pi - math.asin(math.pi / (2 * lam))
        s = (phi - crest) % (2 * np.pi)
        y = np.where(s < np.pi, math.pi / (2 * lam) - s / lam, -math.pi / (2 * lam) + (s - np.pi) / lam)
    else:
        leave, catch = _leave_and_catch(lam)
        s = (phi - leave) % (2 * np.pi)
        half = s >= np.pi
        s1 = s - np.pi * half
        base = np.where(s1 < catch - leave, math.sin(leave) - s1 / lam, np.sin(s1 + leave))
        y = np.where(half, -base, base)
    b1 = np.trapezoid(y * np.sin(phi), phi) / np.pi
    a1 = np.trapezoid(y * np.cos(phi), phi) / np.pi
    return complex(b1, a1)


def tracking_fraction(lam):
    """Fraction of each half-period the limiter's output rides on the sine."""
    if lam <= 1.0:
        return 1.0
    if lam >= math.sqrt(1 + math.pi**2 / 4):
        return 0.0
    leave, catch = _leave_and_catch(lam)
    return (leave + math.pi - catch) / math.pi


def test_analytic_describing_function_reference_values():
    # the facts docs/physics.md section 5 states about the paper's rate limiter
    onset = math.sqrt(1 + math.pi**2 / 4)
    assert onset == pytest.approx(1.862, abs=5e-4)
    assert tracking_fraction(onset * (1 - 1e-7)) < 1e-3
    assert abs(rate_limiter_df(1.614)) == pytest.approx(0.786, abs=5e-4)
    assert abs(rate_limiter_df(1.80)) == pytest.approx(1 / math.sqrt(2), abs=2e-3)
    assert abs(rate_limiter_df(2.5)) == pytest.approx(4 / (math.pi * 2.5), rel=1e-6)


# ---------------------------------------------------------------------------
# small signal against python-control
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("p", [PAPER, PAPER_AS_PRINTED], ids=["paper", "paper-as-printed"])
@pytest.mark.parametrize("mode", ["smooth", "pwm"])
def test_small_signal_matches_linearised_model(mode, p):
    result = fr.sweep(p, amplitudes=(SMALL_FRAC,), freqs_hz=SMALL_FREQS_HZ, mode=mode, progress=False)
    amplitude = SMALL_FRAC * p.full_stroke
    assert result.slips.sum() == 0
    continuous = continuous_chain(p, result.frequency_hz)
    for i, f in enumerate(result.frequency_hz):
        sim = result.response[i]
        for coupling, tol_db, tol_deg in ((False, 0.5, 3.0), (True, 0.15, 1.5)):
            model = linear_response(p, amplitude, f, mode, coupling)
            assert abs(gain_error_db(sim, model)) <= tol_db, (mode, f, coupling, gain_error_db(sim, model))
            assert abs(phase_error_deg(sim, model)) <= tol_deg, (mode, f, coupling, phase_error_deg(sim, model))
        if mode == "smooth":
            # what the continuous Eq. 14 misses is the controller's hold: half a sample of delay
            hold_deg = -math.degrees(math.pi * f * p.T)
            assert phase_error_deg(sim, continuous[i]) == pytest.approx(hold_deg, abs=3.0)
    # ... which at 500 Hz is 45 deg: the continuous chain alone is far off
    assert phase_error_deg(result.response[-1], continuous[-1]) < -40
    # the static gain is the servo-screw lead (less ~0.1 % for the centring spring k_a)
    if mode == "smooth":
        assert result.gain_db[0] == pytest.approx(0.0, abs=0.02)


def test_pwm_static_gain_is_the_duty_averaged_torque_interpolation():
    """Near a step position the PWM duty d moves the field by a full step Z dtheta =
    45 deg electrical, so the mean torque grows as d sin(Z dtheta), not d Z dtheta:
    input gain sin(Z dtheta)/(Z dtheta) = 0.900, partly offset by the stiffness lost
    while the field is on the far step (duty-weighted, describing function 8/(3 pi))."""
    p = PAPER
    result = fr.sweep(p, amplitudes=(0.005, SMALL_FRAC), freqs_hz=(5.0,), mode="pwm", progress=False)
    zd = p.Z * p.dtheta
    for i, frac in enumerate(result.amplitude_frac):
        duty_peak = frac * p.full_stroke / p.dtheta
        gain = math.sin(zd) / zd / (1 - (1 - math.cos(zd)) * 8 / (3 * math.pi) * duty_peak)
        static_gain_db = 20 * math.log10(gain)
        assert result.gain_db[i] == pytest.approx(static_gain_db, abs=0.06)
        assert result.gain_db[i] < -0.5     # a real deficit, not the 0 dB of the linear chain


# ---------------------------------------------------------------------------
# the rate limiter's describing function
# ---------------------------------------------------------------------------
FAST = PAPER.replace(T=PAPER.T / 40, theta_v=PAPER.theta_v / 40)   # same rate limit, 40x finer sampling
FAST_DT = FAST.T / 2


def test_rate_limiter_describing_function_matches_analytic():
    rate = FAST.theta_v / FAST.T
    amplitude = FAST.full_stroke
    lambdas = np.array([0.5, 0.9, 1.2, 1.5, 1.7, 1.8, 1.9, 2.2, 2.6, 3.0])
    freqs = lambdas * rate / (2 * math.pi * amplitude)
    result = fr.sweep(FAST, amplitudes=(1.0,), freqs_hz=freqs, mode="smooth", dt=FAST_DT, progress=False)
    lam_used = 2 * math.pi * result.frequency_hz * amplitude / rate
    for lam, n_sim in zip(lam_used, result.parts["command"]):
        n_ref = rate_limiter_df(lam)
        assert abs(n_sim) == pytest.approx(abs(n_ref), rel=0.01), (lam, abs(n_sim), abs(n_ref))
        # the held command lags by the hold's half sample on top of the limiter
        hold_deg = -math.degrees(math.pi * lam * rate / (2 * math.pi * amplitude) * FAST.T)
        assert phase_error_deg(n_sim, n_ref) == pytest.approx(hold_deg, abs=1.0), lam


def test_pure_triangle_starts_at_sqrt_1_plus_pi2_over_4():
    """Below lambda* = sqrt(1 + pi^2/4) = 1.862 the limiter still rides the sine for a
    part of each half-period (the paper says it is a pure triangle from 1.614)."""
    rate = FAST.theta_v / FAST.T
    amplitude = FAST.full_stroke
    lambdas = (1.5, 1.70, 1.80, 1.90, 2.2)
    runs = []
    for lam in lambdas:
        f = lam * rate / (2 * math.pi * amplitude)
        runs.append(Run(Sine(amplitude, f), 8.0 / f, FAST, mode="smooth", dt=FAST_DT))
    for lam, r in zip(lambdas, simulate_batch(runs, nthread=2)):
        f = r.run.command.frequency
        per_sample = int(round(FAST.T / r.dt))
        samples = r.command_angle[::per_sample]
        steps = np.abs(np.diff(samples))
        k0 = int(round(3.0 / (f * FAST.T)))                   # steady state after 3 periods
        half_periods = 8
        k1 = k0 + int(round(half_periods / (2 * f * FAST.T)))
        riding = int(np.sum(steps[k0:k1] < FAST.theta_v * (1 - 1e-9)))
        per_half = riding / half_periods
        expected = tracking_fraction(lam) / (2 * f * FAST.T)   # samples on the sine per half-period
        if lam < math.sqrt(1 + math.pi**2 / 4):
            assert per_half >= 3, (lam, per_half)
            assert per_half == pytest.approx(expected, abs=2.0), (lam, per_half, expected)
        else:
            assert per_half <= 1.0, (lam, per_half)              # only the catch-up sample


# ---------------------------------------------------------------------------
# the valve experiment and the bandwidths
# ---------------------------------------------------------------------------
def test_valve_experiment_corner_is_one_over_2_pi_tau_v():
    p = PAPER
    corner = 1.0 / (2 * math.pi * valve_time_constant(p))
    result = fr.sweep(p, amplitudes=(SMALL_FRAC,), freqs_hz=np.geomspace(100, 320, 9),
                      experiment="valve", progress=False)
    f3, _ = fr.bandwidth(result, SMALL_FRAC)
    assert f3 == pytest.approx(corner, rel=0.03)
    idx = result.indices(SMALL_FRAC)
    f45 = fr.first_crossing_log(result.frequency_hz[idx], result.phase_deg[idx], -45.0)
    assert f45 == pytest.approx(corner, rel=0.03)
    assert list(result.parts) == ["valve"]


@pytest.fixture(scope="module")
def default_sweep():
    return fr.sweep(progress=False)


def test_default_sweep_shape_and_no_slips(default_sweep):
    r = default_sweep
    assert len(r.frequency_hz) == 4 * 30
    assert r.amplitudes == (0.1, 0.25, 0.5, 1.0)
    assert r.frequency_hz.max() < 0.5 / PAPER.T
    assert np.all(np.abs(r.frequency_hz / r.requested_hz - 1) <= 1 / 80)
    assert r.slips.sum() == 0          # the tabulated rate limit keeps the stepper in step
    # the parts multiply back to the whole valve
    prod = r.parts["field"] * r.parts["stepper"] * r.parts["valve"]
    assert np.allclose(prod, r.response, rtol=1e-9)
    assert np.all(r.distortion >= 0) and np.all(np.isfinite(r.distortion))


def test_bandwidth_falls_with_amplitude_and_matches_corrected_theory(default_sweep):
    from valve2d.sim import theory

    f3 = [fr.bandwidth(default_sweep, a)[0] for a in default_sweep.amplitudes]
    assert all(np.isfinite(f3))
    assert all(a > b for a, b in zip(f3, f3[1:])), f3
    for a in (0.25, 1.0):
        predicted = theory.predicted_bandwidth(PAPER, a, "corrected")[0]
        assert fr.bandwidth(default_sweep, a)[0] == pytest.approx(predicted, rel=0.10), a


def test_csv_and_plots(default_sweep, tmp_path):
    path = fr.write_csv(default_sweep, tmp_path / "bode.csv")
    header = path.read_text().splitlines()[0].split(",")
    for col in ("frequency_hz", "amplitude_frac", "gain_db", "phase_deg", "distortion", "slips",
                "command_gain_db", "field_phase_deg", "stepper_gain_db", "valve_phase_deg"):
        assert col in header
    data = np.genfromtxt(path, delimiter=",", names=True)
    assert len(data) == 120
    assert np.allclose(data["gain_db"], default_sweep.gain_db, atol=1e-6)
    assert fr.plot_bode(default_sweep, tmp_path / "bode.png").stat().st_size > 10000
    assert fr.plot_bandwidth(default_sweep, tmp_path / "bw.png").stat().st_size > 10000


# ---------------------------------------------------------------------------
# CLI and bad input
# ---------------------------------------------------------------------------
def error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("valve2d: error: ")
    return err[0]


def test_cli_bode_writes_outputs_and_prints_table(tmp_path, capsys):
    out = tmp_path / "bode"
    assert main(["bode", "--amplitudes", "0.25", "--freqs", "50:300:4", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "| 25 |" in text and "f_-3dB" in text
    for name in ("bode.csv", "bode.png", "bandwidth.png"):
        assert (out / name).stat().st_size > 0


@pytest.mark.parametrize("args, message", [
    (["--amplitudes", "0.1,abc"], r"--amplitudes: 'abc' is not a number"),
    (["--amplitudes", "0,0.5"], r"--amplitudes: amplitude = 0 must be a fraction of the full stroke in \(0, 1\]"),
    (["--amplitudes", "1.5"], r"amplitude = 1.5 is 1.5 x the full stroke N_0\*dtheta = 0.1257 rad \(7.2 deg\)"),
    (["--amplitudes=-0.2"], r"amplitude = -0.2 must be a fraction"),
    (["--amplitudes", ","], r"--amplitudes: empty sweep"),
    (["--freqs", "5:100"], r"--freqs expects F0:F1:N"),
    (["--freqs", "5:100:0"], r"--freqs: empty sweep \(N = 0 points\)"),
    (["--freqs", "5:100:x"], r"N must be a whole number"),
    (["--freqs=-5:100:3"], r"F0 = -5.0 Hz must be positive"),
    (["--freqs", "0:100:3"], r"F0 = 0.0 Hz must be positive"),
    (["--freqs", "5:1000:3"], r"F1 = 1000 Hz is at or beyond the controller's Nyquist limit 1/\(2T\) = 1000 Hz"),
    (["--freqs", "5:1500:3"], r"F1 = 1500 Hz is at or beyond"),
    (["--dt", "3e-5"], r"--dt = 3e-05 s must divide the controller's sample period"),
])
def test_cli_bode_bad_input_is_one_line(args, message, tmp_path, capsys):
    assert main(["bode", *args, "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    line = error_line(capsys)
    assert re.search(message, line), line


def test_cli_bode_unwritable_output(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["bode", "--amplitudes", "0.25", "--freqs", "50:60:2", "--out", str(blocker / "sub")]) == 2
    assert "sub: cannot create it (Not a directory)" in error_line(capsys)


@pytest.mark.parametrize("kwargs, message", [
    (dict(amplitudes=()), "empty sweep: no amplitudes given"),
    (dict(freqs_hz=()), "empty sweep: no frequencies given"),
    (dict(amplitudes=("abc",)), "amplitude 'abc' is not a number"),
    (dict(amplitudes=(float("nan"),)), r"amplitude = nan must be a fraction"),
    (dict(freqs_hz=(1000.0,)), r"frequency = 1000 Hz is at or beyond the controller's Nyquist limit"),
    (dict(freqs_hz=(-1.0,)), r"frequency = -1.0 Hz must be positive"),
    (dict(experiment="rig"), r"unknown experiment 'rig'"),
])
def test_sweep_bad_input(kwargs, message):
    with pytest.raises(Valve2dError, match=message):
        fr.sweep(progress=False, **kwargs)


def test_bandwidth_of_missing_amplitude(default_sweep):
    with pytest.raises(Valve2dError, match=r"amplitude 0.3 is not in the sweep \(amplitudes: 0.1, 0.25, 0.5, 1\)"):
        fr.bandwidth(default_sweep, 0.3)
