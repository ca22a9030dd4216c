"""The vocabulary of effects the nominal model leaves out (docs/physics.md section 6).

Each effect is off in the nominal model and switched on by name with its
parameters. The laws themselves live in the C plugin (valve_laws.c) or, for the
sensor effects, in `measurement.py`; this module only names them, checks their
parameters and says how each enters the model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .errors import Valve2dError


@dataclass(frozen=True)
class EffectSpec:
    name: str
    params: dict[str, tuple[float | None, float, float, str]]  # default, lo, hi, unit
    physics: str
    acts_on: str  # "model" (plugin numerics), "nominal" (overrides a nominal parameter), "sensor"


VOCABULARY: dict[str, EffectSpec] = {
    spec.name: spec
    for spec in [
        EffectSpec("rotary_friction", {"T_f": (None, 0.0, 1.0, "N m")},
                   "Coulomb torque on the spool rotation, -T_f*tanh(theta'/0.01)", "model"),
        EffectSpec("load_torque", {"T_L": (None, -1.0, 1.0, "N m")},
                   "constant torque -T_L on the spool rotation (paper Eq. 6, 10)", "model"),
        EffectSpec("detent_torque", {"T_d": (None, 0.0, 1.0, "N m")},
                   "cogging on the rotor, -T_d*sin(4*Z*theta_r)", "model"),
        EffectSpec("coil_lag", {"tau_e": (None, 0.0, 0.1, "s")},
                   "phase currents lag the command with time constant tau_e (finite K_e)", "model"),
        EffectSpec("coupling_compliance", {"k_t": (None, 1e-3, 1e6, "N m/rad")},
                   "a softer rotor-spool coupling than nominal (torsional resonance)", "nominal"),
        EffectSpec("clearance_leakage", {"G_l": (None, 0.0, 1e-9, "m^3/(s Pa)")},
                   "laminar leak chamber->tank past the land, Q = G_l*p_c", "model"),
        EffectSpec("supply_pressure", {"p_s": (None, 1e5, 1e9, "Pa")},
                   "the rig's real supply pressure differs from nominal", "nominal"),
        EffectSpec("oil_compressibility", {"bulk_modulus": (None, 1e5, 1e11, "Pa")},
                   "p_c' = B/(V_0 + A_L x) (Q_A - Q_B - A_L x') replaces continuity", "model"),
        EffectSpec("spool_friction", {"F_c": (None, 0.0, 1e3, "N")},
                   "Coulomb force on the slide, -F_c*tanh(x'/1e-4)", "model"),
        EffectSpec("sensor_delay", {"tau_x": (0.0, 0.0, 0.1, "s"), "tau_theta": (0.0, 0.0, 0.1, "s")},
                   "a measured signal is the true one delayed", "sensor"),
        EffectSpec("sensor_gain", {"k_x": (1.0, 0.01, 100.0, ""), "k_theta": (1.0, 0.01, 100.0, "")},
                   "a measured signal is the true one scaled (calibration error)", "sensor"),
    ]
}


@dataclass(frozen=True)
class Effect:
    """One switched-on effect: its vocabulary name and its parameter values (SI)."""

    name: str
    params: dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        spec = VOCABULARY.get(self.name)
        if spec is None:
            raise Valve2dError(
                f"unknown effect '{self.name}' (known: {', '.join(VOCABULARY)})"
            )
        values = {}
        for key, value in self.params.items():
            if key not in spec.params:
                raise Valve2dError(
                    f"effect {self.name}: unknown parameter '{key}' (known: {', '.join(spec.params)})"
                )
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise Valve2dError(f"effect {self.name}: {key} = {value!r} is not a number") from None
            _, lo, hi, unit = spec.params[key]
            if not math.isfinite(number) or not (lo <= number <= hi):
                raise Valve2dError(
                    f"effect {self.name}: {key} = {value} {unit} is outside its physical range "
                    f"[{lo:g}, {hi:g}] {unit}"
                )
            values[key] = number
        for key, (default, *_rest) in spec.params.items():
            if key not in values:
                if default is None:
                    raise Valve2dError(f"effect {self.name} needs {key} (e.g. {self.name}:{key}=...)")
                values[key] = default
        object.__setattr__(self, "params", values)

    @property
    def spec(self) -> EffectSpec:
        return VOCABULARY[self.name]

    def to_dict(self) -> dict:
        return {"effect": self.name, "params": dict(self.params)}


def parse_effect(text: str) -> Effect:
    """'name:param=value,param=value' (the CLI's --effect) -> Effect."""
    name, _, rest = text.partition(":")
    params = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        if "=" not in item:
            raise Valve2dError(f"--effect {text}: expected param=value, got '{item}'")
        key, value = item.split("=", 1)
        params[key.strip()] = value.strip()
    return Effect(name.strip(), params)


def effects_from_list(items) -> tuple[Effect, ...]:
    """Effects from sidecar-style dicts ({"effect": name, "params": {...}}) or Effects."""
    out = []
    for item in items or ():
        if isinstance(item, Effect):
            out.append(item)
        elif isinstance(item, dict) and "effect" in item:
            out.append(Effect(item["effect"], dict(item.get("params", {}))))
        else:
            raise Valve2dError(f"effect entry {item!r} must be {{'effect': name, 'params': {{...}}}}")
    names = [e.name for e in out]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise Valve2dError(f"effect '{sorted(dup)[0]}' given twice")
    return tuple(out)
