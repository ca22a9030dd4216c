"""`valve2d diagnose DIR`: mismatch diagnosis of a recording set (sim/diagnosis/).

    valve2d diagnose DIR [--params FILE] [--json OUT.json] [--report OUT.md] [--seed N] [--quick] [--discover]

Writes the Markdown report (figures beside it, default diagnosis.md) and, with
--json, the machine-readable result of docs/recordings.md; prints the verdict
with every fitted value in its unit. When the discovery stage finds a model
(docs/physics.md 12) it is written beside the report as OUT_discovered.json,
the file `valve2d simulate --discovered` replays. Every output path is checked
before the analysis starts; the outputs are renamed into place together.
"""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import Valve2dError
from .options import add_progress_argument, check_output_file, progress_enabled

__all__ = ["configure_parser", "run", "verdict_line", "unit_of"]

_EXAMPLES = """\
examples:
  valve2d diagnose campaign/recordings --json d.json --report d.md
  valve2d diagnose rig/ --params rig.toml --quick
  valve2d diagnose rig/ --seed 3 --no-progress

DIR holds one test campaign on one valve: *.csv recordings (t [s], u [rad], theta [rad],
x [m]) with optional *.json sidecars (docs/recordings.md). The verdict is no_mismatch,
explained (effects of `valve2d effects`, recalibrated parameters or terms discovered outside
the vocabulary and labelled so, with 95 % intervals; "partial" when structure remains),
unexplained (with where the residual lives and what it looks like) or not_testable.
"""


def configure_parser(p) -> None:
    p.description = ("Diagnose a mismatch between the model and a recording set: is there one, where, and which "
                     "left-out effect or recalibration explains it on held-out recordings.")
    p.epilog = _EXAMPLES
    p.add_argument("directory", metavar="DIR", help="recording set: *.csv with optional *.json sidecars")
    p.add_argument("--params", metavar="FILE",
                   help="TOML or JSON parameter file overriding the sidecars' nominal parameters")
    p.add_argument("--json", metavar="OUT.json", help="write the machine-readable diagnosis (docs/recordings.md)")
    p.add_argument("--report", metavar="OUT.md", default="diagnosis.md",
                   help="Markdown report; PNG figures are written beside it as OUT_*.png (default: diagnosis.md)")
    p.add_argument("--seed", type=int, default=0, help="seed of the extra fit starts")
    p.add_argument("--quick", action="store_true", help="coarser screening grids and shorter fits")
    p.add_argument("--discover", action="store_true",
                   help="run the discovery stage (terms outside the vocabulary, docs/physics.md 12) also on a set "
                        "without mismatch; it runs anyway on every set with one, also when the vocabulary explains it")
    add_progress_argument(p)


def unit_of(name: str, effect: str | None = None) -> str:
    """The unit of an effect's parameter (sim/effects.py) or of a nominal parameter
    (sim/parameters.py); '' when dimensionless or unknown."""
    from ..effects import VOCABULARY
    from ..parameters import _RANGES

    spec = VOCABULARY.get(effect) if effect else None
    if spec is not None and name in spec.params:
        return spec.params[name][3]
    return _RANGES.get(name, (None, None, ""))[2]


def _value(v, unit: str) -> str:
    return "-" if v is None else f"{v:.4g} {unit}".rstrip()


def verdict_line(res: dict) -> str:
    """The one-line verdict: effects with values and 95 % intervals, recalibrations, units
    given; discovered terms in words; an explicitly partial explanation says so; a set that
    cannot be tested says why."""
    line = f"verdict: {res['verdict']}"
    if res["verdict"] == "not_testable":
        return line + (f" ({res['verdict_note']})" if res.get("verdict_note") else "")
    for e in res.get("explanation", []):
        if e.get("discovered"):
            line += f"; discovered at the {e['port']} port: {e['words']}"
            continue
        name = e["effect"]
        parts = []
        for k, v in e["params"].items():
            unit = unit_of(k, name)
            lo, hi = e.get("interval95", {}).get(k, (None, None))
            ci = (f" (95 %: {_value(lo, '')} to {_value(hi, '')}{(' ' + unit) if unit else ''})"
                  if lo is not None or hi is not None else "")
            parts.append(f"{k} = {_value(v, unit)}{ci}")
        line += "; " + name + (" " + ", ".join(parts) if parts else "")
    for k, v in res.get("recalibrated", {}).items():
        line += f"; recalibrate {k} = {_value(v, unit_of(k))}"
    if res["verdict"] == "explained" and res.get("remaining"):
        line += f"; partial: {len(res['remaining'])} structure(s) remain"
    return line


def _check_outputs(args) -> None:
    report = Path(args.report)
    check_output_file(report, "report")
    if args.json:
        if Path(args.json).resolve() == report.resolve():
            raise Valve2dError(f"--json {args.json} is the report's own path")
        check_output_file(args.json, "JSON output")


def run(args) -> int:
    if args.seed < 0:
        raise Valve2dError(f"--seed {args.seed} must be a non-negative integer")
    _check_outputs(args)
    from ..diagnosis import diagnose
    from ..diagnosis.report import write_report

    outcome = diagnose(args.directory, params_file=args.params, seed=args.seed, quick=args.quick,
                       progress=progress_enabled(args), discover=True if args.discover else None)
    # the report, its figures, the discovered model beside it and the JSON: all or nothing
    written = write_report(outcome, Path(args.report), args.directory, json_path=args.json)
    res = outcome.result
    print(verdict_line(res))
    t = res["timing"]
    print(f"{t['rollouts']} rollouts in {t['wall_s']:.1f} s; wrote {', '.join(str(w) for w in written)}",
          file=sys.stdout)
    return 0
