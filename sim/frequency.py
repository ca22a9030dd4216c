"""Frequency response of the simulated valve: sine-dwell sweeps (`valve2d bode`).

Every point of a sweep is one run of the nonlinear simulation driven by
u = A sin(2 pi f t) (experiment `digital`: u is the command of the controller;
experiment `valve`: u is the spool rotation imposed as on the paper's Fig. 4
rig). After the transient, the first harmonic of each signal is fitted by least
squares over a window of WHOLE periods that is also a whole number of
controller samples T, and the response is the ratio of first harmonics:

    H(f) = X1 / (R tan(beta) U1)        (0 dB = the static servo-screw gain)

with the whole valve split into its parts (ratios that multiply back to H):

    command    u -> theta_c   the sampled rate limiter (held command), section 4
    field      u -> theta_m   the field the stepper is given (PWM in `pwm` mode)
    stepper    theta_m -> theta
    valve      theta -> x / (R tan(beta))

Why the window is commensurate with T: a sampled controller turns a sine at f
into components at k/T +- n f. Over a window of N periods that is also M
samples long, all of them are multiples of 1/(M T) and therefore orthogonal to
the fitted harmonics, so aliases and PWM ripple do not leak into the fit. Each
requested frequency f0 is moved to the nearest f = N/(M T) (by at most half a
part in M, M >= 40); the CSV gives both.

The controller's held command and PWM field are piecewise constant; their
harmonics are integrated exactly from the controller's schedule (a sampled
staircase fitted on the integration grid would carry a spurious phase lead of
w dt/2). The continuous signals theta and x are fitted on the grid.

What the continuous Eq. 14 leaves out and the sweep shows (tests/test_frequency.py):
the controller's hold (phase -w T/2, 45 deg at 500 Hz; gain sinc(w T/2)); in
`pwm` mode at amplitudes within a step, the duty-cycle average of the torque
between two steps Z dtheta = 45 deg electrical apart, which grows as
d sin(Z dtheta) rather than d Z dtheta: the small-signal static gain is then
below 0 dB (-0.6 dB at 2 % stroke); and the elastic coupling k_t, which lifts
the gain by ~0.3 dB near 400-500 Hz.

Distortion is the THD of x: sqrt(sum_{k=2..5} |X_k|^2) / |X_1|. Slips are the
teeth the stepper lost during the whole run (transient included).

All points of a sweep go to `simulate_batch` at once; their durations are
rounded up to a common ladder so that many runs share a step count and are
batched together on all cores.

This module computes; `sim/report/bode.py` writes the CSV and the figures and
`sim/cli/bode.py` is the command line (`valve2d bode`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from valve2d.controllers.microstepping import RateLimitedMicrostepper

from .commands import Sine, check_amplitude, check_frequency
from .effects import Effect
from .errors import Valve2dError
from .model import EXPERIMENTS, default_timestep, physics_setup
from .parameters import PAPER, ValveParameters
from .progress import progress_bar
from .simulate import Run, simulate_batch

__all__ = ["DEFAULT_AMPLITUDES", "DEFAULT_POINTS", "DEFAULT_F_MIN_HZ", "DEFAULT_F_MAX_NYQUIST_FRACTION",
           "PAPER_BANDWIDTHS_HZ", "PARTS", "PART_MEANING", "Dwell", "plan_dwell", "harmonics_least_squares",
           "piecewise_constant_harmonic", "SweepResult", "log_frequencies", "default_frequencies", "settle_time",
           "plan_runs", "analyse", "sweep", "first_crossing_log", "bandwidth", "theory_response",
           "theory_bandwidth", "bandwidth_table"]

#: names that moved out of this module, still importable from it
_MOVED = {
    "write_csv": "valve2d.sim.report.bode", "plot_bode": "valve2d.sim.report.bode",
    "plot_bandwidth": "valve2d.sim.report.bode", "format_table": "valve2d.sim.report.bode",
    "parse_number_list": "valve2d.sim.cli.options", "parse_amplitudes": "valve2d.sim.cli.options",
    "parse_frequencies": "valve2d.sim.cli.options", "prepare_output_dir": "valve2d.sim.io",
}


def __getattr__(name):
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

DEFAULT_AMPLITUDES = (0.10, 0.25, 0.50, 1.00)
DEFAULT_POINTS = 30
DEFAULT_F_MIN_HZ = 5.0
#: the default sweep stops at this fraction of the Nyquist frequency 1/(2T): at
#: 1/(2T) itself the sampled sine sin(pi k) is identically zero
DEFAULT_F_MAX_NYQUIST_FRACTION = 0.95
MIN_SETTLE_S = 0.010          # transient discarded: at least this and one period
SETTLE_TIME_CONSTANTS = 8.0   # ... and this many decay times of the slowest linear mode
MIN_WINDOW_S = 0.020          # fit window: at least this (several periods at high f)
MIN_WINDOW_SAMPLES = 40       # so the frequency moves by at most 1/80 of itself
SETTLE_PERIODS_PER_LAMBDA = 1.5   # transient periods per unit lambda when the rate limit binds
HARMONICS = 5                 # THD from harmonics 2..5
#: the paper's reported bandwidths (section 5): (amplitude fraction, f_-3dB [Hz])
PAPER_BANDWIDTHS_HZ = ((0.25, 310.0), (1.00, 81.0))
PARTS = {
    "digital": ("command", "field", "stepper", "valve"),
    "valve": ("valve",),
}
PART_MEANING = {
    "command": "u -> rate-limited command theta_c",
    "field": "u -> field angle theta_m",
    "stepper": "field angle theta_m -> spool angle theta",
    "valve": "theta -> x / (R tan beta)",
}


# ---------------------------------------------------------------------------
# planning the dwells
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Dwell:
    """One sine dwell: the frequency actually used, the window and the duration."""

    requested_hz: float
    frequency_hz: float        # N / (M T)
    periods: int               # N, whole periods in the fit window
    window_samples: int        # M, whole controller samples in the fit window
    duration_samples: int      # run length in controller samples (from the ladder)
    T: float

    @property
    def window_s(self) -> float:
        return self.window_samples * self.T

    @property
    def duration_s(self) -> float:
        return self.duration_samples * self.T


def _ladder(n: int) -> int:
    """Round a sample count up to the ladder 16 * 2^(k/4) so that runs share step counts."""
    k = max(0, math.ceil(4.0 * math.log2(max(n, 16) / 16.0) - 1e-9))
    while round(16 * 2 ** (k / 4)) < n:
        k += 1
    return int(round(16 * 2 ** (k / 4)))


def plan_dwell(frequency_hz: float, T: float, rate_lambda: float = 0.0,
               min_settle_s: float = MIN_SETTLE_S) -> Dwell:
    """The dwell for a requested frequency: a window of N whole periods that is
    also M whole samples (N/(M T) = f, at least `MIN_WINDOW_S` and 1 period),
    after a transient of at least `min_settle_s` (see `settle_time`) and one period.

    When the rate limiter binds (`rate_lambda` = 2 pi f A T / theta_v > 1) the
    limiter's output keeps a memory of its start: in the triangle regime the
    offset of the triangle decays only by about exp(-4.6/lambda) per period
    (measured on the controller), so the transient is then at least
    `SETTLE_PERIODS_PER_LAMBDA` * lambda periods (offset below ~1e-3 of A)."""
    f0 = float(frequency_hz)
    periods = max(1, math.ceil(f0 * MIN_WINDOW_S - 1e-9))
    samples = round(periods / (f0 * T))
    while samples < MIN_WINDOW_SAMPLES:
        periods += 1
        samples = round(periods / (f0 * T))
    samples = max(samples, 2 * periods + 1)        # stay below the Nyquist frequency
    f = periods / (samples * T)
    settle_periods = max(1, math.ceil(SETTLE_PERIODS_PER_LAMBDA * rate_lambda)) if rate_lambda > 1 else 1
    settle = max(min_settle_s, settle_periods / f)
    need = samples + math.ceil(settle / T - 1e-9)
    return Dwell(f0, f, periods, samples, _ladder(need), T)


# ---------------------------------------------------------------------------
# first harmonics
# ---------------------------------------------------------------------------
def harmonics_least_squares(t: np.ndarray, y: np.ndarray, frequency_hz: float,
                            n_harmonics: int = HARMONICS) -> np.ndarray:
    """Complex amplitudes c_k (k = 1..n) of y ~ c_0 + sum_k Re(c_k e^{j k w t}), by
    least squares (normal equations) over the given samples, which should cover
    whole periods. `y` may hold several signals as columns: then one row of
    amplitudes per signal."""
    w = 2.0 * np.pi * frequency_hz
    phase = np.outer(t, w * np.arange(1, n_harmonics + 1))
    design = np.empty((len(t), 2 * n_harmonics + 1))
    design[:, 0] = 1.0
    design[:, 1::2] = np.cos(phase)
    design[:, 2::2] = np.sin(phase)
    coef = np.linalg.solve(design.T @ design, design.T @ np.asarray(y))
    a, b = coef[1::2], coef[2::2]
    return (a - 1j * b).T      # y_k = a cos + b sin = Re((a - j b) e^{j k w t})


def piecewise_constant_harmonic(breakpoints: np.ndarray, values: np.ndarray,
                                frequency_hz: float, t0: float, t1: float) -> complex:
    """Exact first-harmonic amplitude c (y ~ Re(c e^{j w t})) of a piecewise-constant
    signal (values[j] on [bp[j], bp[j+1])) over [t0, t1]: c = 2/(t1-t0) int y e^{-j w t}."""
    w = 2.0 * np.pi * frequency_hz
    lo = np.clip(breakpoints[:-1], t0, t1)
    hi = np.clip(breakpoints[1:], t0, t1)
    v = values[:-1]
    integral = np.sum(v * (np.exp(-1j * w * hi) - np.exp(-1j * w * lo))) / (-1j * w)
    return complex(2.0 * integral / (t1 - t0))


# ---------------------------------------------------------------------------
# the sweep
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepResult:
    """A sine-dwell sweep: one entry per (amplitude, frequency) point."""

    params: ValveParameters
    effects: tuple[Effect, ...]
    experiment: str
    mode: str
    dt: float
    amplitude_frac: np.ndarray      # (n,)
    frequency_hz: np.ndarray        # (n,) frequency used (commensurate with T)
    requested_hz: np.ndarray        # (n,)
    periods: np.ndarray             # (n,) whole periods fitted
    response: np.ndarray            # (n,) complex x / (R tan(beta) u)
    parts: dict = field(default_factory=dict)   # name -> (n,) complex
    distortion: np.ndarray = None   # (n,) THD of x, harmonics 2..5
    slips: np.ndarray = None        # (n,) teeth lost in the run

    @property
    def amplitudes(self) -> tuple[float, ...]:
        return tuple(sorted(set(self.amplitude_frac.tolist())))

    def indices(self, amplitude: float) -> np.ndarray:
        """Points of one amplitude, by increasing frequency."""
        idx = np.nonzero(np.isclose(self.amplitude_frac, amplitude, rtol=0, atol=1e-12))[0]
        if idx.size == 0:
            raise Valve2dError(f"amplitude {amplitude:g} is not in the sweep "
                               f"(amplitudes: {', '.join(f'{a:g}' for a in self.amplitudes)})")
        return idx[np.argsort(self.frequency_hz[idx])]

    def _unwrapped_deg(self, h: np.ndarray) -> np.ndarray:
        out = np.empty(h.shape)
        for a in self.amplitudes:
            idx = self.indices(a)
            out[idx] = np.degrees(np.unwrap(np.angle(h[idx])))
        return out

    @property
    def gain_db(self) -> np.ndarray:
        return 20.0 * np.log10(np.abs(self.response))

    @property
    def phase_deg(self) -> np.ndarray:
        """Phase [deg], unwrapped along frequency for each amplitude."""
        return self._unwrapped_deg(self.response)

    def part_gain_db(self, name: str) -> np.ndarray:
        return 20.0 * np.log10(np.abs(self.parts[name]))

    def part_phase_deg(self, name: str) -> np.ndarray:
        return self._unwrapped_deg(self.parts[name])

    def columns(self) -> dict[str, np.ndarray]:
        cols = {
            "frequency_hz": self.frequency_hz, "amplitude_frac": self.amplitude_frac,
            "gain_db": self.gain_db, "phase_deg": self.phase_deg,
            "distortion": self.distortion, "slips": self.slips,
        }
        for name in self.parts:
            cols[f"{name}_gain_db"] = self.part_gain_db(name)
            cols[f"{name}_phase_deg"] = self.part_phase_deg(name)
        cols["requested_hz"] = self.requested_hz
        cols["periods"] = self.periods
        return cols


def log_frequencies(params: ValveParameters, points: int, f_min_hz: float, nyquist_fraction: float) -> np.ndarray:
    """`points` log-spaced frequencies from f_min (at most 0.05 of the Nyquist frequency
    1/(2T)) to `nyquist_fraction` of it [Hz]: the default grid of every sweep."""
    nyquist = 0.5 / params.T
    return np.geomspace(min(f_min_hz, 0.05 * nyquist), nyquist_fraction * nyquist, points)


def default_frequencies(params: ValveParameters = PAPER, points: int = DEFAULT_POINTS) -> np.ndarray:
    """`points` log-spaced frequencies from 5 Hz to 0.95 of the Nyquist frequency 1/(2T)."""
    return log_frequencies(params, points, DEFAULT_F_MIN_HZ, DEFAULT_F_MAX_NYQUIST_FRACTION)


def _validated(params, effects, amplitudes, freqs_hz, experiment, dt):
    if experiment not in EXPERIMENTS:
        raise Valve2dError(f"unknown experiment '{experiment}' (known: {', '.join(EXPERIMENTS)})")
    amps = []
    for a in np.atleast_1d(np.asarray(amplitudes, dtype=object)).tolist():
        try:
            value = float(a)
        except (TypeError, ValueError):
            raise Valve2dError(f"amplitude {a!r} is not a number") from None
        amps.append(check_amplitude(value, "amplitude", params.full_stroke))
    freqs = []
    nyquist = 0.5 / params.T
    for f in np.atleast_1d(np.asarray(freqs_hz, dtype=object)).tolist():
        try:
            value = float(f)
        except (TypeError, ValueError):
            raise Valve2dError(f"frequency {f!r} is not a number") from None
        freqs.append(check_frequency(value, nyquist, "frequency"))
    if not amps:
        raise Valve2dError("empty sweep: no amplitudes given")
    if not freqs:
        raise Valve2dError("empty sweep: no frequencies given")
    h = default_timestep(physics_setup(params, tuple(effects), experiment)) if dt is None else float(dt)
    if not (math.isfinite(h) and h > 0):
        raise Valve2dError(f"--dt = {dt} s must be a positive number")
    ratio = params.T / h
    if abs(ratio - round(ratio)) > 1e-6 * ratio:
        raise Valve2dError(
            f"--dt = {h:g} s must divide the controller's sample period T = {params.T:g} s "
            f"(T/dt = {ratio:.6g}) so that every fit window holds whole steps")
    return sorted(set(amps)), sorted(set(freqs)), h


def _point_response(result, dwell: Dwell, amplitude: float, experiment: str, mode: str):
    """(H, parts, thd) of one finished run."""
    p = result.run.params
    lead = p.screw_lead
    n_total = len(result.t) - 1
    n_win = int(round(dwell.window_s / result.dt))
    sl = slice(n_total - n_win, n_total)           # whole periods, end point excluded
    t = result.t[sl]
    f = dwell.frequency_hz
    c_u = -1j * amplitude                          # u = A sin(w t) = Re(-j A e^{j w t})
    fitted = harmonics_least_squares(t, np.column_stack([result.x[sl], result.theta[sl]]), f)
    xk, theta1 = fitted[0], fitted[1][0]
    x1 = xk[0]
    thd = float(np.sqrt(np.sum(np.abs(xk[1:]) ** 2)) / abs(x1)) if abs(x1) > 0 else math.nan
    response = x1 / (lead * c_u)
    if experiment == "valve":
        return response, {"valve": response}, thd
    t0, t1 = result.t[sl.start], result.t[n_total]
    controller = RateLimitedMicrostepper.from_parameters(p, mode)
    schedule = controller.schedule(result.run.command, result.run.duration + result.dt)
    tk = schedule.command_times
    stair_bp = np.concatenate([tk, [tk[-1] + p.T]])
    stair_v = np.concatenate([schedule.command, [schedule.command[-1]]])
    c_cmd = piecewise_constant_harmonic(stair_bp, stair_v, f, t0, t1)
    c_field = piecewise_constant_harmonic(schedule.breakpoints, schedule.values, f, t0, t1)
    parts = {
        "command": c_cmd / c_u,
        "field": c_field / c_u,
        "stepper": theta1 / c_field,
        "valve": x1 / (lead * theta1),
    }
    return response, parts, thd


def settle_time(params: ValveParameters, experiment: str = "digital") -> float:
    """Transient to discard [s]: `SETTLE_TIME_CONSTANTS` decay times of the slowest
    linear mode of Eq. 14 (stepper 1/(xi_m w_m), valve tau_v), at least `MIN_SETTLE_S`.
    (With Table 4's J_g = 1.5e-5 the stepper rings for 1/(xi_m w_m) = 3.7 ms.)"""
    from .laws import valve_time_constant

    decay = valve_time_constant(params)
    if experiment == "digital":
        damping = params.B_r + params.B_s
        if damping > 0:
            decay = max(decay, 2.0 * params.J_g / damping)    # 1/(xi_m w_m) = 2 J_g / B
        else:
            decay = math.inf
    if not math.isfinite(decay):
        raise Valve2dError("the stepper has no damping (B_r + B_s = 0): a sine dwell never settles")
    return max(MIN_SETTLE_S, SETTLE_TIME_CONSTANTS * decay)


def plan_runs(params: ValveParameters = PAPER, effects: tuple[Effect, ...] = (),
              amplitudes=DEFAULT_AMPLITUDES, freqs_hz=None, *, experiment: str = "digital",
              mode: str = "pwm", dt: float | None = None):
    """The validated runs of a sweep: (runs, [(amplitude_frac, Dwell)], dt)."""
    freqs_hz = default_frequencies(params) if freqs_hz is None else freqs_hz
    amps, freqs, h = _validated(params, effects, amplitudes, freqs_hz, experiment, dt)
    stroke = params.full_stroke
    settle = settle_time(params, experiment)
    runs, meta = [], []
    for a in amps:
        for f0 in freqs:
            lam = 0.0
            if experiment == "digital":
                lam = 2.0 * math.pi * f0 * a * stroke * params.T / params.theta_v
            d = plan_dwell(f0, params.T, lam, settle)
            runs.append(Run(Sine(a * stroke, d.frequency_hz), d.duration_s, params, tuple(effects),
                            experiment, mode, h, label=f"bode {a:g} of full stroke at {d.frequency_hz:.6g} Hz"))
            meta.append((a, d))
    return runs, meta, h


def analyse(results, meta, params: ValveParameters, effects, experiment: str, mode: str,
            dt: float) -> SweepResult:
    """The SweepResult of finished runs (in the order of `plan_runs`)."""
    stroke = params.full_stroke
    names = PARTS[experiment]
    n = len(results)
    response = np.empty(n, complex)
    parts = {name: np.empty(n, complex) for name in names}
    thd = np.empty(n)
    for i, (r, (a, d)) in enumerate(zip(results, meta)):
        response[i], pr, thd[i] = _point_response(r, d, a * stroke, experiment, mode)
        for name in names:
            parts[name][i] = pr[name]
    return SweepResult(
        params=params, effects=tuple(effects), experiment=experiment, mode=mode, dt=dt,
        amplitude_frac=np.array([a for a, _ in meta]),
        frequency_hz=np.array([d.frequency_hz for _, d in meta]),
        requested_hz=np.array([d.requested_hz for _, d in meta]),
        periods=np.array([d.periods for _, d in meta]),
        response=response, parts=parts, distortion=thd,
        slips=np.array([r.slip_count for r in results]),
    )


def sweep(params: ValveParameters = PAPER, effects: tuple[Effect, ...] = (),
          amplitudes=DEFAULT_AMPLITUDES, freqs_hz=None, *, experiment: str = "digital",
          mode: str = "pwm", dt: float | None = None, progress: bool = True,
          nthread: int | None = None, plan=None) -> SweepResult:
    """Sine-dwell frequency response of the nonlinear simulation.

    Parameters
    ----------
    params : ValveParameters
    effects : tuple of Effect
    amplitudes : sequence of float
        Sine amplitudes as fractions of the full stroke N_0 dtheta, in (0, 1].
    freqs_hz : sequence of float, optional
        Requested frequencies [Hz], in (0, 1/(2T)); default `default_frequencies`.
        Each is moved to the nearest frequency commensurate with T (see module doc).
    experiment : {"digital", "valve"}
        ``digital``: u drives the controller; ``valve``: u is the imposed spool angle.
    mode : {"pwm", "smooth"}
        Controller field realisation (``digital`` only).
    dt : float, optional
        Integration timestep [s]; must divide T. Default: model.default_timestep (50 us).
    progress : bool
        Show a tqdm progress bar (one tick per run).
    nthread : int, optional
        Rollout threads (default: all cores).
    plan : tuple, optional
        `plan_runs(...)` of these same arguments, if already made (the CLI makes it
        first, to check the memory the sweep needs before it starts).

    Returns
    -------
    SweepResult
    """
    runs, meta, h = plan or plan_runs(params, effects, amplitudes, freqs_hz, experiment=experiment, mode=mode,
                                      dt=dt)
    with progress_bar(len(runs), f"bode ({experiment})", progress) as bar:
        results = simulate_batch(runs, nthread=nthread, progress=bar)
    return analyse(results, meta, params, effects, experiment, mode, h)


# ---------------------------------------------------------------------------
# bandwidth
# ---------------------------------------------------------------------------
def first_crossing_log(freqs: np.ndarray, values: np.ndarray, level: float) -> float:
    """First frequency where `values` falls below `level`, by linear interpolation
    in log f between the bracketing points; NaN if it never does or already
    starts below."""
    below = np.nonzero(values < level)[0]
    if below.size == 0 or below[0] == 0:
        return math.nan
    i = below[0]
    lf0, lf1 = math.log(freqs[i - 1]), math.log(freqs[i])
    v0, v1 = values[i - 1], values[i]
    return float(math.exp(lf0 + (level - v0) / (v1 - v0) * (lf1 - lf0)))


def bandwidth(result: SweepResult, amplitude: float) -> tuple[float, float]:
    """(f at -3 dB, f at -90 deg) [Hz] of the sweep at one amplitude, interpolated
    in log f; NaN where the sweep does not reach it (or starts beyond it)."""
    idx = result.indices(amplitude)
    f = result.frequency_hz[idx]
    return (first_crossing_log(f, result.gain_db[idx], -3.0),
            first_crossing_log(f, result.phase_deg[idx], -90.0))


_first_crossing_log = first_crossing_log     # the name before 0.2


# ---------------------------------------------------------------------------
# theory (lazy: sim/theory.py)
# ---------------------------------------------------------------------------
def theory_response(result_or_params, amplitude: float, freqs_hz, version: str,
                    experiment: str = "digital"):
    """The linear theory's x/(R tan(beta) u) (`theory.predicted_response`); for the
    `valve` experiment the first-order valve 1/(tau_v s + 1) (corrected: first
    principles; printed: Eq. 2). None if the theory module is unavailable."""
    p = getattr(result_or_params, "params", result_or_params)
    try:
        from . import theory
    except ImportError:
        return None
    freqs = np.asarray(freqs_hz, dtype=float)
    if experiment == "valve":
        from .laws import valve_time_constant

        tau = valve_time_constant(p) if version == "corrected" else theory.valve_time_constant_printed(p)
        return 1.0 / (1j * 2 * np.pi * freqs * tau + 1.0)
    return theory.predicted_response(p, amplitude, freqs, version)


def theory_bandwidth(params: ValveParameters, amplitude: float, version: str,
                     experiment: str = "digital") -> tuple[float, float]:
    """(f_-3dB, f_-90deg) of the theory; NaN if unavailable."""
    try:
        from . import theory
    except ImportError:
        return math.nan, math.nan
    if experiment == "valve":
        from .laws import valve_time_constant

        tau = valve_time_constant(params) if version == "corrected" else theory.valve_time_constant_printed(params)
        corner = 1.0 / (2 * math.pi * tau)
        return corner, corner
    return theory.predicted_bandwidth(params, amplitude, version)


def bandwidth_table(result: SweepResult) -> list[dict]:
    """Per amplitude: simulated f_-3dB and f_-90deg [Hz], the corrected and printed
    theory's, and the teeth lost over its dwells."""
    rows = []
    for a in result.amplitudes:
        f3, f90 = bandwidth(result, a)
        c3, c90 = theory_bandwidth(result.params, a, "corrected", result.experiment)
        p3, p90 = theory_bandwidth(result.params, a, "printed", result.experiment)
        idx = result.indices(a)
        rows.append({"amplitude_frac": a, "sim_f3db_hz": f3, "sim_f90deg_hz": f90,
                     "corrected_f3db_hz": c3, "corrected_f90deg_hz": c90,
                     "printed_f3db_hz": p3, "printed_f90deg_hz": p90,
                     "slips": int(result.slips[idx].sum())})
    return rows
