"""What the fidelity options of docs/physics.md 6.2 cost per step, and what they cost when off.

    python benchmarks/effects_cost.py [--repeats 7] [--baseline-tree DIR]

CPU seconds (process time, best of --repeats; run it `nice`d or on a quiet machine) of
a 1 s run of a 25 % sine at 150 Hz (controller included) and of the bare rollout per
step, for the nominal valve and for each new effect at a typical value (at the step the
simulator takes for it). With --baseline-tree DIR (a directory holding an importable
`valve2d/` package of another checkout with its plugin built, e.g. the code before these
effects) the nominal runs are also timed with that code, alternately with this one, and
their ratio is reported: the cost of the effects when they are off.

Writes benchmarks/results/effects_cost.md and prints it.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from report import write_result  # benchmarks/report.py

HERE = Path(__file__).resolve().parent

EFFECTS = {
    "flow_force": ("flow_force", {}),
    "laminar_transition (Re_c 150)": ("laminar_transition", {"Re_c": 150.0}),
    "clearance_geometry (5 mm)": ("clearance_geometry", {"l_land": 5e-3}),
    "voltage_drive (1.5 ohm, 3 mH, K_e 50)": ("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 50.0}),
    "breakaway_friction (7.5 / 5 mN m)": ("breakaway_friction", {"T_s": 7.5e-3, "T_f": 5e-3}),
    "coupling_backlash (0.3 deg)": ("coupling_backlash", {"b_l": 5.236e-3}),
    "sensor_lowpass (2 kHz)": ("sensor_lowpass", {"f_x": 2e3, "f_theta": 2e3}),
    "cavitation": ("cavitation", {}),
}


def timings(effect=None, repeats=7) -> dict:
    """CPU time of a 1 s run and per-step rollout cost, in this process's valve2d."""
    import mujoco
    import mujoco.rollout
    import numpy as np

    from valve2d import PAPER, Effect, Run, Sine, simulate
    from valve2d.sim.model import build_model, initial_state
    from valve2d.sim.simulate import _CONTROL_SPEC, _controls

    effects = (Effect(*effect),) if effect else ()
    run = Run(Sine(0.25 * PAPER.full_stroke, 150.0), 1.0, effects=effects)
    simulate(run)

    def best(fn):
        out = float("inf")
        for _ in range(repeats):
            t0 = time.process_time()
            fn()
            out = min(out, time.process_time() - t0)
        return out

    whole = best(lambda: simulate(run))
    m, setup = build_model(PAPER, effects)
    n = int(round(1.0 / m.opt.timestep))
    ctrl, _ = _controls(Run(run.command, n * m.opt.timestep, effects=effects), setup, n, m.opt.timestep)
    d = mujoco.MjData(m)
    init = initial_state(m)[None]
    control = np.hstack([np.zeros((n, m.nu)), ctrl])[None]
    step = best(lambda: mujoco.rollout.rollout(m, d, init, control, control_spec=_CONTROL_SPEC)) / n
    return {"run_s": whole, "step_us": step * 1e6, "dt_us": m.opt.timestep * 1e6}


def baseline_timings(tree: Path, repeats: int) -> dict:
    """The nominal timings with the valve2d package found in `tree`, in a subprocess."""
    code = (
        "import sys, json; sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in "
        "(type(f).__module__ + getattr(f, '__name__', '')).lower()]; "
        f"sys.path.insert(0, {str(tree)!r}); sys.path.insert(1, {str(HERE)!r}); "
        "import valve2d; assert valve2d.__file__.startswith(" + repr(str(tree)) + "), valve2d.__file__; "
        f"from effects_cost import timings; print(json.dumps(timings(None, {repeats})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--baseline-tree", type=Path, help="a checkout's package dir to time the nominal run with")
    ap.add_argument("--rounds", type=int, default=3, help="alternations of this code and the baseline")
    args = ap.parse_args(argv)
    lines = ["# Cost of the fidelity options", "",
             "`python benchmarks/effects_cost.py`: CPU seconds, best of "
             f"{args.repeats}; a 1 s run of a 25 % sine at 150 Hz (controller included) and the bare "
             "rollout per step.", "",
             f"Machine: {__import__('os').cpu_count()} cores; MuJoCo {__import__('mujoco').__version__}.", ""]
    nominal = timings(None, args.repeats)
    if args.baseline_tree:
        ours, theirs = [nominal], []
        for _ in range(args.rounds):
            theirs.append(baseline_timings(args.baseline_tree.resolve(), args.repeats))
            ours.append(timings(None, args.repeats))
        best_ours = {k: min(t[k] for t in ours) for k in ("run_s", "step_us")}
        best_theirs = {k: min(t[k] for t in theirs) for k in ("run_s", "step_us")}
        lines += ["## Every effect off: this code against the baseline", "",
                  f"Baseline: `{args.baseline_tree}`; best over {args.rounds} alternations.", "",
                  "| code | 1 s run [CPU s] | rollout [us / step] |", "|---|---|---|",
                  f"| baseline | {best_theirs['run_s']:.4f} | {best_theirs['step_us']:.3f} |",
                  f"| this code | {best_ours['run_s']:.4f} | {best_ours['step_us']:.3f} |",
                  f"| ratio | {best_ours['run_s'] / best_theirs['run_s']:.3f} | "
                  f"{best_ours['step_us'] / best_theirs['step_us']:.3f} |", ""]
        nominal = {**nominal, **best_ours}
    lines += ["## Each effect on", "",
              "| model | dt [us] | 1 s run [CPU s] | rollout [us / step] | per step vs nominal |",
              "|---|---|---|---|---|",
              f"| nominal | {nominal['dt_us']:.3g} | {nominal['run_s']:.4f} | {nominal['step_us']:.3f} | 1.00 |"]
    for label, effect in EFFECTS.items():
        t = timings(effect, args.repeats)
        lines.append(f"| {label} | {t['dt_us']:.3g} | {t['run_s']:.4f} | {t['step_us']:.3f} | "
                     f"{t['step_us'] / nominal['step_us']:.2f} |")
    text = "\n".join(lines)
    write_result("effects_cost", text)


if __name__ == "__main__":
    main()
