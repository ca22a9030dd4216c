"""Numbers as text, and tables as CSV files (atomic)."""
from __future__ import annotations

import csv
import io as _io
import math
from pathlib import Path

from ..io import write_text

__all__ = ["pct", "fmt", "md_cell", "write_table_csv"]


def pct(v, digits: int = 2) -> str:
    """A fraction as a percentage, '-' when missing or not finite."""
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.{digits}f} %"


def fmt(v, digits: int = 3, missing: str = "n/a") -> str:
    """A number to `digits` significant digits, `missing` when None or not finite."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return missing
    return f"{v:.{digits}g}"


def md_cell(text) -> str:
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def write_table_csv(path, columns: dict, integer_columns=()) -> Path:
    """Columns of equal length as a CSV (8 significant digits; `integer_columns` as
    integers), written atomically."""
    names = list(columns)
    n = len(columns[names[0]]) if names else 0
    buf = _io.StringIO()
    w = csv.writer(buf)              # csv's own line ends (\r\n), as before
    w.writerow(names)
    ints = set(integer_columns)
    for i in range(n):
        w.writerow([int(columns[k][i]) if k in ints else f"{float(columns[k][i]):.8g}" for k in names])
    return write_text(path, buf.getvalue())
