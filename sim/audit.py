"""The paper audit: every numeric claim of the paper, recomputed (`valve2d audit`).

Every number is computed when the audit runs, from the project's own code: the
laws (`laws`), the linear theory (`theory`), the rate limiter's describing
function (`describing_function`) and the simulation (`simulate`,
`frequency.sweep`). The paper's values are quoted as the paper's, from the
table `PAPER_VALUES`, and never used as results.

    audit = compute_audit()                 # claims and the data of every figure
    report = run_audit("audit/")            # the same, written: audit.md, audit.json, figures

This module computes; `sim/report/audit.py` draws the figures and writes the
Markdown and JSON, and `sim/cli/audit.py` is the command line.

Verdicts:

    holds         the recomputed value agrees with the paper's (within the
                  stated tolerance)
    misprint      the printed value or formula cannot be right as printed, and
                  a one-symbol repair makes it consistent with the rest of the
                  paper
    wrong         the paper's value disagrees with its own equations or data
    unverifiable  an experimental value the model of record does not reproduce
                  and that the paper's data do not decide

The valve audited is the `paper` set unless another is given (`params`); its
"as printed" twin has Table 4's J_g = 1.5e-5 kg m^2 with B_r scaled to keep
xi_m (the `paper-as-printed` set for the paper's valve). `effects` are switched
on in every simulation; the linear theory stays the paper's. `fast` coarsens
the simulated searches (for tests); the verdicts are the same, the numbers less
finely resolved.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import describing_function as df
from . import laws, theory
from .commands import Sine, Step
from .effects import Effect
from .errors import Valve2dError
from .frequency import first_crossing_log
from .parameters import PAPER, PAPER_AS_PRINTED, ValveParameters

__all__ = ["VERDICTS", "PAPER_VALUES", "SPOOLS", "Claim", "ValveStep", "simulated_valve_steps",
           "simulated_stepper_resonance", "StepLossBoundary", "simulated_step_loss_boundary", "SimulatedBandwidth",
           "simulated_bandwidth", "simulated_parameter_for_gain", "control_response", "as_printed_twin", "Audit",
           "AuditReport", "compute_audit", "run_audit", "STAGES"]

VERDICTS = ("holds", "misprint", "wrong", "unverifiable")

#: The paper's own values, quoted (never used as results).
PAPER_VALUES = {
    "k_lambda_low": 2.0 / 3.0,            # Eq. 3 / Fig. 3: K_lambda range 2/3 .. pi/4
    "k_lambda_high": math.pi / 4.0,
    "distortion_onset_lambda": 1.0,       # section 4
    "triangle_onset_lambda": 1.614,       # section 4
    "gain_at_1614": 0.701,                # section 4, Eq. 13
    "eq13_constant": 3.88,                # Eq. 13
    "eq23_constant": 7.76,                # Eq. 23 (= 2 x 3.88)
    "slip_bound_section4_teeth": 2.0,     # section 4: |Z (theta_m - theta)| < 2 pi
    "slip_bound_appendix_teeth": 1.0,     # appendix Eq. 19: < pi
    "J_g_table4": 1.5e-5,                 # Table 4
    "h0_table3_first": 0.03e-3,           # Table 3 lists h0 = 0.03 mm and 0.11 mm
    "h0_table3_second": 0.11e-3,
    "x_vmax": 0.41e-3,                    # Tables 1 and 3
    "hydraulic_natural_frequency_hz": (1e4, 1e5),   # section 2
    "bandwidth_25_hz": 310.0,             # section 5, conclusion
    "bandwidth_100_hz": 81.0,
}
#: Table 2: the three spools (h0, delta)
SPOOLS = ((1, 0.03e-3, 4.3e-6), (2, 0.06e-3, 3.9e-6), (3, 0.11e-3, 5.1e-6))

_GAIN_3DB = 1.0 / math.sqrt(2.0)
_REL_TOL = 0.02                  # "holds" for a 3-digit value: within 2 %
_STEP_LOSS_RUN_S = 0.04


@dataclass(frozen=True)
class Claim:
    """One row of the audit table."""

    key: str
    claim: str
    source: str
    paper: str
    recomputed: str
    verdict: str
    how: str
    values: dict = field(default_factory=dict)   # the numbers behind the row (SI)

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict '{self.verdict}' not in {VERDICTS}")


@dataclass(frozen=True)
class _Valves:
    """The valves an audit compares: `base` in the role of the paper set, `printed`
    its Table 4 twin; the effects switched on in every simulation."""

    base: ValveParameters
    printed: ValveParameters
    effects: tuple[Effect, ...]
    fast: bool


def as_printed_twin(params: ValveParameters) -> ValveParameters:
    """The valve with Table 4's J_g = 1.5e-5 kg m^2 and B_r scaled to keep xi_m:
    `paper-as-printed` for the paper's valve."""
    if params == PAPER:
        return PAPER_AS_PRINTED
    factor = math.sqrt(PAPER_AS_PRINTED.J_g / params.J_g)
    return params.replace(J_g=PAPER_AS_PRINTED.J_g, B_r=params.B_r * factor)


def _g(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _hz(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.0f} Hz"


def _ms(x: float) -> str:
    return f"{1e3 * x:.3f} ms"


def _agrees(a: float, b: float, tol: float = _REL_TOL) -> bool:
    return abs(a - b) <= tol * abs(b)


# ---------------------------------------------------------------------------
# simulated measurements
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ValveStep:
    """A valve-experiment step (imposed spool rotation) and its first-order fit."""

    spool: int
    params: ValveParameters
    t: np.ndarray
    x: np.ndarray
    final: float
    tau: float


def simulated_valve_steps(spools=SPOOLS, *, base: ValveParameters = PAPER, effects: tuple[Effect, ...] = ()
                          ) -> list[ValveStep]:
    """Step the imposed spool rotation by a small angle (opening change 1 % of h0) on
    the paper's Fig. 4 rig (experiment `valve`) for each spool and fit
    x(t) = x_f (1 - exp(-t/tau)) by least squares (scipy curve_fit)."""
    from scipy.optimize import curve_fit

    from .simulate import Run, simulate_batch

    start = 1e-3
    runs = []
    for _, h0, delta in spools:
        p = base.replace(h0=h0, delta=delta)
        amp = 0.01 * h0 / (p.R * math.sin(p.beta))   # e cos(beta) = 1 % of h0
        duration = start + 12 * laws.valve_time_constant(p)
        runs.append(Run(Step(amp, start=start), duration, p, tuple(effects), experiment="valve",
                        label=f"valve step, spool h0 = {h0 * 1e3:g} mm"))
    out = []
    for (k, _, _), r in zip(spools, simulate_batch(runs)):
        m = r.t >= start
        t, x = r.t[m] - start, r.x[m]
        guess = (x[-1], laws.valve_time_constant(r.run.params))
        (final, tau), _ = curve_fit(lambda tt, xf, ta: xf * (1 - np.exp(-tt / ta)), t, x, p0=guess)
        out.append(ValveStep(k, r.run.params, t, x, float(final), float(tau)))
    return out


def simulated_stepper_resonance(params_list, effects: tuple[Effect, ...] = ()) -> list[tuple[float, float]]:
    """(f_m [Hz], xi_m) of the simulated stepper: a small field step (0.05 deg,
    passed by the rate limiter in one sample, held in `smooth` mode) and a
    least-squares fit of the spool angle to the second-order step response
    1 - exp(-xi w t) (cos(w_d t) + xi/sqrt(1 - xi^2) sin(w_d t)) (Eq. 7)."""
    from scipy.optimize import curve_fit

    from .simulate import Run, simulate_batch

    amp = math.radians(0.05)
    runs = [Run(Step(amp), 0.04, p, tuple(effects), mode="smooth", label="stepper step") for p in params_list]

    def response(t, w, xi):
        wd = w * math.sqrt(max(1 - xi**2, 1e-12))
        return 1 - np.exp(-xi * w * t) * (np.cos(wd * t) + xi / math.sqrt(max(1 - xi**2, 1e-12)) * np.sin(wd * t))

    out = []
    for p, r in zip(params_list, simulate_batch(runs)):
        guess = (theory.stepper_natural_frequency(p), min(theory.stepper_damping_ratio(p), 0.9))
        (w, xi), _ = curve_fit(response, r.t, r.theta_true / amp, p0=guess)
        out.append((float(w / (2 * math.pi)), float(xi)))
    return out


@dataclass(frozen=True)
class StepLossBoundary:
    """Rate limits theta_v/T tried, teeth lost per scenario, and the boundary."""

    params: ValveParameters
    rates: np.ndarray             # [rad/s]
    slips: np.ndarray             # (n_rates, n_scenarios)
    scenarios: tuple[str, ...]
    last_safe: float              # largest rate below the first one that slips [rad/s]
    first_slip: float             # smallest rate that slips [rad/s]

    @property
    def boundary(self) -> float:
        return 0.5 * (self.last_safe + self.first_slip)


def _step_loss_runs(p: ValveParameters, rates, effects: tuple[Effect, ...] = ()):
    from .simulate import Run

    f_m = theory.stepper_natural_frequency(p) / (2 * math.pi)
    runs = []
    for rate in rates:
        q = p.replace(theta_v=float(rate) * p.T)
        runs.append(Run(Step(q.full_stroke), _STEP_LOSS_RUN_S, q, tuple(effects),
                        label=f"full-stroke step at {rate:g} rad/s"))
        runs.append(Run(Sine(q.full_stroke, f_m), _STEP_LOSS_RUN_S, q, tuple(effects),
                        label=f"full-stroke sine at f_m, {rate:g} rad/s"))
    return runs


def simulated_step_loss_boundary(p: ValveParameters, *, fast: bool = False, effects: tuple[Effect, ...] = ()
                                 ) -> StepLossBoundary:
    """The smallest rate limit theta_v/T (T held, theta_v varied) at which the stepper
    loses a tooth in either scenario: a full-stroke step, or a full-stroke sine at
    the stepper's natural frequency f_m (the worst case of the appendix, Eq. 22).
    A log grid from 5 to 600 rad/s, then a linear grid inside the bracket."""
    from .simulate import simulate_batch

    scenarios = ("full-stroke step", "full-stroke sine at f_m")
    coarse = np.geomspace(5.0, 600.0, 14 if fast else 28)

    def slips_at(rates):
        res = simulate_batch(_step_loss_runs(p, rates, effects))
        return np.array([r.slip_count for r in res]).reshape(len(rates), len(scenarios))

    s = slips_at(coarse)
    bad = np.nonzero(s.max(axis=1) > 0)[0]
    if bad.size == 0:
        return StepLossBoundary(p, coarse, s, scenarios, float(coarse[-1]), math.inf)
    if bad[0] == 0:
        return StepLossBoundary(p, coarse, s, scenarios, 0.0, float(coarse[0]))
    lo, hi = coarse[bad[0] - 1], coarse[bad[0]]
    fine = np.linspace(lo, hi, 6 if fast else 12)[1:-1]
    s_fine = slips_at(fine)
    rates = np.concatenate([coarse, fine])
    slips = np.vstack([s, s_fine])
    order = np.argsort(rates)
    rates, slips = rates[order], slips[order]
    first = np.nonzero(slips.max(axis=1) > 0)[0][0]
    return StepLossBoundary(p, rates, slips, scenarios, float(rates[first - 1]), float(rates[first]))


@dataclass(frozen=True)
class SimulatedBandwidth:
    params: ValveParameters
    amplitude_frac: float
    freqs: np.ndarray
    response: np.ndarray
    slips: np.ndarray
    f_3db: float
    f_90deg: float

    @property
    def first_slip_hz(self) -> float:
        bad = np.nonzero(self.slips > 0)[0]
        return float(self.freqs[bad[0]]) if bad.size else math.nan

    @property
    def steps_lost_before_3db(self) -> bool:
        return math.isfinite(self.first_slip_hz) and not (self.first_slip_hz > self.f_3db)


def _dwells(p: ValveParameters, amplitude_frac: float, freqs, effects: tuple[Effect, ...] = ()
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frequencies used, x/(R tan(beta) u), slips) of sine dwells, by `frequency.sweep`."""
    from . import frequency

    res = frequency.sweep(p, tuple(effects), [amplitude_frac], list(freqs), progress=False)
    idx = res.indices(amplitude_frac)
    return res.frequency_hz[idx], res.response[idx], res.slips[idx]


def simulated_bandwidth(p: ValveParameters, amplitude_frac: float, *, fast: bool = False,
                        effects: tuple[Effect, ...] = ()) -> SimulatedBandwidth:
    """f_-3dB and f_-90deg of the simulated valve at one amplitude: sine dwells on a
    log grid from 20 Hz to 0.95 of Nyquist, then a finer grid inside the -3 dB
    bracket; log-f interpolation between the bracketing dwells."""
    f_max = 0.95 * 0.5 / p.T
    coarse = np.geomspace(20.0, f_max, 10 if fast else 18)
    f, h, s = _dwells(p, amplitude_frac, coarse, effects)
    gain_db = 20 * np.log10(np.abs(h))
    below = np.nonzero(gain_db < -3.0)[0]
    if below.size and below[0] > 0:
        lo, hi = f[below[0] - 1], f[below[0]]
        f2, h2, s2 = _dwells(p, amplitude_frac, np.geomspace(lo, hi, 5 if fast else 8)[1:-1], effects)
        f, h, s = np.concatenate([f, f2]), np.concatenate([h, h2]), np.concatenate([s, s2])
        order = np.argsort(f)
        f, h, s = f[order], h[order], s[order]
    gain_db = 20 * np.log10(np.abs(h))
    phase = np.degrees(np.unwrap(np.angle(h)))
    return SimulatedBandwidth(p, amplitude_frac, f, h, s, first_crossing_log(f, gain_db, -3.0),
                              first_crossing_log(f, phase, -90.0))


def simulated_parameter_for_gain(p: ValveParameters, amplitude_frac: float, frequency_hz: float,
                                 name: str, span: tuple[float, float], *, fast: bool = False,
                                 effects: tuple[Effect, ...] = ()) -> dict:
    """The value of parameter `name` at which the simulated gain at `frequency_hz` is
    -3 dB, all else held: a log grid over span x nominal, then linear refinements
    of the bracket nearest the nominal value, then linear interpolation in dB.
    Returns the value (NaN if no value in the span gives -3 dB), the simulated
    gain there and the teeth lost there."""
    base = getattr(p, name)

    def evaluate(values):
        kept, gains, slips = [], [], []
        for v in values:
            try:
                q = p.replace(**{name: float(v)})
            except Valve2dError:
                continue
            _, h, s = _dwells(q, amplitude_frac, [frequency_hz], effects)
            kept.append(float(v))
            gains.append(20 * math.log10(abs(h[0])))
            slips.append(int(s[0]))
        return np.array(kept), np.array(gains), np.array(slips)

    v, g, _ = evaluate(base * np.geomspace(span[0], span[1], 7 if fast else 11))
    sign = np.nonzero(np.diff(np.sign(g + 3.0)) != 0)[0]
    if sign.size == 0:
        best = int(np.argmax(g))
        return {"value": math.nan, "gain_db": math.nan, "slips": 0,
                "best_value": float(v[best]), "best_gain_db": float(g[best])}
    j = sign[np.argmin(np.abs(np.log(v[sign] / base)))]
    lo, hi, g_lo, g_hi = v[j], v[j + 1], g[j], g[j + 1]
    for _ in range(1 if fast else 2):
        vi, gi, _ = evaluate(np.linspace(lo, hi, 5)[1:-1])
        pts_v = np.concatenate([[lo], vi, [hi]])
        pts_g = np.concatenate([[g_lo], gi, [g_hi]])
        k = np.nonzero(np.diff(np.sign(pts_g + 3.0)) != 0)[0][0]
        lo, hi, g_lo, g_hi = pts_v[k], pts_v[k + 1], pts_g[k], pts_g[k + 1]
    value = float(lo + (-3.0 - g_lo) / (g_hi - g_lo) * (hi - lo))
    _, g_v, s_v = evaluate([value])
    return {"value": value, "gain_db": float(g_v[0]), "slips": int(s_v[0])}


# ---------------------------------------------------------------------------
# the claims
# ---------------------------------------------------------------------------
def _k_lambda_rows(v: _Valves, figs: dict) -> list[Claim]:
    eta = np.linspace(1e-6, 1.0, 400)
    k = theory.crescent_coefficient(eta)
    low, high = float(k[0]), float(k[-1])
    monotone = bool(np.all(np.diff(k) > 0))
    # K_lambda is the crescent over the rectangle h0 x chord: check with the laws
    r_d = v.base.r_d
    h = eta[1:] * r_d
    area = laws.crescent_area(h, r_d)
    ratio_err = float(np.max(np.abs(k[1:] * h * laws.crescent_chord(h, r_d) - area) / area))
    holds = (abs(low - PAPER_VALUES["k_lambda_low"]) < 1e-4 and abs(high - PAPER_VALUES["k_lambda_high"]) < 1e-9
             and monotone)
    figs["k_lambda.png"] = {"eta": eta, "k_lambda": k,
                            "spools": [(n, h0, h0 / r_d, float(theory.crescent_coefficient(h0 / r_d)))
                                       for n, h0, _ in SPOOLS]}
    return [Claim(
        "k_lambda_range", "K_lambda lies in 2/3 .. pi/4 for h0/r_d from 0 to 1", "Eq. 3, Fig. 3",
        "2/3 .. pi/4", f"{low:.5f} .. {high:.5f} ({'monotone' if monotone else 'not monotone'})",
        "holds" if holds else "wrong",
        f"Eq. 3 on 400 points of h0/r_d; K_lambda h0 chord(h0) equals laws.crescent_area(h0) "
        f"to {ratio_err:.1e} (it is the crescent over the rectangle h0 x chord)",
        {"low": low, "high": high, "monotone": monotone, "area_ratio_error": ratio_err})]


def _valve_rows(v: _Valves, figs: dict, steps: list[ValveStep]) -> list[Claim]:
    rows = []
    radicands = [theory.eq2_radicand(v.base.replace(h0=h0, delta=d), as_printed=True) for _, h0, d in SPOOLS]
    fixed = [theory.eq2_radicand(v.base.replace(h0=h0, delta=d), as_printed=False) for _, h0, d in SPOOLS]
    imag = [theory.valve_time_constant_eq2(v.base.replace(h0=h0, delta=d), as_printed=True) for _, h0, d in SPOOLS]
    misprint = all(r < 0 for r in radicands) and all(r > 0 for r in fixed)
    rows.append(Claim(
        "eq2_radicand", "Eq. 2's radicand 2 r_d h0 - r_d^2 + delta^2", "Eq. 2",
        "as printed", "negative for spools 1-3 (" + ", ".join(f"{r:.3g}" for r in radicands)
        + " m^2): tau_v imaginary (" + ", ".join(f"{abs(t) * 1e3:.3g}j ms" for t in imag) + "); with -h0^2: "
        + ", ".join(f"{r:.3g}" for r in fixed) + " m^2",
        "misprint" if misprint else ("holds" if all(r > 0 for r in radicands) else "wrong"),
        "Eq. 2 evaluated for Table 2's spools; -h0^2 is the square in the chord 2 sqrt(2 r_d h0 - h0^2) = dA/dh",
        {"radicand_as_printed_m2": radicands, "radicand_corrected_m2": fixed}))
    # dA/dh = chord: finite differences of the crescent area
    h = np.array([h0 for _, h0, _ in SPOOLS])
    eps = 1e-9
    fd = (laws.crescent_area(h + eps, v.base.r_d) - laws.crescent_area(h - eps, v.base.r_d)) / (2 * eps)
    chord_err = float(np.max(np.abs(fd / laws.crescent_chord(h, v.base.r_d) - 1)))
    for (n, h0, delta), st in zip(SPOOLS, steps):
        p = st.params
        eq2 = theory.valve_time_constant_printed(p)
        fp = laws.valve_time_constant(p)
        holds = _agrees(eq2, st.tau, 0.05)
        k_l = theory.crescent_coefficient(h0 / p.r_d)
        rows.append(Claim(
            f"tau_v_spool{n}", f"tau_v of spool {n} (h0 = {h0 * 1e3:g} mm, delta = {delta * 1e6:g} um)",
            "Eq. 1-3, Table 2",
            f"{_ms(eq2)} (Eq. 2, radicand repaired)",
            f"first principles {_ms(fp)}; simulation {_ms(st.tau)} (Eq. 2 / simulation = {eq2 / st.tau:.3f})",
            "holds" if holds else "wrong",
            f"first principles A_L / (K_q cos beta) with K_q = 2 C_d chord sqrt(p_s/rho), i.e. 4 C_d where Eq. 2 "
            f"has 8 K_lambda C_d = {8 * k_l:.3f} C_d (dA/dh = chord: finite differences agree to {chord_err:.1e}); "
            f"simulation: first-order fit to a valve-experiment step (opening change 1 % of h0)",
            {"eq2_s": eq2, "first_principles_s": fp, "simulated_s": st.tau, "k_lambda": k_l}))
    figs["valve_steps.png"] = {"steps": [(st.spool, st.t, st.x / st.final, laws.valve_time_constant(st.params),
                                          theory.valve_time_constant_printed(st.params)) for st in steps]}
    return rows


def _brute_force_df_error() -> float:
    """Largest |N_exact - N_numeric| over a lambda grid, the numeric one from
    python-control's `describing_function` over a sampled limiter (4000 samples
    a period, warmed up over 6 periods) - an independent time-domain check."""
    import control

    worst = 0.0
    for lam in (0.8, 1.2, 1.5, 1.7, 1.85, 2.0, 3.0):
        n = 4000
        nl = df.RateLimiterNonlinearity(max_rate=1.0, frequency_hz=1 / (2 * math.pi), samples_per_period=n)
        theta = np.arange(6 * n) * 2 * math.pi / n
        for x in lam * np.sin(theta):
            nl(x)
        numeric = control.describing_function(nl, lam, num_points=n, try_method=False)
        worst = max(worst, abs(complex(np.ravel(numeric)[0]) - df.rate_limiter_df(lam)))
    return worst


def _rate_limiter_rows(v: _Valves, figs: dict) -> list[Claim]:
    rows = []
    check = _brute_force_df_error()
    how_df = f"exact describing function (closed-form pieces); time-domain check error {check:.1e}"
    n1, n_above = abs(df.rate_limiter_df(1.0)), abs(df.rate_limiter_df(1.001))
    holds = n1 == 1.0 and n_above < 1.0
    rows.append(Claim(
        "distortion_onset", "distortion starts at lambda = 1", "section 4, Fig. 10",
        _g(PAPER_VALUES["distortion_onset_lambda"]),
        f"1 (|N(1)| = {n1:.6f}, |N(1.001)| = {n_above:.6f})", "holds" if holds else "wrong",
        "the input's largest slope A w equals the limit S at lambda = 1; " + how_df,
        {"gain_at_1": n1, "gain_at_1001": n_above}))
    # the pure-triangle onset: where the catch-up point reaches half a period
    from scipy.optimize import brentq

    def overshoot(lam):
        theta_a, theta_b = df._catch_up_phase(lam)
        return (theta_a + math.pi) - theta_b

    onset = brentq(lambda lam: math.sin(math.pi - math.acos(1 / lam)) * 2 - math.pi / lam, 1.01, 3.0, xtol=1e-14)
    paper_onset = PAPER_VALUES["triangle_onset_lambda"]
    rows.append(Claim(
        "triangle_onset", "the output becomes a pure triangle at lambda = 1.614", "section 4, Fig. 10",
        _g(paper_onset, 4), f"{onset:.4f} = sqrt(1 + pi^2/4) = {df.TRIANGLE_ONSET_LAMBDA:.4f}",
        "holds" if _agrees(onset, paper_onset, 0.005) else "wrong",
        f"the ramp from the leaving point (slope -S) meets the sine just half a period later: "
        f"2 sin(theta_a) = pi/lambda; at lambda = 1.614 the ramp still rejoins the sine "
        f"{math.degrees(overshoot(paper_onset)):.1f} deg before the next leaving point",
        {"onset": onset}))
    g_1614 = abs(df.rate_limiter_df(paper_onset))
    lam_701 = df.lambda_at_gain(PAPER_VALUES["gain_at_1614"])
    rows.append(Claim(
        "gain_at_1614", "describing-function gain 0.701 at lambda = 1.614", "section 4, Eq. 13",
        _g(PAPER_VALUES["gain_at_1614"]), f"{g_1614:.3f} (0.701 is reached at lambda = {lam_701:.3f})",
        "holds" if _agrees(g_1614, PAPER_VALUES["gain_at_1614"]) else "wrong", how_df,
        {"gain": g_1614, "lambda_at_0701": lam_701}))
    lam_3db = df.lambda_at_gain(_GAIN_3DB)
    implied = 1.0 / PAPER_VALUES["eq13_constant"]
    rows.append(Claim(
        "lambda_3db", "lambda at which the rate limiter's gain is 1/sqrt(2) (-3 dB)", "Eq. 12-13",
        f"{implied:.3f} (implied: w tau = 1 with tau = 3.88 T A/theta_v)", f"{lam_3db:.3f}",
        "holds" if _agrees(lam_3db, implied) else "wrong", how_df, {"lambda_3db": lam_3db}))
    c_paper_point = df.first_order_constant(paper_onset, PAPER_VALUES["gain_at_1614"])
    c_exact_1614 = df.first_order_constant(paper_onset, g_1614)
    c_3db = df.first_order_constant(lam_3db, _GAIN_3DB)
    rows.append(Claim(
        "eq13_constant", "tau = 3.88 T A / theta_v (first-order equivalent of the rate limit)", "Eq. 13",
        _g(PAPER_VALUES["eq13_constant"]),
        f"{c_paper_point:.3f} from the paper's own point (1.614, 0.701); exact DF: {c_exact_1614:.3f} "
        f"at lambda = 1.614, {c_3db:.3f} matched at -3 dB (3.88 / {c_paper_point:.3f} = "
        f"{PAPER_VALUES['eq13_constant'] / c_paper_point:.2f}; 2 pi = {2 * math.pi:.2f})",
        "holds" if _agrees(c_paper_point, PAPER_VALUES["eq13_constant"]) else "wrong",
        "1/sqrt(1 + (w tau)^2) = gain at w = lambda theta_v/(A T): c = sqrt(1/gain^2 - 1)/lambda",
        {"from_paper_point": c_paper_point, "exact_at_1614": c_exact_1614, "matched_at_3db": c_3db}))
    # the figures' data: the describing function against lambda, per-sample points, Eq. 12-13's lag
    lam = np.linspace(0.05, 4.0, 400)
    p = v.base
    per_sample = {}
    for frac in (0.25, 1.0):
        amp = frac * p.full_stroke
        f = np.linspace(5, 0.95 * 0.5 / p.T, 40 if frac < 1 else 25)
        lam_d = df.lambda_parameter(amp, f, p.T, p.theta_v)
        keep = lam_d <= lam[-1]
        per_sample[frac] = (lam_d[keep], np.array([df.discrete_rate_limiter_df(amp, fi, p.T, p.theta_v)
                                                   for fi in f[keep]]))
    figs["rate_limiter_df.png"] = {
        "lambda": lam, "exact": df.rate_limiter_df(lam), "per_sample": per_sample,
        "first_order": [(PAPER_VALUES["eq13_constant"], ":", "Eq. 12-13 as printed (3.88)"),
                        (c_paper_point, "--", f"Eq. 12-13 with {c_paper_point:.3f}")],
        "paper_point": (paper_onset, PAPER_VALUES["gain_at_1614"]), "exact_at_paper_onset": g_1614,
        "triangle_onset": df.TRIANGLE_ONSET_LAMBDA, "gain_3db": _GAIN_3DB}
    theta = np.linspace(0, 4 * math.pi, 4000)
    waves = []
    for lam_c in (0.8, 1.5, 2.6):
        nl = df.RateLimiterNonlinearity(1.0, 1 / (2 * math.pi), samples_per_period=2000)
        y = np.array([nl(x) for x in lam_c * np.sin(np.concatenate([theta, theta + 4 * math.pi]))])[len(theta):]
        waves.append((lam_c, y / lam_c))
    figs["rate_limiter_waveforms.png"] = {"theta": theta, "waves": waves}
    return rows


def _eq23(p: ValveParameters, constant: float) -> float:
    """Eq. 23's rate bound 2 c pi xi_m w_m / Z [rad/s] for Eq. 13's constant c
    (`step_loss.eq23_rate_bound`)."""
    from . import step_loss

    if math.isclose(constant, step_loss.eq13_constant("printed")):
        return step_loss.eq23_rate_bound(p, "printed")
    return step_loss.eq23_rate_bound(p, "corrected") * constant / step_loss.eq13_constant("corrected")


def _stepper_rows(v: _Valves, figs: dict, boundary: StepLossBoundary,
                  boundary_printed: StepLossBoundary, slips_tabulated: dict) -> list[Claim]:
    rows = []
    p = v.base
    w_m, xi = theory.stepper_natural_frequency(p), theory.stepper_damping_ratio(p)
    c_fixed = df.first_order_constant(PAPER_VALUES["triangle_onset_lambda"], PAPER_VALUES["gain_at_1614"])
    c_3db = df.first_order_constant(df.lambda_at_gain(_GAIN_3DB), _GAIN_3DB)
    eq23 = _eq23(p, PAPER_VALUES["eq23_constant"] / 2)
    eq23_fixed = _eq23(p, c_fixed)
    eq23_3db = _eq23(p, c_3db)
    sim = boundary.boundary
    rows.append(Claim(
        "eq23_step_loss", "steps are kept while theta_v/T < 7.76 pi xi_m w_m / Z", "Eq. 22-23",
        f"{eq23:.0f} rad/s (7.76 pi xi_m w_m/Z with the default set's xi_m = {xi:.3f}, w_m = {w_m:.0f} rad/s)",
        f"simulated boundary {sim:.1f} rad/s (+-{0.5 * (boundary.first_slip - boundary.last_safe):.1f}); "
        f"Eq. 23 with the recomputed constant 2 x {c_fixed:.3f}: {eq23_fixed:.1f} rad/s "
        f"(2 x {c_3db:.3f}: {eq23_3db:.1f}); slew limit T_m/(B_r+B_s) = {theory.slew_limit(p):.1f} rad/s",
        "holds" if _agrees(eq23, sim, 0.2) else "wrong",
        "Eq. 22 with tau = c T A/theta_v gives theta_v/T < 2 c pi xi_m w_m/Z; simulated: the smallest theta_v/T "
        "(T fixed) at which a full-stroke step or a full-stroke sine at f_m loses a tooth",
        {"eq23_rad_s": eq23, "eq23_recomputed_rad_s": eq23_fixed, "eq23_3db_rad_s": eq23_3db,
         "simulated_rad_s": sim, "last_safe_rad_s": boundary.last_safe, "first_slip_rad_s": boundary.first_slip}))
    # the slip bound: the magnetic torque restores only while |Z phi| < pi
    below = laws.stepper_torque(p.T_m, p.Z, (math.pi - 1e-3) / p.Z, 0.0)
    above = laws.stepper_torque(p.T_m, p.Z, (math.pi + 1e-3) / p.Z, 0.0)
    two_pi_minus = laws.stepper_torque(p.T_m, p.Z, (2 * math.pi - 1e-3) / p.Z, 0.0)
    rows.append(Claim(
        "slip_bound_section4", "no step is lost while |theta_m - theta| < 2 pi / Z", "section 4",
        "2 pi / Z", f"pi / Z: the torque T_m sin(Z phi) is {below:+.2g} N m at Z phi = pi - 1e-3, {above:+.2g} N m "
        f"at pi + 1e-3 and {two_pi_minus:+.2g} N m at 2 pi - 1e-3 (past pi the torque reverses and the rotor "
        f"falls back to the equilibrium a tooth pitch behind the field)",
        "wrong" if (below > 0 > above) else "holds",
        "laws.stepper_torque on both sides of Z phi = pi (beyond it the field drags the rotor over a tooth)",
        {"torque_below_pi": below, "torque_above_pi": above}))
    rows.append(Claim(
        "slip_bound_appendix", "no step is lost while |theta_m - theta| < pi / Z", "appendix, Eq. 19",
        "pi / Z", "pi / Z (the torque changes sign there)", "holds" if below > 0 > above else "wrong",
        "as above; the simulator counts a slip when |Z(theta_m - theta_r)| crosses pi",
        {}))
    tab = p.theta_v / p.T
    ok_paper = slips_tabulated["paper"] == 0
    rows.append(Claim(
        "rate_limit_keeps_step", "the rate limit theta_v/T = 0.9 deg / 0.5 ms keeps the stepper in step",
        "section 4, Table 5",
        f"{math.degrees(tab):.0f} deg/s = {tab:.1f} rad/s",
        f"default set: slew limit {theory.slew_limit(p):.1f} rad/s, simulated boundary {sim:.1f} rad/s, "
        f"full-stroke step and sine at f_m at {tab:.1f} rad/s lose {slips_tabulated['paper']} teeth; "
        f"paper-as-printed: slew limit {theory.slew_limit(v.printed):.1f} rad/s, boundary "
        f"{boundary_printed.boundary:.1f} rad/s, {slips_tabulated['paper-as-printed']} teeth lost",
        "holds" if ok_paper and sim > tab else "wrong",
        "simulation of the default set (B_r is an assumption: the paper gives no damping; xi_m = 0.35)",
        {"tabulated_rad_s": tab, "slips_paper": slips_tabulated["paper"],
         "slips_as_printed": slips_tabulated["paper-as-printed"]}))
    figs["step_loss.png"] = {
        "boundaries": [(boundary, "paper"), (boundary_printed, "paper-as-printed")],
        "lines": [(tab, "tabulated theta_v/T", "-"), (eq23, "Eq. 23 (7.76)", ":"),
                  (eq23_fixed, f"Eq. 23 with 2 x {c_fixed:.3f}", "--"),
                  (theory.slew_limit(p), "slew limit (paper set)", "-.")]}
    return rows


def _bandwidth_rows(v: _Valves, figs: dict, sims: dict, slips_tabulated: dict, progress) -> list[Claim]:
    rows = []
    p, pp = v.base, v.printed
    # J_g
    f_print = theory.stepper_natural_frequency(pp) / (2 * math.pi)
    f_fix = theory.stepper_natural_frequency(p) / (2 * math.pi)
    s25_p, s25_pp = sims[("paper", 0.25)], sims[("paper-as-printed", 0.25)]
    printed_fails = slips_tabulated["paper-as-printed"] > 0 and slips_tabulated["paper"] == 0
    (fs_fix, xi_fix), (fs_print, xi_print) = simulated_stepper_resonance([p, pp], v.effects)
    # the simulation must show Eq. 8's natural frequencies, or its J_g verdict means nothing
    sim_consistent = _agrees(fs_fix, f_fix, 0.1) and _agrees(fs_print, f_print, 0.1)
    warn = "" if sim_consistent else (" - WARNING: the simulated f_m disagrees with Eq. 8: the simulation "
                                      "does not apply this J_g")
    rows.append(Claim(
        "J_g", "rotary inertia of the rotor-spool assembly J_g = 1.5e-5 kg m^2", "Table 4",
        _g(PAPER_VALUES["J_g_table4"]) + " kg m^2",
        f"1.5e-5: f_m = {f_print:.0f} Hz (simulated {fs_print:.0f} Hz, xi_m {xi_print:.2f}), full-stroke step at "
        f"the tabulated rate loses "
        f"{slips_tabulated['paper-as-printed']} teeth, 25 % bandwidth {_hz(s25_pp.f_3db)}; "
        f"1.5e-6: f_m = {f_fix:.0f} Hz (simulated {fs_fix:.0f} Hz, xi_m {xi_fix:.2f}), "
        f"{slips_tabulated['paper']} teeth lost, 25 % bandwidth {_hz(s25_p.f_3db)}{warn}",
        ("misprint" if printed_fails and s25_p.f_3db > s25_pp.f_3db else "holds") if sim_consistent
        else "unverifiable",
        "w_m = sqrt(T_m Z / J_g) (Eq. 8); simulated f_m, xi_m: second-order fit to a 0.05 deg field step; "
        "simulation of both sets (B_r keeps xi_m = 0.35 in each)",
        {"f_m_printed_hz": f_print, "f_m_corrected_hz": f_fix, "f_m_printed_simulated_hz": fs_print,
         "f_m_corrected_simulated_hz": fs_fix, "xi_printed_simulated": xi_print,
         "xi_corrected_simulated": xi_fix}))
    # Table 3's duplicate h0
    bw_003 = theory.predicted_bandwidth(p.replace(h0=PAPER_VALUES["h0_table3_first"], delta=4.3e-6), 0.25)[0]
    bw_011 = theory.predicted_bandwidth(p, 0.25)[0]
    target = PAPER_VALUES["bandwidth_25_hz"]
    rows.append(Claim(
        "h0_table3", "Table 3 lists h0 = 0.03 mm and h0 = 0.11 mm", "Table 3",
        "0.03 mm and 0.11 mm",
        f"corrected theory, 25 % stroke: {_hz(bw_003)} with 0.03 mm, {_hz(bw_011)} with 0.11 mm (paper: 310 Hz)",
        "misprint" if abs(bw_011 - target) < abs(bw_003 - target) else "unverifiable",
        "theory.predicted_bandwidth (corrected) for both values; only 0.11 mm comes near 310 Hz",
        {"bw_003_hz": bw_003, "bw_011_hz": bw_011}))
    # x_vmax
    x_stroke = p.screw_lead * p.full_stroke
    rows.append(Claim(
        "x_vmax", "maximum spool displacement x_vmax = 0.41 mm", "Tables 1, 3",
        "0.41 mm",
        f"R tan(beta) N_0 dtheta = {x_stroke * 1e3:.3f} mm; 0.41 mm is "
        f"{math.degrees(PAPER_VALUES['x_vmax'] / p.screw_lead):.2f} "
        f"deg of spool rotation, not the {math.degrees(p.full_stroke):.1f} deg of 8 steps",
        "holds" if _agrees(x_stroke, PAPER_VALUES["x_vmax"]) else "unverifiable",
        "servo-screw lead times the full stroke; the paper does not say which of the two limits the stroke",
        {"x_full_stroke_m": x_stroke}))
    # hydraulic natural frequency
    from . import model

    if hasattr(model, "hydraulic_natural_frequency"):
        w_h = model.hydraulic_natural_frequency(p)
    else:
        w_h = math.sqrt(p.bulk_modulus * p.end_area**2 / (p.chamber_volume * p.m_s))
    lo, hi = PAPER_VALUES["hydraulic_natural_frequency_hz"]
    f_h = w_h / (2 * math.pi)
    rows.append(Claim(
        "hydraulic_natural_frequency", "hydraulic natural frequency 1e4 .. 1e5 Hz", "section 2",
        "1e4 .. 1e5 Hz", f"{f_h:.3g} Hz", "holds" if lo <= f_h <= hi else "wrong",
        "sqrt(B A_L^2 / (V_0 m_s)) / (2 pi) with the assumed bulk modulus and spool mass (docs/physics.md 5)",
        {"f_h_hz": f_h}))
    # rate-limit ceiling
    ceiling = theory.rate_limit_ceiling_deg_hz(p)
    stroke_deg = math.degrees(p.full_stroke)
    f_ceiling = ceiling / stroke_deg
    need = PAPER_VALUES["bandwidth_100_hz"] * stroke_deg
    f_lin = np.linspace(1.0, PAPER_VALUES["bandwidth_100_hz"], 200)
    chain_peak = float(np.max(np.abs(theory.predicted_response(p, 1.0, f_lin, "corrected")
                                     / df.rate_limiter_df(df.lambda_parameter(p.full_stroke, f_lin, p.T, p.theta_v)))))
    rows.append(Claim(
        "rate_limit_ceiling", "81 Hz at full stroke is within the rate limit theta_v/T = 1800 deg/s",
        "section 5, Table 5",
        f"81 Hz x {stroke_deg:.1f} deg = {need:.0f} deg Hz",
        f"f_-3dB x A <= {ceiling:.0f} deg Hz: at most {f_ceiling:.1f} Hz at {stroke_deg:.1f} deg "
        f"(stepper x valve gain <= {chain_peak:.3f} up to 81 Hz)",
        "holds" if need <= ceiling else ("wrong" if chain_peak <= 1.0 else "unverifiable"),
        "the describing function falls to 1/sqrt(2) at lambda = 1.80, so f A <= 1.80 theta_v / (2 pi T); "
        "the linear chain cannot lift the gain back since its gain stays below 1 there",
        {"ceiling_deg_hz": ceiling, "f_ceiling_hz": f_ceiling, "chain_peak": chain_peak}))
    # theory as printed vs corrected, and the simulated bandwidths
    th = {}
    for name, q in (("paper", p), ("paper-as-printed", pp)):
        for a in (0.25, 1.0):
            th[(name, "printed", a)] = theory.predicted_bandwidth(q, a, "printed")[0]
            th[(name, "corrected", a)] = theory.predicted_bandwidth(q, a, "corrected")[0]
            th[(name, "corrected-discrete", a)] = theory.predicted_bandwidth(q, a, "corrected-discrete")[0]
    fixed13 = df.first_order_constant(PAPER_VALUES["triangle_onset_lambda"], PAPER_VALUES["gain_at_1614"])
    # Eq. 14 with the printed tau_v and stepper but Eq. 13's constant recomputed
    eq14_fixed = {a: _printed_with_constant(p, a, fixed13) for a in (0.25, 1.0)}
    rows.append(Claim(
        "eq14_printed", "Eq. 12-14 (as printed) predict the measured bandwidths ('agree well', Fig. 13)",
        "section 5, Eq. 12-14",
        "310 Hz (25 %), 81 Hz (100 %)",
        f"Eq. 14 as printed: {_hz(th[('paper', 'printed', 0.25)])}, {_hz(th[('paper', 'printed', 1.0)])}; "
        f"with Eq. 13's constant {fixed13:.3f}: {_hz(eq14_fixed[0.25])}, {_hz(eq14_fixed[1.0])}",
        "holds" if _agrees(th[("paper", "printed", 0.25)], PAPER_VALUES["bandwidth_25_hz"], 0.1) else "wrong",
        "theory.predicted_bandwidth(version='printed') on the default set (tau_v from Eq. 2 repaired, "
        "3.88 in Eq. 13)",
        {"printed_25_hz": th[("paper", "printed", 0.25)], "printed_100_hz": th[("paper", "printed", 1.0)],
         "printed_fixed13_25_hz": eq14_fixed[0.25], "printed_fixed13_100_hz": eq14_fixed[1.0]}))
    progress.update(1)
    req = _requirements(v)
    for a, key, target in ((0.25, "bandwidth_25", PAPER_VALUES["bandwidth_25_hz"]),
                           (1.0, "bandwidth_100", PAPER_VALUES["bandwidth_100_hz"])):
        sp, spp = sims[("paper", a)], sims[("paper-as-printed", a)]
        lost = (f"; steps lost from {spp.first_slip_hz:.0f} Hz" if math.isfinite(spp.first_slip_hz) else "")
        r = req[a]
        needs = "; ".join(r["text"])
        if a == 1.0:
            below = not math.isnan(sp.f_3db) and sp.f_3db < target and f_ceiling < target
            verdict = "wrong" if below else "unverifiable"
        else:
            verdict = "holds" if _agrees(sp.f_3db, target, 0.05) else "unverifiable"
        rows.append(Claim(
            key, f"bandwidth (-3 dB) at {100 * a:g} % of full stroke", "section 5, conclusion",
            f"{target:.0f} Hz",
            f"simulation: {_hz(sp.f_3db)} (paper set, {100 * (sp.f_3db / target - 1):+.0f} %), "
            f"{_hz(spp.f_3db)} (paper-as-printed{lost}); corrected theory {_hz(th[('paper', 'corrected', a)])} "
            f"(continuous DF), {_hz(th[('paper', 'corrected-discrete', a)])} (per-sample DF); to reach "
            f"{target:.0f} Hz: {needs}",
            verdict,
            "sine dwells of the nonlinear simulation (frequency.sweep, PWM); theory.predicted_bandwidth; "
            "required values: one parameter changed at a time, simulated gain -3 dB at the paper's frequency "
            "(and the corrected theory's value)",
            {"sim_paper_hz": sp.f_3db, "sim_as_printed_hz": spp.f_3db, "sim_paper_90deg_hz": sp.f_90deg,
             "as_printed_first_slip_hz": spp.first_slip_hz,
             "theory_corrected_hz": th[("paper", "corrected", a)],
             "theory_discrete_hz": th[("paper", "corrected-discrete", a)],
             "theory_printed_hz": th[("paper", "printed", a)],
             "theory_as_printed_corrected_hz": th[("paper-as-printed", "corrected", a)],
             "required": r["values"]}))
    figs["bode.png"] = _bode_figure_data(v, sims)
    return rows


def control_response(sys, frequency_hz: float) -> complex:
    """A python-control transfer function at one frequency [Hz]."""
    import control

    return complex(np.asarray(control.frequency_response(sys, [2 * math.pi * frequency_hz]).complex).reshape(-1)[0])


def _printed_with_constant(p: ValveParameters, amplitude_frac: float, constant: float) -> float:
    """Eq. 14 as printed, but with Eq. 13's constant replaced: f_-3dB [Hz]."""
    from scipy.optimize import brentq

    amp = amplitude_frac * p.full_stroke
    sys = (theory.first_order(constant * p.T * amp / p.theta_v) * theory.stepper_model(p)
           * theory.first_order(theory.valve_time_constant_printed(p)))

    def gain(f):
        return abs(control_response(sys, f))

    freqs = np.geomspace(1.0, 0.999 * 0.5 / p.T, 300)
    g = np.array([gain(f) for f in freqs])
    i = np.nonzero(g < _GAIN_3DB)[0]
    if i.size == 0 or i[0] == 0:
        return math.nan
    return brentq(lambda f: gain(f) - _GAIN_3DB, freqs[i[0] - 1], freqs[i[0]])


def _requirements(v: _Valves) -> dict:
    """What single parameter change would give the paper's bandwidths, by the corrected
    theory and by the simulation."""
    p, fast = v.base, v.fast
    out = {}
    spans = {"h0": (0.4, 6.0), "theta_v": (0.5, 4.0), "J_g": (0.45, 10.0), "T_m": (0.5, 8.0)}
    for a, target in ((0.25, PAPER_VALUES["bandwidth_25_hz"]), (1.0, PAPER_VALUES["bandwidth_100_hz"])):
        text, values = [], {}
        tau_th = theory.parameter_for_bandwidth(p, a, target, "tau_v")
        values["tau_v_theory_s"] = tau_th
        if math.isfinite(tau_th):
            text.append(f"tau_v = {_ms(tau_th)} (x{tau_th / laws.valve_time_constant(p):.2f}, theory)")
        else:
            text.append("no tau_v (theory)")
        for name, unit, scale in (("h0", "mm", 1e3), ("theta_v", "deg", 180 / math.pi), ("J_g", "kg m^2", 1.0),
                                  ("T_m", "N m", 1.0)):
            v_th = theory.parameter_for_bandwidth(p, a, target, name)
            sim = simulated_parameter_for_gain(p, a, target, name, spans[name], fast=fast, effects=v.effects)
            values[f"{name}_theory"] = v_th
            values[f"{name}_simulation"] = sim["value"]
            values[f"{name}_simulation_slips"] = sim["slips"]
            nominal = getattr(p, name)

            def fmt(v, scale=scale, unit=unit, nominal=nominal):
                return f"{v * scale:.3g} {unit} (x{v / nominal:.2f})"

            if math.isfinite(sim["value"]):
                sim_txt = fmt(sim["value"]) + (f", losing {sim['slips']} teeth" if sim["slips"] else "")
            else:
                sim_txt = (f"none in x{spans[name][0]:g}..x{spans[name][1]:g} (best {sim['best_gain_db']:.1f} dB "
                           f"at x{sim['best_value'] / nominal:.2g})")
            th_txt = fmt(v_th) if math.isfinite(v_th) else "none in x1/30..x30"
            text.append(f"{name} = {sim_txt} (simulation), {th_txt} (theory)")
        if not any(math.isfinite(values[f"{n}_simulation"]) for n in spans):
            # no single change suffices: lift the rate limit out of the way (lambda = 1 at the
            # target frequency) and ask what valve is then needed
            theta_v_free = 2 * math.pi * target * a * p.full_stroke * p.T
            q = p.replace(theta_v=theta_v_free)
            sim = simulated_parameter_for_gain(q, a, target, "h0", spans["h0"], fast=fast, effects=v.effects)
            values["theta_v_lambda1"] = theta_v_free
            values["h0_simulation_with_theta_v_lambda1"] = sim["value"]
            h0_txt = (f"h0 = {sim['value'] * 1e3:.3g} mm (x{sim['value'] / p.h0:.2f}, tau_v = "
                      f"{_ms(laws.valve_time_constant(q.replace(h0=sim['value'])))})"
                      if math.isfinite(sim["value"]) else
                      f"no h0 in x{spans['h0'][0]:g}..x{spans['h0'][1]:g} (best {sim['best_gain_db']:.1f} dB)")
            text.append(f"no single change does it in simulation; with theta_v = {math.degrees(theta_v_free):.2f} deg "
                        f"(lambda = 1 at {target:.0f} Hz) it takes {h0_txt}")
            if not math.isfinite(sim["value"]):
                # why: the stepper's own gain at the target, simulated against Eq. 7
                from . import frequency

                q_best = q.replace(h0=sim["best_value"])
                parts = frequency.sweep(q_best, v.effects, [a], [target], progress=False).parts
                lin = abs(control_response(theory.stepper_model(q_best), target))
                g_step = 20 * math.log10(abs(parts["stepper"][0]))
                values["stepper_gain_db_simulated"] = g_step
                values["stepper_gain_db_linear"] = 20 * math.log10(lin)
                text.append(f"there the stepper's simulated gain is {g_step:+.1f} dB against Eq. 7's "
                            f"{20 * math.log10(lin):+.1f} dB: T_m sin(Z phi) saturates at this amplitude, so the "
                            f"stepper too would have to be stiffer")
        out[a] = {"text": text, "values": values}
    return out


def _bode_figure_data(v: _Valves, sims: dict) -> dict:
    """The simulated dwells of the base valve at 25 % and 100 % and the theory's curves."""
    curves = {}
    for (name, a), s in sims.items():
        if name != "paper":
            continue
        f = np.geomspace(s.freqs.min(), s.freqs.max(), 200)
        for version in ("corrected", "corrected-discrete", "printed"):
            fv = f if version != "corrected-discrete" else np.geomspace(f.min(), f.max(), 50)
            curves[(a, version)] = (fv, theory.predicted_response(v.base, a, fv, version, mode="pwm"))
    return {"sims": {a: s for (name, a), s in sims.items() if name == "paper"}, "theory": curves,
            "targets": {0.25: PAPER_VALUES["bandwidth_25_hz"], 1.0: PAPER_VALUES["bandwidth_100_hz"]}}


# ---------------------------------------------------------------------------
# the audit
# ---------------------------------------------------------------------------
#: ticks of the audit's progress bar (its stages, in order of `compute_audit`)
STAGES = 11


@dataclass(frozen=True)
class Audit:
    """Every claim, the data of every figure, and what was audited."""

    claims: tuple[Claim, ...]
    figures: dict                  # figure file name -> the data it is drawn from
    params: ValveParameters
    effects: tuple[Effect, ...]
    fast: bool
    notes: dict                    # numbers quoted in the report's notes
    runtime_s: float


@dataclass(frozen=True)
class AuditReport:
    claims: tuple[Claim, ...]
    figures: dict                  # figure file name -> caption
    runtime_s: float
    path: Path


def compute_audit(params: ValveParameters = PAPER, effects: tuple[Effect, ...] = (), *, fast: bool = False,
                  progress: bool = False) -> Audit:
    """Recompute every claim of the paper (see the module docstring)."""
    from .progress import progress_bar
    from .simulate import simulate_batch

    t_start = time.perf_counter()
    effects = tuple(effects)
    v = _Valves(params, as_printed_twin(params), effects, fast)
    figs: dict = {}
    with progress_bar(STAGES, "audit", progress, unit="stage") as bar:
        steps = simulated_valve_steps(base=v.base, effects=effects)
        bar.update(1)
        boundary = simulated_step_loss_boundary(v.base, fast=fast, effects=effects)
        bar.update(1)
        boundary_printed = simulated_step_loss_boundary(v.printed, fast=fast, effects=effects)
        bar.update(1)
        tabulated = {}
        for name, q in (("paper", v.base), ("paper-as-printed", v.printed)):
            tabulated[name] = int(sum(r.slip_count for r in
                                      simulate_batch(_step_loss_runs(q, [q.theta_v / q.T], effects))))
        bar.update(1)
        sims = {}
        for name, q in (("paper", v.base), ("paper-as-printed", v.printed)):
            for a in (0.25, 1.0):
                sims[(name, a)] = simulated_bandwidth(q, a, fast=fast, effects=effects)
                bar.update(1)
        claims = _k_lambda_rows(v, figs) + _valve_rows(v, figs, steps) + _rate_limiter_rows(v, figs)
        bar.update(1)
        claims += _stepper_rows(v, figs, boundary, boundary_printed, tabulated)
        claims += _bandwidth_rows(v, figs, sims, tabulated, bar)
        bar.update(1)
    notes = {"corrected_25_hz": theory.predicted_bandwidth(v.base, 0.25)[0],
             "corrected_25_sampled_hz": theory.predicted_bandwidth(v.base, 0.25, sampled=True)[0]}
    return Audit(tuple(claims), figs, params, effects, fast, notes, time.perf_counter() - t_start)


def run_audit(out_dir: str | Path, params: ValveParameters = PAPER, effects: tuple[Effect, ...] = (), *,
              fast: bool = False, progress: bool = False) -> AuditReport:
    """Recompute every claim and write audit.md, audit.json and the figures into out_dir
    (created if missing)."""
    from .io import prepare_output_dir
    from .report.audit import write_report

    t_start = time.perf_counter()
    out = prepare_output_dir(out_dir)
    audit = compute_audit(params, effects, fast=fast, progress=progress)
    return write_report(audit, out, t_start)
