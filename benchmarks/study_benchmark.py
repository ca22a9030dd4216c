"""Study benchmark (issue 10, item 5): a tolerance study on the local engine and on Ray.

Runs docs/studies/tolerance.toml (h0, J_g, T_m, C_d drawn; bandwidth at 25 % and
100 % stroke) with `--valves N` valves (default 1000), twice, in fresh output
folders:

1. `--engine local`: this process, chunk after chunk, each chunk's dwells on
   MuJoCo's rollout threads (all cores);
2. `--engine ray`: a local Ray cluster started by `ray.init()` (its start-up
   measured apart), one actor per core, single-threaded rollouts.

It checks that the two result tables are identical and prints a Markdown table:
wall and CPU times, the per-valve cost on one core, Ray's overhead against local
(goal: at most 15 %, start-up included and not), and Ray's measured per-task
overhead (from the driver's submitting a chunk to having its result, less the
chunk's compute time in the actor).

Then a paper estimate of the same study, and of one 1000 times larger, on 100
nodes of 32 cores (3200 actors), from these measurements alone:

    tasks = ceil(N / c),  waves = ceil(tasks / 3200)
    compute = waves * (c * t_valve + o_task)          t_valve: CPU per valve on one core
    driver  = tasks * t_driver                        t_driver: the driver's serial work per task
                                                      (fetch the result, submit the next, write the part)
    T(c)    = t_start + max(compute, driver)          minimised over the chunk size c

t_start is the measured local start-up (ray.init and the actors' first model
compile), an optimistic stand-in for joining a running 100-node cluster; the
cores are assumed as fast as this machine's and the driver's work serial.

    python benchmarks/study_benchmark.py [--valves N] [--chunk-size C] [--workers W] [--skip-ray]

The machine should be quiet: wall times on a shared machine say little (CPU
seconds are printed beside them).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from valve2d.sim.study import load_study, run_study

HERE = Path(__file__).resolve().parent
STUDY = HERE.parent / "docs" / "studies" / "tolerance.toml"
GOAL_OVERHEAD = 0.15
CLUSTER_NODES, CORES_PER_NODE = 100, 32


def timed_run(study, out: Path, **kwargs):
    cpu, wall = time.process_time(), time.perf_counter()
    run = run_study(study, out=out, progress=False, summary=False, **kwargs)
    return run, time.perf_counter() - wall, time.process_time() - cpu


def estimate(n_valves: int, workers: int, t_valve: float, o_task: float, t_driver: float, t_start: float):
    """(chunk size, tasks, waves, compute_s, driver_s, total_s) of the best chunk size."""
    best = None
    for c in sorted({1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, max(1, math.ceil(n_valves / workers))}):
        tasks = math.ceil(n_valves / c)
        waves = math.ceil(tasks / workers)
        compute = waves * (c * t_valve + o_task)
        driver = tasks * t_driver
        total = t_start + max(compute, driver)
        if best is None or total < best[-1]:
            best = (c, tasks, waves, compute, driver, total)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--valves", type=int, default=1000, help="valves in the study (default 1000)")
    ap.add_argument("--chunk-size", type=int, default=None,
                    help="valves per chunk (default: the study's 20, fewer if that leaves < 4 chunks per worker)")
    ap.add_argument("--workers", type=int, default=None, help="threads / actors (default: all cores)")
    ap.add_argument("--skip-ray", action="store_true", help="local engine only")
    args = ap.parse_args(argv)
    if args.valves < 1:
        ap.error("--valves must be at least 1")
    study = dataclasses.replace(load_study(STUDY), valves=args.valves)
    cores = args.workers or os.cpu_count() or 1
    if args.chunk_size is None:     # at least 4 chunks per worker, at most the study's chunk size
        args.chunk_size = min(study.chunk_size, max(1, args.valves // (4 * cores)))

    with tempfile.TemporaryDirectory(prefix="valve2d-study-bench-") as tmp:
        tmp = Path(tmp)
        local, local_wall, local_cpu = timed_run(study, tmp / "local", engine="local", workers=args.workers,
                                                 chunk_size=args.chunk_size)
        import pyarrow.parquet as pq

        local_table = pq.read_table(local.results)
        ray_stats = None
        if not args.skip_ray:
            ray_run, ray_wall, ray_driver_cpu = timed_run(study, tmp / "ray", engine="ray", workers=args.workers,
                                                          chunk_size=args.chunk_size)
            identical = pq.read_table(ray_run.results).equals(local_table)
            ray_stats = (ray_run, ray_wall, ray_driver_cpu, identical)

    n = args.valves
    bw = {k: np.array(local_table.column(f"bandwidth_{k}_hz").to_pylist()) for k in ("25pct", "100pct")}
    dwells = sum(np.array(local_table.column(f"bandwidth_{k}_dwells").to_pylist()).sum() for k in bw)
    failures = sum(bool(f) for f in local_table.column("failure").to_pylist())
    print(f"## Study benchmark: {n} valves of docs/studies/tolerance.toml (bandwidth at 25 % and 100 % stroke)\n")
    print(f"{os.cpu_count()} cores; {len(local.timings)} chunks of {local.timings[0]['valves']} valves; "
          f"{dwells} sine dwells in all ({dwells / (2 * n):.1f} per search); {failures} failed valves; "
          f"f_-3dB at 25 %: {np.nanmean(bw['25pct']):.1f} +- {np.nanstd(bw['25pct']):.1f} Hz, "
          f"at 100 %: {np.nanmean(bw['100pct']):.2f} +- {np.nanstd(bw['100pct']):.2f} Hz\n")

    def ms(x):
        return f"{1e3 * x:.1f}"

    local_valve_cpu = sum(t["cpu_s"] for t in local.timings) / n
    rows = [("wall, total [s]", f"{local_wall:.1f}"), ("of which engine start-up [s]", f"{local.setup_s:.1f}"),
            ("wall, chunks [s]", f"{local.compute_s:.1f}"),
            ("CPU [s] (local: the process; Ray: driver + chunks in the actors)", f"{local_cpu:.1f}"),
            ("CPU per valve [ms]", ms(local_valve_cpu)),
            ("driver: serial work per chunk (fetch, submit, part write) [ms]",
             ms(np.mean([t["driver_s"] for t in local.timings])))]
    cols = ["local"]
    verdict = ""
    if ray_stats is not None:
        ray_run, ray_wall, ray_driver_cpu, identical = ray_stats
        worker_cpu = sum(t["cpu_s"] for t in ray_run.timings)
        t_valve = worker_cpu / n
        o_task = float(np.mean([t["latency_s"] - t["wall_s"] for t in ray_run.timings]))
        t_driver = float(np.mean([t["driver_s"] for t in ray_run.timings]))
        over_total = ray_wall / local_wall - 1.0
        over_chunks = ray_run.compute_s / local.compute_s - 1.0
        cols.append("Ray (local cluster)")
        extra = [f"{ray_wall:.1f}", f"{ray_run.setup_s:.1f}", f"{ray_run.compute_s:.1f}",
                 f"{ray_driver_cpu + worker_cpu:.1f}", ms(t_valve),
                 ms(t_driver)]
        rows = [(name, v, e) for (name, v), e in zip(rows, extra)]
        rows += [("Ray over local, total", "", f"{100 * over_total:+.1f} %"),
                 ("Ray over local, chunks only", "", f"{100 * over_chunks:+.1f} %"),
                 ("Ray per-task overhead [ms]", "", ms(o_task)),
                 ("results identical", "", "yes" if identical else "NO")]
        ok = over_total <= GOAL_OVERHEAD
        verdict = (f"Ray's overhead {100 * over_total:+.1f} % over local, start-up included "
                   f"({100 * over_chunks:+.1f} % without): goal <= {100 * GOAL_OVERHEAD:.0f} % "
                   f"{'met' if ok else 'NOT met'}")
    print("| quantity | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r[: len(cols) + 1]) + " |")
    if verdict:
        print(f"\n{verdict}\n")
        workers = CLUSTER_NODES * CORES_PER_NODE
        print(f"### Paper estimate on {CLUSTER_NODES} nodes x {CORES_PER_NODE} cores ({workers} actors)\n")
        print(f"from t_valve = {ms(t_valve)} ms CPU per valve on one core, o_task = {ms(o_task)} ms per task, "
              f"t_driver = {ms(t_driver)} ms per task (the driver's fetch, submit and part write), "
              f"t_start = {ray_run.setup_s:.1f} s\n")
        print("| valves | chunk size | tasks | waves | compute [s] | driver [s] | estimate [s] | one core [s] |")
        print("|---|---|---|---|---|---|---|---|")
        for size in (n, 1000 * n):
            c, tasks, waves, compute, driver, total = estimate(size, workers, t_valve, o_task, t_driver,
                                                               ray_run.setup_s)
            print(f"| {size} | {c} | {tasks} | {waves} | {compute:.2f} | {driver:.2f} | {total:.1f} "
                  f"| {size * t_valve:.0f} |")
        if not identical:
            print("valve2d: the local and Ray results differ", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
