"""What each recording of a campaign is, read from its input signal (u for a
`digital` experiment, the imposed theta for a `valve` one) and its sidecar,
never from its file name or free-text description.

1. Rest: the stretches where the input stays constant (within the larger of
   1e-6 of the full stroke and four times the input's own noise) for at least
   REST_MIN_S. The motion is what lies between the first and the last rest
   (or the whole record).
2. Jumps: changes within one sample, larger than ten times that tolerance,
   1 % of the input's span and eight times the median sample-to-sample change
   of the 11 samples around it.
3. Kind, from the motion:
   - `step` / `staircase`: rests joined only by jumps (one / several);
   - `sine`: one line explains >= 98 % of the motion's variance (a dwell);
   - `multisine`: a few lines (found one by one, each refined by least
     squares) explain >= 98 %; periodic when the lines are harmonics of one
     base frequency (a triangle wave is a multisine too);
   - `periodic`: any other shape that repeats (a square or a triangle wave):
     the record shifted by one period lies on itself to 2 % of its variance;
   - `chirp`: the zero-crossing frequency sweeps by more than 1.5x;
   - `ramp`: piecewise linear (second differences vanish but at a few corners);
   - `rest`: no motion at all; `other`: anything else.
4. Amplitude (fraction of the full stroke N_0 dtheta): the sine's amplitude,
   a step's height, otherwise half the span of the motion; the mean level
   and the initial command (a recording may start away from the null).

A periodic recording (sine, periodic multisine) is analysed over its steady
window: whole periods of the base frequency that end where the motion ends,
after a settling time of max(SETTLE_S = 10 ms, one period) from the start of
the motion.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from .spectral import dominant_frequency, harmonic_fit, line_fit, mad_sigma, nice_frequency, sine_fit_sse

__all__ = ["RecordingInfo", "describe", "steady_window", "SETTLE_S", "REST_MIN_S"]

_FIT_MIN_R2 = 0.98
_MAX_LINES = 12
_LINE_MIN_SHARE = 0.003          # a further line must explain 0.3 % of the variance
REST_MIN_S = 0.004               # a rest is at least 4 ms (8 controller periods) long
# start-up skipped before a dwell counts as steady: the stepper settles in a few
# ms (w_m ~ 2 pi 390 Hz, xi_m = 0.35); at least one period and 10 ms
SETTLE_S = 0.010
_MIN_PERIODS = 2.0


@dataclass(frozen=True)
class RecordingInfo:
    """How a recording excites the valve (all times from its first sample)."""

    name: str
    experiment: str                 # "digital" | "valve"
    kind: str                       # sine | multisine | periodic | step | staircase | chirp | ramp | rest | other
    amplitude_frac: float           # sine amplitude, step height, else half the motion's span / stroke
    frequency_hz: float | None      # the base frequency of a periodic recording
    lines_hz: tuple                 # excited lines (sine: (f,); multisine: its lines)
    band_hz: tuple                  # frequencies the input covers
    sample_rate_hz: float           # median rate
    duration: float
    uniform: bool = True            # sample times on a uniform grid (within 1e-3 of a period)
    motion: tuple = (0.0, 0.0)      # (start, stop) of the motion
    rests: tuple = ()               # ((start, stop), ...) of the rest stretches
    jumps: tuple = ()               # times of the input's jumps
    initial_frac: float = 0.0       # input at t = 0 / stroke
    mean_frac: float = 0.0          # mean level of the motion / stroke
    content_key: str = ""           # a hash of the input: orders recordings without their names

    @property
    def periodic(self) -> bool:
        return self.frequency_hz is not None and self.kind in ("sine", "multisine", "periodic")

    @property
    def label(self) -> str:
        a = f"{100 * self.amplitude_frac:.0f} % stroke"
        exp = "" if self.experiment == "digital" else " (valve rig)"
        where = ""
        if abs(self.mean_frac) >= 0.02 and self.kind not in ("step", "staircase", "ramp"):
            where = f" about {100 * self.mean_frac:+.0f} %"
        if self.kind == "sine":
            text = f"sine {a}{where}, {self.frequency_hz:g} Hz"
        elif self.kind == "periodic":
            text = f"periodic {a}{where}, {self.frequency_hz:g} Hz ({len(self.lines_hz)} harmonics)"
        elif self.kind == "multisine":
            text = f"multisine {a}{where}, {len(self.lines_hz)} lines {min(self.lines_hz):g}-{max(self.lines_hz):g} Hz"
        elif self.kind == "chirp":
            text = f"chirp {a}{where}, {self.band_hz[0]:.0f}-{self.band_hz[1]:.0f} Hz"
        elif self.kind == "step":
            text = f"step {a}" + (f" from {100 * self.initial_frac:+.0f} %" if abs(self.initial_frac) >= 0.02 else "")
        elif self.kind == "staircase":
            text = f"staircase of {len(self.jumps)} steps, +-{a}"
        elif self.kind == "ramp":
            text = f"ramp +-{a}"
        elif self.kind == "rest":
            text = f"rest at {100 * self.initial_frac:+.0f} % stroke"
        else:
            text = f"other command +-{a}"
        return text + exp

    @property
    def settle_time(self) -> float:
        """Time after which the motion counts as steady."""
        start = self.motion[0]
        if self.periodic:
            return start + max(SETTLE_S, 1.0 / self.frequency_hz)
        return start + SETTLE_S


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of every run of True in mask."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.nonzero(d == 1)[0]
    stops = np.nonzero(d == -1)[0] - 1
    return list(zip(starts.tolist(), stops.tolist()))


def _rests(t, y, tol) -> list[tuple[int, int]]:
    """Index ranges where y stays within tol of its value at the range start, >= REST_MIN_S."""
    small = np.abs(np.diff(y)) <= tol
    out = []
    for a, b in _runs(small):
        # samples a..b+1 change by <= tol each; split where the drift from the start exceeds tol
        i = a
        while i <= b:
            j = i
            ref = y[i]
            while j <= b and abs(y[j + 1] - ref) <= tol:
                j += 1
            if t[j] - t[i] >= REST_MIN_S:
                out.append((i, j))
            i = j + 1
    return out


def _lines(t, y) -> tuple[list[float], float]:
    """Lines found one by one (each refined by least squares) and the share of variance they explain."""
    yc = y - np.mean(y)
    var = float(np.sum(yc**2))
    if var <= 0:
        return [], 0.0
    freqs: list[float] = []
    resid = yc
    r2 = 0.0
    for _ in range(_MAX_LINES):
        f = dominant_frequency(t, resid, exclude=tuple(freqs))
        if f <= 0 or any(abs(f - g) < 0.5 / (t[-1] - t[0]) for g in freqs):
            break
        trial = freqs + [f]
        c0, c = line_fit(t, yc, trial)
        fitted = c0 + np.real(np.exp(2j * np.pi * np.outer(t, trial)) @ c)
        new_r2 = 1.0 - float(np.sum((yc - fitted) ** 2)) / var
        if new_r2 - r2 < _LINE_MIN_SHARE:
            break
        freqs, r2, resid = trial, new_r2, yc - fitted
        if r2 >= 0.9995:
            break
    if len(freqs) > 1:          # each line refined with the others fitted (Gauss-Seidel on the frequencies)
        span = float(t[-1] - t[0])
        for _ in range(3):
            for j in range(len(freqs)):
                others = freqs[:j] + freqs[j + 1:]
                c0, c = line_fit(t, yc, others)
                part = yc - c0 - np.real(np.exp(2j * np.pi * np.outer(t, others)) @ c)
                f0 = freqs[j]
                best = minimize_scalar(lambda f, part=part: sine_fit_sse(t, part, f)[2],
                                       bounds=(f0 - 0.5 / span, f0 + 0.5 / span), method="bounded",
                                       options={"xatol": 1e-7 * f0})
                freqs[j] = float(best.x)
        c0, c = line_fit(t, yc, freqs)
        fitted = c0 + np.real(np.exp(2j * np.pi * np.outer(t, freqs)) @ c)
        r2 = 1.0 - float(np.sum((yc - fitted) ** 2)) / var
    return sorted(freqs), r2


def _base_frequency(lines: list[float], span: float) -> float | None:
    """The largest f with every line an integer multiple of it (to 0.2 % of f), and
    at least _MIN_PERIODS periods in the span."""
    lo = min(lines)
    for k in range(1, 41):
        f = lo / k
        if f * span < _MIN_PERIODS:
            return None
        if all(abs(g / f - round(g / f)) < 0.002 * round(g / f) + 1e-3 for g in lines):
            ks = [round(g / f) for g in lines]
            f_ref = float(np.sum(np.array(lines) * ks) / np.sum(np.square(ks)))   # least squares
            return f_ref
    return None


def _period_of(t, y, f_dominant) -> float | None:
    """The base frequency of a periodic motion (a square or triangle wave, any repeated
    shape): the candidate f_dominant / k (k = 1..4) whose period shifts the record onto
    itself, y(t + P) = y(t), to within 2 % of its variance, with at least _MIN_PERIODS
    periods in the record."""
    var = float(np.var(y))
    span = float(t[-1] - t[0])
    if var <= 0 or f_dominant <= 0:
        return None
    for k in range(1, 5):
        f = f_dominant / k
        P = 1.0 / f
        if span * f < _MIN_PERIODS:
            break
        m = t + P <= t[-1]
        d = np.interp(t[m] + P, t, y) - y[m]
        if m.sum() > 8 and float(np.mean(d**2)) < 0.04 * var:
            return f
    return None


def _zero_crossing_band(t, y):
    yc = y - np.median(y)
    s = np.signbit(yc)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    if len(idx) < 4:
        return (0.0, 0.0), False
    gaps = np.diff(t[idx])
    inst = 0.5 / gaps
    order = np.argsort(inst)
    share = np.cumsum(gaps[order]) / np.sum(gaps)     # weighted by time, not by crossing count
    pick = lambda q: float(inst[order][min(np.searchsorted(share, q), len(order) - 1)])  # noqa: E731
    monotone = abs(np.corrcoef(np.arange(len(inst)), inst)[0, 1]) > 0.9 if len(inst) > 3 else False
    return (pick(0.02), pick(0.98)), monotone


def _energy_band(t, y, lo_q=0.05, hi_q=0.95) -> tuple[float, float]:
    yc = y - np.linspace(y[0], y[-1], len(y))
    if len(yc) < 8 or not np.any(yc):
        return (0.0, 0.0)
    dt = float(np.median(np.diff(t)))
    spec = np.abs(np.fft.rfft(yc)) ** 2
    f = np.fft.rfftfreq(len(yc), dt)
    c = np.cumsum(spec)
    c /= c[-1]
    return (float(f[np.searchsorted(c, lo_q)]), float(f[min(np.searchsorted(c, hi_q), len(f) - 1)]))


def describe(rec, full_stroke: float) -> RecordingInfo:
    """Kind, amplitude, lines and rests of one recording (from its input signal)."""
    t = rec.t - rec.t[0]
    y = np.asarray(rec.theta if rec.experiment == "valve" else rec.u, dtype=float)
    dts = np.diff(t)
    period = float(np.median(dts))
    fs = 1.0 / period
    uniform = bool(np.max(np.abs(t - np.arange(len(t)) * period)) <= 1e-3 * period)
    duration = float(t[-1])
    span = float(np.ptp(y))
    key = hashlib.sha1(np.round(y / max(full_stroke, 1e-12), 9).tobytes()).hexdigest()[:12]
    base = dict(name=rec.name, experiment=rec.experiment, sample_rate_hz=fs, duration=duration,
                uniform=uniform, initial_frac=float(y[0]) / full_stroke, content_key=key)
    noise = mad_sigma(np.diff(y, 4)) / math.sqrt(70.0) if len(y) > 8 else 0.0
    tol = max(1e-6 * full_stroke, 4.0 * noise)
    if span <= 2 * tol:
        return RecordingInfo(kind="rest", amplitude_frac=0.0, frequency_hz=None, lines_hz=(), band_hz=(0.0, 0.0),
                             motion=(0.0, 0.0), rests=((0.0, duration),), mean_frac=float(np.mean(y)) / full_stroke,
                             **base)
    rest_idx = _rests(t, y, tol)
    rests = tuple((float(t[a]), float(t[b])) for a, b in rest_idx)
    first = rest_idx[0][1] if rest_idx and rest_idx[0][0] == 0 else 0
    last = rest_idx[-1][0] if rest_idx and rest_idx[-1][1] == len(y) - 1 else len(y) - 1
    if last <= first:
        first, last = 0, len(y) - 1
    motion = (float(t[first]), float(t[last]))
    dy = np.abs(np.diff(y))
    from scipy.ndimage import median_filter

    local = median_filter(dy, size=11, mode="nearest")       # the input's own change around each sample
    jump_idx = np.nonzero((dy > max(10 * tol, 0.01 * span)) & (dy > 8.0 * local))[0]
    jumps = tuple(float(t[i + 1]) for i in jump_idx)
    ym, tm = y[first:last + 1], t[first:last + 1]
    mean_frac = float(np.mean(ym)) / full_stroke
    base.update(motion=motion, rests=rests, jumps=jumps, mean_frac=mean_frac)

    # rests joined only by jumps: a step or a staircase
    in_rest = np.zeros(len(y), dtype=bool)
    for a, b in rest_idx:
        in_rest[a:b + 1] = True
    near_jump = np.zeros(len(y), dtype=bool)
    for i in jump_idx:
        near_jump[max(i - 1, 0):i + 3] = True
    if jumps and np.all(in_rest | near_jump):
        if len(jumps) == 1:
            i = int(jump_idx[0])
            height = float(np.median(y[i + 1:i + 1 + max(3, (len(y) - i) // 4)]) - np.median(y[max(0, i - 3):i + 1]))
            return RecordingInfo(kind="step", amplitude_frac=abs(height) / full_stroke, frequency_hz=None,
                                 lines_hz=(), band_hz=_energy_band(t, y), **base)
        return RecordingInfo(kind="staircase", amplitude_frac=0.5 * span / full_stroke, frequency_hz=None,
                             lines_hz=(), band_hz=_energy_band(t, y), **base)

    span_m = float(tm[-1] - tm[0])
    band, monotone = _zero_crossing_band(tm, ym)
    chirp = monotone and band[1] > 1.5 * max(band[0], 1e-9)
    if len(tm) >= 16 and span_m > 0:
        f = dominant_frequency(tm, ym)
        mean, c, sse = sine_fit_sse(tm, ym, f)
        var = float(np.sum((ym - np.mean(ym)) ** 2))
        if var > 0 and 1.0 - sse / var >= _FIT_MIN_R2 and f * span_m >= _MIN_PERIODS:
            f = nice_frequency(f)
            return RecordingInfo(kind="sine", amplitude_frac=abs(c) / full_stroke, frequency_hz=f, lines_hz=(f,),
                                 band_hz=(f, f), **base)
        if len(ym) > 8:
            d2 = np.abs(np.diff(ym, 2))
            corner = d2 > max(10 * tol, 1e-3 * float(np.max(np.abs(np.diff(ym)))))
            if np.mean(corner) < 0.02:
                return RecordingInfo(kind="ramp", amplitude_frac=0.5 * span / full_stroke, frequency_hz=None,
                                     lines_hz=(), band_hz=_energy_band(t, y), **base)
        lines, r2 = _lines(tm, ym) if not chirp else ([], 0.0)
        if len(lines) >= 2 and r2 >= _FIT_MIN_R2:
            f_base = _base_frequency(lines, span_m)
            if f_base is not None:
                lines = [nice_frequency(round(g / f_base) * f_base) for g in lines]
                f_base = nice_frequency(f_base)
            peak = 0.5 * float(np.ptp(ym))
            return RecordingInfo(kind="multisine", amplitude_frac=peak / full_stroke, frequency_hz=f_base,
                                 lines_hz=tuple(lines), band_hz=(min(lines), max(lines)), **base)
        f_base = _period_of(tm, ym, f)
        if f_base is not None:
            ks = np.arange(1, max(2, int((0.45 * fs) // f_base)))[:60]
            c = harmonic_fit(tm[tm >= tm[-1] - math.floor(span_m * f_base) / f_base], ym[tm >= tm[-1] - math.floor(
                span_m * f_base) / f_base], f_base, ks)
            big = [int(k) for k, ck in zip(ks, c) if abs(ck) >= 0.01 * np.max(np.abs(c))]
            lines = tuple(nice_frequency(k * f_base) for k in big[:_MAX_LINES])
            return RecordingInfo(kind="periodic", amplitude_frac=0.5 * float(np.ptp(ym)) / full_stroke,
                                 frequency_hz=nice_frequency(f_base), lines_hz=lines, band_hz=(min(lines), max(lines)),
                                 **base)
    if chirp:
        return RecordingInfo(kind="chirp", amplitude_frac=0.5 * span / full_stroke, frequency_hz=None, lines_hz=(),
                             band_hz=band, **base)
    return RecordingInfo(kind="other", amplitude_frac=0.5 * span / full_stroke, frequency_hz=None, lines_hz=(),
                         band_hz=_energy_band(t, y), **base)


def steady_window(info: RecordingInfo, t: np.ndarray) -> np.ndarray:
    """Boolean mask of the steady part: for a periodic recording whole periods of its
    base frequency ending where the motion ends, after settling; else after settling
    to the end of the motion."""
    t = t - t[0]
    stop = info.motion[1] if info.motion[1] > info.motion[0] else t[-1]
    if not info.periodic:
        return (t >= info.settle_time) & (t <= stop + 1e-12)
    period = 1.0 / info.frequency_hz
    n_periods = math.floor((stop - info.settle_time) / period + 1e-9)
    if n_periods < 1:
        return (t >= info.motion[0]) & (t <= stop + 1e-12)
    start = stop - n_periods * period
    return (t >= start - 1e-12) & (t < stop - 1e-12 + 0.5 * float(np.median(np.diff(t))))
