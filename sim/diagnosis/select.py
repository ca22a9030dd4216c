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
from dataclasses import dataclass


from .fit import FitResult, build_spec, evaluate_values, fit
from .replay import SCREEN_TIMESTEP_S
from .residuals import evaluate

PENALTY_PER_PARAMETER = 0.5
MIN_SHARE = (0.2, 0.3)        # first stage, later stages
MAX_EFFECTS = 2
# Hypotheses the physics makes nearly interchangeable: the null flow gain
# K_q = 2 C_d * 2 sqrt(2 r_d h0 - h0^2) * sqrt(p_s/rho) sets the bridge's time
# constant, and w_m = sqrt(T_m Z / J_g), xi_m = B/(2 sqrt(J_g T_m Z)) scale alike
# with J_g and 1/T_m. When one of a family leads the screen, all are refined.
FAMILIES = (
    frozenset({"supply_pressure", "recalibration:h0", "recalibration:C_d"}),
    frozenset({"recalibration:J_g", "recalibration:T_m"}),
)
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


def _probe(h) -> float | None:
    """The finite-difference probe of the Gauss-Newton screen: 3 % off the nominal
    value for a knob that has one, else the smallest magnitude on the grid."""
    if h.rugged:
        return None
    k = h.knob
    if k.nominal is not None:
        return k.from_z(k.to_z(k.nominal) + 0.03)
    positive = [g for g in k.grid if g > 0]
    return min(positive) if positive else None


def _gauss_newton(h, probe, r0, rp) -> float | None:
    """Linearised optimum of one knob from the baseline residual r0 and the probe's rp."""
    k = h.knob
    if k.nominal is not None:
        z0 = k.to_z(k.nominal)
        J = (rp - r0) / 0.03
        jj = float(J @ J)
        if jj <= 0:
            return None
        z = z0 - float(J @ r0) / jj
        lo, hi = k.z_bounds
        z = min(max(z, z0 - math.log(3.0), lo), z0 + math.log(3.0), hi)
        return k.from_z(z)
    g = (rp - r0) / probe
    gg = float(g @ g)
    if gg <= 0:
        return None
    m = -float(g @ r0) / gg
    if k.log and m <= 0:
        return None
    top = 3.0 * max(abs(v) for v in k.grid)
    return float(min(max(m, k.lo, -top), k.hi, top))


def screen(ctx, base, prior, hyps, fit_idx, quick) -> tuple[list[Screened], float]:
    """Every hypothesis on top of `prior` (already fitted ones), at the screening step:
    its coarse grid, plus the Gauss-Newton estimate from a finite-difference probe
    (which catches a small recalibration that falls between grid points)."""
    prior_h = [c for c, _ in prior]
    prior_v = [v for _, v in prior]
    base_ev = evaluate_values(ctx, base, prior_h, [prior_v], fit_idx, SCREEN_TIMESTEP_S)[0]
    baseline = base_ev.score
    r0 = base_ev.vector(ctx.targets)
    pts_of, gn = {}, {}
    for h in hyps:
        grid = list(h.knob.grid)
        probe = _probe(h)
        vals = grid + ([probe] if probe is not None and probe not in grid else [])
        evs = evaluate_values(ctx, base, prior_h + [h], [prior_v + [g] for g in vals], fit_idx, SCREEN_TIMESTEP_S)
        pts_of[h.key] = [(g, ev.score) for g, ev in zip(vals, evs)]
        if probe is not None and not evs[vals.index(probe)].failed and not base_ev.failed:
            v = _gauss_newton(h, probe, r0, evs[vals.index(probe)].vector(ctx.targets))
            if v is not None and v not in vals:
                gn[h.key] = v
    if gn:
        todo = [h for h in hyps if h.key in gn]
        specs = [build_spec(base, prior_h + [h], prior_v + [gn[h.key]]) for h in todo]
        preds = ctx.replayer.predict(specs, fit_idx, SCREEN_TIMESTEP_S)
        for h, p in zip(todo, preds):
            pts_of[h.key].append((gn[h.key], evaluate(ctx.targets, p, fit_idx).score))
    out = []
    for h in hyps:
        pts = pts_of[h.key]
        g_best, s_best = min(pts, key=lambda p: p[1])
        out.append(Screened(h, pts, g_best, s_best, baseline))
    out.sort(key=lambda s: s.best_score)
    return out, baseline


def _vertex(s: Screened) -> float:
    """Minimum of the parabola through the best grid point and its neighbours (in the
    knob's own z = log or linear scale), kept between the neighbours."""
    knob = s.hypothesis.knob
    pts = sorted(((knob.to_z(v), c) for v, c in s.grid if math.isfinite(c)))
    zs = [p[0] for p in pts]
    k = min(range(len(pts)), key=lambda j: pts[j][1])
    if k == 0 or k == len(pts) - 1:
        return s.best_value
    (z0, c0), (z1, c1), (z2, c2) = pts[k - 1], pts[k], pts[k + 1]
    den = (z0 - z1) * (z0 - z2) * (z1 - z2)
    a = (z2 * (c1 - c0) + z1 * (c0 - c2) + z0 * (c2 - c1)) / den
    b = (z2**2 * (c0 - c1) + z1**2 * (c2 - c0) + z0**2 * (c1 - c2)) / den
    if a <= 0:
        return s.best_value
    zv = min(max(-b / (2 * a), zs[k - 1]), zs[k + 1])
    return knob.from_z(zv)


def _starts(s: Screened, prior_v: list, rng) -> list[list[float]]:
    """The parabolic vertex of the screening grid; rugged hypotheses also start from
    the second-best grid point and, with the seed, from a random point of the grid span."""
    pts = sorted(s.grid, key=lambda p: p[1])
    starts = [prior_v + [_vertex(s)]]
    if s.hypothesis.rugged and len(pts) > 1:
        starts.append(prior_v + [pts[1][0]])
        knob = s.hypothesis.knob
        zs = [knob.to_z(v) for v, _ in s.grid]
        starts.append(prior_v + [knob.from_z(float(rng.uniform(min(zs), max(zs))))])
    return starts


def run_stage(ctx, base, prior, hyps, fit_idx, held_idx, quick, stage, base_fit_score, base_held_score,
              dt, rng, earlier=None):
    """Screen, refine and judge the hypotheses on top of `prior` [(Hypothesis, value)]."""
    screened, _ = screen(ctx, base, prior, hyps, fit_idx, quick)
    n_refine = 2 if quick else 3
    # a screening gain below half the acceptance penalty cannot become an accepted
    # explanation: not worth a least-squares fit
    sims = [s for s in screened if s.hypothesis.needs_simulation and s.gain > 0.5 * PENALTY_PER_PARAMETER]
    top_gain = sims[0].gain if sims else 0.0
    sim_first = [s for s in sims if s.gain >= REFINE_SHARE * top_gain][:n_refine]
    cheap = [s for s in screened if not s.hypothesis.needs_simulation]
    if sim_first:     # physics says these are near-equivalent on a valve: refine the whole family
        family = next((f for f in FAMILIES if sim_first[0].hypothesis.key in f), ())
        sim_first += [s for s in sims if s.hypothesis.key in family and s not in sim_first]
    to_refine = sorted(sim_first + cheap, key=lambda s: s.best_score)
    prior_h = [h for h, _ in prior]
    prior_v = [v for _, v in prior]
    nfev = 10 if quick else 15
    judged = []
    for s in to_refine:
        if s.best_score >= s.baseline:       # nothing on the grid improved the fit split
            continue
        hyps_joint = prior_h + [s.hypothesis]
        starts = _starts(s, prior_v, rng)
        if earlier and s.hypothesis.key in earlier:      # its own fit of an earlier stage
            starts.append(prior_v + [earlier[s.hypothesis.key]])
        res = fit(ctx, base, hyps_joint, starts, fit_idx, dt, max_nfev=nfev)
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
