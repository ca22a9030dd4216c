"""Choosing the explanation: fit on one part of the set, choose on a second,
report on a third.

Split (three ways, `split`): the sine dwells lie on their amplitude x frequency
grid and are dealt like a Latin square, (amplitude index + frequency index)
mod 3, so that every amplitude and every frequency keeps recordings in each
part; the other recordings (any command shape) are dealt in turn, the most
affected first (the nominal model's cost on them: each part sees the mismatch,
whatever it is; no hypothesis is involved), then by kind, amplitude and a hash
of their input, never by name. `fit` recordings
fit the parameters (screening and least squares), `selection` recordings
judge and choose between hypotheses, `test` recordings take no part in any
choice: the improvement on them is the honest figure of docs/recordings.md
(`test_*`). A set too small for three parts says what it cannot do
(engine.py): with two recordings there is no test part, with one there is no
held-out recording at all and the judgement is in-sample.

Per stage (forward selection, at most MAX_EFFECTS hypotheses in the model):

1. screen every hypothesis on a coarse grid of its knob (one rollout batch per
   hypothesis at the 50 us screening step, fit split); the grid's farthest point
   goes first, and a hypothesis that even there changes the score by less than
   RELEVANCE (a tenth of the acceptance penalty) is not screened further;
2. refine the most promising (and every sensor hypothesis: they cost no
   rollout) by least squares at the certified 25 us step, with the further
   knobs of the same effect (`companions`) fitted jointly;
3. judge on the selection split. The score is the reduced chi-square of
   residuals.py (about 1 for a model that agrees within noise plus the 0.5 %
   model-form floor). A hypothesis is accepted when, on the selection split,
   it lowers the whitened residual's chi-square (counted down to the noise
   only: below it nothing is bought) by at least, per fitted parameter, the
   larger of CHI_SQUARE_PER_PARAMETER (a 5-sigma improvement) and
   MODEL_FORM_SHARE of the chi-square a misfit of the certified model-form
   size would add there (so that no parameter is bought for absorbing
   implementation differences, whether noise or the floor dominates); when it
   removes at least a share MIN_SHARE of the excess score (score - 1) still
   unexplained; and when it also improves the fit split. Accepted candidates
   are ranked by their selection score plus PENALTY_PER_PARAMETER per
   parameter (of two that explain alike, the simpler).

The stage loop (engine.py) stops when the model leaves no structure
(structure.py) or nothing passes the rule.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .fit import FitResult, build_spec, evaluate_values, fit
from .replay import SCREEN_TIMESTEP_S
from .residuals import chi_square, evaluate_many

__all__ = ["PENALTY_PER_PARAMETER", "ASSUMPTION_CHARGE", "assumptions", "CHI_SQUARE_PER_PARAMETER", "MODEL_FORM_SHARE", "MIN_SHARE", "MAX_EFFECTS",
           "FAMILIES", "EQUIVALENT_SHARE", "Splits",
           "Screened", "Candidate", "split", "screen", "run_stage", "acceptance"]

PENALTY_PER_PARAMETER = 0.5          # score units: ranks candidates (Occam)
ASSUMPTION_CHARGE = 0.05             # score units per assumed parameter: breaks ties (assumptions)
CHI_SQUARE_PER_PARAMETER = 25.0      # a 5-sigma improvement of the selection split's chi-square
MODEL_FORM_SHARE = 0.5               # ... and half of what a floor-sized model-form misfit adds there
MIN_SHARE = (0.2, 0.3)        # first stage, later stages
MAX_EFFECTS = 2
# Hypotheses the physics makes nearly interchangeable on a standard campaign: the null
# flow gain K_q = 2 C_d * 2 sqrt(2 r_d h0 - h0^2) * sqrt(p_s/rho) sets the bridge's time
# constant; w_m = sqrt(T_m Z / J_g), xi_m = B/(2 sqrt(J_g T_m Z)) scale alike with J_g
# and 1/T_m; a dead band in the coupling, breakaway and Coulomb friction all flatten
# small-stroke motion; a phase-current lag and the voltage drive lag alike; a clearance
# leak and the clearance geometry both leak; a sensor delay and a sensor low-pass both
# lag; laminar orifices near the null change the flow gain there (measured:
# benchmarks/results/identifiability.md, 15-21 % of its change left by h0, C_d or p_s).
# When one of a family leads the screen, all are refined and judged, so that equally good
# ones are named as such (engine.py) with the experiment that separates them
# (discriminate.py).
FAMILIES = (
    frozenset({"supply_pressure", "recalibration:h0", "recalibration:C_d", "laminar_transition"}),
    frozenset({"recalibration:J_g", "recalibration:T_m"}),
    frozenset({"coupling_backlash", "breakaway_friction", "rotary_friction"}),
    frozenset({"coil_lag", "voltage_drive"}),
    frozenset({"clearance_leakage", "clearance_geometry"}),
    frozenset({"sensor_delay[x]", "sensor_lowpass[x]"}),
    frozenset({"sensor_delay[theta]", "sensor_lowpass[theta]"}),
)
RELEVANCE = 0.05            # score change at the grid's farthest point below which a hypothesis is skipped
REFINE_SHARE = 0.3           # refine a simulated hypothesis whose screening gain is >= 30 % of the best's
EQUIVALENT_SHARE = 0.1        # two hypotheses within 10 % of the best one's gain are "equally good"


@dataclass(frozen=True)
class Splits:
    """Recording indices: fit the parameters, choose between hypotheses, only test."""

    fit: tuple
    selection: tuple
    test: tuple

    @property
    def heldout(self) -> tuple:
        """Every recording that took no part in fitting."""
        return tuple(sorted(self.selection + self.test))

    @property
    def judge(self) -> tuple:
        """The recordings hypotheses are judged on: the selection split, or the fit split
        itself when there is none (one recording: an in-sample judgement)."""
        return self.selection if self.selection else self.fit


def split(infos, severity=None) -> Splits:
    """(fit, selection, test) recording indices (module docstring); `severity` (one
    number per recording: how far the nominal model is off on it) orders the
    non-dwell recordings before they are dealt, so that every part sees the mismatch."""
    n = len(infos)
    parts = ([], [], [])
    sines = [i for i, inf in enumerate(infos) if inf.kind == "sine"]
    amps = sorted({round(infos[i].amplitude_frac, 3) for i in sines})
    freqs = sorted({round(infos[i].frequency_hz, 1) for i in sines})
    for i in sines:
        a = amps.index(round(infos[i].amplitude_frac, 3))
        f = freqs.index(round(infos[i].frequency_hz, 1))
        parts[(a + f) % 3].append(i)
    sev = severity if severity is not None else [0.0] * n
    others = sorted((i for i, inf in enumerate(infos) if inf.kind != "sine"),
                    key=lambda i: (-round(sev[i], 6), infos[i].kind, round(infos[i].amplitude_frac, 3),
                                   infos[i].content_key))
    start = min(range(3), key=lambda k: len(parts[k]))
    for k, i in enumerate(others):
        parts[(start + k) % 3].append(i)
    fit_idx, sel, test = (sorted(p) for p in parts)
    # every part that the set's size allows: fit first, then selection, then test
    pool = sorted(fit_idx + sel + test)
    if n >= 1 and not fit_idx:
        donor = max((sel, test), key=len)
        fit_idx.append(donor.pop())
    if n >= 2 and not sel:
        donor = max((fit_idx, test), key=len)
        if len(donor) > (1 if donor is fit_idx else 0):
            sel.append(donor.pop())
    if n >= 3 and not test:
        donor = max((fit_idx, sel), key=len)
        if len(donor) > 1:
            test.append(donor.pop())
    assert sorted(fit_idx + sel + test) == pool
    return Splits(tuple(sorted(fit_idx)), tuple(sorted(sel)), tuple(sorted(test)))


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
        return " + ".join(h.key for h in self.fit.hypotheses if ":" not in h.key or h.kind == "recalibration")

    @property
    def new(self):
        """The hypothesis this candidate adds (its companions ride along)."""
        return self.screened.hypothesis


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


def screen(ctx, base, prior, hyps, fit_idx) -> tuple[list[Screened], float]:
    """Every hypothesis on top of `prior` (already fitted ones), at the screening step:
    its coarse grid, plus the Gauss-Newton estimate from a finite-difference probe
    (which catches a small recalibration that falls between grid points)."""
    prior_h = [c for c, _ in prior]
    prior_v = [v for _, v in prior]
    base_ev = evaluate_values(ctx, base, prior_h, [prior_v], indices=fit_idx, dt=SCREEN_TIMESTEP_S)[0]
    baseline = base_ev.score
    r0 = base_ev.vector(ctx.targets)
    pts_of, gn = {}, {}
    for h in hyps:
        grid = list(h.knob.grid)
        if h.needs_simulation and not h.rugged:
            # relevance: the grid's farthest point first; an effect that changes the fit split's
            # score by less than RELEVANCE even there cannot be worth its parameter
            far = _farthest(h)
            ev_far = evaluate_values(ctx, base, prior_h + [h], [prior_v + [far]], indices=fit_idx,
                                     dt=SCREEN_TIMESTEP_S)[0]
            if not ev_far.failed and abs(ev_far.score - baseline) < RELEVANCE:
                pts_of[h.key] = [(far, ev_far.score)]
                if ctx.progress is not None:
                    ctx.progress.update(1)
                continue
            grid = [g for g in grid if g != far]
            pts_of[h.key] = [(far, ev_far.score)]
        else:
            pts_of[h.key] = []
        probe = _probe(h)
        vals = grid + ([probe] if probe is not None and probe not in grid else [])
        evs = evaluate_values(ctx, base, prior_h + [h], [prior_v + [g] for g in vals], indices=fit_idx,
                              dt=SCREEN_TIMESTEP_S)
        pts_of[h.key] += [(g, ev.score) for g, ev in zip(vals, evs)]
        if ctx.progress is not None:
            ctx.progress.update(1)
        if probe is not None and not evs[vals.index(probe)].failed and not base_ev.failed:
            v = _gauss_newton(h, probe, r0, evs[vals.index(probe)].vector(ctx.targets))
            if v is not None and v not in vals:
                gn[h.key] = v
    if gn:
        todo = [h for h in hyps if h.key in gn]
        specs = [build_spec(base, prior_h + [h], prior_v + [gn[h.key]]) for h in todo]
        evs = evaluate_many(ctx.targets, ctx.replayer.predict(specs, fit_idx, SCREEN_TIMESTEP_S), fit_idx, full=False)
        for h, ev in zip(todo, evs):
            pts_of[h.key].append((gn[h.key], ev.score))
    out = []
    for h in hyps:
        pts = pts_of[h.key]
        g_best, s_best = min(pts, key=lambda p: p[1])
        out.append(Screened(h, pts, g_best, s_best, baseline))
    out.sort(key=lambda s: s.best_score)
    return out, baseline


def _farthest(h) -> float:
    """The screening grid's value farthest from no effect (in the knob's own scale)."""
    k = h.knob
    if k.nominal is not None:
        return max(k.grid, key=lambda g: abs(k.to_z(g) - k.to_z(k.nominal)))
    if k.log:
        return max(k.grid)
    return max(k.grid, key=abs)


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


def run_stage(ctx, base, *, prior, hyps, fit_idx, judge_idx, quick, stage, base_fit_score, base_judge,
              dt, rng, earlier=None, on_refine=None):
    """Screen, refine and judge the hypotheses on top of `prior` [(Hypothesis, value)].

    `on_refine(n)` is told how many hypotheses will be refined (for the progress bar)."""
    screened, _ = screen(ctx, base, prior, hyps, fit_idx)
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
    to_refine = [s for s in sorted(sim_first + cheap, key=lambda s: s.best_score) if s.best_score < s.baseline]
    if on_refine is not None:
        on_refine(len(to_refine))
    prior_h = [h for h, _ in prior]
    prior_v = [v for _, v in prior]
    nfev = 10 if quick else 15
    judged = []
    for s in to_refine:
        comps = list(s.hypothesis.companions)
        hyps_joint = prior_h + [s.hypothesis] + comps
        extra = [_start_of(c) for c in comps]
        starts = [v + extra for v in _starts(s, prior_v, rng)]
        if earlier and s.hypothesis.key in earlier:      # its own fit of an earlier stage
            starts.append(prior_v + [earlier[s.hypothesis.key]] + extra)
        res = fit(ctx, base, hyps_joint, starts, indices=fit_idx, dt=dt, max_nfev=nfev, intervals=False)
        judge_ev = evaluate_values(ctx, base, hyps_joint, [list(res.values)], indices=judge_idx, dt=dt)[0]
        judged.append(Candidate(res, judge_ev.score, base_judge.score, base_fit_score, screened=s,
                                heldout_eval=judge_ev))
        if ctx.progress is not None:
            ctx.progress.update(1)
    share = MIN_SHARE[min(stage, len(MIN_SHARE) - 1)]
    for c in judged:
        c.accepted, c.why = acceptance(ctx.targets, base_judge, c.heldout_eval, fit_gain=c.fit_base - c.fit.score,
                                       n_params=1 + len(c.screened.hypothesis.companions), share=share)
    # best first, each parameter charged what it must buy (Occam: of two that explain alike,
    # the one with fewer parameters, e.g. coil_lag before the voltage drive it is a limit of)
    # and, of two that explain alike, the one that assumes less: each parameter an effect holds at
    # an assumed value or ties to its knob (breakaway_friction's T_f = T_s/2) is charged
    # ASSUMPTION_CHARGE, about one standard deviation of a selection score
    judged.sort(key=lambda c: c.heldout_score + PENALTY_PER_PARAMETER * (1 + len(c.screened.hypothesis.companions))
                + ASSUMPTION_CHARGE * assumptions(c.screened.hypothesis))
    return screened, judged


def assumptions(hypothesis) -> int:
    """How many parameters of its effect a hypothesis holds at an assumed value or ties to its
    knob (and its companions'): breakaway_friction (T_f = T_s/2) assumes one where
    rotary_friction, the Coulomb law it generalises, assumes none."""
    own = len(hypothesis.fixed)
    if hypothesis.derived is not None:
        own += len(hypothesis.derived(1.0))
    return own + sum(assumptions(c) for c in hypothesis.companions)


def acceptance(targets, base_judge, judge_eval, *, fit_gain: float, n_params: int, share: float) -> tuple[bool, str]:
    """The selection rule (module docstring, step 3) for a model with `n_params` more fitted
    parameters than the base: (accepted, why). `base_judge`, `judge_eval`: the base and the
    candidate on the selection split (residuals.Evaluation); `fit_gain`: how much the
    candidate lowers the fit split's score; `share`: of the excess score it must remove.
    The same rule judges a vocabulary hypothesis and a discovered term (sim/discovery)."""
    before = base_judge.score
    after = judge_eval.score if judge_eval is not None else math.inf
    excess = max(before - 1.0, 0.0)
    # what a score below 1 buys is noise and the model-form floor: no parameter is bought there
    gain = before - max(after, 1.0)
    x_before, x_floor = chi_square(targets, base_judge)
    x_gain = x_before - chi_square(targets, judge_eval)[0] if judge_eval is not None and judge_eval.blocks \
        else -math.inf
    x_need = n_params * max(CHI_SQUARE_PER_PARAMETER, MODEL_FORM_SHARE * x_floor)
    if not math.isfinite(after):
        return False, "the fitted model could not be simulated on the selection recordings"
    if fit_gain <= 0:
        return False, "does not improve the fit split"
    if excess <= 0:
        return False, (f"the model already agrees with the selection recordings within noise and the model-form "
                       f"floor (score {before:.3g} <= 1); {after:.3g} would absorb model-form error")
    if gain < share * excess:
        return False, (f"selection score {before:.3g} -> {after:.3g}: removes {100 * max(gain / excess, 0):.0f} % "
                       f"of the excess (needs {100 * share:.0f} %)")
    if x_gain < x_need:
        return False, (f"selection score {before:.3g} -> {after:.3g}: chi-square {x_gain:.3g} lower, not enough "
                       f"for {n_params} parameter(s) (needs {x_need:.3g}: significance, and half of what a "
                       f"model-form error of the certified size could give)")
    return True, f"selection score {before:.3g} -> {after:.3g} ({_share_words(before - after, excess)} of the excess removed)"


def _start_of(h) -> float:
    """Start value of a companion knob: its nominal value, else its grid's geometric middle."""
    k = h.knob
    if k.nominal is not None:
        return k.nominal
    grid = sorted(g for g in k.grid if g > 0) if k.log else sorted(k.grid)
    return grid[len(grid) // 2]


def _share_words(gain: float, excess: float) -> str:
    if excess <= 0:
        return "none"
    share = gain / excess
    return "all" if share >= 1.0 else f"{100 * share:.0f} %"
