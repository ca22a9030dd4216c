"""`valve2d effects`: every effect of the vocabulary (docs/physics.md section 6) with
its parameters, units, defaults and ranges, read from `sim/effects.py` at run time."""
from __future__ import annotations

from ..errors import Valve2dError

__all__ = ["configure_parser", "run", "effects_table"]


def _number(v) -> str:
    return f"{v:g}"


def _default_text(name: str, key: str, default, spec) -> str:
    from ..parameters import PAPER

    if default is not None:
        return _number(default)
    if spec.acts_on == "model" and hasattr(PAPER, key):
        return f"the set's ({_number(getattr(PAPER, key))})"
    return "required"


def effects_table(names=None, indent: str = "") -> str:
    """The vocabulary as text: one block per effect, one line per parameter."""
    from ..effects import VOCABULARY

    chosen = list(VOCABULARY) if not names else list(names)
    unknown = [n for n in chosen if n not in VOCABULARY]
    if unknown:
        raise Valve2dError(f"unknown effect '{unknown[0]}' (known: {', '.join(VOCABULARY)})")
    rows = [("parameter", "unit", "default", "range")]
    blocks = []
    for name in chosen:
        spec = VOCABULARY[name]
        lines = []
        for key, (default, lo, hi, unit) in spec.params.items():
            lines.append((key, unit or "-", _default_text(name, key, default, spec),
                          f"[{_number(lo)}, {_number(hi)}]"))
        blocks.append((name, spec, lines))
        rows += lines
    w = [max(len(r[k]) for r in rows) for k in range(4)]
    out = [f"{indent}{'effect':<22} {'what it adds (acts on)'}",
           f"{indent}  {rows[0][0]:<{w[0]}}  {rows[0][1]:<{w[1]}}  {rows[0][2]:<{w[2]}}  {rows[0][3]}"]
    for name, spec, lines in blocks:
        out.append(f"{indent}{name:<22} {spec.physics} ({spec.acts_on})")
        for key, unit, default, rng in lines:
            out.append(f"{indent}  {key:<{w[0]}}  {unit:<{w[1]}}  {default:<{w[2]}}  {rng}")
    return "\n".join(out)


def configure_parser(p) -> None:
    p.description = ("The effects the nominal model leaves out (docs/physics.md section 6), each switched on "
                     "with --effect NAME:PARAM=VALUE,... in simulate, bode, audit and steploss. A parameter "
                     "marked 'required' must be given; 'the set's' takes the parameter set's value.")
    p.epilog = "examples:\n  valve2d effects\n  valve2d effects rotary_friction coil_lag\n"
    p.add_argument("names", nargs="*", metavar="NAME", help="only these effects (default: all)")


def run(args) -> int:
    print(effects_table(args.names))
    return 0
