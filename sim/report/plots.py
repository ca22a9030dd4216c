"""matplotlib for reports: headless, imported only when a figure is drawn."""
from __future__ import annotations

from pathlib import Path

from ..io import save_figure

__all__ = ["pyplot", "save"]


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path, dpi: int = 110) -> Path:
    """Save a figure atomically (sim/io.py) and close it."""
    try:
        return save_figure(fig, path, dpi=dpi)
    finally:
        pyplot().close(fig)
