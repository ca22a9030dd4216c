"""The valves of a study, all drawn up front from the seed.

The study's valves are the grid points (the Cartesian product of `[grid]`, one
point if there is none) times the samples (the rows of `[table]`, or `valves`
draws, or one). Valve i = grid point g, sample s with i = g * samples + s.

Draws: each `[parameters.NAME]` gets probabilities u in (0, 1) for every valve
and the valve's value is the distribution's inverse CDF at u (scipy.stats).
With `sampling = "random"` each parameter has its own stream,
numpy's PCG64 seeded by (seed, crc32(NAME)): adding or removing a parameter does not
change the draws of the others, and valve i's values do not depend on how the
study is run (chunks, backend, resume). With `sampling = "latin-hypercube"`
the u come from scipy's `qmc.LatinHypercube` (one stratum per valve in every
parameter), seeded by `seed`, jointly for all parameters in file order.

Every valve's parameter set is validated (physical ranges, J_s < J_g, h0 < 2 r_d)
before any simulation; a bad draw or table cell is named with its source.
"""
from __future__ import annotations

import csv
import itertools
import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..effects import Effect
from ..errors import Valve2dError
from ..parameters import ValveParameters, parameter_names
from .spec import TABLE_LABEL_COLUMN, TABLE_RECORDINGS_COLUMN, Study, TableSource, unit

_U_CLIP = 1e-12     # probabilities kept inside (0, 1): the inverse CDF is finite there


@dataclass(frozen=True)
class Valve:
    """One valve of a study: its parameters and effects, and where it came from."""

    index: int
    label: str
    params: ValveParameters
    effects: tuple[Effect, ...] = ()
    grid_point: int = 0
    recordings: str | None = None     # a rig's recording set (for the diagnosis)


@dataclass(frozen=True)
class ValveSet:
    valves: tuple[Valve, ...]
    inputs: dict                      # varied parameter -> (n,) values, in column order
    sources: dict                     # varied parameter -> "grid", "table" or the distribution

    def __len__(self) -> int:
        return len(self.valves)


@dataclass(frozen=True)
class MeasuredTable:
    path: Path
    labels: list
    columns: dict                     # parameter -> list of floats
    recordings: list | None
    lines: list                       # file line (CSV) or row number (Parquet) of each row

    @property
    def rows(self) -> int:
        return len(self.labels)

    def where(self, row: int) -> str:
        return f"{self.path} {'line' if self.path.suffix.lower() == '.csv' else 'row'} {self.lines[row]}"


def read_table(source: TableSource) -> MeasuredTable:
    """A table of measured valves: columns named as docs/physics.md section 5 (SI units),
    optional `valve` (label) and `recordings` (a recording set, relative to the table)."""
    path = source.path
    if path.suffix.lower() == ".parquet":
        header, rows, lines = _read_parquet(path)
    else:
        header, rows, lines = _read_csv(path)
    known = set(parameter_names())
    for name in header:
        if name not in known and name not in (TABLE_LABEL_COLUMN, TABLE_RECORDINGS_COLUMN) \
                and name not in source.ignore:
            raise Valve2dError(f"{path}: column '{name}' is not a parameter of docs/physics.md section 5 "
                               f"(nor '{TABLE_LABEL_COLUMN}' or '{TABLE_RECORDINGS_COLUMN}'); "
                               f"list it in [table] ignore to skip it")
    if len(set(header)) != len(header):
        dup = min({h for h in header if header.count(h) > 1})
        raise Valve2dError(f"{path}: column '{dup}' appears twice")
    if not rows:
        raise Valve2dError(f"{path}: the table has no rows (one valve a row)")
    params = [h for h in header if h in known and h not in source.ignore]
    columns = {p: [] for p in params}
    labels, recs = [], [] if TABLE_RECORDINGS_COLUMN in header else None
    for r, (row, line) in enumerate(zip(rows, lines)):
        where = f"{path} {'line' if path.suffix.lower() == '.csv' else 'row'} {line}"
        for p in params:
            cell = row[header.index(p)]
            columns[p].append(_cell_number(cell, where, p))
        label = row[header.index(TABLE_LABEL_COLUMN)] if TABLE_LABEL_COLUMN in header else str(r)
        labels.append(str(label).strip() or str(r))
        if recs is not None:
            rec = str(row[header.index(TABLE_RECORDINGS_COLUMN)] or "").strip()
            if not rec:
                raise Valve2dError(f"{where}, column {TABLE_RECORDINGS_COLUMN}: empty (a recording set directory)")
            rp = Path(rec).expanduser()
            recs.append(str(rp if rp.is_absolute() else path.parent / rp))
    if len(set(labels)) != len(labels):
        dup = next(x for x in labels if labels.count(x) > 1)
        raise Valve2dError(f"{path}: column {TABLE_LABEL_COLUMN}: label '{dup}' names two valves")
    return MeasuredTable(path, labels, columns, recs, lines)


def _cell_number(cell, where: str, name: str) -> float:
    u = unit(name)
    unit_words = f" [{u}]" if u else ""
    if cell is None or (isinstance(cell, str) and not cell.strip()):
        raise Valve2dError(f"{where}, column {name}: empty (a number{unit_words} is needed)")
    if isinstance(cell, bool):
        raise Valve2dError(f"{where}, column {name}: {cell!r} is not a number{unit_words}")
    try:
        v = float(cell)
    except (TypeError, ValueError):
        raise Valve2dError(f"{where}, column {name}: {cell!r} is not a number{unit_words} "
                           f"(SI units, no unit text)") from None
    if not math.isfinite(v):
        raise Valve2dError(f"{where}, column {name}: {cell!r} is not a finite number{unit_words}")
    return v


def _read_csv(path: Path):
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise Valve2dError(f"{path}: empty file (a header of parameter names is needed)") from None
            rows, lines = [], []
            for row in reader:
                if not any(c.strip() for c in row):
                    continue
                if len(row) != len(header):
                    raise Valve2dError(f"{path} line {reader.line_num}: {len(row)} cells, the header has "
                                       f"{len(header)}")
                rows.append(row)
                lines.append(reader.line_num)
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot read the table ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise Valve2dError(f"{path}: the table is not UTF-8 text") from None
    return header, rows, lines


def _read_parquet(path: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except pa.ArrowInvalid as exc:      # not a Parquet file
        raise Valve2dError(f"{path}: not a Parquet file ({exc})") from None
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot read the table ({exc})") from None
    header = list(table.column_names)
    cols = [table.column(h).to_pylist() for h in header]
    rows = [list(r) for r in zip(*cols)] if cols else []
    return header, rows, list(range(1, len(rows) + 1))


# ---------------------------------------------------------------------------
# draws
# ---------------------------------------------------------------------------
def probabilities(study: Study, n: int) -> np.ndarray:
    """(n, n_distributions) probabilities in (0, 1) for the study's distributions."""
    d = len(study.distributions)
    if d == 0:
        return np.empty((n, 0))
    if study.sampling == "latin-hypercube":
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=d, seed=np.random.default_rng(study.seed)).random(n)
    else:
        u = np.column_stack([_stream(study.seed, dist.parameter).random(n) for dist in study.distributions])
    return np.clip(u, _U_CLIP, 1.0 - _U_CLIP)


def _stream(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(zlib.crc32(name.encode()),)))


def valve_set(study: Study) -> ValveSet:
    """Every valve of the study, validated (see the module docstring)."""
    table = read_table(study.table) if study.table is not None else None
    if table is not None:
        for name in table.columns:
            clash = [d.parameter for d in study.distributions if d.parameter == name]
            clash += [g for g, _ in study.grid if g == name] + [f for f, _ in study.fixed if f == name]
            if clash:
                raise Valve2dError(f"{table.path}: column {name} is also set in {study.path}; "
                                   f"a parameter is set in one place")
    n_samples = table.rows if table is not None else (study.valves or 1)
    grid_names = [g for g, _ in study.grid]
    points = list(itertools.product(*[vals for _, vals in study.grid])) or [()]
    n = len(points) * n_samples
    u = probabilities(study, n)
    drawn = {dist.parameter: np.asarray(dist.ppf(u[:, k]), dtype=float)
             for k, dist in enumerate(study.distributions)}

    inputs: dict[str, np.ndarray] = {}
    sources: dict[str, str] = {}
    for g in grid_names:
        k = grid_names.index(g)
        inputs[g] = np.repeat(np.array([pt[k] for pt in points], dtype=float), n_samples)
        sources[g] = "grid"
    if table is not None:
        for name, col in table.columns.items():
            inputs[name] = np.tile(np.asarray(col, dtype=float), len(points))
            sources[name] = "table"
    for dist in study.distributions:
        inputs[dist.parameter] = drawn[dist.parameter]
        sources[dist.parameter] = f"{dist.kind} [parameters.{dist.parameter}]"

    valves = []
    for i in range(n):
        g, s = divmod(i, n_samples)
        values = {name: _typed(name, col[i]) for name, col in inputs.items()}
        try:
            params = study.base.replace(**values)
        except Valve2dError as exc:
            raise Valve2dError(f"{study.path}: valve {i}: {_culprit(exc, values, sources, table, s, i)}"
                               f"{exc}") from None
        label = table.labels[s] if table is not None else str(i)
        rec = table.recordings[s] if table is not None and table.recordings is not None else None
        valves.append(Valve(i, label, params, study.effects, g, rec))
    return ValveSet(tuple(valves), inputs, sources)


def _typed(name: str, value: float):
    return round(value) if name in ("N_0", "Z") else float(value)


def _culprit(exc, values, sources, table, sample, index) -> str:
    """Which source gave the value the error names ('' if none does)."""
    text = str(exc)
    for name in values:
        if f" {name} =" in text or text.startswith(f"{name} ") or f": {name} " in text:
            src = sources[name]
            if src == "table":
                return f"from {table.where(sample)}: "
            if src == "grid":
                return f"from [grid] {name}: "
            hint = ""
            if src.startswith("normal"):
                hint = " (a normal draw can land anywhere: bound it with truncnormal low/high)"
            return f"draw {index} of {src}{hint}: "
    return ""
