"""Simulator benchmarks (issue 10 items 2 and 3), all measured in one run.

    python benchmarks/simulator_benchmark.py [--quick]

1. Per-step cost of the full model (valve2d's plugin) against
   - MuJoCo's bare step of the same MJCF: models/valve2d/valve.xml with its <extension>
     (the valve2d plugin) removed (and any <actuator>), stepped by the same rollout with
     the same control layout: the engine's floor for these three joints (goal: full
     within 1.3x of it);
   - the engine-free fixed-step C integrator of the same equations: the very step the
     plugin takes (sim/native/valve_step.c, v2d_valve_step) in a plain C loop, no MuJoCo:
     the physics limit of this machine.
2. Real-time factor on one core at the certified step: a 1 s, 25 % sine at 150 Hz, the
   controller (schedule, drive inputs) and the result included (goal >= 25x).
3. Honest peers side by side, each at the settings that give the accuracy valve2d has at
   its certified step (max NRMSE of theta and x against tests/oracle.py at rtol 1e-9):
   (a) scipy solve_ivp (LSODA, restarted at every PWM edge like the oracle) with a compiled
       right-hand side: the project's own C laws through ctypes (v2d_valve_rhs; numba was
       not used: solve_ivp calls its right-hand side through Python either way, so a numba
       function would cost the same per call and would be a second implementation of the
       laws), at the loosest rtol whose error is no larger than valve2d's;
   (b) the fixed-step C integrator of item 1 at the certified step (same numbers as the
       plugin: it is the same step);
   (c) the same model with a Python callback (mujoco.set_mjcb_passive on the bare MJCF):
       the plugin's step written in Python, the bridge laws through valve2d.sim.laws'
       ctypes library, what a MuJoCo user would write first; at the certified step.

Timings are process CPU time (best of several runs) and wall time (best of several), so
that a loaded machine inflates neither ratio much; the coordinator reruns this on a quiet
machine. Writes benchmarks/results/simulator.md and prints it.
"""
from __future__ import annotations

import argparse
import ctypes
import math
import os
import re
import sys
import time
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np
from report import write_result  # benchmarks/report.py

from valve2d.sim.commands import Sine, Step
from valve2d.sim.model import DEFAULT_TIMESTEP_S, build_model, initial_state, model_path, plugin_inputs
from valve2d.sim.native import library
from valve2d.sim.parameters import PAPER
from valve2d.sim.simulate import _CONTROL_SPEC as CONTROL_SPEC  # the rollout's control layout
from valve2d.sim.simulate import Run, _controls, simulate

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
P = PAPER
DPTR = ctypes.POINTER(ctypes.c_double)


def best_of(fn, repeats=7):
    """(best CPU seconds, best wall seconds) of `repeats` calls."""
    cpu = wall = math.inf
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    return cpu, wall


def bare_model(dt: float) -> mujoco.MjModel:
    """valve.xml without the valve2d plugin (and without any actuator): same bodies, joints,
    coupling tendon (MuJoCo's own spring and damper) and options, and userdata as wide as
    the nominal model's (build_model: the inputs of one substep)."""
    path = Path(model_path("valve.xml"))
    xml = path.read_text()
    xml = re.sub(r'nuserdata="\d+"', f'nuserdata="{plugin_inputs(1)}"', xml)
    xml = re.sub(r"<extension>.*?</extension>", "", xml, flags=re.S)
    xml = re.sub(r"<actuator>.*?</actuator>", "", xml, flags=re.S)
    assets = {f"assets/{f.name}": f.read_bytes() for f in (path.parent / "assets").iterdir()}
    m = mujoco.MjModel.from_xml_string(xml, assets)
    m.opt.timestep = dt
    return m


def inputs(dt: float, n_steps: int, command=None):
    """The model, its setup and the plugin inputs of n_steps of `command` (25 % sine, 150 Hz)."""
    m, setup = build_model(P, dt=dt)
    command = command or Sine(0.25 * P.full_stroke, 150.0)
    ctrl, _ = _controls(Run(command, n_steps * dt), setup, n_steps, dt)
    return m, setup, np.ascontiguousarray(ctrl)


def fixed_step(m, ctrl, rest=(0.0, 0.0, 0.0, None)):
    """The engine-free fixed-step run of the plugin's step: (theta, x) after each step."""
    n = len(ctrl)
    theta, x = np.empty(n), np.empty(n)
    state0 = (ctypes.c_double * 4)(*rest[:3], 0.5 * P.p_s if rest[3] is None else rest[3])
    rc = library().v2d_fixed_step_run(ctypes.c_void_p(m._address), n, ctrl.ctypes.data_as(DPTR), ctrl.shape[1],
                                      state0, theta.ctypes.data_as(DPTR), x.ctypes.data_as(DPTR))
    if rc != 0:
        raise RuntimeError(f"v2d_fixed_step_run returned {rc}")
    return theta, x


def step_cost(dt, n_steps=20000, repeats=15, timers=True):
    """CPU and wall seconds per step of the three, timed alternately (best of `repeats` each)
    so that a change of the machine's load hits them alike; with MuJoCo's profiling timers
    (its default) or without them (mjcb_time a clock that does not run, as valve2d's own
    rollouts do: sim/simulate.py)."""
    m, setup, ctrl = inputs(dt, n_steps)
    d = mujoco.MjData(m)
    init = initial_state(m)[None]
    control = np.hstack([np.zeros((n_steps, m.nu)), ctrl])[None]
    mb = bare_model(dt)
    db = mujoco.MjData(mb)
    ib = np.zeros((1, mujoco.mj_stateSize(mb, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    cb = np.zeros((1, n_steps, mb.nu + mb.nuserdata))
    runs = {"full": lambda: mujoco.rollout.rollout(m, d, init, control, control_spec=CONTROL_SPEC),
            "bare": lambda: mujoco.rollout.rollout(mb, db, ib, cb, control_spec=CONTROL_SPEC),
            "fixed": lambda: fixed_step(m, ctrl)}
    best = {k: (math.inf, math.inf) for k in runs}
    previous = mujoco.get_mjcb_time()
    if not timers:
        mujoco.set_mjcb_time(library().v2d_no_time)
    try:
        for _ in range(repeats):
            for k, fn in runs.items():
                cpu, wall = best_of(fn, 1)
                best[k] = (min(best[k][0], cpu), min(best[k][1], wall))
    finally:
        mujoco.set_mjcb_time(previous)
    return {k: (v[0] / n_steps, v[1] / n_steps) for k, v in best.items()}


def real_time_factor(dt, duration=1.0, repeats=5):
    run = Run(Sine(0.25 * P.full_stroke, 150.0), duration, dt=dt)
    simulate(run)
    cpu, wall = best_of(lambda: simulate(run), repeats)
    return duration / cpu, duration / wall


# ---------------------------------------------------------------------------------------
# peers
# ---------------------------------------------------------------------------------------
def solve_ivp_peer(command, duration, t_eval, rtol):
    """(a): scipy solve_ivp (LSODA) on the C right-hand side v2d_valve_rhs, restarted at every
    PWM edge (the field is constant on each piece), from the valve at rest at the null."""
    import oracle
    from scipy.integrate import solve_ivp

    m, _ = build_model(P)
    lib = library()
    params = ctypes.create_string_buffer(lib.v2d_valve_params_size())
    if lib.v2d_model_params(ctypes.c_void_p(m._address), params) != 0:
        raise RuntimeError("v2d_model_params failed")
    rhs_c = lib.v2d_valve_rhs
    out = np.empty(6)
    out_p = out.ctypes.data_as(DPTR)

    def rhs(t, y, theta_m):
        yc = np.ascontiguousarray(y, dtype=float)
        rhs_c(params, theta_m, yc.ctypes.data_as(DPTR), out_p)
        return out.copy()

    stroke = P.full_stroke
    scale = np.array([stroke, 100 * stroke, stroke, 100 * stroke, P.screw_lead * stroke,
                      100 * P.screw_lead * stroke])
    atol = rtol * 1e-2 * scale
    pieces, _, _ = oracle.field_pieces(P, command, duration, "pwm", 0.0)
    y = np.zeros(6)
    theta = np.full(len(t_eval), np.nan)
    x = np.full(len(t_eval), np.nan)
    for k, (a, b, theta_m) in enumerate(pieces):
        last = k == len(pieces) - 1
        if last:   # the last piece runs to the last output time
            b = max(b, t_eval[-1])
        sel = np.nonzero((t_eval >= a) & ((t_eval <= b) if last else (t_eval < b)))[0]
        times = t_eval[sel]
        if not len(times) or times[-1] < b:
            times = np.append(times, b)
        sol = solve_ivp(rhs, (a, b), y, method="LSODA", rtol=rtol, atol=atol, args=(theta_m,), t_eval=times)
        if not sol.success:
            raise RuntimeError(sol.message)
        theta[sel], x[sel] = sol.y[2, :len(sel)], sol.y[4, :len(sel)]
        y = sol.y[:, -1]
    return theta, x


class PythonCallbackValve:
    """(c): the plugin's step in Python, called by MuJoCo through mjcb_passive on the bare MJCF
    (nominal valve: the rotation's leapfrog with the twist armature of Gautschi's method and
    trapezoidal dampings, the slide's implicit step by Newton with the bridge laws of
    valve2d.sim.laws' C library, as valve_step.c does)."""

    def __init__(self, dt):
        from valve2d.sim import laws

        self.m = bare_model(dt)
        m = self.m
        self.rotor, self.spool, self.slide = (m.joint(n).dofadr[0] for n in ("rotor", "spool_rotation",
                                                                              "spool_slide"))
        m.body_inertia[m.body("rotor").id, 0] = P.J_r
        m.body_inertia[m.body("spool").id, 0] = P.J_s
        m.body_mass[m.body("spool").id] = P.m_s
        m.jnt_stiffness[m.joint("spool_slide").id] = P.k_a
        m.tendon_stiffness[:] = 0.0          # the callback takes the coupling
        m.tendon_damping[:] = 0.0
        self.d = mujoco.MjData(m)
        mujoco.mj_setConst(m, self.d)
        self.h = dt
        s = 1 / P.J_r + 1 / P.J_s
        half = 0.5 * dt * math.sqrt(P.k_t * s)
        psi = (math.sin(min(half, 1.2)) / half) ** 2
        self.armature = (1 / psi - 1) / s
        self.c_twist = P.c_t / psi + (1 / psi - 1) * (P.B_r / P.J_r**2 + P.B_s / P.J_s**2) / s**2
        self.bp = laws.bridge_params(P)
        self.lib = laws.library()
        self.p_c = 0.5 * P.p_s
        self.kc = ctypes.c_double()

    def passive(self, m, d):
        h, lib, bp = self.h, self.lib, self.bp
        # rotation
        rotor, spool = d.qpos[self.rotor], d.qpos[self.spool]
        w_r, w_s = d.qvel[self.rotor], d.qvel[self.spool]
        za = P.Z * rotor
        t_e = P.T_m * (d.userdata[3] * math.cos(za) - d.userdata[2] * math.sin(za))
        spring = P.k_t * (rotor - spool)
        c = self.c_twist
        f_r = t_e - spring - (P.B_r + c) * w_r + c * w_s
        f_s = spring - (P.B_s + c) * w_s + c * w_r
        a = self.armature
        a_rr, a_ss, a_rs = (P.J_r + a) / h + 0.5 * (P.B_r + c), (P.J_s + a) / h + 0.5 * (P.B_s + c), -a / h - 0.5 * c
        det = a_rr * a_ss - a_rs * a_rs
        dv_r, dv_s = (a_ss * f_r - a_rs * f_s) / det, (a_rr * f_s - a_rs * f_r) / det
        theta_mid = spool + 0.5 * h * (w_s + dv_s)
        # slide: m (v1 - v0)/h = A_L p_c(e(v1), v1) - A_R p_s - k_a x0, Newton on v1
        x0, v0 = d.qpos[self.slide], d.qvel[self.slide]
        area = P.end_area
        v1 = v0
        for _ in range(50):
            e = P.screw_lead * theta_mid - (x0 + 0.5 * h * v1)
            p_c = lib.v2d_chamber_pressure(ctypes.byref(bp), e, v1, self.p_c, ctypes.byref(self.kc))
            k_x = lib.v2d_chamber_flow_gain(ctypes.byref(bp), e, p_c)
            g = area * p_c - 0.5 * area * P.p_s - P.k_a * x0 - P.m_s * (v1 - v0) / h
            dg = -(P.m_s / h + area * (area + 0.5 * h * k_x) / self.kc.value)
            step = -g / dg
            v1 += step
            if abs(step) < 1e-7:
                break
        self.p_c = p_c
        d.qfrc_passive[self.rotor] += P.J_r * dv_r / h
        d.qfrc_passive[self.spool] += P.J_s * dv_s / h
        d.qfrc_passive[self.slide] += P.m_s * (v1 - v0) / h + P.k_a * x0   # MuJoCo adds -k_a x0

    def run(self, ctrl):
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        self.p_c = 0.5 * P.p_s
        n = len(ctrl)
        theta, x = np.empty(n), np.empty(n)
        mujoco.set_mjcb_passive(self.passive)
        try:
            for i in range(n):
                d.userdata[:] = ctrl[i]
                mujoco.mj_step(m, d)
                theta[i], x[i] = d.qpos[self.spool], d.qpos[self.slide]
        finally:
            mujoco.set_mjcb_passive(None)
        return theta, x


def peers(quick: bool):
    import oracle

    dt = DEFAULT_TIMESTEP_S
    cases = [("25 % sine 150 Hz, 50 ms", Sine(0.25 * P.full_stroke, 150.0), 0.05),
             ("25 % step, 30 ms", Step(0.25 * P.full_stroke), 0.03)]
    rows = []
    for label, command, duration in cases[:1] if quick else cases:
        n = int(round(duration / dt))
        t = np.arange(1, n + 1) * dt
        ref = oracle.oracle_simulate(P, command, duration, np.concatenate([[0.0], t]), rtol=1e-9)

        def err(theta, x):
            return max(oracle.nrmse(theta, ref.theta[1:]), oracle.nrmse(x, ref.x[1:]))

        run = Run(command, duration)
        r = simulate(run)
        e_v = err(r.theta[1:], r.x[1:])
        t_v = best_of(lambda: simulate(run), 7)
        row = {"case": label, "valve2d": (t_v, e_v)}
        m, setup, ctrl = inputs(dt, n, command)
        th, x = fixed_step(m, ctrl)
        row["fixed"] = (best_of(lambda: fixed_step(m, ctrl), 7), err(th, x))
        cb = PythonCallbackValve(dt)
        th, x = cb.run(ctrl)
        row["callback"] = (best_of(lambda: cb.run(ctrl), 3), err(th, x))
        chosen = None
        for rtol in (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7):
            th, x = solve_ivp_peer(command, duration, t, rtol)
            e = err(th, x)
            chosen = (rtol, e)
            if e <= e_v:
                break
        rtol = chosen[0]
        row["solve_ivp"] = (best_of(lambda: solve_ivp_peer(command, duration, t, rtol), 3), chosen[1])
        row["rtol"] = rtol
        rows.append(row)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    dt = DEFAULT_TIMESTEP_S
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = ["# Simulator benchmark", "",
             f"Machine: {os.cpu_count()} cores; MuJoCo {mujoco.__version__}; certified dt = {dt * 1e6:g} us; "
             f"load average (1 min) at the start {load:.2f}. CPU = process time, wall = elapsed; "
             "each the best of several runs.", ""]
    lines += ["## Per-step cost (one core, rollout of 20 000 steps of a 25 % sine at 150 Hz, best of 15, "
              "the three timed in turn)", "",
              "MuJoCo 4 reads the clock twice per pipeline stage for its profiling timers unless "
              "`mjcb_time` is set; valve2d's rollouts set it to a clock that does not run "
              "(sim/simulate.py). Both settings, each for all three:", "",
              "| what | timers on (MuJoCo's default): CPU / wall us a step | timers off (as valve2d runs): "
              "CPU / wall us a step |", "|---|---|---|"]
    costs = {flag: step_cost(dt, repeats=5 if args.quick else 15, timers=flag) for flag in (True, False)}
    names = {"full": "valve2d: MuJoCo + the valve2d plugin",
             "bare": "bare MJCF (valve.xml without the plugin: MuJoCo's floor)",
             "fixed": "engine-free fixed-step C (the plugin's step, no MuJoCo)"}
    for key, name in names.items():
        cells = [f"{costs[f][key][0] * 1e6:.3f} / {costs[f][key][1] * 1e6:.3f}" for f in (True, False)]
        lines.append(f"| {name} | {cells[0]} | {cells[1]} |")
    for label, a, b in (("**valve2d / bare** (goal <= 1.3)", "full", "bare"),
                        ("bare / fixed-step C (MuJoCo's floor over the physics limit)", "bare", "fixed"),
                        ("valve2d / fixed-step C", "full", "fixed")):
        cells = [f"{costs[f][a][0] / costs[f][b][0]:.2f} / {costs[f][a][1] / costs[f][b][1]:.2f}"
                 for f in (True, False)]
        lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
    lines.append("")
    lines += ["## Real-time factor (one core, 1 s of 25 % sine at 150 Hz, controller and result included)", "",
              "| dt [us] | real-time factor, CPU | real-time factor, wall | goal |", "|---|---|---|---|"]
    for h in ((dt,) if args.quick else (dt, 25e-6)):
        cpu, wall = real_time_factor(h)
        mark = " (certified)" if h == dt else ""
        lines.append(f"| {h * 1e6:g}{mark} | {cpu:.1f} | {wall:.1f} | {'>= 25' if h == dt else ''} |")
    lines.append("")
    rows = peers(args.quick)
    lines += ["## Peers at equal accuracy (against tests/oracle.py at rtol 1e-9)", "",
              "Error: max NRMSE of theta and x over the run. valve2d, the fixed-step C loop and the Python "
              f"callback run the same step at dt = {dt * 1e6:g} us (same error); solve_ivp at the loosest "
              "rtol whose error is no larger than valve2d's. Times: of the whole run (valve2d: `simulate`, "
              "controller and result included), best of several; ratio = peer / valve2d.", "",
              "| case | peer | setting | error [%] | CPU [ms] | wall [ms] | ratio (CPU) |",
              "|---|---|---|---|---|---|---|"]
    for row in rows:
        t_v = row["valve2d"][0][0]
        for key, name, setting in (("valve2d", "valve2d (MuJoCo + C plugin, rollout)", f"dt {dt * 1e6:g} us"),
                                   ("fixed", "(b) fixed-step C, no engine", f"dt {dt * 1e6:g} us"),
                                   ("callback", "(c) MuJoCo + Python callback", f"dt {dt * 1e6:g} us"),
                                   ("solve_ivp", "(a) scipy solve_ivp LSODA, C right-hand side",
                                    f"rtol {row['rtol']:g}")):
            (cpu, wall), e = row[key]
            ratio = "1" if key == "valve2d" else (f"{cpu / t_v:.2g}" if cpu < t_v else f"{cpu / t_v:.0f}")
            lines.append(f"| {row['case']} | {name} | {setting} | {100 * e:.3f} | {1e3 * cpu:.3g} | {1e3 * wall:.3g} | "
                         f"{ratio} |")
    lines.append("")
    write_result("simulator", "\n".join(lines))


if __name__ == "__main__":
    main()
