"""Replaying recordings on a model: every recording's own command, one model
spec (nominal parameters, effects, sensor model), batched on MuJoCo's rollout
threads.

Sensor effects (sensor_delay, sensor_gain; docs/physics.md section 6) never need a
new rollout on a `digital` recording: the measured signal is

    y_meas(t) = k * y_true(t - tau)          (measurement.py)

applied here to the cached true signals. On a `valve` recording the measured
theta is also the imposed input, so a theta-sensor error changes what the
spool really did: theta_true(t) = theta_rec(t + tau_theta) / k_theta is
replayed instead.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np

from ..commands import Sampled
from ..effects import Effect
from ..errors import NumericalInstability, Valve2dError
from ..measurement import measured
from ..model import DEFAULT_TIMESTEP_S, physics_setup, stability_limit, stiffest_oil_column
from ..parameters import ValveParameters
from ..simulate import Run, simulate_batch

SENSOR_EFFECTS = ("sensor_delay", "sensor_gain")
SCREEN_TIMESTEP_S = 50e-6       # coarse screening step: 0.4 % NRMSE vs 10 us at 300 Hz (measured)
_DURATION_QUANTUM_S = 0.005     # runs of equal step count share one rollout batch
_CACHE_ENTRIES = 120


@dataclass(frozen=True)
class Spec:
    """One model of the valve: nominal parameters, physics effects, sensor model."""

    params: ValveParameters
    effects: tuple[Effect, ...] = ()
    tau_theta: float = 0.0
    tau_x: float = 0.0
    k_theta: float = 1.0
    k_x: float = 1.0
    mode: str = "pwm"

    def physics_key(self) -> tuple:
        eff = tuple(sorted((e.name, tuple(sorted(e.params.items()))) for e in self.effects))
        return (self.params, eff, self.mode)

    def with_effect(self, effect: Effect) -> "Spec":
        """This spec with `effect` switched on (replacing the same effect if present)."""
        if effect.name == "sensor_delay":
            return replace(self, tau_theta=effect.params["tau_theta"], tau_x=effect.params["tau_x"])
        if effect.name == "sensor_gain":
            return replace(self, k_theta=effect.params["k_theta"], k_x=effect.params["k_x"])
        kept = tuple(e for e in self.effects if e.name != effect.name)
        return replace(self, effects=kept + (effect,))

    def with_params(self, **changes) -> "Spec":
        return replace(self, params=self.params.replace(**changes))

    def all_effects(self) -> tuple[Effect, ...]:
        """Physics and sensor effects, as the vocabulary names them."""
        out = list(self.effects)
        if self.tau_theta or self.tau_x:
            out.append(Effect("sensor_delay", {"tau_theta": self.tau_theta, "tau_x": self.tau_x}))
        if self.k_theta != 1.0 or self.k_x != 1.0:
            out.append(Effect("sensor_gain", {"k_theta": self.k_theta, "k_x": self.k_x}))
        return tuple(out)


def split_effects(effects) -> tuple[tuple[Effect, ...], dict]:
    """Physics effects and the sensor model of a list of effects."""
    physics, sensor = [], {"tau_theta": 0.0, "tau_x": 0.0, "k_theta": 1.0, "k_x": 1.0}
    for e in effects:
        if e.name in SENSOR_EFFECTS:
            sensor.update(e.params)
        else:
            physics.append(e)
    return tuple(physics), sensor


def timestep(spec: Spec, target: float, sample_rate_hz: float) -> float:
    """`target` when the valve is stable and accurate with it, else the largest
    1/(k fs) that is (model.stability_limit; with oil_compressibility also
    omega_oil*dt <= 0.5 at the smallest chamber, as the campaign generator does,
    relaxed to 1.5 (still inside the stability limit 2) for the coarse screen)."""
    setup = physics_setup(spec.params, spec.effects, "digital")
    limit, _ = stability_limit(setup)
    p = setup.params
    if setup.numerics["oil_compressible"] > 0.5:
        omega_oil = stiffest_oil_column(p, overshoot=1.2)
        omega_dt = 1.5 if target >= SCREEN_TIMESTEP_S else 0.5
        limit = min(limit, omega_dt / omega_oil / 0.9)
    dt = min(target, p.T / 2)
    if dt < 0.9 * limit:
        return dt
    k = math.ceil(1.0 / (sample_rate_hz * 0.9 * limit))
    return 1.0 / (k * sample_rate_hz)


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


@dataclass
class Replayer:
    """Replays a recording set under model specs; counts every rollout."""

    recordings: list
    progress: object = None
    rollouts: int = 0
    steps: int = 0
    failures: int = 0
    _cache: OrderedDict = field(default_factory=OrderedDict)

    def _input_key(self, rec, spec: Spec):
        return (spec.tau_theta, spec.k_theta) if rec.experiment == "valve" else None

    def _run(self, i: int, spec: Spec, dt: float) -> Run:
        rec = self.recordings[i]
        t = rec.t - rec.t[0]
        if rec.experiment == "valve":
            command = Sampled(t - spec.tau_theta, rec.theta / spec.k_theta)
        else:
            command = Sampled(t, rec.u)
        duration = math.ceil((t[-1] + 2 * dt) / _DURATION_QUANTUM_S) * _DURATION_QUANTUM_S
        return Run(command, duration, spec.params, spec.effects, rec.experiment, spec.mode, dt, rec.name)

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
                if key is not None and trace is not None:
                    self._cache.move_to_end(key)
                row.append(None if trace is None else self._measure(i, spec, trace))
            out.append(row)
        self._trim()
        return out

    def _measure(self, i: int, spec: Spec, tr: Trace) -> Prediction:
        rec = self.recordings[i]
        x = measured(tr.t, tr.x_true, spec.tau_x, spec.k_x)
        if rec.experiment == "valve":
            theta = tr.theta_true            # imposed; the recorded theta is the input
        else:
            theta = measured(tr.t, tr.theta_true, spec.tau_theta, spec.k_theta)
        return Prediction(tr.t, theta, x, tr.theta_true, tr.slips, tr.dt)

    def _simulate(self, todo: OrderedDict) -> None:
        items = list(todo.items())
        runs = [self._run(i, spec, dt) for _, (i, spec, dt) in items]
        results = self._bisect(runs)
        for (key, _), run, res in zip(items, runs, results):
            self.rollouts += 1
            self.steps += int(round(run.duration / run.dt))
            if res is None:
                self.failures += 1
                self._cache[key] = None
            else:
                self._cache[key] = Trace(res.t, res.theta_true, res.x_true, res.slip_count, res.dt)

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
