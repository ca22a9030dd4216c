"""Data-driven signatures of a residual that no hypothesis explains.

Only used for an `unexplained` verdict, and reported as a suggestion, not as
physics: the vocabulary of docs/physics.md section 6 could not express the
mismatch, so these are shapes of the residual, fitted to it directly with the
nominal simulation y as the only regressor (each band-limited like the
residual):

- dead band / backlash on the measured signal: r ~ c (play_b(y) - y), the play
  operator of half-width b (out_i = clip(out_{i-1}, y_i - b, y_i + b));
- static sensor nonlinearity: r ~ a y + c y^3;
- gain drifting over the record: r ~ (a + c t/t_end) y;
- slow drift: residual energy below half the lowest dwell frequency.

The share is the fraction of the residual energy the signature removes.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

from .residuals import predicted_on_grid

__all__ = ["MIN_SHARE", "signatures"]

MIN_SHARE = 0.5


def _play(y: np.ndarray, b: float) -> np.ndarray:
    out = np.empty_like(y)
    v = float(y[0])
    for i, yi in enumerate(y.tolist()):
        if v < yi - b:
            v = yi - b
        elif v > yi + b:
            v = yi + b
        out[i] = v
    return out


def _lstsq_share(r_list, X_list) -> tuple[float, np.ndarray]:
    X = np.vstack(X_list)
    r = np.concatenate(r_list)
    coef, *_ = np.linalg.lstsq(X, r, rcond=None)
    sst = float(np.sum(r**2))
    return (1.0 - float(np.sum((r - X @ coef) ** 2)) / sst if sst > 0 else 0.0), coef


def signatures(targets, ev, preds, *, indices, sig: str, min_frequency: float | None) -> list[dict]:
    """Signatures of signal `sig` over the blocks of `ev`, best first."""
    pred_of = dict(zip(indices, preds))
    items = []
    for (i, s), b in ev.blocks.items():
        if s != sig:
            continue
        tg = targets[i]
        y = predicted_on_grid(tg, pred_of[i], sig, ev.shift)
        items.append((tg, y, b.residual))
    if not items:
        return []
    out = []
    scale = max(float(np.max(np.abs(y))) for _, y, _ in items)
    def dead_band(half):
        X = [tg.band.apply(_play(y, half) - y)[:, None] for tg, y, _ in items]
        share, coef = _lstsq_share([r for _, _, r in items], X)
        return share, half, coef[0]

    grid = np.geomspace(1e-4 * scale, 0.1 * scale, 16)
    trials = [dead_band(h) for h in grid]
    k = int(np.argmax([t[0] for t in trials]))
    lo_b, hi_b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    fine = minimize_scalar(lambda lb: -dead_band(math.exp(lb))[0], bounds=(math.log(lo_b), math.log(hi_b)),
                           method="bounded", options={"xatol": 0.01})
    best = max(trials[k], dead_band(math.exp(fine.x)), key=lambda t: t[0])
    if best:
        share, half, c = best
        out.append({"signature": "dead band (backlash) on the measured signal", "share": round(share, 3),
                    "parameters": {"half_width": float(f"{half:.4g}"), "amplitude_factor": round(float(c), 3)},
                    "detail": f"total width 2b = {2 * half:.3g} (b = {half:.3g}) in the units of {sig}, "
                              f"amplitude factor {c:.2f}"})
    X, R = [], []
    for tg, y, r in items:
        X.append(np.column_stack([tg.band.apply(y), tg.band.apply(y**3)]))
        R.append(r)
    share, coef = _lstsq_share(R, X)
    out.append({"signature": "static nonlinearity of the sensor (linear + cubic)", "share": round(share, 3),
                "detail": f"gain change {100 * (coef[0] + coef[1] * scale**2):+.2f} % at the largest "
                          f"signal vs {100 * coef[0]:+.2f} % near zero"})
    X, R = [], []
    for tg, y, r in items:
        tt = tg.grid / tg.grid[-1]
        X.append(np.column_stack([tg.band.apply(y), tg.band.apply(tt * y)]))
        R.append(r)
    share, coef = _lstsq_share(R, X)
    out.append({"signature": "gain drifting during each record", "share": round(share, 3),
                "detail": f"gain {100 * coef[0]:+.2f} % at the start, {100 * (coef[0] + coef[1]):+.2f} % at the end"})
    if min_frequency:
        from scipy.signal import butter, sosfiltfilt

        lows, tot = 0.0, 0.0
        for tg, _y, r in items:
            fs = 1.0 / tg.sample_period
            sos = butter(2, 0.5 * min_frequency, fs=fs, output="sos")
            low = sosfiltfilt(sos, r) if len(r) > 30 else r
            lows += float(np.sum(low**2))
            tot += float(np.sum(r**2))
        out.append({"signature": f"slow drift (below {0.5 * min_frequency:g} Hz)",
                    "share": round(lows / tot if tot > 0 else 0.0, 3), "detail": ""})
    out.sort(key=lambda d: -d["share"])
    return out
