"""The diagnosis of one recording set, start to finish.

1. Read the set; what each recording is comes from its input (describe.py).
   Replay every recording on the nominal model (the sidecars' parameters, or
   --params), with its own command, started at rest at its initial command,
   at the certified 25 us step.
2. Estimate the nuisances (offset, hum, quantization) and the noise spectrum
   from the data (nuisance.py, noise.py). A signal that is mostly nuisance is
   not compared, and the report says why; if nothing is left the verdict is
   `not_testable`.
3. Is there a mismatch? The band-limited residual against noise plus the
   model-form tolerance per signal over the set and per recording, and the
   structure of the residual (structure.py). If neither finds anything:
   `no_mismatch`. Locate the residual (localize.py).
4. Name it: screen, fit and judge every hypothesis of the vocabulary on a
   fit / selection split, forward selection up to two (select.py); intervals
   (fit.py); the experiment that would separate equally good explanations
   (discriminate.py). The test split takes no part: the improvement on it is
   the honest figure.
5. Verdict by structure: `explained` when the final model leaves no structure
   the noise does not explain and improves the test split; `explained` with a
   non-empty `remaining` (an explicitly partial explanation) when the chosen
   effects remove at least PARTIAL_SHARE of the selection split's excess but
   structure remains (each entry says what, where and how large, e.g. a gain
   loss a delay cannot produce); `unexplained` otherwise (nothing accepted, too
   little removed, or no improvement on the test split), with the residual's
   structure and, clearly marked, data-driven suggestions.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import Valve2dError
from ..model import DEFAULT_TIMESTEP_S
from ..parameters import load_parameter_file
from ..progress import Progress
from ..recording import effects_of, read_recording_set
from .describe import describe
from .discriminate import candidate_plan, discriminate
from .fit import Context, build_spec, consistency, evaluate_values, fit, step_error
from .hypotheses import vocabulary
from .localize import block_features, high_band_located, located
from .noise import MODEL_FORM_FLOOR, RECORDING_TOLERANCE, SET_TOLERANCE, Z_SIGNIFICANT
from .replay import SCREEN_TIMESTEP_S, Replayer, Spec, split_effects
from .residuals import SIGNALS, estimate_noise, evaluate, make_targets
from .result import Diagnosis, Explanation, FitFigures, RecordingSummary, Rejected, SplitNames, rounded
from .select import EQUIVALENT_SHARE, MAX_EFFECTS, MIN_SHARE, PENALTY_PER_PARAMETER, Splits, run_stage, split
from .signatures import MIN_SHARE as SIGNATURE_MIN_SHARE
from .signatures import signatures
from .structure import STRUCTURE_Z, Structure, model_structure

__all__ = ["PARTIAL_SHARE", "Outcome", "NominalReplay", "diagnose", "mismatch_findings", "replay_nominal",
           "three_splits"]

PARTIAL_SHARE = 0.5     # of the selection split's excess score, for an explicitly partial explanation


@dataclass
class Outcome:
    """The diagnosis (`diagnosis`, with its JSON in `result`) and what its report draws."""

    diagnosis: Diagnosis
    recordings: list
    infos: list
    targets: list
    nominal: Spec
    final: Spec
    compared: list
    nominal_eval: object = None
    final_eval: object = None
    nominal_preds: list = field(default_factory=list)
    final_preds: list = field(default_factory=list)
    features: list = field(default_factory=list)
    candidates: list = field(default_factory=list)

    @property
    def result(self) -> dict:
        return self.diagnosis.to_json()


def _common(recs, what, getter):
    values = [getter(r) for r in recs]
    first = values[0]
    for r, v in zip(recs[1:], values[1:]):
        if v != first:
            raise Valve2dError(f"{r.path.parent}: recordings of different valves mixed in one set: "
                               f"{r.path.name} and {recs[0].path.name} differ in {what}")
    return first


def mismatch_findings(ev, targets) -> list[dict]:
    """Where the residual exceeds noise plus tolerance (noise.py)."""
    out = []
    for sig in SIGNALS:
        p = ev.pooled(sig)
        if p is not None and p.exceeds(SET_TOLERANCE):
            out.append({"scope": "whole set", "signal": sig, "excess_nrmse": rounded(p.excess_nrmse),
                        "noise_nrmse": rounded(p.noise_nrmse), "z": rounded(p.z, 3), "tolerance": SET_TOLERANCE})
    for (i, sig), b in ev.blocks.items():
        if b.excess.exceeds(RECORDING_TOLERANCE):
            out.append({"scope": targets[i].info.name, "signal": sig, "excess_nrmse": rounded(b.excess.excess_nrmse),
                        "noise_nrmse": rounded(b.excess.noise_nrmse), "z": rounded(b.excess.z, 3),
                        "tolerance": RECORDING_TOLERANCE})
    for sig in SIGNALS:
        hfs = [b for (i, s), b in ev.hf.items() if s == sig]
        ref = sum(b.reference_ms for b in hfs)
        extra = sum(b.extra_power for b in hfs)
        # above the band honest implementations differ in ripple: one tolerance, the recording's
        if ref > 0 and math.sqrt(extra / ref) > RECORDING_TOLERANCE:
            out.append({"scope": "whole set", "signal": sig, "band": "above the comparison band",
                        "excess_nrmse": rounded(math.sqrt(extra / ref)), "tolerance": RECORDING_TOLERANCE})
    for (i, sig), b in ev.hf.items():
        if b.excess_nrmse > RECORDING_TOLERANCE:
            out.append({"scope": targets[i].info.name, "signal": sig, "band": "above the comparison band",
                        "excess_nrmse": rounded(b.excess_nrmse), "tolerance": RECORDING_TOLERANCE})
    return out


def _nrmse_dict(ev):
    return {k: rounded(v) for k, v in ev.nrmse().items()}


def _raw_nrmse(targets, preds, indices):
    out = {}
    for sig in SIGNALS:
        num = den = 0.0
        for i, pred in zip(indices, preds):
            tg = targets[i]
            if sig not in tg.signals:
                continue
            y = np.interp(tg.t, pred.t, getattr(pred, sig))
            num += float(np.sum((tg.recorded[sig] - y) ** 2))
            den += float(np.sum(tg.recorded[sig] ** 2))
        if den > 0:
            out[sig] = rounded(math.sqrt(num / den))
    return out


@dataclass
class NominalReplay:
    """A recording set replayed on its nominal model, with its nuisances and noise
    estimated (steps 1-2 of the module docstring): what every later step compares with."""

    recordings: list
    infos: list
    targets: list
    replayer: Replayer
    nominal: Spec
    params_from: str
    ambiguous: dict          # recording -> its ambiguous command jumps (replay.RecordedCommand)
    preds: list              # the nominal model's prediction per recording
    compared: list           # recordings with at least one signal that is not mostly nuisance

    def evaluation(self):
        """The nominal model against the compared recordings."""
        return evaluate(self.targets, [self.preds[i] for i in self.compared], self.compared)


def replay_nominal(directory, *, params_file=None, bar: Progress | None = None) -> NominalReplay:
    """Read the set in `directory` (the sidecars', or `params_file`'s, nominal valve), replay
    every recording on the nominal model started at rest at its initial command (the command
    timing of ambiguous jumps decided on it), and estimate nuisances and noise."""
    bar = bar or Progress(False)
    recs = read_recording_set(directory)
    params = recs[0].params
    source = "sidecars"
    if params_file:
        params = load_parameter_file(params_file, base=params)
        source = str(params_file)
    nominal_effects = _common(recs, "the effects their sidecars list", lambda r: effects_of(r))
    mode = _common(recs, "controller_mode", lambda r: r.sidecar.get("controller_mode", "pwm"))
    physics, sensor = split_effects(nominal_effects)
    nominal = Spec(params, physics, sensor, mode)
    infos = [describe(r, params.full_stroke) for r in recs]
    targets = make_targets(recs, infos, params.T)
    n = len(recs)
    replayer = Replayer(recs)
    all_idx = list(range(n))
    ambiguous = {i: replayer.set_jumps(i, infos[i].jumps) for i in all_idx}
    n_amb = sum(1 for v in ambiguous.values() if v)
    replayer.progress = bar.phase("replaying the nominal model", n + 2 * n_amb)
    if n_amb:
        replayer.resolve_jumps(nominal, DEFAULT_TIMESTEP_S)
    preds_all = replayer.predict([nominal], all_idx, DEFAULT_TIMESTEP_S)[0]
    replayer.progress = None
    for i, p in enumerate(preds_all):
        if p is None:
            raise Valve2dError(f"{recs[i].path}: the nominal model cannot be simulated on this recording "
                               f"(numerically unstable with these parameters)")
    estimate_noise(targets, preds_all, all_idx, params.T)
    compared = [i for i in all_idx if targets[i].signals]
    return NominalReplay(recs, infos, targets, replayer, nominal, source, ambiguous, preds_all, compared)


def three_splits(infos, ev_nom, compared) -> Splits:
    """The fit / selection / test split of the compared recordings (select.split), as
    recording indices; each part sees the mismatch (dealt by the nominal model's cost)."""
    severity = [max((b.cost for (j, _), b in ev_nom.blocks.items() if j == i), default=0.0) for i in compared]
    sp = split([infos[i] for i in compared], severity)
    return Splits(*(tuple(compared[k] for k in part) for part in (sp.fit, sp.selection, sp.test)))


def diagnose(directory, *, params_file=None, seed: int = 0, quick: bool = False, progress: bool = True,
             only: tuple | None = None, discover: bool | None = None) -> Outcome:
    """Diagnose the recording set in `directory` (see the module docstring).

    `only` restricts the vocabulary to the given hypothesis keys (tests, studies).
    `discover` (docs/physics.md 12): None or True runs the discovery stage whenever there
    is a mismatch, also when the vocabulary explains the set (a law outside the
    vocabulary that fits as well makes that explanation explicitly partial:
    `_law_alternative`); False never."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return _diagnose(directory, params_file, seed, quick, progress, only, discover)


def _diagnose(directory, params_file, seed, quick, show, only, discover) -> Outcome:
    clock = time.perf_counter()
    timing = {}
    bar = Progress(show)
    nom = replay_nominal(directory, params_file=params_file, bar=bar)
    recs, infos, targets, replayer, nominal = nom.recordings, nom.infos, nom.targets, nom.replayer, nom.nominal
    params, source, mode, ambiguous, preds_all = nominal.params, nom.params_from, nominal.mode, nom.ambiguous, \
        nom.preds
    n = len(recs)
    n_amb = sum(1 for v in ambiguous.values() if v)
    hyps = vocabulary(params, quick, only)
    ctx = Context(replayer, targets)
    all_idx = list(range(n))
    timing["nominal_s"] = round(time.perf_counter() - clock, 2)
    compared = nom.compared
    not_compared = {}
    for tg in targets:
        for sig in tg.measured:
            why = tg.nuisances[sig].mostly_nuisance
            if why:
                not_compared.setdefault(tg.info.name, {})[sig] = f"mostly nuisance: {why}"
    nuisances = {tg.info.name: dict(tg.nuisances) for tg in targets}
    diag = Diagnosis("not_testable", nuisances=nuisances, not_compared=not_compared)
    diag.command_timing = _command_timing(recs, replayer, ambiguous, all_idx)
    _describe_common(diag, targets, nominal, source, mode, preds_all, all_idx)
    limitations = _limitations(infos, compared, targets)
    if not compared:
        diag.verdict_note = ("no recording can be compared with the model: every signal is mostly nuisance "
                             "(see not_compared); nothing was fitted")
        diag.limitations = limitations
        if discover:
            diag.discovery = {"found": False, "note": "nothing can be compared: nothing to discover"}
        bar.close()
        return _finish(diag, clock, timing, replayer, quick, recs, infos, targets, nominal, compared, None)

    preds = [preds_all[i] for i in compared]
    ev_nom = nom.evaluation()
    findings = mismatch_findings(ev_nom, targets)
    structure_nom = model_structure(targets, ev_nom, preds, compared)
    features = block_features(targets, ev_nom, preds, indices=compared, params=params)
    flagged = {f["signal"] for f in findings if not f.get("band")} | {s.signal for s in structure_nom}
    loc, overview = located([f for f in features if f.significant and f.signal in flagged]) if flagged else ([], {})
    if any(f.get("band") for f in findings):
        loc = high_band_located(ev_nom, targets) + loc
    diag.mismatch = {"nrmse": _nrmse_dict(ev_nom), "located": loc,
                     "excess_nrmse": {k: rounded(v) for k, v in ev_nom.excess_nrmse().items()},
                     "nrmse_raw": _raw_nrmse(targets, preds, compared), "findings": findings,
                     "structure": [s.to_json() for s in structure_nom], "overview": overview}
    outcome = Outcome(diag, recs, infos, targets, nominal, nominal, compared, ev_nom, ev_nom, preds, preds,
                      features)
    if not (findings or structure_nom):
        diag.verdict = "no_mismatch"
        diag.verdict_note = ("the nominal model agrees with every compared recording within noise, nuisances and "
                             "the model-form tolerance, and leaves no structure in the residual")
        diag.limitations = limitations
        if discover:
            diag.discovery = {"found": False, "note": "no mismatch: the nominal model agrees with every recording "
                                                      "within noise and tolerance and leaves no structure, so there "
                                                      "is nothing to discover"}
        bar.close()
        return _finish(diag, clock, timing, replayer, quick, recs, infos, targets, nominal, compared, outcome)

    # ------------------------------------------------------------------ naming it
    splits = three_splits(infos, ev_nom, compared)
    fit_idx, sel_idx, test_idx = list(splits.fit), list(splits.selection), list(splits.test)
    judge_idx = sel_idx or fit_idx
    held_idx = sorted(sel_idx + test_idx)
    notes = []
    if not sel_idx:
        notes.append("one recording: hypotheses were fitted and judged on it alone (in-sample); nothing could "
                     "be checked on a recording that took no part")
    if not test_idx:
        notes.append("no test split: the set is too small for a third part; the improvement is not confirmed on "
                     "recordings that took no part in any choice")
    diag.splits = SplitNames(tuple(recs[i].name for i in fit_idx), tuple(recs[i].name for i in sel_idx),
                             tuple(recs[i].name for i in test_idx), tuple(notes))
    limitations += notes
    dt = DEFAULT_TIMESTEP_S
    nom_fit = evaluate_values(ctx, nominal, [], [[]], indices=fit_idx, dt=dt)[0]
    nom_judge = evaluate_values(ctx, nominal, [], [[]], indices=judge_idx, dt=dt)[0]
    rng = np.random.default_rng(seed)
    base_fit, judge_base = nom_fit.score, nom_judge
    before_all, before_judge, before_features = ev_nom, nom_judge, features
    prior, stage_log, candidates, chosen = [], [], [], []
    stage_priors = {}      # stage -> the combination it was screened on top of
    final, final_preds, final_eval, final_structure = nominal, preds, ev_nom, structure_nom
    for stage in range(MAX_EFFECTS):
        t_stage = time.perf_counter()
        taken = {h.key for c, _ in chosen for h in c.fit.hypotheses}
        names = {h.name for c, _ in chosen for h in c.fit.hypotheses}
        pool = [h for h in hyps if h.key not in taken and not (set(h.excludes) & names)]
        if candidates:   # a further effect must have helped on its own in the first screen
            helped = {s.hypothesis.key for s in candidates[0][1] if s.gain > 0}
            pool = [h for h in pool if h.key in helped or not h.needs_simulation]
        ctx.progress = bar.phase(f"stage {stage + 1}, screening hypotheses", len(pool), "hypothesis")

        def refining(k, stage=stage):
            ctx.progress = bar.phase(f"stage {stage + 1}, fitting candidates", k, "candidate")

        earlier = {c.new.key: c.fit.values[len(c.fit.hypotheses) - 1 - len(c.new.companions)]
                   for _, _, js in candidates for c in js}
        stage_priors[stage] = prior
        screened, judged = run_stage(ctx, nominal, prior=prior, hyps=pool, fit_idx=fit_idx, judge_idx=judge_idx,
                                     quick=quick, stage=stage, base_fit_score=base_fit, base_judge=judge_base,
                                     dt=dt, rng=rng, earlier=earlier, on_refine=refining)
        ctx.progress = None
        candidates.append((stage, screened, judged))
        accepted = [c for c in judged if c.accepted]
        stage_log.append(round(time.perf_counter() - t_stage, 2))
        if not accepted:
            break
        best = accepted[0]
        alts = [c for c in accepted[1:] if c.gain >= (1.0 - EQUIVALENT_SHARE) * best.gain]
        if n_amb:       # the command-timing nuisance, re-estimated with the model that explains more
            replayer.resolve_jumps(best.fit.spec, dt)
        stage_preds = replayer.predict([best.fit.spec], compared, dt)[0]
        stage_all = evaluate(targets, stage_preds, compared)
        stage_structure = model_structure(targets, stage_all, stage_preds, compared)
        chosen.append((best, {"alternatives": alts, "before_all": before_all, "after_all": stage_all,
                              "after_preds": stage_preds, "after_structure": stage_structure,
                              "before_features": before_features, "before_judge": before_judge, "stage": stage}))
        final, final_preds, final_eval, final_structure = best.fit.spec, stage_preds, stage_all, stage_structure
        if not stage_structure and not mismatch_findings(stage_all, targets):
            break
        prior = list(zip(best.fit.hypotheses, best.fit.values))
        base_fit, judge_base = best.fit.score, best.heldout_eval
        before_all, before_judge = stage_all, best.heldout_eval
        before_features = block_features(targets, stage_all, stage_preds, indices=compared, params=params)
    timing["stages_s"] = stage_log
    final_fit, not_backed, withdrawn = None, [], {}     # withdrawn: (key, stage) -> the rule, in words
    while chosen:
        # the chosen combination refitted on the fit and selection splits together (the values
        # and intervals reported); the test split still takes no part
        last = chosen[-1][0]
        ctx.progress = bar.phase("refitting the chosen model on fit + selection", 1, "fit")
        final_fit, step_err = _final_refit(ctx, nominal, last, sorted(fit_idx + sel_idx), dt, quick)
        ctx.progress.update(1)
        ctx.progress = None
        why = None
        if final_fit is not None:
            null = _null_inside(final_fit, last.new)
            if null is not None:
                # accepted by the selection rule, but the data do not tell its value from no
                # effect once noise, roughness and the model-form allowance are counted
                why = (f"passed the selection rule, but its 95 % interval {null} includes no effect (noise, fit "
                       f"roughness and the model-form allowance counted): not claimed")
                rule = "its interval includes no effect"
            else:
                pooled, single, where = _effect_size(ctx, nominal, final_fit, last.new, compared, dt)
                if pooled < SET_TOLERANCE and single < RECORDING_TOLERANCE:
                    # significant, but smaller than any difference the diagnosis would call a
                    # mismatch: two implementations each within the certified accuracy, or the
                    # rig's measurement chain (model-form error, not physics), can differ as much
                    why = (f"passed the selection rule, but it changes the set by {100 * pooled:.2f} % NRMSE "
                           f"(at most {100 * single:.2f} % on one recording, {where}), less than a mismatch "
                           f"({100 * SET_TOLERANCE:.2f} % over the set, {100 * RECORDING_TOLERANCE:.0f} % on one "
                           f"recording): model-form error can do as much; not claimed")
                    rule = "it changes the set by less than a mismatch"
        if why is None:
            break
        withdrawn[last.new.key, chosen[-1][1]["stage"] + 1] = rule
        not_backed.append(Rejected(last.new.key, last.new.kind, last.new.name, why,
                                   chosen[-1][1]["stage"] + 1,
                                   {h.knob.name: v for h, v in zip(final_fit.hypotheses, final_fit.values)}))
        chosen.pop()
        final_fit = None
        if n_amb:       # the command-timing nuisance as the model now in force reads it
            replayer.resolve_jumps(chosen[-1][0].fit.spec if chosen else nominal, dt)
        if chosen:
            info = chosen[-1][1]
            final, final_preds, final_eval = chosen[-1][0].fit.spec, info["after_preds"], info["after_all"]
            final_structure = info["after_structure"]
        else:
            final, final_preds, final_eval, final_structure = nominal, preds, ev_nom, structure_nom
    if final_fit is not None:
        final = final_fit.spec
        final_preds = replayer.predict([final], compared, dt)[0]
        if any(p is None for p in final_preds):
            final_fit = None
            final, final_preds = chosen[-1][0].fit.spec, chosen[-1][1]["after_preds"]
        else:
            final_eval = evaluate(targets, final_preds, compared)
            final_structure = model_structure(targets, final_eval, final_preds, compared)
            chosen[-1][1]["after_all"] = final_eval
            cons = consistency(ctx, final_fit, indices=compared, dt=dt, model_form=step_err)
            diag.consistency = [_consistency_json(c, recs, infos) for c in cons]
            final_structure = final_structure + [_consistency_structure(c, recs, infos) for c in cons
                                                 if not c.consistent]
    outcome.final, outcome.final_preds, outcome.final_eval = final, final_preds, final_eval
    diag.command_timing = _command_timing(recs, replayer, ambiguous, all_idx)
    outcome.candidates = candidates

    # ------------------------------------------------------------------ verdict
    test_before = ev_nom.subset(test_idx) if test_idx else None
    test_after = final_eval.subset(test_idx) if test_idx else None
    _verdict(diag, chosen, candidates, nom_judge, final_eval, final_structure, structure_nom, targets,
             test_before, test_after, held_idx, test_idx, final_fit, bool(sel_idx), stage_priors)
    if not_backed:
        if not chosen:
            diag.verdict_note = ("no hypothesis of the vocabulary (nor two together) passes the selection rule and "
                                 "is backed by its interval and its size (see rejected); the structure left in the "
                                 "residual is listed in `remaining`")
        diag.rejected = not_backed + [r for r in diag.rejected if (r.hypothesis, r.stage) not in withdrawn]
        for t in diag.hypotheses:
            rule = next((w for (key, stage), w in withdrawn.items()
                         if t["accepted"] and t["hypothesis"].endswith(key) and t["stage"] == stage), None)
            if rule is not None:
                t["why"] += "; not claimed: " + rule
    diag.scores = {"nominal_fit": rounded(nom_fit.score), "nominal_selection": rounded(nom_judge.score)}
    if test_before is not None:
        diag.scores["nominal_test"] = rounded(test_before.score)
        diag.scores["final_test"] = rounded(test_after.score)

    # ------------------------------------------------------------------ beyond the vocabulary
    if discover is not False:       # a mismatch: the verdict is explained or unexplained here
        t_dis = time.perf_counter()
        found = _discovery(diag, ctx, splits, nominal, chosen, hyps, ev_nom, nom_judge, quick, bar,
                           dict(zip(compared, outcome.final_preds)))
        if found is not None:
            outcome.final, outcome.final_preds, outcome.final_eval = found
            if test_idx:
                diag.scores["final_test"] = rounded(found[2].subset(test_idx).score)
        timing["discovery_s"] = round(time.perf_counter() - t_dis, 2)
    t_disc = time.perf_counter()
    fs = float(np.median([inf.sample_rate_hz for inf in infos]))
    sig_med = {sig: float(np.median([tg.noise[sig].sigma_per_sample for tg in targets if sig in tg.noise]))
               for sig in SIGNALS if any(sig in tg.noise for tg in targets)}
    disc = []
    for best, info in chosen:
        for alt in info["alternatives"][: (1 if quick else 2)]:
            replayer.progress = bar.phase(f"simulating experiments to tell {best.key} from {alt.key}",
                                          2 * len(candidate_plan(params, quick)))
            d = discriminate(best.fit.spec, alt.fit.spec, noise_sigma=sig_med, sample_rate_hz=fs, quick=quick,
                             replayer=replayer)
            disc.append({"between": [best.key, alt.key], **d})
    replayer.progress = None
    diag.discriminating_experiment = disc
    timing["discriminate_s"] = round(time.perf_counter() - t_disc, 2)
    if diag.verdict == "unexplained":
        mins = [inf.frequency_hz for inf in infos if inf.periodic]
        sug = {}
        for sig in SIGNALS:
            s = signatures(targets, ev_nom, preds, indices=compared, sig=sig, min_frequency=min(mins) if mins else None)
            if s and s[0]["share"] >= SIGNATURE_MIN_SHARE:
                sug[sig] = s[0]
        diag.suggestion = {
            "note": "data-driven, outside the vocabulary of docs/physics.md section 6: a shape fitted to the "
                    "residual, not a physics claim",
            "by_signal": sug}
    diag.limitations = limitations
    bar.close()
    return _finish(diag, clock, timing, replayer, quick, recs, infos, targets, nominal, compared, outcome,
                   splits=(fit_idx, sel_idx, test_idx))


def _final_refit(ctx, nominal, last, both, dt, quick):
    """The chosen combination refitted on `both` (fit + selection) with intervals, and the
    replay's step error there; (None, errors) when the refit fails to simulate."""
    step_err = step_error(ctx, last.fit.spec, indices=both, dt=dt)
    try:
        final_fit = fit(ctx, nominal, list(last.fit.hypotheses), [list(last.fit.values)], indices=both, dt=dt,
                        max_nfev=10 if quick else 15, model_form=step_err)
    except FloatingPointError:
        return None, step_err
    worst = max(step_err.values(), default=0.0)
    if worst > MODEL_FORM_FLOOR:
        final_fit.notes.append(
            f"the replay's own step error at the fitted values reaches {100 * worst:.2f} % of the signal "
            f"(measured: {1e6 * dt:g} us against {0.5e6 * dt:g} us), above the certified "
            f"{100 * MODEL_FORM_FLOOR:.1f} %: the intervals allow for it")
    return final_fit, step_err


def _effect_size(ctx, nominal, final_fit, hyp, indices, dt) -> tuple[float, float, str]:
    """How much `hyp` (with its companions) changes the compared recordings at the fitted
    values: the difference between the final model's prediction with and without it,
    band-limited as every comparison is (above the band honest implementations differ in
    PWM ripple) and its mean removed (the offset is a nuisance), as an NRMSE: pooled over
    the set per signal (the largest signal's), and the largest single recording's; and
    where that one is."""
    own = {hyp.key} | {c.key for c in hyp.companions}
    keep = [(h, v) for h, v in zip(final_fit.hypotheses, final_fit.values) if h.key not in own]
    without = build_spec(nominal, [h for h, _ in keep], [v for _, v in keep])
    a, b = ctx.replayer.predict([final_fit.spec, without], list(indices), dt)
    return _prediction_difference(ctx.targets, list(indices), a, b)


def _prediction_difference(targets, indices, a, b) -> tuple[float, float, str]:
    """Two models' predictions `a`, `b` (aligned with `indices`) apart, band-limited and
    offset-free as every comparison is: (NRMSE pooled over the set, the largest signal's;
    the largest single recording's; where that one is)."""
    best, where, num, den = 0.0, "", {}, {}
    for i, pa, pb in zip(indices, a, b):
        if pa is None or pb is None:
            return math.inf, math.inf, "a replay failed"
        tg = targets[i]
        for sig in tg.signals:
            d = tg.band.apply(tg.to_grid(np.interp(tg.t, pa.t, getattr(pa, sig))
                                         - np.interp(tg.t, pb.t, getattr(pb, sig))))
            ms = float(np.mean((d - np.mean(d)) ** 2))
            num[sig] = num.get(sig, 0.0) + ms * len(d)
            den[sig] = den.get(sig, 0.0) + tg.rms[sig] ** 2 * len(d)
            size = math.sqrt(ms) / tg.rms[sig] if tg.rms[sig] > 0 else 0.0
            if size > best:
                best, where = size, f"{sig} on {tg.info.label}"
    pooled = max((math.sqrt(num[s] / den[s]) for s in num if den[s] > 0), default=0.0)
    return pooled, best, where


def _null_inside(final_fit, hyp) -> str | None:
    """The interval of `hyp`'s knob in words when it holds the knob's no-effect value (0 for a
    signed or delay knob, the nominal value for a recalibration or a gain), else None."""
    knob = hyp.knob
    if knob.nominal is not None:
        null = knob.nominal
    elif not knob.log and knob.lo <= 0.0 <= knob.hi:
        null = 0.0
    else:
        return None
    j = next((k for k, h in enumerate(final_fit.hypotheses) if h.key == hyp.key), None)
    if j is None or j >= len(final_fit.interval95):
        return None
    lo, hi = final_fit.interval95[j]
    if not (lo <= null <= hi):
        return None
    u = f" {knob.unit}" if knob.unit else ""
    return f"{lo:.4g} .. {hi:.4g}{u} of {knob.name}"


def _vocabulary_parameters(chosen) -> int:
    return len(chosen[-1][0].fit.hypotheses) if chosen else 0


def _discovery(diag, ctx, splits, nominal, chosen, hyps, ev_nom, nom_judge, quick, bar, vocabulary_preds):
    """The discovery stage (docs/physics.md 12, sim/discovery) after the vocabulary's verdict.

    It runs on the nominal model and, when the vocabulary chose effects and the nominal
    run leaves structure (or finds nothing), on the vocabulary's model as fitted on the fit
    split (the selection split took no part in it); the better by its selection score plus
    PENALTY_PER_PARAMETER per fitted parameter (the vocabulary's included) is kept, and an
    accepted vocabulary explanation competes with it by the same figure. A discovered model
    is claimed (`explained`, its entries labelled discovered) only by the engine's own
    rule: accepted on the selection split by the chi-square rule of the vocabulary
    (select.acceptance), better than the nominal and the base model on the test split,
    and then either leaving no structure (structure.model_structure) and no mismatch
    finding, or, explicitly partial (`remaining` listed), removing PARTIAL_SHARE of the
    selection split's excess. Otherwise the verdict stays the vocabulary's and the
    discovered model is listed as a candidate (`discovery.candidate`). Returns the claimed
    model's (spec, predictions on the compared recordings, evaluation), or None."""
    from ..discovery import Budget, discover

    rejected = {r.hypothesis: r.why for r in diag.rejected}
    budget = Budget(refits=3, nfev=8) if quick else Budget()
    n_voc = _vocabulary_parameters(chosen)

    def run(base, n_effects):
        return discover(ctx.replayer, ctx.targets, base, splits, vocabulary=hyps, rejected=rejected, budget=budget,
                        progress=bar, min_share=MIN_SHARE[min(n_effects, len(MIN_SHARE) - 1)])

    def penalised(disc, n_base):
        return disc.chosen.selection_score + PENALTY_PER_PARAMETER * (n_base + disc.chosen.n_params) \
            if disc.found else math.inf

    runs = [(run(nominal, 0), 0)]
    if chosen and (not runs[0][0].found or runs[0][0].remaining):
        runs.append((run(chosen[-1][0].fit.spec, len(chosen)), n_voc))
    disc, n_base = min(runs, key=lambda rn: penalised(*rn))
    on_vocabulary = n_base > 0
    summary = disc.summary()
    summary["cpu_s"] = round(sum(rn.cpu_s for rn, _ in runs), 2)
    summary["rollouts"] = sum(rn.rollouts for rn, _ in runs)
    summary["base"] = ("the vocabulary stage's model as fitted on the fit split (" + chosen[-1][0].key + ")"
                       if on_vocabulary else "the nominal model")
    if len(runs) > 1:
        summary["bases_tried"] = [{"base": "vocabulary model" if n else "nominal", "found": rn.found,
                                   "penalised_selection_score": rounded(penalised(rn, n))} for rn, n in runs]
    diag.discovery = summary
    if not disc.found:
        return None
    entries = disc.discovered()
    if on_vocabulary:
        entries = [replace(e, notes=e.notes + (f"found on top of the vocabulary's {chosen[-1][0].key}",))
                   for e in entries]
    listed = [e.to_json() for e in entries]
    own = penalised(disc, n_base)
    vocabulary_score = chosen[-1][0].heldout_score + PENALTY_PER_PARAMETER * n_voc if chosen else math.inf
    if chosen and not on_vocabulary:
        # a discovered model on the nominal base would *replace* the vocabulary's accepted
        # explanation (named physics) by terms outside it: it must then be better by one more
        # parameter's worth, a prior for the vocabulary (a chamber inflow ~ x' is the bridge's
        # flow gain, i.e. C_d, under another name)
        if vocabulary_score <= own + PENALTY_PER_PARAMETER:
            summary["candidate"] = listed
            summary["note"] = (f"a discovered model on the nominal model is not clearly better than the "
                               f"vocabulary's accepted explanation it would replace (selection score with "
                               f"{PENALTY_PER_PARAMETER} per parameter {own:.3g} vs {vocabulary_score:.3g}; "
                               f"replacing it takes {PENALTY_PER_PARAMETER} more): listed as a candidate, "
                               f"not claimed")
            _law_alternative(diag, ctx, disc, entries, chosen, own, vocabulary_score, vocabulary_preds)
            return None
    if diag.verdict == "explained" and chosen:
        if vocabulary_score <= own:
            summary["candidate"] = listed
            summary["note"] = (f"a discovered model is not better than the vocabulary's accepted explanation "
                               f"(selection score with {PENALTY_PER_PARAMETER} per parameter {own:.3g} vs "
                               f"{vocabulary_score:.3g}): listed as a candidate, not claimed")
            return None
    fin, base_ev = disc.evaluations["final"], disc.evaluations["base"]
    findings = mismatch_findings(fin["all"], ctx.targets)
    structure = list(disc.remaining)
    if splits.test:
        t_nom, t_base, t_fin = ev_nom.subset(splits.test).score, base_ev["test"].score, fin["test"].score
        test_ok = t_fin < min(t_nom, t_base)
        test_words = f"; test split (no part in any choice) score {t_nom:.3g} -> {t_fin:.3g}"
    else:
        test_ok, test_words = True, "; no test split"
    removed = 1.0 - max(fin["selection"].score - 1.0, 0.0) / max(nom_judge.score - 1.0, 1e-12)
    if test_ok and not structure and not findings:
        note = ("with terms discovered outside the vocabulary (labelled discovered) the model leaves no structure "
                "the noise does not explain" + test_words)
    elif test_ok and removed >= PARTIAL_SHARE:
        note = (f"partial: with terms discovered outside the vocabulary (labelled discovered) the model removes "
                f"{100 * removed:.0f} % of the selection split's excess, but {len(structure) or len(findings)} "
                f"structure(s) remain that noise does not explain (see remaining)" + test_words)
    else:
        why = ("it does not improve the test split, which took no part in choosing it" if not test_ok else
               f"it removes only {100 * removed:.0f} % of the selection split's excess")
        summary["candidate"] = listed
        summary["note"] = f"a discovered model passes the selection split, but {why}: listed as a candidate, not claimed"
        if diag.verdict == "unexplained":
            diag.verdict_note += "; " + summary["note"]
        return None
    vocabulary = []
    if on_vocabulary:
        vocabulary = [e for e in (diag.explanation or diag.partial_explanation) if e.kind != "discovered"]
    elif diag.explanation or diag.partial_explanation:
        summary["replaces"] = {"explanation": [e.to_json() for e in diag.explanation or diag.partial_explanation],
                               "why": f"selection score with {PENALTY_PER_PARAMETER} per parameter {own:.3g} "
                                      f"(discovered) vs the vocabulary's"}
    diag.verdict, diag.verdict_note = "explained", note
    diag.explanation, diag.partial_explanation = vocabulary + entries, []
    diag.remaining = structure
    return disc.spec, disc.final_preds, fin["all"]


def _law_alternative(diag, ctx, disc, entries, chosen, own, vocabulary_score, vocabulary_preds):
    """When a law outside the vocabulary explains the set as well as the vocabulary's
    accepted explanation, that explanation is not the whole story: a `remaining` entry
    (kind "law form") says so, and the verdict is explicitly partial.

    "As well": on the selection split, with PENALTY_PER_PARAMETER per fitted parameter on
    both sides, the discovered model's score is not above the vocabulary's (the data do not
    prefer the named term), and the discovered law is not linear in a valve variable (a
    linear term re-weights the linear model that the vocabulary's recalibrations already
    span: a chamber inflow ~ x' is the bridge's flow gain, C_d, under another name). It is
    not claimed: replacing named physics takes one more parameter's worth (`_discovery`).

    A named effect or recalibration is the whole story only if no other law at the place
    it acts fits as well; when one does (a viscous B_r against a quadratic windage, on
    recordings whose speeds are all alike), the recordings cannot tell which law the valve
    follows, and saying only the vocabulary's name would claim what they do not show. The
    two models' difference over the set (band-limited, offset-free) is the entry's size."""
    if diag.verdict != "explained" or not chosen or not entries or own > vocabulary_score:
        return
    if all(e.term_kind == "linear" for e in entries):
        return          # the linear model re-weighted: not another law (see above)
    idx = [i for i in disc.indices if i in vocabulary_preds]
    pos = {i: k for k, i in enumerate(disc.indices)}
    pooled, largest, where = _prediction_difference(ctx.targets, idx, [vocabulary_preds[i] for i in idx],
                                                    [disc.final_preds[pos[i]] for i in idx])
    named = " + ".join(best.key for best, _ in chosen)
    law = "; ".join(f"{e.term} at the {e.port.replace('_', ' ')} ({e.words})" for e in entries)
    words = (f"a law outside the vocabulary, {law} (discovered, not claimed), explains the set as well as "
             f"{named}: selection score {own:.3g} against {vocabulary_score:.3g}, with {PENALTY_PER_PARAMETER} per "
             f"fitted parameter; the two models differ by {pooled:.2%} NRMSE over the set (at most {largest:.2%}, "
             f"{where}), so these recordings do not tell which law the valve follows, and {named} may stand in "
             f"for it")
    labels = tuple(ctx.targets[i].info.label for i in idx)
    names = tuple(ctx.targets[i].info.name for i in idx)
    diag.remaining = list(diag.remaining) + [Structure("theta+x", "law form", names, labels, (math.nan, math.nan),
                                                       words, float(pooled), 0.0, 0.0,
                                                       tuple({"term": e.term, "port": e.port, "params":
                                                              {k: rounded(v) for k, v in e.params.items()}}
                                                             for e in entries))]
    note = diag.verdict_note
    diag.verdict_note = ("" if note.startswith("partial") else "partial: ") + note + (
        "; but a law outside the vocabulary fits as well (see remaining, kind 'law form')")
    diag.discovery["as_good_as_vocabulary"] = True      # the stage's summary, set by _discovery


def _command_timing(recs, replayer, ambiguous, indices) -> dict:
    """The command-timing nuisance as the final model read it (replay.RecordedCommand)."""
    return {recs[i].name: {"ambiguous_jumps_s": [rounded(float(recs[i].t[j] - recs[i].t[0])) for j in ambiguous[i]],
                           "controller_read": ["new value" if e else "old value" for e in replayer.jumps[i][1]]}
            for i in indices if ambiguous[i]}


def _limitations(infos, compared, targets) -> list[str]:
    out = []
    kinds = {inf.kind for i, inf in enumerate(infos) if i in compared}
    if compared and not any(infos[i].periodic for i in compared):
        out.append("no periodic recording (sine dwell or multisine): the first-harmonic gain and phase cannot be "
                   "tested")
    sources = {tg.noise[sig].source for tg in targets for sig in tg.signals}
    if any(s.startswith("assumed white") for s in sources):
        out.append("on some recordings the noise could not be separated from the model's misfit (no period "
                   "average, rest or other recording to borrow from): it was assumed white at its level above the "
                   "valve's response, so coloured noise there is not accounted for")
    if not any(inf.experiment == "valve" for inf in infos):
        out.append("no valve-rig recording (spool rotation imposed): the pilot stage is seen only through the "
                   "stepper")
    dwells = {round(infos[i].amplitude_frac, 2) for i in compared
              if infos[i].periodic and infos[i].amplitude_frac is not None}
    if len(dwells) == 1:
        out.append("periodic recordings at one amplitude only: how the response depends on amplitude is not "
                   "tested, so a term that grows with speed or stroke differently from the one named (quadratic "
                   "instead of viscous damping, say) could not be told apart from it; dwells at several "
                   "amplitudes would")
    del kinds
    return out


def _describe_common(diag, targets, nominal, source, mode, preds, indices):
    sig_noise = {}
    for sig in SIGNALS:
        vals = [tg.noise[sig] for tg in targets if sig in tg.noise]
        if vals:
            sig_noise[sig] = {"sigma_per_sample_median": rounded(float(np.median([v.sigma_per_sample for v in vals]))),
                              "sigma_in_band_median": rounded(float(np.median(
                                  [math.sqrt(tg.noise_ms(sig)) for tg in targets if sig in tg.noise])))}
    diag.noise = {"method": "noise spectrum per recording and signal from the residual no model can explain "
                            "(period average of dwells, rest stretches; borrowed from the set, or assumed white, "
                            "where neither exists); every test weighs each frequency by its own noise density",
                  "by_signal": sig_noise}
    diag.thresholds = {"band_hz": [0.0, rounded(targets[0].band.cutoff_hz)], "model_form_floor": MODEL_FORM_FLOOR,
                       "set_tolerance": SET_TOLERANCE, "recording_tolerance": RECORDING_TOLERANCE,
                       "z_significant": Z_SIGNIFICANT, "structure_z": STRUCTURE_Z,
                       "penalty_per_parameter": PENALTY_PER_PARAMETER, "min_share": list(MIN_SHARE),
                       "partial_share": PARTIAL_SHARE}
    diag.nominal = {"params_from": source, "effects": [e.to_dict() for e in nominal.all_effects()],
                    "controller_mode": mode,
                    "slips": {targets[i].info.name: p.slips for i, p in zip(indices, preds) if p.slips}}


def _finish(diag, clock, timing, replayer, quick, recs, infos, targets, nominal, compared, outcome, splits=None):
    split_of = {}
    if splits:
        for name, idx in zip(("fit", "selection", "test"), splits):
            for i in idx:
                split_of[i] = name
    nom = outcome.nominal_eval if outcome else None
    fin = outcome.final_eval if outcome else None
    rows = []
    for i, inf in enumerate(infos):
        tg = targets[i]
        rows.append(RecordingSummary(
            inf.name, inf.label, inf.kind, inf.experiment, inf.amplitude_frac, inf.frequency_hz, inf.lines_hz,
            inf.sample_rate_hz, inf.uniform, split_of.get(i), tuple(tg.signals),
            {sig: nom.blocks[i, sig].excess.nrmse for sig in tg.signals if nom and (i, sig) in nom.blocks},
            {sig: fin.blocks[i, sig].excess.nrmse for sig in tg.signals if fin and (i, sig) in fin.blocks}))
    diag.recordings = rows
    timing["wall_s"] = round(time.perf_counter() - clock, 2)
    timing["rollouts"] = replayer.rollouts
    timing["simulated_steps"] = replayer.steps
    timing["failed_rollouts"] = replayer.failures
    timing["screen_dt_s"] = SCREEN_TIMESTEP_S
    timing["fit_dt_s"] = DEFAULT_TIMESTEP_S
    timing["quick"] = quick
    diag.timing = timing
    if outcome is None:
        outcome = Outcome(diag, recs, infos, targets, nominal, nominal, compared)
    return outcome


# ------------------------------------------------------------------ verdict
def _entry_params(fit_res, keys):
    params, interval, ident, stat = {}, {}, {}, {}
    n = len(fit_res.hypotheses)
    none = ((math.nan, math.nan),) * n
    for h, v, iv, st, ok in zip(fit_res.hypotheses, fit_res.values, fit_res.interval95 or none,
                                fit_res.interval95_statistical or none, fit_res.identifiable or (False,) * n):
        if h.key in keys:
            params[h.knob.name] = v
            interval[h.knob.name] = (iv[0], iv[1])
            stat[h.knob.name] = (st[0], st[1])
            ident[h.knob.name] = bool(ok)
    return params, interval, ident, stat


def _evidence(before_all, after_all, targets, features):
    feats = {(f.index, f.signal): f for f in features}
    gains = []
    for key, b in before_all.blocks.items():
        a = after_all.blocks.get(key)
        if a is None:
            continue
        gains.append((b.excess.excess_nrmse**2 - a.excess.excess_nrmse**2, key, b, a))
    for key, b in before_all.hf.items():
        a = after_all.hf.get(key)
        if a is not None:
            gains.append((b.excess_nrmse**2 - a.excess_nrmse**2, ("hf",) + key, b, a))
    gains.sort(key=lambda g: -g[0])
    parts = []
    for g, key, b, a in [x for x in gains if x[1][0] == "hf"][:2]:
        if g > 0 and b.excess_nrmse > RECORDING_TOLERANCE:
            _, i, sig = key
            parts.append(f"{sig} above {targets[i].band.cutoff_hz:g} Hz on {targets[i].info.label}: power the nominal "
                         f"model lacks {100 * b.excess_nrmse:.1f} % -> {100 * a.excess_nrmse:.1f} % of the signal RMS")
    gains = [x for x in gains if x[1][0] != "hf"]
    for g, (i, sig), b, a in gains[:3]:
        if g <= 0:
            continue
        f = feats.get((i, sig))
        where = ""
        if f is not None:
            if f.region_shares:
                k = max(f.region_shares, key=f.region_shares.get)
                if f.kind != "sine" or f.region_shares[k] >= 0.33 * 1.3:
                    where = f"; the residual sat at {k} ({100 * f.region_shares[k]:.0f} %)"
            if f.harmonic_shares:
                k2 = max(f.harmonic_shares, key=f.harmonic_shares.get)
                where += f", mostly {k2}"
        parts.append(f"{sig} on {targets[i].info.label}: NRMSE {100 * b.excess.nrmse:.2f} % -> "
                     f"{100 * a.excess.nrmse:.2f} % (noise {100 * b.excess.noise_nrmse:.2f} %){where}")
    return "; ".join(parts)


def _combined(ev) -> float | None:
    return ev.combined_nrmse() if ev is not None and ev.blocks else None


def _set_excess(findings, structure, ev, targets) -> list:
    """`excess` entries for a mismatch finding over the whole set that no entry of
    `structure` places (a residual above the set's tolerance spread so thin that no
    recording, band, harmonic or stretch of time exceeds its own): a finding is never
    left without its place in `remaining` (structure.model_structure does this for a
    single recording's)."""
    placed = {s.signal for s in structure}
    idx = sorted({i for i, _ in ev.blocks})
    names = tuple(targets[i].info.name for i in idx)
    labels = tuple(targets[i].info.label for i in idx)
    out = []
    for f in findings:
        sig = f["signal"]
        if f["scope"] != "whole set" or sig in placed:
            continue
        placed.add(sig)
        where = "above the comparison band" if f.get("band") else "in the comparison band"
        noise = f.get("noise_nrmse")
        against = f" against {noise:.2%} of noise" if noise is not None else ""
        words = (f"{sig}: residual {where} above noise and the set's tolerance ({f['tolerance']:.2%}) pooled over "
                 f"the set, {f['excess_nrmse']:.2%} excess NRMSE{against}, though no single recording, band, "
                 f"harmonic or stretch of time stands out")
        cutoff = targets[idx[0]].band.cutoff_hz if idx else math.nan
        out.append(Structure(sig, "excess", names, labels, (0.0, cutoff), words, float(f["excess_nrmse"]),
                             float(noise or 0.0), float(f.get("z") or 0.0)))
    return out


def _consistency_json(c, recs, infos) -> dict:
    return {"parameter": c.knob.name, "unit": c.knob.unit, "q": rounded(c.q), "dof": c.dof, "p": rounded(c.p),
            "consistent": c.consistent,
            "estimates": [{"recording": recs[i].name, "label": infos[i].label, "value": rounded(v),
                           "half_width_z": rounded(h)} for i, v, h in c.estimates]}


def _consistency_structure(c, recs, infos) -> Structure:
    """A `remaining` entry: the recordings disagree on a fitted value (fit.consistency)."""
    from scipy.stats import norm

    est = sorted(c.estimates, key=lambda e: e[1])
    lo, hi = est[0], est[-1]
    u = f" {c.knob.unit}" if c.knob.unit else ""
    words = (f"the fitted {c.knob.name} is not one value across the recordings: {lo[1]:.4g}{u} on "
             f"{infos[lo[0]].label} ({recs[lo[0]].name}) to {hi[1]:.4g}{u} on {infos[hi[0]].label} "
             f"({recs[hi[0]].name}); heterogeneity chi-square {c.q:.3g} on {c.dof} degrees of freedom "
             f"(p = {c.p:.2g}) beyond noise, model-form allowance and the fit's roughness: the named term stands "
             f"in for one that depends on amplitude, speed or band differently")
    z = float(norm.isf(max(c.p, 1e-300))) if c.p > 0 else 38.0
    spread = (hi[1] / lo[1] - 1.0) if c.knob.log and lo[1] > 0 else abs(hi[1] - lo[1])
    return Structure("theta+x", "parameter consistency", tuple(recs[i].name for i, _, _ in c.estimates),
                     tuple(infos[i].label for i, _, _ in c.estimates), (math.nan, math.nan), words,
                     float(spread), 0.0, min(z, 38.0),
                     tuple({"recording": recs[i].name, "value": rounded(v), "half_width_z": rounded(h)}
                           for i, v, h in c.estimates))


def _cannot_produce(structure, keys) -> str:
    """What a chosen sensor hypothesis cannot produce, for the remaining entries' words."""
    out = []
    if structure.kind == "line":
        text = structure.signature
        sig = structure.signal
        if f"sensor_delay[{sig}]" in keys and "gain" in text and "gain within noise" not in text:
            out.append(f"sensor_delay[{sig}] changes no gain")
        if f"sensor_gain[{sig}]" in keys and "phase" in text and "phase within noise" not in text:
            out.append(f"sensor_gain[{sig}] adds no phase")
    return ("; not produced by the chosen model: " + ", ".join(out)) if out else ""


def _verdict(diag, chosen, candidates, nom_judge, final_eval, final_structure, structure_nom, targets,
             test_before, test_after, held_idx, test_idx, final_fit=None, sel_idx_reported=True, stage_priors=None):
    stage_priors = stage_priors or {}
    chosen_keys = {h.key for c, _ in chosen for h in c.fit.hypotheses}
    alt_keys = {a.new.key for _, info in chosen for a in info["alternatives"]}
    rejected = []
    for stage, screened, judged in candidates:
        # the stage before, as it was when this stage ran (it may since have been withdrawn)
        prior = [h.key for h, _ in stage_priors.get(stage, ())]
        on_top = " (as a further effect, on top of " + " + ".join(prior) + ")" if prior else ""
        judged_keys = set()
        for c in judged:
            new = c.new
            judged_keys.add(new.key)
            if new.key in chosen_keys or new.key in alt_keys:
                continue
            why = c.why if not c.accepted else (
                f"helps (selection score {c.heldout_base:.3g} -> {c.heldout_score:.3g}) but less than the chosen one")
            rejected.append(Rejected(new.key, new.kind, new.name, why + on_top, stage + 1,
                                     {hh.knob.name: v for hh, v in zip(c.fit.hypotheses, c.fit.values)}))
        for s in screened:
            h = s.hypothesis
            if h.key in judged_keys or h.key in chosen_keys or h.key in alt_keys:
                continue
            if s.best_score >= s.baseline:
                why = (f"no value on its screening grid improves the fit split "
                       f"(score {s.baseline:.3g}, best {s.best_score:.3g} at {h.knob.name} = {s.best_value:.3g} "
                       f"{h.knob.unit})")
            else:
                why = (f"screening: best {h.knob.name} = {s.best_value:.3g} {h.knob.unit} lowers the fit-split "
                       f"score only {s.baseline:.3g} -> {s.best_score:.3g}, not among the most promising")
            rejected.append(Rejected(h.key, h.kind, h.name, why + on_top, stage + 1))
    diag.rejected = rejected
    table = []
    for stage, _screened, judged in candidates:
        for c in judged:
            table.append({"stage": stage + 1, "hypothesis": c.key,
                          "params": {h.knob.name: rounded(v) for h, v in zip(c.fit.hypotheses, c.fit.values)},
                          "fit_score": rounded(c.fit.score), "selection_score": rounded(c.heldout_score),
                          "selection_score_before": rounded(c.heldout_base), "accepted": c.accepted, "why": c.why})
    diag.hypotheses = table
    if not chosen:
        diag.verdict = "unexplained"
        diag.remaining = list(structure_nom)
        diag.verdict_note = ("no hypothesis of the vocabulary (nor two together) passes the selection rule; "
                             "the structure left in the residual is listed in `remaining`")
        return
    last, _ = chosen[-1]
    reported = final_fit if final_fit is not None else last.fit
    excess0 = max(nom_judge.score - 1.0, 1e-12)
    excess1 = max(last.heldout_score - 1.0, 0.0)
    removed = 1.0 - excess1 / excess0
    final_findings = mismatch_findings(final_eval, targets)
    test_ok = test_before is None or test_after.score < test_before.score
    test_words = "" if test_before is None else (
        f"; test split (no part in any choice) score {test_before.score:.3g} -> {test_after.score:.3g}")
    keys = {c.new.key for c, _ in chosen}
    remaining_list = list(final_structure) + _set_excess(final_findings, final_structure, final_eval, targets)
    for k, s in enumerate(remaining_list):
        extra = _cannot_produce(s, keys)
        if extra:
            remaining_list[k] = replace(s, signature=s.signature + extra)
    if not final_structure and not final_findings and test_ok:
        verdict = "explained"
        note = "the final model leaves no structure the noise does not explain" + test_words
    elif not test_ok:
        verdict = "unexplained"
        note = ("the chosen model improves the recordings it was chosen on but not the test split, which took no "
                "part in choosing it: not claimed" + test_words)
    elif removed >= PARTIAL_SHARE:
        verdict = "explained"
        note = (f"partial: the chosen model removes {100 * removed:.0f} % of the selection split's excess, but "
                f"{len(remaining_list)} structure(s) remain that noise does not explain (see remaining)"
                + test_words)
    else:
        verdict = "unexplained"
        note = (f"the best combination removes only {100 * removed:.0f} % of the selection split's excess; "
                f"a real mismatch remains" + test_words)
    diag.verdict, diag.verdict_note, diag.remaining = verdict, note, remaining_list
    entries = []
    for best, info in chosen:
        new = best.new
        own = {new.key} | {c.key for c in new.companions}
        params, interval, ident, stat = _entry_params(reported, own)
        before_all, after_all = info["before_all"], info["after_all"]
        held_b = _combined(before_all.subset(held_idx)) if held_idx else None
        held_a = _combined(after_all.subset(held_idx)) if held_idx else None
        test_b = _combined(before_all.subset(test_idx)) if test_idx else None
        test_a = _combined(after_all.subset(test_idx)) if test_idx else None
        figures = FitFigures(before_all.combined_nrmse(), after_all.combined_nrmse(), held_b, held_a, test_b, test_a,
                             before_all.nrmse(), after_all.nrmse(), best.heldout_base, best.heldout_score)
        alts = tuple({"hypothesis": a.key,
                      "params": {h.knob.name: rounded(v) for h, v in zip(a.fit.hypotheses, a.fit.values)},
                      "selection_score": rounded(a.heldout_score),
                      "note": "all values refitted under this alternative: the chosen entry's values are "
                              "conditional on the chosen combination"} for a in info["alternatives"])
        notes = tuple(n for n in reported.notes if any(k in n for k in params) or "step error" in n)
        if final_fit is not None and sel_idx_reported:
            notes += ("values and intervals refitted on the fit and selection splits together",)
        elif final_fit is None:
            notes += ("the final refit failed to simulate: values from the fit split, without an interval",)
        evidence = _evidence(before_all, after_all, targets, info["before_features"])
        if new.kind == "recalibration":
            entries.append(Explanation("recalibration", new.name, new.key, params, interval, stat, ident, evidence,
                                       figures, notes, alts, nominal=new.knob.nominal))
            continue
        merged = next((k for k, e in enumerate(entries) if e.kind == "effect" and e.name == new.name), None)
        entry = Explanation("effect", new.name, new.key, params, interval, stat, ident, evidence, figures, notes, alts)
        if merged is not None:          # sensor effect on the other signal: one entry per effect
            e = entries[merged]
            entries[merged] = Explanation("effect", e.name, e.hypothesis + " + " + new.key,
                                          {**e.params, **params}, {**e.interval95, **interval},
                                          {**e.interval95_statistical, **stat}, {**e.identifiable, **ident},
                                          e.evidence + "; " + evidence, figures, e.notes + notes,
                                          e.equally_good + alts)
        else:
            entries.append(entry)
    if verdict == "explained":
        diag.explanation = entries
    else:
        diag.partial_explanation = entries
