"""Behaviour check for diagnosis speed-ups: run `valve2d diagnose` on a fixed set
of recording folders and compare the outputs of two code versions.

    # once, before the change: the benchmark's campaigns (seed 100) plus any folders
    .venv/bin/python benchmarks/diagnosis_equivalence.py generate /tmp/eq/campaigns
    .venv/bin/python benchmarks/diagnosis_equivalence.py run /tmp/eq/before /tmp/eq/campaigns/* /tmp/cases/*
    # after the change, on the same folders
    .venv/bin/python benchmarks/diagnosis_equivalence.py run /tmp/eq/after /tmp/eq/campaigns/* /tmp/cases/*
    .venv/bin/python benchmarks/diagnosis_equivalence.py compare /tmp/eq/before /tmp/eq/after

`run` calls the CLI (`python -m valve2d.sim.cli diagnose DIR --json --report`) once
per folder, in a fresh process, so nothing is shared between diagnoses. `compare`
diffs every JSON written (the diagnosis and a discovered model, if any) with the
`timing` section and the discovery's `wall_s` and `cpu_s` left out, and the Markdown reports with the lines that state
times left out. Floats are compared exactly; a difference is listed with its
relative size, so a reordered sum (~1e-16) is told apart from a changed result.
The campaigns are generated once and reused, so a change to the simulator cannot
change the data the two versions read.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TIME_LINE = re.compile(r"^Wall time [0-9.]+ s, ")   # the report's timing line (report.py)


def generate(out: Path, seed: int) -> None:
    sys.path.insert(0, str(HERE))
    from diagnosis_benchmark import CASES

    from valve2d.sim import campaign as C

    for name, spec in CASES.items():
        C.generate_campaign(out / name, effects=spec["effects"], seed=seed, sample_rate_hz=spec["sample_rate_hz"],
                            nuisances=spec["nuisances"])
        print(f"generated {out / name}")


def run(out: Path, folders: list[Path]) -> int:
    out.mkdir(parents=True, exist_ok=True)
    rc = 0
    for folder in folders:
        dest = out / folder.name
        dest.mkdir(exist_ok=True)
        cmd = [sys.executable, "-m", "valve2d.sim.cli", "diagnose", str(folder), "--json", str(dest / "diagnosis.json"),
               "--report", str(dest / "report.md"), "--no-progress"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        (dest / "stdout.txt").write_text(proc.stdout)
        (dest / "stderr.txt").write_text(proc.stderr)
        print(f"{folder.name:14s} rc {proc.returncode}  wall {wall:6.1f} s", flush=True)
        rc |= proc.returncode
    return rc


def _diff(a, b, path: str, out: list) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append((path + "/" + str(k), "missing on one side", None))
            else:
                _diff(a[k], b[k], path + "/" + str(k), out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append((path, f"length {len(a)} != {len(b)}", None))
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, f"{path}[{i}]", out)
    elif isinstance(a, float) and isinstance(b, float):
        if a != b and not (a != a and b != b):
            rel = abs(a - b) / max(abs(a), abs(b))
            out.append((path, f"{a!r} != {b!r}", rel))
    elif a != b:
        out.append((path, f"{a!r} != {b!r}", None))


TIMING_KEYS = {"timing", "wall_s", "cpu_s"}     # the diagnosis's timing section, the discovery's times


def _strip_timing(doc):
    if isinstance(doc, dict):
        return {k: _strip_timing(v) for k, v in doc.items() if k not in TIMING_KEYS}
    if isinstance(doc, list):
        return [_strip_timing(v) for v in doc]
    return doc


def compare(before: Path, after: Path) -> int:
    worst, bad = 0.0, 0
    for case in sorted(p for p in before.iterdir() if p.is_dir()):
        other = after / case.name
        diffs = []
        for f in sorted(case.glob("*.json")):
            g = other / f.name
            if not g.exists():
                diffs.append((f.name, "missing after", None))
                continue
            _diff(_strip_timing(json.loads(f.read_text())), _strip_timing(json.loads(g.read_text())), f.name, diffs)
        for f in sorted(case.glob("*.md")):
            g = other / f.name
            la = [x for x in f.read_text().splitlines() if not TIME_LINE.search(x)]
            lb = [x for x in g.read_text().splitlines() if not TIME_LINE.search(x)] if g.exists() else []
            if la != lb:
                n = sum(1 for x, y in zip(la, lb) if x != y) + abs(len(la) - len(lb))
                diffs.append((f.name, f"{n} report line(s) differ", None))
        for path, what, rel in diffs:
            print(f"  {case.name}: {path}: {what}" + (f"  (relative {rel:.1e})" if rel is not None else ""))
            if rel is None:
                bad += 1
            else:
                worst = max(worst, rel)
        print(f"{case.name:14s} {'identical' if not diffs else f'{len(diffs)} difference(s)'}")
    print(f"structural/text differences: {bad}; largest relative float difference: {worst:.1e}")
    return 1 if bad or worst > 0 else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate")
    g.add_argument("out", type=Path)
    g.add_argument("--seed", type=int, default=100)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("folders", type=Path, nargs="+")
    c = sub.add_parser("compare")
    c.add_argument("before", type=Path)
    c.add_argument("after", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "generate":
        generate(args.out, args.seed)
        return 0
    if args.cmd == "run":
        return run(args.out, args.folders)
    return compare(args.before, args.after)


if __name__ == "__main__":
    sys.exit(main())
