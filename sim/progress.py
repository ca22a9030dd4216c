"""Progress bars on stderr (tqdm), one home for how every analysis shows them.

A bar is drawn only when asked for and when stderr is a terminal; its total is
the number of ticks the caller will make, and it is cleared when done, so no
result is ever printed on a bar's line."""
from __future__ import annotations

import sys

__all__ = ["progress_bar"]


def progress_bar(total: int, desc: str, enabled: bool = True, unit: str = "run"):
    """A tqdm bar of `total` ticks on stderr (a no-op bar when disabled or not a terminal)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True,
                disable=True if not enabled else None)
