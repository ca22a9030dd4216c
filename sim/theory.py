"""The paper's linear theory of the digital valve (Eq. 1-3, 7-9, 12-14), printed and corrected.

Eq. 14 chains three blocks from the command u to the spool displacement x:

    x/u = R tan(beta) / ((tau_s s + 1) (s^2/w_m^2 + 2 xi_m s/w_m + 1) (tau_v s + 1))

    rate limit   1/(tau_s s + 1)               Eq. 12-13, tau_s = 3.88 T A / theta_v
    stepper      w_m = sqrt(T_m Z / J_g),      Eq. 7-9 (constant current, rigid coupling,
                 xi_m = (B_r + B_s) / (2 sqrt(J_g T_m Z)))   electrical damping in B_r)
    valve        tau_v                          Eq. 1-2

Every response here is normalised by the servo-screw lead R tan(beta): its DC
gain is 1 (the simulated valve's is ~0.1 % lower because of the centring spring
k_a, which the theory leaves out).

Two versions:

* ``printed``: the formulas as the paper prints them, with the one repair
  without which they give no number at all: Eq. 2's radicand
  ``2 r_d h0 - r_d^2 + delta^2`` is negative for every tabulated spool, so where
  it is negative it is read as ``2 r_d h0 - h0^2 + delta^2``. K_lambda from
  Eq. 3, the constant 8 K_lambda, Eq. 13's 3.88, and J_g as the parameters give it.
* ``corrected``: tau_v from first principles (`laws.valve_time_constant`,
  docs/physics.md section 3: 4 C_d instead of 8 K_lambda C_d, no delta), and the
  rate limiter as its exact describing function (`describing_function`):
  continuous (``corrected``) or per sample with the controller's hold
  (``corrected-discrete``) instead of the first-order lag.

Optionally (``sampled=True``) the linear part G is replaced by the paper's form
for discrete control, G(jw) - G(j(w + 2 pi/T)) (section 5).

All transfer functions are python-control objects; frequency responses come
from `control.frequency_response`.
"""
from __future__ import annotations

import cmath
import math

import control
import numpy as np
from scipy.optimize import brentq

from . import describing_function as df
from . import laws
from .errors import Valve2dError
from .parameters import ValveParameters

__all__ = ["VERSIONS", "stepper_natural_frequency", "stepper_damping_ratio", "slew_limit", "stiffness_coefficient",
           "crescent_coefficient", "eq2_radicand", "valve_time_constant_eq2", "valve_time_constant_printed",
           "rate_limit_time_constant_printed", "first_order", "stepper_transfer_function", "stepper_model",
           "printed_model", "corrected_linear_model", "predicted_response", "predicted_bandwidth",
           "rate_limit_ceiling_deg_hz", "parameter_for_bandwidth"]

VERSIONS = ("printed", "corrected", "corrected-discrete")
#: Eq. 13 as printed: tau_s = 3.88 T A / theta_v
EQ13_CONSTANT_PRINTED = 3.88
#: Eq. 2 as printed: tau_v = A_s sqrt(rho) / (8 K_lambda C_d cos(beta) sqrt(p_s (...)))
EQ2_CONSTANT_PRINTED = 8.0
_GAIN_3DB = 1.0 / math.sqrt(2.0)


# ---- the blocks' constants ---------------------------------------------------------
def stepper_natural_frequency(p: ValveParameters) -> float:
    """w_m = sqrt(K_m0 / J_g), K_m0 = T_m Z (Eq. 8, no load torque) [rad/s]."""
    return math.sqrt(p.T_m * p.Z / p.J_g)


def stepper_damping_ratio(p: ValveParameters) -> float:
    """xi_m = (B_r + B_s) / (2 sqrt(J_g T_m Z)) (Eq. 9, electrical damping folded into B_r)."""
    return (p.B_r + p.B_s) / (2.0 * math.sqrt(p.J_g * p.T_m * p.Z))


def slew_limit(p: ValveParameters) -> float:
    """T_m / (B_r + B_s) [rad/s]: the fastest steady slew the rotor can follow in
    synchronism (the viscous torque at that speed uses up the whole peak torque)."""
    damping = p.B_r + p.B_s
    return math.inf if damping == 0 else p.T_m / damping


def stiffness_coefficient(p: ValveParameters, amplitude: float) -> float:
    """C_k of Eq. 11: the paper's correction of the magnetic stiffness for a sine of
    amplitude theta_A comparable with the tooth pitch,
    C_k = 2 xi_m sin(Z theta_A sqrt(4 xi_m^2 + 1) / (2 xi_m)) / (Z theta_A sqrt(4 xi_m^2 + 1))."""
    xi = stepper_damping_ratio(p)
    arg = p.Z * amplitude * math.sqrt(4 * xi**2 + 1)
    return 1.0 if arg == 0 else 2 * xi * math.sin(arg / (2 * xi)) / arg


def crescent_coefficient(h0_over_rd):
    """K_lambda of Eq. 3: the crescent area over the rectangle h0 x chord,
    (eta s + asin s - s) / (2 eta s) with eta = h0/r_d, s = sqrt(2 eta - eta^2).
    Tends to 2/3 as eta -> 0 and equals pi/4 at eta = 1."""
    eta = np.asarray(h0_over_rd, dtype=float)
    s = np.sqrt(2 * eta - eta**2)
    out = (eta * s + np.arcsin(s) - s) / (2 * eta * s)
    return float(out) if out.ndim == 0 else out


def eq2_radicand(p: ValveParameters, as_printed: bool = True) -> float:
    """Eq. 2's radicand [m^2]: as printed 2 r_d h0 - r_d^2 + delta^2, corrected
    2 r_d h0 - h0^2 + delta^2."""
    square = p.r_d**2 if as_printed else p.h0**2
    return 2 * p.r_d * p.h0 - square + p.delta**2


def valve_time_constant_eq2(p: ValveParameters, as_printed: bool = True) -> complex | float:
    """tau_v of Eq. 2, A_s sqrt(rho) / (8 K_lambda C_d cos(beta) sqrt(p_s * radicand)).

    With the radicand as printed it is negative for every tabulated spool and
    tau_v is imaginary: the complex value is returned so that it can be reported.
    """
    k_lambda = crescent_coefficient(p.h0 / p.r_d)
    radicand = eq2_radicand(p, as_printed)
    root = cmath.sqrt(p.p_s * radicand) if radicand < 0 else math.sqrt(p.p_s * radicand)
    tau = p.end_area * math.sqrt(p.rho) / (
        EQ2_CONSTANT_PRINTED * k_lambda * p.C_d * math.cos(p.beta) * root)
    return tau


def valve_time_constant_printed(p: ValveParameters) -> float:
    """Eq. 2 as printed, with the radicand corrected only where it would be negative."""
    return float(valve_time_constant_eq2(p, as_printed=eq2_radicand(p, True) >= 0).real)


def rate_limit_time_constant_printed(p: ValveParameters, amplitude: float) -> float:
    """Eq. 13 as printed: tau_s = 3.88 T A / theta_v [s]."""
    return EQ13_CONSTANT_PRINTED * p.T * amplitude / p.theta_v


# ---- the blocks as python-control transfer functions --------------------------------
def first_order(tau: float) -> control.TransferFunction:
    """1 / (tau s + 1) (Eq. 1 normalised, Eq. 12)."""
    return control.tf([1.0], [tau, 1.0])


def stepper_transfer_function(w_m: float, xi_m: float) -> control.TransferFunction:
    """theta / theta_mc = 1 / (s^2/w_m^2 + 2 xi_m s/w_m + 1) (Eq. 7)."""
    return control.tf([w_m**2], [1.0, 2.0 * xi_m * w_m, w_m**2])


def stepper_model(p: ValveParameters, amplitude: float | None = None) -> control.TransferFunction:
    """Eq. 7 with w_m, xi_m of Eq. 8-9; with `amplitude`, the stiffness times C_k (Eq. 11)."""
    w_m, xi_m = stepper_natural_frequency(p), stepper_damping_ratio(p)
    if amplitude is not None:
        c_k = stiffness_coefficient(p, amplitude)
        if c_k <= 0:
            raise Valve2dError(f"Eq. 11 gives C_k = {c_k:.3g} <= 0 at amplitude {amplitude:g} rad: "
                               "no stiffness left")
        w_m, xi_m = w_m * math.sqrt(c_k), xi_m / math.sqrt(c_k)
    return stepper_transfer_function(w_m, xi_m)


def printed_model(p: ValveParameters, amplitude_frac: float,
                  stiffness_correction: bool = False) -> control.TransferFunction:
    """Eq. 14 with the printed constants, normalised by R tan(beta): rate-limit lag
    (Eq. 13, 3.88), stepper (Eq. 7-9; Eq. 11's C_k if `stiffness_correction`),
    valve (Eq. 2 with the radicand repaired only where negative)."""
    amplitude = _amplitude(p, amplitude_frac)
    stepper = stepper_model(p, amplitude if stiffness_correction else None)
    return (first_order(rate_limit_time_constant_printed(p, amplitude)) * stepper
            * first_order(valve_time_constant_printed(p)))


def corrected_linear_model(p: ValveParameters, tau_v: float | None = None) -> control.TransferFunction:
    """Small-signal stepper x valve (no rate limit), normalised by R tan(beta), with
    the first-principles tau_v (or the given one)."""
    tau_v = laws.valve_time_constant(p) if tau_v is None else tau_v
    return stepper_model(p) * first_order(tau_v)


# ---- responses -----------------------------------------------------------------------
def _amplitude(p: ValveParameters, amplitude_frac: float) -> float:
    if not (math.isfinite(amplitude_frac) and 0 < amplitude_frac <= 1):
        raise Valve2dError(f"amplitude = {amplitude_frac} must be a fraction of full stroke in (0, 1]")
    return amplitude_frac * p.full_stroke


def _frequency_response(sys: control.TransferFunction, freqs_hz: np.ndarray) -> np.ndarray:
    """sys(j 2 pi f) in the order of `freqs_hz` (control.frequency_response returns
    its points sorted by frequency)."""
    freqs = np.asarray(freqs_hz, dtype=float)
    order = np.argsort(freqs, kind="stable")
    response = np.asarray(control.frequency_response(sys, 2 * np.pi * freqs[order]).complex).reshape(-1)
    out = np.empty(freqs.shape, dtype=complex)
    out[order] = response
    return out


def _linear_response(sys, freqs_hz, p: ValveParameters, sampled: bool) -> np.ndarray:
    g = _frequency_response(sys, freqs_hz)
    if sampled:  # paper section 5: G(jw) - G(j(w + 2 pi/T))
        g = g - _frequency_response(sys, freqs_hz + 1.0 / p.T)
    return g


def predicted_response(p: ValveParameters, amplitude_frac: float, freqs_hz, version: str = "corrected",
                       sampled: bool = False, mode: str = "smooth", tau_v: float | None = None,
                       stiffness_correction: bool = False) -> np.ndarray:
    """x / (R tan(beta) u) at the sine amplitude `amplitude_frac` of full stroke.

    Parameters
    ----------
    p : ValveParameters
    amplitude_frac : float
        Command amplitude as a fraction of the full stroke N_0 dtheta.
    freqs_hz : array_like
        Frequencies [Hz].
    version : {"printed", "corrected", "corrected-discrete"}
        ``printed``: Eq. 14 with the printed constants (rate limit as Eq. 12-13's
        lag). ``corrected``: first-principles tau_v and the exact continuous
        describing function. ``corrected-discrete``: the same with the
        per-sample describing function of the controller (hold included).
    sampled : bool
        Use the paper's discrete-control form G(jw) - G(j(w + 2 pi/T)).
    mode : {"smooth", "pwm"}
        Field realisation for ``corrected-discrete``.
    tau_v : float, optional
        Override the corrected versions' valve time constant [s].
    stiffness_correction : bool
        ``printed`` only: apply Eq. 11's C_k to the stepper stiffness.

    Returns
    -------
    ndarray of complex
    """
    freqs = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
    if np.any(~np.isfinite(freqs)) or np.any(freqs <= 0):
        raise Valve2dError("frequencies must be positive and finite")
    amplitude = _amplitude(p, amplitude_frac)
    if version == "printed":
        return _linear_response(printed_model(p, amplitude_frac, stiffness_correction), freqs, p, sampled)
    if version == "corrected":
        lam = df.lambda_parameter(amplitude, freqs, p.T, p.theta_v)
        n = df.rate_limiter_df(lam)
    elif version == "corrected-discrete":
        n = np.array([df.discrete_rate_limiter_df(amplitude, f, p.T, p.theta_v, mode=mode, dtheta=p.dtheta)
                      for f in freqs])
    else:
        raise Valve2dError(f"unknown theory version '{version}' (known: {', '.join(VERSIONS)})")
    return n * _linear_response(corrected_linear_model(p, tau_v), freqs, p, sampled)


def _first_crossing(fun, freqs: np.ndarray, values: np.ndarray, level: float) -> float:
    below = np.nonzero(values < level)[0]
    if below.size == 0:
        return math.nan
    i = below[0]
    if i == 0:
        return float(freqs[0])
    return brentq(lambda f: fun(f) - level, freqs[i - 1], freqs[i], xtol=1e-6, rtol=1e-10)


def predicted_bandwidth(p: ValveParameters, amplitude_frac: float, version: str = "corrected",
                        f_min: float = 1.0, f_max: float | None = None, points: int | None = None,
                        **kwargs) -> tuple[float, float]:
    """(f_-3dB, f_-90deg) [Hz] of `predicted_response`: the first frequency where the
    gain falls below 1/sqrt(2) and where the (unwrapped) phase passes -90 deg;
    NaN where it does not happen below f_max (default: just under the Nyquist
    frequency 1/(2T))."""
    f_max = 0.999 * 0.5 / p.T if f_max is None else f_max
    points = points or (60 if version == "corrected-discrete" else 400)
    freqs = np.geomspace(f_min, f_max, points)
    h = predicted_response(p, amplitude_frac, freqs, version, **kwargs)

    def gain(f):
        return abs(predicted_response(p, amplitude_frac, [f], version, **kwargs)[0])

    phase = np.degrees(np.unwrap(np.angle(h)))

    def phase_at(f):  # continue the unwrapped phase from the grid point below f
        k = max(np.searchsorted(freqs, f) - 1, 0)
        ph = np.degrees(np.angle(predicted_response(p, amplitude_frac, [f], version, **kwargs)[0]))
        return ph + 360.0 * np.round((phase[k] - ph) / 360.0)

    return (_first_crossing(gain, freqs, np.abs(h), _GAIN_3DB),
            _first_crossing(phase_at, freqs, phase, -90.0))


def rate_limit_ceiling_deg_hz(p: ValveParameters) -> float:
    """f_-3dB x amplitude [deg Hz] that the rate limiter alone allows: its describing
    function falls to 1/sqrt(2) at lambda_3dB = 1.80, so f A = lambda_3dB theta_v/(2 pi T)."""
    return df.lambda_at_gain(_GAIN_3DB) * math.degrees(p.theta_v / p.T) / (2 * math.pi)


def parameter_for_bandwidth(p: ValveParameters, amplitude_frac: float, target_hz: float, name: str,
                            version: str = "corrected", span: float = 30.0, points: int = 24,
                            **kwargs) -> float:
    """The value of one parameter (a docs/physics.md name, or "tau_v") at which the
    predicted f_-3dB equals `target_hz`, all else held; searched over
    [value/span, value*span] (log grid, then bisection). NaN if no value there
    reaches it. For "tau_v" the corrected versions' valve time constant is
    overridden directly."""
    if name == "tau_v":
        if version == "printed":
            raise Valve2dError("tau_v can only be overridden in the corrected versions")
        base = laws.valve_time_constant(p)

        def f3(v):
            return predicted_bandwidth(p, amplitude_frac, version, tau_v=v, **kwargs)[0]
    else:
        base = getattr(p, name)

        def f3(v):
            try:
                q = p.replace(**{name: v})
            except Valve2dError:
                return math.nan
            return predicted_bandwidth(q, amplitude_frac, version, **kwargs)[0]

    grid = base * np.geomspace(1.0 / span, span, points)
    vals = np.array([f3(v) for v in grid]) - target_hz
    order = np.argsort(np.abs(np.log(grid / base)))  # prefer the root nearest the nominal value
    best = math.nan
    for i in order:
        for j in (i - 1, i):
            if 0 <= j < len(grid) - 1 and np.isfinite(vals[j]) and np.isfinite(vals[j + 1]) \
                    and vals[j] * vals[j + 1] <= 0:
                best = brentq(lambda v: f3(v) - target_hz, grid[j], grid[j + 1], rtol=1e-6)
                return best
    return best
