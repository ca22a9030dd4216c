"""Moved: the command line is the package `sim/cli/` (`valve2d simulate` is
`sim/cli/simulate.py`, the shared valve options `sim/cli/options.py`). These names
stay importable from here."""
from .cli.options import add_valve_arguments, valve_from_args  # noqa: F401
from .cli.simulate import command_from_args, configure_parser, run  # noqa: F401

__all__ = ["add_valve_arguments", "valve_from_args", "command_from_args", "configure_parser", "run"]
