"""What a study measures on each valve, for a chunk of valves at a time.

Each characterisation reuses valve2d's own analysis (compute functions only):

    bandwidth   the -3 dB frequency at each stroke (`bandwidth.BandwidthSearch`: dwells
                planned and fitted by sim/frequency.py `plan_runs` / `analyse`, the start
                from sim/theory.py `predicted_response`)
    bode        gain and phase of x / (R tan(beta) u) at given amplitudes and frequencies
                (sim/frequency.py `plan_runs` / `analyse`: the bode sweep's dwells)
    step_loss   the smallest amplitude that loses a tooth, per rate factor, on a map of
                amplitudes x frequencies (sim/step_loss.py `step_loss_map`)
    diagnosis   the mismatch diagnosis of the valve's rig recordings, with the valve's
                parameters as the nominal belief (sim/diagnosis `diagnose`)

The dwells of every valve of a chunk go to one `simulate_batch` call per round
(MuJoCo rollout threads). A valve whose run blows up (NumericalInstability) or is
refused is isolated: its outputs are NaN and `failure` says why; the other valves of
the chunk are unaffected. A valve's outputs depend only on its parameters, never on
the chunk, the batch or the backend it ran in.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import NumericalInstability, Valve2dError
from ..frequency import analyse, plan_runs
from ..model import DEFAULT_TIMESTEP_S, build_model
from ..simulate import simulate_batch
from .bandwidth import BandwidthSearch, start_frequency
from .spec import Characterisation

_FAILURES = (NumericalInstability, Valve2dError)


# ---------------------------------------------------------------------------
# column names
# ---------------------------------------------------------------------------
def _num(v: float) -> str:
    """12.5 -> '12p5' (column names without dots)."""
    return f"{v:g}".replace(".", "p").replace("-", "m")


def stroke_tag(a: float) -> str:
    return f"{_num(100.0 * a)}pct"


@dataclass(frozen=True)
class Column:
    name: str
    kind: str          # "float", "int" or "str"
    role: str          # "output" (histogram, sensitivities), "count" or "text"
    unit: str = ""


def output_columns(ch: Characterisation) -> list[Column]:
    """The result columns each valve gets, in order (after the valve's inputs)."""
    cols = []
    if ch.bandwidth is not None:
        for a in ch.bandwidth.strokes:
            t = stroke_tag(a)
            cols += [Column(f"bandwidth_{t}_hz", "float", "output", "Hz"),
                     Column(f"bandwidth_{t}_dwells", "int", "count"),
                     Column(f"bandwidth_{t}_slips", "int", "count")]
    if ch.bode is not None:
        for a in ch.bode.amplitudes:
            for f in ch.bode.frequencies_hz:
                t = f"bode_{stroke_tag(a)}_{_num(f)}hz"
                cols += [Column(f"{t}_gain_db", "float", "output", "dB"),
                         Column(f"{t}_phase_deg", "float", "output", "deg"),
                         Column(f"{t}_frequency_hz", "float", "count", "Hz"),
                         Column(f"{t}_slips", "int", "count")]
    if ch.step_loss is not None:
        for k in ch.step_loss.rate_factors:
            t = f"steploss_rate{_num(k)}"
            cols += [Column(f"{t}_min_slip_frac", "float", "output"),
                     Column(f"{t}_min_steady_slip_frac", "float", "output"),
                     Column(f"{t}_slipped_dwells", "int", "count")]
    if ch.diagnosis is not None:
        cols += [Column("diagnosis_verdict", "str", "text"), Column("diagnosis_explanation", "str", "text"),
                 Column("diagnosis_recalibrated", "str", "text"), Column("diagnosis_json", "str", "text")]
    cols += [Column("notes", "str", "text"), Column("failure", "str", "text")]
    return cols


def _empty(col: Column):
    return {"float": math.nan, "int": -1, "str": ""}[col.kind]


# ---------------------------------------------------------------------------
# checks before any work
# ---------------------------------------------------------------------------
def recordings_of(valve, ch: Characterisation) -> str | None:
    if ch.diagnosis is None:
        return None
    if ch.diagnosis.recordings is not None:
        return ch.diagnosis.recordings.format(valve=valve.label, index=valve.index)
    return valve.recordings


def check_valves(valves, ch: Characterisation, origin) -> None:
    """Refuse, before any simulation, a valve the simulator cannot take (a timestep
    beyond its stability limit, ...) or a diagnosis without a readable recording set."""
    h = DEFAULT_TIMESTEP_S if ch.dt is None else ch.dt
    for v in valves:
        ratio = v.params.T / h
        if abs(ratio - round(ratio)) > 1e-6 * ratio:   # the dwells' windows hold whole steps
            raise Valve2dError(f"{origin}: valve {v.index}{_label(v)}: the timestep {h:g} s ([simulation] dt) "
                               f"must divide its controller sample period T = {v.params.T:g} s")
        try:
            build_model(v.params, v.effects, "digital", ch.dt)
        except Valve2dError as exc:
            why = str(exc).replace("--dt", "[simulation] dt")
            raise Valve2dError(f"{origin}: valve {v.index}{_label(v)}: {why}") from None
        if ch.diagnosis is not None:
            rec = recordings_of(v, ch)
            if rec is None:
                raise Valve2dError(f"{origin}: [characterise.diagnosis] needs recordings = \"DIR/{{valve}}\" "
                                   "or a 'recordings' column in the [table]")
            from ..recording import read_recording_set

            try:
                read_recording_set(rec)
            except Valve2dError as exc:
                raise Valve2dError(f"{origin}: valve {v.index}{_label(v)}: recordings: {exc}") from None


def _label(v) -> str:
    return "" if v.label == str(v.index) else f" ({v.label})"


# ---------------------------------------------------------------------------
# simulating a round, one valve's failure isolated
# ---------------------------------------------------------------------------
def _simulate(requests, nthread: int, failures: dict) -> list:
    """Results of [(valve index, run)], None for the runs of valves that failed
    (their reason in `failures`)."""
    if not requests:
        return []
    runs = [run for _, run in requests]
    try:
        return simulate_batch(runs, nthread=nthread)
    except _FAILURES:
        pass
    out = [None] * len(requests)
    owners: dict[int, list[int]] = {}
    for k, (owner, _) in enumerate(requests):
        owners.setdefault(owner, []).append(k)
    for owner, ks in owners.items():
        try:
            res = simulate_batch([runs[k] for k in ks], nthread=nthread)
        except _FAILURES as exc:
            failures.setdefault(owner, str(exc))
            continue
        for k, r in zip(ks, res):
            out[k] = r
    return out


# ---------------------------------------------------------------------------
# the characterisations
# ---------------------------------------------------------------------------
def _bandwidth(ch, valves, rows, failures, nthread) -> None:
    searches = {}
    for i, v in enumerate(valves):
        for a in ch.bandwidth.strokes:
            searches[i, a] = BandwidthSearch(v.params, v.effects, a, ch.mode, ch.dt, start_frequency(v.params, a))
    while True:
        batch = []
        for (i, a), s in searches.items():
            if i in failures:
                continue
            try:
                batch += [((i, a), run, meta) for run, meta in s.requests()]
            except Valve2dError as exc:
                failures.setdefault(i, str(exc))
        batch = [b for b in batch if b[0][0] not in failures]
        if not batch:
            break
        results = _simulate([(key[0], run) for key, run, _ in batch], nthread, failures)
        for (key, _, meta), res in zip(batch, results):
            if res is not None and key[0] not in failures:
                searches[key].record(meta, res)
    for (i, a), s in searches.items():
        if i in failures or s.result is None:
            continue
        t = stroke_tag(a)
        rows[i][f"bandwidth_{t}_hz"] = s.result.f_3db_hz
        rows[i][f"bandwidth_{t}_dwells"] = s.result.dwells
        rows[i][f"bandwidth_{t}_slips"] = s.result.slips
        if s.result.note:
            rows[i]["notes"].append(f"bandwidth at {100 * a:g} %: {s.result.note}")
        if s.result.slips:
            rows[i]["notes"].append(f"bandwidth at {100 * a:g} %: {s.result.slips} teeth lost in its dwells")


def _bode(ch, valves, rows, failures, nthread) -> None:
    spec = ch.bode
    planned, requests = [], []
    for i, v in enumerate(valves):
        if i in failures:
            continue
        try:
            runs, meta, h = plan_runs(v.params, v.effects, list(spec.amplitudes), list(spec.frequencies_hz),
                                      experiment="digital", mode=ch.mode, dt=ch.dt)
        except Valve2dError as exc:
            failures.setdefault(i, str(exc))
            continue
        planned.append((i, v, meta, h, len(requests), len(runs)))
        requests += [(i, r) for r in runs]
    results = _simulate(requests, nthread, failures)
    for i, v, meta, h, start, count in planned:
        if i in failures:
            continue
        sweep = analyse(results[start:start + count], meta, v.params, v.effects, "digital", ch.mode, h)
        gain, phase = sweep.gain_db, sweep.phase_deg
        for k, (a, dwell) in enumerate(meta):
            t = f"bode_{stroke_tag(a)}_{_num(dwell.requested_hz)}hz"
            rows[i][f"{t}_gain_db"] = float(gain[k])
            rows[i][f"{t}_phase_deg"] = float(phase[k])
            rows[i][f"{t}_frequency_hz"] = float(dwell.frequency_hz)
            rows[i][f"{t}_slips"] = int(sweep.slips[k])


def _step_loss(ch, valves, rows, failures, nthread) -> None:
    from ..step_loss import step_loss_map

    spec = ch.step_loss
    for i, v in enumerate(valves):
        if i in failures:
            continue
        try:
            m = step_loss_map(v.params, v.effects, list(spec.amplitudes), list(spec.frequencies_hz),
                              list(spec.rate_factors), mode=ch.mode, dt=ch.dt, progress=False, nthread=nthread)
        except _FAILURES as exc:
            failures.setdefault(i, str(exc))
            continue
        for k in spec.rate_factors:
            sel = np.isclose(m.rate_factor, k, rtol=1e-12, atol=0.0)
            amps = m.amplitude_frac[sel]
            slipped, steady = m.slips[sel] > 0, m.steady_slips[sel] > 0
            t = f"steploss_rate{_num(k)}"
            rows[i][f"{t}_min_slip_frac"] = float(amps[slipped].min()) if slipped.any() else math.nan
            rows[i][f"{t}_min_steady_slip_frac"] = float(amps[steady].min()) if steady.any() else math.nan
            rows[i][f"{t}_slipped_dwells"] = int(slipped.sum())


def _diagnosis(ch, valves, rows, failures, nthread) -> None:
    from ..diagnosis import diagnose

    spec = ch.diagnosis
    for i, v in enumerate(valves):
        if i in failures:
            continue
        with tempfile.TemporaryDirectory(prefix="valve2d-study-") as tmp:
            pfile = Path(tmp) / "params.json"
            pfile.write_text(json.dumps(v.params.to_dict()))
            try:
                outcome = diagnose(recordings_of(v, ch), params_file=str(pfile), seed=spec.seed,
                                   quick=spec.quick, progress=False)
            except _FAILURES as exc:
                failures.setdefault(i, f"diagnosis: {exc}")
                continue
        res = outcome.result
        rows[i]["diagnosis_verdict"] = str(res.get("verdict", ""))
        rows[i]["diagnosis_explanation"] = "; ".join(
            e["effect"] + ":" + ",".join(f"{k}={float(val):.6g}" for k, val in e.get("params", {}).items())
            for e in res.get("explanation", []))
        rows[i]["diagnosis_recalibrated"] = "; ".join(f"{k}={float(val):.6g}"
                                                      for k, val in res.get("recalibrated", {}).items())
        stable = {k: val for k, val in res.items() if k != "timing"}   # timing differs run to run
        rows[i]["diagnosis_json"] = json.dumps(stable, sort_keys=True, default=_json_default)


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


_STEPS = (("bandwidth", _bandwidth), ("bode", _bode), ("step_loss", _step_loss), ("diagnosis", _diagnosis))


def characterise_valves(ch: Characterisation, valves, nthread: int | None = None) -> dict[str, list]:
    """The output columns (`output_columns`) of `valves`, one entry per valve."""
    nthread = nthread or os.cpu_count() or 1
    cols = output_columns(ch)
    rows = [{c.name: _empty(c) for c in cols} | {"notes": []} for _ in valves]
    failures: dict[int, str] = {}
    for name, step in _STEPS:
        if getattr(ch, name) is not None:
            step(ch, valves, rows, failures, nthread)
    for i, why in failures.items():
        rows[i] = {c.name: _empty(c) for c in cols} | {"notes": [], "failure": why}
    for r in rows:
        r["notes"] = "; ".join(r["notes"])
    return {c.name: [r[c.name] for r in rows] for c in cols}
