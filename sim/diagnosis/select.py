"""Choosing the explanation: fit on part of the set, judge on the rest.

Split: sine dwells are laid on their amplitude x frequency grid and split like
a chessboard (each amplitude and each frequency keeps recordings on both
sides); the other recordings alternate. Screening and fitting see only the fit
split; every judgement is on the held-out split.

Per stage (forward selection, at most MAX_EFFECTS hypotheses in the model):

1. screen every hypothesis on a coarse grid of its knob (one rollout batch per
   hypothesis at the 50 us screening step, fit split);
2. refine the most promising (and every sensor hypothesis: they cost no
   rollout) by least squares at the certified 25 us step;
3. judge on the held-out split. The score is the reduced chi-square of
   residuals.py (about 1 for a model that agrees within noise plus the 0.5 %
   model-form floor). A hypothesis is accepted when it lowers the held-out
   score by at least PENALTY_PER_PARAMETER per fitted parameter (the
   complexity penalty: half of what the model-form floor alone contributes,
   so that no parameter is bought for absorbing implementation differences)
   and by at least a share MIN_SHARE of the excess score (score - 1) still
   unexplained, and when it also improves the fit split.

The stage stops when the model passes the mismatch test on all recordings
(`explained`) or nothing passes the rule (`unexplained` if the residual is
still real).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .fit import FitResult, evaluate_values, fit
from .replay import SCREEN_TIMESTEP_S

PENALTY_PER_PARAMETER = 0.5
MIN_SHARE = (0.2, 0.3)        # first stage, later stages
MAX_EFFECTS = 2
REFINE_SHARE = 0.3           # refine a simulated hypothesis whose screening gain is >= 30 % of the best's
EQUIVALENT_SHARE = 0.1        # two hypotheses within 10 % of the best one's gain are "equally good"


def split(infos) -> tuple[list[int], list[int]]:
    """(fit, held-out) recording indices."""
    sines = [i for i, inf in enumerate(infos) if inf.kind == "sine"]
    amps = sorted({round(infos[i].amplitude_frac, 3) for i in sines})
    freqs = sorted({round(infos[i].frequency_hz, 1) for i in sines})
    fit_idx, held = [], []
    for i in sines:
        a = amps.index(round(infos[i].amplitude_frac, 3))
        f = freqs.index(round(infos[i].frequency_hz, 1))
        (fit_idx if (a + f) % 2 == 0 else held).append(i)
    others = sorted((i for i, inf in enumerate(infos) if inf.kind != "sine"),
                    key=lambda i: (infos[i].kind, infos[i].amplitude_frac, infos[i].name))
    for n, i in enumerate(others):
        (fit_idx if n % 2 == 0 else held).append(i)
    if not held and len(fit_idx) > 1:
        held.append(fit_idx.pop())
    if not fit_idx and held:
        fit_idx.append(held.pop())
    return sorted(fit_idx), sorted(held)


@dataclass
class Screened:
    hypothesis: object
    grid: list               # [(value, score)]
    best_value: float
    best_score: float
    baseline: float

    @property
    def gain(self) -> float:
        return self.baseline - self.best_score


@dataclass
class Candidate:
    """A hypothesis (or a combination) fitted and judged."""

    fit: FitResult
    heldout_score: float
    heldout_base: float
    fit_base: float
    accepted: bool = False
    why: str = ""
    screened: Screened | None = None
    heldout_eval: object = None

    @property
    def gain(self) -> float:
        return self.heldout_base - self.heldout_score

    @property
    def key(self) -> str:
        return " + ".join(h.key for h in self.fit.hypotheses)


def screen(ctx, base, prior, hyps, fit_idx, quick) -> tuple[list[Screened], float]:
    """Coarse grid of every hypothesis on top of `prior` (already fitted ones)."""
    prior_h = [c for c, _ in prior]
    prior_v = [v for _, v in prior]
    baseline = evaluate_values(ctx, base, prior_h, [prior_v], fit_idx, SCREEN_TIMESTEP_S)[0].score
    out = []
    for h in hyps:
        grid = list(h.knob.grid)
        evs = evaluate_values(ctx, base, prior_h + [h], [prior_v + [g] for g in grid], fit_idx, SCREEN_TIMESTEP_S)
        pts = [(g, ev.score) for g, ev in zip(grid, evs)]
        g_best, s_best = min(pts, key=lambda p: p[1])
        out.append(Screened(h, pts, g_best, s_best, baseline))
    out.sort(key=lambda s: s.best_score)
    return out, baseline


def _starts(s: Screened, prior_v: list, rng) -> list[list[float]]:
    pts = sorted(s.grid, key=lambda p: p[1])
    starts = [prior_v + [pts[0][0]]]
    if s.hypothesis.rugged and len(pts) > 1:
        starts.append(prior_v + [pts[1][0]])
    return starts


@dataclass
class Selection:
    stages: list = field(default_factory=list)     # per stage: list of Candidates (judged)
    screens: list = field(default_factory=list)    # per stage: list of Screened
    chosen: list = field(default_factory=list)     # accepted Candidates, in order
    final: Candidate | None = None
    alternatives: list = field(default_factory=list)


def run_stage(ctx, base, prior, hyps, fit_idx, held_idx, quick, stage, base_fit_score, base_held_score,
              dt, rng, fit_shift=None):
    """Screen, refine and judge the hypotheses on top of `prior` [(Hypothesis, value)]."""
    screened, _ = screen(ctx, base, prior, hyps, fit_idx, quick)
    n_refine = 2 if quick else 3
    sims = [s for s in screened if s.hypothesis.needs_simulation and s.gain > 0]
    top_gain = sims[0].gain if sims else 0.0
    sim_first = [s for s in sims if s.gain >= REFINE_SHARE * top_gain][:n_refine]
    cheap = [s for s in screened if not s.hypothesis.needs_simulation]
    to_refine = sorted(sim_first + cheap, key=lambda s: s.best_score)
    prior_h = [h for h, _ in prior]
    prior_v = [v for _, v in prior]
    nfev = 6 if quick else 12
    judged = []
    for s in to_refine:
        if s.best_score >= s.baseline:       # nothing on the grid improved the fit split
            continue
        hyps_joint = prior_h + [s.hypothesis]
        res = fit(ctx, base, hyps_joint, _starts(s, prior_v, rng), fit_idx, dt, max_nfev=nfev)
        held_ev = evaluate_values(ctx, base, hyps_joint, [list(res.values)], held_idx, dt,
                                  shift=res.evaluation.shift)[0]
        judged.append(Candidate(res, held_ev.score, base_held_score, base_fit_score, screened=s,
                                heldout_eval=held_ev))
    share = MIN_SHARE[min(stage, len(MIN_SHARE) - 1)]
    for c in judged:
        excess = max(c.heldout_base - 1.0, 0.0)
        need = max(PENALTY_PER_PARAMETER * 1, share * excess)
        fit_gain = c.fit_base - c.fit.score
        if not math.isfinite(c.heldout_score):
            c.why = "the fitted model could not be simulated on the held-out recordings"
        elif fit_gain <= 0:
            c.why = "does not improve the fit split"
        elif c.gain < need:
            rel = c.gain / excess if excess > 0 else 0.0
            c.why = (f"held-out score {c.heldout_base:.3g} -> {c.heldout_score:.3g}: removes "
                     f"{100 * max(rel, 0):.0f} % of the excess (needs {100 * share:.0f} % and "
                     f">= {PENALTY_PER_PARAMETER} per parameter)")
        else:
            c.accepted = True
            c.why = (f"held-out score {c.heldout_base:.3g} -> {c.heldout_score:.3g} "
                     f"({_share_words(c.gain, excess)} of the excess removed)")
    judged.sort(key=lambda c: c.heldout_score)
    return screened, judged


def _share_words(gain: float, excess: float) -> str:
    if excess <= 0:
        return "none"
    share = gain / excess
    return "all" if share >= 1.0 else f"{100 * share:.0f} %"
