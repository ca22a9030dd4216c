"""Replaying recordings on a model: every recording's own command, one model
spec (nominal parameters, physics effects, sensor model), batched on MuJoCo's
rollout threads.

Every replay starts with the valve at rest at the recording's initial command
(docs/physics.md section 7, docs/recordings.md section 2: "start away from the
null"), through `rest_started`, the one place that knows how.

Sensor effects (sensor_delay, sensor_gain and, where the simulator has it,
sensor_lowpass; docs/physics.md section 6) never need a new rollout on a
`digital` recording: the measured signal is the true one through the sensor
(sim/measurement.py), applied here to the cached true signals. On a `valve`
recording the measured theta is also the imposed input, so a theta-sensor
delay or gain changes what the spool really did: theta_true(t) =
theta_rec(t + tau_theta) / k_theta is replayed instead.

Predictions are on the simulation grid (time from the recording's first
sample); residuals.py reads them at the recording's own sample times (the
simulation is interpolated, never the recording).
"""
from __future__ import annotations

import functools
import inspect
import math
from collections import OrderedDict
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..effects import VOCABULARY, Effect
from ..errors import NumericalInstability, Valve2dError
from ..measurement import measured
from ..model import DEFAULT_TIMESTEP_S, DISCOVERED_TIMESTEP_S, physics_setup, stability_limit, stiffest_oil_column
from ..parameters import ValveParameters
from ..simulate import Run, Stepping, simulate_batch

__all__ = ["SENSOR_EFFECTS", "SCREEN_TIMESTEP_S", "REST_SETTLE_S", "Spec", "Prediction", "Replayer",
           "RecordedCommand", "ambiguous_jumps", "measure_signal", "rest_started", "split_effects", "timestep"]

SENSOR_EFFECTS = tuple(n for n in ("sensor_delay", "sensor_gain", "sensor_lowpass") if n in VOCABULARY)
SCREEN_TIMESTEP_S = 50e-6       # coarse screening step: 0.4 % NRMSE vs 10 us at 300 Hz (measured)
# the valve settles from a slow approach to its initial command within a few ms (stepper
# w_m/2pi ~ 390 Hz at xi_m = 0.35: 1 % in ~5 ms; bridge tau_v = 0.85 ms): 20 ms of rest
REST_SETTLE_S = 0.020
_DURATION_QUANTUM_S = 0.005     # runs of equal step count share one rollout batch
_CACHE_ENTRIES = 160
_SENSOR_KEYS = {"sensor_delay": ("tau", 0.0), "sensor_gain": ("k", 1.0), "sensor_lowpass": ("f", 0.0)}


@dataclass(frozen=True)
class Spec:
    """One model of the valve: nominal parameters, physics effects, sensor model."""

    params: ValveParameters
    effects: tuple[Effect, ...] = ()
    sensor: tuple[Effect, ...] = ()     # sensor effects (SENSOR_EFFECTS), at most one of each
    mode: str = "pwm"

    def physics_key(self) -> tuple:
        eff = tuple(sorted((e.name, tuple(sorted(e.params.items()))) for e in self.effects))
        return (self.params, eff, self.mode)

    def with_effect(self, effect: Effect) -> Spec:
        """This spec with `effect` switched on (replacing the same effect if present)."""
        if effect.name in SENSOR_EFFECTS:
            kept = tuple(e for e in self.sensor if e.name != effect.name)
            return replace(self, sensor=tuple(sorted(kept + (effect,), key=lambda e: e.name)))
        kept = tuple(e for e in self.effects if e.name != effect.name)
        return replace(self, effects=kept + (effect,))

    def with_params(self, **changes) -> Spec:
        return replace(self, params=self.params.replace(**changes))

    def sensor_params(self, name: str) -> dict:
        """Parameters of sensor effect `name` (its defaults when it is off)."""
        for e in self.sensor:
            if e.name == name:
                return dict(e.params)
        return {}

    def sensor_of(self, signal: str) -> dict:
        """{"tau": delay [s], "k": gain, "f": low-pass corner [Hz] or 0} of one signal."""
        out = {}
        for name, (key, default) in _SENSOR_KEYS.items():
            out[key] = float(self.sensor_params(name).get(f"{_prefix(name)}_{signal}", default))
        return out

    def all_effects(self) -> tuple[Effect, ...]:
        """Physics and sensor effects, as the vocabulary names them."""
        return tuple(self.effects) + tuple(self.sensor)

    # What a model beyond the vocabulary may change in a replay. The Replayer asks a spec
    # only these four things; sim/discovery's DiscoverySpec (terms outside the vocabulary,
    # docs/physics.md 12) overrides them, and physics_key, so that one Replayer, its cache
    # and its counts serve every model of a diagnosis.
    def input_key(self, rec) -> tuple | None:
        """What of this spec changes the replayed input of recording `rec` (part of every
        cache key): on the valve rig the input is the recorded theta seen through the
        theta sensor."""
        if rec.experiment != "valve":
            return None
        s = self.sensor_of("theta")
        return (s["tau"], s["k"])

    def imposed_rotation(self, i: int, t: np.ndarray, theta_rec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(times, values) of the rotation the valve rig imposed on recording i, from its
        recorded theta undone through this spec's theta sensor:
        theta_true(t - tau) = theta_rec(t) / k."""
        s = self.sensor_of("theta")
        return t - s["tau"], np.asarray(theta_rec, dtype=float) / s["k"]

    def run_of(self, i: int, run: Run) -> Run:
        """The run that replays recording i under this spec (the vocabulary's run as it is)."""
        del i
        return run

    def measured(self, i: int, experiment: str, pred: Prediction) -> Prediction:
        """What the sensors report of recording i beyond the vocabulary's sensor model
        (nothing more: `pred` as it is)."""
        del i, experiment
        return pred


def _prefix(name: str) -> str:
    return {"sensor_delay": "tau", "sensor_gain": "k", "sensor_lowpass": "f"}[name]


def split_effects(effects) -> tuple[tuple[Effect, ...], tuple[Effect, ...]]:
    """(physics effects, sensor effects) of a list of effects."""
    physics = tuple(e for e in effects if e.name not in SENSOR_EFFECTS)
    sensor = tuple(sorted((e for e in effects if e.name in SENSOR_EFFECTS), key=lambda e: e.name))
    return physics, sensor


def timestep(spec: Spec, target: float, sample_rate_hz: float) -> float:
    """`target` when the valve is stable and accurate with it, else the largest
    1/(k fs) that is (model.stability_limit; with oil_compressibility also
    omega_oil*dt <= 0.5 at the smallest chamber, as the campaign generator does,
    relaxed to 1.5 (still inside the stability limit 2) for the coarse screen)."""
    setup = physics_setup(spec.params, spec.effects, "digital")
    if getattr(spec, "terms", ()):   # discovered plugin terms are first order (model.DISCOVERED_TIMESTEP_S)
        target = min(target, DISCOVERED_TIMESTEP_S)
    limit, _ = stability_limit(setup)
    p = setup.params
    if setup.numerics.get("oil_compressible", 0.0) > 0.5:
        omega_oil = stiffest_oil_column(p, overshoot=1.2)
        omega_dt = 1.5 if target >= SCREEN_TIMESTEP_S else 0.5
        limit = min(limit, omega_dt / omega_oil / 0.9)
    dt = min(target, p.T / 2)
    if dt < 0.9 * limit:
        return dt
    k = math.ceil(1.0 / (sample_rate_hz * 0.9 * limit))
    return 1.0 / (k * sample_rate_hz)


# ------------------------------------------------------------------ rest start
@dataclass(frozen=True)
class _AfterRest:
    """A command held at its initial value for `lead` seconds, then replayed."""

    command: object
    lead: float

    def __call__(self, t):
        return self.command(np.maximum(np.asarray(t, dtype=float) - self.lead, 0.0))


@functools.cache
def _has_rest_command() -> bool:
    return "rest_command" in {f.name for f in fields(Run)}


def rest_started(run: Run) -> tuple[Run, float]:
    """`run` started with the valve at rest at its initial command (docs/physics.md 7).

    Returns the run to simulate and the time in it that is t = 0 of `run`. When the
    simulator supports `Run(rest_command=...)` that is used (lead 0). Until then a
    pre-roll stands in for it: the command is held at u(0) for a whole number of
    controller periods, long enough for the rate limiter to reach it from the null
    and the valve to settle (REST_SETTLE_S), and the pre-roll is cut off afterwards.
    On the `valve` rig the imposed rotation is held at theta(0) instead."""
    p = run.params
    u0 = float(np.clip(run.command(np.zeros(1))[0], -p.full_stroke, p.full_stroke))
    if _has_rest_command():
        return replace(run, rest_command=u0), 0.0
    if u0 == 0.0 and not run.effects:
        return run, 0.0        # the null is the rest state of the effect-free valve
    approach = math.ceil(abs(u0) / p.theta_v) * p.T if run.experiment == "digital" else 0.0
    lead = math.ceil((approach + REST_SETTLE_S) / p.T) * p.T
    return replace(run, command=_AfterRest(run.command, lead), duration=run.duration + lead), lead


# ------------------------------------------------------------------ the recorded command
@dataclass(frozen=True)
class RecordedCommand:
    """A recorded input u(t_i) as the valve's controller saw it.

    Between samples: cubic Hermite interpolation with Catmull-Rom slopes (exact at
    the samples, third-order accurate on a smooth command, where linear
    interpolation loses (w h)^2/8 of a sine's amplitude between samples: 0.6 % at
    250 Hz sampled at 7.3 kHz). Across a jump (describe.py) the command is a step,
    and the slopes next to it are one-sided, so a jump never rings. Where a
    controller instant k T falls inside the sample interval that holds a jump, the
    recording cannot say whether the controller read the old or the new value:
    `early[j]` says which (the new value right after the sample before the jump,
    or only from the sample that shows it); the replay decides it on the nominal
    model (Replayer.resolve_jumps), a nuisance of at most one controller period.
    An imposed rotation (valve rig) has no controller instant to ask: its jumps
    are put at the middle of their interval (`midpoint`), to half a sample."""

    t: np.ndarray
    u: np.ndarray
    jumps: tuple = ()           # sample index i of each jump (between i-1 and i)
    early: tuple = ()           # per jump: True = the new value right after t[i-1]
    midpoint: bool = False      # every jump at the middle of its interval (no controller to ask)

    def __post_init__(self):
        if len(self.t) >= 3:
            object.__setattr__(self, "_m", _slopes(self.t, self.u, self.jumps))

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        if x.size <= 64:                # u(0) of every rest start, the controller's instants of a few steps
            key = (x.shape, x.tobytes())
            few = self.__dict__.setdefault("_few", {})
            hit = few.get(key)
            if hit is None:
                hit = self._evaluate(x)
                if len(few) >= 16:
                    few.pop(next(iter(few)))
                few[key] = hit
            return hit.copy()
        key = (x.shape, float(x.flat[0]), float(x.flat[1]), float(x.flat[-1]))
        memo = self.__dict__.setdefault("_memo", {})
        hit = memo.get(key)
        if hit is None:                 # the simulator asks again for the same grids
            hit = self._evaluate(x)
            if len(memo) >= 6:
                memo.pop(next(iter(memo)))
            memo[key] = hit
        return hit.copy()

    def _evaluate(self, x):
        t, u = self.t, self.u
        n = len(t)
        if n < 3:
            return np.interp(x, t, u)
        m = self._m
        j = np.clip(np.searchsorted(t, x, side="right") - 1, 0, n - 2)
        h = t[j + 1] - t[j]
        s = np.clip((x - t[j]) / h, 0.0, 1.0)
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        out = h00 * u[j] + h10 * h * m[j] + h01 * u[j + 1] + h11 * h * m[j + 1]
        if self.jumps:
            starts = np.asarray(self.jumps)
            k = np.searchsorted(t[starts], x, side="left")        # the jump whose sample is next
            ok = k < len(starts)
            kk = np.where(ok, k, 0)
            i = starts[kk]
            inside = ok & (x > t[i - 1]) & (x < t[i])
            if self.midpoint:
                new = x >= 0.5 * (t[i - 1] + t[i])
            else:
                early = np.array([self.early[q] if q < len(self.early) else False for q in range(len(starts))])
                new = early[kk]
            out = np.where(inside, np.where(new, u[i], u[i - 1]), out)
        out = np.where(x <= t[0], u[0], out)
        return np.where(x >= t[-1], u[-1], out)


def _slopes(t, u, jumps) -> np.ndarray:
    m = np.empty_like(u)
    m[1:-1] = (u[2:] - u[:-2]) / (t[2:] - t[:-2])
    m[0] = (u[1] - u[0]) / (t[1] - t[0])
    m[-1] = (u[-1] - u[-2]) / (t[-1] - t[-2])
    for i in jumps:                       # one-sided next to a jump; flat across it
        if i - 2 >= 0:
            m[i - 1] = (u[i - 1] - u[i - 2]) / (t[i - 1] - t[i - 2])
        else:
            m[i - 1] = 0.0
        if i + 1 < len(u):
            m[i] = (u[i + 1] - u[i]) / (t[i + 1] - t[i])
        else:
            m[i] = 0.0
    return m


def ambiguous_jumps(t: np.ndarray, jump_times: tuple, period: float) -> tuple:
    """Sample indices of the jumps whose sample interval holds a controller instant k T."""
    out = []
    for tj in jump_times:
        i = int(np.searchsorted(t, tj - 1e-12))
        if i <= 0 or i >= len(t):
            continue
        a, b = t[i - 1], t[i]
        k = math.floor(b / period + 1e-9)
        if k * period > a - 1e-12 * period:
            out.append(i)
    return tuple(out)


# ------------------------------------------------------------------ replay
@dataclass
class Trace:
    """A replayed recording: time from the recording's start, true signals."""

    t: np.ndarray
    theta_true: np.ndarray
    x_true: np.ndarray
    slips: int
    dt: float


@dataclass
class Prediction:
    """What the rig's sensors would report under one spec (on the simulation grid)."""

    t: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    theta_true: np.ndarray
    slips: int
    dt: float


def measure_signal(t: np.ndarray, y: np.ndarray, s: dict) -> np.ndarray:
    """y through the sensor model s (sim/measurement.py's law; low-pass where supported).
    Without a sensor effect (no delay, unit gain, no low-pass) that is y itself, handed out
    as a read-only view (the replay's cached trace: 1.0 * y is y, bit for bit)."""
    if s["tau"] == 0.0 and s["k"] == 1.0 and s["f"] == 0.0:
        view = y.view()
        view.flags.writeable = False
        return view
    kwargs = {}
    if s["f"] > 0 and "corner" in inspect.signature(measured).parameters:
        kwargs["corner"] = s["f"]
    return measured(t, y, s["tau"], s["k"], **kwargs)


@dataclass
class Replayer:
    """Replays a recording set under model specs; counts every rollout and step."""

    recordings: list
    progress: object = None
    rollouts: int = 0
    steps: int = 0
    failures: int = 0
    jumps: dict = field(default_factory=dict)        # recording -> (ambiguous jump indices, early flags)
    _cache: OrderedDict = field(default_factory=OrderedDict)
    # the recorded commands' controller schedules and drive inputs (the same under every
    # model that leaves the controller and the drive alone) and one rollout thread pool
    _stepping: Stepping = field(default_factory=Stepping, repr=False)
    _rates: dict = field(default_factory=dict, repr=False)     # recording -> (it, its sample rate)

    def run_for(self, i: int, spec: Spec, dt: float) -> tuple[Run, float]:
        """The rest-started run that replays recording i under `spec`, and its lead time."""
        rec = self.recordings[i]
        t = rec.t - rec.t[0]
        key = (i, spec.input_key(rec), self._key_jumps(i))
        command = self._commands.get(key)       # one object per input: it remembers its grids
        if command is None:
            if rec.experiment == "valve":
                # the imposed rotation, as the theta sensor saw it undone; a jump of it happened
                # somewhere in its sample interval: at the middle, to half a sample
                t_in, theta_in = spec.imposed_rotation(i, t, rec.theta)
                command = RecordedCommand(t_in, theta_in, self._jump_index.get(i, ()), midpoint=True)
            else:
                idx, early = self.jumps.get(i, ((), ()))
                all_jumps = self._jump_index.get(i, ())
                early_all = tuple(early[idx.index(j)] if j in idx else False for j in all_jumps)
                command = RecordedCommand(t, np.asarray(rec.u, dtype=float), all_jumps, early_all)
            if len(self._commands) > 4 * len(self.recordings) + 16:
                self._commands.clear()
            self._commands[key] = command
        duration = math.ceil((t[-1] + 2 * dt) / _DURATION_QUANTUM_S) * _DURATION_QUANTUM_S
        run = Run(command, duration, spec.params, spec.effects, rec.experiment, spec.mode, dt, rec.name)
        return rest_started(spec.run_of(i, run))

    _jump_index: dict = field(default_factory=dict)   # recording -> every jump's sample index
    _commands: dict = field(default_factory=dict)     # (recording, input key, jump flags) -> RecordedCommand

    def set_jumps(self, i: int, jump_times: tuple) -> tuple:
        """Record recording i's jumps (times, describe.py); returns the ambiguous ones."""
        rec = self.recordings[i]
        t = rec.t - rec.t[0]
        self._jump_index[i] = tuple(int(np.searchsorted(t, tj - 1e-12)) for tj in jump_times)
        if rec.experiment != "digital":
            return ()
        amb = ambiguous_jumps(t, jump_times, rec.params.T)
        self.jumps[i] = (amb, tuple(False for _ in amb))
        return amb

    def resolve_jumps(self, spec: Spec, dt: float, window_s: float = 0.02) -> dict:
        """Decide every ambiguous jump (RecordedCommand) on `spec`: replay each such
        recording with all of them early and all late, and keep, jump by jump, the
        one that fits the recording better over `window_s` after it (both signals,
        relative to their mean squares). Returns {recording: early flags}."""
        out = {}
        for i, (amb, _) in list(self.jumps.items()):
            if not amb:
                continue
            variants = []
            for flag in (False, True):
                self.jumps[i] = (amb, tuple(flag for _ in amb))
                variants.append(self.predict([spec], [i], dt)[0][0])
            rec = self.recordings[i]
            t = rec.t - rec.t[0]
            all_times = sorted(t[j] for j in self._jump_index.get(i, ()))
            choice = []
            for j in amb:
                a = t[j]
                later = [b for b in all_times if b > a]
                m = (t >= a) & (t < min(later[0] if later else t[-1], a + window_s))
                costs = []
                for p in variants:
                    if p is None:
                        costs.append(math.inf)
                        continue
                    c = 0.0
                    for sig in ("theta", "x"):
                        y = getattr(rec, sig)
                        d = y[m] - np.interp(t[m], p.t, getattr(p, sig))
                        c += float(np.sum(d**2) / (np.mean(y**2) + 1e-300))
                    costs.append(c)
                choice.append(bool(costs[1] < costs[0]))
            self.jumps[i] = (amb, tuple(choice))
            out[rec.name] = tuple(choice)
        return out

    def _sample_rate(self, i: int) -> float:
        """1 / the median sample interval of recording i (kept with the recording it is of)."""
        rec = self.recordings[i]
        hit = self._rates.get(i)
        if hit is None or hit[0] is not rec:
            hit = self._rates[i] = (rec, 1.0 / float(np.median(np.diff(rec.t))))
        return hit[1]

    def _key_jumps(self, i: int):
        return self.jumps.get(i, ((), ()))[1]

    def predict(self, specs: list[Spec], indices: list[int], dt_target: float = DEFAULT_TIMESTEP_S
                ) -> list[list[Prediction | None]]:
        """Predictions[spec][recording] (None where the model blew up or is invalid)."""
        fs = {i: self._sample_rate(i) for i in indices}
        keys, todo = {}, OrderedDict()
        for s, spec in enumerate(specs):
            for i in indices:
                try:
                    dt = timestep(spec, dt_target, fs[i])
                except Valve2dError:
                    keys[s, i] = None
                    continue
                key = (spec.physics_key(), i, dt, spec.input_key(self.recordings[i]), self._key_jumps(i))
                keys[s, i] = key
                if key not in self._cache and key not in todo:
                    todo[key] = (i, spec, dt)
        if todo:
            self._simulate(todo)
        out = []
        for s, spec in enumerate(specs):
            row = []
            for i in indices:
                key = keys[s, i]
                trace = self._cache.get(key) if key is not None else None
                if trace is not None:
                    self._cache.move_to_end(key)
                row.append(None if trace is None else self.measure(i, spec, trace))
            out.append(row)
        self._trim()
        return out

    def measure(self, i: int, spec: Spec, tr: Trace) -> Prediction:
        """What the rig's sensors report of a replayed recording i under `spec`."""
        rec = self.recordings[i]
        x = measure_signal(tr.t, tr.x_true, spec.sensor_of("x"))
        if rec.experiment == "valve":
            theta = tr.theta_true            # imposed; the recorded theta is the input
        else:
            theta = measure_signal(tr.t, tr.theta_true, spec.sensor_of("theta"))
        return spec.measured(i, rec.experiment, Prediction(tr.t, theta, x, tr.theta_true, tr.slips, tr.dt))

    def full_results(self, spec: Spec, indices: list[int], dt_target: float = DEFAULT_TIMESTEP_S) -> list:
        """The simulator's whole results (every state it reports: rotor and field angles,
        chamber pressure, ...) of recordings `indices` under `spec`, from each recording's
        first sample; None where the model blew up. Counted like every rollout, not cached
        (what the discovery's library reads along the base model's trajectories)."""
        prepared = []
        for i in indices:
            prepared.append(self.run_for(i, spec, timestep(spec, dt_target, self._sample_rate(i))))
        results = self._bisect([run for run, _ in prepared])
        out = []
        for (run, lead), res in zip(prepared, results):
            self.rollouts += 1
            self.steps += int(round(run.duration / run.dt))
            if res is None:
                self.failures += 1
                out.append(None)
                continue
            k0 = int(round(lead / res.dt))
            out.append(_from_sample(res, k0) if k0 else res)
        return out

    def _simulate(self, todo: OrderedDict) -> None:
        items = list(todo.items())
        prepared = [self.run_for(i, spec, dt) for _, (i, spec, dt) in items]
        results = self._bisect([run for run, _ in prepared], trace_only=True)
        for (key, _), (run, lead), res in zip(items, prepared, results):
            self.rollouts += 1
            self.steps += int(round(run.duration / run.dt))
            if res is None:
                self.failures += 1
                self._cache[key] = None
                continue
            k0 = int(round(lead / res.dt))
            t = res.t[k0:] - res.t[k0]
            slips = int(res.slips[-1] - res.slips[k0])
            self._cache[key] = Trace(t, res.theta_true[k0:], res.x_true[k0:], slips, res.dt)

    def _bisect(self, runs, trace_only: bool = False):
        """simulate_batch raises for the whole batch when one run blows up: retry halves."""
        try:
            return simulate_batch(runs, progress=self.progress, stepping=self._stepping, trace_only=trace_only)
        except (NumericalInstability, Valve2dError):
            if len(runs) == 1:
                return [None]
            half = len(runs) // 2
            return self._bisect(runs[:half], trace_only) + self._bisect(runs[half:], trace_only)

    def _trim(self) -> None:
        while len(self._cache) > _CACHE_ENTRIES:
            self._cache.popitem(last=False)


def _from_sample(res, k0: int):
    """A simulation result from its sample k0 on, time from there (a rest pre-roll cut off)."""
    n = len(res.t)
    cut = {f.name: getattr(res, f.name)[k0:] for f in fields(res)
           if isinstance(getattr(res, f.name), np.ndarray) and len(getattr(res, f.name)) == n}
    cut["t"] = cut["t"] - res.t[k0]
    return replace(res, **cut)
