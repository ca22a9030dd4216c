"""Replaying recordings under a model with discovered terms, on the diagnosis's Replayer.

`DiscoverySpec` is the diagnosis's model spec (sim/diagnosis/replay.py) plus
the discovered terms. It overrides the spec's replay hooks, so the
diagnosis's one Replayer (its trace cache, its rollout counts, the command
timing it resolved) replays it unchanged: plugin-port terms go into every run
(`run_of`: Run.discovered, the plugin's table) and into the cache key
(`physics_key`); sensor-port terms are applied to the measured signals like
the vocabulary's sensor effects (`measured`), so a sensor candidate costs no
rollout on a `digital` recording. On a `valve` recording the recorded theta is
the imposed input seen through the theta sensor: the replayed input is the
true theta (`imposed_rotation`, sensor.true_from_measured), and the sensor
terms join the input's cache key (`input_key`).

A time-periodic term (kind `sine` of time) has a phase that is a nuisance of
each recording (the disturbance runs on whatever the recording's start);
`phases` holds them per (term, recording).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

from ..diagnosis.replay import Spec
from .sensor import measured_with_terms, true_from_measured


@dataclass(frozen=True)
class DiscoverySpec(Spec):
    terms: tuple = ()            # plugin-port Terms
    sensor_terms: tuple = ()     # sensor-port Terms
    phases: tuple = ()           # ((index in all_terms(), recording index, phase [rad]), ...)

    @classmethod
    def of(cls, spec: Spec) -> DiscoverySpec:
        if isinstance(spec, DiscoverySpec):
            return spec
        return cls(**{f.name: getattr(spec, f.name) for f in fields(Spec)})

    def physics_key(self) -> tuple:
        key = super().physics_key()
        if self.terms:
            key = key + (tuple(t.row() for t in self.terms), self.phases)
        return key

    def with_terms(self, terms, phases=()) -> DiscoverySpec:
        """This spec with `terms` added after its own (plugin and sensor ones kept apart,
        all_terms() = plugin terms, then sensor terms); `phases` index all_terms() of
        the result."""
        old = self.all_terms()
        plugin = self.terms + tuple(t for t in terms if t.in_plugin)
        sensor = self.sensor_terms + tuple(t for t in terms if not t.in_plugin)
        # an old sensor term moves back by the number of plugin terms added
        moved = len(plugin) - len(self.terms)
        old_phases = tuple((k + (moved if k >= len(self.terms) else 0), i, ph) for k, i, ph in self.phases)
        out = replace(self, terms=plugin, sensor_terms=sensor, phases=old_phases)
        assert len(out.all_terms()) == len(old) + len(tuple(terms))
        return replace(out, phases=old_phases + tuple(phases))

    def all_terms(self) -> tuple:
        return self.terms + self.sensor_terms

    def base(self) -> Spec:
        """The vocabulary model under the terms."""
        return Spec(**{f.name: getattr(self, f.name) for f in fields(Spec)})

    def with_term_value(self, index: int, name: str, value: float) -> DiscoverySpec:
        """all_terms()[index] with its field `name` set to `value`."""
        n = len(self.terms)
        if index < n:
            terms = list(self.terms)
            terms[index] = terms[index].with_values(**{name: float(value)})
            return replace(self, terms=tuple(terms))
        sensor = list(self.sensor_terms)
        sensor[index - n] = sensor[index - n].with_values(**{name: float(value)})
        return replace(self, sensor_terms=tuple(sensor))

    def with_phases(self, phases) -> DiscoverySpec:
        return replace(self, phases=tuple(phases))

    def _own_phases(self, i: int, offset: int, terms: tuple) -> tuple:
        own = {k - offset: ph for k, j, ph in self.phases if j == i and offset <= k < offset + len(terms)}
        return tuple(t.with_values(p2=own[k]) if k in own else t for k, t in enumerate(terms))

    def terms_for(self, i: int) -> tuple:
        """The plugin terms as recording i runs them (its own phases)."""
        return self._own_phases(i, 0, self.terms) if self.phases else self.terms

    def sensor_terms_for(self, i: int) -> tuple:
        return self._own_phases(i, len(self.terms), self.sensor_terms) if self.phases else self.sensor_terms

    # ------------------------------------------------------------------ the replay hooks
    def _own_sensor(self, signal: str, i: int) -> tuple:
        return tuple(t for t in self.sensor_terms_for(i) if t.port == f"sensor_{signal}")

    def input_key(self, rec):
        key = super().input_key(rec)
        if rec.experiment == "valve":
            own = tuple(t.key() + (t.coefficient,) for t in self.sensor_terms if t.port == "sensor_theta")
            if own:
                key = (key, own, self.phases)
        return key

    def imposed_rotation(self, i, t, theta_rec):
        own = self._own_sensor("theta", i)
        theta = true_from_measured(own, "theta", t, theta_rec) if own else theta_rec
        return super().imposed_rotation(i, t, theta)

    def run_of(self, i, run):
        return replace(run, discovered=self.terms_for(i)) if self.terms else run

    def measured(self, i, experiment, pred):
        terms = self.sensor_terms_for(i)
        if not terms:
            return pred
        x = measured_with_terms(terms, "x", pred.t, pred.x)
        theta = pred.theta
        if experiment != "valve":           # on the valve rig the recorded theta is the input
            theta = measured_with_terms(terms, "theta", pred.t, pred.theta)
        return replace(pred, theta=theta, x=x)
