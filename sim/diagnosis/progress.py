"""Progress of a diagnosis on stderr: one bar per phase, each with the total the
phase really has (recordings replayed, hypotheses screened, candidates fitted,
experiments simulated), so a total never jumps or is overrun; bars disappear
when their phase ends, so nothing else shares their line."""
from __future__ import annotations

import sys

__all__ = ["Progress"]


class _Null:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


class Progress:
    """`phase(name, total)` closes the current bar and opens the next."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self._bar = None

    def phase(self, name: str, total: int, unit: str = "run"):
        self.close()
        if not self.enabled or total <= 0:
            self._bar = _Null()
            return self._bar
        from tqdm import tqdm

        self._bar = tqdm(total=total, unit=unit, desc=f"valve2d diagnose: {name}", file=sys.stderr, leave=False,
                         dynamic_ncols=True)
        return self._bar

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
