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
"""
from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from valve2d.controllers.microstepping import RateLimitedMicrostepper

from .commands import Sine, check_amplitude, check_frequency
from .effects import Effect
from .errors import Valve2dError
from .model import DEFAULT_TIMESTEP_S, EXPERIMENTS
from .parameters import PAPER, ValveParameters
from .simulate import Run, simulate_batch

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


def default_frequencies(params: ValveParameters = PAPER, points: int = DEFAULT_POINTS) -> np.ndarray:
    """`points` log-spaced frequencies from 5 Hz to 0.95 of the Nyquist frequency 1/(2T)."""
    nyquist = 0.5 / params.T
    f_max = DEFAULT_F_MAX_NYQUIST_FRACTION * nyquist
    return np.geomspace(min(DEFAULT_F_MIN_HZ, 0.05 * nyquist), f_max, points)


def _validated(params, amplitudes, freqs_hz, experiment, dt):
    if experiment not in EXPERIMENTS:
        raise Valve2dError(f"unknown experiment '{experiment}' (known: {', '.join(EXPERIMENTS)})")
    amps = []
    for a in np.atleast_1d(np.asarray(amplitudes, dtype=object)).tolist():
        try:
            value = float(a)
        except (TypeError, ValueError):
            raise Valve2dError(f"amplitude {a!r} is not a number") from None
        amps.append(check_amplitude(value, "amplitude"))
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
    h = DEFAULT_TIMESTEP_S if dt is None else float(dt)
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
              amplitudes=DEFAULT_AMPLITUDES, freqs_hz=None, experiment: str = "digital",
              mode: str = "pwm", dt: float | None = None):
    """The validated runs of a sweep: (runs, [(amplitude_frac, Dwell)], dt)."""
    freqs_hz = default_frequencies(params) if freqs_hz is None else freqs_hz
    amps, freqs, h = _validated(params, amplitudes, freqs_hz, experiment, dt)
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
          amplitudes=DEFAULT_AMPLITUDES, freqs_hz=None, experiment: str = "digital",
          mode: str = "pwm", dt: float | None = None, progress: bool = True,
          nthread: int | None = None) -> SweepResult:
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
        Integration timestep [s]; must divide T. Default 25 us.
    progress : bool
        Show a tqdm progress bar (one tick per run).
    nthread : int, optional
        Rollout threads (default: all cores).

    Returns
    -------
    SweepResult
    """
    runs, meta, h = plan_runs(params, effects, amplitudes, freqs_hz, experiment, mode, dt)
    from tqdm import tqdm

    with tqdm(total=len(runs), desc=f"bode ({experiment})", unit="run", disable=not progress,
              file=sys.stderr, leave=False) as bar:
        results = simulate_batch(runs, nthread=nthread, progress=bar)
    return analyse(results, meta, params, effects, experiment, mode, h)


# ---------------------------------------------------------------------------
# bandwidth
# ---------------------------------------------------------------------------
def _first_crossing_log(freqs: np.ndarray, values: np.ndarray, level: float) -> float:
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
    return (_first_crossing_log(f, result.gain_db[idx], -3.0),
            _first_crossing_log(f, result.phase_deg[idx], -90.0))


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


# ---------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------
def write_csv(result: SweepResult, path: str | Path) -> Path:
    path = Path(path)
    cols = result.columns()
    names = list(cols)
    try:
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for i in range(len(result.frequency_hz)):
                row = []
                for name in names:
                    v = cols[name][i]
                    row.append(int(v) if name in ("slips", "periods") else f"{float(v):.8g}")
                w.writerow(row)
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot write ({exc.strerror})") from None
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_bode(result: SweepResult, path: str | Path) -> Path:
    """Gain and phase against frequency, one curve per amplitude, theory dashed."""
    plt = _plt()
    fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True)
    f_fine = np.geomspace(result.frequency_hz.min(), result.frequency_hz.max(), 300)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, a in enumerate(result.amplitudes):
        c = colours[k % len(colours)]
        idx = result.indices(a)
        f = result.frequency_hz[idx]
        ax_g.semilogx(f, result.gain_db[idx], "o-", color=c, ms=3.5, lw=1.4,
                      label=f"simulation, {100 * a:g} % stroke")
        ax_p.semilogx(f, result.phase_deg[idx], "o-", color=c, ms=3.5, lw=1.4)
        for version, style in (("corrected", "--"), ("printed", ":")):
            h = theory_response(result, a, f_fine, version, result.experiment)
            if h is None:
                continue
            ax_g.semilogx(f_fine, 20 * np.log10(np.abs(h)), style, color=c, lw=1,
                          label=f"theory ({version}), {100 * a:g} %")
            ax_p.semilogx(f_fine, np.degrees(np.unwrap(np.angle(h))), style, color=c, lw=1)
    for ax in (ax_g, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    ax_g.axhline(-3.0, color="grey", lw=0.8)
    ax_p.axhline(-90.0, color="grey", lw=0.8)
    ax_g.set_ylabel("gain x / (R tan(beta) u) [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_g.set_ylim(bottom=max(ax_g.get_ylim()[0], -40))
    what = "digital valve u -> x" if result.experiment == "digital" else "2D valve theta -> x (imposed rotation)"
    ax_g.set_title(f"Frequency response, {what} ({result.mode if result.experiment == 'digital' else 'Fig. 4 rig'})")
    ax_g.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def bandwidth_table(result: SweepResult) -> list[dict]:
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


def plot_bandwidth(result: SweepResult, path: str | Path) -> Path:
    """f_-3dB against amplitude: simulation, corrected and printed theory, the paper's points."""
    plt = _plt()
    rows = bandwidth_table(result)
    fig, ax = plt.subplots(figsize=(7, 5))
    amps = np.array([r["amplitude_frac"] for r in rows])
    ax.plot(100 * amps, [r["sim_f3db_hz"] for r in rows], "o-", lw=1.6, label="simulation (-3 dB)")
    ax.plot(100 * amps, [r["sim_f90deg_hz"] for r in rows], "s-", lw=1, ms=4, alpha=0.7,
            label="simulation (-90 deg)")
    fine = np.geomspace(max(0.02, 0.5 * amps.min()), 1.0, 12)
    for version, style in (("corrected", "--"), ("printed", ":")):
        vals = [theory_bandwidth(result.params, a, version, result.experiment)[0] for a in fine]
        if np.all(np.isnan(vals)):
            continue
        ax.plot(100 * fine, vals, style, lw=1.2, label=f"theory ({version}), -3 dB")
    if result.experiment == "digital":
        pa, pf = zip(*PAPER_BANDWIDTHS_HZ)
        ax.plot(100 * np.array(pa), pf, "k*", ms=12, label="paper (reported)")
        try:
            from .theory import rate_limit_ceiling_deg_hz

            ceiling = rate_limit_ceiling_deg_hz(result.params)
            stroke_deg = math.degrees(result.params.full_stroke)
            ax.plot(100 * fine, ceiling / (fine * stroke_deg), color="grey", lw=0.8,
                    label=f"rate-limit ceiling f A = {ceiling:.0f} deg Hz")
        except ImportError:
            pass
    ax.set_xlabel("amplitude [% of full stroke]")
    ax.set_ylabel("bandwidth [Hz]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Bandwidth against amplitude")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def format_table(rows: list[dict]) -> str:
    def fmt(v):
        return "n/a" if v is None or not math.isfinite(v) else f"{v:.1f}"

    lines = ["| amplitude [% stroke] | sim f_-3dB [Hz] | sim f_-90deg [Hz] | corrected theory f_-3dB [Hz] "
             "| printed theory f_-3dB [Hz] | slips |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {100 * r['amplitude_frac']:g} | {fmt(r['sim_f3db_hz'])} | {fmt(r['sim_f90deg_hz'])} "
                     f"| {fmt(r['corrected_f3db_hz'])} | {fmt(r['printed_f3db_hz'])} | {r['slips']} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# CLI: valve2d bode
# ---------------------------------------------------------------------------
def parse_number_list(text: str, option: str, empty: str) -> list[float]:
    """'a,b,c' -> [a, b, c] for a CLI option; `empty` says what an empty list means."""
    items = [s.strip() for s in str(text).split(",") if s.strip()]
    if not items:
        raise Valve2dError(f"{option}: {empty}")
    out = []
    for s in items:
        try:
            out.append(float(s))
        except ValueError:
            raise Valve2dError(f"{option}: '{s}' is not a number") from None
    return out


def parse_amplitudes(text: str) -> list[float]:
    return [check_amplitude(value, "--amplitudes: amplitude")
            for value in parse_number_list(text, "--amplitudes", "empty sweep, give e.g. 0.1,0.25,0.5,1")]


def parse_frequencies(text: str, params: ValveParameters) -> np.ndarray:
    """'F0:F1:N' -> N log-spaced frequencies from F0 to F1 [Hz]."""
    fields_ = str(text).split(":")
    if len(fields_) != 3:
        raise Valve2dError(f"--freqs expects F0:F1:N (Hz, Hz, number of points), got '{text}'")
    try:
        f0, f1 = float(fields_[0]), float(fields_[1])
    except ValueError:
        raise Valve2dError(f"--freqs: '{text}': F0 and F1 must be numbers [Hz]") from None
    try:
        n = int(fields_[2])
    except ValueError:
        raise Valve2dError(f"--freqs: '{text}': N must be a whole number of points") from None
    if n < 1:
        raise Valve2dError(f"--freqs: empty sweep (N = {n} points)")
    nyquist = 0.5 / params.T
    check_frequency(f0, nyquist, "--freqs: F0")
    check_frequency(f1, nyquist, "--freqs: F1")
    return np.geomspace(f0, f1, n)


def prepare_output_dir(path: str | Path) -> Path:
    """Create the output folder and make sure it can be written to."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".valve2d_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise Valve2dError(f"{out}: cannot write to the output folder ({exc.strerror})") from None
    return out


def configure_parser(p) -> None:
    from .simulate_cli import add_valve_arguments

    p.add_argument("--amplitudes", default=",".join(f"{a:g}" for a in DEFAULT_AMPLITUDES),
                   help="comma-separated amplitudes, fractions of full stroke (default 0.1,0.25,0.5,1)")
    p.add_argument("--freqs", default=None, metavar="F0:F1:N",
                   help="N log-spaced frequencies from F0 to F1 Hz (default 5 Hz to 0.95/(2T), 30 points)")
    p.add_argument("--experiment", default="digital", choices=list(EXPERIMENTS),
                   help="digital: u -> controller -> valve; valve: spool rotation imposed (paper Fig. 4)")
    add_valve_arguments(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (CSV, Bode and bandwidth plots)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from .simulate_cli import valve_from_args

    params, effects = valve_from_args(args)
    amps = parse_amplitudes(args.amplitudes)
    freqs = default_frequencies(params) if args.freqs is None else parse_frequencies(args.freqs, params)
    out = prepare_output_dir(args.out)
    result = sweep(params, effects, amps, freqs, args.experiment, args.mode, args.dt,
                   progress=not args.no_progress)
    csv_path = write_csv(result, out / "bode.csv")
    plot_bode(result, out / "bode.png")
    plot_bandwidth(result, out / "bandwidth.png")
    rows = bandwidth_table(result)
    print(format_table(rows))
    if result.experiment == "digital":
        print("paper (reported): " + ", ".join(f"{f:g} Hz at {100 * a:g} %" for a, f in PAPER_BANDWIDTHS_HZ))
    total_slips = int(result.slips.sum())
    if total_slips:
        print(f"valve2d: warning: the stepper lost steps in {int((result.slips > 0).sum())} of "
              f"{len(result.slips)} dwells ({total_slips} teeth in all)", file=sys.stderr)
    print(f"wrote {csv_path}, {out / 'bode.png'}, {out / 'bandwidth.png'} "
          f"({len(result.frequency_hz)} dwells)")
    return 0
