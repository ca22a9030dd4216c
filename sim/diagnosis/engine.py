"""The diagnosis of one recording set, start to finish.

1. Replay every recording on the nominal model (the sidecars' parameters, or
   --params), with its own command, at the certified 25 us step.
2. Estimate the noise from the data (noise.py), fit the nuisance time shift,
   and test whether the band-limited residual exceeds noise plus the
   model-form tolerance, per signal over the set and per recording. If not:
   `no_mismatch`.
3. Locate the residual (localize.py).
4. Name it: screen, fit and judge every hypothesis on a fit / held-out split,
   forward selection up to two (select.py); intervals (fit.py); the experiment
   that would separate equally good explanations (discriminate.py).
5. Verdict: `explained` when the final model passes the mismatch test on all
   recordings, or removes at least 90 % of the held-out excess with what
   remains under twice the set tolerance; else `unexplained`, with the
   residual's signature and, clearly marked, data-driven suggestions.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import Valve2dError
from ..model import DEFAULT_TIMESTEP_S
from ..parameters import load_parameter_file
from ..recording import effects_of, read_recording_set
from .describe import describe
from .discriminate import discriminate
from .fit import Context, evaluate_values
from .hypotheses import vocabulary
from .localize import block_features, high_band_located, located
from .noise import MAX_SHIFT_SAMPLES, MODEL_FORM_FLOOR, RECORDING_TOLERANCE, SET_TOLERANCE, Z_SIGNIFICANT
from .replay import SCREEN_TIMESTEP_S, Replayer, Spec, split_effects
from .residuals import SIGNALS, estimate_noise, evaluate, make_targets
from .select import EQUIVALENT_SHARE, MAX_EFFECTS, MIN_SHARE, PENALTY_PER_PARAMETER, run_stage, split
from .signatures import MIN_SHARE as SIGNATURE_MIN_SHARE
from .signatures import signatures

EXPLAINED_SHARE = 0.9      # of the held-out excess score, when the rest is < 2 x SET_TOLERANCE


@dataclass
class Outcome:
    """Everything the report needs; `result` is the JSON of docs/recordings.md."""

    result: dict
    recordings: list
    infos: list
    targets: list
    nominal: Spec
    final: Spec
    nominal_eval: object
    final_eval: object
    nominal_preds: list
    final_preds: list
    features: list
    candidates: list = field(default_factory=list)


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
            out.append({"scope": "whole set", "signal": sig, "excess_nrmse": round(p.excess_nrmse, 5),
                        "noise_nrmse": round(p.noise_nrmse, 5), "tolerance": SET_TOLERANCE})
    for (i, sig), b in ev.blocks.items():
        if b.excess.exceeds(RECORDING_TOLERANCE):
            out.append({"scope": targets[i].info.name, "signal": sig,
                        "excess_nrmse": round(b.excess.excess_nrmse, 5),
                        "noise_nrmse": round(b.excess.noise_nrmse, 5), "tolerance": RECORDING_TOLERANCE})
    for sig in SIGNALS:
        hfs = [b for (i, s), b in ev.hf.items() if s == sig]
        ref = sum(b.reference_ms for b in hfs)
        extra = sum(b.extra_power for b in hfs)
        if ref > 0 and math.sqrt(extra / ref) > SET_TOLERANCE:
            out.append({"scope": "whole set", "signal": sig, "band": "above the comparison band",
                        "excess_nrmse": round(math.sqrt(extra / ref), 5), "tolerance": SET_TOLERANCE})
    for (i, sig), b in ev.hf.items():
        if b.excess_nrmse > RECORDING_TOLERANCE:
            out.append({"scope": targets[i].info.name, "signal": sig, "band": "above the comparison band",
                        "excess_nrmse": round(b.excess_nrmse, 5), "tolerance": RECORDING_TOLERANCE})
    return out


def _r(v, n=5):
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(f"{v:.{n}g}")


def _nrmse_dict(ev):
    return {k: _r(v) for k, v in ev.nrmse().items()}


def _raw_nrmse(recs, targets, preds):
    out = {}
    for sig in SIGNALS:
        num = den = 0.0
        for tg, pred in zip(targets, preds):
            if sig not in tg.signals:
                continue
            y = np.interp(tg.t, pred.t, getattr(pred, sig))
            num += float(np.sum((tg.recorded[sig] - y) ** 2))
            den += float(np.sum(tg.recorded[sig] ** 2))
        if den > 0:
            out[sig] = _r(math.sqrt(num / den))
    return out


def _progress(enabled: bool, total: int):
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="valve2d diagnose", disable=not enabled, file=sys.stderr,
                leave=False, dynamic_ncols=True)


def _grow(bar, more: int):
    if bar is not None and not bar.disable:
        bar.total = bar.n + more
        bar.refresh()


def diagnose(directory, params_file=None, seed: int = 0, quick: bool = False, progress: bool = True,
             discover: bool | None = None) -> Outcome:
    """Diagnose the recording set in `directory` (see the module docstring). `discover`
    (docs/physics.md 12): None runs the discovery stage when a real mismatch remains after
    the vocabulary, True also when the vocabulary explains the set, False never."""
    clock = time.perf_counter()
    timing = {}
    recs = read_recording_set(directory)
    params = recs[0].params
    source = "sidecars"
    if params_file:
        params = load_parameter_file(params_file, base=params)
        source = str(params_file)
    nominal_effects = _common(recs, "the effects their sidecars list", lambda r: effects_of(r))
    mode = _common(recs, "controller_mode", lambda r: r.sidecar.get("controller_mode", "pwm"))
    physics, sensor = split_effects(nominal_effects)
    nominal = Spec(params, physics, mode=mode, **sensor)
    infos = [describe(r, params.full_stroke) for r in recs]
    targets = make_targets(recs, infos, params.T)
    n = len(recs)
    hyps = vocabulary(params, quick)
    n_sim = sum(h.needs_simulation for h in hyps)
    grid_n = len(hyps[0].knob.grid)
    bar = _progress(progress, n)
    replayer = Replayer(recs, progress=bar)
    ctx = Context(replayer, targets, bar)
    all_idx = list(range(n))

    preds = replayer.predict([nominal], all_idx, DEFAULT_TIMESTEP_S)[0]
    for i, p in enumerate(preds):
        if p is None:
            raise Valve2dError(f"{recs[i].path}: the nominal model cannot be simulated on this recording "
                               f"(numerically unstable with these parameters)")
    estimate_noise(targets, preds, all_idx, params.T)
    ev_nom = evaluate(targets, preds, all_idx)
    findings = mismatch_findings(ev_nom, targets)
    features = block_features(targets, ev_nom, preds, all_idx, params)
    flagged = {f["signal"] for f in findings if not f.get("band")}
    loc, overview = located([f for f in features if f.significant and f.signal in flagged]) if findings else ([], {})
    if any(f.get("band") for f in findings):
        loc = high_band_located(ev_nom, targets) + loc
    timing["nominal_s"] = time.perf_counter() - clock

    sig_med = {sig: float(np.median([tg.sigma[sig] for tg in targets if sig in tg.sigma]))
               for sig in SIGNALS if any(sig in tg.sigma for tg in targets)}
    result = {
        "verdict": "no_mismatch",
        "mismatch": {
            "nrmse": _nrmse_dict(ev_nom),
            "located": loc,
            "excess_nrmse": {k: _r(v) for k, v in ev_nom.excess_nrmse().items()},
            "nrmse_raw": _raw_nrmse(recs, targets, preds),
            "findings": findings,
            "overview": overview,
        },
        "explanation": [],
        "recalibrated": {},
        "rejected": [],
    }
    final, final_preds, final_eval = nominal, preds, ev_nom
    candidates, chosen = [], []
    if findings:
        fit_idx, held_idx = split(infos)
        dt = DEFAULT_TIMESTEP_S
        nom_fit = evaluate_values(ctx, nominal, [], [[]], fit_idx, dt)[0]
        nom_held = evaluate_values(ctx, nominal, [], [[]], held_idx, dt, shift=nom_fit.shift)[0]
        rng = np.random.default_rng(seed)
        base_fit, base_held = nom_fit.score, nom_held.score
        before_all, before_held, before_features = ev_nom, nom_held, features
        prior = []
        stage_log = []
        for stage in range(MAX_EFFECTS):
            t_stage = time.perf_counter()
            taken = {h.key for c, _ in chosen for h in c.fit.hypotheses}
            remaining = [h for h in hyps if h.key not in taken]
            if candidates:   # a further effect must have helped on its own in the first screen
                helped = {s.hypothesis.key for s in candidates[0][1] if s.gain > 0}
                remaining = [h for h in remaining if h.key in helped or not h.needs_simulation]
            n_refine = (2 if quick else 3) + 4
            _grow(bar, len(fit_idx) * (n_sim * grid_n + 1) + n_refine * len(fit_idx) * (4 if quick else 8)
                  + n_refine * len(held_idx) + n)
            earlier = {c.fit.hypotheses[-1].key: c.fit.values[-1] for _, _, js in candidates for c in js}
            screened, judged = run_stage(ctx, nominal, prior, remaining, fit_idx, held_idx, quick, stage,
                                         base_fit, base_held, dt, rng, earlier)
            candidates.append((stage, screened, judged))
            accepted = [c for c in judged if c.accepted]
            stage_log.append(time.perf_counter() - t_stage)
            if not accepted:
                break
            best = accepted[0]
            alts = [c for c in accepted[1:] if c.gain >= (1.0 - EQUIVALENT_SHARE) * best.gain]
            stage_preds = replayer.predict([best.fit.spec], all_idx, dt)[0]
            stage_all = evaluate(targets, stage_preds, all_idx)
            chosen.append((best, {"alternatives": alts, "before_all": before_all, "after_all": stage_all,
                                  "before_features": before_features,
                                  "before_held": before_held, "stage": stage}))
            final, final_preds, final_eval = best.fit.spec, stage_preds, stage_all
            if not mismatch_findings(stage_all, targets):
                break
            prior = list(zip(best.fit.hypotheses, best.fit.values))
            base_fit, base_held = best.fit.score, best.heldout_score
            before_all, before_held = stage_all, best.heldout_eval
            before_features = block_features(targets, stage_all, stage_preds, all_idx, params)
        timing["stages_s"] = [round(v, 2) for v in stage_log]
        _verdict(result, chosen, nom_held, final_eval, targets, features, infos, candidates, recs)
        result["split"] = {"fit": [recs[i].name for i in fit_idx], "heldout": [recs[i].name for i in held_idx]}
        result["scores"] = {"nominal_fit": _r(nom_fit.score), "nominal_heldout": _r(nom_held.score)}
        # --- discovery stage (docs/physics.md 12; engine hook, to re-apply on the rebuilt engine) ---
        if discover or (discover is None and (result["verdict"] == "unexplained"
                                              or mismatch_findings(final_eval, targets))):
            from ..discovery.engine_hook import run_discovery

            t_dis = time.perf_counter()
            final, final_preds, final_eval = run_discovery(
                result, replayer, targets, nominal, final, final_preds, final_eval, fit_idx, held_idx, hyps, nom_held,
                quick, bar)
            timing["discovery_s"] = round(time.perf_counter() - t_dis, 2)
        t_disc = time.perf_counter()
        fs = float(np.median([inf.sample_rate_hz for inf in infos]))
        disc = []
        for best, info in chosen:
            for alt in info["alternatives"][: (1 if quick else 2)]:
                _grow(bar, 2 * 50)
                d = discriminate(best.fit.spec, alt.fit.spec, sig_med, fs, quick, replayer)
                disc.append({"between": [best.key, alt.key], **d})
        if disc:
            result["discriminating_experiment"] = disc
        timing["discriminate_s"] = round(time.perf_counter() - t_disc, 2)
        if result["verdict"] == "unexplained":
            mins = [inf.frequency_hz for inf in infos if inf.kind == "sine" and inf.frequency_hz]
            sug = {}
            for sig in SIGNALS:
                s = signatures(targets, ev_nom, preds, all_idx, sig, min(mins) if mins else None)
                if s and s[0]["share"] >= SIGNATURE_MIN_SHARE:
                    sug[sig] = s[0]
            result["suggestion"] = {
                "note": "data-driven, outside the vocabulary of docs/physics.md section 6: a shape fitted to the "
                        "residual, not a physics claim",
                "by_signal": sug}
    if bar is not None:
        bar.close()
    result["noise"] = {
        "method": "MAD of the 4th difference of the raw residual (per sample, white)",
        "sigma_per_sample": {k: _r(v) for k, v in sig_med.items()},
        "sigma_in_band": {k: _r(v * targets[0].band.noise_gain) for k, v in sig_med.items()},
        "by_recording": {tg.info.name: {k: _r(v) for k, v in tg.sigma.items()} for tg in targets},
    }
    result["thresholds"] = {
        "band_hz": [0.0, _r(targets[0].band.cutoff_hz)], "model_form_floor": MODEL_FORM_FLOOR,
        "set_tolerance": SET_TOLERANCE, "recording_tolerance": RECORDING_TOLERANCE,
        "z_significant": Z_SIGNIFICANT,
        "max_time_shift_s": _r(MAX_SHIFT_SAMPLES * targets[0].sample_period),
        "penalty_per_parameter": PENALTY_PER_PARAMETER, "min_share": list(MIN_SHARE),
        "explained_share": EXPLAINED_SHARE}
    result["time_shift_s"] = {"nominal": _r(ev_nom.shift), "final": _r(final_eval.shift)}
    result["nominal"] = {"params_from": source, "effects": [e.to_dict() for e in nominal.all_effects()],
                         "controller_mode": mode,
                         "slips": {recs[i].name: p.slips for i, p in enumerate(preds) if p.slips}}
    result["recordings"] = [
        {"name": inf.name, "label": inf.label, "kind": inf.kind, "experiment": inf.experiment,
         "amplitude_frac": _r(inf.amplitude_frac, 4), "frequency_hz": inf.frequency_hz,
         "nrmse_nominal": {sig: _r(ev_nom.blocks[i, sig].excess.nrmse) for sig in targets[i].signals},
         "nrmse_final": {sig: _r(final_eval.blocks[i, sig].excess.nrmse) for sig in targets[i].signals}}
        for i, inf in enumerate(infos)]
    timing["wall_s"] = round(time.perf_counter() - clock, 2)
    timing["rollouts"] = replayer.rollouts
    timing["simulated_steps"] = replayer.steps
    timing["failed_rollouts"] = replayer.failures
    timing["screen_dt_s"] = SCREEN_TIMESTEP_S
    timing["fit_dt_s"] = DEFAULT_TIMESTEP_S
    timing["quick"] = quick
    if discover and "discovery" not in result:
        result["discovery"] = {"found": False, "note": "no mismatch: the nominal model agrees with every "
                               "recording within noise and tolerance, so there is nothing to discover"}
    result["timing"] = timing
    return Outcome(result, recs, infos, targets, nominal, final, ev_nom, final_eval, preds, final_preds,
                   features, candidates)


# ------------------------------------------------------------------ verdict
def _entry_params(fit_res, hyp_keys):
    params, interval, ident, stat = {}, {}, {}, {}
    for h, v, iv, st, ok in zip(fit_res.hypotheses, fit_res.values, fit_res.interval95,
                                fit_res.interval95_statistical, fit_res.identifiable):
        if h.key in hyp_keys:
            params[h.knob.name] = _r(v)
            interval[h.knob.name] = [_r(iv[0]), _r(iv[1])]
            stat[h.knob.name] = [_r(st[0]), _r(st[1])]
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


def _verdict(result, chosen, nom_held, final_eval, targets, features, infos, candidates, recs):
    rejected = []
    chosen_keys = {h.key for c, _ in chosen for h in c.fit.hypotheses}
    alt_keys = {a.key for _, info in chosen for a in info["alternatives"]}
    for stage, screened, judged in candidates:
        on_top = "" if stage == 0 else " (as a further effect, on top of " + \
            " + ".join(h.key for h in chosen[stage - 1][0].fit.hypotheses) + ")"
        judged_keys = set()
        for c in judged:
            new = c.fit.hypotheses[-1]
            judged_keys.add(new.key)
            if new.key in chosen_keys or new.key in alt_keys:
                continue
            why = c.why if not c.accepted else (
                f"helps (held-out score {c.heldout_base:.3g} -> {c.heldout_score:.3g}) but less than the chosen one")
            rejected.append(_rejected_entry(new, why + on_top, stage, c))
        for s in screened:
            h = s.hypothesis
            if h.key in judged_keys or h.key in chosen_keys or h.key in alt_keys:
                continue
            if s.best_score >= s.baseline:
                why = (f"no value on its screening grid improves the fit split "
                       f"(score {s.baseline:.3g}, best {s.best_score:.3g} at {h.knob.name} = {s.best_value:.3g} {h.knob.unit})")
            else:
                why = (f"screening: best {h.knob.name} = {s.best_value:.3g} {h.knob.unit} lowers the fit-split "
                       f"score only {s.baseline:.3g} -> {s.best_score:.3g}, not among the most promising")
            rejected.append(_rejected_entry(h, why + on_top, stage, None))
    result["rejected"] = rejected
    table = []
    for stage, screened, judged in candidates:
        for c in judged:
            table.append({"stage": stage + 1, "hypothesis": c.key,
                          "params": {h.knob.name: _r(v) for h, v in zip(c.fit.hypotheses, c.fit.values)},
                          "fit_score": _r(c.fit.score), "heldout_score": _r(c.heldout_score),
                          "heldout_score_before": _r(c.heldout_base), "accepted": c.accepted, "why": c.why})
    result["hypotheses"] = table
    if not chosen:
        result["verdict"] = "unexplained"
        return
    last, _ = chosen[-1]
    final_findings = mismatch_findings(final_eval, targets)
    excess0 = max(nom_held.score - 1.0, 1e-12)
    excess1 = max(last.heldout_score - 1.0, 0.0)
    removed = 1.0 - excess1 / excess0
    small = all(v <= 2 * SET_TOLERANCE for v in final_eval.excess_nrmse().values())
    if not final_findings:
        verdict, note = "explained", "the final model agrees with every recording within noise and tolerance"
    elif removed >= EXPLAINED_SHARE and small:
        verdict = "explained"
        note = (f"{100 * removed:.0f} % of the held-out excess removed; what remains "
                f"({', '.join(f'{k} {100 * v:.2f} %' for k, v in final_eval.excess_nrmse().items())}) "
                f"is under twice the set tolerance")
    else:
        verdict = "unexplained"
        note = (f"the best combination removes {100 * removed:.0f} % of the held-out excess; a real mismatch "
                f"remains ({len(final_findings)} finding(s))")
    result["verdict"] = verdict
    result["verdict_note"] = note
    entries, recal_entries, recal = [], [], {}
    for best, info in chosen:
        new = best.fit.hypotheses[-1]
        params, interval, ident, stat = _entry_params(last.fit, {new.key})
        entry = {
            "params": params, "interval95": interval, "identifiable": ident,
            "interval95_statistical": stat,
            "evidence": _evidence(info["before_all"], info["after_all"], targets, info["before_features"]),
            "fit": {"nrmse_before": _r(info["before_all"].combined_nrmse()),
                    "nrmse_after": _r(info["after_all"].combined_nrmse()),
                    "heldout_nrmse_before": _r(info["before_held"].combined_nrmse()),
                    "heldout_nrmse_after": _r(best.heldout_eval.combined_nrmse()),
                    "nrmse_by_signal_before": _nrmse_dict(info["before_all"]),
                    "nrmse_by_signal_after": _nrmse_dict(info["after_all"]),
                    "heldout_score_before": _r(best.heldout_base), "heldout_score_after": _r(best.heldout_score)},
            "hypothesis": new.key,
            "notes": [n for n in last.fit.notes if any(k in n for k in params)],
        }
        if info["alternatives"]:
            entry["equally_good"] = [
                {"hypothesis": a.key, "params": {h.knob.name: _r(v) for h, v in zip(a.fit.hypotheses, a.fit.values)},
                 "heldout_score": _r(a.heldout_score),
                 "note": "all values refitted under this alternative: the chosen entry's values are "
                         "conditional on the chosen combination"} for a in info["alternatives"]]
        if new.kind == "recalibration":
            entry = {"parameter": new.name, "nominal": _r(new.knob.nominal), **entry}
            recal_entries.append(entry)
            recal[new.name] = params[new.name]
        else:
            entry = {"effect": new.name, **entry}
            merged = next((e for e in entries if e["effect"] == new.name), None)
            if merged is not None:         # sensor effect on the other signal: one entry per effect
                for k in ("params", "interval95", "identifiable", "interval95_statistical"):
                    merged[k].update(entry[k])
                merged["evidence"] += "; " + entry["evidence"]
                merged["hypothesis"] += " + " + entry["hypothesis"]
            else:
                entries.append(entry)
    if verdict == "explained":
        result["explanation"] = entries
        result["recalibrated"] = recal
        if recal_entries:
            result["recalibration"] = recal_entries
    else:
        result["partial_explanation"] = entries + recal_entries


def _rejected_entry(h, why, stage, cand):
    e = {"hypothesis": h.key, "why": why, "stage": stage + 1}
    if h.kind == "recalibration":
        e = {"recalibration": h.name, **e}
    else:
        e = {"effect": h.name, **e}
    if cand is not None:
        e["fitted"] = {hh.knob.name: _r(v) for hh, v in zip(cand.fit.hypotheses, cand.fit.values)}
    return e
