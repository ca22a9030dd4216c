"""Recordings: CSV files (t, u, theta, x; SI) with an optional JSON sidecar of the
same stem (docs/recordings.md).

Reading validates everything a user can get wrong and says what, where, and in
which unit, in one line (`Valve2dError`): any bytes, any header, any numbers give
a valid `Recording` or that line, never a traceback (tests/test_recording_fuzz.py).
Signals are held against the valve's scale (`scale.py`, docs/physics.md section
11): angles in degrees and displacements in millimetres are caught from their
size against the full stroke.

Writing is atomic (`io.py`) and the pair is committed as a journal, under the
folder's lock (so two concurrent writers leave one writer's complete pair):

    1. the new sidecar, marked incomplete (`PENDING_KEY`), replaces the old one;
    2. the new CSV replaces the old one;
    3. the new sidecar, unmarked, replaces the marked one.

A writer stopped anywhere between 1 and 3 (SIGKILL, power loss) leaves a marked
sidecar, which the reader refuses in one line: a new CSV never sits silently
beside an old sidecar, nor an old CSV beside a new one. The sidecar's final
bytes depend only on what it says (nothing of the CSV's content), so the same
sidecar is written for the same run. Numbers are written in Python's shortest
round-trip form, so write -> read returns the very same floats.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .effects import Effect, effects_from_list
from .errors import Valve2dError
from .io import commit, folder_lock, jsonable, pause_point, stage
from .parameters import PAPER, ValveParameters
from .scale import check_command, check_measured_angle, check_measured_displacement

__all__ = ["Recording", "read_recording", "read_recording_set", "write_recording", "result_sidecar",
           "effects_of", "read_command", "SIGNAL_COLUMNS", "PENDING_KEY", "is_finite"]

SIGNAL_COLUMNS = ("t", "u", "theta", "x")
#: present in a sidecar only while (or if interrupted while) its pair is being committed
PENDING_KEY = "valve2d_write_incomplete"
_ROWS_PER_CHUNK = 4096


@dataclass
class Recording:
    path: Path
    t: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    u: np.ndarray | None
    experiment: str = "digital"
    params: ValveParameters = PAPER
    param_overrides: dict = field(default_factory=dict)
    description: str = ""
    sidecar: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)   # other numeric columns, by name

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def command(self):
        """The input to replay: u(t) for `digital`, the imposed theta(t) for `valve`."""
        from .commands import Sampled

        return Sampled(self.t, self.theta if self.experiment == "valve" else self.u)


def _fail(path, msg):
    raise Valve2dError(f"{path}: {msg}")


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------
def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except IsADirectoryError:
        _fail(path, "is a folder, not a CSV file")
    except OSError as exc:
        _fail(path, f"cannot read ({exc.strerror or exc})")


def _decode(path: Path, data: bytes) -> str:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        _fail(path, f"not a UTF-8 text CSV file (undecodable byte at offset {exc.start})")
    if "\x00" in text:
        _fail(path, f"not a text CSV file (NUL byte at offset {text.index(chr(0))})")
    return text


def _table(path: Path, text: str) -> tuple[list[str], list[list[str]]]:
    """Header and data rows of a CSV text (blank lines skipped)."""
    try:
        rows = list(csv.reader(line for line in text.splitlines() if line.strip()))
    except csv.Error as exc:
        _fail(path, f"not a readable CSV file ({exc})")
    if not rows:
        _fail(path, "empty file (expected a header row t,u,theta,x and data)")
    header = [h.strip() for h in rows[0]]
    seen = set()
    for k, name in enumerate(header):
        if not name:
            _fail(path, f"header column {k + 1} has no name (header: {','.join(header)})")
        if name in seen:
            _fail(path, f"column '{name}' appears twice in the header")
        seen.add(name)
    return header, rows[1:]


def _column(path: Path, rows: list[list[str]], k: int, name: str, width: int, strict: bool):
    """Column k as floats; `strict`: a non-number is an error, else the column is dropped (None)."""
    if all(len(row) == width for row in rows):
        try:        # float() strips the whitespace str.strip() does: the same values as the loop below
            return np.fromiter((float(row[k]) for row in rows), dtype=float, count=len(rows))
        except (ValueError, OverflowError):
            pass    # the loop below finds the row and says what it is
    values = np.empty(len(rows))
    for r, row in enumerate(rows):
        if len(row) != width:
            _fail(path, f"row {r + 2} has {len(row)} fields, header has {width}")
        cell = row[k].strip()
        try:
            values[r] = float(cell)
        except (ValueError, OverflowError):
            if strict:
                shown = cell if len(cell) <= 40 else cell[:37] + "..."
                _fail(path, f"row {r + 2}, column '{name}': '{shown}' is not a number")
            return None
    return values


def _check_time(path: Path, t: np.ndarray) -> None:
    dt = np.diff(t)
    if (dt <= 0).any():
        r = int(np.argmax(dt <= 0))
        _fail(path, f"column 't' is not strictly increasing at row {r + 3} "
                    f"(t = {t[r + 1]:g} s after {t[r]:g} s)")


def _check_finite(path: Path, name: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        r = int(np.argmax(bad))
        _fail(path, f"column '{name}' has a non-finite value ({values[r]}) at row {r + 2}")


def _row(i: int) -> int:
    return i + 2


def read_recording(path: str | Path, require_sidecar: bool = False) -> Recording:
    """One recording: its CSV and (optional unless `require_sidecar`) its sidecar."""
    path = Path(path)
    with folder_lock(path.parent, shared=True):     # never half of a pair being committed
        data = _read_bytes(path)
        sidecar = _read_sidecar(path, require_sidecar)
    side = path.with_suffix(".json")
    _refuse_interrupted(path, sidecar)
    text = _decode(path, data)
    header, rows = _table(path, text)
    if len(rows) < 2:
        _fail(path, "no data rows (need at least 2 samples)")
    experiment = sidecar.get("experiment", "digital")
    if experiment not in ("digital", "valve"):
        _fail(side, f"experiment {experiment!r} is not 'digital' or 'valve'")
    needed = ["t", "theta", "x"] + (["u"] if experiment == "digital" else [])
    for col in needed:
        if col not in header:
            _fail(path, f"missing column '{col}' (header: {','.join(header)})")
    params, overrides = _sidecar_params(side, sidecar)
    _check_sidecar_effects(side, sidecar.get("effects", []))
    columns = {}
    for k, col in enumerate(header):
        values = _column(path, rows, k, col, len(header), strict=col in needed)
        if values is not None:
            columns[col] = values
    for col in needed:
        _check_finite(path, col, columns[col])
    _check_time(path, columns["t"])
    stroke = params.full_stroke
    check_measured_angle(columns["theta"], stroke, f"{path}: column 'theta'", _row)
    check_measured_displacement(columns["x"], params.screw_lead * stroke, f"{path}: column 'x'", _row)
    if experiment == "digital":
        check_command(columns["u"], stroke, f"{path}: column 'u'", _row)
    extra = {k: v for k, v in columns.items() if k not in SIGNAL_COLUMNS}
    return Recording(path=path, t=columns["t"], theta=columns["theta"], x=columns["x"],
                     u=columns.get("u") if experiment == "digital" else None,
                     experiment=experiment, params=params, param_overrides=overrides,
                     description=str(sidecar.get("description", "")), sidecar=sidecar, extra=extra)


def _check_number(side: Path, what: str, value) -> None:
    """A sidecar number: a JSON number that fits a float (range checks follow)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(side, f"{what} = {json.dumps(value)[:40]} is not a number")
    try:
        float(value)
    except OverflowError:
        _fail(side, f"{what} = {str(value)[:20]}... is not a finite number")


def _refuse_interrupted(path: Path, sidecar: dict) -> None:
    """A sidecar still marked incomplete: its pair's write was interrupted (the journal)."""
    if PENDING_KEY in sidecar:
        _fail(path, f"the write of this recording and its sidecar {path.with_suffix('.json').name} was "
                    f"interrupted (the sidecar is marked incomplete, the CSV may be the old or the new one): "
                    f"write the pair again")


def _sidecar_params(side: Path, sidecar: dict) -> tuple[ValveParameters, dict]:
    overrides = sidecar.get("params", {})
    if overrides is None:
        overrides = {}
    if not isinstance(overrides, dict):
        _fail(side, "'params' must be a table of parameter names and values")
    for name, value in overrides.items():
        _check_number(side, f"params: {name}", value)
    try:
        return PAPER.replace(**overrides), dict(overrides)
    except Valve2dError as exc:
        _fail(side, str(exc))


def _check_sidecar_effects(side: Path, items) -> None:
    if items is None:
        return
    if not isinstance(items, list):
        _fail(side, "'effects' must be a list of {\"effect\": name, \"params\": {...}}")
    for item in items:
        if not (isinstance(item, dict) and isinstance(item.get("effect"), str)
                and isinstance(item.get("params", {}), dict)):
            shown = json.dumps(item)[:60]
            _fail(side, f"effects: entry {shown} must be {{\"effect\": name, \"params\": {{...}}}}")
        for key, value in item.get("params", {}).items():
            _check_number(side, f"effects: {item['effect']}: {key}", value)
    try:
        effects_from_list(items)
    except Valve2dError as exc:
        _fail(side, f"effects: {exc}")


def _read_sidecar(path: Path, required: bool) -> dict:
    side = path.with_suffix(".json")
    if not side.exists():
        if required:
            _fail(side, "missing sidecar JSON")
        return {}
    try:
        data = json.loads(side.read_bytes().decode("utf-8-sig"))
    except IsADirectoryError:
        _fail(side, "is a folder, not a sidecar JSON file")
    except OSError as exc:
        _fail(side, f"cannot read ({exc.strerror or exc})")
    except UnicodeDecodeError as exc:
        _fail(side, f"not UTF-8 text (undecodable byte at offset {exc.start})")
    except json.JSONDecodeError as exc:
        _fail(side, f"not valid JSON ({exc.msg} at line {exc.lineno})")
    except ValueError as exc:      # e.g. an integer of more digits than Python converts
        _fail(side, f"not valid JSON ({str(exc).splitlines()[0][:80]})")
    except RecursionError:
        _fail(side, "not valid JSON (nested too deeply)")
    if not isinstance(data, dict):
        _fail(side, "sidecar must be a JSON object")
    return data


def read_recording_set(directory: str | Path) -> list[Recording]:
    """All recordings of a directory (one campaign on one valve)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise Valve2dError(f"{directory}: not a directory")
    files = sorted(p for p in directory.glob("*.csv") if not p.name.startswith("."))
    if not files:
        raise Valve2dError(f"{directory}: no recordings (*.csv) in this directory")
    recs = [read_recording(f) for f in files]
    first = recs[0]
    for rec in recs[1:]:
        if rec.params != first.params:
            diff = [k for k, v in rec.params.to_dict().items() if first.params.to_dict()[k] != v]
            raise Valve2dError(
                f"{directory}: recordings of different valves mixed in one set: {rec.path.name} "
                f"and {first.path.name} differ in {', '.join(diff)}")
    return recs


# ---------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------
def _lines(block: np.ndarray) -> str:
    # Python floats: repr is the shortest form that reads back exactly
    return "".join(",".join(map(repr, row)) + "\n" for row in block.tolist())


def _csv_writer(path: Path, names: list[str], arr: np.ndarray):
    def write(tmp):
        half = len(arr) // 2
        with open(tmp, "w", newline="") as fh:
            fh.write(",".join(names) + "\n")
            for start, stop in ((0, half), (half, len(arr))):
                for k in range(start, stop, _ROWS_PER_CHUNK):
                    fh.write(_lines(arr[k:min(k + _ROWS_PER_CHUNK, stop)]))
                if start == 0:
                    fh.flush()
                    pause_point("half", path)
    return write


def write_recording(path: str | Path, columns: dict[str, np.ndarray], sidecar: dict | None = None) -> Path:
    """Write a CSV (columns in the given order) and, if given, its sidecar JSON,
    atomically and as one pair (see the module docstring). The folder is created
    if missing (the CLI checks its outputs before any work instead)."""
    path = Path(path)
    names = list(columns)
    bad = [n for n in names if not n or any(c in n for c in ',"\n\r')]
    if bad:
        raise Valve2dError(f"{path}: column name {bad[0]!r} cannot be written to a CSV header")
    arr = np.column_stack([np.asarray(columns[n], dtype=float).reshape(-1) for n in names])
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot write ({exc.strerror})") from None
    if sidecar is not None and PENDING_KEY in sidecar:
        raise Valve2dError(f"{path}: sidecar key '{PENDING_KEY}' is reserved")
    staged = [stage(path, _csv_writer(path, names, arr))]
    if sidecar is None:
        commit(*staged)
        return path
    side = path.with_suffix(".json")
    try:
        final = json.dumps(jsonable(sidecar), indent=2) + "\n"
        marked = json.dumps(jsonable({**sidecar, PENDING_KEY: True}), indent=2) + "\n"
        staged.insert(0, stage(side, lambda tmp: Path(tmp).write_text(marked)))
        staged.append(stage(side, lambda tmp: Path(tmp).write_text(final)))
    except BaseException:
        for s in staged:
            s.discard()
        raise
    commit(*staged)       # marked sidecar, CSV, final sidecar: the journal of the module docstring
    return path


def result_sidecar(result, description: str = "") -> dict:
    """The sidecar of a simulated run: experiment, parameters, effects, numerics."""
    run = result.run
    return {
        "experiment": run.experiment,
        "params": run.params.to_dict(),
        "effects": [e.to_dict() for e in run.effects],
        "description": description or run.label,
        "controller_mode": run.mode,
        "dt": result.dt,
        "slips": result.slip_count,
        "generator": "valve2d",
    }


def effects_of(rec: Recording) -> tuple[Effect, ...]:
    """Effects named in a sidecar (simulated recordings carry them)."""
    return effects_from_list(rec.sidecar.get("effects", []))


def is_finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


# ---------------------------------------------------------------------------
# a command for --input
# ---------------------------------------------------------------------------
def read_command(path: str | Path, experiment: str = "digital", params: ValveParameters = PAPER):
    """A command signal for --input: columns t,u (or a recording, whose u is replayed;
    for the `valve` experiment the imposed theta column is the input). Returns
    (Sampled command starting at t = 0, its duration [s])."""
    from .commands import Sampled

    path = Path(path)
    column = "theta" if experiment == "valve" else "u"
    with folder_lock(path.parent, shared=True):
        data = _read_bytes(path)
        try:
            sidecar = _read_sidecar(path, False)
        except Valve2dError:
            sidecar = {}           # a command file's sidecar is not read, only its journal mark
    _refuse_interrupted(path, sidecar)
    header, rows = _table(path, _decode(path, data))
    for col in ("t", column):
        if col not in header:
            _fail(path, f"missing column '{col}' (header: {','.join(header)})")
    if len(rows) < 2:
        _fail(path, "no data rows (need at least 2 samples)")
    t = _column(path, rows, header.index("t"), "t", len(header), strict=True)
    u = _column(path, rows, header.index(column), column, len(header), strict=True)
    for arr, col in ((t, "t"), (u, column)):
        _check_finite(path, col, arr)
    _check_time(path, t)
    check_command(u, params.full_stroke, f"{path}: column '{column}'", _row)
    return Sampled(t - t[0], u), float(t[-1] - t[0])
