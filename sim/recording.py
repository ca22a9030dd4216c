"""Recordings: CSV files (t, u, theta, x; SI) with an optional JSON sidecar of the
same stem (docs/recordings.md). Reading validates everything a user can get wrong and
says what, where, and in which unit, in one line."""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .effects import Effect, effects_from_list
from .errors import Valve2dError
from .parameters import PAPER, ValveParameters

# Physical bounds used to catch unit mistakes: the spool's axial stroke is below a
# millimetre and its rotation below a few degrees (full stroke 7.2 deg).
_MAX_PLAUSIBLE_X_M = 5e-3
_MAX_PLAUSIBLE_ANGLE_RAD = 1.0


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
    extra: dict = field(default_factory=dict)   # other columns, by name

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


def read_recording(path: str | Path, require_sidecar: bool = False) -> Recording:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        _fail(path, f"cannot read ({exc.strerror})")
    except UnicodeDecodeError:
        _fail(path, "not a text CSV file")
    rows = list(csv.reader(line for line in text.splitlines() if line.strip()))
    if not rows:
        _fail(path, "empty file (expected a header row t,u,theta,x and data)")
    header = [h.strip() for h in rows[0]]
    if len(rows) < 3:
        _fail(path, "no data rows (need at least 2 samples)")

    sidecar = _read_sidecar(path, require_sidecar)
    experiment = sidecar.get("experiment", "digital")
    if experiment not in ("digital", "valve"):
        _fail(path.with_suffix(".json"), f"experiment '{experiment}' is not 'digital' or 'valve'")
    needed = ["t", "theta", "x"] + (["u"] if experiment == "digital" else [])
    for col in needed:
        if col not in header:
            _fail(path, f"missing column '{col}' (header: {','.join(header)})")
    index = {h: i for i, h in enumerate(header)}
    data = {}
    for col in header:
        values = np.empty(len(rows) - 1)
        for r, row in enumerate(rows[1:]):
            if len(row) != len(header):
                _fail(path, f"row {r + 2} has {len(row)} fields, header has {len(header)}")
            try:
                values[r] = float(row[index[col]])
            except ValueError:
                _fail(path, f"row {r + 2}, column '{col}': '{row[index[col]]}' is not a number")
        data[col] = values
    for col in needed:
        bad = ~np.isfinite(data[col])
        if bad.any():
            r = int(np.argmax(bad))
            _fail(path, f"column '{col}' has a non-finite value ({data[col][r]}) at row {r + 2}")
    t = data["t"]
    dt = np.diff(t)
    if (dt <= 0).any():
        r = int(np.argmax(dt <= 0))
        _fail(path, f"column 't' is not strictly increasing at row {r + 3} "
                    f"(t = {t[r + 1]:g} s after {t[r]:g} s)")
    x = data["x"]
    if np.max(np.abs(x)) > _MAX_PLAUSIBLE_X_M:
        big = np.max(np.abs(x))
        hint = " (it looks like millimetres: x must be in metres)" if big < 5.0 else ""
        _fail(path, f"column 'x' reaches {big:g}, implausible for a spool displacement in m{hint}")
    for col in ("theta", "u"):
        if col in needed and np.max(np.abs(data[col])) > _MAX_PLAUSIBLE_ANGLE_RAD:
            big = np.max(np.abs(data[col]))
            _fail(path, f"column '{col}' reaches {big:g} rad, implausible for the spool angle "
                        f"(it looks like degrees: angles must be in radians)")
    overrides = sidecar.get("params", {}) or {}
    if not isinstance(overrides, dict):
        _fail(path.with_suffix(".json"), "'params' must be a table of parameter names and values")
    try:
        params = PAPER.replace(**overrides)
    except Valve2dError as exc:
        _fail(path.with_suffix(".json"), str(exc))
    extra = {k: v for k, v in data.items() if k not in ("t", "u", "theta", "x")}
    return Recording(path=path, t=t, theta=data["theta"], x=x,
                     u=data.get("u") if experiment == "digital" else None,
                     experiment=experiment, params=params, param_overrides=dict(overrides),
                     description=str(sidecar.get("description", "")), sidecar=sidecar, extra=extra)


def _read_sidecar(path: Path, required: bool) -> dict:
    side = path.with_suffix(".json")
    if not side.exists():
        if required:
            _fail(side, "missing sidecar JSON")
        return {}
    try:
        data = json.loads(side.read_text())
    except json.JSONDecodeError as exc:
        _fail(side, f"not valid JSON ({exc.msg} at line {exc.lineno})")
    if not isinstance(data, dict):
        _fail(side, "sidecar must be a JSON object")
    return data


def read_recording_set(directory: str | Path) -> list[Recording]:
    """All recordings of a directory (one campaign on one valve)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise Valve2dError(f"{directory}: not a directory")
    files = sorted(directory.glob("*.csv"))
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


def write_recording(path: str | Path, columns: dict[str, np.ndarray], sidecar: dict | None = None) -> Path:
    """Write a CSV (columns in the given order) and, if given, its sidecar JSON."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        names = list(columns)
        arr = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
        with open(path, "w", newline="") as fh:
            fh.write(",".join(names) + "\n")
            np.savetxt(fh, arr, delimiter=",", fmt="%.10g")
        if sidecar is not None:
            path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2, default=_jsonable) + "\n")
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot write ({exc.strerror})") from None
    return path


def _jsonable(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Effect):
        return value.to_dict()
    raise TypeError(f"not JSON serialisable: {type(value)}")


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


def read_command(path: str | Path, experiment: str = "digital"):
    """A command signal for --input: columns t,u (or a recording, whose u is replayed;
    for the `valve` experiment the imposed theta column is the input)."""
    from .commands import Sampled

    path = Path(path)
    column = "theta" if experiment == "valve" else "u"
    try:
        text = path.read_text()
    except OSError as exc:
        _fail(path, f"cannot read ({exc.strerror})")
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        _fail(path, f"empty file (expected a header row t,{column})")
    header = [h.strip() for h in lines[0].split(",")]
    for col in ("t", column):
        if col not in header:
            _fail(path, f"missing column '{col}' (header: {','.join(header)})")
    if len(lines) < 3:
        _fail(path, "no data rows (need at least 2 samples)")
    it, iu = header.index("t"), header.index(column)
    t = np.empty(len(lines) - 1)
    u = np.empty(len(lines) - 1)
    for r, line in enumerate(lines[1:]):
        fields_ = line.split(",")
        if len(fields_) != len(header):
            _fail(path, f"row {r + 2} has {len(fields_)} fields, header has {len(header)}")
        for arr, i, col in ((t, it, "t"), (u, iu, column)):
            try:
                arr[r] = float(fields_[i])
            except ValueError:
                _fail(path, f"row {r + 2}, column '{col}': '{fields_[i]}' is not a number")
    for arr, col in ((t, "t"), (u, column)):
        bad = ~np.isfinite(arr)
        if bad.any():
            r = int(np.argmax(bad))
            _fail(path, f"column '{col}' has a non-finite value ({arr[r]}) at row {r + 2}")
    d = np.diff(t)
    if (d <= 0).any():
        r = int(np.argmax(d <= 0))
        _fail(path, f"column 't' is not strictly increasing at row {r + 3} "
                    f"(t = {t[r + 1]:g} s after {t[r]:g} s)")
    if np.max(np.abs(u)) > _MAX_PLAUSIBLE_ANGLE_RAD:
        _fail(path, f"column '{column}' reaches {np.max(np.abs(u)):g} rad, implausible for the spool "
                    f"angle (it looks like degrees: angles must be in radians)")
    return Sampled(t - t[0], u), float(t[-1] - t[0])
