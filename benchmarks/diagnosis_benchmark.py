"""Diagnosis cost: wall and CPU time per 14-recording campaign, rollouts, integration
steps, and the share of wall time spent outside MuJoCo stepping.

Campaigns (sim/campaign.py, generated into a temporary folder):

- `demo`: the README demo (14 recordings at 20 kHz, white noise 0.3 % of full
  scale, rotary friction concealed), the campaign the old timings were taken on;
- `rig-control`, `rig-friction`: the same plan drawn like a rig's (sim/campaign.py
  RigNuisances: offsets, 50 Hz hum and harmonics, coloured noise, a 12-bit
  quantization, 10 kHz), without and with the concealed friction;
- `rig-lag`: coil_lag of 80 us, rig-like.

MuJoCo stepping is the time spent inside `mujoco.rollout.Rollout.rollout` (timed
by wrapping it); everything else (model building, the controller schedule,
residuals, noise, structure, fits, report-free bookkeeping) is "outside". The
machine is shared: take wall-clock numbers from a quiet machine; CPU seconds and
step counts are comparable anywhere. "CPU outside stepping" is the process's CPU
time minus the CPU time it spent inside the rollouts (every thread), the outside
work as a loaded machine cannot distort it.

    .venv/bin/python benchmarks/diagnosis_benchmark.py [--cases demo rig-control ...] [--quick] [--repeat N]

Writes benchmarks/results/diagnosis.md.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import mujoco.rollout

from valve2d.sim import campaign as C
from valve2d.sim.diagnosis import diagnose
from valve2d.sim.effects import Effect

HERE = Path(__file__).resolve().parent
RIG = C.RigNuisances(offset_frac=0.01, hum_frac=(0.004, 0.0015, 0.001), mains_hz=50.0, white_frac=0.002,
                     red_frac=0.003, red_corner_hz=80.0, quantization_frac=2.0 / 4096)
CASES = {
    "demo": dict(effects=C.DEMO_EFFECTS, nuisances=None, sample_rate_hz=20000.0),
    "rig-control": dict(effects=(), nuisances=RIG, sample_rate_hz=10000.0),
    "rig-friction": dict(effects=C.DEMO_EFFECTS, nuisances=RIG, sample_rate_hz=10000.0),
    "rig-lag": dict(effects=(Effect("coil_lag", {"tau_e": 8e-5}),), nuisances=RIG, sample_rate_hz=10000.0),
}


class _StepClock:
    """Accumulates the wall time spent inside MuJoCo's rollout."""

    def __init__(self):
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self.calls = 0
        self._orig = mujoco.rollout.Rollout.rollout

    def __enter__(self):
        clock = self

        def timed(this, *args, **kwargs):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return clock._orig(this, *args, **kwargs)
            finally:
                clock.seconds += time.perf_counter() - t0
                clock.cpu_seconds += time.process_time() - c0
                clock.calls += 1
        mujoco.rollout.Rollout.rollout = timed
        return self

    def __exit__(self, *exc):
        mujoco.rollout.Rollout.rollout = self._orig


def run_case(name: str, root: Path, quick: bool, seed: int) -> dict:
    spec = CASES[name]
    folder = root / f"{name}-{seed}"
    C.generate_campaign(folder, effects=spec["effects"], seed=seed, sample_rate_hz=spec["sample_rate_hz"],
                        nuisances=spec["nuisances"])
    with _StepClock() as clock:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        res = diagnose(folder, quick=quick, progress=False).result
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    t = res["timing"]
    claims = [e["effect"] for e in res["explanation"]] + list(res["recalibrated"])
    return {"case": name, "seed": seed, "verdict": res["verdict"], "claims": claims, "remaining": len(res["remaining"]),
            "wall_s": wall, "cpu_s": cpu, "stepping_s": clock.seconds, "outside_share": 1.0 - clock.seconds / wall,
            "outside_cpu_s": cpu - clock.cpu_seconds,
            "rollouts": t["rollouts"], "steps": t["simulated_steps"], "recordings": len(res["recordings"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--quick", action="store_true", help="diagnose with --quick")
    ap.add_argument("--repeat", type=int, default=1, help="campaigns per case (different noise seeds)")
    ap.add_argument("--results", type=Path, default=HERE / "results" / "diagnosis.md")
    args = ap.parse_args(argv)
    rows = []
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.cases:
            for k in range(args.repeat):
                row = run_case(name, Path(tmp), args.quick, 100 + k)
                rows.append(row)
                claims = ",".join(row["claims"]) or "-"
                print(f"{row['case']:13s} seed {row['seed']}: {row['verdict']:12s} {claims:20s} "
                      f"wall {row['wall_s']:6.1f} s  cpu {row['cpu_s']:6.1f} s  stepping {row['stepping_s']:6.1f} s  "
                      f"outside {100 * row['outside_share']:4.0f} % (cpu {row['outside_cpu_s']:5.1f} s)  "
                      f"rollouts {row['rollouts']:5d}  "
                      f"steps {row['steps']:,}",
                      flush=True)
    n = len(rows)
    mean = lambda k: sum(r[k] for r in rows) / n  # noqa: E731
    lines = ["# Diagnosis cost (benchmarks/diagnosis_benchmark.py)", "",
             f"{n} campaign(s) of 14 recordings, {'quick' if args.quick else 'full'} diagnosis, "
             f"{os.cpu_count()} cores, load average {load:.1f} at the start; wall time on a shared machine is an "
             "upper bound" + (" (CPU below wall: the rollouts did not get both cores)"
                              if sum(r["cpu_s"] for r in rows) < sum(r["wall_s"] for r in rows) else "") + ".", "",
             "| case | seed | verdict | claims | wall [s] | CPU [s] | MuJoCo stepping [s] | outside stepping "
             "| CPU outside stepping [s] | rollouts | steps |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['seed']} | {r['verdict']} | {', '.join(r['claims']) or '-'} | "
                     f"{r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['stepping_s']:.1f} | "
                     f"{100 * r['outside_share']:.0f} % | {r['outside_cpu_s']:.1f} | "
                     f"{r['rollouts']} | {r['steps']:,} |")
    outside = 1 - sum(r["stepping_s"] for r in rows) / sum(r["wall_s"] for r in rows)
    lines += ["", f"Mean wall {mean('wall_s'):.1f} s, CPU {mean('cpu_s'):.1f} s, outside stepping "
                  f"{100 * outside:.0f} % of wall time ({mean('outside_cpu_s'):.1f} CPU s), "
                  f"{mean('rollouts'):.0f} rollouts and {mean('steps') / 1e6:.2f} M steps per campaign.", ""]
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text("\n".join(lines))
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
