"""What each fidelity option of docs/physics.md 6.2 does to the valve's -3 dB bandwidth at
25 % and 100 % of full stroke, at a physically typical value (sine dwells of
sim/frequency.py, `paper` set, pwm).

    python benchmarks/effects_bandwidth.py [--quick]

Each configuration is swept on a dense grid around the nominal bandwidth (31 log-spaced
dwells over 0.55-1.6x, falling back to the default grid when the crossing lies outside);
the -3 dB point is interpolated in log f. Laminar transition is compared with the
nominal valve of the same h0. Writes benchmarks/results/effects_bandwidth.md and prints it.
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from report import write_result  # benchmarks/report.py

from valve2d.sim.effects import Effect
from valve2d.sim.frequency import bandwidth, default_frequencies, sweep
from valve2d.sim.model import build_model
from valve2d.sim.parameters import PAPER

HERE = Path(__file__).resolve().parent
AMPLITUDES = (0.25, 1.0)
DEG = math.pi / 180

# (label, parameters, effects, why the value is typical)
CONFIGS = [
    ("nominal", PAPER, (), "docs/physics.md 5"),
    ("flow_force (phi_j 69 deg, k_f 1)", PAPER, (Effect("flow_force", {}),),
     "von Mises' jet angle for a sharp edge; k_f 1: the momentum law unscaled (Merritt 5-3)"),
    ("nominal, h0 = 0.03 mm", PAPER.replace(h0=0.03e-3), (), "spool 1 of Table 2"),
    ("laminar Re_c 12, h0 = 0.03 mm", PAPER.replace(h0=0.03e-3), (Effect("laminar_transition", {"Re_c": 12.0}),),
     "Simscape's default for sharp-edged orifices"),
    ("laminar Re_c 150, h0 = 0.03 mm", PAPER.replace(h0=0.03e-3), (Effect("laminar_transition", {"Re_c": 150.0}),),
     "a late transition (the orifice stays laminar to 12x the default Reynolds number)"),
    ("laminar Re_c 12, h0 = 0.11 mm", PAPER, (Effect("laminar_transition", {"Re_c": 12.0}),), "as above, spool 3"),
    ("laminar Re_c 150, h0 = 0.11 mm", PAPER, (Effect("laminar_transition", {"Re_c": 150.0}),), "as above, spool 3"),
    ("clearance_geometry l_land 5 mm", PAPER, (Effect("clearance_geometry", {"l_land": 5e-3}),),
     "a sealing land of a 12 mm spool; delta = 5.1 um (Table 2)"),
    ("voltage_drive 1.5 ohm 3 mH, K_e 0", PAPER,
     (Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 0.0}),),
     "2 A hybrid stepper (K_b = T_m/i_0 = 0.09 V s/rad), constant-voltage drive: tau_e = L/R = 2 ms"),
    ("voltage_drive 1.5 ohm 3 mH, K_e 50", PAPER,
     (Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 50.0}),),
     "the same with current feedback K_e = 50: tau_e = 39 us"),
    ("breakaway T_s 7.5, T_f 5 mN m", PAPER,
     (Effect("breakaway_friction", {"T_s": 7.5e-3, "T_f": 5e-3}),),
     "a few % of T_m = 0.18 N m; T_s = 1.5 T_f; w_s the doc's default 0.1 rad/s"),
    ("backlash 0.1 deg", PAPER, (Effect("coupling_backlash", {"b_l": 0.1 * DEG}),),
     "play of a tight keyed or clamped shaft coupling"),
    ("backlash 0.5 deg", PAPER, (Effect("coupling_backlash", {"b_l": 0.5 * DEG}),),
     "play of a loose (splined, worn) coupling"),
    ("sensor_lowpass 5 kHz", PAPER, (Effect("sensor_lowpass", {"f_x": 5e3, "f_theta": 5e3}),),
     "sensor conditioning with a few-kHz bandwidth"),
    ("sensor_lowpass 2 kHz", PAPER, (Effect("sensor_lowpass", {"f_x": 2e3, "f_theta": 2e3}),),
     "the same, at the low end"),
    ("cavitation (p_v -1 bar gauge)", PAPER, (Effect("cavitation", {}),),
     "tank at atmosphere, vapour pressure near absolute zero"),
]


def model_timestep(params, effects) -> float:
    """The simulator's default step for these effects (backlash resolves its contact mode)."""
    m, _ = build_model(params, tuple(effects))
    return m.opt.timestep


def f3db(params, effects, amplitude, freqs, dt):
    result = sweep(params, effects, amplitudes=(amplitude,), freqs_hz=freqs, dt=dt, progress=False)
    return bandwidth(result, amplitude)[0], result


def measure(configs, quick=False):
    """Every configuration of one h0 is swept on the same grid as its nominal valve (so an
    effect that changes nothing changes the bandwidth by exactly 0)."""
    rows, nominal_by_h0, grids = [], {}, {}
    points = 13 if quick else 31
    for label, params, effects, why in configs:
        dt = model_timestep(params, effects)
        row = {"label": label, "why": why, "dt": dt}
        for a in AMPLITUDES:
            key = (params.h0, a)
            t0 = time.process_time()
            if key not in grids:    # the nominal of this h0: a coarse sweep places the grid
                coarse, _ = f3db(params, (), a, default_frequencies(params, 30 if not quick else 15), dt)
                grids[key] = np.geomspace(0.55 * coarse, min(1.6 * coarse, 0.95 / (2 * params.T)), points)
            value, result = f3db(params, effects, a, grids[key], dt)
            if not math.isfinite(value):
                value, result = f3db(params, effects, a, default_frequencies(params), dt)
            if not effects:
                nominal_by_h0[key + (dt,)] = value
            elif key + (dt,) not in nominal_by_h0:   # the nominal at this effect's step
                nominal_by_h0[key + (dt,)] = f3db(params, (), a, grids[key], dt)[0]
            row[a] = value
            row[f"change_{a}"] = 100.0 * (value / nominal_by_h0[key + (dt,)] - 1.0)
            row[f"slips_{a}"] = int(np.sum(result.slips))
            row[f"cpu_{a}"] = time.process_time() - t0
        rows.append(row)
    return rows


def table(rows) -> str:
    lines = ["| configuration | dt [us] | f-3dB 25 % [Hz] | change | f-3dB 100 % [Hz] | change | why typical |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [r["label"], f"{r['dt'] * 1e6:.3g}"]
        for a in AMPLITUDES:
            cells += [f"{r[a]:.1f}" + (f" ({r[f'slips_{a}']} slips)" if r[f"slips_{a}"] else ""),
                      f"{r[f'change_{a}']:+.2f} %"]
        cells.append(r["why"])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer dwells (a smoke run)")
    args = ap.parse_args(argv)
    t0 = time.process_time()
    rows = measure(CONFIGS, args.quick)
    text = "\n".join([
        "# Fidelity options and the -3 dB bandwidth",
        "",
        "`python benchmarks/effects_bandwidth.py`: sine dwells of sim/frequency.py (`paper` set, pwm), "
        "31 log-spaced dwells over 0.55-1.6x the nominal bandwidth, -3 dB interpolated in log f. "
        "Changes are against the nominal valve of the same h0 at the same step. Backlash runs at its "
        "default step (the coupling's torsion resolved, omega dt <= 0.2).",
        "",
        f"Machine: {__import__('os').cpu_count()} cores; MuJoCo {__import__('mujoco').__version__}.",
        "",
        table(rows),
        "",
        f"CPU time: {time.process_time() - t0:.0f} s.",
    ])
    write_result("effects_bandwidth", text)


if __name__ == "__main__":
    main()
