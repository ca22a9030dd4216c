"""Where a benchmark script's table goes: benchmarks/results/NAME.md, also printed."""
from __future__ import annotations

from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def write_result(name: str, text: str) -> Path:
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / f"{name}.md"
    out.write_text(text + "\n")
    print(text)
    return out
