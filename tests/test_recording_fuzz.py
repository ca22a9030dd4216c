"""Property-based fuzz of the recording reader and the sidecar parser (hypothesis).

Any bytes, any header, any numbers, any sidecar JSON give a valid recording or the
one-line `Valve2dError` naming the file, never another exception; and a round trip
write -> read returns exactly the floats written.
"""
from __future__ import annotations

import json
import math
import string
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from valve2d.sim.errors import Valve2dError
from valve2d.sim.parameters import PAPER
from valve2d.sim.recording import read_command, read_recording, write_recording

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
STROKE = PAPER.full_stroke


def _outcome(call, path: Path):
    """The recording, or the one-line error; anything else fails the test."""
    try:
        return call(path)
    except Valve2dError as exc:
        text = str(exc)
        assert "\n" not in text, text
        assert text.startswith(str(path.parent)), text     # names the file (CSV or sidecar)
        return None


def _write(folder: Path, csv_bytes: bytes, sidecar: bytes | None = None) -> Path:
    path = folder / "rec.csv"
    path.write_bytes(csv_bytes)
    side = path.with_suffix(".json")
    if sidecar is None:
        side.unlink(missing_ok=True)
    else:
        side.write_bytes(sidecar)
    return path


@SETTINGS
@given(st.binary(max_size=400))
def test_any_bytes(data):
    with tempfile.TemporaryDirectory() as d:
        path = _write(Path(d), data)
        _outcome(read_recording, path)
        _outcome(read_command, path)


cell = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**30, 10**30).map(str),
    st.text(alphabet=string.printable, max_size=8),
    st.sampled_from(["", "nan", "-inf", "1e400", "0x10", "1_0", " 3 ", "\"1\"", "1,2"]),
)
names = st.lists(st.sampled_from(["t", "u", "theta", "x", "slips", "t", "", "x y", "\ufefft"]), min_size=0, max_size=6)


@SETTINGS
@given(names, st.lists(st.lists(cell, min_size=0, max_size=7), max_size=6))
def test_any_header_and_any_cells(header, rows):
    text = ",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows)
    with tempfile.TemporaryDirectory() as d:
        path = _write(Path(d), text.encode())
        rec = _outcome(read_recording, path)
        if rec is not None:
            assert np.all(np.diff(rec.t) > 0) and np.all(np.isfinite(rec.theta)) and np.all(np.isfinite(rec.x))
        _outcome(read_command, path)


json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers(-10**400, 10**400) | st.text(max_size=6),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12)
sidecars = st.one_of(
    json_values,
    st.fixed_dictionaries({}, optional={
        "experiment": st.sampled_from(["digital", "valve", "rig", 3]) | json_values,
        "params": st.dictionaries(st.sampled_from(["h0", "J_g", "Z", "N_0", "dtheta", "nope"]),
                                  json_values | st.floats(-1e3, 1e3), max_size=3) | json_values,
        "effects": st.lists(st.fixed_dictionaries({"effect": st.sampled_from(["rotary_friction", "coil_lag", "x"])
                                                   | json_values},
                                                  optional={"params": json_values}), max_size=2) | json_values,
        "description": json_values,
        "valve2d_write_incomplete": st.booleans(),
    }),
)


@SETTINGS
@given(sidecars)
def test_any_sidecar(sidecar):
    t = np.arange(8) * 1e-3
    good = "t,u,theta,x\n" + "".join(f"{v!r},0.01,0.01,1e-5\n" for v in t.tolist())
    with tempfile.TemporaryDirectory() as d:
        try:
            raw = json.dumps(sidecar).encode()
        except ValueError:                      # integers beyond what json writes
            raw = b"{\"params\": {\"h0\": " + b"9" * 5000 + b"}}"
        path = _write(Path(d), good.encode(), raw)
        _outcome(read_recording, path)


@SETTINGS
@given(st.binary(max_size=200))
def test_any_sidecar_bytes(raw):
    with tempfile.TemporaryDirectory() as d:
        path = _write(Path(d), b"t,u,theta,x\n0,0,0,0\n0.001,0,0,0\n", raw)
        _outcome(read_recording, path)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 30).flatmap(lambda n: st.tuples(
    st.lists(st.floats(1e-9, 1.0), min_size=n, max_size=n),
    st.lists(st.floats(-STROKE, STROKE), min_size=n, max_size=n),
    st.lists(st.floats(-2 * STROKE, 2 * STROKE), min_size=n, max_size=n),
    st.lists(st.floats(-1e-3, 1e-3), min_size=n, max_size=n),
    st.lists(finite, min_size=n, max_size=n))))
def test_round_trip_is_exact(columns):
    steps, u, theta, x, extra = (np.array(c, dtype=float) for c in columns)
    t = np.cumsum(steps)
    if np.any(np.diff(t) <= 0):
        return
    sidecar = {"experiment": "digital", "params": {"h0": 0.06e-3}, "description": "fuzz",
               "effects": [{"effect": "rotary_friction", "params": {"T_f": 0.002}}]}
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "r.csv"
        write_recording(path, {"t": t, "u": u, "theta": theta, "x": x, "chamber_pressure": extra}, sidecar)
        rec = read_recording(path)
        for a, b in ((rec.t, t), (rec.u, u), (rec.theta, theta), (rec.x, x), (rec.extra["chamber_pressure"], extra)):
            assert np.array_equal(a, b) and all(math.copysign(1, p) == math.copysign(1, q) for p, q in zip(a, b))
        assert rec.sidecar == sidecar and rec.params.h0 == 0.06e-3
