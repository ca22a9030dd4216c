"""One discovered term end to end: the figure and the numbers of the README's example.

A 14-recording campaign (sim/campaign.py's plan: sine dwells at 10-100 % stroke and
20-200 Hz, a step, a chirp; 20 kHz; noise 0.3 % of full scale) of a valve whose stepper
has a torque ripple at twice the electrical frequency, 6 mN m * sin(2 Z theta_r): a
second harmonic of the torque-angle curve (unequal phases, a magnetised tooth), not in
the vocabulary of docs/physics.md section 6 (whose detent is the 4 Z harmonic). The
campaign is diagnosed as `valve2d diagnose` does; the figure shows the recordings, the
residual before (nominal model) and after (with the discovered term), the term against
the concealed truth, and the held-out and test NRMSE per recording.

    python benchmarks/discovery_example.py [--out DIR] [--campaign DIR]

Writes DIR/discovery_example.png, DIR/discovery_example.md (the numbers) and
DIR/discovered_model.json (default DIR: benchmarks/results/discovery_example); the
recordings go to a temporary directory unless --campaign DIR, the diagnosis's report
and JSON beside them.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from valve2d.sim.diagnosis import diagnose
from valve2d.sim.diagnosis.report import write_report
from valve2d.sim.diagnosis.residuals import predicted_on_grid
from valve2d.sim.discovery import Term
from valve2d.sim.discovery.campaigns import write_campaign
from valve2d.sim.parameters import PAPER
from valve2d.sim.report.plots import pyplot, save

HERE = Path(__file__).resolve().parent
TRUTH = Term("rotor_torque", "sine", "electrical_angle", 0.006, 2.0, 0.0)
SEED = 8008


def figure(outcome, entry, path: Path) -> None:
    plt = pyplot()
    res = outcome.result
    d = res["discovery"]
    names = {tg.info.name: tg for tg in outcome.targets}
    # the recording the term changes most
    gains = [(b.excess.excess_nrmse ** 2 - outcome.final_eval.blocks[k].excess.excess_nrmse ** 2, k)
             for k, b in outcome.nominal_eval.blocks.items() if k[1] == "theta"]
    _, (i, sig) = max(gains)
    tg = outcome.targets[i]
    f0 = tg.info.frequency_hz or 50.0
    k = outcome.compared.index(i)           # predictions are kept for the compared recordings
    nom = predicted_on_grid(tg, outcome.nominal_preds[k], sig, outcome.nominal_eval.shift)
    fin = predicted_on_grid(tg, outcome.final_preds[k], sig, outcome.final_eval.shift)
    deg = 180 / math.pi
    fig, ax = plt.subplots(2, 2, figsize=(12, 7.2))
    a = ax[0, 0]
    t, rec = tg.grid, tg.to_grid(tg.recorded[sig])
    m = t >= t[-1] - 3.0 / f0
    a.plot(t[m] * 1e3, rec[m] * deg, color="0.6", lw=0.8, label="recorded")
    a.plot(t[m] * 1e3, nom[m] * deg, color="tab:blue", lw=1.2, label="nominal model")
    a.plot(t[m] * 1e3, fin[m] * deg, color="tab:red", lw=1.2, ls="--", label="with the discovered term")
    a.set_title(f"{tg.info.label}: spool angle theta", fontsize=10)
    a.set_xlabel("t [ms]")
    a.set_ylabel("theta [deg]")
    a.legend(fontsize=8)
    a = ax[1, 0]
    a.plot(t[m] * 1e3, tg.band.apply(rec - nom)[m] * deg, color="tab:blue", lw=1.0,
           label="recorded - nominal")
    a.plot(t[m] * 1e3, tg.band.apply(rec - fin)[m] * deg, color="tab:red", lw=1.0,
           label="recorded - discovered model")
    sigma = tg.noise["theta"].sigma_per_sample
    a.set_title(f"residual below {tg.band.cutoff_hz:g} Hz (noise {100 * sigma / PAPER.full_stroke:.1f} "
                f"% of full scale per sample)", fontsize=10)
    a.set_xlabel("t [ms]")
    a.set_ylabel("theta residual [deg]")
    a.legend(fontsize=8)
    a = ax[0, 1]
    z = np.linspace(0, 2 * math.pi, 400)           # one tooth pitch of the electrical angle
    p = entry["params"]
    a.plot(z * deg, 1e3 * TRUTH.coefficient * np.sin(TRUTH.p1 * z + TRUTH.p2), color="k", lw=1.0, ls=":",
           label="concealed truth")
    a.plot(z * deg, 1e3 * p["amplitude"] * np.sin(p["multiple"] * z + p["phase"]), color="tab:red", lw=1.4,
           label="discovered")
    lo, hi = entry["interval95"]["amplitude"]
    a.fill_between(z * deg, 1e3 * lo * np.sin(p["multiple"] * z + p["phase"]),
                   1e3 * hi * np.sin(p["multiple"] * z + p["phase"]), color="tab:red", alpha=0.2, label="95 %")
    a.set_title("the term: torque on the rotor against its electrical angle Z theta_r", fontsize=10)
    a.set_xlabel("Z theta_r [deg] (one tooth pitch)")
    a.set_ylabel("torque [mN m]")
    a.legend(fontsize=8)
    a = ax[1, 1]
    rows = [(name, split) for split in ("selection", "test") for name in d["splits"][split]]
    before = [100 * outcome.nominal_eval.blocks[names[n].index, "theta"].excess.nrmse for n, _ in rows]
    after = [100 * outcome.final_eval.blocks[names[n].index, "theta"].excess.nrmse for n, _ in rows]
    x = np.arange(len(rows))
    a.bar(x - 0.2, before, 0.4, color="tab:blue", label="nominal")
    a.bar(x + 0.2, after, 0.4, color="tab:red", label="discovered model")
    a.set_xticks(x, [f"{names[n].info.label}\n({s})" for n, s in rows], rotation=60, fontsize=6.5, ha="right")
    a.set_ylabel("theta NRMSE [%] (noise included)")
    a.set_title("recordings that took no part in fitting the term", fontsize=10)
    a.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(HERE / "results" / "discovery_example"))
    ap.add_argument("--campaign", default=None, help="where the recordings go (default: a temporary directory)")
    args = ap.parse_args()
    out = Path(args.out)
    campaign = Path(args.campaign) if args.campaign else Path(tempfile.mkdtemp(prefix="discovery_example_"))
    if campaign.exists():
        shutil.rmtree(campaign)
    out.mkdir(parents=True, exist_ok=True)
    write_campaign(campaign, [TRUTH], seed=SEED)
    t0 = time.perf_counter()
    outcome = diagnose(campaign, progress=False)
    wall = time.perf_counter() - t0
    res = outcome.result
    report = campaign.parent / f"{campaign.name}_diagnosis" / "diagnosis.md"
    report.parent.mkdir(parents=True, exist_ok=True)
    write_report(outcome, report, str(campaign), json_path=report.with_suffix(".json"))
    shutil.copy(report.with_name("diagnosis_discovered.json"), out / "discovered_model.json")
    entries = [e for e in res["explanation"] if e.get("discovered")]
    if not entries:
        raise SystemExit(f"nothing discovered: {res['verdict']}: {res['discovery'].get('note')}")
    [entry] = entries
    figure(outcome, entry, out / "discovery_example.png")
    f = entry["fit"]
    d = res["discovery"]
    lines = [
        "# One discovered term end to end (benchmarks/discovery_example.py)", "",
        f"Concealed: {TRUTH.coefficient * 1e3:g} mN m * {TRUTH.expression()} on the rotor "
        f"(noise-free change of the set: see the nominal NRMSE below, which includes 0.3 % noise).", "",
        f"- nominal NRMSE (set): theta {100 * res['mismatch']['nrmse']['theta']:.2f} %, "
        f"x {100 * res['mismatch']['nrmse']['x']:.2f} %",
        f"- verdict: `{res['verdict']}`; {res.get('verdict_note', '')}",
        f"- discovered: {entry['words']}",
        f"- amplitude {1e3 * entry['params']['amplitude']:.3f} mN m, 95 % "
        f"[{1e3 * entry['interval95']['amplitude'][0]:.3f}, {1e3 * entry['interval95']['amplitude'][1]:.3f}]; "
        f"phase {math.degrees(entry['params']['phase']):.1f} deg",
        f"- NRMSE (set) {100 * f['nrmse_before']:.2f} % -> {100 * f['nrmse_after']:.2f} %; held-out (selection "
        f"and test: {', '.join(d['splits']['selection'] + d['splits']['test'])}) "
        f"{100 * f['heldout_nrmse_before']:.2f} % -> "
        f"{100 * f['heldout_nrmse_after']:.2f} %; test ({', '.join(d['splits']['test'])}) "
        f"{100 * f['test_nrmse_before']:.2f} % -> {100 * f['test_nrmse_after']:.2f} %",
        "- resembles: " + "; ".join(f"{r['effect']} (correlation {r['correlation']:.2f}; {r['why_rejected']})"
                                     for r in entry.get("resembles", [])),
        "- remaining: " + ("; ".join(r["signature"] for r in res.get("remaining", []))
                           or "no structure the noise does not explain"),
        f"- the whole diagnosis {wall:.0f} s wall, the discovery stage {res['timing'].get('discovery_s')} s "
        f"({d['rollouts']} rollouts); {len(d['judged'])} candidate models refitted, library of {d['library_size']}",
    ]
    (out / "discovery_example.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps({k: entry[k] for k in ("port", "shape", "term", "params", "interval95")}, indent=1))


if __name__ == "__main__":
    main()
