"""Recording sets whose truth holds terms outside the vocabulary: the simulator plus the
discovery's own port mechanism (for the tests of recovery, the demo and the benchmark).

A time-periodic term (kind `sine` of time) gets a random phase per recording,
as a disturbance running whatever the recordings do. The sidecars carry only
the nominal parameters; the truth is returned (and written by the caller
outside the set).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..campaign import DEFAULT_NOISE_FRAC, DEFAULT_SAMPLE_RATE_HZ, PlannedRecording, campaign_plan, full_scale, resample
from ..parameters import PAPER
from ..recording import write_recording
from ..simulate import Run, simulate_batch


def write_campaign(out_dir, terms=(), *, params=PAPER, plan=None, effects=(), seed: int = 0,
                   noise_frac: float = DEFAULT_NOISE_FRAC, sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                   dt: float | None = None, time_offset: float = 0.0) -> dict:
    """Write the recordings of `plan` (campaign.campaign_plan by default; items are
    PlannedRecording or (name, command, duration, experiment)) of the valve `params` with
    the hidden `terms` (and `effects`); Gaussian noise of `noise_frac` of full scale.
    `dt`, `time_offset`: the truth's step and a time-stamp shift (model-form differences).

    Returns the truth: {"terms": [...], "phases": {recording: [phase per periodic term]},
    "noise_sigma": {...}}."""
    out_dir = Path(out_dir)
    plan = campaign_plan(params) if plan is None else plan
    items = [(p.name, p.command, p.duration, "digital") if isinstance(p, PlannedRecording) else tuple(p)
             for p in plan]
    rng = np.random.default_rng(seed)
    phases = {}
    runs = []
    for name, command, duration, experiment in items:
        own = []
        for t in terms:
            if t.kind == "sine" and t.variable == "time":
                ph = float(rng.uniform(-math.pi, math.pi))
                phases.setdefault(name, []).append(ph)
                t = t.with_values(p2=ph)
            own.append(t)
        runs.append(Run(command, duration, params, tuple(effects), experiment, dt=dt, label=name,
                        discovered=tuple(own)))
    results = simulate_batch(runs)
    scale = full_scale(params)
    sigma = {sig: noise_frac * scale[sig] for sig in scale}
    for (name, _command, _duration, experiment), res in zip(items, results):
        cols = resample(res, sample_rate_hz)
        out = {"t": cols["t"]}
        if experiment == "digital":
            out["u"] = cols["u"]
        for sig in ("theta", "x"):
            y = np.interp(cols["t"] - time_offset, res.t, getattr(res, sig)) if time_offset else cols[sig]
            out[sig] = y + rng.normal(0.0, sigma[sig], y.shape)
        write_recording(out_dir / f"{name}.csv", out, {"experiment": experiment, "params": params.to_dict(),
                                                        "description": "test campaign on one valve"})
    return {"terms": [t.to_dict() for t in terms], "phases": phases, "noise_sigma": sigma,
            "effects": [e.to_dict() for e in effects]}
