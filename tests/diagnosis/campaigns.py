"""Small recording sets for the diagnosis tests, drawn like a rig's.

The truth is the simulator at a finer step than the replay's (10 us against
25 us: an honest model-form difference) or the independent tests/oracle.py;
recordings are read at their own sample rates (not multiples of the replay
step), and a rig's nuisances are added (sim/campaign.py RigNuisances: offset,
mains hum, coloured noise, quantization). Sidecars carry only the nominal
parameters. `post` post-processes a true signal (physics outside the
vocabulary, e.g. a sensor filter the vocabulary does not offer).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from valve2d import PAPER, Sine
from valve2d.sim import campaign as C
from valve2d.sim.recording import write_recording

S = PAPER.full_stroke
RIG = C.RigNuisances(offset_frac=0.01, hum_frac=(0.004, 0.0015), mains_hz=50.0, white_frac=0.002,
                     red_frac=0.003, red_corner_hz=80.0, quantization_frac=2.0 / 4096)


def plan(*items):
    """PlannedRecordings from (command, duration, sample_rate_hz[, experiment]) tuples, named r0, r1, ..."""
    out = []
    for k, item in enumerate(items):
        cmd, dur, fs = item[:3]
        exp = item[3] if len(item) > 3 else "digital"
        out.append(C.PlannedRecording(f"r{k}", cmd, dur, "test recording", experiment=exp, sample_rate_hz=fs))
    return out


STANDARD = plan(
    (Sine(0.1 * S, 40.0), 0.12, 10000.0), (Sine(0.5 * S, 120.0), 0.07, 25000.0),
    (Sine(0.1 * S, 250.0), 0.05, 7300.0), (Sine(0.5 * S, 40.0), 0.12, 10000.0),
    (C.Multisine((0.1 * S, 0.05 * S, 0.05 * S), (20.0, 60.0, 140.0), (0.0, 1.0, 2.0)), 0.2, 10000.0),
    (C.Staircase((0.0, 0.1 * S, 0.3 * S, -0.2 * S), 0.025), 0.1, 10000.0),
)


def write_set(path, recordings_plan=STANDARD, effects=(), nuisances=RIG, seed=0, post=None, truth_dt=10e-6,
              params=PAPER):
    """Write a recording set; returns its directory (the truth, with the nuisances drawn, beside it)."""
    path = Path(path)
    rng = np.random.default_rng(seed)
    _, signals = C.rig_signals(params, effects, None, recordings_plan, sample_rate_hz=10000.0, rng=rng,
                               nuisances=nuisances, truth_dt=truth_dt)
    drawn = {}
    scale = C.full_scale(params)
    for rec, cols in zip(recordings_plan, signals):
        out = {"t": cols["t"]} if rec.experiment == "valve" else {"t": cols["t"], "u": cols["u"]}
        drawn[rec.name] = {}
        for sig in ("theta", "x"):
            y = cols[sig]
            if rec.experiment == "valve" and sig == "theta":
                out[sig] = y
                continue
            if post is not None:
                y = post(sig, cols["t"], y)
            out[sig], drawn[rec.name][sig] = nuisances.apply(cols["t"], y, scale[sig], rng)
        write_recording(path / f"{rec.name}.csv", out, {"experiment": rec.experiment, "params": params.to_dict(),
                                                         "description": "test recording"})
    (path.parent / f"{path.name}_truth.json").write_text(json.dumps({"nuisances": drawn}, default=float))
    return path


def oracle_set(path, recordings_plan, nuisances=RIG, seed=0, params=PAPER):
    """A recording set whose truth is tests/oracle.py (docs/physics.md re-derived, no valve2d law)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from oracle import oracle_simulate

    path = Path(path)
    rng = np.random.default_rng(seed)
    scale = C.full_scale(params)
    for rec in recordings_plan:
        t = nuisances.sample_times(rec.duration, rec.sample_rate_hz, rng)
        o = oracle_simulate(params, rec.command, float(t[-1]), t)
        out = {"t": t, "u": np.asarray(rec.command(t), dtype=float)}
        for sig in ("theta", "x"):
            out[sig], _ = nuisances.apply(t, np.asarray(getattr(o, sig)), scale[sig], rng)
        write_recording(path / f"{rec.name}.csv", out, {"experiment": "digital", "params": params.to_dict(),
                                                         "description": "test recording"})
    return path


def first_order_lowpass(corner_hz):
    """post: a signal through a first-order low-pass (exact for a piecewise-linear input)."""
    def post(sig, t, y, corner=corner_hz):
        if sig != "x":
            return y
        out = np.empty_like(y)
        out[0] = y[0]
        for k in range(1, len(y)):
            h = t[k] - t[k - 1]
            a = np.exp(-2 * np.pi * corner * h)
            out[k] = a * out[k - 1] + (1 - a) * y[k - 1] + (y[k] - y[k - 1]) * (1 - (1 - a) / (2 * np.pi * corner * h))
        return out
    return post


def x_sensor(gain=1.0, cubic=0.0):
    """post: the x sensor with a gain and a cubic term, x_m = gain x (1 + cubic (x / S_x)^2), S_x
    the x full scale; a cubic term makes the sensor's effective gain grow with the stroke,
    which no constant gain of the vocabulary reproduces on recordings of different amplitudes."""
    s_x = C.full_scale(PAPER)["x"]

    def post(sig, t, y):
        return y if sig != "x" else gain * y * (1.0 + cubic * (y / s_x) ** 2)
    return post


def x_delay(tau):
    """post: the x sensor reports x(t - tau) (read from the finely sampled truth)."""
    def post(sig, t, y):
        return y if sig != "x" else np.interp(t - tau, t, y, left=y[0])
    return post


def play(half_width):
    """post: theta through a dead band (backlash, play operator) of half-width b."""
    def post(sig, t, y, b=half_width):
        if sig != "theta":
            return y
        out = np.empty_like(y)
        v = y[0]
        for i, yi in enumerate(y):
            v = min(max(v, yi - b), yi + b)
            out[i] = v
        return out
    return post
