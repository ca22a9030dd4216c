"""The discovery section of the diagnosis report (Markdown), from the JSON."""
from __future__ import annotations


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.2f} %"


def _g(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def markdown(result: dict) -> str:
    """The section for `result` (the diagnosis JSON with its `discovery` part)."""
    d = result.get("discovery")
    if d is None:
        return ""
    L = ["## 4. Beyond the vocabulary: discovered terms\n"]
    if "ports" not in d:
        L.append(d.get("note", "") + "\n")
        return "\n".join(L)
    L.append("Missing physics enters at a port; a port is searched when it can reach the residual "
             "(docs/physics.md 12.1). Each candidate's sensitivity is one rollout with a small coefficient on it; "
             "the residual is regressed on them sparsely (STLSQ), the best few candidate models are refitted in "
             "rollouts and judged on the selection recordings by the vocabulary's rule (plus an improvement beyond "
             "the model-form tolerance); the test recordings only report.\n")
    s = d["splits"]
    L.append(f"Fit: {', '.join(s['fit'])}. Selection: {', '.join(s['selection']) or '-'}. "
             f"Test: {', '.join(s['test']) or '-'}. {d.get('splits_note', '')}\n")
    L.append("| port | reach | score | why |")
    L.append("|---|---|---|---|")
    for p in d["ports"]:
        L.append(f"| {p['port']} | {100 * p['reach']:.0f} % | {p.get('score', p['reach']):.2f} | {p['why']} |")
    L.append("")
    for ln in d.get("lines", []):
        L.append(f"- a line at {ln['frequency_hz']:.5g} Hz in {', '.join(ln['recordings'])} "
                 f"(not a harmonic of their commands, not mains)")
    L.append(f"\nLibrary: {d['library_size']} candidate terms; {len(d['candidate_models'])} candidate models from "
             f"the regression; {len(d['judged'])} refitted and judged:\n")
    L.append("| terms | ports | parameters | fit score | held-out before | held-out after | accepted | why |")
    L.append("|---|---|---|---|---|---|---|---|")
    for j in d["judged"]:
        L.append(f"| {'; '.join(j['terms']) or '-'} | {j['ports']} | {j['parameters']} | {_g(j['fit_score'])} | "
                 f"{_g(j['heldout_score_before'])} | {_g(j['heldout_score'])} | {'yes' if j['accepted'] else 'no'} | "
                 f"{j['why']} |")
    L.append("")
    entries = [e for e in result.get("explanation", []) if e.get("discovered")] or d.get("candidate", [])
    if not entries:
        L.append(f"**Nothing discovered**: {d.get('note', '')}\n")
        return "\n".join(L)
    claimed = any(e.get("discovered") for e in result.get("explanation", []))
    L.append("### Discovered (outside the vocabulary: not an effect of docs/physics.md section 6)\n"
             if claimed else "### Candidate (discovered, not enough to claim)\n")
    for e in entries:
        iv = "; ".join(f"{k} 95 % [{_g(v[0])}, {_g(v[1])}] {e['units'].get(k, '')}".rstrip()
                       for k, v in e["interval95"].items())
        L.append(f"**{e['words']}** — port `{e['port']}`, shape `{e['shape']}`, term `{e['term']}`; {iv}")
        f = e["fit"]
        L.append(f"\n- NRMSE (set) {_pct(f['nrmse_before'])} -> {_pct(f['nrmse_after'])}; held-out (selection) "
                 f"{_pct(f['heldout_nrmse_before'])} -> {_pct(f['heldout_nrmse_after'])}; test "
                 f"{_pct(f['test_nrmse_before'])} -> {_pct(f['test_nrmse_after'])}")
        L.append(f"- judged: {e['judged']}")
        L.append(f"- evidence: {e['evidence']}")
        for r in e.get("resembles", []):
            L.append(f"- resembles `{r['effect']}` (correlation {r['correlation']:.2f} of their sensitivities); "
                     f"the vocabulary stage: {r['why_rejected']}")
        for a in e.get("equally_good", []):
            L.append(f"- **equally good**: {'; '.join(a['terms'])} at {', '.join(a['ports'])} (held-out score "
                     f"{_g(a['heldout_score'])}): {a['note']}")
        L.append("")
    rem = d.get("remaining", [])
    L.append("What remains: " + ("nothing beyond noise and tolerance." if not rem else
                                  "; ".join(f"{r['signal']} on {r['scope']}: excess {_pct(r['excess_nrmse'])}"
                                            for r in rem)) + "\n")
    return "\n".join(L)
