"""The discovery stage: from a structured residual to a discovered term, judged like
the vocabulary (docs/physics.md 12.5-12.6).

    result = discover(replayer, targets, base_spec, splits)     # splits: the engine's three

1. Replay the base model (the nominal model, or the vocabulary stage's model as
   fitted on the fit split) on every split; the residual's excess energy per
   (signal, experiment) ranks the ports (ports.py).
2. Build the candidate library of the ports that reach the residual
   (library.py) and its sensitivity columns on the fit split, one rollout each
   (regression.py), in the diagnosis's own comparison: band-limited, nuisances
   profiled out, every frequency weighed by the noise spectrum.
3. Sparse regression (STLSQ per port and over the leading ports, plus the best
   single terms of each port) gives candidate models of at most MAX_TERMS
   terms. Their linearised improvement on the selection split (columns there
   too) orders them; the best few are refitted by nonlinear least squares in
   MuJoCo rollouts at the certified step, coefficients and inner parameters
   together (diagnosis/fit.py). Lines of the residual give periodic candidates
   (periodic.py), handled alike.
4. Judged on the selection split by the vocabulary's own rule
   (diagnosis/select.py `acceptance`): the fit split improves; the selection
   split's excess score drops by MIN_SHARE; and its whitened chi-square, counted
   down to the noise, drops by a 5-sigma improvement per fitted parameter and by
   half of what a model-form misfit of the certified size would add there,
   whichever is larger (so that no term absorbs what two honest implementations
   of the same physics may differ by). Of the accepted models the best by its
   selection score plus PENALTY_PER_PARAMETER per parameter is chosen.
5. The chosen model is refitted on the fit and selection splits together (its
   reported values and intervals, as the vocabulary's), and reported on the test
   split, which took no part in choosing it; the structure rule
   (diagnosis/structure.py `model_structure`) says what it leaves.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..diagnosis.fit import Context, FitResult, evaluate_values, fit
from ..diagnosis.hypotheses import Knob
from ..diagnosis.replay import SCREEN_TIMESTEP_S
from ..diagnosis.residuals import evaluate, evaluate_many
from ..diagnosis.select import EQUIVALENT_SHARE, MIN_SHARE, PENALTY_PER_PARAMETER, Splits, acceptance
from ..diagnosis.structure import model_structure
from ..errors import Valve2dError
from ..model import DEFAULT_TIMESTEP_S
from . import periodic
from .library import build_library, p90, trajectory_variables
from .ports import MIN_REACH, rank_ports, residual_energy
from .regression import MAX_TERMS, correlation, least_squares, sensitivity_columns, stlsq, td_vector
from .replay import DiscoverySpec
from .terms import KINDS, PORTS

__all__ = ["Budget", "DiscoveryResult", "Judged", "Splits", "TermKnob", "coefficient_knob", "discover"]

MIN_LINEAR_SHARE = 0.1     # a candidate model must remove 10 % of the fit split's ||r||^2 (linearised)
_VALVE_BLIND = ("theta_dot", "rotor", "rotor_dot", "twist", "twist_dot", "field_angle", "electrical_angle",
                "load_angle", "measured_theta")   # meaningless on a `valve` recording (theta imposed)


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
    evaluations: dict              # "base"/"final" -> {"all", "fit", "selection", "test", "heldout"} Evaluations
    library_size: int = 0
    final_fit: FitResult | None = None     # the chosen model refitted on fit + selection (values, intervals)
    final_preds: list = field(default_factory=list)    # the final model on every compared recording (sorted)
    indices: list = field(default_factory=list)        # those recordings
    rollouts: int = 0
    steps: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    equally_good: list = field(default_factory=list)
    resembles: list = field(default_factory=list)
    remaining: list = field(default_factory=list)  # structure.Structure the final model leaves
    note: str = ""
    lines: list = field(default_factory=list)
    models: list = field(default_factory=list)     # candidate models of the regression, in refit order
    sizes: dict = field(default_factory=dict)      # 90th percentile |u| of each variable (fit split)
    targets_labels: dict = field(default_factory=dict)
    split_names: dict = field(default_factory=dict)

    def discovered(self) -> list:
        """The discovered terms as typed entries (diagnosis.result.Discovered)."""
        from .words import entries

        return entries(self)

    def entries(self) -> list[dict]:
        """The docs/recordings.md `explanation[]` entries of the discovered terms (JSON)."""
        return [e.to_json() for e in self.discovered()]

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
    def fitted(self) -> FitResult | None:
        """The fit whose values and intervals are reported: the final refit, else the fit split's."""
        return self.final_fit or (self.chosen.fit if self.chosen else None)

    @property
    def spec(self) -> DiscoverySpec:
        if not self.chosen:
            return self.base
        return self.final_fit.spec if self.final_fit is not None else self.chosen.spec

    @property
    def terms(self) -> tuple:
        """The discovered terms (without the base model's own)."""
        if not self.chosen:
            return ()
        return self.spec.all_terms()[len(self.base.all_terms()):]


@dataclass
class _Search:
    """What every refit and judgement of one discovery shares."""

    ctx: Context
    base: DiscoverySpec
    splits: Splits
    ev_base: dict
    dt: float
    budget: Budget
    min_share: float

    def refit_and_judge(self, start, knobs, values0, j: Judged, intervals: bool = False) -> Judged:
        """Least squares of `knobs` from `values0` in rollouts on the fit split (diagnosis.fit),
        the result evaluated on the selection split and judged by the vocabulary's rule."""
        try:
            res = fit(self.ctx, start, knobs, [values0], indices=self.splits.fit, dt=self.dt,
                      max_nfev=self.budget.nfev, intervals=intervals)
        except FloatingPointError:
            j.why = "the refit could not simulate the candidate"
            return j
        j.fit, j.spec, j.fit_score = res, res.spec, res.score
        j.selection_eval = evaluate_values(self.ctx, res.spec, [], [[]], indices=self.splits.selection, dt=self.dt)[0]
        j.selection_score = j.selection_eval.score
        j.accepted, j.why = acceptance(self.ctx.targets, self.ev_base["selection"], j.selection_eval,
                                       fit_gain=self.ev_base["fit"].score - j.fit_score, n_params=j.n_params,
                                       share=self.min_share)
        if self.ctx.progress is not None:
            self.ctx.progress.update(1)
        return j

    def new_judged(self, groups, port, share, n_params) -> Judged:
        return Judged(groups, port, share, n_params, self.ev_base["selection"].score)


# ------------------------------------------------------------------ the stage
def discover(replayer, targets, base_spec, splits: Splits, *, vocabulary=(), rejected=None,
             budget: Budget = Budget(), progress=None, min_share: float = MIN_SHARE[0]) -> DiscoveryResult:
    """Discover terms outside the vocabulary on top of `base_spec` (see the module docstring).

    replayer: the diagnosis's Replayer of the recording set (its cache, counts and command
    timing are shared); targets: residuals.Target per recording, noise estimated
    (residuals.estimate_noise); splits: select.Splits of recording indices (the engine's
    fit / selection / test); vocabulary: diagnosis Hypotheses a discovered term is compared
    with; rejected: {hypothesis key: why the vocabulary stage rejected it}; progress: a
    progress.Progress (one bar per phase); min_share: of the selection split's excess score
    a model must remove (select.MIN_SHARE of the stage it stands for)."""
    clock, cpu0 = time.perf_counter(), time.process_time()
    rollouts0, steps0 = replayer.rollouts, replayer.steps
    ctx = Context(replayer, targets)
    base = DiscoverySpec.of(base_spec)
    p = base.params
    dt = DEFAULT_TIMESTEP_S
    fit_idx = list(splits.fit)
    every = sorted(set(splits.fit) | set(splits.selection) | set(splits.test))
    ev_base, _ = _evaluations(ctx, base, splits, every, dt)
    energy = residual_energy(ev_base["fit"], targets)
    ports = rank_ports(energy)
    result = DiscoveryResult(None, [], ports, energy, base, splits, {"base": ev_base}, indices=every)
    result.targets_labels = {i: tg.info.label for i, tg in enumerate(targets)}
    result.split_names = {name: [targets[i].info.name for i in getattr(splits, name)]
                          for name in ("fit", "selection", "test")}

    def finished() -> DiscoveryResult:
        result.rollouts = replayer.rollouts - rollouts0
        result.steps = replayer.steps - steps0
        result.wall_s = time.perf_counter() - clock
        result.cpu_s = time.process_time() - cpu0
        return result

    if not splits.selection or ev_base["selection"].failed:
        result.note = ("no selection split (a set too small to hold recordings out): a discovered term could not "
                       "be judged on recordings that took no part in fitting it, so none is searched")
        return finished()
    search = _Search(ctx, base, splits, ev_base, dt, budget, min_share)
    searched = [d["port"] for d in ports if d["score"] >= MIN_REACH][:budget.ports]
    variables = _variables(replayer, targets, base, fit_idx, dt)
    library = build_library(p, variables, targets[fit_idx[0]].band.cutoff_hz, searched)
    result.library_size = len(library)
    result.sizes = {name: p90(v) for name, v in variables.items()}
    judged: list[Judged] = []
    considered = []
    lines = periodic.find_lines(targets, ev_base["fit"], fit_idx)
    if library:
        replayer.progress = _phase(progress, f"discovery: sensitivities of {len(library)} candidate terms",
                                   (len(library) + 1) * len(fit_idx))
        cols = sensitivity_columns(replayer, targets, base, library, fit_idx, ev_base["fit"], SCREEN_TIMESTEP_S)
        models = _candidate_models(cols, library, searched, budget)
        replayer.progress = None
        models = _rank_on_selection(ctx, base, library, models, ev_base, splits)
        considered = models
        order = _refit_order(models, budget.refits, library)
        ctx.progress = _phase(progress, "discovery: refitting candidate models in rollouts",
                              len(order) + 2 * budget.refits * bool(lines), "model")
        for model in order:
            judged.append(_refit_and_judge(search, library, model, cols))
        judged += _pruned(search, library, judged, cols)
    elif lines:
        ctx.progress = _phase(progress, "discovery: refitting periodic candidates in rollouts", 2 * budget.refits,
                              "model")
    judged += periodic.judge_lines(search, p, lines, searched)
    ctx.progress = None
    judged.sort(key=lambda j: j.penalised)
    accepted = [j for j in judged if j.accepted]
    result.chosen = accepted[0] if accepted else None
    result.judged, result.lines = judged, lines
    result.models = [{"terms": list(m.groups), "origin": m.origin, "linear_share": round(m.share, 3),
                      "predicted_selection_gain": round(m.predicted_gain, 3)} for m in considered]
    chosen = result.chosen
    if chosen is None:
        result.note = _nothing_note(judged, library, lines)
        return finished()
    if chosen.periodic is not None:
        chosen.spec = periodic.with_test_phases(ctx, chosen, base, splits.test, ev_base["test"])
    ctx.progress = _phase(progress, "discovery: refitting the chosen model on fit + selection", 1, "fit")
    result.final_fit = _final_refit(search, chosen)
    ctx.progress = None
    final, preds = _evaluations(ctx, result.spec, splits, every, dt)
    if final["all"].failed:         # the refit cannot be replayed everywhere: the fit split's values
        result.final_fit = None
        final, preds = _evaluations(ctx, result.spec, splits, every, dt)
    result.evaluations["final"] = final
    result.final_preds = preds
    result.remaining = model_structure(targets, final["all"], preds, every) if not final["all"].failed else []
    result.equally_good = _equally_good(chosen, accepted[1:])
    if vocabulary and chosen.direction is not None:
        result.resembles = _resembles(ctx, base, chosen, vocabulary, rejected or {}, fit_idx)
    return finished()


def _phase(progress, name, total, unit="run"):
    return progress.phase(name, total, unit) if progress is not None else None


def _final_refit(search: _Search, chosen: Judged) -> FitResult | None:
    """The chosen model's knobs refitted on the fit and selection splits together, with
    intervals (as the vocabulary's final model); None when the refit cannot simulate."""
    both = sorted(set(search.splits.fit) | set(search.splits.selection))
    knobs = list(chosen.fit.hypotheses)
    try:
        res = fit(search.ctx, chosen.fit.spec_base, knobs, [list(chosen.fit.values)], indices=both, dt=search.dt,
                  max_nfev=search.budget.nfev)
    except FloatingPointError:
        res = None
    if search.ctx.progress is not None:
        search.ctx.progress.update(1)
    if res is None:
        return None
    if chosen.spec is not chosen.fit.spec:      # phases added on the test recordings: keep them
        res.spec = res.spec.with_phases(chosen.spec.phases)
    return res


def _shapes(j) -> frozenset:
    return frozenset((t.port, t.kind, t.variable) for t in (j.spec.all_terms() if j.spec is not None else ()))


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


def _variables(replayer, targets, base, fit_idx, dt) -> dict:
    """The valve variables along the base model's runs of the fit split (mechanical
    variables from `digital` recordings only)."""
    out: dict = {}
    p = base.params
    for i, res in zip(fit_idx, replayer.full_results(base, fit_idx, dt)):
        if res is None:
            continue
        valve = targets[i].info.experiment == "valve"
        for name, values in trajectory_variables(res, p).items():
            if not (valve and name in _VALVE_BLIND):
                out.setdefault(name, []).append(values)
    return out


def _evaluations(ctx, spec, splits, every, dt) -> tuple[dict, list]:
    """One model on every compared recording ("all", with the physical residuals), and its
    parts: the fit, selection and test splits and the held-out recordings (selection and
    test); with its predictions on `every`."""
    preds = ctx.replayer.predict([spec], every, dt)[0]
    whole = evaluate(ctx.targets, preds, every)
    out = {"all": whole, "fit": whole.subset(splits.fit)}
    for name, idx in (("selection", splits.selection), ("test", splits.test),
                      ("heldout", tuple(splits.selection) + tuple(splits.test))):
        out[name] = whole.subset(idx) if idx else None
    return out, preds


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
        taken = set()           # the two best of different shapes (a refit fits the inner parameters)
        for _, g, gk in singles:
            shape = frozenset(_shape_key(library[k].term) for k in gk)
            if shape not in taken and len(taken) < 2:
                taken.add(shape)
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


def _refit_order(models, n, library) -> list:
    """Alternately the best by linearised selection gain and by fit-split share: the
    linearisation that ranks them on the selection split is poorest for the strongly
    nonlinear terms, which the fit-split share still finds. A model of the same shapes as
    one already in (the same kinds of the same variables at the same ports, other starting
    inner parameters: _shape_key) is not refitted again: the refit fits the inner parameters."""
    by_share = sorted(models, key=lambda m: -m.share)
    out, shapes = [], set()
    for a, b in zip(models, by_share):
        for m in (a, b):
            shape = frozenset(_shape_key(library[k].term) for k in m.cols)
            if m not in out and shape not in shapes and len(out) < n:
                out.append(m)
                shapes.add(shape)
    return out


def _shape_key(term) -> tuple:
    """What a refit cannot change of a term: port, kind, variable (and a harmonic's multiple,
    which is not fitted)."""
    return (term.port, term.kind, term.variable, term.p1 if term.kind == "sine" else None)


def _insignificant_groups(j, library) -> set:
    """Groups of a refitted model none of whose coefficients' 95 % intervals exclude zero."""
    sig = {}
    for knob, (lo, hi) in zip(j.fit.hypotheses, j.fit.interval95):
        if knob.field_name == "coefficient":
            k = j.cols[knob.index - j.first]
            sig.setdefault(library[k].group, []).append(not (lo <= 0.0 <= hi))
    return {g for g, flags in sig.items() if not any(flags)}


def _pruned(search: _Search, library, judged, cols) -> list:
    """Backward elimination: a model with a term whose coefficient is not significant
    is refitted without it (once per reduced model not judged yet)."""
    seen = {j.groups for j in judged}
    out = []
    for j in list(judged):
        if j.fit is None or len(j.groups) < 2 or not j.fit.interval95:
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
        out.append(_refit_and_judge(search, library, model, cols))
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


def _refit_and_judge(search: _Search, library, model, cols) -> Judged:
    """A candidate model of the regression refitted in rollouts and judged; a model of
    several terms gets its intervals (the pruning reads them)."""
    base = search.base
    terms = [library[k].term.with_values(coefficient=float(c)) for k, c in zip(model.cols, model.coefficients)]
    j = search.new_judged(model.groups, model.port, model.share, model.n_params)
    j.origin, j.cols, j.first = model.origin, list(model.cols), len(base.all_terms())
    j.direction = cols.psi[:, model.cols] @ model.coefficients
    start = base.with_terms(terms)
    knobs = _knobs(start, j.first, library, model)
    values0 = [getattr(start.all_terms()[k.index], k.field_name) for k in knobs]
    return search.refit_and_judge(start, knobs, values0, j, intervals=len(model.groups) >= 2)


def _probe_value(h) -> float | None:
    """A small value of a vocabulary hypothesis' knob: its screening probe, else the
    smallest positive grid value."""
    from ..diagnosis.select import _probe

    v = _probe(h)
    if v is None:
        pos = [g for g in h.knob.grid if g > 0]
        v = min(pos) if pos else None
    return v


def _resembles(ctx, base, chosen, vocabulary, rejected, fit_idx) -> list:
    """Vocabulary effects whose sensitivity column on the fit split points where the
    discovered model's does (|correlation|), with why the vocabulary stage rejected them."""
    specs, used = [], []
    for h in vocabulary:
        v = _probe_value(h)
        if v is None:
            continue
        try:
            specs.append(DiscoverySpec.of(h.apply(base.base(), v)))
        except Valve2dError:        # a value the effect refuses on this valve: nothing to compare
            continue
        used.append(h)
    if not specs:
        return []
    evs = evaluate_many(ctx.targets, ctx.replayer.predict([base] + specs, fit_idx, SCREEN_TIMESTEP_S), fit_idx,
                        full=False)
    v0 = td_vector(evs[0], ctx.targets)
    out = []
    for h, ev in zip(used, evs[1:]):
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
