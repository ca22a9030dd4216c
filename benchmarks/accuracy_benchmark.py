"""Accuracy of the simulator against the independent oracle, per timestep (issue 10 item 1).

    python benchmarks/accuracy_benchmark.py [--quick] [--jobs N]

For the nominal valve and every effect of docs/physics.md section 6 at a typical value,
valve2d runs each command at the timesteps DTS and at its automatic step (sim/model.py
default_timestep, when it differs), and tests/oracle.py (docs/physics.md integrated by
scipy at rtol 1e-9, written without valve2d's laws) runs it once. Reported:

* NRMSE = RMS(sim - oracle) / RMS(oracle) of the measured theta and x over the whole run
  (from the rest state at t = 0), at the simulator's samples;
* for sines, the first harmonic's phase error [deg] (and amplitude error) over whole
  periods from t = 10 ms on.

The certified step (sim/model.py DEFAULT_TIMESTEP_S) must hold NRMSE <= 0.5 % and the
phase within 1 deg at 300 Hz for every case. coupling_backlash under PWM makes the nearly
free spool (B_s = 0) rattle in the play, a motion that can be chaotic or sensitive: for
every backlash case the oracle is also run with b_l 0.1 % larger, and where that moves the
oracle's own trace by more than 0.1 % NRMSE the trace is no measure of an integrator and
only the first harmonic (amplitude within 0.5 %, phase within 1 deg) is judged (the row
says "harmonic" and gives that sensitivity); where even the oracle's first harmonic moves by
more than half those tolerances (or the command is a step), no claim is made ("chaotic").
Writes benchmarks/results/accuracy.md and prints it.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from report import write_result  # benchmarks/report.py

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from test_rest_state import TYPICAL  # noqa: E402  every effect of docs/physics.md 6 at a typical value

DTS = (100e-6, 62.5e-6, 50e-6, 25e-6)
TOLERANCE = 0.005        # NRMSE
PHASE_TOLERANCE = 1.0    # deg
SINE_S, STEP_S = 0.04, 0.02
REVERSAL = "reversal 100 % at 0.3 ms (valve rig)"

def commands(stroke):
    from valve2d.sim.commands import Sine, Step

    return {
        "sine 10 % 300 Hz": (Sine(0.1 * stroke, 300.0), SINE_S, 300.0),
        "sine 25 % 300 Hz": (Sine(0.25 * stroke, 300.0), SINE_S, 300.0),
        "sine 100 % 300 Hz": (Sine(stroke, 300.0), SINE_S, 300.0),
        "sine 10 % 150 Hz": (Sine(0.1 * stroke, 150.0), SINE_S, 150.0),
        "sine 25 % 10 Hz": (Sine(0.25 * stroke, 10.0), 0.03, None),
        "step 10 %": (Step(0.1 * stroke), STEP_S, None),
        "step 25 %": (Step(0.25 * stroke), STEP_S, None),
        "step 100 %": (Step(stroke), STEP_S, None),
        REVERSAL: (None, 0.002, None),
    }


def cases(quick: bool):
    """(label, effects {name: params}, command label, experiment, mode, kind); kind is
    'certified' (NRMSE and phase must hold), 'backlash' (the trace if the oracle is not
    sensitive, else the first harmonic) or 'shown' (reported, no claim)."""
    nominal = ["sine 10 % 300 Hz", "sine 25 % 300 Hz", "sine 100 % 300 Hz", "sine 10 % 150 Hz",
               "step 10 %", "step 25 %", "step 100 %"]
    if quick:
        nominal = ["sine 10 % 300 Hz", "step 25 %"]
    out = [("nominal", {}, c, "digital", "pwm", "certified") for c in nominal]
    out.append(("nominal, valve rig", {}, "sine 25 % 300 Hz", "valve", "pwm", "certified"))
    per_effect = ["sine 25 % 300 Hz", "sine 10 % 150 Hz", "step 25 %"] if not quick else ["sine 25 % 300 Hz"]
    for name, params in TYPICAL.items():
        for c in per_effect:
            kind = "backlash" if name == "coupling_backlash" else "certified"
            out.append((name, {name: params}, c, "digital", "pwm", kind))
    # the strong frictions: stick-slip under the PWM dither
    out.append(("rotary_friction T_f = 16 mN m", {"rotary_friction": {"T_f": 0.016}}, "sine 10 % 150 Hz",
                "digital", "pwm", "certified"))
    out.append(("rotary_friction T_f = 20 mN m", {"rotary_friction": {"T_f": 0.02}}, "sine 25 % 10 Hz",
                "digital", "pwm", "certified"))
    out.append(("breakaway_friction T_s = 2 T_f = 20 mN m, w_s 0.05",
                {"breakaway_friction": {"T_s": 0.02, "T_f": 0.01, "w_s": 0.05}}, "sine 10 % 150 Hz",
                "digital", "pwm", "certified"))
    if not quick:
        for c in ("sine 25 % 300 Hz", "step 10 %", "step 25 %"):
            out.append(("coupling_backlash 0.5 deg", {"coupling_backlash": {"b_l": math.radians(0.5)}}, c,
                        "digital", "pwm", "backlash"))
        out.append(("coupling_backlash 0.5 deg", {"coupling_backlash": {"b_l": math.radians(0.5)}},
                    "sine 25 % 300 Hz", "digital", "smooth", "backlash"))
        out.append(("coupling_backlash 0.1 deg", {"coupling_backlash": {"b_l": math.radians(0.1)}}, "step 25 %",
                    "digital", "pwm", "backlash"))
        out.append(("oil_compressibility 3e8 Pa, valve rig", {"oil_compressibility": {"bulk_modulus": 3e8}},
                    "step 10 %", "valve", "pwm", "certified"))
        out.append(("cavitation, valve rig", {"cavitation": {}}, REVERSAL, "valve", "pwm", "certified"))
        out.append(("nominal, valve rig", {}, REVERSAL, "valve", "pwm", "shown"))
    return out


def _harmonic(t, y, f, t0=0.01):
    n = math.floor((t[-1] - t0) * f + 1e-9)
    m = (t >= t[-1] - n / f - 1e-12)
    w = 2 * math.pi * f
    basis = np.column_stack([np.sin(w * t[m]), np.cos(w * t[m]), np.ones(m.sum())])
    a, b, _ = np.linalg.lstsq(basis, y[m], rcond=None)[0]
    return complex(a, b)


def run_case(case):
    """valve2d at every dt (and the automatic one) against the oracle for one case."""
    import oracle

    from valve2d import PAPER, Effect, Run, simulate_batch
    from valve2d.sim.errors import Valve2dError
    from valve2d.sim.model import build_model

    label, effects, cmd_label, experiment, mode, kind = case
    stroke = PAPER.full_stroke
    command, duration, freq = commands(stroke)[cmd_label]
    breakpoints = ()
    if command is None:   # the abrupt imposed reversal of docs/physics.md 6.2 (cavitation)
        def command(t):
            return np.where(np.asarray(t, dtype=float) < 0.3e-3, stroke, -stroke)
        breakpoints = (0.3e-3,)
    eff = tuple(Effect(n, p) for n, p in effects.items())
    auto = build_model(PAPER, eff, experiment)[0].opt.timestep
    dts = sorted({*DTS, auto}, reverse=True)
    if cmd_label == REVERSAL:
        dts = sorted({*DTS, auto, 10e-6, 5e-6, 1e-6}, reverse=True)
    results, runnable = {}, []
    for dt in dts:
        try:
            build_model(PAPER, eff, experiment, dt)
            runnable.append(dt)
        except Valve2dError as exc:
            results[dt] = {"error": str(exc).split(":")[0]}
    runs = [Run(command, duration, effects=eff, experiment=experiment, mode=mode, dt=dt) for dt in runnable]
    sims = simulate_batch(runs, nthread=1) if runs else []
    t_eval = np.unique(np.concatenate([r.t for r in sims])) if sims else np.array([0.0])
    t0 = time.process_time()
    o = oracle.oracle_simulate(PAPER, command, duration, t_eval, experiment=experiment, effects=effects,
                               mode=mode, breakpoints=breakpoints)
    oracle_cpu = time.process_time() - t0
    sensitivity, harmonic_sensitivity = None, None
    if kind == "backlash":   # the oracle's own trace under a 0.1 % change of the play
        wider = {"coupling_backlash": {"b_l": 1.001 * effects["coupling_backlash"]["b_l"]}}
        o2 = oracle.oracle_simulate(PAPER, command, duration, t_eval, experiment=experiment, effects=wider,
                                    mode=mode, breakpoints=breakpoints)
        sensitivity = max(oracle.nrmse(o2.theta, o.theta), oracle.nrmse(o2.x, o.x))
        if freq:   # and of its first harmonic
            h1 = [_harmonic(t_eval, getattr(o, k), freq) for k in ("theta", "x")]
            h2 = [_harmonic(t_eval, getattr(o2, k), freq) for k in ("theta", "x")]
            harmonic_sensitivity = (max(abs(abs(b) / abs(a) - 1) for a, b in zip(h1, h2)),
                                    max(abs(math.degrees(np.angle(b / a))) for a, b in zip(h1, h2)))
    for dt, r in zip(runnable, sims):
        row = {}
        for signal in ("theta", "x"):
            if experiment == "valve" and signal == "theta":
                continue
            ref = np.interp(r.t, o.t, getattr(o, signal))
            sim = getattr(r, signal)
            row[signal] = oracle.nrmse(sim, ref)
            if freq:
                h_sim, h_ref = _harmonic(r.t, sim, freq), _harmonic(r.t, ref, freq)
                row[signal + "_phase"] = math.degrees(np.angle(h_sim / h_ref))
                row[signal + "_amp"] = abs(h_sim) / abs(h_ref) - 1.0
        if cmd_label == REVERSAL and "cavitation" in effects:
            row["cavity"] = float(r.extras["cavity_volume"].max() / max(o.cavity_volume.max(), 1e-300) - 1.0)
            row["p_min"] = float(r.chamber_pressure.min())
        row["substeps"] = int(build_model(PAPER, eff, experiment, dt)[1].numerics["substeps"])
        results[dt] = row
    return {"case": case, "auto": auto, "results": results, "oracle_cpu": oracle_cpu,
            "oracle_p_min": float(o.chamber_pressure.min()), "sensitivity": sensitivity,
            "harmonic_sensitivity": harmonic_sensitivity}


def _judged_by_harmonic(res):
    return res["case"][5] == "backlash" and res["sensitivity"] > 1e-3


def _chaotic(res):
    """A backlash case the oracle itself cannot fix even through its first harmonic."""
    if not _judged_by_harmonic(res):
        return False
    hs = res["harmonic_sensitivity"]
    return hs is None or hs[0] > 0.5 * TOLERANCE or hs[1] > 0.5 * PHASE_TOLERANCE


def _verdict(res, dt):
    label, effects, cmd_label, experiment, mode, kind = res["case"]
    row = res["results"].get(dt, {})
    if "error" in row:
        return "refused"
    if kind == "shown" or _chaotic(res):
        return "chaotic: no claim" if kind != "shown" else "-"
    worst = max(row.get("theta", 0.0), row.get("x", 0.0))
    phase = max(abs(row.get("theta_phase", 0.0)), abs(row.get("x_phase", 0.0)))
    amp = max(abs(row.get("theta_amp", 0.0)), abs(row.get("x_amp", 0.0)))
    if _judged_by_harmonic(res):
        return "ok (harmonic)" if amp <= TOLERANCE and phase <= PHASE_TOLERANCE else "FAILS (harmonic)"
    return "ok" if worst <= TOLERANCE and phase <= PHASE_TOLERANCE else "FAILS"


def _cell(row, harmonic):
    if "error" in row:
        return "refused"
    if harmonic:
        amp = max(abs(row.get("theta_amp", 0.0)), abs(row.get("x_amp", 0.0)))
        phase = max(abs(row.get("theta_phase", 0.0)), abs(row.get("x_phase", 0.0)))
        return f"h1 {100 * amp:.2f} % / {phase:.2f} deg"
    parts = []
    if "theta" in row:
        parts.append(f"{100 * row['theta']:.3f}")
    parts.append(f"{100 * row['x']:.3f}")
    return " / ".join(parts)


def main(argv=None):
    from valve2d.sim.model import DEFAULT_TIMESTEP_S

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a few cases only")
    ap.add_argument("--jobs", type=int, default=1, help="processes for the oracle runs")
    args = ap.parse_args(argv)
    todo = cases(args.quick)
    t0 = time.time()
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            results = list(pool.map(run_case, todo))
    else:
        results = [run_case(c) for c in todo]
    wall = time.time() - t0
    cert = DEFAULT_TIMESTEP_S
    head = " | ".join(f"{dt * 1e6:g} us" for dt in DTS)
    lines = ["# Accuracy against the independent oracle (tests/oracle.py)", "",
             f"Certified step: {cert * 1e6:g} us (sim/model.py DEFAULT_TIMESTEP_S). Each cell: NRMSE of the "
             "measured theta / x [%] against the oracle over the whole run (x only on the valve rig); "
             "'harmonic' rows: the first harmonic's amplitude error [%] / phase error [deg] (a backlash "
             "trace the oracle itself cannot fix, see the script's docstring). 'auto' is the step valve2d "
             "chooses for the case "
             "(smaller than the certified one only with oil_compressibility) with its rotation "
             "substeps; the verdict is at that step: NRMSE <= 0.5 % and |phase| <= 1 deg at the "
             "command frequency.", "",
             f"| model | command | {head} | auto step [us] (substeps) | at auto | "
             "phase theta / x at auto [deg] | verdict |",
             "|---|---|" + "---|" * len(DTS) + "---|---|---|---|"]
    for res in results:
        label, effects, cmd_label, experiment, mode, kind = res["case"]
        auto = res["auto"]
        harmonic = _judged_by_harmonic(res)
        cells = [_cell(res["results"][dt], harmonic) for dt in DTS]
        row = res["results"].get(auto, {})
        phase = ""
        if "x_phase" in row:
            phase = (f"{row['theta_phase']:+.3f} / " if "theta_phase" in row else "") + f"{row['x_phase']:+.3f}"
        name = label + (" (smooth)" if mode == "smooth" else "")
        if res["sensitivity"] is not None:
            tail = ": harmonic" if harmonic else ""
            if res["harmonic_sensitivity"] is not None and harmonic:
                a, ph = res["harmonic_sensitivity"]
                tail += f" {100 * a:.2g} % / {ph:.2g} deg"
            name += f" [oracle moves {100 * res['sensitivity']:.2g} % for 0.1 % of b_l{tail}]"
        lines.append(f"| {name} | {cmd_label} | " + " | ".join(cells) +
                     f" | {auto * 1e6:.4g} ({row.get('substeps', '-')}) | {_cell(row, harmonic)} | {phase} | "
                     f"{_verdict(res, auto)} |")
    cav = [r for r in results if r["case"][2] == REVERSAL and r["case"][1]]
    if cav:
        res = cav[0]
        lines += ["", "## Cavitation on the valve rig (an abrupt imposed reversal, docs/physics.md 6.2)", "",
                  f"The oracle's chamber reaches p_v = {res['oracle_p_min'] / 1e6:.3g} MPa; the ~20 us suction "
                  "through hole B needs a fine step: with cavitation on the valve rig the automatic step is "
                  f"{res['auto'] * 1e6:g} us (sim/model.py CAVITATION_TIMESTEP_S; digital runs never cavitate).", "",
                  "| dt [us] | NRMSE x [%] | cavity peak vs oracle [%] | min p_c [MPa] |", "|---|---|---|---|"]
        for dt in sorted(res["results"], reverse=True):
            row = res["results"][dt]
            if "error" in row:
                continue
            lines.append(f"| {dt * 1e6:g} | {100 * row['x']:.3f} | {100 * row['cavity']:+.1f} | "
                         f"{row['p_min'] / 1e6:.3g} |")
    lines += ["", f"{len(results)} cases; oracle CPU {sum(r['oracle_cpu'] for r in results):.0f} s; "
              f"wall {wall:.0f} s with {args.jobs} job(s)."]
    failing = [r for r in results if _verdict(r, r["auto"]).startswith("FAILS")]
    chaotic = [r for r in results if _verdict(r, r["auto"]) == "chaotic: no claim"]
    lines.append(f"Cases failing at their automatic step: {len(failing)}; chaotic (no claim): {len(chaotic)}.")
    write_result("accuracy", "\n".join(lines))


if __name__ == "__main__":
    main()
