"""Where the stepper loses steps: the step-loss map (`valve2d steploss`).

Sine dwells u = A sin(2 pi f t) of the nonlinear simulation over amplitude x
frequency, repeated with the controller's rate limit theta_v/T scaled by
`rate_factors` (theta_v multiplied, T kept). A dwell "slips" when the
simulation counts a lost tooth (|Z (theta_m - theta_r)| crossing pi, docs/physics.md
section 2) anywhere in the run, start-up included: the sine starts at full
slope, as a rig's would. Slips after the start-up (after one period and at
least 10 ms) are counted apart as `steady_slips`: those recur every cycle.

The map is set against the paper's step-loss analysis (appendix), in both its
printed and its corrected form:

    Eq. 22   A0 / sqrt(tau^2 w_m^2 + 1) / (2 xi_m) < pi / Z,   tau = c T A0 / theta_v   (Eq. 13)

For tau w_m >> 1 the amplitude drops out and Eq. 22 becomes the rate bound

    Eq. 23   theta_v / T < 2 pi c xi_m w_m / Z

which is the paper's 7.76 pi xi_m w_m / Z with the printed c = 3.88. Eq. 13's
constant is about 0.63, not 3.88: with the paper's own describing-function
point (gain 0.701 at lambda = 1.614), w tau = sqrt(1/0.701^2 - 1) and
w = lambda theta_v/(A T) give c = 0.630; 3.88 = 2 pi/1.614 is w tau = 1 at
lambda = 1.614 with the 2 pi of lambda = 2 pi f A T/theta_v dropped, i.e. the
corrected constant times 2 pi (to 2 %). The corrected Eq. 23,
1.26 pi xi_m w_m / Z, is therefore 3.88/0.630 = 6.2 times tighter than printed.

Solved for the amplitude, Eq. 22 gives the critical amplitude above which the
analysis predicts slips at the worst frequency w = w_m:

    L = 2 xi_m pi / Z,   A_crit = L / sqrt(1 - (L c w_m T/theta_v)^2)

(no critical amplitude when theta_v/T is below the Eq. 23 bound). Eq. 21 gives
the frequency-dependent version, drawn as a curve on the map:

    A0 / sqrt(tau^2 w^2 + 1) * (w/w_m)^2 / sqrt((1 - (w/w_m)^2)^2 + 4 xi_m^2 (w/w_m)^2) < pi / Z

A third, independent limit is the rotor's synchronous slew rate T_m/(B_r + B_s)
(docs/physics.md section 2): a command ramping faster than that cannot be followed.

This module computes; `sim/report/steploss.py` writes the CSV, the figure and the
summary table, and `sim/cli/steploss.py` is the command line (`valve2d steploss`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .commands import Sine, check_amplitude, check_frequency
from .effects import Effect
from .errors import Valve2dError
from .frequency import _ladder, log_frequencies
from .model import default_timestep, physics_setup
from .parameters import PAPER, ValveParameters
from .progress import progress_bar
from .simulate import Run, simulate_batch
from .theory import slew_limit, stepper_damping_ratio, stepper_natural_frequency

__all__ = ["DEFAULT_AMPLITUDES", "DEFAULT_RATE_FACTORS", "DEFAULT_POINTS", "DEFAULT_F_MIN_HZ",
           "DEFAULT_F_MAX_NYQUIST_FRACTION", "EQ13_CONSTANT_PRINTED", "eq13_constant", "eq23_rate_bound",
           "eq22_critical_amplitude", "eq21_critical_amplitude", "StepLossMap", "default_frequencies",
           "plan_map", "step_loss_map", "summary", "slew_limit"]

#: names that moved out of this module, still importable from it
_MOVED = {"format_summary": "valve2d.sim.report.steploss", "write_csv": "valve2d.sim.report.steploss",
          "plot_map": "valve2d.sim.report.steploss"}


def __getattr__(name):
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

DEFAULT_AMPLITUDES = (0.10, 0.25, 0.40, 0.55, 0.70, 0.85, 1.00)
DEFAULT_RATE_FACTORS = (1.0, 2.0, 4.0, 8.0)
DEFAULT_POINTS = 14
DEFAULT_F_MIN_HZ = 20.0
DEFAULT_F_MAX_NYQUIST_FRACTION = 0.9
MIN_DWELL_S = 0.030          # each dwell lasts at least this ...
MIN_DWELL_PERIODS = 6        # ... and this many periods
START_UP_S = 0.010           # slips after max(this, one period) are steady-state slips
#: Eq. 13 as printed
EQ13_CONSTANT_PRINTED = 3.88
#: the paper's own describing-function point for Eq. 13 (section 4)
_PAPER_LAMBDA, _PAPER_GAIN = 1.614, 0.701


# ---------------------------------------------------------------------------
# the paper's bound, printed and corrected
# ---------------------------------------------------------------------------
def eq13_constant(version: str = "corrected") -> float:
    """c of Eq. 13 (tau = c T A / theta_v): 3.88 as printed; corrected, the value
    at the paper's own point (|N| = 0.701 at lambda = 1.614) without the dropped
    2 pi: c = sqrt(1/0.701^2 - 1) / 1.614 = 0.630."""
    if version == "printed":
        return EQ13_CONSTANT_PRINTED
    if version != "corrected":
        raise Valve2dError(f"unknown version '{version}' (known: printed, corrected)")
    try:
        from .describing_function import first_order_constant

        return first_order_constant(_PAPER_LAMBDA, _PAPER_GAIN)
    except ImportError:
        return math.sqrt(1.0 / _PAPER_GAIN**2 - 1.0) / _PAPER_LAMBDA


def _stepper(p: ValveParameters) -> tuple[float, float]:
    """(w_m, xi_m) of Eq. 8-9 (rigid coupling, electrical damping in B_r)."""
    return stepper_natural_frequency(p), stepper_damping_ratio(p)


def eq23_rate_bound(p: ValveParameters, version: str = "corrected") -> float:
    """Eq. 23: the largest rate limit theta_v/T [rad/s] free of step loss,
    2 pi c xi_m w_m / Z (printed: 7.76 pi xi_m w_m / Z)."""
    w_m, xi_m = _stepper(p)
    return 2.0 * math.pi * eq13_constant(version) * xi_m * w_m / p.Z


def eq22_critical_amplitude(p: ValveParameters, rate_limit: float, version: str = "corrected") -> float:
    """Eq. 22 solved for A0 [rad]: the amplitude above which slips are predicted
    (at w = w_m), L / sqrt(1 - (L c w_m / rate)^2), L = 2 xi_m pi / Z; inf when
    `rate_limit` [rad/s] is below the Eq. 23 bound."""
    w_m, xi_m = _stepper(p)
    c = eq13_constant(version)
    lag_limit = 2.0 * xi_m * math.pi / p.Z
    q = lag_limit * c * w_m / rate_limit
    return math.inf if q >= 1.0 else lag_limit / math.sqrt(1.0 - q * q)


def eq21_critical_amplitude(p: ValveParameters, rate_limit: float, frequency_hz,
                            version: str = "corrected") -> np.ndarray:
    """Eq. 21 solved for A0 [rad] at each frequency (inf where no amplitude slips)."""
    w_m, xi_m = _stepper(p)
    c = eq13_constant(version)
    w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)
    r = w / w_m
    lag_gain = r**2 / np.sqrt((1 - r**2) ** 2 + 4 * xi_m**2 * r**2)
    lag_limit = (math.pi / p.Z) / lag_gain
    q = lag_limit * c * w / rate_limit
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(q >= 1.0, np.inf, lag_limit / np.sqrt(np.maximum(1.0 - q * q, 1e-300)))



# ---------------------------------------------------------------------------
# the map
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class StepLossMap:
    """One dwell per (rate factor, amplitude, frequency)."""

    params: ValveParameters
    effects: tuple[Effect, ...]
    mode: str
    dt: float
    amplitude_frac: np.ndarray
    frequency_hz: np.ndarray
    rate_factor: np.ndarray
    rate_limit: np.ndarray         # theta_v / T of the dwell [rad/s]
    slips: np.ndarray              # teeth lost in the dwell
    steady_slips: np.ndarray       # teeth lost after the start-up
    first_slip_s: np.ndarray       # time of the first slip [s] (NaN: none)
    duration_s: np.ndarray

    @property
    def slipped(self) -> np.ndarray:
        return self.slips > 0

    @property
    def rate_factors(self) -> tuple[float, ...]:
        return tuple(sorted(set(self.rate_factor.tolist())))

    def columns(self) -> dict[str, np.ndarray]:
        p = self.params
        pred = {v: np.array([eq22_critical_amplitude(p, r, v) for r in self.rate_limit]) / p.full_stroke
                for v in ("corrected", "printed")}
        return {
            "rate_factor": self.rate_factor, "rate_limit_rad_s": self.rate_limit,
            "amplitude_frac": self.amplitude_frac, "frequency_hz": self.frequency_hz,
            "slips": self.slips, "steady_slips": self.steady_slips,
            "slipped": self.slipped.astype(int),
            "first_slip_s": self.first_slip_s, "duration_s": self.duration_s,
            "eq22_corrected_critical_frac": pred["corrected"],
            "eq22_printed_critical_frac": pred["printed"],
        }


def default_frequencies(params: ValveParameters = PAPER, points: int = DEFAULT_POINTS) -> np.ndarray:
    """`points` log-spaced frequencies from 20 Hz to 0.9 of the Nyquist frequency 1/(2T)."""
    return log_frequencies(params, points, DEFAULT_F_MIN_HZ, DEFAULT_F_MAX_NYQUIST_FRACTION)


def _numbers(values, what: str) -> list[float]:
    out = []
    for v in np.atleast_1d(np.asarray(values, dtype=object)).tolist():
        try:
            out.append(float(v))
        except (TypeError, ValueError):
            raise Valve2dError(f"{what} {v!r} is not a number") from None
    return out


def plan_map(params: ValveParameters = PAPER, effects: tuple[Effect, ...] = (),
             amplitudes=DEFAULT_AMPLITUDES, freqs_hz=None, rate_factors=DEFAULT_RATE_FACTORS,
             *, mode: str = "pwm", dt: float | None = None):
    """The validated runs of a map: (runs, [(rate factor, rate limit, amplitude, frequency,
    duration)], dt)."""
    freqs_hz = default_frequencies(params) if freqs_hz is None else freqs_hz
    stroke = params.full_stroke
    amps = sorted({check_amplitude(a, "amplitude", stroke) for a in _numbers(amplitudes, "amplitude")})
    nyquist = 0.5 / params.T
    freqs = sorted({check_frequency(f, nyquist, "frequency") for f in _numbers(freqs_hz, "frequency")})
    factors = sorted(set(_numbers(rate_factors, "rate factor")))
    for k in factors:
        if not (math.isfinite(k) and k > 0):
            raise Valve2dError(f"rate factor {k:g} must be a positive number")
    if not amps or not freqs or not factors:
        what = "amplitudes" if not amps else "frequencies" if not freqs else "rate factors"
        raise Valve2dError(f"empty step-loss map: no {what} given")
    h = default_timestep(physics_setup(params, tuple(effects), "digital")) if dt is None else float(dt)
    runs, meta = [], []
    for k in factors:
        try:
            pk = params.replace(theta_v=params.theta_v * k)
        except Valve2dError as exc:
            raise Valve2dError(f"rate factor {k:g}: {exc}") from None
        for a in amps:
            for f in freqs:
                samples = _ladder(math.ceil(max(MIN_DWELL_S, MIN_DWELL_PERIODS / f) / params.T - 1e-9))
                duration = samples * params.T
                runs.append(Run(Sine(a * stroke, f), duration, pk, tuple(effects), "digital", mode, h,
                                label=f"steploss x{k:g} rate, {a:g} stroke, {f:.4g} Hz"))
                meta.append((k, pk.theta_v / pk.T, a, f, duration))
    return runs, meta, h


def step_loss_map(params: ValveParameters = PAPER, effects: tuple[Effect, ...] = (),
                  amplitudes=DEFAULT_AMPLITUDES, freqs_hz=None, rate_factors=DEFAULT_RATE_FACTORS,
                  *, mode: str = "pwm", dt: float | None = None, progress: bool = True,
                  nthread: int | None = None, plan=None) -> StepLossMap:
    """Simulate the sine dwells of the map, all batched in one `simulate_batch`.

    Parameters
    ----------
    params, effects : the valve
    amplitudes : sequence of float
        Fractions of full stroke, in (0, 1].
    freqs_hz : sequence of float, optional
        Frequencies [Hz] in (0, 1/(2T)); default 14 log-spaced from 20 Hz to 0.9/(2T).
    rate_factors : sequence of float
        Multipliers of theta_v (the rate limit theta_v/T scales with them).
    mode : {"pwm", "smooth"}
    dt : float, optional
        Integration timestep [s] (default: model.default_timestep, 50 us).
    progress : bool
        A progress bar on stderr (one tick per dwell).
    nthread : int, optional
        Rollout threads (default: all cores).
    plan : tuple, optional
        `plan_map(...)` of these same arguments, if already made.
    """
    runs, meta, h = plan or plan_map(params, effects, amplitudes, freqs_hz, rate_factors, mode=mode, dt=dt)
    with progress_bar(len(runs), "steploss", progress) as bar:
        results = simulate_batch(runs, nthread=nthread, progress=bar)
    first, steady = [], []
    for r, m in zip(results, meta):
        hit = np.nonzero(r.slips > 0)[0]
        first.append(r.t[hit[0]] if hit.size else math.nan)
        start_up = np.searchsorted(r.t, max(START_UP_S, 1.0 / m[3]))
        steady.append(r.slip_count - int(r.slips[min(start_up, len(r.t) - 1)]))
    col = lambda j: np.array([m[j] for m in meta])  # noqa: E731
    return StepLossMap(params=params, effects=tuple(effects), mode=mode, dt=h,
                       amplitude_frac=col(2), frequency_hz=col(3), rate_factor=col(0),
                       rate_limit=col(1), slips=np.array([r.slip_count for r in results]),
                       steady_slips=np.array(steady),
                       first_slip_s=np.array(first), duration_s=col(4))


# ---------------------------------------------------------------------------
# summary
# ---------------------------------------------------------------------------
def summary(result: StepLossMap) -> list[dict]:
    """Per rate factor: slipped dwells, the smallest slipping amplitude, the bounds."""
    p = result.params
    rows = []
    for k in result.rate_factors:
        sel = result.rate_factor == k
        rate = float(result.rate_limit[sel][0])
        slipped = result.slipped[sel]
        amps = result.amplitude_frac[sel][slipped]
        steady_amps = result.amplitude_frac[sel][result.steady_slips[sel] > 0]
        rows.append({
            "rate_factor": k, "rate_limit_rad_s": rate,
            "slipped_dwells": int(slipped.sum()), "dwells": int(sel.sum()),
            "smallest_slipping_frac": float(amps.min()) if amps.size else math.nan,
            "steady_slipped_dwells": int((result.steady_slips[sel] > 0).sum()),
            "smallest_steady_slipping_frac": float(steady_amps.min()) if steady_amps.size else math.nan,
            "eq22_corrected_frac": eq22_critical_amplitude(p, rate, "corrected") / p.full_stroke,
            "eq22_printed_frac": eq22_critical_amplitude(p, rate, "printed") / p.full_stroke,
            "below_eq23_corrected": rate < eq23_rate_bound(p, "corrected"),
            "below_eq23_printed": rate < eq23_rate_bound(p, "printed"),
            "below_slew_limit": rate < slew_limit(p),
        })
    return rows
