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
phase within 1 deg at 300 Hz for every case marked "certified". coupling_backlash under
PWM makes the nearly free spool (B_s = 0) rattle in the play; where that motion is chaotic
(nearby trajectories separating e-fold per ms: two integrations of the oracle itself at
rtol 1e-9 and 1e-10 disagree) the trace is not a measure of the integrator and only the
first harmonic is compared: the case is marked "harmonic". Writes
benchmarks/results/accuracy.md and prints it.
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

DTS = (100e-6, 62.5e-6, 50e-6, 25e-6)
TOLERANCE = 0.005        # NRMSE
PHASE_TOLERANCE = 1.0    # deg
SINE_S, STEP_S = 0.04, 0.02

# every effect of docs/physics.md 6 at a typical value (the values of tests/test_rest_state.py)
TYPICAL = {
    "rotary_friction": {"T_f": 5e-3}, "load_torque": {"T_L": 0.01}, "detent_torque": {"T_d": 0.01},
    "coil_lag": {"tau_e": 1e-4}, "coupling_compliance": {"k_t": 5.0}, "clearance_leakage": {"G_l": 2e-14},
    "supply_pressure": {"p_s": 7e6}, "oil_compressibility": {"bulk_modulus": 1.4e9},
    "spool_friction": {"F_c": 5.0}, "sensor_delay": {"tau_x": 1e-4, "tau_theta": 2e-4},
    "sensor_gain": {"k_x": 1.05, "k_theta": 0.97}, "flow_force": {}, "laminar_transition": {"Re_c": 150.0},
    "clearance_geometry": {"l_land": 5e-3}, "voltage_drive": {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0.0},
    "breakaway_friction": {"T_s": 7.5e-3, "T_f": 5e-3}, "coupling_backlash": {"b_l": 5e-3},
    "sensor_lowpass": {"f_x": 2000.0, "f_theta": 3000.0}, "cavitation": {},
}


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
        "reversal 100 % at 0.3 ms (valve rig)": (None, 0.002, None),
    }


def cases(quick: bool):
    """(label, effects {name: params}, command label, experiment, mode, kind); kind is
    'certified' (NRMSE and phase must hold), 'harmonic' (chaotic trace: first harmonic only)
    or 'shown' (reported, no claim)."""
    nominal = ["sine 10 % 300 Hz", "sine 25 % 300 Hz", "sine 100 % 300 Hz", "sine 10 % 150 Hz",
               "step 10 %", "step 25 %", "step 100 %"]
    if quick:
        nominal = ["sine 10 % 300 Hz", "step 25 %"]
    out = [("nominal", {}, c, "digital", "pwm", "certified") for c in nominal]
    out.append(("nominal, valve rig", {}, "sine 25 % 300 Hz", "valve", "pwm", "certified"))
    per_effect = ["sine 25 % 300 Hz", "sine 10 % 150 Hz", "step 25 %"] if not quick else ["sine 25 % 300 Hz"]
    for name, params in TYPICAL.items():
        for c in per_effect:
            kind = "certified"
            if name == "coupling_backlash" and c.startswith("sine 10 %"):
                kind = "harmonic"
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
        out.append(("coupling_backlash 0.5 deg, field held", {"coupling_backlash": {"b_l": math.radians(0.5)}},
                    "sine 25 % 300 Hz", "digital", "smooth", "certified"))
        out.append(("coupling_backlash 0.5 deg", {"coupling_backlash": {"b_l": math.radians(0.5)}},
                    "sine 25 % 300 Hz", "digital", "pwm", "harmonic"))
        out.append(("oil_compressibility 3e8 Pa, valve rig", {"oil_compressibility": {"bulk_modulus": 3e8}},
                    "step 10 %", "valve", "pwm", "certified"))
        out.append(("cavitation, valve rig", {"cavitation": {}}, "reversal 100 % at 0.3 ms (valve rig)",
                    "valve", "pwm", "shown"))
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
    if label.startswith("cavitation"):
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
        if label.startswith("cavitation"):
            row["cavity"] = float(r.extras["cavity_volume"].max() / max(o.cavity_volume.max(), 1e-300) - 1.0)
            row["p_min"] = float(r.chamber_pressure.min())
        row["substeps"] = int(build_model(PAPER, eff, experiment, dt)[1].numerics["substeps"])
        results[dt] = row
    return {"case": case, "auto": auto, "results": results, "oracle_cpu": oracle_cpu,
            "oracle_p_min": float(o.chamber_pressure.min())}


def _verdict(res, dt):
    label, effects, cmd_label, experiment, mode, kind = res["case"]
    row = res["results"].get(dt, {})
    if "error" in row:
        return "refused"
    if kind == "shown":
        return "-"
    worst = max(row.get("theta", 0.0), row.get("x", 0.0))
    phase = max(abs(row.get("theta_phase", 0.0)), abs(row.get("x_phase", 0.0)))
    amp = max(abs(row.get("theta_amp", 0.0)), abs(row.get("x_amp", 0.0)))
    if kind == "harmonic":
        return "ok (harmonic)" if amp <= TOLERANCE and phase <= PHASE_TOLERANCE else "FAILS (harmonic)"
    return "ok" if worst <= TOLERANCE and phase <= PHASE_TOLERANCE else "FAILS"


def _cell(row, kind):
    if "error" in row:
        return "refused"
    if kind == "harmonic":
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
             "'harmonic' rows: the first harmonic's amplitude error [%] / phase error [deg] (the trace is "
             "chaotic, see the script's docstring). 'auto' is the step valve2d chooses for the case "
             "(smaller than the certified one only with oil_compressibility) with its rotation "
             "substeps; the verdict is at that step: NRMSE <= 0.5 % and |phase| <= 1 deg at the "
             "command frequency.", "",
             f"| model | command | {head} | auto step [us] (substeps) | at auto | "
             "phase theta / x at auto [deg] | verdict |",
             "|---|---|" + "---|" * len(DTS) + "---|---|---|---|"]
    for res in results:
        label, effects, cmd_label, experiment, mode, kind = res["case"]
        auto = res["auto"]
        cells = [_cell(res["results"][dt], kind) for dt in DTS]
        row = res["results"].get(auto, {})
        phase = ""
        if "x_phase" in row:
            phase = (f"{row['theta_phase']:+.3f} / " if "theta_phase" in row else "") + f"{row['x_phase']:+.3f}"
        name = label + (" (smooth)" if mode == "smooth" else "")
        lines.append(f"| {name} | {cmd_label} | " + " | ".join(cells) +
                     f" | {auto * 1e6:.4g} ({row.get('substeps', '-')}) | {_cell(row, kind)} | {phase} | "
                     f"{_verdict(res, auto)} |")
    cav = [r for r in results if r["case"][0].startswith("cavitation")]
    if cav:
        res = cav[0]
        lines += ["", "## Cavitation on the valve rig (an abrupt imposed reversal, docs/physics.md 6.2)", "",
                  f"The oracle's chamber reaches p_v = {res['oracle_p_min'] / 1e6:.3g} MPa; the ~20 us suction "
                  "through hole B needs a fine step (no automatic choice: digital runs never cavitate).", "",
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
    lines.append(f"Cases failing at their automatic step: {len(failing)}.")
    write_result("accuracy", "\n".join(lines))


if __name__ == "__main__":
    main()
