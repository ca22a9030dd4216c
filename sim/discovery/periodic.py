"""Ripple at a fixed frequency: lines in the residual and a periodic term per port
(docs/physics.md 12.4, "periodic in time").

A disturbance at a fixed frequency f (a pump's ripple, a vibration, a line a
sensor picks up) runs whatever the recordings do: in the residual it is a
spectral line at the same f in several recordings, not at a harmonic of their
commands. Lines are found per sine-dwell block of the residual, after the
least-squares fit of the dwell's own harmonics k*f0 is removed from it: local
maxima of its zero-padded Hann periodogram above LINE_SIGNIFICANCE times the
noise level per bin (the periodogram's median over the band / ln 2, the mean
of an exponential), more than a resolution 1/T_record off those harmonics and
off the mains harmonics (50/60 Hz and multiples: a nuisance of
docs/recordings.md 2, never physics),
then pooled: a line must appear in two recordings at least; its frequency is
refined on the pooled periodogram.

The term c * sin(2 pi f t + phi_i) has a phase phi_i per recording, a nuisance:
a recording starts wherever the disturbance is. Its amplitude c is common.
Per recording the sensitivity columns of sin and cos (one rollout each) give
the linear phase; the amplitude is their information-weighted mean; the
amplitude is then refitted in rollouts with the phases held, and on every
recording it is evaluated on (selection, test) only the phase is fitted, with
the amplitude fixed. Two parameters are counted for the complexity penalty
(amplitude and frequency).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

from ..diagnosis.replay import SCREEN_TIMESTEP_S
from ..diagnosis.spectral import line_fit, periodogram, sine_fit_sse
from .library import periodic_candidates
from .regression import sensitivity_columns

LINE_SIGNIFICANCE = 50.0
MAINS_HZ = (50.0, 60.0)
MAX_LINES = 2
MIN_LINE_HZ = 5.0
_PAD = 8


def _near(f, centres, tol):
    return any(abs(f - c) < tol for c in centres)


def _noise_density(tg, sig, f):
    """What noise alone gives in a bin of the residual's periodogram (spectral.periodogram's
    density scale): the block's noise spectrum through the band limit, S(f) |H(f)|^2
    (docs/recordings.md 2: every test weighs each frequency by the noise spectrum)."""
    return tg.noise[sig].at(f) * tg.band.gain2(f)


def find_lines(targets, ev, indices) -> list[dict]:
    """Lines of the residual `ev` over the sine dwells of `indices`:
    [{frequency_hz, recordings: [names], significance, amplitude: {signal: fraction of RMS}}]."""
    peaks = []
    for (i, sig), b in ev.blocks.items():
        tg = targets[i]
        if i not in indices or tg.info.kind != "sine" or not tg.info.frequency_hz or b.residual is None:
            continue
        fs = 1.0 / tg.sample_period
        n = len(b.residual)
        res = fs / n                                   # frequency resolution
        f0 = tg.info.frequency_hz
        harmonics = [k * f0 for k in range(0, int(tg.band.cutoff_hz / f0) + 2)]
        f, P = periodogram(_without_harmonics(tg.grid, b.residual, harmonics), fs, pad=_PAD)
        band = (f >= MIN_LINE_HZ) & (f <= 0.9 * tg.band.cutoff_hz)
        if band.sum() < 16:
            continue
        # the noise per bin: the noise spectrum's, or the residual's own median level where
        # that is higher (a misfit spread over the band)
        noise = np.maximum(_noise_density(tg, sig, f), float(np.median(P[band])) / math.log(2.0))
        if not np.all(noise[band] > 0):
            continue
        mains = [k * m for m in MAINS_HZ for k in range(1, int(tg.band.cutoff_hz / m) + 2)]
        mains += list(tg.hum.get(sig, []))
        ratio = P / np.maximum(noise, 1e-300)
        idx = np.nonzero(band[1:-1] & (P[1:-1] > P[:-2]) & (P[1:-1] >= P[2:]) &
                         (ratio[1:-1] > LINE_SIGNIFICANCE))[0] + 1
        for k in idx:
            fk = float(f[k])
            if _near(fk, harmonics, res) or _near(fk, mains, max(1.5, res)):
                continue
            peaks.append((fk, i, sig, float(ratio[k]), res))
    peaks.sort()
    groups = []
    for pk in peaks:
        if groups and pk[0] - groups[-1][-1][0] < 3 * max(pk[4], groups[-1][-1][4]):
            groups[-1].append(pk)
        else:
            groups.append([pk])
    lines = []
    for g in groups:
        recs = {p[1] for p in g}
        if len(recs) < 2:
            continue
        lo, hi = min(p[0] for p in g), max(p[0] for p in g)
        tol = 3 * max(p[4] for p in g)
        f_ref = _refine(targets, ev, sorted({(p[1], p[2]) for p in g}), lo - tol, hi + tol)
        amp, info = {}, 0.0
        for i, sig in {(p[1], p[2]) for p in g}:
            tg = targets[i]
            r = ev.blocks[i, sig].residual
            c = _sine_amplitude(tg.grid, r, f_ref)
            amp.setdefault(sig, []).append(c / max(tg.rms[sig], 1e-300))
            info += _frequency_information(tg, sig, r, f_ref, c)
        lines.append({"frequency_hz": float(f_ref), "recordings": sorted(targets[i].info.name for i in recs),
                      "significance": float(sum(p[3] for p in g)),
                      "frequency_sd_hz": float(1.0 / math.sqrt(info)) if info > 0 else None,
                      "amplitude": {s: float(np.median(v)) for s, v in amp.items()}})
    lines.sort(key=lambda d: -d["significance"])
    return lines[:MAX_LINES]


def _frequency_information(tg, sig, r, f, amplitude) -> float:
    """1/var of the frequency of a line of `amplitude` in one block: the Cramer-Rao bound
    var(f) = 12 sigma_w^2 / ((2 pi)^2 A^2 fs T^3) (Kay, Fundamentals of Statistical Signal
    Processing I, 3.14), sigma_w^2 = S(f) fs/2 the white-equivalent level of the noise at
    the line (its spectrum there), or of the band-limited rest of the residual where that
    is larger."""
    t = tg.grid
    rest_ms = sine_fit_sse(t, r, f)[2] / len(t)
    fs = 1.0 / tg.sample_period
    sigma_w2 = max(float(tg.noise[sig].at(f)) * 0.5 * fs, rest_ms / max(tg.band.white_noise_gain ** 2, 1e-9))
    T = float(t[-1] - t[0])
    if sigma_w2 <= 0 or T <= 0:
        return 0.0
    return (2 * math.pi) ** 2 * amplitude**2 * fs * T**3 / (12.0 * sigma_w2)


def _without_harmonics(t, r, harmonics):
    """r less its least-squares fit by the dwell's harmonics (and a constant): what the
    command explains is removed before lines are looked for."""
    freqs = [h for h in harmonics if h > 0]
    c0, c = line_fit(t, r, freqs)
    return r - c0 - np.real(np.exp(2j * np.pi * np.outer(t, freqs)) @ c)


def _sine_amplitude(t, r, f):
    return abs(sine_fit_sse(t, r, f)[1])


def _refine(targets, ev, blocks, lo, hi) -> float:
    """The frequency maximising the pooled line power (least-squares sine fits)."""
    def cost(f):
        return -sum(_sine_amplitude(targets[i].grid, ev.blocks[i, s].residual, f) ** 2 for i, s in blocks)
    return float(minimize_scalar(cost, bounds=(max(lo, MIN_LINE_HZ), hi), method="bounded",
                                 options={"xatol": 1e-4}).x)


# ------------------------------------------------------------------ per-recording phases
def _pair_fit(r, ps, pc, amplitude=None):
    """(a, b) minimising ||r + a ps + b pc||, free, or on the circle a^2 + b^2 = amplitude^2."""
    G = np.array([[ps @ ps, ps @ pc], [ps @ pc, pc @ pc]])
    g = -np.array([ps @ r, pc @ r])
    if amplitude is None:
        try:
            return np.linalg.solve(G + 1e-300 * np.eye(2), g)
        except np.linalg.LinAlgError:
            return np.zeros(2)
    phis = np.linspace(-math.pi, math.pi, 73)
    ab = amplitude * np.column_stack([np.cos(phis), np.sin(phis)])
    cost = np.einsum("ki,ij,kj->k", ab, G, ab) - 2 * ab @ g
    k = int(np.argmin(cost))
    res = minimize_scalar(lambda ph: float(amplitude**2 * np.array([math.cos(ph), math.sin(ph)]) @ G
                                           @ np.array([math.cos(ph), math.sin(ph)])
                                           - 2 * amplitude * np.array([math.cos(ph), math.sin(ph)]) @ g),
                          bounds=(phis[max(k - 1, 0)], phis[min(k + 1, 72)]), method="bounded")
    return amplitude * np.array([math.cos(res.x), math.sin(res.x)])


def _by_recording(cols, i):
    rows = [sl for (j, _sig), sl in cols.rows.items() if j == i]
    return np.concatenate([np.arange(sl.start, sl.stop) for sl in rows]) if rows else np.zeros(0, int)


def _phases(cols, js, amplitude=None):
    """Per recording of `cols`: the (a, b) of sin and cos columns js = (k_sin, k_cos)."""
    out = {}
    for i in cols.indices:
        rows = _by_recording(cols, i)
        ps, pc = cols.psi[rows, js[0]], cols.psi[rows, js[1]]
        if not (ps @ ps + pc @ pc) > 0:
            continue
        out[i] = (_pair_fit(cols.r0[rows], ps, pc, amplitude), float(ps @ ps + pc @ pc))
    return out


def _gain(cols, js, fitted) -> float:
    """||r0||^2 removed by the per-recording (a, b)."""
    total = 0.0
    for i, (ab, _) in fitted.items():
        rows = _by_recording(cols, i)
        r = cols.r0[rows]
        rest = r + ab[0] * cols.psi[rows, js[0]] + ab[1] * cols.psi[rows, js[1]]
        total += float(r @ r - rest @ rest)
    return total


def phase_spec(base, term, fitted, first):
    """base + the periodic term, its phases per recording from the fitted (a, b)."""
    phases = [(first, i, float(math.atan2(ab[1], ab[0]))) for i, (ab, _) in fitted.items()]
    return base.with_terms([term], phases=phases)


def judge_lines(search, params, lines, ports) -> list:
    """Periodic candidates at each line and port, refitted and judged (stage.Judged):
    `search` is the stage's shared context (stage._Search)."""
    from .stage import TermKnob, coefficient_knob

    out = []
    if not lines:
        return out
    ctx, base, splits, ev_base, budget = search.ctx, search.base, search.splits, search.ev_base, search.budget
    cands = periodic_candidates(params, [ln["frequency_hz"] for ln in lines], ports)
    cols = sensitivity_columns(ctx.replayer, ctx.targets, base, cands, splits.fit, ev_base["fit"], SCREEN_TIMESTEP_S)
    base_norm = float(cols.r0 @ cols.r0)
    models = []
    for k in range(0, len(cands), 2):
        js = (k, k + 1)
        free = _phases(cols, js)
        if not free:
            continue
        amps = np.array([math.hypot(*ab) for ab, _ in free.values()])
        info = np.array([w for _, w in free.values()])
        amplitude = float(np.sum(amps * info) / np.sum(info))
        fixed = _phases(cols, js, amplitude)
        share = _gain(cols, js, fixed) / base_norm if base_norm > 0 else 0.0
        models.append((share, k, amplitude, amps))
    models.sort(key=lambda m: -m[0])
    models = [m for m in models if m[0] >= 0.1][:budget.refits]
    if not models:
        return out
    sel_cands = [c for m in models for c in cands[m[1]:m[1] + 2]]
    sel = sensitivity_columns(ctx.replayer, ctx.targets, base, sel_cands, splits.selection, ev_base["selection"],
                              SCREEN_TIMESTEP_S)
    first = len(base.all_terms())
    for n, (share, k, amplitude, amps) in enumerate(models):
        c = cands[k]
        term = c.term.with_values(coefficient=amplitude, p2=0.0)
        fitted = _phases(cols, (k, k + 1), amplitude)
        fitted.update(_phases(sel, (2 * n, 2 * n + 1), amplitude))
        j = search.new_judged((c.group,), c.term.port, share, 2)
        j.periodic = {"frequency_hz": c.term.p1 / (2 * math.pi), "amplitude_linear": amplitude,
                      "amplitude_by_recording": [float(a) for a in amps],
                      "consistency": float(np.std(amps) / np.mean(amps)) if np.mean(amps) > 0 else math.inf}
        start = phase_spec(base, term, fitted, first)
        j.direction = _direction(cols, (k, k + 1), {i: v for i, v in fitted.items() if i in cols.indices})
        knob = TermKnob(first, "coefficient", coefficient_knob(first, term), f"{term.port}:periodic:c")
        out.append(search.refit_and_judge(start, [knob], [amplitude], j))
    return out


def _direction(cols, js, fitted) -> np.ndarray:
    d = np.zeros_like(cols.r0)
    for i, (ab, _) in fitted.items():
        rows = _by_recording(cols, i)
        d[rows] = ab[0] * cols.psi[rows, js[0]] + ab[1] * cols.psi[rows, js[1]]
    return d


def with_test_phases(ctx, chosen, base, test_idx, ev_base_test):
    """The chosen periodic model with its phase fitted (amplitude fixed) on the test
    recordings: the nuisance of each recording it is evaluated on."""
    spec = chosen.spec
    first = len(base.all_terms())
    term = spec.all_terms()[first]
    if not test_idx or ev_base_test is None:
        return spec
    probe = [term.with_values(coefficient=term.coefficient * 1e-3, p2=ph) for ph in (0.0, 0.5 * math.pi)]
    from .library import Candidate

    cands = [Candidate(t, "test", 1.0) for t in probe]
    cols = sensitivity_columns(ctx.replayer, ctx.targets, base, cands, test_idx, ev_base_test, SCREEN_TIMESTEP_S)
    fitted = _phases(cols, (0, 1), abs(term.coefficient))
    extra = [(first, i, float(math.atan2(ab[1], ab[0]))) for i, (ab, _) in fitted.items()]
    return spec.with_phases(spec.phases + tuple(extra))
