"""The discovery stage: from a structured residual to a discovered term, judged like
the vocabulary (docs/physics.md 12.5-12.6).

    result = discover(replayer, targets, base_spec, Splits(fit, selection, test))

1. Replay the base model (the vocabulary stage's final model) on every split;
   the residual's excess energy per (signal, experiment) ranks the ports
   (ports.py).
2. Build the candidate library of the ports that reach the residual
   (library.py) and its sensitivity columns on the fit split, one rollout each
   (regression.py).
3. Sparse regression (STLSQ per port and over the leading ports, plus the best
   single terms of each port) gives candidate models of at most MAX_TERMS
   terms. Their linearised improvement on the selection split (columns there
   too) orders them; the best few are refitted by nonlinear least squares in
   MuJoCo rollouts at the certified step, coefficients and inner parameters
   together, with intervals (diagnosis/fit.py). Lines of the residual give
   periodic candidates (periodic.py), handled alike.
4. Judged on the selection split by the vocabulary's own rule
   (diagnosis/select.py): the fit split improves, the held-out score drops by
   at least PENALTY_PER_PARAMETER per fitted parameter and by MIN_SHARE of the
   excess; and, so that no term absorbs what two honest implementations of
   the same physics may differ by, the held-out excess it removes exceeds the
   set tolerance (0.75 %) on a signal or the recording tolerance (2 %) on one
   recording, or it resolves a mismatch finding of the selection recordings
   (the diagnosis's own test) without raising a new one. The chosen model is then reported on the test split, which took
   no part in choosing it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..diagnosis.fit import Context, FitResult, evaluate_values, fit
from ..diagnosis.hypotheses import Knob
from ..diagnosis.noise import RECORDING_TOLERANCE, SET_TOLERANCE
from ..diagnosis.replay import SCREEN_TIMESTEP_S
from ..diagnosis.residuals import evaluate
from ..diagnosis.select import EQUIVALENT_SHARE, MIN_SHARE, PENALTY_PER_PARAMETER
from ..model import DEFAULT_TIMESTEP_S
from ..simulate import simulate_batch
from . import periodic
from .library import build_library, p90, trajectory_variables
from .ports import MIN_REACH, rank_ports, residual_energy
from .regression import MAX_TERMS, correlation, least_squares, sensitivity_columns, stlsq, td_vector
from .replay import DiscoveryReplayer, DiscoverySpec
from .terms import KINDS, PORTS

MIN_LINEAR_SHARE = 0.1     # a candidate model must remove 10 % of the fit split's ||r||^2 (linearised)
_VALVE_BLIND = ("theta_dot", "rotor", "rotor_dot", "twist", "twist_dot", "field_angle", "electrical_angle",
                "load_angle", "measured_theta")   # meaningless on a `valve` recording (theta imposed)


@dataclass(frozen=True)
class Splits:
    """Recording indices: fit (coefficients), selection (choosing), test (reporting only)."""

    fit: list
    selection: list
    test: list = field(default_factory=list)


@dataclass(frozen=True)
class Budget:
    refits: int = 4              # candidate models refitted in rollouts
    nfev: int = 12               # least-squares evaluations per refit
    max_terms: int = MAX_TERMS
    ports: int = 5               # at most this many leading ports searched


@dataclass
class TermKnob:
    """One fitted parameter of a discovered term, in the interface of
    diagnosis.hypotheses.Hypothesis that diagnosis.fit uses (knob, key, apply)."""

    index: int           # in DiscoverySpec.all_terms()
    field_name: str      # "coefficient" or "p1"
    knob: Knob
    key: str

    def apply(self, spec: DiscoverySpec, value: float) -> DiscoverySpec:
        return spec.with_term_value(self.index, self.field_name, value)


def coefficient_knob(index: int, term, start: float | None = None) -> Knob:
    """A signed coefficient, z = c / |start|, within +-50 |start|."""
    c0 = abs(start if start else term.coefficient) or 1.0
    return Knob(f"c{index}", -50 * c0, 50 * c0, False, PORTS[term.port].unit, (c0,), scale=c0)


@dataclass
class Judged:
    """A candidate model refitted in rollouts and judged on the selection split."""

    groups: tuple
    port: str
    linear_share: float
    n_params: int
    selection_base: float
    fit: FitResult | None = None
    fit_score: float = math.inf
    selection_score: float = math.inf
    selection_eval: object = None
    accepted: bool = False
    why: str = ""
    removed: dict = field(default_factory=dict)      # excess NRMSE removed on the selection split
    spec: DiscoverySpec | None = None
    direction: np.ndarray | None = None              # the model's linear response (fit-split rows)
    origin: str = ""
    periodic: dict | None = None
    cols: list = field(default_factory=list)         # library indices of its terms
    first: int = 0                                   # index of its first term in spec.all_terms()

    @property
    def penalised(self) -> float:
        return self.selection_score + PENALTY_PER_PARAMETER * self.n_params

    @property
    def selection_gain(self) -> float:
        return self.selection_base - self.selection_score


@dataclass
class DiscoveryResult:
    """What the stage found; `chosen` is None when nothing passed the rule."""

    chosen: Judged | None
    judged: list
    ports: list
    energy: dict
    base: DiscoverySpec
    splits: Splits
    evaluations: dict              # "base"/"final" -> {"fit", "selection", "test"} Evaluations
    library_size: int
    rollouts: int = 0
    steps: int = 0
    wall_s: float = 0.0
    equally_good: list = field(default_factory=list)
    resembles: list = field(default_factory=list)
    remaining: list = field(default_factory=list)
    note: str = ""
    lines: list = field(default_factory=list)
    models: list = field(default_factory=list)     # candidate models of the regression, in refit order
    sizes: dict = field(default_factory=dict)      # 90th percentile |u| of each variable (fit split)
    targets_labels: dict = field(default_factory=dict)
    split_names: dict = field(default_factory=dict)

    def entries(self) -> list:
        """docs/recordings.md `explanation[]` entries of the discovered terms."""
        from .words import entries

        return entries(self)

    def summary(self) -> dict:
        from .words import summary

        return summary(self)

    def model_file(self) -> dict:
        from .words import model_file

        return model_file(self)

    @property
    def found(self) -> bool:
        return self.chosen is not None

    @property
    def spec(self) -> DiscoverySpec:
        return self.chosen.spec if self.chosen else self.base

    @property
    def terms(self) -> tuple:
        """The discovered terms (without the base model's own)."""
        if not self.chosen:
            return ()
        return self.chosen.spec.all_terms()[len(self.base.all_terms()):]


# ------------------------------------------------------------------ the stage
def discover(replayer, targets, base_spec, splits: Splits, *, vocabulary=(), rejected=None,
             budget: Budget = Budget(), progress=None) -> DiscoveryResult:
    """Discover terms outside the vocabulary on top of `base_spec` (see the module docstring).

    replayer: a diagnosis Replayer of the recording set (its trace cache is shared);
    targets: residuals.Target per recording, noise estimated (residuals.estimate_noise);
    vocabulary: diagnosis Hypotheses a discovered term is compared with;
    rejected: {hypothesis key: why the vocabulary stage rejected it}."""
    clock = time.perf_counter()
    rep = DiscoveryReplayer.wrap(replayer)
    rollouts0, steps0 = rep.rollouts, rep.steps
    ctx = Context(rep, targets, progress)
    base = DiscoverySpec.of(base_spec)
    p = base.params
    dt = DEFAULT_TIMESTEP_S
    fit_idx = list(splits.fit)

    ev_base = _evaluations(ctx, base, splits, dt)
    energy = residual_energy(ev_base["fit"], targets)
    ports = rank_ports(energy)
    searched = [d["port"] for d in ports if d["score"] >= MIN_REACH][:budget.ports]

    variables = _variables(rep, targets, base, fit_idx, dt, p)
    library = build_library(p, variables, targets[fit_idx[0]].band.cutoff_hz, searched)
    judged: list[Judged] = []
    considered = []
    if library:
        cols = sensitivity_columns(rep, targets, base, library, fit_idx, ev_base["fit"], SCREEN_TIMESTEP_S)
        models = _candidate_models(cols, library, searched, budget)
        models = _rank_on_selection(ctx, base, library, models, ev_base, splits)
        considered = models
        for model in _refit_order(models, budget.refits):
            judged.append(_refit_and_judge(ctx, base, library, model, cols, ev_base, splits, dt, budget))
        judged += _pruned(ctx, base, library, judged, cols, ev_base, splits, dt, budget)
    lines = periodic.find_lines(targets, ev_base["fit"], fit_idx)
    judged += periodic.judge_lines(ctx, base, p, lines, searched, ev_base, splits, dt, budget,
                                   lambda groups, port, share, n: Judged(groups, port, share, n, _score(ev_base)))
    judged.sort(key=lambda j: j.penalised)
    accepted = [j for j in judged if j.accepted]
    chosen = accepted[0] if accepted else None

    result = DiscoveryResult(chosen, judged, ports, energy, base, splits, {"base": ev_base}, len(library),
                             lines=lines, models=[{"terms": list(m.groups), "origin": m.origin,
                                                   "linear_share": round(m.share, 3),
                                                   "predicted_selection_gain": round(m.predicted_gain, 3)}
                                                  for m in considered])
    result.sizes = {name: p90(v) for name, v in variables.items()}
    result.targets_labels = {i: tg.info.label for i, tg in enumerate(targets)}
    result.split_names = {name: [targets[i].info.name for i in getattr(splits, name)]
                          for name in ("fit", "selection", "test")}
    every = sorted(set(splits.fit) | set(splits.selection) | set(splits.test))
    ev_base["all"] = evaluate_values(ctx, base, [], [[]], every, dt, shift=ev_base["fit"].shift)[0]
    if chosen is not None:
        spec = chosen.spec
        if chosen.periodic is not None:
            spec = chosen.spec = periodic.with_test_phases(ctx, chosen, base, splits.test, ev_base["test"])
        shift = chosen.fit.evaluation.shift
        final = result.evaluations["final"] = _evaluations(ctx, spec, splits, dt, shift=shift)
        final["all"] = evaluate_values(ctx, spec, [], [[]], every, dt, shift=shift)[0]
        result.equally_good = _equally_good(chosen, accepted[1:])
        from ..diagnosis.engine import mismatch_findings

        result.remaining = mismatch_findings(final["all"], targets)
        if vocabulary and chosen.direction is not None:
            result.resembles = _resembles(ctx, base, chosen, ev_base["fit"], vocabulary, rejected or {}, fit_idx)
    else:
        result.note = _nothing_note(judged, library, lines)
    result.rollouts = rep.rollouts - rollouts0
    result.steps = rep.steps - steps0
    result.wall_s = time.perf_counter() - clock
    return result


def _shapes(j) -> frozenset:
    n = len(j.spec.all_terms()) if j.spec is not None else 0
    return frozenset((t.port, t.kind, t.variable) for t in (j.spec.all_terms() if n else ()))


def _equally_good(chosen, others) -> list:
    """Accepted models within EQUIVALENT_SHARE of the chosen one's held-out gain that are
    not the chosen one again: neither the same shapes (another start of the same fit) nor
    the chosen shapes plus more."""
    mine = _shapes(chosen)
    out = []
    for j in others:
        s = _shapes(j)
        if s >= mine or any(_shapes(o) == s for o in out):
            continue
        if j.selection_gain >= (1.0 - EQUIVALENT_SHARE) * chosen.selection_gain:
            out.append(j)
    return out


def _score(ev_base) -> float:
    return ev_base["selection"].score if ev_base["selection"] is not None else math.nan


def _variables(rep, targets, base, fit_idx, dt, p) -> dict:
    """The valve variables along the base model's runs of the fit split (mechanical
    variables from `digital` recordings only)."""
    runs = [rep._run(i, base, dt) for i in fit_idx]
    results = simulate_batch(runs)
    rep.rollouts += len(runs)
    rep.steps += sum(int(round(r.duration / r.dt)) for r in runs)
    out: dict = {}
    for i, res in zip(fit_idx, results):
        valve = targets[i].info.experiment == "valve"
        for name, values in trajectory_variables(res, p).items():
            if not (valve and name in _VALVE_BLIND):
                out.setdefault(name, []).append(values)
    return out


def _evaluations(ctx, spec, splits, dt, shift=None) -> dict:
    """One model on each split: the fit split fits the time shift, the others use it."""
    fit_ev = evaluate_values(ctx, spec, [], [[]], splits.fit, dt, shift=shift)[0]
    out = {"fit": fit_ev}
    for name in ("selection", "test"):
        idx = getattr(splits, name)
        out[name] = evaluate_values(ctx, spec, [], [[]], idx, dt, shift=fit_ev.shift)[0] if idx else None
    return out


# ------------------------------------------------------------------ candidate models
@dataclass
class _Model:
    groups: tuple
    cols: list
    coefficients: np.ndarray
    share: float
    port: str
    origin: str
    n_params: int
    predicted_gain: float = 0.0


def _n_params(library, cols) -> int:
    """Fitted parameters: a coefficient per column, plus an inner parameter per term
    that has one (a harmonic's phase is its second coefficient)."""
    return sum(1 + (1 if KINDS[library[k].term.kind].inner and library[k].term.kind != "sine" else 0)
               for k in cols)


def _candidate_models(cols, library, ports, budget) -> list[_Model]:
    groups = [c.group for c in library]
    psi, r0 = cols.psi, cols.r0
    by_port: dict = {}
    for k, c in enumerate(library):
        if k not in cols.failed:
            by_port.setdefault(c.term.port, []).append(k)
    found: dict = {}

    def add(active: dict, origin: str):
        if not active:
            return
        ks = sorted(k for g in active for k in active[g])
        key = tuple(sorted(active))
        if key in found:
            return
        coef, share = least_squares(psi, r0, ks)
        if share < MIN_LINEAR_SHARE:
            return
        port = " + ".join(sorted({library[k].term.port for k in ks}))
        found[key] = _Model(key, ks, coef, share, port, origin, _n_params(library, ks))

    for port in ports:
        ks = by_port.get(port, [])
        if not ks:
            continue
        act = stlsq(psi[:, ks], r0, [groups[k] for k in ks], max_groups=budget.max_terms)
        add({g: [ks[j] for j in v] for g, v in act.items()}, f"STLSQ at the {port} port")
        singles = []
        for g in dict.fromkeys(groups[k] for k in ks):
            gk = [k for k in ks if groups[k] == g]
            singles.append((least_squares(psi, r0, gk)[1], g, gk))
        singles.sort(key=lambda s: -s[0])
        for _, g, gk in singles[:2]:
            add({g: gk}, f"best single term at the {port} port")
    lead = [k for port in ports[:3] for k in by_port.get(port, [])]
    if lead:
        act = stlsq(psi[:, lead], r0, [groups[k] for k in lead], max_groups=budget.max_terms)
        add({g: [lead[j] for j in v] for g, v in act.items()}, "STLSQ over the leading ports")
    return sorted(found.values(), key=lambda m: -m.share)


def _rank_on_selection(ctx, base, library, models, ev_base, splits) -> list[_Model]:
    """The linearised improvement of each model's fit-split coefficients on the
    selection split, less the complexity penalty (score units): the order of the refits."""
    if not models or not splits.selection:
        return models
    need = sorted({k for m in models for k in m.cols})
    sel = sensitivity_columns(ctx.replayer, ctx.targets, base, [library[k] for k in need], splits.selection,
                              ev_base["selection"], SCREEN_TIMESTEP_S)
    where = {k: j for j, k in enumerate(need)}
    n_blocks = max(len(ev_base["selection"].blocks), 1)
    before = float(sel.r0 @ sel.r0)
    for m in models:
        rest = sel.r0 + sel.psi[:, [where[k] for k in m.cols]] @ m.coefficients
        m.predicted_gain = (before - float(rest @ rest)) / n_blocks - PENALTY_PER_PARAMETER * m.n_params
    return sorted(models, key=lambda m: -m.predicted_gain)


def _refit_order(models, n) -> list:
    """Alternately the best by linearised selection gain and by fit-split share: the
    linearisation that ranks them on the selection split is poorest for the strongly
    nonlinear terms, which the fit-split share still finds."""
    by_share = sorted(models, key=lambda m: -m.share)
    out = []
    for a, b in zip(models, by_share):
        for m in (a, b):
            if m not in out and len(out) < n:
                out.append(m)
    return out


def _insignificant_groups(j, library) -> set:
    """Groups of a refitted model none of whose coefficients' 95 % intervals exclude zero."""
    sig = {}
    for knob, (lo, hi) in zip(j.fit.hypotheses, j.fit.interval95):
        if knob.field_name == "coefficient":
            k = j.cols[knob.index - j.first]
            sig.setdefault(library[k].group, []).append(not (lo <= 0.0 <= hi))
    return {g for g, flags in sig.items() if not any(flags)}


def _pruned(ctx, base, library, judged, cols, ev_base, splits, dt, budget) -> list:
    """Backward elimination: a model with a term whose coefficient is not significant
    is refitted without it (once per reduced model not judged yet)."""
    seen = {j.groups for j in judged}
    out = []
    for j in list(judged):
        if j.fit is None or len(j.groups) < 2:
            continue
        drop = _insignificant_groups(j, library)
        keep = [k for k in j.cols if library[k].group not in drop]
        groups = tuple(sorted({library[k].group for k in keep}))
        if not drop or not keep or groups in seen:
            continue
        seen.add(groups)
        coef, share = least_squares(cols.psi, cols.r0, keep)
        port = " + ".join(sorted({library[k].term.port for k in keep}))
        model = _Model(groups, keep, coef, share, port, f"{j.origin}, without the insignificant "
                       f"{', '.join(sorted(drop))}", _n_params(library, keep))
        out.append(_refit_and_judge(ctx, base, library, model, cols, ev_base, splits, dt, budget))
    return out


def _knobs(spec: DiscoverySpec, first: int, library, model) -> list[TermKnob]:
    """Coefficient (linear, scaled by its linear estimate) and inner parameter (log,
    a decade either way, widths at most 3x the variable's size) of each new term."""
    out = []
    terms = spec.all_terms()
    for j, k in enumerate(model.cols):
        index = first + j
        t = terms[index]
        out.append(TermKnob(index, "coefficient", coefficient_knob(index, t, model.coefficients[j]),
                            f"{t.port}:{t.kind}:{t.variable}:c"))
        kind = KINDS[t.kind]
        if kind.inner and kind.name != "sine":
            hi = 10.0 * t.p1
            if t.kind in ("deadzone", "saturation", "play") and library[k].inner_scale > 0:
                hi = min(hi, 3.0 * library[k].inner_scale)
            out.append(TermKnob(index, "p1", Knob(f"{kind.inner[0]}{index}", t.p1 / 10.0, hi, True,
                                                  _inner_unit(t), (t.p1,)), f"{t.port}:{t.kind}:{t.variable}:p1"))
    return out


def _inner_unit(term) -> str:
    from .terms import VARIABLES

    if term.kind == "lowpass":
        return "Hz"
    if term.variable == "measured":
        return PORTS[term.port].unit
    return VARIABLES[term.variable].unit


def _refit_and_judge(ctx, base, library, model, cols, ev_base, splits, dt, budget) -> Judged:
    terms = [library[k].term.with_values(coefficient=float(c)) for k, c in zip(model.cols, model.coefficients)]
    j = Judged(model.groups, model.port, model.share, model.n_params, _score(ev_base), origin=model.origin,
               direction=cols.psi[:, model.cols] @ model.coefficients, cols=list(model.cols),
               first=len(base.all_terms()))
    start = base.with_terms(terms)
    knobs = _knobs(start, j.first, library, model)
    values0 = [getattr(start.all_terms()[k.index], k.field_name) for k in knobs]
    return refit_and_judge(ctx, start, knobs, values0, j, ev_base, splits, dt, budget)


def refit_and_judge(ctx, start, knobs, values0, j: Judged, ev_base, splits, dt, budget) -> Judged:
    """Least squares of `knobs` from `values0` in rollouts on the fit split (diagnosis.fit,
    with its intervals), the result evaluated on the selection split and judged."""
    try:
        res = fit(ctx, start, knobs, [values0], splits.fit, dt, max_nfev=budget.nfev)
    except FloatingPointError:
        j.why = "the refit could not simulate the candidate"
        return j
    j.fit, j.spec, j.fit_score = res, res.spec, res.score
    if splits.selection:
        j.selection_eval = evaluate_values(ctx, res.spec, [], [[]], splits.selection, dt,
                                           shift=res.evaluation.shift)[0]
        j.selection_score = j.selection_eval.score
    judge(j, ev_base)
    return j


# ------------------------------------------------------------------ judgement
def judge(j: Judged, ev_base) -> None:
    """The vocabulary's acceptance rule, plus an improvement beyond the model-form tolerance."""
    base_fit, base_sel = ev_base["fit"], ev_base["selection"]
    if base_sel is None:
        j.why = "no selection split: nothing can be judged"
        return
    fit_gain = base_fit.score - j.fit_score
    gain = base_sel.score - j.selection_score
    excess = max(base_sel.score - 1.0, 0.0)
    need = max(PENALTY_PER_PARAMETER * j.n_params, MIN_SHARE[0] * excess)
    j.removed = _removed(base_sel, j.selection_eval) if j.selection_eval is not None else {}
    set_removed = max((v for k, v in j.removed.items() if not isinstance(k, tuple)), default=0.0)
    rec_removed = max((v for k, v in j.removed.items() if isinstance(k, tuple)), default=0.0)
    resolved = _resolved(base_sel, j.selection_eval) if j.selection_eval is not None else 0
    if not math.isfinite(j.selection_score):
        j.why = "the fitted model could not be simulated on the selection recordings"
    elif fit_gain <= 0:
        j.why = "does not improve the fit split"
    elif gain < need:
        j.why = (f"held-out score {base_sel.score:.3g} -> {j.selection_score:.3g}: a gain of {gain:.3g} "
                 f"(needs {need:.3g}: {PENALTY_PER_PARAMETER} per parameter, {j.n_params} parameter(s), and "
                 f"{100 * MIN_SHARE[0]:.0f} % of the excess {excess:.3g})")
    elif set_removed <= SET_TOLERANCE and rec_removed <= RECORDING_TOLERANCE and resolved <= 0:
        j.why = (f"held-out score {base_sel.score:.3g} -> {j.selection_score:.3g}, but the excess it removes "
                 f"({100 * set_removed:.2f} % NRMSE over the split, {100 * rec_removed:.2f} % on one recording) is "
                 f"within what two honest implementations of the same physics may differ by "
                 f"({100 * SET_TOLERANCE:.2f} % / {100 * RECORDING_TOLERANCE:.0f} %), and it resolves no mismatch "
                 f"finding of the selection recordings")
    else:
        j.accepted = True
        share = gain / excess if excess > 0 else 1.0
        j.why = (f"held-out score {base_sel.score:.3g} -> {j.selection_score:.3g} "
                 f"({'all' if share >= 1 else f'{100 * share:.0f} %'} of the excess removed)")


def _findings(ev) -> set:
    """The mismatch findings of an evaluation (the diagnosis's test: excess above the set
    tolerance per signal, above the recording tolerance per block, and significant)."""
    out = set()
    for sig in ev.excess_nrmse():
        p = ev.pooled(sig)
        if p is not None and p.exceeds(SET_TOLERANCE):
            out.add(sig)
    for key, b in ev.blocks.items():
        if b.excess.exceeds(RECORDING_TOLERANCE):
            out.add(key)
    return out


def _resolved(before, after) -> int:
    """Findings of `before` that `after` no longer has, or -1 if `after` has a new one."""
    b, a = _findings(before), _findings(after)
    return -1 if a - b else len(b - a)


def _removed(before, after) -> dict:
    """Excess NRMSE removed, sqrt(max(0, ex_before^2 - ex_after^2)): per signal over the
    split (key sig) and per block (key (i, sig))."""
    out = {}
    eb, ea = before.excess_nrmse(), after.excess_nrmse()
    for sig in eb:
        out[sig] = math.sqrt(max(0.0, eb[sig] ** 2 - ea.get(sig, 0.0) ** 2))
    for key, b in before.blocks.items():
        a = after.blocks.get(key)
        if a is not None:
            out[key] = math.sqrt(max(0.0, b.excess.excess_nrmse ** 2 - a.excess.excess_nrmse ** 2))
    return out


def _probe_value(h) -> float | None:
    """A small value of a vocabulary hypothesis' knob: its screening probe, else the
    smallest positive grid value."""
    from ..diagnosis.select import _probe

    v = _probe(h)
    if v is None:
        pos = [g for g in h.knob.grid if g > 0]
        v = min(pos) if pos else None
    return v


def _resembles(ctx, base, chosen, base_fit_ev, vocabulary, rejected, fit_idx) -> list:
    """Vocabulary effects whose sensitivity column on the fit split points where the
    discovered model's does (|correlation|), with why the vocabulary stage rejected them."""
    specs, used = [], []
    for h in vocabulary:
        v = _probe_value(h)
        if v is not None:
            specs.append(DiscoverySpec.of(h.apply(base.base(), v)))
            used.append(h)
    if not specs:
        return []
    shift = base_fit_ev.shift
    preds = ctx.replayer.predict([base] + specs, fit_idx, SCREEN_TIMESTEP_S)
    v0 = td_vector(evaluate(ctx.targets, preds[0], fit_idx, shift), ctx.targets)
    out = []
    for h, pr in zip(used, preds[1:]):
        ev = evaluate(ctx.targets, pr, fit_idx, shift)
        if not ev.failed:
            rho = correlation(td_vector(ev, ctx.targets) - v0, chosen.direction)
            out.append({"effect": h.key, "correlation": round(abs(rho), 3),
                        "why_rejected": rejected.get(h.key, "not judged by the vocabulary stage")})
    out.sort(key=lambda d: -d["correlation"])
    return out[:3]


def _nothing_note(judged, library, lines) -> str:
    if not library and not lines:
        return "no port reaches the residual: nothing to search"
    if not judged:
        return ("no candidate model removes at least 10 % of the fit split's residual (linearised): "
                "the residual has no shape the library can express")
    best = min(judged, key=lambda j: j.penalised)
    return f"the best candidate ({', '.join(best.groups)}) was rejected: {best.why}"
