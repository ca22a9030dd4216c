"""How the diagnosis calls the discovery stage (one call from diagnosis/engine.py).

The base is the nominal model and, when the vocabulary stage chose effects (a
claim or a partial explanation) and the discovery on the nominal model leaves a
mismatch, also the vocabulary's final model; the better by the penalised
held-out score is kept, and an accepted vocabulary explanation competes with it. Today's engine has a fit /
held-out split; the held-out recordings are divided into a selection split
(they choose between discovered candidates) and a test split (they only
report), alternately down the base model's residual energy so that both are
alike in what they can show. The test recordings took part in the vocabulary
stage's choice (as its held-out split), never in the discovery's; the report
says so. A rebuilt engine with its own fit / selection / test split passes
those instead.

The verdict follows the engine's own acceptance: with the discovered terms
the model must pass the mismatch test on every recording (or remove 90 % of
the held-out excess with what remains under twice the set tolerance) for
`explained`; the discovered entries are labelled `"discovered": true`.
Otherwise the verdict stays `unexplained` and the discovered model is listed
as a candidate.
"""
from __future__ import annotations

import math

from ..diagnosis.noise import SET_TOLERANCE
from ..diagnosis.select import PENALTY_PER_PARAMETER
from ..model import DEFAULT_TIMESTEP_S
from .replay import DiscoveryReplayer
from .stage import Budget, Splits, discover

EXPLAINED_SHARE = 0.9       # as diagnosis/engine.py


def split_heldout(ev, held_idx, experiments=None) -> tuple[list, list]:
    """(selection, test): the held-out recordings of each experiment ranked by the base
    residual's excess energy and dealt alternately, selection first (a lone recording of
    an experiment goes to the selection)."""
    energy = {i: 0.0 for i in held_idx}
    for (i, _sig), b in ev.blocks.items():
        if i in energy:
            energy[i] += b.excess.excess_nrmse ** 2
    groups: dict = {}
    for i in held_idx:
        groups.setdefault(experiments[i] if experiments else "", []).append(i)
    selection, test = [], []
    for members in groups.values():
        ranked = sorted(members, key=lambda i: -energy[i])
        selection += ranked[::2]
        test += ranked[1::2]
    return sorted(selection), sorted(test)


def _vocabulary_parameters(result) -> list:
    out = []
    for e in result.get("explanation", []) + result.get("partial_explanation", []) + result.get("recalibration", []):
        out += list(e.get("params", {}))
    return out


def _cpu_s() -> float:
    """CPU seconds of the process, MuJoCo's rollout threads included."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _selection_score(replayer, targets, spec, splits) -> float:
    """A model's score on the selection split, at the time shift fitted on the fit split."""
    from ..diagnosis.fit import Context, evaluate_values

    ctx = Context(replayer, targets)
    fit_ev = evaluate_values(ctx, spec, [], [[]], splits.fit, DEFAULT_TIMESTEP_S)[0]
    return evaluate_values(ctx, spec, [], [[]], splits.selection, DEFAULT_TIMESTEP_S, shift=fit_ev.shift)[0].score


def _penalised(disc, n_vocabulary) -> float:
    """Held-out (selection) score of a discovery's final model, plus the complexity
    penalty of all its fitted parameters (vocabulary ones included)."""
    if not disc.found:
        return math.inf
    ev = disc.evaluations["final"]["selection"]
    return ev.score + PENALTY_PER_PARAMETER * (n_vocabulary + disc.chosen.n_params)


def run_discovery(result, replayer, targets, nominal, final, final_preds, final_eval, fit_idx, held_idx, hyps,
                  nom_held, quick, progress):
    """Run the stage on the nominal model and, when the vocabulary stage chose effects, on
    its final model too (a partial vocabulary explanation may have absorbed part of what
    is missing, or be part of the truth); the better by the penalised held-out score is
    folded into `result`. Returns the (possibly new) final model, predictions and evaluation."""
    from ..diagnosis.engine import mismatch_findings

    cpu0 = _cpu_s()
    selection, test = split_heldout(final_eval, held_idx, [tg.info.experiment for tg in targets])
    rejected = {r["hypothesis"]: r["why"] for r in result.get("rejected", [])}
    budget = Budget(refits=3, nfev=8) if quick else Budget()
    splits = Splits(list(fit_idx), selection, test)
    n_vocabulary = len(_vocabulary_parameters(result))

    def run(base):
        return discover(replayer, targets, base, splits, vocabulary=hyps, rejected=rejected, budget=budget,
                        progress=progress)

    runs = [(run(nominal), 0)]
    # on the vocabulary's model too, unless the nominal one's discovery already leaves nothing
    if final != nominal and (not runs[0][0].found or runs[0][0].remaining):
        runs.append((run(final), n_vocabulary))
    disc, n_base = min(runs, key=lambda rn: _penalised(*rn))
    for rn, _ in runs:      # the engine's rollout count includes the discovery's
        replayer.rollouts += rn.rollouts
        replayer.steps += rn.steps
    summary = disc.summary()
    summary["cpu_s"] = round(_cpu_s() - cpu0, 2)
    summary["base"] = ("the nominal model" if disc.base.base() == nominal else
                       "the vocabulary stage's model (" + ", ".join(_vocabulary_parameters(result)) + ")")
    if len(runs) > 1:
        summary["bases_tried"] = [{"base": "nominal" if rn.base.base() == nominal else "vocabulary model",
                                   "found": rn.found, "penalised_heldout_score": _penalised(rn, n)}
                                  for rn, n in runs]
    if disc.found and result["verdict"] == "explained" and final != nominal:
        # the vocabulary's accepted explanation competes on the same held-out recordings
        own = next((rn for rn, _ in runs if rn.base.base() == final), None)
        vocabulary_score = (own.evaluations["base"]["selection"].score if own is not None else
                            _selection_score(replayer, targets, final, splits)) + PENALTY_PER_PARAMETER * n_vocabulary
        if vocabulary_score <= _penalised(disc, n_base):
            summary["candidate"] = disc.entries()
            summary["note"] = (f"a discovered model is not better than the vocabulary's accepted explanation "
                               f"(penalised held-out score {_penalised(disc, n_base):.3g} vs {vocabulary_score:.3g}): "
                               f"listed as a candidate")
            return final, final_preds, final_eval
        summary["replaces"] = {"explanation": result.get("explanation", []),
                               "why": f"penalised held-out score {vocabulary_score:.3g} (vocabulary) vs "
                                      f"{_penalised(disc, n_base):.3g} (discovered)"}
    on_nominal = disc.base.base() == nominal
    summary["splits_note"] = ("selection and test are the vocabulary stage's held-out recordings, divided; the "
                              "test recordings took no part in choosing the discovered terms")
    result["discovery"] = summary
    if not disc.found:
        return final, final_preds, final_eval
    entries = disc.entries()
    after = disc.evaluations["final"]["all"]
    every = sorted(set(fit_idx) | set(held_idx))
    preds = DiscoveryReplayer.wrap(replayer).predict([disc.spec], every, DEFAULT_TIMESTEP_S)[0]
    findings = mismatch_findings(after, targets)
    held = disc.evaluations["final"]
    held_scores = [held[k].score for k in ("selection", "test") if held[k] is not None]
    excess0 = max(nom_held.score - 1.0, 1e-12)
    excess1 = max(max(held_scores) - 1.0, 0.0) if held_scores else math.inf
    removed = 1.0 - excess1 / excess0
    small = all(v <= 2 * SET_TOLERANCE for v in after.excess_nrmse().values())
    vocabulary = [] if on_nominal else (result.get("explanation") or result.get("partial_explanation", []))
    if not findings or (removed >= EXPLAINED_SHARE and small):
        if on_nominal:      # the discovered terms replace what the vocabulary offered
            result["recalibrated"] = {}
            result.pop("recalibration", None)
        result["verdict"] = "explained"
        result["explanation"] = vocabulary + entries
        result.pop("partial_explanation", None)
        result.pop("suggestion", None)
        result["remaining"] = findings
        result["verdict_note"] = (
            ("the final model, with terms discovered outside the vocabulary (labelled discovered), agrees with "
             "every recording within noise and tolerance") if not findings else
            (f"with the discovered terms {100 * removed:.0f} % of the held-out excess is removed; what remains "
             f"({', '.join(f'{k} {100 * v:.2f} %' for k, v in after.excess_nrmse().items())}) is under twice the "
             f"set tolerance"))
    else:   # the verdict stays the vocabulary's; the discovered model is a candidate
        summary["candidate"] = entries
        summary["note"] = (f"a discovered model improves the held-out recordings ({100 * removed:.0f} % of the "
                           f"excess removed) but a real mismatch remains with it ({len(findings)} finding(s)): "
                           f"listed as a candidate, not claimed")
        if result["verdict"] == "unexplained":
            result["verdict_note"] = result.get("verdict_note", "") + "; " + summary["note"]
        return final, final_preds, final_eval
    return disc.spec, preds, after
