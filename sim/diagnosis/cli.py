"""`valve2d diagnose DIR`: mismatch diagnosis of a recording set.

    valve2d diagnose DIR [--params FILE] [--json OUT.json] [--report OUT.md] [--seed N] [--quick] [--discover]

Writes the Markdown report (figures beside it, default diagnosis.md) and, with
--json, the machine-readable result of docs/recordings.md; prints the verdict.
"""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import Valve2dError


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
    p.add_argument("--discover", action="store_true",
                   help="run the discovery stage (terms outside the vocabulary, docs/physics.md 12) even when the "
                        "vocabulary explains the set; it runs anyway when a real mismatch remains")


def run(args) -> int:
    from .engine import diagnose
    from .report import write_json, write_report

    if args.seed < 0:
        raise Valve2dError(f"--seed {args.seed} must be a non-negative integer")
    outcome = diagnose(args.directory, params_file=args.params, seed=args.seed, quick=args.quick,
                       progress=not args.no_progress, discover=True if args.discover else None)
    # --- discovery (docs/physics.md 12; cli hook, to re-apply on merge): the report shows the
    # discovered entries in their own section, the discovered model is written beside it ---
    from ..discovery.cli_hook import write_discovery

    written = write_discovery(outcome, Path(args.report), args.directory, write_report)
    if args.json:
        written.append(write_json(outcome.result, Path(args.json)))
    res = outcome.result
    line = f"verdict: {res['verdict']}"
    for e in res.get("explanation", []):
        if e.get("discovered"):
            line += f"; discovered at the {e['port']} port: {e['words']}"
            continue
        line += "; " + e["effect"] + " " + ", ".join(
            f"{k} = {v:.4g} [{e['interval95'][k][0]:.4g}, {e['interval95'][k][1]:.4g}]" for k, v in e["params"].items())
    for k, v in res.get("recalibrated", {}).items():
        line += f"; recalibrate {k} = {v:.4g}"
    print(line)
    t = res["timing"]
    print(f"{t['rollouts']} rollouts in {t['wall_s']:.1f} s; wrote {', '.join(str(w) for w in written)}",
          file=sys.stdout)
    return 0
