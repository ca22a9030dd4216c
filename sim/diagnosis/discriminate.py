"""Which experiment would tell two equally good explanations apart.

Both fitted alternatives are simulated over a plan of candidate experiments
(sine dwells over amplitude x frequency, steps, and sine dwells on the valve
rig with the spool rotation imposed); for each, the predicted difference of
the two models is band-limited like the diagnosis' own comparison and set
against what the rig cannot resolve, sqrt(sigma_band^2 + (floor*RMS)^2)
(noise as estimated on the campaign, model-form floor of noise.py). The
candidate with the largest ratio is the experiment to run; below a ratio of 2
no candidate separates them.
"""
from __future__ import annotations

import math

import numpy as np

from ..commands import Sine, Step
from ..errors import NumericalInstability, Valve2dError
from ..simulate import Run, simulate_batch
from .noise import MODEL_FORM_FLOOR, band_limit
from .replay import SCREEN_TIMESTEP_S, measure_signal, rest_started, timestep

__all__ = ["SEPARATES", "candidate_plan", "discriminate"]

SEPARATES = 2.0


def candidate_plan(params, quick: bool = False) -> list[dict]:
    nyq = 0.5 / params.T
    if quick:
        amps, freqs, steps, rig = (0.1, 0.5, 1.0), (20.0, 100.0, 300.0), (0.25, 1.0), ((0.5, 200.0),)
    else:
        amps = (0.05, 0.1, 0.25, 0.5, 1.0)
        freqs = (10.0, 20.0, 50.0, 100.0, 200.0, 300.0, 450.0)
        steps = (0.1, 0.25, 0.5, 1.0)
        rig = tuple((a, f) for a in (0.1, 0.5) for f in (50.0, 200.0, 500.0))
    stroke = params.full_stroke
    plan = []
    for a in amps:
        for f in freqs:
            if f < nyq:
                plan.append({"experiment": "digital", "kind": "sine", "amplitude_frac": a, "frequency_hz": f,
                             "command": Sine(a * stroke, f), "duration": min(0.3, max(0.04, 0.01 + 6.0 / f)),
                             "label": f"sine dwell {100 * a:g} % stroke at {f:g} Hz"})
    for a in steps:
        plan.append({"experiment": "digital", "kind": "step", "amplitude_frac": a, "frequency_hz": None,
                     "command": Step(a * stroke, 0.005), "duration": 0.05,
                     "label": f"step of {100 * a:g} % stroke"})
    for a, f in rig:
        plan.append({"experiment": "valve", "kind": "sine", "amplitude_frac": a, "frequency_hz": f,
                     "command": Sine(a * stroke, f), "duration": min(0.2, max(0.03, 0.01 + 6.0 / f)),
                     "label": f"valve-rig dwell (spool rotation imposed) {100 * a:g} % stroke at {f:g} Hz"})
    return plan


def _measured(res, spec, lead):
    k0 = int(round(lead / res.dt))
    t = res.t[k0:] - res.t[k0]
    return t, {"theta": measure_signal(t, res.theta_true[k0:], spec.sensor_of("theta")),
               "x": measure_signal(t, res.x_true[k0:], spec.sensor_of("x"))}


def discriminate(spec_a, spec_b, *, noise_sigma: dict, sample_rate_hz: float, quick: bool = False,
                 replayer=None) -> dict:
    """Predicted difference of two models over the candidate plan, best first."""
    params = spec_a.params
    plan = candidate_plan(params, quick)
    runs, leads = [], []
    for c in plan:
        for spec in (spec_a, spec_b):
            dt = timestep(spec, SCREEN_TIMESTEP_S, sample_rate_hz)
            run, lead = rest_started(Run(c["command"], c["duration"], spec.params, spec.effects, c["experiment"],
                                         spec.mode, dt, c["label"]))
            runs.append(run)
            leads.append(lead)
    progress = replayer.progress if replayer else None
    try:
        results = simulate_batch(runs, progress=progress, trace_only=True)
    except (NumericalInstability, Valve2dError):   # one blew up: retry pair by pair
        results = []
        for k in range(0, len(runs), 2):
            try:
                results.extend(simulate_batch(runs[k:k + 2], progress=progress, trace_only=True))
            except (NumericalInstability, Valve2dError):
                results.extend([None, None])
    if replayer is not None:
        replayer.rollouts += len(runs)
        replayer.steps += sum(int(round(r.duration / r.dt)) for r in runs)
    band = band_limit(sample_rate_hz, params.T)
    rows = []
    for n, c in enumerate(plan):
        ra, rb = results[2 * n], results[2 * n + 1]
        if ra is None or rb is None:
            continue
        grid = np.arange(0.0, c["duration"], 1.0 / sample_rate_hz)
        (ta, ya), (tb, yb) = _measured(ra, spec_a, leads[2 * n]), _measured(rb, spec_b, leads[2 * n + 1])
        best = None
        for sig in (("x",) if c["experiment"] == "valve" else ("theta", "x")):
            a = np.interp(grid, ta, ya[sig])
            b = np.interp(grid, tb, yb[sig])
            d = band.apply(a - b)
            rms = float(np.sqrt(np.mean(a**2)))
            floor = math.hypot(noise_sigma.get(sig, 0.0) * band.white_noise_gain, MODEL_FORM_FLOOR * rms)
            ratio = float(np.sqrt(np.mean(d**2))) / floor if floor > 0 else 0.0
            if best is None or ratio > best[1]:
                best = (sig, ratio, float(np.sqrt(np.mean(d**2))) / rms if rms > 0 else 0.0)
        rows.append({"experiment": c["label"], "kind": c["kind"], "setup": c["experiment"],
                     "amplitude_frac": c["amplitude_frac"], "frequency_hz": c["frequency_hz"],
                     "signal": best[0], "predicted_difference_nrmse": round(best[2], 5),
                     "difference_over_resolution": round(best[1], 3)})
    rows.sort(key=lambda r: -r["difference_over_resolution"])
    top = rows[0] if rows else None
    return {"best": top, "separable": bool(top and top["difference_over_resolution"] >= SEPARATES),
            "top": rows[:5], "candidates": len(plan)}
