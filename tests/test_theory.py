"""The paper's linear theory and the rate limiter's describing function.

Independent truths: a brute-force time-domain rate limiter (numpy only) with a
first-harmonic FFT, closed forms (triangle regime, zero-order hold), the
numbers docs/physics.md section 5 quotes, and python-control's own pole/DC-gain
computations of the models.
"""
import math

import control
import numpy as np
import pytest

from valve2d.sim import describing_function as df
from valve2d.sim import laws, theory
from valve2d.sim.errors import Valve2dError
from valve2d.sim.parameters import PAPER, PAPER_AS_PRINTED


# ---- independent oracles ------------------------------------------------------------
def brute_force_continuous_df(lam: float, samples: int = 20000, periods: int = 6) -> complex:
    """Continuous rate limiter (slope 1) driven by lam*sin(t), integrated with a
    step of 2 pi/samples (the limiter moves by at most that per step), first
    harmonic of the last period by FFT."""
    h = 2 * math.pi / samples
    t = np.arange(periods * samples + 1) * h
    u = lam * np.sin(t)
    y = np.empty_like(u)
    out = 0.0
    for i, ui in enumerate(u.tolist()):
        d = ui - out
        out += h if d > h else (-h if d < -h else d)
        y[i] = out
    last = y[-samples - 1:-1]
    c = np.fft.rfft(last)[1] * 2 / samples        # y ~ Re(c e^{j t}) = Re(c) cos - Im(c) sin
    # input lam sin t has phasor -j lam; N = c / (-j lam)
    return c / (-1j * lam)


def brute_force_discrete_df(amplitude, f, T, theta_v, periods=40, transient=3, fine=200):
    """Sampled rate limiter with a zero-order hold, the held signal evaluated on a
    fine grid (fine points per sample) and its first harmonic over whole input
    periods by least squares."""
    n = int(math.ceil((transient + periods) / (f * T))) + 2
    tk = np.arange(n) * T
    c = np.empty(n)
    prev = 0.0
    for k, uk in enumerate(amplitude * np.sin(2 * np.pi * f * tk)):
        prev += min(max(uk - prev, -theta_v), theta_v)
        c[k] = prev
    t0, t1 = transient / f, (transient + periods) / f
    m = int(round((t1 - t0) / T * fine))
    t = t0 + (np.arange(m) + 0.5) * (t1 - t0) / m      # midpoint rule
    y = c[np.floor(t / T + 1e-12).astype(int)]
    w = 2 * np.pi * f
    b1 = 2 * np.mean(y * np.sin(w * t))
    a1 = 2 * np.mean(y * np.cos(w * t))
    return complex(b1, a1) / amplitude


# ---- the continuous describing function -----------------------------------------------
@pytest.mark.parametrize("lam", [0.5, 1.0, 1.2, 1.5, 1.614, 1.8, 1.86, 1.87, 2.5, 5.0])
def test_continuous_df_matches_time_domain(lam):
    exact = df.rate_limiter_df(lam)
    brute = brute_force_continuous_df(lam)
    assert abs(exact - brute) < 1e-3


def test_physics_md_values():
    assert round(df.TRIANGLE_ONSET_LAMBDA, 3) == 1.862
    assert math.isclose(df.TRIANGLE_ONSET_LAMBDA, math.sqrt(1 + math.pi**2 / 4))
    assert round(abs(df.rate_limiter_df(1.614)), 3) == 0.786
    assert round(df.lambda_at_gain(1 / math.sqrt(2)), 2) == 1.80
    assert round(df.first_order_constant(1.614, 0.701), 3) == 0.630


def test_triangle_regime_closed_form_and_continuity():
    for lam in (1.9, 2.5, 10.0):
        n = df.rate_limiter_df(lam)
        assert math.isclose(abs(n), 4 / (math.pi * lam), rel_tol=1e-12)
        assert math.isclose(np.angle(n), -math.acos(math.pi / (2 * lam)), rel_tol=1e-12)
    eps = 1e-9
    below = df.rate_limiter_df(df.TRIANGLE_ONSET_LAMBDA - eps)
    above = df.rate_limiter_df(df.TRIANGLE_ONSET_LAMBDA + eps)
    assert abs(below - above) < 1e-6
    assert df.rate_limiter_df(1.0) == 1.0
    assert abs(df.rate_limiter_df(1.0 + 1e-6) - 1.0) < 1e-6


def test_gain_falls_monotonically():
    g = np.abs(df.rate_limiter_df(np.linspace(1.0, 6.0, 500)))
    assert np.all(np.diff(g) < 0)


def test_python_control_numeric_df_of_the_nonlinearity():
    """control.describing_function on the stateful sampled limiter (warmed up to its
    periodic state) agrees with the analytic method the class provides."""
    n = 4000
    for lam in (1.3, 1.7, 2.5):
        nl = df.RateLimiterNonlinearity(max_rate=2.0, frequency_hz=5.0, samples_per_period=n)
        amplitude = lam * nl.max_rate / nl.omega
        theta = np.arange(5 * n) * 2 * math.pi / n
        for x in amplitude * np.sin(theta):
            nl(x)
        numeric = np.ravel(control.describing_function(nl, amplitude, num_points=n, try_method=False))[0]
        analytic = np.ravel(control.describing_function(nl, amplitude))[0]
        assert analytic == df.rate_limiter_df(lam)
        assert abs(numeric - analytic) < 2e-3


def test_bad_lambda_is_a_user_error():
    with pytest.raises(Valve2dError, match="lambda = -1"):
        df.rate_limiter_df(-1.0)
    with pytest.raises(Valve2dError, match=r"gain = 1.5 must lie in \(0, 1\)"):
        df.lambda_at_gain(1.5)


# ---- the per-sample describing function ----------------------------------------------
@pytest.mark.parametrize("frac,f", [(0.25, 100.0), (0.25, 210.0), (0.25, 290.0), (1.0, 60.0), (1.0, 150.0)])
def test_discrete_df_matches_brute_force(frac, f):
    p = PAPER
    amp = frac * p.full_stroke
    ours = df.discrete_rate_limiter_df(amp, f, p.T, p.theta_v, periods=40)
    brute = brute_force_discrete_df(amp, f, p.T, p.theta_v, periods=40)
    assert abs(ours - brute) < 2e-3


def test_discrete_df_is_the_hold_below_the_rate_limit():
    p = PAPER
    amp = 0.02 * p.full_stroke
    for f in (50.0, 300.0, 700.0):
        assert df.lambda_parameter(amp, f, p.T, p.theta_v) < 1
        # 210 periods: whole multiples of the sample pattern's period (f T = 1/40, 3/20, 7/20)
        n = df.discrete_rate_limiter_df(amp, f, p.T, p.theta_v, periods=210)
        assert abs(n - df.zero_order_hold_df(f, p.T)) < 1e-9


def test_discrete_df_rejects_frequency_beyond_nyquist():
    with pytest.raises(Valve2dError, match="1000 Hz"):
        df.discrete_rate_limiter_df(0.01, 1200.0, PAPER.T, PAPER.theta_v)


# ---- the blocks ------------------------------------------------------------------------
def test_crescent_coefficient_range_and_meaning():
    assert abs(theory.crescent_coefficient(1e-7) - 2 / 3) < 1e-5
    assert math.isclose(theory.crescent_coefficient(1.0), math.pi / 4, rel_tol=1e-12)
    h = np.array([0.03e-3, 0.06e-3, 0.11e-3, 0.6e-3])
    k = theory.crescent_coefficient(h / PAPER.r_d)
    np.testing.assert_allclose(k * h * laws.crescent_chord(h, PAPER.r_d), laws.crescent_area(h, PAPER.r_d),
                               rtol=1e-10)


def test_stepper_constants():
    assert round(theory.stepper_natural_frequency(PAPER) / (2 * math.pi)) == 390
    assert round(theory.stepper_natural_frequency(PAPER_AS_PRINTED) / (2 * math.pi)) == 123
    assert round(theory.stepper_damping_ratio(PAPER), 2) == 0.35
    assert round(theory.slew_limit(PAPER)) == 70


def test_corrected_linear_model_poles_and_dc_gain():
    p = PAPER
    sys = theory.corrected_linear_model(p)
    assert math.isclose(control.dcgain(sys), 1.0, rel_tol=1e-12)
    poles = sorted(control.poles(sys), key=abs)
    w_m, xi = theory.stepper_natural_frequency(p), theory.stepper_damping_ratio(p)
    tau_v = laws.valve_time_constant(p)
    real = [q for q in poles if abs(q.imag) < 1e-9]
    pair = [q for q in poles if q.imag > 0]
    assert len(real) == 1 and math.isclose(real[0].real, -1 / tau_v, rel_tol=1e-9)
    assert len(pair) == 1
    assert math.isclose(abs(pair[0]), w_m, rel_tol=1e-9)
    assert math.isclose(-pair[0].real / abs(pair[0]), xi, rel_tol=1e-9)


def test_printed_model_poles():
    p = PAPER
    sys = theory.printed_model(p, 0.25)
    assert math.isclose(control.dcgain(sys), 1.0, rel_tol=1e-12)
    real = sorted(q.real for q in control.poles(sys) if abs(q.imag) < 1e-9)
    tau_s = 3.88 * p.T * 0.25 * p.full_stroke / p.theta_v
    expected = sorted([-1 / tau_s, -1 / theory.valve_time_constant_printed(p)])
    np.testing.assert_allclose(real, expected, rtol=1e-9)


def test_eq2_as_printed_is_imaginary_and_its_repair_differs_from_first_principles():
    for h0, delta in ((0.03e-3, 4.3e-6), (0.06e-3, 3.9e-6), (0.11e-3, 5.1e-6)):
        p = PAPER.replace(h0=h0, delta=delta)
        assert theory.eq2_radicand(p, as_printed=True) < 0
        tau = theory.valve_time_constant_eq2(p, as_printed=True)
        assert isinstance(tau, complex) and tau.real == 0
        printed = theory.valve_time_constant_printed(p)
        first = laws.valve_time_constant(p)
        k = theory.crescent_coefficient(h0 / p.r_d)
        chord_sq = 2 * p.r_d * h0 - h0**2
        # 8 K_lambda (with delta^2) where the derivation has 4: tau ratio
        expected = 4 * math.sqrt(chord_sq) / (8 * k * math.sqrt(chord_sq + delta**2))
        assert math.isclose(printed / first, expected, rel_tol=1e-9)
        assert 0.7 < printed / first < 0.76


def test_low_frequency_response_is_unity():
    for version in theory.VERSIONS:
        h = theory.predicted_response(PAPER, 0.25, [0.1], version)
        assert abs(h[0] - 1) < 0.005


def test_corrected_bandwidths_physics_md():
    """The issue expects roughly 220 Hz and 69 Hz from the corrected theory."""
    f25, _ = theory.predicted_bandwidth(PAPER, 0.25, "corrected")
    f100, _ = theory.predicted_bandwidth(PAPER, 1.0, "corrected")
    assert 215 < f25 < 235
    assert 66 < f100 < 72
    d25, _ = theory.predicted_bandwidth(PAPER, 0.25, "corrected-discrete")
    assert abs(d25 - f25) < 10
    # the 100 % bandwidth stays under the rate-limit ceiling
    ceiling = theory.rate_limit_ceiling_deg_hz(PAPER)
    assert round(ceiling) == 516
    assert f100 < ceiling / math.degrees(PAPER.full_stroke)


def test_printed_theory_is_far_off():
    """Eq. 13's 3.88 puts the rate-limit corner near lambda = 1/3.88: tens of Hz."""
    f25, _ = theory.predicted_bandwidth(PAPER, 0.25, "printed")
    f100, _ = theory.predicted_bandwidth(PAPER, 1.0, "printed")
    assert 30 < f25 < 50
    assert 5 < f100 < 15


def test_bandwidth_is_where_gain_crosses():
    f3, f90 = theory.predicted_bandwidth(PAPER, 0.25, "corrected")
    h = theory.predicted_response(PAPER, 0.25, [f3, f90], "corrected")
    assert math.isclose(abs(h[0]), 1 / math.sqrt(2), rel_tol=1e-6)
    assert math.isclose(np.degrees(np.angle(h[1])), -90.0, abs_tol=1e-4)


def test_sampled_form_subtracts_the_first_image():
    """Paper section 5: G(jw) - G(j(w + 2 pi/T)), the image evaluated directly on the TF."""
    f = np.array([50.0, 200.0])
    p = PAPER
    plain = theory.predicted_response(p, 0.25, f, "corrected")
    sampled = theory.predicted_response(p, 0.25, f, "corrected", sampled=True)
    n = df.rate_limiter_df(df.lambda_parameter(0.25 * p.full_stroke, f, p.T, p.theta_v))
    sys = theory.corrected_linear_model(p)
    image = np.array([sys(2j * np.pi * (fi + 1 / p.T)) for fi in f])
    np.testing.assert_allclose(plain - sampled, n * image, rtol=1e-9, atol=1e-15)
    assert np.all(np.abs(image) < 0.02)


def test_parameter_for_bandwidth_round_trip():
    tau = theory.parameter_for_bandwidth(PAPER, 0.25, 260.0, "tau_v")
    f3, _ = theory.predicted_bandwidth(PAPER, 0.25, "corrected", tau_v=tau)
    assert math.isclose(f3, 260.0, rel_tol=1e-4)
    theta_v = theory.parameter_for_bandwidth(PAPER, 1.0, 81.0, "theta_v")
    f3, _ = theory.predicted_bandwidth(PAPER.replace(theta_v=theta_v), 1.0, "corrected")
    assert math.isclose(f3, 81.0, rel_tol=1e-4)


def test_errors_are_one_line_user_errors():
    with pytest.raises(Valve2dError, match="unknown theory version 'exact'"):
        theory.predicted_response(PAPER, 0.25, [10.0], "exact")
    with pytest.raises(Valve2dError, match=r"amplitude = 1.5 must be a fraction of full stroke"):
        theory.predicted_response(PAPER, 1.5, [10.0])
    with pytest.raises(Valve2dError, match="frequencies must be positive"):
        theory.predicted_response(PAPER, 0.25, [0.0])
