"""The vocabulary of effects the nominal model leaves out (docs/physics.md section 6).

Each effect is off in the nominal model and switched on by name with its
parameters. The laws themselves live in the C plugin (valve_laws.c) or, for the
sensor effects, in `measurement.py`; this module only names them, checks their
parameters and says how each enters the model. Checks that involve other
effects or the nominal parameters (`coil_lag` with `voltage_drive`, `p_v <
p_s/2`) are made where the model is set up (`model.physics_setup`).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from .errors import Valve2dError


@dataclass(frozen=True)
class EffectSpec:
    name: str
    params: dict[str, tuple[float | None, float, float, str]]  # default, lo, hi, unit
    physics: str
    acts_on: str  # "model" (plugin numerics), "nominal" (overrides a nominal parameter), "sensor"
    # a check across this effect's own parameters: the message of what is wrong, or None
    check: Callable[[dict[str, float]], str | None] | None = None


def _breakaway_check(v: dict[str, float]) -> str | None:
    if v["T_f"] > v["T_s"]:
        return (f"T_f = {v['T_f']:g} N m must not exceed the breakaway torque T_s = {v['T_s']:g} N m "
                f"(T_f <= T_s)")
    return None


def _lowpass_check(v: dict[str, float]) -> str | None:
    for key in ("f_x", "f_theta"):
        if 0.0 < v[key] < 1.0:
            return f"{key} = {v[key]:g} Hz must be 0 (unfiltered) or within [1, 1e+06] Hz"
    return None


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
        # docs/physics.md 6.2: fidelity options of a real spool valve
        EffectSpec("flow_force", {"phi_j": (1.2043, 0.0, math.pi / 2, "rad"), "k_f": (1.0, 0.0, 10.0, "")},
                   "steady-state jet force k_f 2 C_d A(h) |dp| cos(phi_j) of each crescent, closing its "
                   "hole: axial force on the slide and torque on the spool rotation", "model"),
        EffectSpec("laminar_transition", {"Re_c": (12.0, 0.1, 1e4, "")},
                   "each crescent goes from turbulent to laminar flow below the critical Reynolds "
                   "number Re_c (hydraulic diameter 4 A/P)", "model"),
        EffectSpec("clearance_geometry", {"l_land": (None, 1e-5, 0.1, "m")},
                   "leak pi 2R delta^3/(12 mu l_land) p_c and Couette shear b_x, B_s of the land's "
                   "oil film from the radial clearance delta", "model"),
        EffectSpec("voltage_drive", {"R_ph": (None, 0.01, 1000.0, "ohm"), "L_ph": (None, 1e-6, 10.0, "H"),
                                     "K_b": (0.09, 1e-4, 10.0, "V s/rad"), "K_e": (None, 0.0, 1e4, "")},
                   "the stepper's voltage balance: phase R-L, back-EMF K_b (loop 3), current "
                   "feedback K_e (loop 1); coil_lag without the EMF", "model"),
        EffectSpec("breakaway_friction", {"T_s": (None, 0.0, 1.0, "N m"), "T_f": (None, 0.0, 1.0, "N m"),
                                          "w_s": (0.1, 1e-4, 100.0, "rad/s")},
                   "static friction T_s above Coulomb T_f on the spool rotation, Stribeck "
                   "velocity w_s", "model", _breakaway_check),
        EffectSpec("coupling_backlash", {"b_l": (None, 0.0, 0.1, "rad")},
                   "a dead band of total width b_l in the coupling's spring torque", "model"),
        EffectSpec("sensor_lowpass", {"f_x": (0.0, 0.0, 1e6, "Hz"), "f_theta": (0.0, 0.0, 1e6, "Hz")},
                   "a measured signal is the true one through a first-order low-pass of corner f "
                   "(0: unfiltered)", "sensor", _lowpass_check),
        EffectSpec("cavitation", {"p_v": (-1e5, -1e6, 1e9, "Pa")},
                   "the chamber pressure cannot fall below the vapour pressure p_v; a vapour "
                   "cavity takes the volume", "model"),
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
        if spec.check is not None:
            problem = spec.check(values)
            if problem:
                raise Valve2dError(f"effect {self.name}: {problem}")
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
