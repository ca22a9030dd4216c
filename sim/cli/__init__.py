"""The `valve2d` command line: a thin layer over the library.

    valve2d simulate   one run (sine, step, chirp or a command file): recording, video
    valve2d demo       the README's demo on the default valve
    valve2d bode       frequency-response sweeps (sim/frequency.py)
    valve2d audit      the paper audit report (sim/audit.py)
    valve2d steploss   the step-loss map (sim/step_loss.py)
    valve2d diagnose   mismatch diagnosis of a recording set (sim/diagnosis/)
    valve2d sweep      a design or tolerance study from a TOML file (sim/study/)
    valve2d effects    the effects of docs/physics.md section 6, with units and ranges
    valve2d params     the parameters of the parameter sets, with units and ranges

Convention for a subcommand: one module exposing

    configure_parser(parser)   add its options (and description, examples) to an
                               argparse parser; import nothing heavy here
    run(args) -> int           do the work; the exit status

registered in `COMMANDS` by module name. Only the module of the subcommand
being run is imported, so `valve2d --help` imports none of them (start-up in a
few tens of milliseconds). A module missing from the build gives "'NAME' is not
available in this build". Shared options live in `options.py`; the analysis
modules never parse arguments (none of them imports argparse).

Errors: a user mistake is one line `valve2d: error: ...` and exit status 2; a
numerically unstable run its own line and exit 3; Ctrl-C prints
`valve2d: interrupted` and exits 130 (SIGTERM: `terminated`, 143), leaving
earlier outputs as they were (every output is written atomically, sim/io.py).
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import re
import signal
import sys
import threading
from typing import NamedTuple

from ..errors import NumericalInstability, Valve2dError

__all__ = ["COMMANDS", "Command", "build_parser", "main", "version"]


class Command(NamedTuple):
    module: str
    summary: str


#: subcommand -> module with configure_parser(parser) and run(args) -> int
COMMANDS: dict[str, Command] = {
    "simulate": Command("valve2d.sim.cli.simulate", "simulate the valve and write a recording (CSV + sidecar), "
                                                    "optionally a video"),
    "demo": Command("valve2d.sim.cli.demo", "run the README's demo on the default valve into an output folder"),
    "bode": Command("valve2d.sim.cli.bode", "frequency-response sweeps across amplitudes, with the paper's theory"),
    "audit": Command("valve2d.sim.cli.audit", "recompute and check every numeric claim of the paper"),
    "steploss": Command("valve2d.sim.cli.steploss", "map where the stepper loses steps"),
    "diagnose": Command("valve2d.sim.cli.diagnose", "diagnose a mismatch between the model and a recording set"),
    "sweep": Command("valve2d.sim.cli.sweep", "run a design or tolerance study described by a TOML file"),
    "effects": Command("valve2d.sim.cli.effects", "list the effects (docs/physics.md 6) with parameters, units, "
                                                  "defaults and ranges"),
    "params": Command("valve2d.sim.cli.params", "list the valve's parameters with units, defaults and ranges"),
}

_EXAMPLES = """\
examples:
  valve2d simulate --sine 0.25 150 --out run.csv          25 % stroke sine at 150 Hz
  valve2d simulate --step 0.5 --out step.csv --video step.mp4
  valve2d bode --out bode/                                 sine-dwell sweeps, bandwidth table
  valve2d diagnose recordings/ --json d.json --report d.md
  valve2d effects                                          what --effect accepts
  valve2d COMMAND --help                                   options, defaults and examples

Amplitudes are fractions of the full stroke N_0*dtheta (7.2 deg for the paper's valve);
parameters and effects use the names and SI units of docs/physics.md sections 5 and 6.
"""

# a negative number, also in scientific notation or inf/nan, is a value, not an option
_NEGATIVE_NUMBER = re.compile(r"^-(?:(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|inf|infinity|nan)$", re.IGNORECASE)


class Parser(argparse.ArgumentParser):
    """argparse with valve2d's error contract (one line, exit 2) and negative
    numbers such as `-1e-5` read as values."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message):
        raise Valve2dError(message)


class HelpFormatter(argparse.HelpFormatter):
    """Prose wrapped to the terminal, examples (text with line breaks) as written;
    every option's default shown."""

    def _fill_text(self, text, width, indent):
        if "\n" in text.strip():
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("%(default)" in text or "default" in text.lower() or default is None or default is False
                or default is argparse.SUPPRESS or default == [] or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


def version() -> str:
    """The installed package's version (its metadata: pyproject.toml)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _version

    try:
        return _version("valve2d")
    except PackageNotFoundError:     # pragma: no cover - running from a bare source tree
        return "unknown (not installed)"


class _VersionAction(argparse.Action):
    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"valve2d {version()}")
        parser.exit(0)


def _requested(argv) -> str | None:
    """The subcommand named on the command line (the first word not an option)."""
    for word in argv:
        if not word.startswith("-"):
            return word
    return None


def _missing_module(exc: ModuleNotFoundError, module: str) -> bool:
    """Is it the subcommand's module (or a package holding it) that is absent?"""
    return bool(exc.name) and (module == exc.name or module.startswith(exc.name + "."))


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; the options of `command` only are configured (its module imported)."""
    parser = Parser(prog="valve2d", description="Simulation and mismatch diagnosis of the 2D digital servo valve.",
                    epilog=_EXAMPLES)
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=Parser)
    for name, entry in COMMANDS.items():
        p = sub.add_parser(name, help=entry.summary, description=entry.summary[0].upper() + entry.summary[1:] + ".")
        if name != command:
            continue
        try:
            mod = importlib.import_module(entry.module)
        except ModuleNotFoundError as exc:
            if _missing_module(exc, entry.module):
                p.add_argument("_rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
                p.set_defaults(_missing=name)
                continue
            raise
        mod.configure_parser(p)
        p.set_defaults(_run=mod.run)
    return parser


class _Terminated(BaseException):
    """SIGTERM, raised like Ctrl-C so that writers remove their temporary files."""


@contextlib.contextmanager
def _sigterm_unwinds():
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    try:
        args = build_parser(_requested(argv)).parse_args(argv)
        if getattr(args, "_missing", None):
            raise Valve2dError(f"'{args._missing}' is not available in this build")
        from .options import quiet_library_warnings

        with quiet_library_warnings(), _sigterm_unwinds():
            return int(args._run(args) or 0)
    except Valve2dError as exc:
        print(f"valve2d: error: {exc}", file=sys.stderr)
        return 2
    except NumericalInstability as exc:
        print(f"valve2d: error: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("valve2d: interrupted (earlier outputs are left as they were)", file=sys.stderr)
        return 130
    except _Terminated:
        print("valve2d: terminated (earlier outputs are left as they were)", file=sys.stderr)
        return 143
