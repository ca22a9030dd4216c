"""Score `valve2d diagnose` on the blind benchmark (cases made by generate.py).

For every case the diagnosis runs as a user would run it, in a subprocess:

    valve2d diagnose OUT/case_07/recordings --json OUT/case_07/diagnosis/diagnosis.json \
        --report OUT/case_07/diagnosis/report.md

and its JSON (docs/recordings.md) is compared with the truth file beside the set:

- named: the claimed set (explanation effects + recalibrated parameters) against
  the true set (hidden effects + recalibrated parameters). A recalibrated p_s counts
  as the effect supply_pressure, k_t as coupling_compliance, bulk_modulus as
  oil_compressibility (the same physics under two names).
- a case is correct when a control gets `no_mismatch` and claims nothing, and any
  other case gets `explained` with exactly the true set.
- wrong claims: claimed items that are not in the truth.
- parameter error: |fitted - true| / |true - off|, where `off` is the value with
  the effect absent (0 for a friction, 1 for a sensor gain, the nominal value for
  a recalibration or for k_t and p_s; bulk_modulus compared as compliance 1/B);
  and whether the true value lies in the claimed 95 % interval.
- time per case.

Results are rewritten after every case (so a long run leaves partial results) to
benchmarks/results/blind.md (Markdown, also printed) and OUT/score.json.

Usage::

    .venv/bin/python benchmarks/blind/score.py [--out DIR] [--cases N] [--only case_03,1007]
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
REPO = HERE.parent.parent
DEFAULT_OUT = HERE / "out"
DEFAULT_RESULTS = REPO / "benchmarks" / "results" / "blind.md"
DEFAULT_VALVE2D = REPO / ".venv" / "bin" / "valve2d"
README = HERE / "README.md"
README_START, README_END = "<!-- blind-results:start -->", "<!-- blind-results:end -->"

CATEGORIES = ("none", "one", "two", "recal")
VERDICTS = ("no_mismatch", "explained", "unexplained", "failed")
# a recalibrated parameter that is the very parameter of an effect (docs/physics.md 6)
RECAL_AS_EFFECT = {"p_s": "supply_pressure", "k_t": "coupling_compliance",
                   "bulk_modulus": "oil_compressibility"}
EFFECT_OFF = {"T_f": 0.0, "T_L": 0.0, "T_d": 0.0, "tau_e": 0.0, "G_l": 0.0, "F_c": 0.0,
              "tau_x": 0.0, "tau_theta": 0.0, "k_x": 1.0, "k_theta": 1.0,
              "bulk_modulus": math.inf}   # k_t and p_s: off = nominal


# Observationally equivalent truths: the bridge's flow gain K_q is proportional to
# C_d*sqrt(p_s/rho) (docs/physics.md 3, tau_v = A_L/(K_q cos beta)); with incompressible
# oil only the axial spring k_a*x (~0.1 % of the end forces) tells them apart.
FLOW_GAIN_CLASS = "flow_gain C_d*sqrt(p_s/rho)"
EQUIVALENT = {"supply_pressure": FLOW_GAIN_CLASS, "recal:C_d": FLOW_GAIN_CLASS,
              "recal:rho": FLOW_GAIN_CLASS}


def _flow_gain(nominal: dict, items: dict) -> float:
    values = {k: nominal[k] for k in ("C_d", "p_s", "rho")}
    for token, params in items.items():
        if EQUIVALENT.get(token) == FLOW_GAIN_CLASS:
            values.update({k: v for k, v in params.items() if k in values})
    return values["C_d"] * math.sqrt(values["p_s"] / values["rho"])


def _scale(param, value):
    """Compare bulk moduli as compliances (incompressible nominal = 0)."""
    if param == "bulk_modulus":
        return 0.0 if math.isinf(value) else 1.0 / value
    return value


def _off(param, nominal):
    return EFFECT_OFF[param] if param in EFFECT_OFF else nominal[param]


def recal_token(param: str) -> str:
    return RECAL_AS_EFFECT.get(param, f"recal:{param}")


def truth_items(truth: dict) -> dict[str, dict[str, float]]:
    """token -> {param: true value}, only parameters that differ from `off`."""
    nominal = truth["nominal_params"]
    items = {}
    for eff in truth.get("effects", []):
        items[eff["effect"]] = {k: v for k, v in eff["params"].items()
                                if _scale(k, v) != _scale(k, _off(k, nominal))}
    for param, value in (truth.get("recalibration") or {}).items():
        items.setdefault(recal_token(param), {})[param] = value
    return items


def claimed_items(diag: dict) -> tuple[dict[str, dict], dict[str, dict]]:
    """(token -> {param: fitted}, token -> {param: [lo, hi]}) from a diagnosis JSON."""
    items, intervals = {}, {}
    for entry in diag.get("explanation") or []:
        name = str(entry.get("effect", ""))
        params = entry.get("params") or {}
        token = name
        if name not in _effect_names() and name in _parameter_names():
            token = recal_token(name)
        items.setdefault(token, {}).update(params)
        intervals.setdefault(token, {}).update(entry.get("interval95") or {})
    for param, value in (diag.get("recalibrated") or {}).items():
        token = recal_token(param)
        items.setdefault(token, {})[param] = value
    # valve2d's diagnosis also lists its recalibrations with intervals (an extension
    # of docs/recordings.md); use those intervals when present
    for entry in diag.get("recalibration") or []:
        if isinstance(entry, dict) and entry.get("parameter") in (diag.get("recalibrated") or {}):
            token = recal_token(entry["parameter"])
            intervals.setdefault(token, {}).update(entry.get("interval95") or {})
    return items, intervals


def hypothesis_tokens(text: str) -> set[str]:
    """Tokens of a hypothesis label: 'spool_friction + recalibration:C_d', 'sensor_delay[x]'."""
    tokens = set()
    for part in str(text).split("+"):
        name = part.strip().split("[", 1)[0]
        if name.startswith("recalibration:"):
            tokens.add(recal_token(name.split(":", 1)[1]))
        elif name:
            tokens.add(name)
    return tokens


def alternative_items(diag: dict) -> set[str]:
    """Tokens of the `equally_good` alternatives a diagnosis lists beside its claims
    (an extension of docs/recordings.md: what the recordings cannot tell apart)."""
    tokens = set()
    for entry in list(diag.get("explanation") or []) + list(diag.get("recalibration") or []):
        for alt in (entry.get("equally_good") or []) if isinstance(entry, dict) else []:
            if isinstance(alt, dict):
                tokens |= hypothesis_tokens(alt.get("hypothesis", ""))
    return tokens


def _effect_names():
    from valve2d.sim.effects import VOCABULARY
    return set(VOCABULARY)


def _parameter_names():
    from valve2d.sim.parameters import parameter_names
    return set(parameter_names())


def score_case(truth: dict, diag: dict | None) -> dict:
    """Compare one diagnosis with its truth (diag None: the run failed)."""
    true = truth_items(truth)
    category = truth["category"]
    if diag is None:
        return {"verdict": "failed", "truth": sorted(true), "claimed": [], "found": [],
                "missed": sorted(true), "wrong": [], "correct": False, "equivalent": False,
                "equivalent_errors": {}, "param_errors": {}, "covered": {}}
    claimed, intervals = claimed_items(diag)
    verdict = diag.get("verdict", "?")
    found = sorted(set(true) & set(claimed))
    wrong = sorted(set(claimed) - set(true))
    if category == "none":
        correct = verdict == "no_mismatch" and not claimed
    else:
        correct = verdict == "explained" and set(claimed) == set(true)
    nominal = truth["nominal_params"]
    errors, covered = {}, {}
    for token in found:
        for param, value in true[token].items():
            fitted = claimed[token].get(param)
            key = f"{token}.{param}" if not token.startswith("recal:") else param
            if not isinstance(fitted, (int, float)) or not math.isfinite(fitted):
                errors[key] = None
                continue
            off = _scale(param, _off(param, nominal))
            errors[key] = abs(_scale(param, fitted) - _scale(param, value)) / abs(_scale(param, value) - off)
            band = intervals.get(token, {}).get(param)
            if isinstance(band, (list, tuple)) and len(band) == 2:
                covered[key] = bool(min(band) <= value <= max(band))
    # up to observational equivalence: tokens of one class compared as the class,
    # and the class's combined quantity (the flow gain) compared instead of the parameter
    cls = lambda tokens: {EQUIVALENT.get(t, t) for t in tokens}  # noqa: E731
    if category == "none":
        equivalent = correct
    else:
        equivalent = verdict == "explained" and cls(claimed) == cls(true)
    equivalent_errors = {}
    if FLOW_GAIN_CLASS in cls(true) & cls(claimed) and not (set(true) & set(claimed) & set(EQUIVALENT)):
        g0 = _flow_gain(nominal, {})
        g_true, g_claim = _flow_gain(nominal, true), _flow_gain(nominal, claimed)
        equivalent_errors[FLOW_GAIN_CLASS] = abs(g_claim - g_true) / abs(g_true - g0)
    missed = set(true) - set(claimed)
    alternatives = alternative_items(diag)
    return {"verdict": verdict, "truth": sorted(true), "claimed": sorted(claimed), "found": found,
            "missed": sorted(missed), "wrong": wrong, "correct": correct,
            "alternatives": sorted(alternatives),
            "missed_listed_as_equally_good": bool(missed) and missed <= alternatives,
            "equivalent": equivalent, "equivalent_errors": equivalent_errors,
            "param_errors": errors, "covered": covered}


def diagnosis_version() -> str:
    """Last commit touching sim/diagnosis/, flagged when the tree has uncommitted changes
    there (the code may change under a long run: each case records what it ran)."""
    try:
        commit = subprocess.run(["git", "-C", str(REPO), "log", "-1", "--format=%h", "--", "sim/diagnosis"],
                                capture_output=True, text=True, timeout=30).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--", "sim/diagnosis"],
                               capture_output=True, text=True, timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (commit or "uncommitted") + (" + uncommitted changes" if dirty else "")


def run_diagnosis(valve2d: Path, case_dir: Path, timeout: float, reuse: bool) -> dict:
    """Run `valve2d diagnose` on one case; returns the diagnosis (or None) and run facts."""
    out = case_dir / "diagnosis"
    out.mkdir(exist_ok=True)
    json_path, report = out / "diagnosis.json", out / "report.md"
    facts = {"command": None, "returncode": None, "seconds": None, "stderr_tail": ""}
    if reuse and json_path.exists():
        facts["reused"] = True
        previous = case_dir / "diagnosis" / "run.json"
        if previous.exists():
            facts.update(json.loads(previous.read_text()))
        return _load(json_path), facts
    json_path.unlink(missing_ok=True)
    cmd = [str(valve2d), "diagnose", str(case_dir / "recordings"), "--json", str(json_path),
           "--report", str(report)]
    facts["command"] = " ".join(cmd)
    facts["diagnosis_version"] = diagnosis_version()
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
        facts["returncode"] = proc.returncode
        facts["stderr_tail"] = _tail(proc.stderr)
    except subprocess.TimeoutExpired as exc:
        facts["returncode"] = "timeout"
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else exc.stderr
        facts["stderr_tail"] = _tail(err)
    facts["seconds"] = time.monotonic() - t0
    (out / "run.json").write_text(json.dumps(facts, indent=2) + "\n")
    diag = _load(json_path) if facts["returncode"] == 0 else None
    return diag, facts


def _tail(text: str, limit: int = 2000) -> str:
    """The end of stderr without progress-bar redraws."""
    lines = [ln for ln in str(text or "").replace("\r", "\n").splitlines()
             if ln.strip() and not ("%|" in ln and "run/s" in ln)]
    return "\n".join(lines)[-limit:]


def _load(path: Path):
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


# ---------------------------------------------------------------- report -------

def _fmt_truth(truth: dict) -> str:
    parts = []
    for eff in truth.get("effects", []):
        shown = truth_items({**truth, "recalibration": {}, "effects": [eff]})[eff["effect"]]
        parts.append(f"{eff['effect']} " + ", ".join(f"{k}={v:.3g}" for k, v in shown.items()))
    for k, v in (truth.get("recalibration") or {}).items():
        parts.append(f"{k}={v:.3g} (nominal {truth['nominal_params'][k]:.3g})")
    return "; ".join(parts) or "none (control)"


def _pct(v: float) -> str:
    """A relative error as a percentage with two significant digits."""
    return f"{v * 100:.0f}%" if v >= 1.0 else f"{v * 100:.2g}%"


def _fmt_err(errors: dict) -> str:
    if not errors:
        return "-"
    return ", ".join(f"{k.split('.')[-1]} {_pct(v)}" if v is not None else f"{k.split('.')[-1]} n/a"
                     for k, v in errors.items())


def markdown(rows: list[dict], n_planned: int, header_note: str = "") -> str:
    done = [r for r in rows if r.get("score")]
    lines = [f"# Blind diagnosis benchmark: results",
             "",
             f"{len(done)} of {n_planned} planned cases scored"
             + (f" ({header_note})" if header_note else "") + ". Generated by "
             "`benchmarks/blind/score.py` (see benchmarks/blind/README.md); every number below is "
             "measured on this run.",
             ""]
    # summary per category
    lines += ["## Summary", "",
              "| truth | cases | correct | correct up to equivalence | true items named | wrong claims | "
              "median param error | true value in 95 % interval | mean time [s] |",
              "|---|---|---|---|---|---|---|---|---|"]
    for cat in CATEGORIES + ("all",):
        sel = [r for r in done if cat == "all" or r["truth"]["category"] == cat]
        if not sel:
            continue
        n_true = sum(len(r["score"]["truth"]) for r in sel)
        n_found = sum(len(r["score"]["found"]) for r in sel)
        errs = [e for r in sel for e in r["score"]["param_errors"].values() if e is not None]
        cov = [c for r in sel for c in r["score"]["covered"].values()]
        times = [r["run"]["seconds"] for r in sel if isinstance(r["run"].get("seconds"), (int, float))]
        lines.append(
            f"| {cat} | {len(sel)} | {sum(r['score']['correct'] for r in sel)} | "
            f"{sum(r['score'].get('equivalent', r['score']['correct']) for r in sel)} | "
            f"{n_found}/{n_true} | {sum(len(r['score']['wrong']) for r in sel)} | "
            f"{(_pct(statistics.median(errs)) if errs else '-')} | "
            f"{(f'{sum(cov)}/{len(cov)}' if cov else '-')} | "
            f"{(f'{statistics.mean(times):.0f}' if times else '-')} |")
    # confusion matrix
    lines += ["", "## Verdicts (rows: truth, columns: verdict)", "",
              "| truth | " + " | ".join(VERDICTS) + " |", "|---|" + "---|" * len(VERDICTS)]
    for cat in CATEGORIES:
        sel = [r for r in done if r["truth"]["category"] == cat]
        counts = [sum(r["score"]["verdict"] == v for r in sel) for v in VERDICTS]
        other = sum(r["score"]["verdict"] not in VERDICTS for r in sel)
        lines.append(f"| {cat} | " + " | ".join(str(c) for c in counts) + " |"
                     + (f" (+{other} other)" if other else ""))
    # per case
    lines += ["", "## Cases", "",
              "| case | seed | truth | NRMSE theta / x (noise-free) | verdict | claimed | correct | "
              "wrong claims | param error | time [s] |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    versions = sorted({str(r["run"].get("diagnosis_version", "unknown")) for r in done})
    if versions:
        lines[4:4] = [f"Diagnosis code (last commit of sim/diagnosis/ at each run): {'; '.join(versions)}.", ""]
    for r in done:
        t, s, run = r["truth"], r["score"], r["run"]
        c = t["concealment_nrmse"]
        sec = run.get("seconds")
        lines.append(
            f"| {t['case']} | {t['case_seed']} | {_fmt_truth(t)} | {c['theta']:.1%} / {c['x']:.1%} | "
            f"{s['verdict']}{'' if run.get('returncode') in (0, None) else ' (exit ' + str(run['returncode']) + ')'} | "
            f"{', '.join(s['claimed']) or '-'} | "
            f"{'yes' if s['correct'] else ('equivalent' if s.get('equivalent') else 'no')}"
            f"{' (truth listed as equally good)' if s.get('missed_listed_as_equally_good') else ''} | "
            f"{', '.join(s['wrong']) or '-'} | "
            f"{_fmt_err({**s['param_errors'], **s.get('equivalent_errors', {})})} | "
            f"{(f'{sec:.0f}' if isinstance(sec, (int, float)) else '-')} |")
    if any(r["score"].get("equivalent") and not r["score"]["correct"] for r in done):
        lines += ["", "`equivalent`: the claim is wrong by name but observationally equivalent: "
                  f"{FLOW_GAIN_CLASS} (the bridge's flow gain) is what the recordings fix; its error "
                  "is then given as `flow_gain` against the true flow gain."]
    failed = [r for r in done if r["score"]["verdict"] == "failed"]
    if failed:
        lines += ["", "## Failed runs", ""]
        for r in failed:
            tail = (r["run"].get("stderr_tail") or "").strip().splitlines()[-3:]
            lines.append(f"- {r['truth']['case']} (seed {r['truth']['case_seed']}): exit "
                         f"{r['run'].get('returncode')}: " + " / ".join(tail))
    return "\n".join(lines) + "\n"


def _update_readme(table: str) -> None:
    text = README.read_text()
    if README_START not in text or README_END not in text:
        return
    head, rest = text.split(README_START, 1)
    _, tail = rest.split(README_END, 1)
    body = table.split("\n", 2)[2].replace("\n## ", "\n### ")   # no page title; sub-headings
    README.write_text(f"{head}{README_START}\n{body}{README_END}{tail}")


def select_cases(out: Path, only: str | None, n: int | None) -> list[Path]:
    cases = sorted(p for p in out.glob("case_*") if (p / "truth.json").exists())
    if not cases:
        raise SystemExit(f"score.py: no cases in {out} (run benchmarks/blind/generate.py first)")
    if only:
        wanted = {w.strip() for w in only.split(",") if w.strip()}
        picked = []
        for p in cases:
            truth = json.loads((p / "truth.json").read_text())
            if p.name in wanted or str(truth.get("case_seed")) in wanted:
                picked.append(p)
        missing = wanted - {p.name for p in picked} - {
            str(json.loads((p / "truth.json").read_text()).get("case_seed")) for p in picked}
        if missing:
            raise SystemExit(f"score.py: --only: no case {', '.join(sorted(missing))} in {out}")
        cases = picked
    return cases[:n] if n else cases


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="score valve2d diagnose on the blind benchmark")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="cases directory (generate.py --out)")
    ap.add_argument("--cases", type=int, default=None, help="score only the first N cases")
    ap.add_argument("--only", default=None, help="comma-separated case names or case seeds")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per diagnosis (default 900)")
    ap.add_argument("--reuse", action="store_true", help="reuse an existing diagnosis.json of a case")
    ap.add_argument("--valve2d", type=Path, default=DEFAULT_VALVE2D, help="the valve2d executable")
    ap.add_argument("--results", type=Path, default=DEFAULT_RESULTS, help="Markdown results file")
    ap.add_argument("--readme", action="store_true", help="also put the tables into benchmarks/blind/README.md")
    args = ap.parse_args(argv)

    cases = select_cases(args.out.resolve(), args.only, args.cases)
    rows = []
    note = f"out={args.out}" + (f", --only {args.only}" if args.only else "") + \
        (f", --cases {args.cases}" if args.cases else "")
    for case_dir in cases:
        truth = json.loads((case_dir / "truth.json").read_text())
        reusing = args.reuse and (case_dir / "diagnosis" / "diagnosis.json").exists()
        print(f"{case_dir.name} (seed {truth['case_seed']}, {truth['category']}): "
              f"{'reusing the saved diagnosis' if reusing else 'diagnosing ...'}", flush=True)
        diag, facts = run_diagnosis(args.valve2d, case_dir, args.timeout, args.reuse)
        score = score_case(truth, diag)
        rows.append({"truth": truth, "run": facts, "score": score})
        sec = facts.get("seconds")
        print(f"  verdict {score['verdict']}, claimed {score['claimed'] or '-'}, truth {score['truth'] or '-'}"
              f", correct {score['correct']}"
              + (f", {sec:.0f} s" if isinstance(sec, (int, float)) else ""), flush=True)
        if score["verdict"] == "failed":
            print("  " + (facts.get("stderr_tail") or "").strip().replace("\n", "\n  ")[-800:], flush=True)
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
