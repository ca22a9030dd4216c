"""`valve2d params`: every parameter of the parameter sets (docs/physics.md section 5)
with its unit, its value in each set and its valid range, read from
`sim/parameters.py` at run time."""
from __future__ import annotations

from ..errors import Valve2dError

__all__ = ["configure_parser", "run", "params_table"]


def params_table(sets=None, indent: str = "") -> str:
    """The parameters as text: name, unit, the value in each set, range."""
    from ..parameters import _RANGES, PARAMETER_SETS, parameter_names

    chosen = list(PARAMETER_SETS) if not sets else list(sets)
    for s in chosen:
        if s not in PARAMETER_SETS:
            raise Valve2dError(f"unknown parameter set '{s}' (known: {', '.join(PARAMETER_SETS)})")
    rows = [("parameter", "unit", *chosen, "range")]
    for name in parameter_names():
        lo, hi, unit = _RANGES.get(name, (None, None, ""))
        values = [f"{getattr(PARAMETER_SETS[s], name):g}" for s in chosen]
        rng = f"[{lo:g}, {hi:g}]" if lo is not None else "-"
        rows.append((name, unit or "-", *values, rng))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    return "\n".join(indent + "  ".join(f"{c:<{w}}" for c, w in zip(r, widths)).rstrip() for r in rows)


def configure_parser(p) -> None:
    p.description = ("The valve's parameters (docs/physics.md section 5): SI units, angles in radians, the "
                     "value in each named set (--param-set) and the range a value must lie in "
                     "(--set NAME=VALUE, --params FILE).")
    p.epilog = "examples:\n  valve2d params\n  valve2d params paper\n"
    p.add_argument("sets", nargs="*", metavar="SET", help="only these parameter sets (default: all)")


def run(args) -> int:
    print(params_table(args.sets))
    return 0
