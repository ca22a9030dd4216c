"""User-facing errors: one line, naming the problem (file, column, value, unit)."""

__all__ = ["Valve2dError", "NumericalInstability"]


class Valve2dError(ValueError):
    """A mistake in the user's input; the CLI prints it as one line and exits 2."""


class NumericalInstability(RuntimeError):
    """The integration blew up (non-finite state); the message says where."""
