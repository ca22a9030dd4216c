"""Recorded minus simulated, band-limited and aligned (noise.py says why).

Each recording contributes one comparison block per measured signal (theta and
x on a `digital` recording; x only on a `valve` one, where theta is the
imposed input). A block's residual is weighted by

    w = 1 / sqrt(sigma_band^2 + (MODEL_FORM_FLOOR * RMS_recorded)^2),

the residual an honest model leaves (noise plus model-form floor), so the
score of a model, the mean over blocks of mean(w^2 r^2), is a reduced
chi-square that is about 1 or less when the model agrees with the data and
grows with every missing piece of physics. Each block counts once, whatever
its length, so that a small-amplitude dwell weighs as much as a full-stroke one.

Above the band, each block also has a phase-free high-band block
(highband.py) whose cost is added to the score (the score stays normalised by
the number of time-domain blocks: for an honest model the high-band costs are
small).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .describe import RecordingInfo
from .highband import HighBand, band_powers, hf_block, high_band, noise_powers
from .noise import MAX_SHIFT_SAMPLES, MODEL_FORM_FLOOR, BandLimit, Excess, band_limit, pooled

SIGNALS = ("theta", "x")


@dataclass
class Target:
    """One recording as the comparison sees it: a uniform grid from t = 0."""

    index: int
    info: RecordingInfo
    t: np.ndarray
    recorded: dict
    signals: tuple
    rms: dict
    band: BandLimit
    inputs: np.ndarray | None = None            # u (digital) or imposed theta (valve) on the grid
    sigma: dict = field(default_factory=dict)   # per-sample white-noise sigma, per signal
    hb: HighBand | None = None                  # the high band above the comparison band
    rec_hf: dict = field(default_factory=dict)  # recorded band powers and their dof, per signal
    ripple_hf: dict = field(default_factory=dict)  # the nominal model's band powers, per signal

    @property
    def sample_period(self) -> float:
        return float(self.t[1] - self.t[0])

    def noise_ms(self, sig: str) -> float:
        return (self.sigma.get(sig, 0.0) * self.band.noise_gain) ** 2

    def weight(self, sig: str) -> float:
        return 1.0 / math.sqrt(self.noise_ms(sig) + (MODEL_FORM_FLOOR * self.rms[sig]) ** 2 + 1e-300)


def make_targets(recordings, infos, controller_period_s: float) -> list[Target]:
    out = []
    for i, (rec, info) in enumerate(zip(recordings, infos)):
        t_rel = rec.t - rec.t[0]
        dt = float(np.median(np.diff(t_rel)))
        n = int(math.floor(t_rel[-1] / dt + 1e-6)) + 1
        grid = np.arange(n) * dt
        uniform = len(grid) == len(t_rel) and np.allclose(grid, t_rel, atol=1e-3 * dt)
        signals = ("x",) if rec.experiment == "valve" else SIGNALS
        recorded = {}
        for sig in signals:
            y = getattr(rec, sig)
            recorded[sig] = y.copy() if uniform else np.interp(grid, t_rel, y)
        rms = {sig: float(np.sqrt(np.mean(recorded[sig] ** 2))) for sig in signals}
        source = rec.theta if rec.experiment == "valve" else rec.u
        inputs = source.copy() if uniform else np.interp(grid, t_rel, source)
        band = band_limit(1.0 / dt, controller_period_s)
        tg = Target(i, info, grid, recorded, signals, rms, band, inputs,
                    hb=high_band(band.cutoff_hz, 1.0 / dt, len(grid)))
        if tg.hb is not None:
            tg.rec_hf = {sig: band_powers(tg.hb, recorded[sig]) for sig in signals}
        out.append(tg)
    return out


@dataclass
class Block:
    index: int
    signal: str
    residual: np.ndarray     # band-limited, on the target grid
    excess: Excess
    weight: float

    @property
    def cost(self) -> float:
        return self.excess.mean_square * self.weight**2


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

    def vector(self, targets: list[Target]) -> np.ndarray:
        """Weighted, decimated residual for least squares (time-domain blocks, then
        high-band blocks): its sum of squares is about n_blocks * score."""
        parts = []
        for (i, sig), b in self.blocks.items():
            k = targets[i].band.decimation
            r = b.residual[::k]
            parts.append(r * (b.weight / math.sqrt(len(r))))
        for b in self.hf.values():
            parts.append(b.d * b.weight)
        return np.concatenate(parts)

    def block_slices(self, targets: list[Target]) -> list[tuple[tuple, slice]]:
        out, start = [], 0
        for key, b in self.blocks.items():
            n = len(b.residual[:: targets[key[0]].band.decimation])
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
        """docs/recordings.md NRMSE per signal over these recordings (band-limited, aligned)."""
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


def shift_for(target: Target, shift: float) -> float:
    """The common shift as it applies to one recording: none on the valve rig,
    where the input is the recorded theta, stamped like x."""
    return shift if target.info.experiment == "digital" else 0.0


def predicted_on_grid(target: Target, pred, sig: str, shift: float) -> np.ndarray:
    """A predicted signal read on the recording's grid at t - shift."""
    return np.interp(target.t - shift_for(target, shift), pred.t, getattr(pred, sig))


def _raw(target: Target, pred, sig: str, shift: float) -> np.ndarray:
    y = getattr(pred, sig)
    return target.recorded[sig] - np.interp(target.t - shift, pred.t, y)


def _filtered(targets, preds, indices, shifts) -> dict:
    """Band-limited residuals {(i, sig): array (len(shifts), n)}, one FFT batch per recording."""
    out = {}
    for i, pred in zip(indices, preds):
        tg = targets[i]
        own = [shift_for(tg, s) for s in shifts]
        rows = [_raw(tg, pred, sig, s) for sig in tg.signals for s in own]
        f = tg.band.apply(np.vstack(rows))
        for k, sig in enumerate(tg.signals):
            out[i, sig] = f[k * len(shifts):(k + 1) * len(shifts)]
    return out


def _blocks(targets, filtered, row: int) -> dict:
    blocks = {}
    for (i, sig), f in filtered.items():
        tg = targets[i]
        r = f[row]
        n_ind = len(r) * tg.band.bandwidth_share
        ex = Excess(float(np.mean(r**2)), tg.noise_ms(sig), tg.rms[sig] ** 2, n_ind)
        blocks[i, sig] = Block(i, sig, r, ex, tg.weight(sig))
    return blocks


def _parabola_min(xs, ys, lo, hi) -> tuple[float, float]:
    """(argmin, min) of the parabola through three points, clipped to [lo, hi]."""
    (x0, x1, x2), (c_m, c_0, c_p) = xs, ys
    curv = c_p + c_m - 2 * c_0
    if curv <= 0:
        k = int(np.argmin(ys))
        return xs[k], ys[k]
    h = x2 - x1
    s = float(np.clip(x1 + 0.5 * h * (c_m - c_p) / curv, lo, hi))
    a = curv / (2 * h * h)
    b = (c_p - c_m) / (2 * h)
    return s, c_0 + b * (s - x1) + a * (s - x1) ** 2


def _shift(blocks_by_probe, probes, bound) -> float:
    """The common time shift from the signals that agree with the model.

    Per signal, the mean block cost (reduced chi-square, quadratic in s) is
    minimised over s (parabola through the probes). The signals' optima are
    averaged with weights 1/c_min^2: a signal the model matches (c ~ 1) sets
    the convention shift, one with a large physical misfit (a lagging sensor,
    a dead band) cannot drag it."""
    signals = sorted({sig for (_, sig) in blocks_by_probe[0]})
    num = den = 0.0
    for sig in signals:
        c = [float(np.mean([b.cost for (i, s), b in blocks.items() if s == sig])) for blocks in blocks_by_probe]
        s_opt, c_min = _parabola_min(probes, c, -bound, bound)
        w = 1.0 / max(c_min, 1e-3) ** 2
        num += w * s_opt
        den += w
    return num / den if den > 0 else 0.0


def evaluate(targets: list[Target], preds: list, indices: list[int], shift: float | None = None) -> Evaluation:
    """Compare predictions with the recordings `indices`.

    shift=None fits the common time shift s (|s| <= half a sample period,
    _shift): the predictions are read at t - s."""
    if any(p is None for p in preds):
        return Evaluation(0.0, {}, failed=True)
    hf = _hf_blocks(targets, preds, indices)
    if shift is not None:
        return Evaluation(shift, _blocks(targets, _filtered(targets, preds, indices, [shift]), 0), hf=hf)
    bound = MAX_SHIFT_SAMPLES * min(targets[i].sample_period for i in indices)
    probes = (-bound, 0.0, bound)
    filt = _filtered(targets, preds, indices, probes)
    s = _shift([_blocks(targets, filt, k) for k in range(3)], probes, bound)
    return Evaluation(s, _blocks(targets, _filtered(targets, preds, indices, [s]), 0), hf=hf)


def _hf_blocks(targets, preds, indices) -> dict:
    out = {}
    for i, pred in zip(indices, preds):
        tg = targets[i]
        if tg.hb is None or not tg.ripple_hf:
            continue
        for sig in tg.signals:
            p_rec, dof = tg.rec_hf[sig]
            p_pred, _ = band_powers(tg.hb, np.interp(tg.t, pred.t, getattr(pred, sig)))
            out[i, sig] = hf_block(i, sig, p_rec, dof, p_pred, noise_powers(tg.hb, tg.sigma.get(sig, 0.0)),
                                   tg.ripple_hf[sig], tg.rms[sig])
    return out


def estimate_noise(targets: list[Target], preds: list, indices: list[int], controller_period_s: float) -> None:
    """Per-sample noise sigma of every block from the raw residual to the nominal
    `preds` (the smaller of the spectral and the 4th-difference estimate, noise.py),
    and the nominal model's own high-band powers (its PWM ripple)."""
    from .noise import spectral_noise_sigma, white_noise_sigma

    for i, pred in zip(indices, preds):
        tg = targets[i]
        for sig in tg.signals:
            raw = _raw(tg, pred, sig, 0.0)
            d4 = white_noise_sigma(raw)
            spec = spectral_noise_sigma(raw, 1.0 / tg.sample_period, 1.0 / controller_period_s)
            tg.sigma[sig] = d4 if spec is None else min(d4, spec)
            if tg.hb is not None:
                tg.ripple_hf[sig] = band_powers(tg.hb, np.interp(tg.t, pred.t, getattr(pred, sig)))[0]
