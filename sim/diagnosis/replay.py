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

import inspect
import math
from collections import OrderedDict
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..commands import Sampled
from ..effects import VOCABULARY, Effect
from ..errors import NumericalInstability, Valve2dError
from ..measurement import measured
from ..model import DEFAULT_TIMESTEP_S, physics_setup, stability_limit, stiffest_oil_column
from ..parameters import ValveParameters
from ..simulate import Run, simulate_batch

__all__ = ["SENSOR_EFFECTS", "SCREEN_TIMESTEP_S", "REST_SETTLE_S", "Spec", "Prediction", "Replayer",
           "rest_started", "split_effects", "timestep"]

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

    def with_effect(self, effect: Effect) -> "Spec":
        """This spec with `effect` switched on (replacing the same effect if present)."""
        if effect.name in SENSOR_EFFECTS:
            kept = tuple(e for e in self.sensor if e.name != effect.name)
            return replace(self, sensor=tuple(sorted(kept + (effect,), key=lambda e: e.name)))
        kept = tuple(e for e in self.effects if e.name != effect.name)
        return replace(self, effects=kept + (effect,))

    def with_params(self, **changes) -> "Spec":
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
    if _has_rest_command() and run.experiment == "digital":
        return replace(run, rest_command=u0), 0.0
    if u0 == 0.0 and not run.effects:
        return run, 0.0        # the null is the rest state of the effect-free valve
    approach = math.ceil(abs(u0) / p.theta_v) * p.T if run.experiment == "digital" else 0.0
    lead = math.ceil((approach + REST_SETTLE_S) / p.T) * p.T
    return replace(run, command=_AfterRest(run.command, lead), duration=run.duration + lead), lead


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


def _measure_signal(t: np.ndarray, y: np.ndarray, s: dict) -> np.ndarray:
    """y through the sensor model s (sim/measurement.py's law; low-pass where supported)."""
    kwargs = {}
    if s["f"] > 0 and "corner_hz" in inspect.signature(measured).parameters:
        kwargs["corner_hz"] = s["f"]
    return measured(t, y, s["tau"], s["k"], **kwargs)


@dataclass
class Replayer:
    """Replays a recording set under model specs; counts every rollout and step."""

    recordings: list
    progress: object = None
    rollouts: int = 0
    steps: int = 0
    failures: int = 0
    _cache: OrderedDict = field(default_factory=OrderedDict)

    def _input_key(self, rec, spec: Spec):
        if rec.experiment != "valve":
            return None
        s = spec.sensor_of("theta")
        return (s["tau"], s["k"])

    def run_for(self, i: int, spec: Spec, dt: float) -> tuple[Run, float]:
        """The rest-started run that replays recording i under `spec`, and its lead time."""
        rec = self.recordings[i]
        t = rec.t - rec.t[0]
        if rec.experiment == "valve":
            s = spec.sensor_of("theta")
            command = Sampled(t - s["tau"], rec.theta / s["k"])
        else:
            command = Sampled(t, rec.u)
        duration = math.ceil((t[-1] + 2 * dt) / _DURATION_QUANTUM_S) * _DURATION_QUANTUM_S
        run = Run(command, duration, spec.params, spec.effects, rec.experiment, spec.mode, dt, rec.name)
        return rest_started(run)

    def predict(self, specs: list[Spec], indices: list[int], dt_target: float = DEFAULT_TIMESTEP_S
                ) -> list[list[Prediction | None]]:
        """Predictions[spec][recording] (None where the model blew up or is invalid)."""
        fs = {i: 1.0 / float(np.median(np.diff(self.recordings[i].t))) for i in indices}
        keys, todo = {}, OrderedDict()
        for s, spec in enumerate(specs):
            for i in indices:
                try:
                    dt = timestep(spec, dt_target, fs[i])
                except Valve2dError:
                    keys[s, i] = None
                    continue
                key = (spec.physics_key(), i, dt, self._input_key(self.recordings[i], spec))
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
                row.append(None if trace is None else self._measure(i, spec, trace))
            out.append(row)
        self._trim()
        return out

    def _measure(self, i: int, spec: Spec, tr: Trace) -> Prediction:
        rec = self.recordings[i]
        x = _measure_signal(tr.t, tr.x_true, spec.sensor_of("x"))
        if rec.experiment == "valve":
            theta = tr.theta_true            # imposed; the recorded theta is the input
        else:
            theta = _measure_signal(tr.t, tr.theta_true, spec.sensor_of("theta"))
        return Prediction(tr.t, theta, x, tr.theta_true, tr.slips, tr.dt)

    def _simulate(self, todo: OrderedDict) -> None:
        items = list(todo.items())
        prepared = [self.run_for(i, spec, dt) for _, (i, spec, dt) in items]
        results = self._bisect([run for run, _ in prepared])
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

    def _bisect(self, runs):
        """simulate_batch raises for the whole batch when one run blows up: retry halves."""
        try:
            return simulate_batch(runs, progress=self.progress)
        except (NumericalInstability, Valve2dError):
            if len(runs) == 1:
                return [None]
            half = len(runs) // 2
            return self._bisect(runs[:half]) + self._bisect(runs[half:])

    def _trim(self) -> None:
        while len(self._cache) > _CACHE_ENTRIES:
            self._cache.popitem(last=False)
