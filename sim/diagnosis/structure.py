"""Acceptance by structure: does what a model leaves in the residual look like
the noise? (docs/recordings.md section 3, `remaining`)

A residual can be small and still carry the signature of physics the model
lacks, or of a hypothesis that cannot produce what the data show (a delay
changes no gain; a gain adds no phase). So after a model, every comparison
block (one recording, one signal: the band-limited residual with the
nuisances profiled out) is taken apart into components, each tested against
the noise spectrum of that block (noise.py) at the place it lives:

- periodic recordings (sine dwells, periodic multisines), steady window of
  length T_w: the residual's complex amplitude c_k at every harmonic k f of
  the base frequency in the band (least squares at the samples' own times).
  Noise alone gives E|c_k|^2 = 2 S(k f) |H(k f)|^2 / T_w, so
  rho_k = |c_k|^2 / E|c_k|^2 is F(2, nu_S)-distributed (nu_S: the noise
  estimate's degrees of freedom there).
  * at an excited line (the sine itself, each line of a multisine): the
    first-harmonic response error c_rec/c_model - 1 = c_k/c_model,k, read as
    a gain error |.| - 1 and a phase error arg(.), each with its standard error;
  * the other harmonics, odd and even apart (distortion: friction, backlash,
    a dead band), with the residual's period mean over the cycle (velocity
    reversals, mid-stroke, flanks) as the description of where it sits;
  * the start-up transient before the steady window.
- other recordings (steps, staircases, ramps, chirps, anything): the residual
  spectrum against the noise spectrum in octave bands up to the band limit
  (Hann periodogram, F-test per band), with the time the residual spends in
  the input's transitions and on its plateaus as the description; the
  plateaus' mean levels against the noise of a mean (a static error). Nothing
  is tested below the lowest frequency the noise estimate resolves
  (noise.NoiseSpectrum.resolved_hz): there the noise is extrapolated, and a
  coloured noise cannot be told from a slow misfit.
- above the band: the power the model lacks (highband.py).

A component is structure when it is significant, z > STRUCTURE_Z (the F
tail probability read as a normal quantile), and larger than the model-form
allowance: its RMS (or, at an excited line, the relative response error)
above MODEL_FORM_FLOOR of the signal, the simulator's certified accuracy
(above the band, where honest implementations differ in PWM ripple and that
accuracy is not certified, RECORDING_TOLERANCE): model-form error below that
is never stated as structure, and is never
hidden above it. `remaining` aggregates the structure per signal and kind
over the recordings into the docs/recordings.md entries: signal, recordings,
band, signature in words, size against noise. The same function judges the
nominal model, the vocabulary's final model and, later, a model with a
discovered term.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import f as f_dist
from scipy.stats import norm

from .describe import RecordingInfo, steady_window
from .noise import MODEL_FORM_FLOOR, RECORDING_TOLERANCE, Z_SIGNIFICANT, BandLimit, NoiseSpectrum
from .result import pct
from .result import rounded as _rounded
from .spectral import harmonic_fit

__all__ = ["STRUCTURE_Z", "ResidualBlock", "Component", "Structure", "components", "remaining",
           "residual_blocks", "model_structure", "z_of_f", "cycle_regions"]

STRUCTURE_Z = Z_SIGNIFICANT
_TRANSITION_S = 0.015          # after a jump of the input, the valve is in transition
_REGION_HALF_WIDTH_DEG = 30.0
_MIN_WINDOW_S = 0.005
_Z_CAP = 38.0


def z_of_f(ratio: float, dof_num: float, dof_den: float) -> float:
    """The normal quantile of the upper tail of F(dof_num, dof_den) at `ratio`."""
    if not math.isfinite(ratio):
        return _Z_CAP
    if ratio <= 0:
        return -_Z_CAP
    dof_den = min(dof_den, 1e7)
    p = float(f_dist.sf(ratio, dof_num, dof_den))
    if p <= 0:
        return _Z_CAP
    return float(min(norm.isf(p), _Z_CAP))


@dataclass
class ResidualBlock:
    """What `remaining` needs of one recording and signal after a model."""

    name: str
    label: str
    signal: str
    info: RecordingInfo
    t: np.ndarray             # uniform grid, from 0
    residual: np.ndarray      # band-limited, nuisances profiled out
    model: np.ndarray         # the model's band-limited prediction on the grid
    rms: float                # of the recorded signal
    noise: NoiseSpectrum
    band: BandLimit
    hf: object = None         # highband.HFBlock, when uniformly sampled
    hb: object = None         # its highband.HighBand


@dataclass(frozen=True)
class Component:
    """One tested piece of a block's residual."""

    name: str
    label: str
    signal: str
    kind: str                 # line | harmonics | transient | band | levels | high band
    power: float              # mean square of the component
    noise_power: float        # what noise alone gives there
    z: float
    band_hz: tuple
    rms: float                # of the recorded signal
    extra: dict = field(default_factory=dict)

    @property
    def size(self) -> float:
        """RMS of the component beyond noise, over the signal's RMS."""
        return math.sqrt(max(0.0, self.power - self.noise_power)) / self.rms if self.rms > 0 else 0.0

    @property
    def noise_size(self) -> float:
        return math.sqrt(self.noise_power) / self.rms if self.rms > 0 else 0.0

    def is_structure(self, floor: float = MODEL_FORM_FLOOR, z: float = STRUCTURE_Z) -> bool:
        if self.z <= z:
            return False
        if self.kind == "line":
            return abs(self.extra["relative_error"]) > floor
        if self.kind == "high band":      # above the band implementations legitimately differ (ripple)
            return self.size > RECORDING_TOLERANCE
        return self.size > floor


@dataclass(frozen=True)
class Structure:
    """A `remaining` entry: structure the model leaves that noise does not explain."""

    signal: str
    kind: str
    recordings: tuple
    labels: tuple
    band_hz: tuple
    signature: str
    size_nrmse: float
    noise_nrmse: float
    z: float
    details: tuple = ()

    def to_json(self) -> dict:
        return {"signal": self.signal, "kind": self.kind, "recordings": list(self.recordings),
                "band_hz": [_r(self.band_hz[0]), _r(self.band_hz[1])], "signature": self.signature,
                "size_nrmse": _r(self.size_nrmse), "noise_nrmse": _r(self.noise_nrmse), "z": _r(self.z, 3),
                "details": [dict(d) for d in self.details]}


def _r(v, n=4):
    return None if v is None or not math.isfinite(v) else float(f"{v:.{n}g}")


# ------------------------------------------------------------------ components of one block
def _noise_line(b: ResidualBlock, f: float, duration: float) -> float:
    """E|c|^2 of a noise line fit at f over `duration`: 2 S(f) |H(f)|^2 / T."""
    return 2.0 * float(b.noise.at(f)) * float(b.band.gain2(f)) / duration


def cycle_regions(tw, frequency_hz: float, phase_rad: float, part) -> dict:
    """Shares of the energy of `part` at the velocity reversals (within 30 deg of the stroke
    extremes of a motion cos(2 pi f t + phase)), mid-stroke (within 30 deg of its zero
    crossings) and on the flanks: each a third of the cycle."""
    psi = 2 * np.pi * frequency_hz * tw + phase_rad
    cosv = np.abs(np.cos(psi))
    hi = math.cos(math.radians(_REGION_HALF_WIDTH_DEG))
    lo = math.sin(math.radians(_REGION_HALF_WIDTH_DEG))
    masks = {"velocity reversals": cosv >= hi, "mid-stroke": cosv <= lo}
    masks["flanks"] = ~(masks["velocity reversals"] | masks["mid-stroke"])
    tot = float(np.sum(part**2)) + 1e-300
    return {k: float(np.sum(part[m] ** 2) / tot) for k, m in masks.items()}


def _periodic_components(b: ResidualBlock) -> list[Component]:
    info = b.info
    f0 = info.frequency_hz
    m = steady_window(info, b.t)
    tw = b.t[m]
    if len(tw) < 16:
        return []
    duration = float(tw[-1] - tw[0] + (b.t[1] - b.t[0]))
    top = min(b.band.cutoff_hz, 0.45 * info.sample_rate_hz)
    ks = np.arange(1, int(top // f0) + 1)
    if len(ks) == 0:
        return []
    both = harmonic_fit(tw, np.column_stack([b.residual[m], b.model[m]]), f0, ks)
    c_res, c_mod = both[:, 0], both[:, 1]
    excited = {int(round(g / f0)) for g in info.lines_hz} & set(ks.tolist())
    regions = {}      # filled below, only if something here is significant (it costs a synthesis)
    out = []
    base = dict(name=b.name, label=b.label, signal=b.signal, rms=b.rms)
    for k in sorted(excited):
        j = k - 1
        f = k * f0
        e = _noise_line(b, f, duration)
        nu = b.noise.dof_at(f)
        rho = abs(c_res[j]) ** 2 / e if e > 0 else math.inf
        ratio = 1.0 + c_res[j] / c_mod[j] if abs(c_mod[j]) > 0 else complex(math.nan)
        se = math.sqrt(e / 2.0) / abs(c_mod[j]) if abs(c_mod[j]) > 0 else math.inf
        gain = abs(ratio) - 1.0
        phase = math.atan2(ratio.imag, ratio.real)
        out.append(Component(kind="line", power=0.5 * abs(c_res[j]) ** 2, noise_power=0.5 * e,
                             z=z_of_f(rho, 2, nu), band_hz=(f, f), **base,
                             extra={"frequency_hz": f, "amplitude_frac": info.amplitude_frac,
                                    "relative_error": float(abs(c_res[j] / c_mod[j])) if abs(c_mod[j]) else math.inf,
                                    "gain_error": float(gain), "phase_error_deg": math.degrees(phase),
                                    "gain_z": float(gain / se) if se > 0 else 0.0,
                                    "phase_z": float(phase / se) if se > 0 else 0.0,
                                    "se": float(se), "regions": regions, "experiment": info.experiment}))
    for parity, name in ((1, "odd"), (0, "even")):
        group = [k for k in ks if k not in excited and k % 2 == parity and (k > 1 or name == "odd")]
        if not group:
            continue
        p = sum(abs(c_res[k - 1]) ** 2 for k in group)
        e = sum(_noise_line(b, k * f0, duration) for k in group)
        nu = min(b.noise.dof_at(k * f0) for k in group)
        rho = p / e if e > 0 else math.inf
        shares = sorted(((abs(c_res[k - 1]) ** 2, int(k)) for k in group), reverse=True)
        out.append(Component(kind="harmonics", power=0.5 * p, noise_power=0.5 * e, z=z_of_f(rho, 2 * len(group), nu),
                             band_hz=(group[0] * f0, group[-1] * f0), **base,
                             extra={"parity": name, "top": [k for _, k in shares[:3]], "frequency_hz": f0,
                                    "amplitude_frac": info.amplitude_frac, "regions": regions,
                                    "experiment": info.experiment}))
    if any(c.z > STRUCTURE_Z for c in out):
        periodic = np.real(np.exp(2j * np.pi * np.outer(tw, ks * f0)) @ c_res)
        regions.update(cycle_regions(tw, f0, float(np.angle(c_mod[0])), periodic))
    # the start-up transient before the steady window
    early = (b.t >= info.motion[0]) & (b.t < tw[0])
    out += _window_component(b, early, "transient", "the start-up transient")
    return out


def _window_component(b: ResidualBlock, mask, kind: str, where: str) -> list[Component]:
    dt = float(b.t[1] - b.t[0])
    if mask.sum() * dt < _MIN_WINDOW_S:
        return []
    duration = float(mask.sum() * dt)
    ms = float(np.mean(b.residual[mask] ** 2))
    nms = b.noise.band_ms(b.band)
    nu = b.noise.dof_of_ms(duration, b.band)
    return [Component(b.name, b.label, b.signal, kind, ms, nms, z_of_f(ms / nms if nms > 0 else math.inf, nu,
                                                                        b.noise.dof), (0.0, b.band.cutoff_hz),
                      b.rms, {"where": where, "duration_s": duration, "experiment": b.info.experiment,
                              "amplitude_frac": b.info.amplitude_frac})]


def _time_shares(b: ResidualBlock) -> dict:
    """Where in time the residual energy of a non-periodic record sits."""
    e = b.residual**2
    tot = float(np.sum(e)) + 1e-300
    trans = np.zeros(len(b.t), dtype=bool)
    for tj in b.info.jumps:
        trans |= (b.t >= tj) & (b.t < tj + _TRANSITION_S)
    if not b.info.jumps:
        return {}
    rest = np.zeros(len(b.t), dtype=bool)
    for a, c in b.info.rests:
        rest |= (b.t >= a) & (b.t <= c)
    rest &= ~trans
    other = ~(trans | rest)
    shares = {"transitions after the input's jumps": float(np.sum(e[trans]) / tot),
              "settled plateaus": float(np.sum(e[rest]) / tot)}
    if other.any():
        shares["elsewhere"] = float(np.sum(e[other]) / tot)
    shares["time_share_transitions"] = float(np.mean(trans))
    return shares


def _band_components(b: ResidualBlock) -> list[Component]:
    n = len(b.residual)
    dt = float(b.t[1] - b.t[0])
    duration = n * dt
    if duration < 4 * _MIN_WINDOW_S:
        return []
    w = np.hanning(n)
    spec = np.abs(np.fft.rfft((b.residual - np.mean(b.residual)) * w)) ** 2 * (2.0 * dt / np.sum(w**2))
    f = np.fft.rfftfreq(n, dt)
    df = f[1] - f[0]
    lo = max(2.0 / duration, 2 * df, b.noise.resolved_hz)    # never where the noise was not measured
    if lo >= 0.5 * b.band.cutoff_hz:
        return _level_components(b)
    edges = [lo]
    while edges[-1] * 2 < b.band.cutoff_hz:
        edges.append(edges[-1] * 2)
    edges.append(b.band.cutoff_hz)
    shares = _time_shares(b)
    out = []
    for a, c in zip(edges[:-1], edges[1:]):
        m = (f >= a) & (f < c)
        bins = int(m.sum())
        if bins < 2:
            continue
        p = float(np.sum(spec[m]) * df)
        e = float(np.sum(b.noise.at(f[m]) * b.band.gain2(f[m])) * df)
        nu_res = max(2.0, 2.0 * bins / 1.5)
        out.append(Component(b.name, b.label, b.signal, "band", p, e,
                             z_of_f(p / e if e > 0 else math.inf, nu_res, b.noise.dof_at(math.sqrt(a * c))),
                             (float(a), float(c)), b.rms,
                             {"time_shares": shares, "kind_of_record": b.info.kind, "experiment": b.info.experiment,
                              "amplitude_frac": b.info.amplitude_frac}))
    out += _level_components(b)
    return out


def _level_components(b: ResidualBlock) -> list[Component]:
    """Plateau means of a step or staircase: a static error varies them beyond noise."""
    if b.info.kind not in ("step", "staircase") or len(b.info.rests) < 2:
        return []
    means, var = [], []
    s0 = float(b.noise.at(1.0 / max(0.01, b.info.duration))) * float(b.band.gain2(0.0))
    for a, c in b.info.rests:
        start = a if a <= 0 else a + _TRANSITION_S
        m = (b.t >= start) & (b.t <= c)
        span = float(m.sum() * (b.t[1] - b.t[0]))
        if span < _MIN_WINDOW_S or 1.0 / span < b.noise.resolved_hz:
            continue          # too short, or its mean's noise lies below what the noise estimate resolves
        means.append(float(np.mean(b.residual[m])))
        var.append(s0 / (2.0 * span))          # variance of a mean of noise over span: S(0)/(2 T)
    if len(means) < 2:
        return []
    means, var = np.array(means), np.array(var)
    wmean = float(np.sum(means / var) / np.sum(1 / var))
    chi = float(np.sum((means - wmean) ** 2 / var))
    k = len(means) - 1
    power = float(np.mean((means - wmean) ** 2))
    return [Component(b.name, b.label, b.signal, "levels", power, float(np.mean(var)),
                      z_of_f(chi / k, k, b.noise.dof), (0.0, 1.0 / max(b.info.duration, 1e-3)), b.rms,
                      {"levels": [float(v) for v in means - wmean], "experiment": b.info.experiment,
                       "amplitude_frac": b.info.amplitude_frac})]


def _hf_component(b: ResidualBlock) -> list[Component]:
    """Power above the comparison band beyond noise, ripple allowance and 4 standard errors."""
    from .highband import extra_band_words

    hf = b.hf
    if hf is None or hf.extra_power <= 0 or b.hb is None:
        return []
    return [Component(b.name, b.label, b.signal, "high band", hf.extra_power, 0.0, _Z_CAP,
                      extra_band_words(b.hb, hf.extra_by_band), b.rms,
                      {"experiment": b.info.experiment, "amplitude_frac": b.info.amplitude_frac})]


def components(b: ResidualBlock) -> list[Component]:
    """Every tested component of one block's residual."""
    out = _periodic_components(b) if b.info.periodic else _band_components(b)
    return out + _hf_component(b)


# ------------------------------------------------------------------ the remaining list
def _trend(xs, ys) -> str:
    """'grows with' / 'falls with' / '' for |ys| against xs (two or more distinct xs)."""
    xs, ys = np.asarray(xs, dtype=float), np.abs(np.asarray(ys, dtype=float))
    if len(set(xs.tolist())) < 2:
        return ""
    r = float(np.corrcoef(xs, ys)[0, 1]) if np.std(ys) > 0 else 0.0
    lo, hi = ys[np.argmin(xs)], ys[np.argmax(xs)]
    if r > 0.6 and hi > 1.5 * lo:
        return "grows with"
    if r < -0.6 and lo > 1.5 * hi:
        return "falls with"
    return ""


def _line_signature(members: list[Component], floor: float) -> tuple[str, list]:
    rows = sorted(members, key=lambda c: (c.extra["frequency_hz"], c.extra["amplitude_frac"]))
    gains = [c for c in rows if abs(c.extra["gain_z"]) > 3 and abs(c.extra["gain_error"]) > floor]
    phases = [c for c in rows if abs(c.extra["phase_z"]) > 3 and abs(math.radians(c.extra["phase_error_deg"])) > floor]
    parts = []
    details = [{"recording": c.name, "frequency_hz": c.extra["frequency_hz"],
                "amplitude_frac": _r(c.extra["amplitude_frac"]), "gain_error": _r(c.extra["gain_error"]),
                "phase_error_deg": _r(c.extra["phase_error_deg"]), "z": _r(c.z, 3)} for c in rows]
    shape = []
    if gains:
        sign = np.sign([c.extra["gain_error"] for c in gains])
        what = "gain loss" if np.all(sign < 0) else ("gain excess" if np.all(sign > 0) else "gain error")
        listing = ", ".join(f"{pct(c.extra['gain_error'], sign=True)} at {c.extra['frequency_hz']:g} Hz"
                            f" ({100 * c.extra['amplitude_frac']:.0f} %)" for c in gains[:6])
        tf = _trend([c.extra["frequency_hz"] for c in gains], [c.extra["gain_error"] for c in gains])
        ta = _trend([c.extra["amplitude_frac"] for c in gains], [c.extra["gain_error"] for c in gains])
        trend = "; ".join(w for w in (f"{tf} frequency" if tf else "", f"{ta} amplitude" if ta else "") if w)
        parts.append(f"first-harmonic {what} {listing}" + (f" ({trend})" if trend else ""))
        shape.append(("gain", what, tf, ta))
    else:
        top = max(abs(c.extra["gain_error"]) for c in rows)
        parts.append(f"first-harmonic gain within noise (|gain error| <= {100 * top:.1f} %)")
    if phases:
        f = np.array([c.extra["frequency_hz"] for c in phases])
        ph = np.array([c.extra["phase_error_deg"] for c in phases])
        listing = ", ".join(f"{c.extra['phase_error_deg']:+.1f} deg at {c.extra['frequency_hz']:g} Hz"
                            for c in phases[:6])
        delay = float(np.sum(f * ph) / np.sum(f * f))          # deg per Hz
        r_delay = float(np.sum((ph - delay * f) ** 2))
        r_const = float(np.sum((ph - np.mean(ph)) ** 2))
        form = ""
        if len(set(f.tolist())) >= 2 and r_delay < 0.25 * max(r_const, 1e-12):
            form = f", proportional to frequency: a delay of {-1e6 * delay / 360.0:.0f} us"
        elif len(set(f.tolist())) >= 2 and r_const < 0.25 * r_delay:
            form = ", about constant over frequency (not a delay)"
        parts.append(f"phase {'lag' if np.all(ph < 0) else ('lead' if np.all(ph > 0) else 'error')} {listing}{form}")
        shape.append(("phase", form))
    else:
        top = max(abs(c.extra["phase_error_deg"]) for c in rows)
        parts.append(f"phase within noise (|phase error| <= {top:.1f} deg)")
    hint = ""
    g = next((s for s in shape if s[0] == "gain"), None)
    p = next((s for s in shape if s[0] == "phase"), None)
    if g and g[1] == "gain loss" and g[2] == "grows with" and p is None:
        hint = ": a low-pass-like gain loss without the phase a delay would add"
    elif g and g[1] == "gain loss" and g[2] == "grows with":
        hint = ": low-pass-like (gain loss and phase lag growing with frequency)"
    elif g is None and p and "delay" in p[1]:
        hint = ": delay-like (phase lag proportional to frequency, gain unchanged)"
    elif g and not g[2] and not g[3] and p is None:
        hint = ": a gain error about constant over frequency and amplitude, no phase change (calibration-like)"
    elif g and g[3]:
        hint = ": amplitude-dependent (a nonlinearity, not a linear dynamic)"
    return "; ".join(parts) + hint, details


def _where(members: list[Component]) -> str:
    acc, tot = {}, 0.0
    for c in members:
        shares = c.extra.get("regions") or {}
        e = max(c.power - c.noise_power, 0.0)
        for k, v in shares.items():
            acc[k] = acc.get(k, 0.0) + v * e
        tot += e if shares else 0.0
    if tot <= 0 or not acc:
        return ""
    k = max(acc, key=acc.get)
    share = acc[k] / tot
    return f"; {100 * share:.0f} % of it at the {k} (a third of the cycle)" if share >= 0.33 * 1.3 else ""


def _amplitudes(members) -> str:
    amps = sorted({round(100 * c.extra.get("amplitude_frac", 0.0)) for c in members})
    return ", ".join(f"{a} %" for a in amps)


def _signature(kind: str, members: list[Component], floor: float) -> tuple[str, list]:
    if kind == "line":
        return _line_signature(members, floor)
    details = [{"recording": c.name, "size_nrmse": _r(c.size), "noise_nrmse": _r(c.noise_size), "z": _r(c.z, 3),
                "band_hz": [_r(c.band_hz[0]), _r(c.band_hz[1])]} for c in members]
    if kind == "harmonics":
        parity = sorted({c.extra["parity"] for c in members})
        tops = sorted({k for c in members for k in c.extra["top"][:2]})
        freqs = sorted({c.extra["frequency_hz"] for c in members})
        text = (f"{' and '.join(parity)} harmonics (mostly {', '.join(f'{k}f' for k in tops[:4])}) on dwells at "
                f"{', '.join(f'{f:g}' for f in freqs)} Hz, {_amplitudes(members)} stroke")
        ta = _trend([c.extra["amplitude_frac"] for c in members], [c.size for c in members])
        if ta:
            text += f" ({ta} amplitude)"
        return text + _where(members), details
    if kind == "transient":
        return f"in the start-up transient of {', '.join(sorted({c.label for c in members}))}", details
    if kind == "band":
        lo = min(c.band_hz[0] for c in members)
        hi = max(c.band_hz[1] for c in members)
        where = ", ".join(sorted({c.label for c in members}))
        text = f"residual spectrum above the noise's at {lo:.0f}-{hi:.0f} Hz on {where}"
        shares = [c.extra.get("time_shares") or {} for c in members]
        trans = [s.get("transitions after the input's jumps") for s in shares if s]
        if trans:
            ts = float(np.mean([s["time_share_transitions"] for s in shares if s]))
            tr = float(np.mean(trans))
            if tr > 1.5 * ts:
                text += (f"; {100 * tr:.0f} % of it in the transitions after the input's jumps "
                         f"({100 * ts:.0f} % of the time)")
            elif tr < 0.5 * ts:
                text += "; mostly on the settled plateaus (a static error)"
        return text, details
    if kind == "levels":
        top = max(max(abs(v) for v in c.extra["levels"]) for c in members)
        return (f"a static error on the plateaus of {', '.join(sorted({c.label for c in members}))} "
                f"(plateau means differ by up to {top:.3g} beyond noise)"), details
    if kind == "high band":
        lo = min(c.band_hz[0] for c in members)
        hi = max(c.band_hz[1] for c in members)
        return (f"power above the comparison band at {lo / 1e3:.2f}-{hi / 1e3:.2f} kHz that the model lacks "
                f"(compared by power, not waveform)"), details
    return kind, details


_ORDER = {"line": 0, "harmonics": 1, "transient": 2, "band": 3, "levels": 4, "high band": 5}


def remaining(blocks: list[ResidualBlock], *, floor: float = MODEL_FORM_FLOOR,
              z: float = STRUCTURE_Z) -> list[Structure]:
    """The structure a model leaves (docs/recordings.md `remaining`), per signal and kind."""
    found = {}
    for b in blocks:
        for c in components(b):
            if c.is_structure(floor, z):
                found.setdefault((c.signal, c.kind), []).append(c)
    out = []
    for (sig, kind), members in sorted(found.items(), key=lambda kv: (kv[0][0], _ORDER.get(kv[0][1], 9))):
        words, details = _signature(kind, members, floor)
        ref = math.sqrt(sum(c.rms**2 for c in members))
        size = math.sqrt(sum(max(c.power - c.noise_power, 0.0) for c in members)) / ref if ref > 0 else 0.0
        noise = math.sqrt(sum(c.noise_power for c in members)) / ref if ref > 0 else 0.0
        band = (min(c.band_hz[0] for c in members), max(c.band_hz[1] for c in members))
        out.append(Structure(sig, kind, tuple(sorted({c.name for c in members})),
                             tuple(sorted({c.label for c in members})), band, f"{sig}: {words}", size, noise,
                             max(c.z for c in members), tuple(details)))
    return out


def residual_blocks(targets, ev, preds, indices) -> list[ResidualBlock]:
    """The ResidualBlocks of an evaluation (preds aligned with `indices`)."""
    from .residuals import predicted_on_grid

    pred_of = dict(zip(indices, preds))
    out = []
    for (i, sig), blk in ev.blocks.items():
        tg = targets[i]
        model = tg.band.apply(predicted_on_grid(tg, pred_of[i], sig, ev.shift))
        out.append(ResidualBlock(tg.info.name, tg.info.label, sig, tg.info, tg.grid, blk.residual, model,
                                 tg.rms[sig], tg.noise[sig], tg.band, ev.hf.get((i, sig)), tg.hb))
    return out


def model_structure(targets, ev, preds, indices) -> list[Structure]:
    """The structure a model leaves (`remaining` of docs/recordings.md): `remaining` of an
    evaluation's blocks, plus, for a block whose whole residual exceeds noise and the
    recording tolerance but that no component singles out, an `excess` entry, so that a
    mismatch finding is never left without its place in `remaining`. The one rule that
    judges the nominal model, the vocabulary's and a model with discovered terms."""
    found = remaining(residual_blocks(targets, ev, preds, indices))
    named = {(s.signal, r) for s in found for r in s.recordings}
    extra = {}
    for (i, sig), b in ev.blocks.items():
        name = targets[i].info.name
        if b.excess.exceeds(RECORDING_TOLERANCE) and (sig, name) not in named:
            extra.setdefault(sig, []).append((targets[i], b))
    for sig, items in extra.items():
        ref = math.sqrt(sum(b.excess.reference_ms for _, b in items))
        size = math.sqrt(sum(max(b.excess.mean_square - b.excess.noise_mean_square, 0.0) for _, b in items)) / ref
        noise = math.sqrt(sum(b.excess.noise_mean_square for _, b in items)) / ref
        labels = sorted({tg.info.label for tg, _ in items})
        found.append(Structure(sig, "excess", tuple(sorted(tg.info.name for tg, _ in items)), tuple(labels),
                               (0.0, items[0][0].band.cutoff_hz),
                               f"{sig}: residual above noise and tolerance over the whole of {', '.join(labels)}, "
                               f"spread over the band (no single harmonic, band or stretch of time stands out)",
                               size, noise, max(b.excess.z for _, b in items),
                               tuple({"recording": tg.info.name, "size_nrmse": _rounded(b.excess.excess_nrmse),
                                      "noise_nrmse": _rounded(b.excess.noise_nrmse), "z": _rounded(b.excess.z, 3)}
                                     for tg, b in items)))
    return found
