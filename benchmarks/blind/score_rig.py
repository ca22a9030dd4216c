"""Score `valve2d diagnose` on the rig-like blind benchmark (cases made by generate_rig.py).

For every case the diagnosis runs as a user would run it, in a subprocess:

    valve2d diagnose OUT/case_07/recordings --json OUT/case_07/diagnosis/diagnosis.json \
        --report OUT/case_07/diagnosis/report.md --no-progress

and its JSON (docs/recordings.md section 3; every field may be missing) is compared with
the truth file beside the set:

- claimed: the vocabulary effects of `explanation` (entries with `discovered: true` are
  discovered terms, counted apart) plus the parameters of `recalibrated`. A recalibrated
  p_s is the effect supply_pressure, k_t coupling_compliance, bulk_modulus
  oil_compressibility (score.py's rule).
- fully right: a control gets `no_mismatch` and claims nothing (no effect, no
  recalibration, no discovered term); a vocabulary case gets `explained` with exactly the
  true items; a case whose truth stays below 1 % at its largest physical value
  (`concealable: false`) is also right with `no_mismatch`.
- right up to equivalence: the same with the stated equivalences, C_d, p_s and rho as one
  item (the bridge's flow gain C_d*sqrt(p_s/rho), score.py), clearance_geometry and
  clearance_leakage as one (the geometry's observable is its leak), or with the true item
  missed but listed by the diagnosis among its `equally_good` alternatives of a claim.
- out-of-vocabulary cases: right when `unexplained`, or `explained` with a non-empty
  `remaining` (an explicitly partial explanation) or with a term labelled discovered;
  claimed-as-vocabulary (wrong) when `explained` by vocabulary items alone with nothing
  remaining; missed when `no_mismatch`. Discovery columns (issue 8): a discovered term at
  the true port, of the true shape (keywords of its description; read the case table),
  and whether it improved the held-out recordings (`heldout_nrmse_after <
  heldout_nrmse_before`, or the test split's).
- wrong claims: claimed items that are not in the truth (controls above all).
- parameter error |fitted - true| / |true - off| and whether the true value lies in the
  claimed `interval95` (voltage_drive is compared through tau_e = L_ph/(R_ph(1+K_e)) and
  B_emf = K_b^2/(R_ph(1+K_e)), the two quantities the recordings can fix).
- time per campaign.

Results are rewritten after every case to benchmarks/results/blind_rig.md and
OUT/score.json; `--readme` also puts the tables into benchmarks/blind/README.md.

Usage::

    .venv/bin/python benchmarks/blind/score_rig.py [--out DIR] [--cases N] [--only case_03,1007]
        [--timeout 900] [--reuse] [--readme]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import score as base  # noqa: E402  (the self-generated benchmark's scorer: shared JSON readers)

REPO = HERE.parent.parent
DEFAULT_OUT = HERE / "out_rig"
DEFAULT_RESULTS = REPO / "benchmarks" / "results" / "blind_rig.md"
README = HERE / "README.md"
README_START, README_END = "<!-- blind-rig-results:start -->", "<!-- blind-rig-results:end -->"
CATEGORIES = ("none", "one", "two", "recal", "oov")
VERDICTS = ("no_mismatch", "explained", "unexplained", "failed")

FLOW_GAIN = "flow_gain C_d*sqrt(p_s/rho)"
LEAK = "leak (clearance_leakage ~ clearance_geometry)"
EQUIVALENT = {"supply_pressure": FLOW_GAIN, "recal:C_d": FLOW_GAIN, "recal:rho": FLOW_GAIN,
              "clearance_leakage": LEAK, "clearance_geometry": LEAK}
PORT_WORDS = {
    "rotor": ("rotor",),
    "spool_rotation": ("spool rotation", "spool_rotation", "rotation", "spool torque", "on theta"),
    "slide": ("slide", "axial", "force on the spool"),
    "chamber_flow": ("flow", "chamber", "supply"),
    "coupling": ("coupling", "twist"),
    "sensor": ("sensor", "measure", "map"),
}
SHAPE_WORDS = {
    "torque_harmonic": ("harmonic", "periodic", "electrical", "sin(2"),
    "driver_saturation": ("speed", "saturat", "velocity", "theta_r'", "falls with"),
    "quadratic_drag": ("quadratic", "square", "|theta'|", "abs", "^2", "**2", "drag"),
    "spool_binding": ("x^2", "x**2", "position", "stroke", "binding", "coulomb", "sign", "tanh"),
    "supply_droop": ("droop", "q_a", "supply", "flow"),
    "soft_centre": ("soft", "dead", "backlash", "piecewise", "twist", "theta_r - theta"),
    "sensor_hysteresis": ("play", "hysteresis", "backlash", "dead"),
    "sensor_cubic": ("cubic", "^3", "**3", "third", "polynomial"),
}


# ---------------------------------------------------------------- reading ----
def _entries(diag: dict, key: str) -> list[dict]:
    value = diag.get(key)
    return [e for e in value if isinstance(e, dict)] if isinstance(value, list) else []


def split_claims(diag: dict):
    """(vocabulary claims {token: params}, intervals, discovered entries)."""
    discovered = [e for e in _entries(diag, "explanation") if e.get("discovered") is True]
    vocabulary = {**diag, "explanation": [e for e in _entries(diag, "explanation") if e.get("discovered") is not True]}
    if not isinstance(vocabulary.get("recalibrated"), dict):
        vocabulary["recalibrated"] = {}
    claimed, intervals = base.claimed_items(vocabulary)
    return claimed, intervals, discovered


def _text(entry) -> str:
    return json.dumps(entry, default=str).lower()


def _improved(entry: dict):
    fit = entry.get("fit") if isinstance(entry.get("fit"), dict) else {}
    for before, after in (("heldout_nrmse_before", "heldout_nrmse_after"), ("test_nrmse_before", "test_nrmse_after")):
        b, a = fit.get(before), fit.get(after)
        if isinstance(b, dict) and isinstance(a, dict):
            keys = set(a) & set(b)
            b = max((b[k] for k in keys if isinstance(b[k], (int, float))), default=None)
            a = max((a[k] for k in keys if isinstance(a[k], (int, float))), default=None)
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            return bool(a < b)
    return None


def _as_number(v):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None


def _transform(scale: str, v: float) -> float:
    if scale == "inverse":
        return 0.0 if math.isinf(v) else 1.0 / v
    return v


def _derived(token: str, params: dict) -> dict:
    """voltage_drive's identifiable quantities from claimed phase parameters."""
    if token != "voltage_drive":
        return params
    out = dict(params)
    try:
        r, lph, kb, ke = (float(params[k]) for k in ("R_ph", "L_ph", "K_b", "K_e"))
        out.update(tau_e=lph / (r * (1 + ke)), B_emf=kb**2 / (r * (1 + ke)))
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        pass
    return out


# ---------------------------------------------------------------- scoring ----
def score_case(truth: dict, diag: dict | None) -> dict:
    items = truth.get("items", {})
    category = truth["category"]
    true_vocab = {t for t in items if not t.startswith("oov:")}
    result = {"verdict": "failed", "truth": sorted(items), "claimed": [], "found": [], "missed": sorted(true_vocab),
              "wrong": [], "correct": False, "equivalent": False, "param_errors": {}, "covered": {},
              "discovered": 0, "remaining": 0}
    if diag is None:
        return result
    claimed, intervals, discovered = split_claims(diag)
    verdict = str(diag.get("verdict", "?"))
    remaining = [r for r in diag.get("remaining") or [] if r] if isinstance(diag.get("remaining"), list) else []
    found = sorted(true_vocab & set(claimed))
    wrong = sorted(set(claimed) - true_vocab)
    alternatives = base.alternative_items(diag) if isinstance(diag.get("explanation"), list) else set()
    cls = lambda tokens: {EQUIVALENT.get(t, t) for t in tokens}  # noqa: E731
    result.update(verdict=verdict, claimed=sorted(claimed), found=found, wrong=wrong,
                  missed=sorted(true_vocab - set(claimed)), discovered=len(discovered), remaining=len(remaining),
                  alternatives=sorted(alternatives))
    no_claim = not claimed and not discovered
    if category == "none":
        result["correct"] = result["equivalent"] = verdict == "no_mismatch" and no_claim
    elif category == "oov":
        partial = verdict == "explained" and (remaining or discovered)
        result["oov_right"] = bool(verdict == "unexplained" or partial)
        result["oov_as_vocabulary"] = bool(verdict == "explained" and not remaining and not discovered)
        result["oov_missed"] = verdict == "no_mismatch"
        result["correct"] = result["equivalent"] = result["oov_right"]
        term = items and next(t for t in items if t.startswith("oov:"))[4:]
        port = next((o.get("port") for o in truth.get("oov", []) if o.get("term") == term), "")
        ports = {port}
        result["discovery"] = [{
            "port": any(any(w in _text(d.get("port", d)) for w in PORT_WORDS.get(p, ())) for p in ports),
            "shape": any(w in _text(d) for w in SHAPE_WORDS.get(term, ())),
            "improved_heldout": _improved(d)} for d in discovered]
    else:
        exact = verdict == "explained" and set(claimed) == true_vocab and not discovered
        quiet = not truth.get("concealable", True) and verdict == "no_mismatch" and no_claim
        result["correct"] = bool(exact or quiet)
        listed = bool(result["missed"]) and set(result["missed"]) <= alternatives
        result["equivalent"] = bool(result["correct"] or (verdict == "explained" and cls(claimed) == cls(true_vocab))
                                    or (verdict == "explained" and listed and not wrong))
        result["missed_listed_as_equally_good"] = listed
    # parameters of the items named
    errors, covered = {}, {}
    for token in found:
        fitted_all = _derived(token, claimed.get(token, {}))
        for param, spec in items[token].items():
            fitted = _as_number(fitted_all.get(param))
            key = f"{token}.{param}" if not token.startswith("recal:") else param
            if fitted is None:
                errors[key] = None
                continue
            true_v, off = _transform(spec["scale"], spec["true"]), _transform(spec["scale"], spec["off"])
            errors[key] = abs(_transform(spec["scale"], fitted) - true_v) / abs(true_v - off) if true_v != off else None
            band = intervals.get(token, {}).get(param)
            if isinstance(band, (list, tuple)) and len(band) == 2 and all(_as_number(b) is not None for b in band):
                covered[key] = bool(min(band) <= spec["true"] <= max(band))
    result["param_errors"], result["covered"] = errors, covered
    return result


def run_diagnosis(valve2d: Path, case_dir: Path, timeout: float, reuse: bool):
    """`valve2d diagnose` on one case (score.py's runner with --no-progress)."""
    out = case_dir / "diagnosis"
    out.mkdir(exist_ok=True)
    json_path, report = out / "diagnosis.json", out / "report.md"
    facts = {"command": None, "returncode": None, "seconds": None, "cpu_seconds": None, "stderr_tail": ""}
    if reuse and json_path.exists():
        previous = out / "run.json"
        if previous.exists():
            facts.update(json.loads(previous.read_text()))
        facts["reused"] = True
        return base._load(json_path), facts
    json_path.unlink(missing_ok=True)
    cmd = [str(valve2d), "diagnose", str(case_dir / "recordings"), "--json", str(json_path), "--report", str(report),
           "--no-progress"]
    facts["command"] = " ".join(cmd)
    facts["diagnosis_version"] = base.diagnosis_version()
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    t0, c0 = time.monotonic(), os.times()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
        facts["returncode"] = proc.returncode
        facts["stderr_tail"] = base._tail(proc.stderr)
    except subprocess.TimeoutExpired as exc:
        facts["returncode"] = "timeout"
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else exc.stderr
        facts["stderr_tail"] = base._tail(err)
    c1 = os.times()
    facts["seconds"] = time.monotonic() - t0
    facts["cpu_seconds"] = (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)
    (out / "run.json").write_text(json.dumps(facts, indent=2) + "\n")
    return (base._load(json_path) if facts["returncode"] == 0 else None), facts


# ---------------------------------------------------------------- report ----
def _fmt_truth(t: dict) -> str:
    parts = []
    for e in t.get("effects", []):
        shown = {k: v["true"] for k, v in t["items"].get(e["effect"], {}).items()}
        parts.append(f"{e['effect']} " + ", ".join(f"{k}={v:.3g}" for k, v in shown.items()))
    for k, v in (t.get("recalibration") or {}).items():
        parts.append(f"{k}={v:.3g} (nominal {t['nominal_params'][k]:.3g})")
    for o in t.get("oov", []):
        shown = {k: v for k, v in o["params"].items() if isinstance(v, (int, float))}
        extra = o["params"].get("signal")
        parts.append(f"OOV {o['term']}{f'[{extra}]' if extra else ''} "
                     + ", ".join(f"{k}={v:.3g}" for k, v in shown.items())
                     + f" @ {o['port']}")
    return "; ".join(parts) or "none (control)"


def _pct(v) -> str:
    return "n/a" if v is None else (f"{v * 100:.0f}%" if v >= 1.0 else f"{v * 100:.2g}%")


def markdown(rows: list[dict], n_planned: int, note: str = "") -> str:
    done = [r for r in rows if r.get("score")]
    lines = ["# Rig-like blind benchmark: results", "",
             f"{len(done)} of {n_planned} planned cases scored" + (f" ({note})" if note else "")
             + ". Generated by `benchmarks/blind/score_rig.py` on the cases of `generate_rig.py` (see "
               "benchmarks/blind/README.md); every number below is measured on this run.", ""]
    versions = sorted({str(r["run"].get("diagnosis_version", "unknown")) for r in done})
    if versions:
        lines += [f"Diagnosis code (last commit of sim/diagnosis/ at each run): {'; '.join(versions)}.", ""]
    lines += ["## Summary", "",
              "| truth | cases | fully right | right up to equivalence | true items named | wrong claims | "
              "median param error | true value in 95 % interval | mean time [s] |",
              "|---|---|---|---|---|---|---|---|---|"]
    for cat in CATEGORIES + ("all",):
        sel = [r for r in done if cat == "all" or r["truth"]["category"] == cat]
        if not sel:
            continue
        n_true = sum(len([t for t in r["score"]["truth"] if not t.startswith("oov:")]) for r in sel)
        errs = [e for r in sel for e in r["score"]["param_errors"].values() if e is not None]
        cov = [c for r in sel for c in r["score"]["covered"].values()]
        times = [r["run"]["seconds"] for r in sel if isinstance(r["run"].get("seconds"), (int, float))]
        lines.append(
            f"| {cat} | {len(sel)} | {sum(r['score']['correct'] for r in sel)} | "
            f"{sum(r['score']['equivalent'] for r in sel)} | "
            f"{sum(len(r['score']['found']) for r in sel)}/{n_true} | "
            f"{sum(len(r['score']['wrong']) + r['score']['discovered'] * (cat == 'none') for r in sel)} | "
            f"{_pct(statistics.median(errs)) if errs else '-'} | {f'{sum(cov)}/{len(cov)}' if cov else '-'} | "
            f"{f'{statistics.mean(times):.0f}' if times else '-'} |")
    oov = [r for r in done if r["truth"]["category"] == "oov"]
    if oov:
        disc = [d for r in oov for d in r["score"].get("discovery", [])]
        lines += ["", "## Out-of-vocabulary cases", "",
                  "| cases | right (unexplained, partial or discovered) | claimed as vocabulary (wrong) | missed "
                  "(no_mismatch) | discovered terms | at the right port | of the right shape | improved held-out |",
                  "|---|---|---|---|---|---|---|---|",
                  f"| {len(oov)} | {sum(r['score'].get('oov_right', False) for r in oov)} | "
                  f"{sum(r['score'].get('oov_as_vocabulary', False) for r in oov)} | "
                  f"{sum(r['score'].get('oov_missed', False) for r in oov)} | {len(disc)} | "
                  f"{sum(d['port'] for d in disc)} | {sum(d['shape'] for d in disc)} | "
                  f"{sum(d['improved_heldout'] is True for d in disc)} |"]
    lines += ["", "## Verdicts (rows: truth, columns: verdict)", "",
              "| truth | " + " | ".join(VERDICTS) + " |", "|---|" + "---|" * len(VERDICTS)]
    for cat in CATEGORIES:
        sel = [r for r in done if r["truth"]["category"] == cat]
        if sel:
            lines.append(f"| {cat} | " + " | ".join(str(sum(r["score"]["verdict"] == v for r in sel)) for v in VERDICTS)
                         + " |")
    lines += ["", "## Cases", "",
              "| case | truth | recordings | NRMSE theta / x (noise-free) | verdict | claimed | remaining | "
              "right | wrong claims | param error | time [s] |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in done:
        t, s, run = r["truth"], r["score"], r["run"]
        c = t["concealment_nrmse"]
        rates = sorted({rec["rate_hz"] for rec in t["recordings"]})
        recs = f"{len(t['recordings'])} ({', '.join(f'{x / 1e3:g}' for x in rates)} kHz)"
        right = "yes" if s["correct"] else ("equivalent" if s["equivalent"] else "no")
        if t["category"] == "oov" and s.get("oov_as_vocabulary"):
            right = "no (claimed as vocabulary)"
        sec = run.get("seconds")
        claimed = ", ".join(s["claimed"]) or "-"
        if s["discovered"]:
            claimed += f" + {s['discovered']} discovered"
        errors = ", ".join(f"{k.split('.')[-1]} {_pct(v)}" for k, v in s["param_errors"].items()) or "-"
        shown = _fmt_truth(t) + ("" if t.get("concealable", True) else " (not concealable)")
        lines.append(
            f"| {t['case']} | {shown} | {recs} | {c['theta']:.2%} / {c['x']:.2%} | {s['verdict']} | {claimed} | "
            f"{s['remaining'] or '-'} | {right} | {', '.join(s['wrong']) or '-'} | {errors} | "
            f"{f'{sec:.0f}' if isinstance(sec, (int, float)) else '-'} |")
    failed = [r for r in done if r["score"]["verdict"] == "failed"]
    if failed:
        lines += ["", "## Failed runs", ""]
        for r in failed:
            tail = (r["run"].get("stderr_tail") or "").strip().splitlines()[-3:]
            lines.append(f"- {r['truth']['case']}: exit {r['run'].get('returncode')}: " + " / ".join(tail))
    return "\n".join(lines) + "\n"


def _update_readme(table: str) -> None:
    text = README.read_text()
    if README_START not in text or README_END not in text:
        return
    head, rest = text.split(README_START, 1)
    _, tail = rest.split(README_END, 1)
    body = table.split("\n", 2)[2].replace("\n## ", "\n#### ")
    README.write_text(f"{head}{README_START}\n{body}{README_END}{tail}")


def select_cases(out: Path, only: str | None, n: int | None) -> list[Path]:
    cases = sorted(p for p in out.glob("case_*") if (p / "truth.json").exists())
    if not cases:
        raise SystemExit(f"score_rig.py: no cases in {out} (run benchmarks/blind/generate_rig.py first)")
    if only:
        wanted = {w.strip() for w in only.split(",") if w.strip()}
        cases = [p for p in cases if p.name in wanted
                 or str(json.loads((p / "truth.json").read_text()).get("case_seed")) in wanted]
        if not cases:
            raise SystemExit(f"score_rig.py: --only {only}: no such case in {out}")
    return cases[:n] if n else cases


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="score valve2d diagnose on the rig-like blind benchmark")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="cases directory (generate_rig.py --out)")
    ap.add_argument("--cases", type=int, default=None, help="score only the first N cases")
    ap.add_argument("--only", default=None, help="comma-separated case names or case seeds")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per diagnosis (default 900)")
    ap.add_argument("--reuse", action="store_true", help="reuse an existing diagnosis.json of a case")
    ap.add_argument("--valve2d", type=Path, default=base.DEFAULT_VALVE2D, help="the valve2d executable")
    ap.add_argument("--results", type=Path, default=DEFAULT_RESULTS, help="Markdown results file")
    ap.add_argument("--readme", action="store_true", help="also put the tables into benchmarks/blind/README.md")
    args = ap.parse_args(argv)
    cases = select_cases(args.out.resolve(), args.only, args.cases)
    note = f"out={args.out}" + (f", --only {args.only}" if args.only else "") + \
        (f", --cases {args.cases}" if args.cases else "")
    rows = []
    for case_dir in cases:
        truth = json.loads((case_dir / "truth.json").read_text())
        print(f"{case_dir.name} ({truth['category']}): diagnosing ...", flush=True)
        diag, facts = run_diagnosis(args.valve2d, case_dir, args.timeout, args.reuse)
        score = score_case(truth, diag)
        rows.append({"truth": truth, "run": facts, "score": score})
        print(f"  verdict {score['verdict']}, claimed {score['claimed'] or '-'}, truth {score['truth'] or '-'}, "
              f"right {score['correct']}", flush=True)
        table = markdown(rows, len(cases), note)
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(table)
        (args.out / "score.json").write_text(json.dumps(rows, indent=2, default=str) + "\n")
    table = markdown(rows, len(cases), note)
    print(table)
    if args.readme:
        _update_readme(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
