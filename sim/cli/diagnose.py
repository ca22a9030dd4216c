"""`valve2d diagnose DIR`: mismatch diagnosis of a recording set (sim/diagnosis/).

    valve2d diagnose DIR [--params FILE] [--json OUT.json] [--report OUT.md] [--seed N] [--quick] [--discover]

Writes the Markdown report (figures beside it, default diagnosis.md) and, with
--json, the machine-readable result of docs/recordings.md; prints the verdict
with every fitted value in its unit. Every output path is checked before the
analysis starts.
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
explained (effects of `valve2d effects` or recalibrated parameters, with 95 % intervals)
or unexplained (with where the residual lives).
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
                   help="run the discovery stage (terms outside the vocabulary, docs/physics.md 12) even when the "
                        "vocabulary explains the set; it runs anyway when a real mismatch remains")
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


def _value(v: float, unit: str) -> str:
    return f"{v:.4g} {unit}".rstrip()


def verdict_line(res: dict) -> str:
    """The one-line verdict: effects with values and 95 % intervals, recalibrations, units given."""
    line = f"verdict: {res['verdict']}"
    for e in res.get("explanation", []):
        if e.get("discovered"):
            line += f"; discovered at the {e['port']} port: {e['words']}"
            continue
        name = e["effect"]
        known = not e.get("discovered", False)
        parts = []
        for k, v in e["params"].items():
            unit = unit_of(k, name) if known else ""
            lo, hi = e.get("interval95", {}).get(k, (None, None))
            ci = f" (95 %: {lo:.4g} to {hi:.4g}{(' ' + unit) if unit else ''})" if lo is not None else ""
            parts.append(f"{k} = {_value(v, unit)}{ci}")
        line += "; " + name + (" " + ", ".join(parts) if parts else "")
    for k, v in res.get("recalibrated", {}).items():
        line += f"; recalibrate {k} = {_value(v, unit_of(k))}"
    return line


def _as_dict(result) -> dict:
    """The docs/recordings.md result as a dict (a dict, or an object with to_json())."""
    if isinstance(result, dict):
        return result
    data = result.to_json()
    if isinstance(data, str):
        import json

        data = json.loads(data)
    return data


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
    from ..diagnosis.report import write_json, write_report

    outcome = diagnose(args.directory, params_file=args.params, seed=args.seed, quick=args.quick,
                       progress=progress_enabled(args), discover=True if args.discover else None)
    # the report shows discovered entries in their own section; the discovered model is written beside it
    from ..discovery.cli_hook import write_discovery

    written = write_discovery(outcome, Path(args.report), args.directory, write_report)
    if args.json:
        written.append(write_json(outcome.result, Path(args.json)))
    res = _as_dict(outcome.result)
    print(verdict_line(res))
    t = res["timing"]
    print(f"{t['rollouts']} rollouts in {t['wall_s']:.1f} s; wrote {', '.join(str(w) for w in written)}",
          file=sys.stdout)
    return 0
