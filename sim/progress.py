"""Progress bars on stderr (tqdm), one home for how every analysis shows them.

A bar is drawn only when asked for and when stderr is a terminal; its total is
the number of ticks the caller will make, and it is cleared when done, so no
result is ever printed on a bar's line. An analysis of several phases (the
diagnosis) shows one bar per phase (`Progress`), each with the total that phase
really has, so a total never jumps or is overrun."""
from __future__ import annotations

import sys

__all__ = ["Progress", "progress_bar"]


def progress_bar(total: int, desc: str, enabled: bool = True, unit: str = "run"):
    """A tqdm bar of `total` ticks on stderr (a no-op bar when disabled or not a terminal)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True,
                disable=True if not enabled else None)


class _Null:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


class Progress:
    """Phases of one analysis: `phase(name, total)` closes the current bar and opens the
    next (a `progress_bar` titled "<prefix>: <name>")."""

    def __init__(self, enabled: bool, prefix: str = "valve2d diagnose"):
        self.enabled = enabled
        self.prefix = prefix
        self._bar = None

    def phase(self, name: str, total: int, unit: str = "run"):
        self.close()
        if not self.enabled or total <= 0:
            self._bar = _Null()
        else:
            self._bar = progress_bar(total, f"{self.prefix}: {name}", unit=unit)
        return self._bar

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
