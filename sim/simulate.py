"""Stepping the valve: one run or a batch, on MuJoCo's multi-threaded rollout.

A `Run` names a command, a duration, the parameters and effects, the
experiment (`digital`: u -> controller -> stepper -> spool; `valve`: the spool
rotation is imposed as on the paper's Fig. 4 rig) and the timestep. The
controller's field schedule is computed first (it is open loop); MuJoCo then
integrates the whole run in C with the valve2d.valve plugin, several runs in
parallel on all cores.
"""
from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field

import mujoco
import mujoco.rollout
import numpy as np

from valve2d.controllers.microstepping import RateLimitedMicrostepper

from .effects import Effect
from .errors import NumericalInstability, Valve2dError
from .laws import phase_current_hat_means
from .measurement import measured
from .model import (
    build_model,
    discovered_timestep,
    discrepancy_table,
    initial_state,
    physics_setup,
    plugin_inputs,
    plugin_state_layout,
    scratch_data,
    state_offsets,
)
from .native import library
from .parameters import PAPER, ValveParameters
from .rest import rest_state

# Each step the rollout writes ctrl (zeros: the plugin's implicit-damping slopes are
# rewritten from the state every step, so no value leaks from one run into the next)
# and the userdata inputs of the plugin (the controller's drive schedule).
_CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL.value | mujoco.mjtState.mjSTATE_USERDATA.value
_MAX_SPOOL_TRAVEL_M = 0.05   # a spool "moving" 5 cm means the integration blew up


@dataclass(frozen=True)
class Run:
    command: object                      # callable u(t) [rad] (or imposed theta(t) for `valve`)
    duration: float                      # [s]
    params: ValveParameters = PAPER
    effects: tuple[Effect, ...] = ()
    experiment: str = "digital"
    mode: str = "pwm"
    dt: float | None = None
    label: str = ""
    # theta_c0 [rad] (docs/physics.md 4, 7): the command the valve rests at before t = 0 (the
    # field's and the limiter's start; on `valve`, the imposed spool angle before t = 0)
    rest_command: float = 0.0
    discovered: tuple = ()               # discovered terms (docs/physics.md 12; valve2d.sim.discovery)


@dataclass
class SimulationResult:
    run: Run
    t: np.ndarray
    u: np.ndarray                 # command (digital) or imposed spool angle (valve) [rad]
    theta: np.ndarray             # measured spool rotation [rad]
    x: np.ndarray                 # measured spool displacement [m]
    theta_true: np.ndarray
    x_true: np.ndarray
    field_angle: np.ndarray       # theta_m [rad]
    command_angle: np.ndarray     # rate-limited command theta_c [rad]
    rotor_angle: np.ndarray       # theta_r [rad]
    chamber_pressure: np.ndarray  # p_c [Pa]
    slips: np.ndarray             # cumulative teeth slipped
    dt: float = 0.0
    extras: dict = field(default_factory=dict)

    @property
    def slip_count(self) -> int:
        return int(self.slips[-1])

    def columns(self) -> dict[str, np.ndarray]:
        cols = {"t": self.t}
        if self.run.experiment == "digital":
            cols["u"] = self.u
        cols.update(theta=self.theta, x=self.x, field_angle=self.field_angle,
                    command_angle=self.command_angle, rotor_angle=self.rotor_angle,
                    chamber_pressure=self.chamber_pressure, slips=self.slips)
        return cols


def _controls(run: Run, setup, n_steps: int, h: float, out: np.ndarray | None = None, schedule=None
              ) -> tuple[np.ndarray, object]:
    """The plugin's inputs of every step (valve_plugin.c): the field angle's mean, the imposed
    spool angle at mid-step (valve), and for each substep of the rotation the phase currents
    hat-averaged over its window (laws.phase_current_hat_means). Written into `out`
    (n_steps x the model's nuserdata, zeros) if given; else an array as wide as the
    model build_model makes (plugin_inputs). `schedule`: the controller's field
    schedule of this run if already known (_schedule)."""
    p = setup.params
    substeps = int(setup.numerics["substeps"])
    ctrl = np.zeros((n_steps, plugin_inputs(substeps))) if out is None else out
    starts = np.arange(n_steps) * h
    if run.experiment == "valve":
        ctrl[:, 1] = run.command(starts + 0.5 * h)
        return ctrl, None
    if schedule is None:
        schedule = _schedule(run, p, h)
    h_s = h / substeps
    centres = (starts[:, None] + h_s * np.arange(substeps)[None, :]).ravel() if substeps > 1 else starts
    za = p.Z * run.rest_command
    means = phase_current_hat_means(np.append(schedule.breakpoints, np.inf), schedule.values, p.Z,
                                    setup.numerics["tau_e"], (math.cos(za), math.sin(za)), centres, h_s)
    ctrl[:, 0] = means[::substeps, 2]
    ctrl[:, 2:2 + 2 * substeps] = means[:, :2].reshape(n_steps, 2 * substeps)
    return ctrl, schedule


def _schedule(run: Run, p: ValveParameters, h: float):
    """The controller's field schedule of a digital run (over its duration and one step)."""
    controller = RateLimitedMicrostepper.from_parameters(p, run.mode)
    return controller.schedule(run.command, run.duration + h, run.rest_command)


@dataclass
class _Drive:
    """One run's controller schedule and plugin inputs (`_controls`), and the command-side
    outputs of its result (u, theta_m, theta_c on the output grid; read-only), computed once."""

    command: object               # kept alive: its id is part of the key
    inputs: np.ndarray            # `_controls`' array (n_steps x the model's nuserdata)
    schedule: object
    outputs: dict = field(default_factory=dict)

    @property
    def nbytes(self) -> int:
        return self.inputs.nbytes + sum(v.nbytes for v in self.outputs.values())


class Stepping:
    """What a caller that simulates the same commands many times can keep between
    `simulate_batch` calls (the diagnosis's Replayer: every hypothesis replays the same
    recorded commands): the controller schedules and drive inputs of its runs (the
    controller is open loop, so they depend only on the command, its timing and the
    controller's and drive's parameters, never on the rest of the valve), and one
    MuJoCo rollout thread pool. Bounded (least recently used entries go first); the pool
    is closed with `close()` or when the object is collected.

    A drive entry is keyed by the command object's identity (the entry holds the object, so
    its id cannot be reused while the entry lives), the width of its array (the model's
    userdata: model.plugin_inputs of its substeps), the experiment, controller mode,
    duration, rest command, step count, timestep, and every parameter `_controls` reads:
    T, theta_v, dtheta, N_0, Z, the substeps and the coil time constant tau_e. The field
    schedule alone is also kept under the part of that key it depends on (not Z, the
    substeps, tau_e or the step count), so that a coil_lag fit recomputes only the hat
    means. Commands must be pure functions of time (sim/commands.py,
    diagnosis.replay.RecordedCommand)."""

    def __init__(self, max_bytes: int = 256 << 20, max_schedules: int = 256):
        self.max_bytes = int(max_bytes)
        self.max_schedules = int(max_schedules)
        self._drives: OrderedDict = OrderedDict()
        self._schedules: OrderedDict = OrderedDict()     # schedule_key -> (command, FieldSchedule)
        self._batches: OrderedDict = OrderedDict()       # (n_steps, nu, width, drive ids) -> (drives, control)
        self._batch_bytes = 0
        self._bytes = 0
        self._pools: dict = {}
        self._finalizer = weakref.finalize(self, _close_pools, self._pools)

    @staticmethod
    def schedule_key(run: Run, p: ValveParameters, h: float) -> tuple:
        return (id(run.command), run.experiment, run.mode, float(run.duration), float(run.rest_command), h,
                p.T, p.theta_v, p.dtheta, p.N_0)

    @classmethod
    def key(cls, run: Run, setup, n_steps: int, h: float) -> tuple:
        if run.experiment == "valve":
            return (id(run.command), "valve", n_steps, h)
        p = setup.params
        return cls.schedule_key(run, p, h) + (n_steps, p.Z, int(setup.numerics["substeps"]),
                                              float(setup.numerics["tau_e"]))

    def drive(self, run: Run, setup, n_steps: int, h: float, width: int) -> _Drive:
        """The run's drive (computed on a miss; `width`: the model's nuserdata, which its
        array has: a valve run's inputs are the same at every width, not its array)."""
        key = self.key(run, setup, n_steps, h) + (width,)
        hit = self._drives.get(key)
        if hit is not None and hit.command is run.command:
            self._drives.move_to_end(key)
            return hit
        schedule = None
        if run.experiment != "valve":
            skey = self.schedule_key(run, setup.params, h)
            held = self._schedules.get(skey)
            if held is not None and held[0] is run.command:
                schedule = held[1]
                self._schedules.move_to_end(skey)
            else:
                schedule = _schedule(run, setup.params, h)
                self._schedules[skey] = (run.command, schedule)
                while len(self._schedules) > self.max_schedules:
                    self._schedules.popitem(last=False)
        out = np.zeros((n_steps, width))
        _, schedule = _controls(run, setup, n_steps, h, out=out, schedule=schedule)
        entry = _Drive(run.command, out, schedule)
        self._store(key, entry)
        return entry

    def controls(self, members: list, n_steps: int, nu: int, width: int) -> tuple[np.ndarray, list]:
        """The rollout's control array of one group of runs (members: (run, setup, h)), zeros
        for ctrl then each run's drive inputs, and the drives. The array of the same drives in
        the same order is kept and handed out again (read-only): a fit replays the same
        recordings batch after batch."""
        drives = [self.drive(run, setup, n_steps, h, width) for run, setup, h in members]
        key = (n_steps, nu, width) + tuple(id(d) for d in drives)   # the entry holds the drives: ids stay theirs
        hit = self._batches.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], drives)):
            self._batches.move_to_end(key)
            return hit[1], drives
        # the drives hold their rows at the model's full userdata width: the batch is one
        # contiguous copy (filling a few columns of a zeroed batch row by row took 2.5x as long)
        inputs = np.stack([d.inputs for d in drives])
        control = inputs if nu == 0 else np.concatenate([np.zeros(inputs.shape[:2] + (nu,)), inputs], axis=2)
        control.flags.writeable = False
        self._batches[key] = (tuple(drives), control)
        self._batch_bytes += control.nbytes
        while self._batch_bytes > self.max_bytes // 2 and len(self._batches) > 1:
            _, (_, old) = self._batches.popitem(last=False)
            self._batch_bytes -= old.nbytes
        return control, drives

    def _store(self, key, entry: _Drive) -> None:
        old = self._drives.pop(key, None)
        if old is not None:
            self._bytes -= old.nbytes
        self._drives[key] = entry
        self._bytes += entry.nbytes
        self.trim()

    def trim(self) -> None:
        while self._bytes > self.max_bytes and len(self._drives) > 1:
            _, old = self._drives.popitem(last=False)
            self._bytes -= old.nbytes

    def pool(self, nthread: int):
        """A rollout pool of `nthread` threads (0: the calling thread), started once."""
        pool = self._pools.get(nthread)
        if pool is None:
            pool = self._pools[nthread] = mujoco.rollout.Rollout(nthread=nthread)
        return pool

    def close(self) -> None:
        self._finalizer()


def _close_pools(pools: dict) -> None:
    for pool in pools.values():
        pool.close()
    pools.clear()


def simulate_batch(runs: list[Run], nthread: int | None = None, progress=None,
                   stepping: Stepping | None = None, trace_only: bool = False) -> list[SimulationResult]:
    """Simulate many runs, batched on MuJoCo's rollout thread pool. `stepping` (optional)
    keeps the runs' drive inputs and the thread pool for later calls (Stepping).
    `trace_only`: each result holds only t, theta_true, x_true, slips and dt (the other
    fields None), what a caller that applies its own sensor model reads (the diagnosis's
    replay); the rest of the state is not read out."""
    if not runs:
        raise Valve2dError("nothing to simulate: empty list of runs")
    nthread = nthread or min(len(runs), os.cpu_count() or 1)
    prepared = []
    for run in runs:
        if not (math.isfinite(run.duration) and run.duration > 0):
            raise Valve2dError(f"--duration = {run.duration} s must be positive")
        _check_rest_command(run)
        plugin_terms = tuple(term for term in run.discovered if term.in_plugin)
        dt = run.dt
        if plugin_terms and dt is None:   # the terms are first order (model.DISCOVERED_TIMESTEP_S)
            dt = discovered_timestep(physics_setup(run.params, run.effects, run.experiment))
        m, setup = build_model(run.params, run.effects, run.experiment, dt, discrepancy=plugin_terms)
        n_steps = max(1, int(round(run.duration / m.opt.timestep)))   # a run takes at least one step
        rest = rest_state(setup, run.experiment, run.rest_command,
                          discrepancy_table(plugin_terms) if plugin_terms else None)
        prepared.append([run, m, setup, None, n_steps, rest])

    results: list[SimulationResult | None] = [None] * len(runs)
    groups: dict[tuple, list[int]] = {}   # one rollout per step count and input width (substeps)
    for i, item in enumerate(prepared):
        groups.setdefault((item[4], item[1].nuserdata), []).append(i)
    layout = plugin_state_layout()
    for (n_steps, _), members in groups.items():
        models = [prepared[i][1] for i in members]
        datas = scratch_data(models[0], min(nthread, len(members)))
        init = np.stack([initial_state(prepared[i][1], prepared[i][5]) for i in members])
        nu = models[0].nu
        if stepping is None:
            control = np.zeros((len(members), n_steps, nu + models[0].nuserdata))
            drives = [None] * len(members)
            for k, i in enumerate(members):
                run, m, setup = prepared[i][:3]
                prepared[i][3] = _controls(run, setup, n_steps, m.opt.timestep, out=control[k, :, nu:])[1]
        else:
            control, drives = stepping.controls([(prepared[i][0], prepared[i][2], prepared[i][1].opt.timestep)
                                                 for i in members], n_steps, nu, models[0].nuserdata)
            for k, i in enumerate(members):
                prepared[i][3] = drives[k].schedule
        threads = len(datas) if len(datas) > 1 else 0
        with _profiling_timers_off(), contextlib.ExitStack() as stack:
            if stepping is None:
                pool = stack.enter_context(mujoco.rollout.Rollout(nthread=threads))
            else:
                pool = stepping.pool(threads)
            state, _ = _rollout(pool, models, datas, init, control, n_steps)
        del control
        off = state_offsets(models[0])
        for k, i in enumerate(members):
            results[i] = _result(prepared[i], init[k], state[k], off, layout, drives[k], trace_only)
            if progress is not None:
                progress.update(1)
    if stepping is not None:
        stepping.trim()
    return results


_FULL_PHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS.value


def _rollout(pool, models, datas, init, control, n_steps):
    """pool.rollout of one group (equal step counts) into preallocated outputs: the models
    are one MJCF's (checked, as the wrapper would), so its shape checks and its copy of
    the inputs are skipped."""
    nstate = mujoco.mj_stateSize(models[0], _FULL_PHYSICS)
    ncontrol = mujoco.mj_stateSize(models[0], _CONTROL_SPEC)
    for m in models[1:]:
        if (mujoco.mj_stateSize(m, _FULL_PHYSICS) != nstate or mujoco.mj_stateSize(m, _CONTROL_SPEC) != ncontrol
                or m.nv != models[0].nv or m.nsensordata != models[0].nsensordata):
            raise ValueError("models are not compatible")
    if init.shape != (len(models), nstate) or control.shape != (len(models), n_steps, ncontrol):
        raise ValueError("rollout inputs of the wrong shape")
    init = np.ascontiguousarray(init, dtype=np.float64)
    control = np.ascontiguousarray(control, dtype=np.float64)
    state = np.empty((len(models), n_steps, nstate))
    sensordata = np.empty((len(models), n_steps, models[0].nsensordata))
    return pool.rollout(models, datas, init, control, control_spec=_CONTROL_SPEC, skip_checks=True, nstep=n_steps,
                        state=state, sensordata=sensordata)


_TIMERS_LOCK = threading.Lock()
_TIMERS_USERS = [0, None]   # rollouts running, the callback to restore when none is


@contextlib.contextmanager
def _profiling_timers_off():
    """MuJoCo's per-stage profiling timers read the clock twice a stage, about 0.6 us of a
    1.4 us step of this model (measured; nothing in valve2d reads them): during the rollouts
    mjcb_time is a clock that does not run, then the previous callback is restored (counted,
    so that concurrent calls restore it once, after the last)."""
    with _TIMERS_LOCK:
        if _TIMERS_USERS[0] == 0:
            _TIMERS_USERS[1] = mujoco.get_mjcb_time()
            mujoco.set_mjcb_time(library().v2d_no_time)
        _TIMERS_USERS[0] += 1
    try:
        yield
    finally:
        with _TIMERS_LOCK:
            _TIMERS_USERS[0] -= 1
            if _TIMERS_USERS[0] == 0:
                mujoco.set_mjcb_time(_TIMERS_USERS[1])


def simulate(run: Run) -> SimulationResult:
    return simulate_batch([run], nthread=1)[0]


def _check_rest_command(run: Run) -> None:
    value, stroke = run.rest_command, run.params.full_stroke
    if not (isinstance(value, (int, float)) and math.isfinite(value)):
        raise Valve2dError(f"rest command = {value!r} rad must be a finite angle")
    if abs(value) > stroke * (1 + 1e-12):
        raise Valve2dError(f"rest command = {value:g} rad is beyond the full stroke N_0*dtheta = "
                           f"{stroke:g} rad")


def _result(item, init, states, off, layout, drive: _Drive | None = None, trace_only: bool = False
            ) -> SimulationResult:
    run, m, setup, schedule, n_steps, rest = item
    h = m.opt.timestep
    t = np.arange(n_steps + 1) * h
    cavitation = setup.numerics["cavitation"] > 0.5 and not trace_only
    qa = {name: off["qpos"] + m.joint(name).qposadr[0] for name in ("rotor", "spool_rotation", "spool_slide")}
    at = {"x_true": qa["spool_slide"], "unstable": off["plugin"] + layout["unstable"],
          "theta_true": qa["spool_rotation"], "slips": off["plugin"] + layout["slips"]}
    if not trace_only:
        at["rotor"] = qa["rotor"]
    if cavitation:
        at["cavity_volume"] = off["plugin"] + layout["cavity_volume"]
    # the state's columns over t_0 (the initial state) ... t_n
    offsets = list(at.values())
    block = np.empty((len(offsets), n_steps + 1))
    block[:, 0] = init[offsets]
    for row, col in zip(block, offsets):   # column by column: 5x faster than states[:, offsets]
        row[1:] = states[:, col]
    column = dict(zip(at, block))

    def step_output(name):   # computed during the step that starts at t_i: states[i+1] holds it
        out = np.empty(n_steps + 1)
        out[:-1] = states[:, off["plugin"] + layout[name]]
        out[-1] = out[-2]
        return out

    x_true = column["x_true"]
    unstable = column["unstable"]
    bad = ~np.isfinite(x_true) | (np.abs(x_true) > _MAX_SPOOL_TRAVEL_M) | (unstable > 0)
    if bad.any():
        t_bad = t[np.argmax(bad)]
        raise NumericalInstability(
            f"numerically unstable run{(' ' + run.label) if run.label else ''}: the state blew up at "
            f"t = {t_bad:.6g} s with dt = {h:g} s; use a smaller --dt")
    valve = run.experiment == "valve"          # the spool rotation imposed: it is the command
    theta_true = _command_side(drive, "u", lambda: run.command(t)) if valve else column["theta_true"]
    if trace_only:
        return SimulationResult(run=run, t=t, u=None, theta=None, x=None, theta_true=theta_true, x_true=x_true,
                                field_angle=None, command_angle=None, rotor_angle=None, chamber_pressure=None,
                                slips=column["slips"], dt=h)
    if valve:
        u = theta_true
        field_angle = np.zeros_like(t)
        command_angle = np.zeros_like(t)
    else:
        u = _command_side(drive, "u", lambda: run.command(t))
        field_angle = _command_side(drive, "field_angle", lambda: schedule.at(t))

        def limited():
            idx = np.clip(np.searchsorted(schedule.command_times, t, side="right") - 1, 0, None)
            return schedule.command[idx]
        command_angle = _command_side(drive, "command_angle", limited)
    extras = {}
    if cavitation:
        extras["cavity_volume"] = column["cavity_volume"]                              # V_cav(t_i) [m^3]
    if setup.numerics["jet_coef"] != 0.0:
        extras["jet_force"] = step_output("jet_force")                                # F_A - F_B [N]
    s = setup.sensor
    theta = measured(t, theta_true, s["tau_theta"], s["k_theta"], s["f_theta"], rest.spool_angle)
    x = measured(t, x_true, s["tau_x"], s["k_x"], s["f_x"], rest.x)
    if run.discovered:   # discovered sensor-port terms act on the measured signals
        from .discovery.sensor import measured_with_terms

        theta = measured_with_terms(run.discovered, "theta", t, theta)
        x = measured_with_terms(run.discovered, "x", t, x)
    return SimulationResult(
        run=run, t=t, u=u, theta=theta, x=x,
        theta_true=theta_true, x_true=x_true, field_angle=field_angle,
        command_angle=command_angle, rotor_angle=column["rotor"],
        chamber_pressure=step_output("chamber_pressure"), slips=column["slips"],
        dt=h, extras=extras,
    )


def _command_side(drive: _Drive | None, name: str, compute) -> np.ndarray:
    """An output that depends only on the command side of the run (`compute()`), kept in
    its drive entry if there is one and then shared by every result of that drive, read-only
    (writing into it raises instead of changing another result)."""
    if drive is None:
        return compute()
    hit = drive.outputs.get(name)
    if hit is None:
        hit = drive.outputs[name] = np.array(compute(), dtype=float)
        hit.flags.writeable = False
    return hit


def report_slips(result: SimulationResult, stream=None) -> None:
    """Say on stderr that steps were lost (a slip is |Z (theta_m - theta_r)| > pi)."""
    n = result.slip_count
    if n:
        Z = result.run.params.Z
        first = result.t[np.argmax(result.slips > 0)]
        print(f"valve2d: warning: the stepper lost synchronism {n} time(s) "
              f"({n} tooth pitch(es) of {360 / Z:g} deg, first at t = {first:.4g} s): "
              f"steps were lost", file=stream or sys.stderr)
