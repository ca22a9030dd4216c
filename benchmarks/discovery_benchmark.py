"""Discovery benchmark (issue "Beyond the vocabulary"): what the discovery stage adds to
a 14-recording campaign, and whether it finds the right port and shape.

Each case is the standard campaign (sim/campaign.py: 12 sine dwells, a step, a chirp,
20 kHz, 0.3 % noise) of a valve with one term outside the vocabulary concealed at one
port (the simulator plus the discovery's port mechanism), and a control with
model-form differences only (the truth at a finer step; no stamp lag, which is a
sensor delay now that no time shift is fitted). Every case is
diagnosed by `diagnose()` as `valve2d diagnose` does (the stage runs when a real
mismatch remains, and with --discover on the control); measured: the verdict, the
discovered port and shape against the truth's, the held-out and test NRMSE before
and after, and the time the stage adds (its own wall time, `timing.discovery_s`,
its CPU time and its rollouts) next to the whole diagnosis.

    python benchmarks/discovery_benchmark.py [--quick] [--cases NAME,...] [--out DIR]

Goal: the stage adds at most 2 minutes to a 14-recording campaign on 2 cores. Writes
benchmarks/results/discovery.md and prints it. Wall times depend on the machine's
load: the CPU seconds and rollout counts are the portable figures.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

from valve2d.sim.diagnosis import diagnose
from valve2d.sim.discovery import Term
from valve2d.sim.discovery.campaigns import write_campaign
from valve2d.sim.parameters import PAPER

HERE = Path(__file__).resolve().parent

# name: (valve, concealed terms, true port, true shape)
CASES = {
    "rotor_2z_harmonic": (PAPER, [Term("rotor_torque", "sine", "electrical_angle", 0.006, 2.0, 0.0)],
                          "rotor_torque", "harmonic"),
    "spool_cubic_spring": (PAPER, [Term("spool_torque", "cube", "theta", -15.0)], "spool_torque", "cubic"),
    "coupling_cubic": (PAPER.replace(k_t=3.0), [Term("coupling_torque", "cube", "twist", 1000.0)],
                       "coupling_torque", "cubic"),
    "slide_ripple_330hz": (PAPER, [Term("slide_force", "sine", "time", 150.0, 2 * math.pi * 330.0)],
                           "slide_force", "periodic"),
    "chamber_leak_abs_e": (PAPER, [Term("chamber_flow", "abs", "error", -0.006)], "chamber_flow", "abs"),
    "theta_sensor_play": (PAPER, [Term("sensor_theta", "play", "measured", 1.0, 1.5e-3)], "sensor_theta", "play"),
    "control": (PAPER, [], None, None),
}


def run_case(name, root: Path, quick: bool) -> dict:
    params, terms, port, shape = CASES[name]
    d = root / name
    if d.exists():
        shutil.rmtree(d)
    control = not terms
    write_campaign(d, terms, params=params, seed=4000 + sorted(CASES).index(name), dt=12.5e-6 if control else None)
    t0, c0 = time.perf_counter(), time.process_time()
    res = diagnose(d, quick=quick, progress=False, discover=True if control else None).result
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    disc = res.get("discovery", {})
    found = [e for e in res.get("explanation", []) if e.get("discovered")] or disc.get("candidate", [])
    e = found[0] if found else None
    return {
        "case": name, "truth": "; ".join(f"{t.port} {t.shape} {t.expression()} c={t.coefficient:g}" for t in terms)
        or "none", "true_port": port, "true_shape": shape, "verdict": res["verdict"],
        "vocabulary": [x.get("effect") or x.get("parameter") for x in res.get("explanation", [])
                       if not x.get("discovered")],
        "port": e["port"] if e else None, "shape": e["shape"] if e else None,
        "claimed": bool([x for x in res.get("explanation", []) if x.get("discovered")]),
        "words": e["words"] if e else disc.get("note", ""),
        "heldout": (e["fit"]["heldout_nrmse_before"], e["fit"]["heldout_nrmse_after"]) if e else None,
        "test": (e["fit"]["test_nrmse_before"], e["fit"]["test_nrmse_after"]) if e else None,
        "ran": "ports" in disc, "discovery_s": res["timing"].get("discovery_s", 0.0),
        "discovery_cpu_s": disc.get("cpu_s", 0.0),
        "discovery_rollouts": disc.get("rollouts", 0), "wall_s": wall, "cpu_s": cpu,
        "rollouts": res["timing"]["rollouts"],
    }


def _pct(pair):
    return "-" if not pair or pair[0] is None else f"{100 * pair[0]:.2f} -> {100 * pair[1]:.2f} %"


def table(rows, quick, ncpu) -> str:
    L = ["# Discovery benchmark: results", "",
         f"Measured by `benchmarks/discovery_benchmark.py{' --quick' if quick else ''}` on {ncpu} core(s); "
         "14-recording campaigns (sim/campaign.py plan, 20 kHz, 0.3 % noise). Wall times depend on the "
         "machine's load; CPU seconds (time.process_time) include MuJoCo's rollout threads. Held-out: the "
         "recordings that fitted nothing (selection and test splits); test: those that chose nothing either.",
         "",
         "| case | truth | verdict | discovered port / shape | right port / shape | held-out NRMSE | test NRMSE | "
         "stage wall / CPU [s] | stage rollouts | diagnosis wall / CPU [s] |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        right = "-" if r["true_port"] is None else (
            f"{'yes' if r['port'] == r['true_port'] else 'no'} / {'yes' if r['shape'] == r['true_shape'] else 'no'}")
        got = f"{r['port']} / {r['shape']}" + ("" if r["claimed"] or not r["port"] else " (candidate)") \
            if r["port"] else "none"
        if r["true_port"] is None:
            right = "clean" if not r["port"] else "FALSE CLAIM"
        L.append(f"| {r['case']} | {r['truth']} | {r['verdict']} | {got} | {right} | {_pct(r['heldout'])} | "
                 f"{_pct(r['test'])} | {r['discovery_s']:.1f} / {r['discovery_cpu_s']:.1f} | "
                 f"{r['discovery_rollouts']} | "
                 f"{r['wall_s']:.0f} / {r['cpu_s']:.0f} |")
    oov = [r for r in rows if r["true_port"]]
    L += ["", f"Right port: {sum(r['port'] == r['true_port'] for r in oov)}/{len(oov)}; right port and shape: "
          f"{sum(r['port'] == r['true_port'] and r['shape'] == r['true_shape'] for r in oov)}/{len(oov)}; "
          f"held-out improved: {sum(bool(r['heldout']) and r['heldout'][1] < r['heldout'][0] for r in oov)}/{len(oov)};"
          f" false claims on the control: {sum(bool(r['port']) for r in rows if not r['true_port'])}.",
          f"Stage wall time: max {max(r['discovery_s'] for r in rows):.1f} s, mean "
          f"{sum(r['discovery_s'] for r in rows) / len(rows):.1f} s; stage CPU time: max "
          f"{max(r['discovery_cpu_s'] for r in rows):.1f} s (goal: at most 120 s of wall time on 2 cores).", ""]
    for r in rows:
        L.append(f"- {r['case']}: {r['words']}" + (f" (vocabulary: {', '.join(r['vocabulary'])})"
                                                   if r["vocabulary"] else ""))
    return "\n".join(L) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the diagnosis's --quick")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated case names")
    ap.add_argument("--out", default=None, help="where the campaigns go (default: a temporary directory)")
    args = ap.parse_args()
    names = [c for c in args.cases.split(",") if c]
    unknown = [c for c in names if c not in CASES]
    if unknown:
        raise SystemExit(f"unknown case '{unknown[0]}' (known: {', '.join(CASES)})")
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="discovery_bench_"))
    root.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in names:
        rows.append(run_case(name, root, args.quick))
        print(json.dumps({k: rows[-1][k] for k in ("case", "verdict", "port", "shape", "discovery_s", "wall_s")}),
              flush=True)
    text = table(rows, args.quick, os.cpu_count())
    out = HERE / "results" / "discovery.md"
    out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
