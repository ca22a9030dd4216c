"""Describing function of the controller's rate limiter (paper section 4, Fig. 10-11).

The controller moves its command by at most theta_v per sample T, a slope limit
S = theta_v / T. Driven by u = A sin(w t), the limiter's behaviour depends on
one number, the paper's non-dimensional frequency

    lambda = A w / S = 2 pi f A T / theta_v

Continuous limiter (the paper's analysis), output y(t), y' = clip(..., -S, S):

* lambda <= 1: the input's slope never exceeds S, y = u, N = 1.
* 1 < lambda < sqrt(1 + pi^2/4): y leaves the sine where its slope reaches -S
  (phase theta_a = pi - acos(1/lambda), just after the crest), ramps down at -S
  and rejoins the sine at the catch-up phase theta_b, the root of

      sin(theta_b) = sin(theta_a) - (theta_b - theta_a) / lambda

  in [2 pi - theta_a, theta_a + pi]; the other half-wave is antisymmetric.
  The first harmonic is integrated in closed form over the sine and ramp pieces.
* lambda >= sqrt(1 + pi^2/4) = 1.862: the ramp no longer meets the sine; y is a
  triangle of amplitude pi S / (2 w) (normalised: pi / (2 lambda)) whose crests
  lie on the sine, so

      |N| = 8/pi^2 * pi/(2 lambda) = 4 / (pi lambda),
      arg N = -acos(pi / (2 lambda)).

  The onset is where the ramp from theta_a reaches the sine exactly half a
  period later: 2 sin(theta_a) = pi / lambda, i.e. 4 (lambda^2 - 1) = pi^2.

The paper (section 4) puts the onset at lambda = 1.614 with gain 0.701 there;
the exact values are 1.862 and, at 1.614, 0.786 (docs/physics.md section 5).

The discrete (per-sample) limiter is the controller itself
(`RateLimitedMicrostepper`): it samples u(t_k), steps by at most theta_v and
holds the result (smooth mode, a zero-order hold) or PWMs between adjacent
steps (pwm mode). Its describing function at (A, f, T, theta_v) is the first
harmonic of that piecewise-constant field, integrated exactly over whole input
periods after the transient.
"""
from __future__ import annotations

import math

import numpy as np
from control import DescribingFunctionNonlinearity
from scipy.optimize import brentq

from valve2d.controllers.microstepping import RateLimitedMicrostepper

from .errors import Valve2dError

__all__ = ["TRIANGLE_ONSET_LAMBDA", "PAPER_TRIANGLE_ONSET_LAMBDA", "PAPER_GAIN_AT_ONSET",
           "lambda_parameter", "rate_limiter_df", "lambda_at_gain",
           "first_order_constant", "RateLimiterNonlinearity", "discrete_rate_limiter_df", "zero_order_hold_df"]

#: lambda at which the output becomes a pure triangle: sqrt(1 + pi^2/4) = 1.862
TRIANGLE_ONSET_LAMBDA = math.sqrt(1.0 + math.pi**2 / 4.0)
#: the paper's values (section 4, Eq. 13), quoted for comparison only
PAPER_TRIANGLE_ONSET_LAMBDA = 1.614
PAPER_GAIN_AT_ONSET = 0.701


def lambda_parameter(amplitude: float, frequency_hz: float, T: float, theta_v: float) -> float:
    """lambda = 2 pi f A T / theta_v (paper section 4): input slope over rate limit."""
    return 2.0 * math.pi * frequency_hz * amplitude * T / theta_v


def _catch_up_phase(lam: float) -> tuple[float, float]:
    """(theta_a, theta_b): where the output leaves the sine and where it rejoins it."""
    theta_a = math.pi - math.acos(1.0 / lam)
    s_a = math.sin(theta_a)

    def gap(th):  # sine minus ramp: negative while the ramp is above the sine
        return math.sin(th) - s_a + (th - theta_a) / lam

    lo, hi = 2.0 * math.pi - theta_a, theta_a + math.pi
    if gap(hi) <= 0.0:  # only at the triangle onset (round-off)
        return theta_a, hi
    return theta_a, brentq(gap, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)


def _continuous_df_scalar(lam: float) -> complex:
    if not (lam >= 0.0 and math.isfinite(lam)):
        raise Valve2dError(f"lambda = {lam} must be a finite non-negative number")
    if lam <= 1.0:
        return 1.0 + 0.0j
    if lam >= TRIANGLE_ONSET_LAMBDA:
        return (4.0 / (math.pi * lam)) * complex(math.cos(-math.acos(math.pi / (2 * lam))),
                                                 math.sin(-math.acos(math.pi / (2 * lam))))
    theta_a, theta_b = _catch_up_phase(lam)
    # ramp y = c0 + c1 theta on [theta_a, theta_b], sine on [theta_b, theta_a + pi]
    c0, c1 = math.sin(theta_a) + theta_a / lam, -1.0 / lam

    def ramp_sin(t):  # integral of (c0 + c1 t) sin t
        return -c0 * math.cos(t) + c1 * (math.sin(t) - t * math.cos(t))

    def ramp_cos(t):  # integral of (c0 + c1 t) cos t
        return c0 * math.sin(t) + c1 * (math.cos(t) + t * math.sin(t))

    def sine_sin(t):  # integral of sin^2
        return 0.5 * t - 0.25 * math.sin(2 * t)

    def sine_cos(t):  # integral of sin cos
        return 0.5 * math.sin(t) ** 2

    end = theta_a + math.pi
    b1 = ramp_sin(theta_b) - ramp_sin(theta_a) + sine_sin(end) - sine_sin(theta_b)
    a1 = ramp_cos(theta_b) - ramp_cos(theta_a) + sine_cos(end) - sine_cos(theta_b)
    # half-wave antisymmetry: the full period is twice one half-period
    return (2.0 / math.pi) * complex(b1, a1)


def rate_limiter_df(lam):
    """Exact describing function N(lambda) of the continuous rate limiter.

    Parameters
    ----------
    lam : float or array_like
        lambda = A w / S (paper: 2 pi f A T / theta_v), non-negative.

    Returns
    -------
    complex or ndarray of complex
        First harmonic of the output over A, for the input A sin(w t); its
        argument is the phase (negative: the output lags).

    Examples
    --------
    >>> round(abs(rate_limiter_df(1.614)), 3)
    0.786
    """
    if np.ndim(lam) == 0:
        return _continuous_df_scalar(float(lam))
    return np.vectorize(_continuous_df_scalar, otypes=[complex])(np.asarray(lam, dtype=float))


def lambda_at_gain(gain: float) -> float:
    """The lambda at which |N(lambda)| = gain (0 < gain < 1); |N| falls monotonically."""
    if not 0.0 < gain < 1.0:
        raise Valve2dError(f"gain = {gain} must lie in (0, 1)")
    hi = 2.0
    while abs(rate_limiter_df(hi)) > gain:
        hi *= 2.0
    return brentq(lambda x: abs(rate_limiter_df(x)) - gain, 1.0, hi, xtol=1e-13)


def first_order_constant(lam: float, gain: float) -> float:
    """The constant c of Eq. 13, tau = c T A / theta_v, for which the first-order
    lag 1/(tau s + 1) of Eq. 12 has the gain `gain` at the non-dimensional
    frequency `lam`: w tau = sqrt(1/gain^2 - 1) and w = lam theta_v / (A T), so
    c = sqrt(1/gain^2 - 1) / lam."""
    return math.sqrt(1.0 / gain**2 - 1.0) / lam


class RateLimiterNonlinearity(DescribingFunctionNonlinearity):
    """A rate limiter at one input frequency, for python-control's `describing_function`.

    The rate limiter has memory, so its describing function depends on the
    amplitude A and the frequency w through lambda = A w / S.
    `describing_function(A)` is the exact continuous N(A w / S).  Calling the
    object steps a sampled limiter by one of `samples_per_period` samples per
    input period (at most S * 2 pi / (w * samples_per_period) per call), so
    that `control.describing_function(F, A, num_points=samples_per_period,
    try_method=False)` computes the same thing numerically (the discrete
    limiter without a hold, which tends to the continuous one).

    Parameters
    ----------
    max_rate : float
        Slope limit S [rad/s] (theta_v / T).
    frequency_hz : float
        Input frequency f [Hz].
    samples_per_period : int
        Calls per input period for the stateful `__call__`.
    """

    def __init__(self, max_rate: float, frequency_hz: float, samples_per_period: int = 100):
        super().__init__()
        if not (max_rate > 0 and frequency_hz > 0 and samples_per_period >= 4):
            raise Valve2dError("rate limiter needs max_rate > 0, frequency_hz > 0, samples_per_period >= 4")
        self.max_rate = float(max_rate)
        self.omega = 2.0 * math.pi * float(frequency_hz)
        self.max_step = self.max_rate * (2.0 * math.pi / self.omega) / samples_per_period
        self.output = 0.0

    def __call__(self, x):
        self.output += min(max(float(x) - self.output, -self.max_step), self.max_step)
        return self.output

    def describing_function(self, A):
        return rate_limiter_df(A * self.omega / self.max_rate)

    def _isstatic(self):
        return False


def _first_harmonic(bp: np.ndarray, values: np.ndarray, omega: float, t0: float, t1: float) -> complex:
    """(b1 + j a1) of a piecewise-constant signal (values[j] on [bp[j], bp[j+1]))
    over [t0, t1], integrated exactly: b1 = 2/(t1-t0) int y sin(w t), a1 likewise
    with cos."""
    lo = np.clip(bp[:-1], t0, t1)
    hi = np.clip(bp[1:], t0, t1)
    v = values[:-1]
    b1 = np.sum(v * (np.cos(omega * lo) - np.cos(omega * hi))) / omega
    a1 = np.sum(v * (np.sin(omega * hi) - np.sin(omega * lo))) / omega
    return 2.0 / (t1 - t0) * complex(b1, a1)


def discrete_rate_limiter_df(amplitude: float, frequency_hz: float, T: float, theta_v: float,
                             mode: str = "smooth", dtheta: float | None = None,
                             periods: int | None = None, transient_periods: int = 3) -> complex:
    """Describing function of the sampled rate limiter with its hold, as the
    controller realises it (docs/physics.md section 4).

    The command u = A sin(2 pi f t) is sampled at t_k = k T; the controller's
    `rate_limited_command` steps by at most theta_v; the field is held over each
    sample (`smooth`, a zero-order hold) or PWMed between adjacent steps of
    `dtheta` (`pwm`). The first harmonic of that field, integrated exactly
    over whole input periods after `transient_periods`, over A.

    Below the rate limit this is the zero-order hold, sin(w T/2)/(w T/2)
    exp(-j w T/2); above it, the sampled counterpart of `rate_limiter_df`.

    Parameters
    ----------
    amplitude : float
        Input amplitude A [rad].
    frequency_hz : float
        Input frequency f [Hz], below the Nyquist frequency 1/(2T).
    T, theta_v : float
        Sample period [s] and largest increment per sample [rad].
    mode : {"smooth", "pwm"}
        Field realisation (see `RateLimitedMicrostepper`).
    dtheta : float, optional
        Step length for `pwm` [rad] (default theta_v).
    periods : int, optional
        Input periods averaged (default: enough for about 4000 samples, at
        least 20 periods).
    """
    if not (amplitude > 0 and T > 0 and theta_v > 0):
        raise Valve2dError("discrete describing function needs amplitude, T and theta_v > 0")
    if not 0 < frequency_hz < 0.5 / T:
        raise Valve2dError(
            f"frequency {frequency_hz:g} Hz must lie in (0, 1/(2T) = {0.5 / T:g} Hz)")
    dtheta = theta_v if dtheta is None else dtheta
    period = 1.0 / frequency_hz
    if periods is None:
        periods = max(20, int(math.ceil(4000 * T / period)))
    n_0 = int(math.ceil(2.0 * amplitude / dtheta)) + 2   # stroke clip never binds
    controller = RateLimitedMicrostepper(T=T, theta_v=theta_v, dtheta=dtheta, N_0=n_0, mode=mode)
    t0 = transient_periods * period
    t1 = t0 + periods * period
    omega = 2.0 * math.pi * frequency_hz
    schedule = controller.schedule(lambda t: amplitude * np.sin(omega * np.asarray(t)), t1 + T)
    return _first_harmonic(schedule.breakpoints, schedule.values, omega, t0, t1) / amplitude


def zero_order_hold_df(frequency_hz, T: float):
    """sin(w T/2)/(w T/2) exp(-j w T/2): the hold's first harmonic (no rate limit)."""
    half = np.pi * np.asarray(frequency_hz, dtype=float) * T
    return np.sinc(half / np.pi) * np.exp(-1j * half)
