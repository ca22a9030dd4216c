"""Simulator benchmarks (issue "The valve simulator"), all measured in one run.

1. Per-step cost of the full model against MuJoCo's bare step of the same MJCF
   with the custom laws removed (goal: within 1.3x).
2. Real-time factor on one core at the default timestep (goal: >= 25x).
3. Convergence study certifying the default timestep: NRMSE of theta and x and
   the first-harmonic phase at 300 Hz against dt -> 0 (goal: <= 0.5 % and 1 deg).
4. The same runs by scipy solve_ivp on the same equations (the test oracle) at
   equal accuracy (goal: valve2d >= 50x faster).

    python benchmarks/simulator_benchmark.py  [--quick]

Writes benchmarks/results/simulator.md and prints it.
"""
from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np
from report import write_result  # benchmarks/report.py

from valve2d.sim.commands import Sine, Step
from valve2d.sim.model import DEFAULT_TIMESTEP_S, build_model, initial_state, model_path
from valve2d.sim.parameters import PAPER
from valve2d.sim.simulate import Run, _controls, simulate, simulate_batch

HERE = Path(__file__).resolve().parent
from valve2d.sim.simulate import _CONTROL_SPEC as CONTROL_SPEC  # ctrl + userdata, as simulate() does


def best_of(fn, repeats=7):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bare_model() -> mujoco.MjModel:
    """The same MJCF without the valve2d plugin and its helper actuators."""
    xml = Path(model_path("valve.xml")).read_text()
    xml = re.sub(r"<extension>.*?</extension>", "", xml, flags=re.S)
    xml = re.sub(r"<actuator>.*?</actuator>", "", xml, flags=re.S)
    return mujoco.MjModel.from_xml_string(xml)


def step_cost(n_steps=40000):
    m, setup = build_model(PAPER)
    run = Run(Sine(0.25 * PAPER.full_stroke, 150.0), n_steps * m.opt.timestep)
    ctrl, _ = _controls(run, setup, n_steps, m.opt.timestep)
    d = mujoco.MjData(m)
    init = initial_state(m)[None]
    control = np.hstack([np.zeros((n_steps, m.nu)), ctrl])[None]
    full = best_of(lambda: mujoco.rollout.rollout(m, d, init, control, control_spec=CONTROL_SPEC)) / n_steps
    mb = bare_model()
    mb.opt.timestep = m.opt.timestep
    db = mujoco.MjData(mb)
    ib = np.zeros((1, mujoco.mj_stateSize(mb, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    bare = best_of(lambda: mujoco.rollout.rollout(mb, db, ib, np.zeros((1, n_steps, 4)),
                                                  control_spec=CONTROL_SPEC)) / n_steps
    return full, bare


def real_time_factor(dt, duration=1.0):
    run = Run(Sine(0.25 * PAPER.full_stroke, 150.0), duration, dt=dt)
    wall = best_of(lambda: simulate(run), repeats=3)
    return duration / wall, wall


def first_harmonic(t, y, f, t0):
    m = t >= t0
    w = 2 * np.pi * f
    A = np.column_stack([np.sin(w * t[m]), np.cos(w * t[m]), np.ones(m.sum())])
    c = np.linalg.lstsq(A, y[m], rcond=None)[0]
    return c[0] + 1j * c[1]


def convergence(dts, amplitudes=(0.1, 0.25, 1.0), f=300.0, duration=0.04, dt_ref=1e-6):
    rows = []
    for amp in amplitudes:
        cmd = Sine(amp * PAPER.full_stroke, f)
        res = simulate_batch([Run(cmd, duration, dt=dt) for dt in [dt_ref, *dts]])
        ref = res[0]
        n_periods = int((duration - 0.01) * f)
        tg = np.linspace(duration - n_periods / f, duration, 4000, endpoint=False)
        refs = {k: np.interp(tg, ref.t, getattr(ref, k)) for k in ("theta", "x")}
        h_ref = {k: first_harmonic(tg, refs[k], f, tg[0]) for k in refs}
        for dt, r in zip(dts, res[1:]):
            row = {"amp": amp, "dt": dt}
            for k in ("theta", "x"):
                y = np.interp(tg, r.t, getattr(r, k))
                row[f"nrmse_{k}"] = np.sqrt(np.mean((y - refs[k]) ** 2) / np.mean(refs[k] ** 2))
                row[f"phase_{k}"] = np.degrees(np.angle(first_harmonic(tg, y, f, tg[0]) / h_ref[k]))
            rows.append(row)
    return rows


def oracle_comparison():
    """valve2d vs scipy solve_ivp (tests/oracle.py, an independent implementation of the
    same equations) on a 25 % sine at 150 Hz and a 25 % step, at equal accuracy: the
    reference is the oracle at rtol 1e-9; the oracle's rtol is loosened as far as its
    error stays no larger than valve2d's at the default timestep."""
    sys.path.insert(0, str(HERE.parent / "tests"))
    try:
        import oracle  # the test-only independent implementation
    except ImportError:
        return None
    out = []
    for label, cmd, duration in (("25 % sine 150 Hz, 50 ms", Sine(0.25 * PAPER.full_stroke, 150.0), 0.05),
                                 ("25 % step, 30 ms", Step(0.25 * PAPER.full_stroke), 0.03)):
        t_eval = np.linspace(0.0, duration, 2001)
        ref = oracle.oracle_simulate(PAPER, cmd, duration, t_eval, rtol=1e-9)

        def err(th, x):
            return max(np.sqrt(np.mean((th - ref.theta) ** 2) / np.mean(ref.theta ** 2)),
                       np.sqrt(np.mean((x - ref.x) ** 2) / np.mean(ref.x ** 2)))

        run = Run(cmd, duration)
        wall_v = best_of(lambda: simulate(run), repeats=5)
        r = simulate(run)
        e_v = err(np.interp(t_eval, r.t, r.theta), np.interp(t_eval, r.t, r.x))
        chosen = None
        for rtol in (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6, 1e-7):
            t0 = time.perf_counter()
            o = oracle.oracle_simulate(PAPER, cmd, duration, t_eval, rtol=rtol)
            wall_o = time.perf_counter() - t0
            chosen = (rtol, wall_o, err(o.theta, o.x))
            if chosen[2] <= e_v:
                break
        out.append({"case": label, "valve2d_s": wall_v, "valve2d_err": e_v, "rtol": chosen[0],
                    "scipy_s": chosen[1], "scipy_err": chosen[2], "ratio": chosen[1] / wall_v})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    lines = ["# Simulator benchmark", "",
             f"Machine: {__import__('os').cpu_count()} cores; MuJoCo {mujoco.__version__}; "
             f"default dt = {DEFAULT_TIMESTEP_S * 1e6:g} us.", ""]
    full, bare = step_cost()
    lines += ["## Per-step cost (rollout, best of 7, 40 000 steps)", "",
              "| model | us / step |", "|---|---|",
              f"| full valve2d (plugin laws) | {full * 1e6:.2f} |",
              f"| bare MJCF (same bodies, no custom laws) | {bare * 1e6:.2f} |",
              f"| ratio (goal <= 1.3) | {full / bare:.2f} |", ""]
    lines += ["## Real-time factor (one core, 1 s of 25 % sine at 150 Hz, incl. controller)", "",
              "| dt [us] | wall [s] | real-time factor (goal >= 25) |", "|---|---|---|"]
    for dt in (DEFAULT_TIMESTEP_S, 50e-6):
        rtf, wall = real_time_factor(dt)
        lines.append(f"| {dt * 1e6:g} | {wall:.3f} | {rtf:.1f} |")
    lines.append("")
    dts = [100e-6, 50e-6, 31.25e-6, 25e-6, 12.5e-6, 5e-6] if not args.quick else [50e-6, 25e-6]
    rows = convergence(dts)
    lines += ["## Convergence at 300 Hz against dt -> 0 (reference dt = 1 us)", "",
              "| amplitude | dt [us] | NRMSE theta [%] | NRMSE x [%] | phase err theta [deg] | phase err x [deg] |",
              "|---|---|---|---|---|---|"]
    for r in rows:
        mark = " **(default)**" if abs(r["dt"] - DEFAULT_TIMESTEP_S) < 1e-12 else ""
        lines.append(f"| {r['amp']:.2f} | {r['dt'] * 1e6:g}{mark} | {100 * r['nrmse_theta']:.3f} | "
                     f"{100 * r['nrmse_x']:.3f} | {r['phase_theta']:+.3f} | {r['phase_x']:+.3f} |")
    lines.append("")
    oc = oracle_comparison()
    if oc:
        lines += ["## valve2d vs scipy solve_ivp (tests/oracle.py, same equations) at equal accuracy", "",
                  "Error = max NRMSE of theta and x against the oracle at rtol 1e-9; the oracle "
                  "(scipy LSODA, restarted at every PWM edge) is run at the loosest rtol whose error "
                  "is no larger than valve2d's at the default timestep.", "",
                  "| case | valve2d wall [s] | valve2d err [%] | solve_ivp rtol | solve_ivp wall [s] | "
                  "solve_ivp err [%] | speed-up (goal >= 50) |", "|---|---|---|---|---|---|---|"]
        for r in oc:
            lines.append(f"| {r['case']} | {r['valve2d_s']:.4f} | {100 * r['valve2d_err']:.3f} | {r['rtol']:g} | "
                         f"{r['scipy_s']:.2f} | {100 * r['scipy_err']:.3f} | {r['ratio']:.0f}x |")
        lines.append("")
    text = "\n".join(lines)
    write_result("simulator", text)


if __name__ == "__main__":
    main()
