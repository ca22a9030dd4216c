"""The `valve2d` command line.

    valve2d simulate   one run (sine, step, chirp or a CSV command), CSV/sidecar, video
    valve2d demo       the README's demo on the default valve
    valve2d bode       frequency-response sweeps (sim/frequency.py)
    valve2d audit      the paper audit report (sim/audit.py)
    valve2d steploss   the step-loss map (sim/step_loss.py)
    valve2d diagnose   mismatch diagnosis of a recording set (sim/diagnosis/)

A user mistake prints one line `valve2d: error: ...` and exits 2; a numerically
unstable run prints its own line and exits 3.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from .errors import NumericalInstability, Valve2dError

# subcommand -> module providing configure_parser(parser) and run(args) -> int
_SUBCOMMANDS = {
    "simulate": ("valve2d.sim.simulate_cli", "simulate the valve and write a recording"),
    "demo": ("valve2d.sim.demo", "run the demo on the default valve into an output folder"),
    "bode": ("valve2d.sim.frequency", "frequency-response sweeps across amplitudes"),
    "audit": ("valve2d.sim.audit", "reproduce and check every numeric claim of the paper"),
    "steploss": ("valve2d.sim.step_loss", "map where the stepper loses steps"),
    "diagnose": ("valve2d.sim.diagnosis.cli", "diagnose a mismatch between model and recordings"),
    "sweep": ("valve2d.sim.study.cli", "run a design or tolerance study of many valves (local or Ray)"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own convention)
        raise Valve2dError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="valve2d", description="Simulation and diagnosis of the 2D digital servo valve")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (module, help_text) in _SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("valve2d"):
                p.set_defaults(_missing=name)
                continue
            raise
        mod.configure_parser(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if getattr(args, "_missing", None):
            raise Valve2dError(f"'{args._missing}' is not available in this build")
        return int(args._run(args) or 0)
    except Valve2dError as exc:
        print(f"valve2d: error: {exc}", file=sys.stderr)
        return 2
    except NumericalInstability as exc:
        print(f"valve2d: error: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("valve2d: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
