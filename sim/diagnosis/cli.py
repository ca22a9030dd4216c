"""`valve2d diagnose DIR`: mismatch diagnosis of a recording set.

    valve2d diagnose DIR [--params FILE] [--json OUT.json] [--report OUT.md] [--seed N] [--quick]

Writes the Markdown report (figures beside it, default diagnosis.md) and, with
--json, the machine-readable result of docs/recordings.md; prints the verdict.
"""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import Valve2dError

__all__ = ["configure_parser", "run"]


def configure_parser(p) -> None:
    p.add_argument("directory", metavar="DIR", help="recording set: *.csv with optional *.json sidecars")
    p.add_argument("--params", metavar="FILE",
                   help="TOML or JSON parameter file overriding the sidecars' nominal parameters")
    p.add_argument("--json", metavar="OUT.json", help="write the machine-readable diagnosis")
    p.add_argument("--report", metavar="OUT.md", default="diagnosis.md",
                   help="Markdown report; PNG figures are written beside it (default: diagnosis.md)")
    p.add_argument("--seed", type=int, default=0, help="seed of the extra fit starts (default 0)")
    p.add_argument("--quick", action="store_true", help="coarser screening grids and shorter fits")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args) -> int:
    from .engine import diagnose
    from .report import write_json, write_report

    if args.seed < 0:
        raise Valve2dError(f"--seed {args.seed} must be a non-negative integer")
    outcome = diagnose(args.directory, params_file=args.params, seed=args.seed, quick=args.quick,
                       progress=not args.no_progress)
    written = write_report(outcome, Path(args.report), args.directory)
    if args.json:
        written.append(write_json(outcome.result, Path(args.json)))
    res = outcome.result
    line = f"verdict: {res['verdict']}"

    def num(v):
        return "-" if v is None else f"{v:.4g}"
    for e in res.get("explanation", []):
        line += "; " + e["effect"] + " " + ", ".join(
            f"{k} = {num(v)} [{num(e['interval95'][k][0])}, {num(e['interval95'][k][1])}]"
            for k, v in e["params"].items())
    if res.get("remaining") and res["verdict"] == "explained":
        line += f"; partial: {len(res['remaining'])} structure(s) remain"
    for k, v in res.get("recalibrated", {}).items():
        line += f"; recalibrate {k} = {v:.4g}"
    print(line)
    t = res["timing"]
    print(f"{t['rollouts']} rollouts in {t['wall_s']:.1f} s; wrote {', '.join(str(w) for w in written)}",
          file=sys.stdout)
    return 0
