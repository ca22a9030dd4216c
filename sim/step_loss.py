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
"""
from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .commands import Sine, check_amplitude, check_frequency
from .effects import Effect
from .errors import Valve2dError
from .frequency import _ladder, parse_number_list, prepare_output_dir
from .model import DEFAULT_TIMESTEP_S
from .parameters import PAPER, ValveParameters
from .simulate import Run, simulate_batch
from .theory import slew_limit, stepper_damping_ratio, stepper_natural_frequency

DEFAULT_AMPLITUDES = (0.10, 0.25, 0.40, 0.55, 0.70, 0.85, 1.00)
DEFAULT_RATE_FACTORS = (1.0, 2.0, 4.0, 8.0)
DEFAULT_POINTS = 14
DEFAULT_F_MIN_HZ = 20.0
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
    nyquist = 0.5 / params.T
    return np.geomspace(min(DEFAULT_F_MIN_HZ, 0.05 * nyquist), 0.9 * nyquist, points)


def _numbers(values, what: str) -> list[float]:
    out = []
    for v in np.atleast_1d(np.asarray(values, dtype=object)).tolist():
        try:
            out.append(float(v))
        except (TypeError, ValueError):
            raise Valve2dError(f"{what} {v!r} is not a number") from None
    return out


def step_loss_map(params: ValveParameters = PAPER, effects: tuple[Effect, ...] = (),
                  amplitudes=DEFAULT_AMPLITUDES, freqs_hz=None, rate_factors=DEFAULT_RATE_FACTORS,
                  mode: str = "pwm", dt: float | None = None, progress: bool = True,
                  nthread: int | None = None) -> StepLossMap:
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
        Integration timestep [s] (default 25 us).
    """
    freqs_hz = default_frequencies(params) if freqs_hz is None else freqs_hz
    amps = sorted({check_amplitude(a, "amplitude") for a in _numbers(amplitudes, "amplitude")})
    nyquist = 0.5 / params.T
    freqs = sorted({check_frequency(f, nyquist, "frequency") for f in _numbers(freqs_hz, "frequency")})
    factors = sorted(set(_numbers(rate_factors, "rate factor")))
    for k in factors:
        if not (math.isfinite(k) and k > 0):
            raise Valve2dError(f"rate factor {k:g} must be a positive number")
    if not amps or not freqs or not factors:
        what = "amplitudes" if not amps else "frequencies" if not freqs else "rate factors"
        raise Valve2dError(f"empty step-loss map: no {what} given")
    h = DEFAULT_TIMESTEP_S if dt is None else float(dt)
    stroke = params.full_stroke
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
    from tqdm import tqdm

    with tqdm(total=len(runs), desc="steploss", unit="run", disable=not progress,
              file=sys.stderr, leave=False) as bar:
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
# summary, CSV, figure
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


def format_summary(result: StepLossMap) -> str:
    p = result.params

    def frac(v):
        return "none" if not math.isfinite(v) else f"{100 * v:.0f} %"

    lines = [
        f"Eq. 23 rate bound: corrected (c = {eq13_constant('corrected'):.3f}) "
        f"{eq23_rate_bound(p, 'corrected'):.1f} rad/s, printed (c = 3.88) {eq23_rate_bound(p, 'printed'):.1f} rad/s; "
        f"rotor slew limit T_m/(B_r+B_s) = {slew_limit(p):.1f} rad/s",
        "| rate factor | theta_v/T [rad/s] | slipped dwells (every cycle) | smallest slipping amplitude "
        "(every cycle) | Eq. 22 corrected A_crit | Eq. 22 printed A_crit |",
        "|---|---|---|---|---|---|",
    ]
    for r in summary(result):
        lines.append(f"| {r['rate_factor']:g} | {r['rate_limit_rad_s']:.1f} "
                     f"| {r['slipped_dwells']}/{r['dwells']} ({r['steady_slipped_dwells']}) "
                     f"| {frac(r['smallest_slipping_frac'])} ({frac(r['smallest_steady_slipping_frac'])}) "
                     f"| {frac(r['eq22_corrected_frac'])} | {frac(r['eq22_printed_frac'])} |")
    return "\n".join(lines)


def write_csv(result: StepLossMap, path: str | Path) -> Path:
    path = Path(path)
    cols = result.columns()
    names = list(cols)
    try:
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for i in range(len(result.slips)):
                w.writerow([int(cols[n][i]) if n in ("slips", "steady_slips", "slipped") else f"{float(cols[n][i]):.8g}"
                            for n in names])
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot write ({exc.strerror})") from None
    return path


def plot_map(result: StepLossMap, path: str | Path) -> Path:
    """One panel per rate factor (amplitude against frequency, slip / no slip, the
    Eq. 21-22 boundaries) and a summary panel against the rate limit (Eq. 22-23)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = result.params
    factors = result.rate_factors
    n = len(factors) + 1
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.0 * ncol, 4.2 * nrow), squeeze=False)
    axes = axes.ravel()
    stroke = p.full_stroke
    f_all = np.unique(result.frequency_hz)
    f_fine = np.geomspace(f_all.min(), f_all.max(), 200)
    for ax, k in zip(axes, factors):
        sel = result.rate_factor == k
        rate = float(result.rate_limit[sel][0])
        ok = sel & ~result.slipped
        steady = sel & (result.steady_slips > 0)
        start_only = sel & result.slipped & ~(result.steady_slips > 0)
        ax.semilogx(result.frequency_hz[ok], 100 * result.amplitude_frac[ok], "o", color="tab:green",
                    ms=5, label="no slip")
        ax.semilogx(result.frequency_hz[start_only], 100 * result.amplitude_frac[start_only], "^",
                    color="tab:orange", ms=6, label="slip at start-up only")
        ax.semilogx(result.frequency_hz[steady], 100 * result.amplitude_frac[steady], "x", color="tab:red",
                    ms=7, mew=2, label="slip every cycle")
        for version, style in (("corrected", "-"), ("printed", ":")):
            a_crit = eq22_critical_amplitude(p, rate, version)
            if math.isfinite(a_crit) and a_crit <= stroke:
                ax.axhline(100 * a_crit / stroke, color="k", ls=style, lw=1,
                           label=f"Eq. 22 ({version})")
        curve = eq21_critical_amplitude(p, rate, f_fine, "corrected") / stroke
        shown = np.where(curve <= 1.05, 100 * curve, np.nan)
        if np.isfinite(shown).any():
            ax.semilogx(f_fine, shown, "--", color="tab:blue", lw=1, label="Eq. 21 (corrected)")
        ax.set_ylim(0, 105)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("amplitude [% of full stroke]")
        ax.set_title(f"rate limit x{k:g} = {rate:.0f} rad/s", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    ax = axes[len(factors)]
    rates = np.array([float(result.rate_limit[result.rate_factor == k][0]) for k in factors])
    for k, rate in zip(factors, rates):
        sel = result.rate_factor == k
        for a in np.unique(result.amplitude_frac[sel]):
            at = sel & (result.amplitude_frac == a)
            if (result.steady_slips[at] > 0).any():
                style = dict(marker="x", color="tab:red", ms=7, mew=2)
            elif result.slipped[at].any():
                style = dict(marker="^", color="tab:orange", ms=6)
            else:
                style = dict(marker="o", color="tab:green", ms=5)
            ax.semilogx([rate], [100 * a], ls="none", **style)
    r_fine = np.geomspace(0.5 * rates.min(), 2.0 * max(rates.max(), eq23_rate_bound(p, "printed")), 300)
    for version, style in (("corrected", "-"), ("printed", ":")):
        bound = eq23_rate_bound(p, version)
        ax.axvline(bound, color="k", ls=style, lw=1, label=f"Eq. 23 ({version}) {bound:.0f} rad/s")
        a_crit = np.array([eq22_critical_amplitude(p, r, version) for r in r_fine]) / stroke
        ax.semilogx(r_fine, np.where(a_crit <= 1.05, 100 * a_crit, np.nan), style, color="tab:blue", lw=1)
    ax.axvline(slew_limit(p), color="tab:orange", lw=1, label=f"slew limit T_m/B {slew_limit(p):.0f} rad/s")
    ax.set_ylim(0, 105)
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("rate limit theta_v / T [rad/s]")
    ax.set_ylabel("amplitude [% of full stroke]")
    ax.set_title("at any frequency: slip every cycle (x), at start-up (^), none (o);\n"
                 "blue: Eq. 22 critical amplitude", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    for extra in axes[n:]:
        extra.set_visible(False)
    fig.suptitle(f"Step-loss map ({result.mode}); markers: simulation", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------------------
# CLI: valve2d steploss
# ---------------------------------------------------------------------------
def configure_parser(p) -> None:
    from .simulate_cli import add_valve_arguments

    p.add_argument("--amplitudes", default=",".join(f"{a:g}" for a in DEFAULT_AMPLITUDES),
                   help="comma-separated amplitudes, fractions of full stroke")
    p.add_argument("--freqs", default=None, metavar="F0:F1:N",
                   help="N log-spaced frequencies from F0 to F1 Hz (default 20 Hz to 0.9/(2T), 14 points)")
    p.add_argument("--rate-factors", default=",".join(f"{k:g}" for k in DEFAULT_RATE_FACTORS),
                   help="multipliers of the rate limit theta_v/T (default 1,2,4,8)")
    add_valve_arguments(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (steploss.csv, steploss.png)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from .frequency import parse_frequencies
    from .simulate_cli import valve_from_args

    params, effects = valve_from_args(args)
    amps = [check_amplitude(a, "--amplitudes: amplitude")
            for a in parse_number_list(args.amplitudes, "--amplitudes", "empty list")]
    factors = parse_number_list(args.rate_factors, "--rate-factors", "empty list")
    for k in factors:
        if not (math.isfinite(k) and k > 0):
            raise Valve2dError(f"--rate-factors: {k:g} must be a positive number")
    freqs = default_frequencies(params) if args.freqs is None else parse_frequencies(args.freqs, params)
    out = prepare_output_dir(args.out)
    result = step_loss_map(params, effects, amps, freqs, factors, args.mode, args.dt,
                           progress=not args.no_progress)
    csv_path = write_csv(result, out / "steploss.csv")
    plot_map(result, out / "steploss.png")
    print(format_summary(result))
    print(f"wrote {csv_path}, {out / 'steploss.png'} ({len(result.slips)} dwells)")
    return 0
