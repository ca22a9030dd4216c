"""Bode benchmark (issue "Frequency response"), all measured in one run.

1. Wall-clock time of the default `valve2d bode` (4 amplitudes x 30 frequencies,
   CSV and both figures included) and of its sweep alone (goal: <= 10 s on the
   2-core machine).
2. Speed-up of batching: the same runs in one `simulate_batch` call (rollout
   threads on all cores, equal step counts grouped) against a loop of one run
   per call on one thread.
3. Accuracy: every point of the default sweep (at the certified step,
   model.DEFAULT_TIMESTEP_S) against the same point at a tenfold smaller timestep
   (goal: within 0.2 dB and 2 deg).

    python benchmarks/bode_benchmark.py  [--quick]

Writes benchmarks/results/bode.md and prints it (`--quick`: one repeat, no file).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from valve2d.sim import frequency as fr
from valve2d.sim.cli import main as cli_main
from valve2d.sim.model import DEFAULT_TIMESTEP_S
from valve2d.sim.simulate import simulate_batch

HERE = Path(__file__).resolve().parent
GOAL_WALL_S = 10.0
GOAL_DB, GOAL_DEG = 0.2, 2.0


def best_of(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def wall_clock(repeats):
    with tempfile.TemporaryDirectory() as tmp:
        cli = best_of(lambda: cli_main(["bode", "--out", tmp, "--no-progress"]), repeats)
    sweep = best_of(lambda: fr.sweep(progress=False), repeats)
    return cli, sweep


def batching(repeats):
    runs, _, _ = fr.plan_runs()
    steps = sum(int(round(r.duration / DEFAULT_TIMESTEP_S)) for r in runs)
    groups = len({int(round(r.duration / DEFAULT_TIMESTEP_S)) for r in runs})
    batched = best_of(lambda: simulate_batch(runs), repeats)

    def loop():
        for r in runs:
            simulate_batch([r], nthread=1)

    looped = best_of(loop, 1)
    return len(runs), groups, steps, batched, looped


def accuracy():
    fine_dt = DEFAULT_TIMESTEP_S / 10
    base = fr.sweep(progress=False)
    rows = []
    worst = []
    for a in base.amplitudes:
        ref = fr.sweep(amplitudes=(a,), dt=fine_dt, progress=False)   # one amplitude at a time: memory
        idx = base.indices(a)
        ridx = ref.indices(a)
        h, href = base.response[idx], ref.response[ridx]
        d_db = 20 * np.log10(np.abs(h / href))
        d_deg = np.degrees(np.angle(h / href))
        f = base.frequency_hz[idx]
        bad = (np.abs(d_db) > GOAL_DB) | (np.abs(d_deg) > GOAL_DEG)
        i_db, i_deg = int(np.argmax(np.abs(d_db))), int(np.argmax(np.abs(d_deg)))
        rows.append(dict(amp=a, max_db=d_db[i_db], f_db=f[i_db], max_deg=d_deg[i_deg], f_deg=f[i_deg],
                         outside=int(bad.sum()), n=len(f),
                         bw=fr.bandwidth(base, a), bw_ref=fr.bandwidth(ref, a),
                         slips=int(base.slips[idx].sum()), slips_ref=int(ref.slips[ridx].sum())))
        for k in np.nonzero(bad)[0]:
            worst.append((a, f[k], d_db[k], d_deg[k]))
    return fine_dt, rows, worst


def report(wall, batch, acc, load) -> str:
    cli, sweep = wall
    n_runs, groups, steps, batched, looped = batch
    fine_dt, rows, worst = acc
    lines = [
        "# Bode benchmark",
        "",
        f"Machine: {os.cpu_count()} cores; default sweep = 4 amplitudes x 30 frequencies "
        f"(5 Hz to 950 Hz), pwm, dt = {DEFAULT_TIMESTEP_S * 1e6:g} us. Load average (1 min) "
        f"before / after: {load[0]:.2f} / {load[1]:.2f} (the machine is shared: timings are upper bounds).",
        "",
        "## Wall-clock time (best of repeats)",
        "",
        "| what | wall [s] | goal |",
        "|---|---|---|",
        f"| `valve2d bode --out DIR` (sweep, CSV, 2 figures) | {cli:.2f} | <= {GOAL_WALL_S:g} s |",
        f"| `frequency.sweep()` alone | {sweep:.2f} | |",
        "",
        "## Batching",
        "",
        f"{n_runs} runs, {steps:,} integration steps in all, {groups} distinct step counts (batch groups).",
        "",
        "| how | wall [s] | speed-up |",
        "|---|---|---|",
        f"| one `simulate_batch` call, all cores | {batched:.2f} | {looped / batched:.2f}x |",
        f"| loop, one run per call, nthread=1 | {looped:.2f} | 1 |",
        "",
        f"## Accuracy against dt = {fine_dt * 1e6:g} us (goal: every point within {GOAL_DB:g} dB "
        f"and {GOAL_DEG:g} deg)",
        "",
        "| amplitude | max gain error [dB] (at Hz) | max phase error [deg] (at Hz) | points outside | "
        "f_-3dB dt / dt/10 [Hz] | slips dt / dt/10 |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {100 * r['amp']:g} % | {r['max_db']:+.3f} ({r['f_db']:.0f}) | {r['max_deg']:+.2f} ({r['f_deg']:.0f}) "
            f"| {r['outside']}/{r['n']} | {r['bw'][0]:.1f} / {r['bw_ref'][0]:.1f} | {r['slips']} / {r['slips_ref']} |")
    if worst:
        lines += ["", "Points outside the goal (amplitude, Hz, dB, deg): " + "; ".join(
            f"{100 * a:g} % {f:.0f} Hz {db:+.3f} dB {deg:+.2f} deg" for a, f, db, deg in worst)]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one repeat, no results file")
    args = ap.parse_args()
    repeats = 1 if args.quick else 3
    load_before = os.getloadavg()[0]
    wall = wall_clock(repeats)
    batch = batching(repeats)
    acc = accuracy()
    text = report(wall, batch, acc, (load_before, os.getloadavg()[0]))
    print(text)
    if not args.quick:
        out = HERE / "results"
        out.mkdir(exist_ok=True)
        (out / "bode.md").write_text(text)
        print(f"wrote {out / 'bode.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
