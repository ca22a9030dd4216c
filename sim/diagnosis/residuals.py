"""Recorded minus simulated: read at the recording's own times, band-limited,
with the nuisances profiled out (noise.py and nuisance.py say why).

Each recording contributes one comparison block per measured signal (theta and
x on a `digital` recording; x only on a `valve` one, where theta is the
imposed input). For a model's prediction y (on the simulation grid):

1. r = recorded - y(t_i - s) at the recording's own sample times t_i (the
   simulation is interpolated, never the recording); irregular samples are
   then read on a uniform grid for the spectral work (that only touches the
   residual, whose noise spectrum is estimated the same way);
2. r is band-limited (noise.BandLimit) and the nuisances are profiled out by
   least squares: the offset and the recording's hum lines (nuisance.py); no
   time shift is fitted (noise.py says why);
3. the block is weighted by w = 1 / sqrt(noise ms + (MODEL_FORM_FLOOR * RMS)^2),
   the residual an honest model leaves, so that a model's score, the mean
   over blocks of mean(w^2 r^2), is a reduced chi-square that is about 1 or
   less when the model agrees with the data and grows with every missing
   piece of physics. Each block counts once, whatever its length.

Above the band each uniformly sampled block also has a phase-free high-band
block (highband.py) whose cost is added to the score.

`estimate_noise` prepares the blocks from the nominal model's residual: hum
lines, quantization, the noise spectrum (noise.py), and which signals are
mostly nuisance and are not compared at all.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..laws import valve_time_constant
from .describe import RecordingInfo, steady_window
from .highband import HighBand, band_powers, hf_block, high_band, noise_powers
from .noise import (
    MODEL_FORM_FLOOR,
    BandLimit,
    Excess,
    band_limit,
    extend_low,
    mean_spectrum,
    with_input_noise,
    pooled,
    spectral_noise_sigma,
    spectrum_from_segments,
    white_noise_sigma,
    white_spectrum,
)
from .nuisance import BlockNuisances, HumSearch, find_mains, hum_lines, line_basis, mostly_nuisance, quantization_step

__all__ = ["SIGNALS", "UNITS", "Target", "Block", "Evaluation", "make_targets", "evaluate", "evaluate_many", "estimate_noise",
           "predicted_on_grid", "shift_for", "chi_square"]

SIGNALS = ("theta", "x")
UNITS = {"theta": "rad", "x": "m"}
_PERIODIC_MAX_HARMONICS = 60
_REST_SKIP_S = 0.010            # after motion the valve settles before a rest counts as noise


@dataclass
class Target:
    """One recording as the comparison sees it (times from its first sample)."""

    index: int
    info: RecordingInfo
    t: np.ndarray                      # the recording's own sample times
    grid: np.ndarray                   # a uniform reading of them for spectral work (t itself when uniform)
    recorded: dict                     # per measured signal, at t
    measured: tuple                    # signals the recording measures (valve rig: x only)
    rms: dict
    band: BandLimit
    inputs: np.ndarray | None = None   # u (digital) or imposed theta (valve), at t
    signals: tuple = ()                # signals compared (measured and not mostly nuisance)
    noise: dict = field(default_factory=dict)       # signal -> NoiseSpectrum
    nuisances: dict = field(default_factory=dict)   # signal -> BlockNuisances
    basis: dict = field(default_factory=dict)       # signal -> (Q, R) of the band-limited nuisance basis
    white: dict = field(default_factory=dict)       # signal -> Whitened (the noise-whitened comparison)
    hum: dict = field(default_factory=dict)         # signal -> [line frequencies]
    hb: HighBand | None = None
    rec_hf: dict = field(default_factory=dict)
    ripple_hf: dict = field(default_factory=dict)
    noise_hf: dict = field(default_factory=dict)    # signal -> noise power per high band
    params: object = None                           # the nominal ValveParameters
    _noise_ms: dict = field(default_factory=dict)
    _noise_dof: dict = field(default_factory=dict)   # signal -> (the NoiseSpectrum, its dof_of_ms)

    @property
    def uniform(self) -> bool:
        return self.info.uniform

    @property
    def sample_period(self) -> float:
        return float(self.grid[1] - self.grid[0])

    def to_grid(self, v: np.ndarray) -> np.ndarray:
        return v if self.uniform else np.interp(self.grid, self.t, v)

    def noise_ms(self, sig: str) -> float:
        if sig not in self._noise_ms:
            spec = self.noise.get(sig)
            self._noise_ms[sig] = spec.band_ms(self.band) if spec is not None else 0.0
        return self._noise_ms[sig]

    def noise_dof(self, sig: str) -> tuple[float, float]:
        """(dof of a band-limited mean square over the record, dof of the noise estimate)."""
        spec = self.noise.get(sig)
        if spec is None:
            return 1.0, math.inf
        hit = self._noise_dof.get(sig)      # every evaluation asks: kept with the spectrum it is of
        if hit is None or hit[0] is not spec:
            hit = self._noise_dof[sig] = (spec, spec.dof_of_ms(float(self.grid[-1] - self.grid[0]), self.band))
        return hit[1], spec.dof

    def weight(self, sig: str) -> float:
        """1 / sqrt(noise ms + (floor RMS)^2) of the whitened comparison."""
        w = self.white[sig]
        return 1.0 / math.sqrt(w.noise_ms + (MODEL_FORM_FLOOR ** 2) * w.signal_ms + 1e-300)


@dataclass(frozen=True)
class Whitened:
    """The noise-whitened comparison of one block: the filter G = H sqrt(S_ref/S) on
    the FFT grid of the record, its nuisance basis, and its noise statistics."""

    gain: np.ndarray        # G on rfftfreq(m)
    basis: np.ndarray       # orthonormal whitened nuisance basis (grid x k)
    noise_ms: float         # S_ref * int |H|^2 df: the whitened noise's mean square
    dof: float              # of a mean square of the whitened noise over the record
    signal_ms: float        # mean square of the whitened recorded signal (the floor's reference)


def make_targets(recordings, infos, controller_period_s: float) -> list[Target]:
    out = []
    for i, (rec, info) in enumerate(zip(recordings, infos)):
        t = rec.t - rec.t[0]
        period = 1.0 / info.sample_rate_hz
        grid = t if info.uniform else np.arange(int(math.floor(t[-1] / period + 1e-6)) + 1) * period
        measured = ("x",) if rec.experiment == "valve" else SIGNALS
        recorded = {sig: np.asarray(getattr(rec, sig), dtype=float) for sig in measured}
        rms = {sig: float(np.sqrt(np.mean(recorded[sig] ** 2))) for sig in measured}
        source = rec.theta if rec.experiment == "valve" else rec.u
        band = band_limit(info.sample_rate_hz, controller_period_s)
        # above the band only power is compared, and only where the replay can know it: not on
        # irregular samples, and not where the input jumps (the power a jump puts there depends
        # on where in its sample interval it happened, which the recording cannot tell)
        hb = high_band(band.cutoff_hz, info.sample_rate_hz, len(grid)) if info.uniform and not info.jumps else None
        tg = Target(i, info, t, grid, recorded, measured, rms, band, np.asarray(source, dtype=float),
                    signals=measured, hb=hb, params=rec.params)
        if hb is not None:
            tg.rec_hf = {sig: band_powers(hb, recorded[sig]) for sig in measured}
        out.append(tg)
    return out


@dataclass
class Block:
    index: int
    signal: str
    residual: np.ndarray     # band-limited, nuisances profiled out, on the target grid
    excess: Excess
    weight: float
    nuisance_coef: np.ndarray | None = None     # Q^T r: the profiled offset and hum
    whitened: np.ndarray | None = None          # the same residual, noise-whitened (tests and fits)

    @property
    def cost(self) -> float:
        """Reduced chi-square of the block: whitened mean square over noise + floor."""
        return self.excess.white_ms * self.weight**2


@dataclass
class Evaluation:
    """One model against a subset of recordings."""

    shift: float
    blocks: dict
    failed: bool = False
    hf: dict = field(default_factory=dict)     # (i, sig) -> highband.HFBlock

    @property
    def score(self) -> float:
        if self.failed or not self.blocks:
            return math.inf
        total = sum(b.cost for b in self.blocks.values()) + sum(b.cost for b in self.hf.values())
        return float(total / len(self.blocks))

    def subset(self, indices) -> Evaluation:
        """The part of this evaluation on the recordings `indices` (each block is one
        recording's: nothing is recomputed)."""
        keep = set(indices)
        return Evaluation(self.shift, {k: b for k, b in self.blocks.items() if k[0] in keep}, self.failed,
                          {k: b for k, b in self.hf.items() if k[0] in keep})

    def vector(self, targets: list[Target]) -> np.ndarray:
        """Weighted, decimated residual for least squares (time-domain blocks, then
        high-band blocks): its sum of squares is about n_blocks * score."""
        parts = []
        for (i, _sig), b in self.blocks.items():
            k = targets[i].band.decimation
            r = b.whitened[::k]
            parts.append(r * (b.weight / math.sqrt(len(r))))
        for b in self.hf.values():
            parts.append(b.d * b.weight)
        return np.concatenate(parts) if parts else np.zeros(0)

    def block_slices(self, targets: list[Target]) -> list[tuple[tuple, slice]]:
        out, start = [], 0
        for key, b in self.blocks.items():
            n = len(b.whitened[:: targets[key[0]].band.decimation])
            out.append((key, slice(start, start + n)))
            start += n
        for key, b in self.hf.items():
            out.append((("hf",) + key, slice(start, start + len(b.d))))
            start += len(b.d)
        return out

    def pooled(self, sig: str) -> Excess | None:
        parts = [b.excess for (i, s), b in self.blocks.items() if s == sig]
        return pooled(parts) if parts else None

    def nrmse(self) -> dict:
        """docs/recordings.md NRMSE per signal over these recordings (band-limited, nuisances removed)."""
        out = {}
        for sig in SIGNALS:
            p = self.pooled(sig)
            if p is not None:
                out[sig] = p.nrmse
        return out

    def excess_nrmse(self) -> dict:
        out = {}
        for sig in SIGNALS:
            p = self.pooled(sig)
            if p is not None:
                out[sig] = p.excess_nrmse
        return out

    def combined_nrmse(self) -> float:
        """RMS over the signals of the per-signal NRMSE (one number per model)."""
        v = list(self.nrmse().values())
        return float(math.sqrt(np.mean(np.square(v)))) if v else math.nan

    def nuisance_values(self, targets: list[Target], key) -> tuple[float, list]:
        """(offset, [(frequency, amplitude, phase)]) profiled on block `key` (band-limited units)."""
        b = self.blocks[key]
        tg = targets[key[0]]
        Q, R = tg.basis[key[1]]
        coef = np.linalg.solve(R, b.nuisance_coef)
        lines = []
        for j, f in enumerate(tg.hum.get(key[1], [])):
            a, c = coef[1 + 2 * j], coef[2 + 2 * j]
            lines.append((f, float(math.hypot(a, c)), float(math.atan2(a, c))))
        return float(coef[0]), lines


def chi_square(targets: list[Target], ev: Evaluation) -> tuple[float, float]:
    """(X, X_floor) of an evaluation's whitened blocks: X = sum_b nu_b max(ms_b, n_b) / n_b, the
    chi-square of the residual counted down to the noise only (below it nothing is bought),
    and X_floor = sum_b nu_b floor^2 ms_signal,b / n_b, the chi-square a model-form misfit of
    the certified size (MODEL_FORM_FLOOR of every signal) would add."""
    x = xf = 0.0
    for (i, sig), b in ev.blocks.items():
        wt = targets[i].white[sig]
        if wt.noise_ms <= 0:
            continue
        x += wt.dof * max(b.excess.white_ms, wt.noise_ms) / wt.noise_ms
        xf += wt.dof * (MODEL_FORM_FLOOR**2) * wt.signal_ms / wt.noise_ms
    return x, xf


def shift_for(target: Target, shift: float) -> float:
    """The common shift as it applies to one recording: none on the valve rig,
    where the input is the recorded theta, stamped like x."""
    return shift if target.info.experiment == "digital" else 0.0


def predicted_on_grid(target: Target, pred, sig: str, shift: float) -> np.ndarray:
    """A predicted signal read at the recording's own times t - shift, then on its grid."""
    return target.to_grid(np.interp(target.t - shift_for(target, shift), pred.t, getattr(pred, sig)))


def _residual(tg: Target, pred, sig: str, at_t: np.ndarray | None = None) -> np.ndarray:
    """Raw residual at the recording's own times, on its grid (`at_t`: the prediction
    already read at them)."""
    if at_t is None:
        at_t = np.interp(tg.t, pred.t, getattr(pred, sig))
    return tg.to_grid(tg.recorded[sig] - at_t)


def evaluate(targets: list[Target], preds: list, indices: list[int], shift: float | None = None, *,
             full: bool = True) -> Evaluation:
    """Compare predictions with the recordings `indices`: the offsets and hum lines are
    profiled out by least squares (generalised, on the whitened residual).

    `full=False` computes only what a fit needs (the whitened residual, its score
    and vector), not the physical residual that NRMSE, structure and figures read.
    `shift` is kept for the callers that pass one; no time shift is applied
    (noise.py says why)."""
    del shift
    return evaluate_many(targets, [preds], indices, full=full)[0]


def evaluate_many(targets: list[Target], preds_of: list, indices: list[int], *, full: bool = True
                  ) -> list[Evaluation]:
    """`evaluate` of several models' predictions (preds_of[model][k]: of recording
    indices[k]) on the same recordings: each recording's residuals of every model go through
    one FFT each way, float for float what `evaluate` gives model by model."""
    indices = list(indices)
    ok = [k for k, preds in enumerate(preds_of) if not any(p is None for p in preds)]
    blocks = {k: {} for k in ok}
    hf = {k: {} for k in ok}
    if ok:
        for j, i in enumerate(indices):
            if targets[i].signals:
                for k, (b, h) in zip(ok, _recording_blocks(targets[i], [preds_of[k][j] for k in ok], full)):
                    blocks[k].update(b)
                    hf[k].update(h)
    return [Evaluation(0.0, blocks[k], hf=hf[k]) if k in blocks else Evaluation(0.0, {}, failed=True)
            for k in range(len(preds_of))]


def _recording_blocks(tg: Target, preds: list, full: bool) -> list[tuple[dict, dict]]:
    """The comparison blocks and high-band blocks of one recording (evaluate), per model of
    `preds` (each model's rows stacked: one FFT call each way for all)."""
    i = tg.index
    signals = tg.signals
    ns = len(signals)
    pairs = [(pred, sig) for pred in preds for sig in signals]      # model after model
    at_t = [np.interp(tg.t, pred.t, getattr(pred, sig)) for pred, sig in pairs]
    rows = [_residual(tg, pred, sig, y) for (pred, sig), y in zip(pairs, at_t)]
    n = len(tg.grid)
    spec, m, pad = tg.band.spectrum(np.vstack(rows))
    gains = np.vstack([tg.white[sig].gain for sig in signals] * len(preds))
    white = tg.band.back(spec * gains, m, pad, n)
    phys = tg.band.back(spec * tg.band.response(m), m, pad, n) if full else None
    hf_all = _hf_blocks(tg, at_t, len(preds))
    out = []
    for q in range(len(preds)):
        blocks = {}
        for k, sig in enumerate(signals):
            row = q * ns + k
            wt = tg.white[sig]
            wres = white[row] - wt.basis @ (wt.basis.T @ white[row])
            n_dof, noise_dof = tg.noise_dof(sig)
            if full:
                Q, _ = tg.basis[sig]
                c = Q.T @ phys[row]
                res = phys[row] - Q @ c
                ms = float(np.mean(res**2))
            else:
                res, c, ms = None, None, math.nan
            ex = Excess(ms, tg.noise_ms(sig), tg.rms[sig] ** 2, n_dof, noise_dof, n, float(np.mean(wres**2)),
                        wt.noise_ms, wt.dof)
            blocks[i, sig] = Block(i, sig, res, ex, tg.weight(sig), c, wres)
        out.append((blocks, hf_all[q]))
    return out


def _hf_blocks(tg: Target, at_t: list, models: int) -> list[dict]:
    """The high-band blocks of one recording per model, from the compared signals'
    predictions read at its sample times (`at_t`: each model's rows in the order of
    tg.signals, model after model)."""
    if tg.hb is None or not tg.ripple_hf:
        return [{} for _ in range(models)]
    powers = band_powers(tg.hb, np.vstack(at_t))[0]
    out = []
    for q in range(models):
        blocks = {}
        for sig, p_pred in zip(tg.signals, powers[q * len(tg.signals):(q + 1) * len(tg.signals)]):
            p_rec, dof = tg.rec_hf[sig]
            blocks[tg.index, sig] = hf_block(tg.index, sig, p_rec=p_rec, dof=dof, p_pred=p_pred,
                                             p_noise=tg.noise_hf[sig], p_ripple_nominal=tg.ripple_hf[sig],
                                             rms=tg.rms[sig])
        out.append(blocks)
    return out


# ------------------------------------------------------------------ nuisances and noise
def _aperiodic(tg: Target, r: np.ndarray, full: bool = True) -> tuple | None:
    """(the steady window's residual minus its period mean, the number of periods P,
    the window's times); `full=False` removes only the harmonics in the comparison band."""
    info = tg.info
    m = steady_window(info, tg.grid)
    tw, rw = tg.grid[m], r[m]
    f = info.frequency_hz
    periods = (tw[-1] - tw[0] + tg.sample_period) * f if len(tw) > 1 else 0.0
    P = int(round(periods))
    if P < 2 or len(rw) < 32:
        return None
    M = info.sample_rate_hz / f
    if abs(M - round(M)) < 1e-6 * M and len(rw) >= P * round(M):
        M = int(round(M))
        seg = rw[-P * M:].reshape(P, M)
        return (seg - seg.mean(axis=0)).ravel(), P, tw[-P * M:]
    top = min(0.45 * info.sample_rate_hz, 1.5 * tg.band.cutoff_hz, _PERIODIC_MAX_HARMONICS * f)
    if not full:
        top = min(top, tg.band.cutoff_hz)
    k = np.arange(1, int(top // f) + 1)
    X = line_basis(tw - tw[0], k * f)
    coef = np.linalg.solve(X.T @ X, X.T @ rw)
    n_w = int(round(P * M))          # whole periods, so the harmonics sit on every P-th bin
    return (rw - X @ coef)[-n_w:], P, tw[-n_w:]


def _rest_segments(tg: Target, r: np.ndarray) -> list[np.ndarray]:
    out = []
    for a, b in tg.info.rests:
        start = a if a <= 0.0 else a + _REST_SKIP_S
        m = (tg.grid >= start) & (tg.grid <= b)
        if m.sum() >= 32:
            seg = r[m]
            out.append(seg - np.mean(seg))
    return out


def _white_level(tg: Target, r: np.ndarray, controller_period_s: float) -> float:
    d4 = white_noise_sigma(r)
    spec = spectral_noise_sigma(r, tg.info.sample_rate_hz, 1.0 / controller_period_s)
    return d4 if spec is None else min(d4, spec)


def estimate_noise(targets: list[Target], preds: list, indices: list[int], controller_period_s: float) -> None:
    """Nuisances and noise of every block from the raw residual to the nominal `preds`:
    hum lines (searched over the set), quantization, offset, the noise spectrum
    (noise.py), the band-limited nuisance basis, and which signals are mostly
    nuisance; the nominal model's own high-band powers (its PWM ripple)."""
    raw = {}
    for i, pred in zip(indices, preds):
        tg = targets[i]
        for sig in tg.measured:
            raw[i, sig] = _residual(tg, pred, sig)
    # 1. hum: one mains family per signal over the set, searched where the model's misfit
    #    cannot look like a line (a periodic recording's residual minus its period mean)
    searches = {}
    for (i, sig), r in raw.items():
        tg = targets[i]
        info = tg.info
        top = min(tg.band.cutoff_hz, 0.45 * info.sample_rate_hz)
        ap = _aperiodic(tg, r - np.mean(r), full=False) if info.periodic else None
        if ap is not None:
            t_w, r_w = ap[2], ap[0]
            excited = tuple(k * info.frequency_hz for k in range(1, int(top // info.frequency_hz) + 2))
            searches[i, sig] = HumSearch(t_w, r_w, excited, top, exclude_neighbours=False,
                                         record_s=float(tg.grid[-1]))
        else:
            searches[i, sig] = HumSearch(tg.grid, r, tuple(info.lines_hz), top)
    mains, harmonics = {}, {}
    for sig in SIGNALS:
        group = [v for k, v in searches.items() if k[1] == sig]
        if group:
            mains[sig], harmonics[sig] = find_mains(group)
    # 2. per block: hum lines, nuisance basis, noise-only segments
    own, pending = {}, []
    for (i, sig), r in raw.items():
        tg = targets[i]
        nz = BlockNuisances(quantization_step=quantization_step(tg.recorded[sig]))
        lines, blocked = hum_lines(searches[i, sig], mains[sig], harmonics[sig]) if mains.get(sig) else ([], [])
        nz.hum_not_separable = [round(f, 3) for f in blocked]
        tg.hum[sig] = lines
        B = line_basis(tg.grid, lines)
        coef, *_ = np.linalg.lstsq(B, r, rcond=None)
        clean = r - B @ coef
        nz.offset = float(coef[0])
        for j, f in enumerate(lines):
            a, c = coef[1 + 2 * j], coef[2 + 2 * j]
            nz.hum.append({"frequency_hz": round(f, 3), "amplitude": float(math.hypot(a, c)),
                           "phase_rad": float(math.atan2(a, c))})
        Q, R = np.linalg.qr(tg.band.apply(B.T).T)
        tg.basis[sig] = (Q, R)
        q = nz.quantization_step or 0.0
        floor = 2.0 * (q * q / 12.0) / tg.info.sample_rate_hz
        segments, source = [], ""
        if tg.info.periodic:
            ap = _aperiodic(tg, clean)
            if ap is not None:
                segments, source = [(ap[0], ap[1])], "period average"
        rests = _rest_segments(tg, clean)
        if rests:
            segments += rests
            source = "period average and rest stretches" if source else "rest stretches"
        spec = spectrum_from_segments(segments, tg.info.sample_rate_hz, source, floor=floor,
                                      cutoff_hz=tg.band.cutoff_hz) if segments else None
        if spec is not None:
            own[i, sig] = spec
            tg.noise[sig] = spec
        else:
            pending.append((i, sig, clean, floor))
        tg.nuisances[sig] = nz
    for (i, sig), spec in own.items():
        targets[i].noise[sig] = extend_low(spec, [s for (j, s2), s in own.items() if s2 == sig])
    for i, sig, clean, floor in pending:
        tg = targets[i]
        donors = [s for (j, s2), s in own.items() if s2 == sig]
        if donors:
            spec = mean_spectrum(donors, tg.info.sample_rate_hz, f"borrowed from {len(donors)} recording(s)", floor)
        else:
            sigma = _white_level(tg, clean, controller_period_s)
            spec = white_spectrum(sigma, tg.info.sample_rate_hz, "assumed white (level above the valve's response)",
                                  floor=floor)
        tg.noise[sig] = spec
    # the valve rig: the replay imposes the recorded theta, the rig imposed the true one, so the
    # theta sensor's noise (the set's digital recordings', the same sensor) reaches x's residual
    theta_donors = [s for (j, s2), s in own.items() if s2 == "theta"]
    for i in indices:
        tg = targets[i]
        if tg.info.experiment != "valve" or "x" not in tg.noise or not theta_donors:
            continue
        s_theta = mean_spectrum(theta_donors, tg.info.sample_rate_hz, "theta sensor")
        if s_theta is not None:
            tg.noise["x"] = with_input_noise(tg.noise["x"], s_theta, tg.params.screw_lead,
                                             valve_time_constant(tg.params))
    # the valve rig's imposed jumps: where in its sample interval a jump happened is unknown
    # (+-half a sample, uniform), and x answers a timing error d of a jump A with
    # A d / tau_v exp(-t/tau_v): per jump A^2 T_s^2 / (24 tau_v) of energy, spread like a lag
    for i in indices:
        tg = targets[i]
        if tg.info.experiment != "valve" or not tg.info.jumps or "x" not in tg.noise:
            continue
        p = tg.params
        tau = valve_time_constant(p)
        th = tg.to_grid(tg.inputs)
        at = [int(np.searchsorted(tg.grid, tj)) for tj in tg.info.jumps]
        steps = [th[min(k, len(th) - 1)] - th[max(k - 1, 0)] for k in at]
        energy = sum((p.screw_lead * d) ** 2 for d in steps) * tg.sample_period**2 / (24.0 * tau)
        tg.noise["x"] = tg.noise["x"].with_replay(energy / float(tg.grid[-1] - tg.grid[0]), tau)
    # 3. the whitened comparison; mostly nuisance? noise summary; the nominal model's high-band power
    for i, pred in zip(indices, preds):
        tg = targets[i]
        keep = []
        n = len(tg.grid)
        m = tg.band.fft_length(n)
        for sig in tg.measured:
            spec = tg.noise[sig]
            G, ref = spec.whitening(tg.band, m)
            f = np.fft.rfftfreq(m, tg.sample_period)
            h2 = tg.band.gain2(f)
            duration = float(tg.grid[-1] - tg.grid[0])
            noise_ms = ref * float(np.sum(h2) * (f[1] - f[0]))
            dof = 2.0 * duration * float(np.sum(h2)) ** 2 / float(np.sum(h2**2)) * (f[1] - f[0])
            B = line_basis(tg.grid, tg.hum[sig])
            sp, mm, pad = tg.band.spectrum(np.vstack([B.T, tg.to_grid(tg.recorded[sig])[None, :]]))
            wb = tg.band.back(sp * G, mm, pad, n)
            Qw, _ = np.linalg.qr(wb[:-1].T)
            sig_w = wb[-1] - Qw @ (Qw.T @ wb[-1])
            tg.white[sig] = Whitened(G, Qw, noise_ms, dof, float(np.mean(sig_w**2)))
        for sig in tg.measured:
            nz, spec = tg.nuisances[sig], tg.noise[sig]
            response = np.interp(tg.t, pred.t, getattr(pred, sig))
            hum_rms = math.sqrt(sum(0.5 * h["amplitude"] ** 2 for h in nz.hum))
            nz.mostly_nuisance = mostly_nuisance(nz.offset, hum_rms, response, UNITS[sig])
            colour, ratio = spec.colour(tg.band.cutoff_hz)
            nz.noise = {"sigma_per_sample": spec.sigma_per_sample,
                        "sigma_in_band": math.sqrt(tg.noise_ms(sig)),
                        "spectrum": colour, "low_to_high_density_ratio": ratio, "estimated_from": spec.source}
            if nz.mostly_nuisance is None:
                keep.append(sig)
        tg.signals = tuple(keep)
        if tg.hb is not None:
            tg.ripple_hf = {sig: band_powers(tg.hb, np.interp(tg.t, pred.t, getattr(pred, sig)))[0]
                            for sig in tg.signals}
            tg.noise_hf = {sig: noise_powers(tg.hb, tg.noise[sig]) for sig in tg.signals}
