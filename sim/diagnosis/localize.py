"""Where the residual lives: per signal, per recording, in frequency and over
the cycle.

For every comparison block (one recording, one signal) of an evaluation:

- its NRMSE, the part noise explains and the excess;
- the frequency band holding 80 % of the residual's energy (10th to 90th
  percentile of its spectrum; for a chirp, of the instantaneous frequency of
  the input at the times the residual energy sits);
- for sine dwells (steady window): the first-harmonic response of recorded vs
  simulated (gain error, phase error; describe.harmonics), and the residual's
  energy in DC, the fundamental, odd (3, 5, 7) and even (2, 4, 6) harmonics;
- over the cycle (phase of the simulated signal's fundamental): "velocity
  reversals" within 30 deg of the stroke extremes, "mid-stroke" within 30 deg
  of the zero crossings (highest velocity), "flanks" in between; each is a
  third of the time, so a share above 1/3 is a concentration;
- start-up transient (before describe.settle_time) against steady state; for
  steps, before / during (15 ms) / after the step;
- periodicity in the spool angle with the step dtheta, the detent pitch
  2 pi/(4Z) or the tooth pitch 2 pi/Z: the share of the residual that
  sin/cos(2 pi k theta/P), k = 1, 2, explain, compared with two control
  periods (0.73 P, 1.37 P) so that plain harmonic distortion is not mistaken
  for a rotor-angle pattern.

Shares across recordings use relative energies (excess NRMSE^2), so each
recording counts equally whatever its amplitude.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .describe import steady_window
from .noise import Z_SIGNIFICANT
from .residuals import predicted_on_grid
from .result import pct
from .spectral import harmonics
from .structure import cycle_regions

__all__ = ["BlockFeatures", "block_features", "located", "high_band_located"]

_STEP_TRANSIENT_S = 0.015
_CONCENTRATED = 1.3          # share / time share above this: the residual concentrates there
_PERIODIC_SHARE = 0.3
_LOCATED_MIN_SHARE = 0.1


@dataclass
class BlockFeatures:
    index: int
    signal: str
    label: str
    kind: str
    experiment: str
    amplitude_frac: float
    frequency_hz: float | None
    nrmse: float
    excess_nrmse: float
    noise_nrmse: float
    significant: bool
    band_hz: tuple
    harmonic_shares: dict = field(default_factory=dict)
    top_harmonics: list = field(default_factory=list)
    gain_error: float | None = None
    phase_error_deg: float | None = None
    region_shares: dict = field(default_factory=dict)
    transient_share: float | None = None
    transient_time: float | None = None
    periodic: dict = field(default_factory=dict)

    @property
    def energy(self) -> float:
        return self.excess_nrmse**2


def _spectral_band(t, r, lo_q=0.1, hi_q=0.9):
    if len(r) < 8:
        return (0.0, 0.0)
    dt = t[1] - t[0]
    spec = np.abs(np.fft.rfft(r * np.hanning(len(r)))) ** 2
    f = np.fft.rfftfreq(len(r), dt)
    c = np.cumsum(spec)
    if c[-1] <= 0:
        return (0.0, 0.0)
    c /= c[-1]
    return (float(f[np.searchsorted(c, lo_q)]), float(f[min(np.searchsorted(c, hi_q), len(f) - 1)]))


def _instantaneous_frequency(t, u):
    uc = u - np.median(u)
    s = np.signbit(uc)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    if len(idx) < 4:
        return None
    tz = t[idx]
    fz = 0.5 / np.diff(tz)
    return np.interp(t, 0.5 * (tz[1:] + tz[:-1]), fz)


def _periodicity(theta, r, pitch):
    def share(P):
        X = [np.ones_like(theta)]
        for k in (1, 2):
            X += [np.sin(2 * np.pi * k * theta / P), np.cos(2 * np.pi * k * theta / P)]
        X = np.column_stack(X)
        coef, *_ = np.linalg.lstsq(X, r, rcond=None)
        sst = float(np.sum((r - np.mean(r)) ** 2))
        return 1.0 - float(np.sum((r - X @ coef) ** 2)) / sst if sst > 0 else 0.0
    main = share(pitch)
    control = max(share(0.73 * pitch), share(1.37 * pitch))
    return main, control


def block_features(targets, ev, preds, *, indices, params) -> list[BlockFeatures]:
    """Features of every block of `ev` (preds aligned with `indices`)."""
    pred_of = dict(zip(indices, preds))
    pitches = {"step dtheta": params.dtheta, "detent pitch 2pi/(4Z)": 2 * np.pi / (4 * params.Z),
               "tooth pitch 2pi/Z": 2 * np.pi / params.Z}
    out = []
    for (i, sig), b in ev.blocks.items():
        tg = targets[i]
        info = tg.info
        t, r = tg.grid, b.residual
        pred = pred_of[i]
        sim = predicted_on_grid(tg, pred, sig, ev.shift)
        bf = BlockFeatures(
            i, sig, info.label, info.kind, info.experiment, info.amplitude_frac, info.frequency_hz,
            b.excess.nrmse, b.excess.excess_nrmse, b.excess.noise_nrmse,
            b.excess.z > Z_SIGNIFICANT, _spectral_band(t, r))
        rec = tg.band.apply(tg.to_grid(tg.recorded[sig]))
        simf = tg.band.apply(sim)
        if info.periodic:
            f = info.frequency_hz
            m = steady_window(info, t)
            tw, rw = t[m], r[m]
            c = harmonics(tw, rw, f, 7)
            total = float(np.mean(rw**2)) + 1e-300
            e = {k: (abs(c[k]) ** 2 if k == 0 else 0.5 * abs(c[k]) ** 2) for k in range(8)}
            shares = {"DC": e[0] / total, "fundamental": e[1] / total,
                      "odd harmonics (3f, 5f, 7f)": (e[3] + e[5] + e[7]) / total,
                      "even harmonics (2f, 4f, 6f)": (e[2] + e[4] + e[6]) / total}
            shares["other (not harmonic)"] = max(0.0, 1.0 - sum(shares.values()))
            bf.harmonic_shares = shares
            bf.top_harmonics = sorted(range(8), key=lambda k: -e[k])[:3]
            c_rec = harmonics(tw, rec[m], f, 1)[1]
            c_sim = harmonics(tw, simf[m], f, 1)[1]
            if abs(c_sim) > 0:
                ratio = c_rec / c_sim
                bf.gain_error = float(abs(ratio) - 1.0)
                bf.phase_error_deg = float(np.degrees(np.angle(ratio)))
            bf.region_shares = cycle_regions(tw, f, float(np.angle(c_sim)), rw)
        elif info.kind in ("step", "staircase") and info.jumps:
            t_step = info.jumps[0]
            masks = {"before the step": t < t_step,
                     "step transient": (t >= t_step) & (t < t_step + _STEP_TRANSIENT_S),
                     "settled after the step": t >= t_step + _STEP_TRANSIENT_S}
            bf.region_shares = {k: float(np.sum(r[mk] ** 2) / (np.sum(r**2) + 1e-300)) for k, mk in masks.items()}
        elif info.kind == "chirp" and tg.inputs is not None:
            fi = _instantaneous_frequency(t, tg.to_grid(tg.inputs))
            if fi is not None:
                w = r**2
                order = np.argsort(fi)
                cw = np.cumsum(w[order])
                if cw[-1] > 0:
                    cw /= cw[-1]
                    bf.band_hz = (float(fi[order][np.searchsorted(cw, 0.1)]),
                                  float(fi[order][min(np.searchsorted(cw, 0.9), len(cw) - 1)]))
        early = t < info.settle_time
        if early.any() and (~early).any():
            bf.transient_share = float(np.sum(r[early] ** 2) / (np.sum(r**2) + 1e-300))
            bf.transient_time = float(np.mean(early))
        if info.experiment == "digital":
            theta = predicted_on_grid(tg, pred, "theta_true", ev.shift)
            for name, P in pitches.items():
                if np.ptp(theta) >= 2 * P:
                    main, control = _periodicity(theta, r, P)
                    bf.periodic[name] = (main, control)
        out.append(bf)
    return out


# ---------------------------------------------------------------- aggregation
def _level(values, v, tol=0.02):
    for lv in values:
        if abs(lv - v) <= tol * max(lv, 1e-9):
            return lv
    return None


def _dominant_region(blocks) -> tuple[str, float, float]:
    """Energy-weighted region shares of the blocks -> (region, share, time share)."""
    acc, tot = {}, 0.0
    for b in blocks:
        if not b.region_shares:
            continue
        for k, s in b.region_shares.items():
            acc[k] = acc.get(k, 0.0) + s * b.energy
        tot += b.energy
    if tot <= 0 or not acc:
        return "whole record", 1.0, 1.0
    shares = {k: v / tot for k, v in acc.items()}
    k = max(shares, key=shares.get)
    time = 1.0 / 3.0 if blocks[0].kind == "sine" else None
    if time is None:
        return k, shares[k], math.nan
    if shares[k] / time >= _CONCENTRATED:
        return k, shares[k], time
    return "whole cycle", 1.0, 1.0


def _harmonic_words(blocks) -> str:
    acc, tot = {}, 0.0
    for b in blocks:
        for k, s in b.harmonic_shares.items():
            acc[k] = acc.get(k, 0.0) + s * b.energy
        tot += b.energy if b.harmonic_shares else 0.0
    if tot <= 0:
        return ""
    shares = {k: v / tot for k, v in acc.items()}
    k = max(shares, key=shares.get)
    return f"mostly {'at the ' if k in ('fundamental', 'DC') else 'in '}{k} ({100 * shares[k]:.0f} %)"


def _bode_words(blocks) -> str:
    g = [(b.frequency_hz, b.gain_error, b.phase_error_deg) for b in blocks if b.gain_error is not None]
    if not g:
        return ""
    g.sort()
    lo, hi = g[0], g[-1]
    if len(g) == 1:
        return f"first-harmonic gain {100 * lo[1]:+.1f} %, phase {lo[2]:+.1f} deg at {lo[0]:g} Hz"
    words = (f"first-harmonic gain {100 * lo[1]:+.1f} % / phase {lo[2]:+.1f} deg at {lo[0]:g} Hz, "
             f"{100 * hi[1]:+.1f} % / {hi[2]:+.1f} deg at {hi[0]:g} Hz")
    return words + _phase_shape(g)


def _phase_shape(g) -> str:
    """Is the phase error a time delay (proportional to f) or constant over f?"""
    f = np.array([p[0] for p in g])
    ph = np.array([p[2] for p in g])
    if len(set(f)) < 2 or np.max(np.abs(ph)) < 1.0:
        return ""
    delay = float(np.sum(f * ph) / np.sum(f * f))               # ph ~ delay * f
    r_delay = float(np.sum((ph - delay * f) ** 2))
    r_const = float(np.sum((ph - np.mean(ph)) ** 2))
    if r_delay < 0.25 * r_const:
        return f" (phase error proportional to frequency: a delay of {-1e6 * delay / 360:.0f} us)"
    if r_const < 0.25 * r_delay:
        return " (phase error about constant over frequency: not a time delay)"
    return ""


def _periodic_words(blocks) -> str:
    best = None
    for b in blocks:
        for name, (main, control) in b.periodic.items():
            if main >= _PERIODIC_SHARE and main >= 2 * control:
                if best is None or main > best[1]:
                    best = (name, main, control)
    if best is None:
        return ""
    return (f"periodic in the spool angle with the {best[0]} ({100 * best[1]:.0f} % of the residual, "
            f"control periods {100 * best[2]:.0f} %)")


def located(features: list[BlockFeatures]) -> tuple[list[dict], dict]:
    """The docs/recordings.md `located` list and one overview sentence per signal."""
    entries, overview = [], {}
    for sig in ("theta", "x"):
        blocks = [b for b in features if b.signal == sig]
        total = sum(b.energy for b in blocks)
        if not blocks or total <= 0:
            continue
        overview[sig] = _overview(sig, blocks)
        groups = {}
        sine_levels = []
        for b in blocks:
            if b.kind == "sine":
                lv = _level(sine_levels, b.amplitude_frac)
                if lv is None:
                    sine_levels.append(b.amplitude_frac)
                    lv = b.amplitude_frac
                groups.setdefault(("sine", lv), []).append(b)
            else:
                groups.setdefault((b.kind, b.label), []).append(b)
        for (kind, _key), members in groups.items():
            energy = sum(b.energy for b in members)
            share = energy / total
            if share < _LOCATED_MIN_SHARE:
                continue
            entries.append(_entry(sig, kind, members, share))
    entries.sort(key=lambda e: -e["share"])
    return entries[:8], overview


def _entry(sig, kind, members, share) -> dict:
    heavy = [b for b in members if b.energy >= 0.2 * max(m.energy for m in members)]
    amps = [b.amplitude_frac for b in members]
    band = (min(b.band_hz[0] for b in heavy), max(b.band_hz[1] for b in heavy))
    region, rshare, rtime = _dominant_region(heavy)
    parts = []
    if kind == "sine":
        freqs = sorted(b.frequency_hz for b in heavy)
        where = (f"sine dwells at {100 * amps[0]:.0f} % stroke"
                 f" ({', '.join(f'{f:g}' for f in freqs)} Hz)")
    else:
        where = ", ".join(sorted({b.label for b in members}))
    worst = max(members, key=lambda b: b.excess_nrmse)
    verb = "carry" if kind == "sine" or len(members) > 1 else "carries"
    parts.append(f"{where} {verb} {100 * share:.0f} % of the {sig} residual "
                 f"(up to {pct(worst.nrmse)} NRMSE, noise {pct(worst.noise_nrmse)})")
    if region not in ("whole cycle", "whole record"):
        if kind == "sine":
            parts.append(f"{100 * rshare:.0f} % of it at {region} (a third of the cycle)")
        else:
            parts.append(f"{100 * rshare:.0f} % of it {region}")
    hw = _harmonic_words(heavy)
    if hw:
        parts.append(hw)
    bw = _bode_words(heavy)
    if bw:
        parts.append(bw)
    pw = _periodic_words(heavy)
    if pw:
        parts.append(pw)
    tr = [b for b in heavy if b.transient_share is not None and b.transient_time]
    if tr:
        conc = np.mean([b.transient_share / b.transient_time for b in tr])
        if conc >= 2.0:
            parts.append("concentrated in the start-up transient")
    return {"signal": sig, "experiment": kind,
            "band_hz": [round(band[0], 1), round(band[1], 1)],
            "amplitude_frac": [round(min(amps), 3), round(max(amps), 3)],
            "cycle_region": region, "share": round(share, 3),
            "recordings": sorted({b.label for b in members}),
            "summary": "; ".join(parts)}


def _trend(pairs, what) -> str:
    """' (falls with stroke)' when the ends differ by more than a factor 2."""
    if len(pairs) < 2:
        return ""
    first, last = pairs[0][1], pairs[-1][1]
    if first > 2 * last:
        return f" (largest at small {what}, falls as it grows)"
    if last > 2 * first:
        return f" (grows with {what})"
    return ""


def _overview(sig, blocks) -> str:
    sines = [b for b in blocks if b.kind == "sine"]
    words = []
    if sines:
        levels = {}
        for b in sines:
            lv = _level(list(levels), b.amplitude_frac)
            levels.setdefault(lv if lv is not None else b.amplitude_frac, []).append(b)
        by_amp = [(lv, float(np.median([b.excess_nrmse for b in bs]))) for lv, bs in sorted(levels.items())]
        amp_txt = ", ".join(f"{pct(v)} at {100 * lv:.0f} %" for lv, v in by_amp)
        words.append(f"excess NRMSE of the dwells by stroke: {amp_txt}{_trend(by_amp, 'stroke')}")
        freqs = {}
        for b in sines:
            freqs.setdefault(b.frequency_hz, []).append(b)
        if len(freqs) > 1:
            by_f = [(f, float(np.median([b.excess_nrmse for b in bs]))) for f, bs in sorted(freqs.items())]
            f_txt = ", ".join(f"{pct(v)} at {f:g} Hz" for f, v in by_f)
            words.append(f"by frequency: {f_txt}{_trend(by_f, 'frequency')}")
    others = [b for b in blocks if b.kind != "sine"]
    for b in others:
        words.append(f"{b.label}: {pct(b.excess_nrmse)}")
    return f"{sig}: " + "; ".join(words)


def high_band_located(ev, targets) -> list[dict]:
    """Located entries for power above the comparison band that the model lacks."""
    from .highband import extra_band_words
    from .noise import RECORDING_TOLERANCE

    entries = []
    for sig in ("theta", "x"):
        blocks = [b for (i, s), b in ev.hf.items() if s == sig and b.excess_nrmse > 0]
        total = sum(b.excess_nrmse**2 for b in blocks)
        if total <= 0:
            continue
        flagged = [b for b in blocks if b.excess_nrmse > RECORDING_TOLERANCE]
        if not flagged:
            continue
        flagged.sort(key=lambda b: -b.excess_nrmse)
        share = sum(b.excess_nrmse**2 for b in flagged) / total
        extra = sum(b.extra_by_band for b in flagged if b.extra_by_band.shape == flagged[0].extra_by_band.shape)
        band = extra_band_words(targets[flagged[0].index].hb, extra)
        names = [targets[b.index].info.label for b in flagged]
        amps = [targets[b.index].info.amplitude_frac for b in flagged]
        worst = flagged[0]
        summary = (f"{sig} carries power at {band[0] / 1e3:.2f}-{band[1] / 1e3:.2f} kHz that the model lacks "
                   f"(beyond noise and twice the model's own PWM ripple), up to {100 * worst.excess_nrmse:.1f} % of "
                   f"the signal RMS on {targets[worst.index].info.label}; in {', '.join(names[:4])}"
                   f"{' ...' if len(names) > 4 else ''}: an oscillation above the comparison band, compared by "
                   f"power, not waveform")
        entries.append({"signal": sig, "experiment": "above the comparison band",
                        "band_hz": [round(band[0], 1), round(band[1], 1)],
                        "amplitude_frac": [round(min(amps), 3), round(max(amps), 3)],
                        "cycle_region": "high-frequency oscillation", "share": round(share, 3),
                        "recordings": names, "summary": summary})
    return entries
