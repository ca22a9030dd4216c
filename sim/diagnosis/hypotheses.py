"""The hypotheses a diagnosis tries: every effect of docs/physics.md section 6 and a
recalibration of the nominal parameters a rig most often gets wrong.

Each hypothesis has one fitted parameter (a "knob"); forward selection
combines them. Ranges and screening grids are scaled by the valve's own
nominal values (holding torque T_m, supply pressure p_s, controller period T,
null flow gain K_q...), never by a campaign generator:

| hypothesis | knob | range | scale |
|---|---|---|---|
| rotary_friction | T_f | 1e-4..2 T_m (log) | friction against the stepper's holding torque |
| load_torque | T_L | -2..2 T_m (linear, signed) | idem |
| detent_torque | T_d | 1e-4..2 T_m (log) | idem |
| coil_lag | tau_e | 1e-4..20 T (log) | controller period |
| coupling_compliance | k_t | 1e-3 N m/rad..nominal (log) | softer than nominal only (docs/physics.md 6) |
| clearance_leakage | G_l | 1e-4..10 G_ref (log) | G_ref = K_q h0 / (p_s/2): the leak that moves the null by h0 |
| supply_pressure | p_s | 0.1..10 p_s (log) | nominal supply |
| oil_compressibility | bulk_modulus | 1e-4..1/3 nominal (log) | softer oil (air) than nominal; above a third of the nominal 1.4 GPa the oil column rings near 7 kHz and beyond (centred spool), close to the Nyquist limit of a 20 kHz recording, and the integration step it needs would dominate the budget |
| spool_friction | F_c | 1e-5..0.9 F_ref (log) | F_ref = A_L p_s / 2, the hydraulic end force |
| sensor_delay (theta or x) | tau | 0..40 T (linear) | controller period |
| sensor_gain (theta or x) | k | 0.5..2 (log) | calibration factor |
| recalibration J_g, T_m, B_r, h0, C_d | the parameter | 0.2..5 x nominal (log) | nominal value |

C_d stands for C_d/sqrt(rho): the orifice law only sees that ratio.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..effects import Effect
from ..laws import null_flow_gain
from ..parameters import ValveParameters
from .replay import Spec

RECALIBRATED = ("J_g", "T_m", "B_r", "h0", "C_d")


@dataclass(frozen=True)
class Knob:
    """One fitted parameter: docs/physics.md name, bounds, scale, screening grid."""

    name: str
    lo: float
    hi: float
    log: bool
    unit: str
    grid: tuple
    scale: float = 1.0          # linear knobs: z = value / scale
    nominal: float | None = None

    def to_z(self, v: float) -> float:
        return math.log(v) if self.log else v / self.scale

    def from_z(self, z: float) -> float:
        return math.exp(z) if self.log else z * self.scale

    @property
    def z_bounds(self) -> tuple[float, float]:
        return self.to_z(self.lo), self.to_z(self.hi)

    def fd_step(self, z: float) -> float:
        """Finite-difference step in z: 5 % of the value (log), or of its size (linear).
        Wide enough to step over the numerical roughness of a rolled-out cost
        (fit.py), small against the curvature of any valley worth fitting."""
        if self.log:
            return 0.05
        typical = min(abs(self.to_z(g)) for g in self.grid if g != 0) if any(self.grid) else 1.0
        return 0.05 * max(abs(z), typical)


@dataclass(frozen=True)
class Hypothesis:
    """A candidate explanation: one effect of the vocabulary, or one recalibration."""

    key: str                # unique: "rotary_friction", "sensor_delay[x]", "recalibration:J_g"
    kind: str               # "effect" | "recalibration"
    name: str               # effect name, or the recalibrated parameter
    knob: Knob
    physics: str
    rugged: bool = False    # resonances: the cost has several valleys, start twice

    @property
    def needs_simulation(self) -> bool:
        return self.name not in ("sensor_delay", "sensor_gain")

    def apply(self, spec: Spec, value: float) -> Spec:
        if self.kind == "recalibration":
            return spec.with_params(**{self.name: value})
        if self.name == "sensor_delay":
            cur = {"tau_theta": spec.tau_theta, "tau_x": spec.tau_x}
            cur[self.knob.name] = value
            return spec.with_effect(Effect("sensor_delay", cur))
        if self.name == "sensor_gain":
            cur = {"k_theta": spec.k_theta, "k_x": spec.k_x}
            cur[self.knob.name] = value
            return spec.with_effect(Effect("sensor_gain", cur))
        return spec.with_effect(Effect(self.name, {self.knob.name: value}))

    @property
    def label(self) -> str:
        if self.kind == "recalibration":
            return f"recalibration of {self.name}"
        return self.key


def _geom(a: float, b: float, n: int) -> tuple:
    return tuple(float(v) for v in np.geomspace(a, b, n))


def _factors(nominal: float, lo: float, hi: float) -> tuple:
    """Grid around a nominal value; values close to it come from the Gauss-Newton
    probe of the screen (select.py), so the grid covers the wide range."""
    f = (0.5, 0.7, 1.4, 2.0)
    return tuple(float(min(max(nominal * k, lo * 1.001), hi * 0.999)) for k in f)


def vocabulary(p: ValveParameters, quick: bool = False) -> list[Hypothesis]:
    """All hypotheses for the valve `p`, with `quick` coarser screening grids."""
    n = 4 if quick else 6
    T_m, T = p.T_m, p.T
    K_q = null_flow_gain(p)
    G_ref = K_q * p.h0 / (0.5 * p.p_s)
    F_ref = 0.5 * p.end_area * p.p_s
    k_t_min = 1e-3
    out = [
        Hypothesis("rotary_friction", "effect", "rotary_friction",
                   Knob("T_f", 1e-4 * T_m, 2 * T_m, True, "N m", _geom(3e-3 * T_m, 0.3 * T_m, n)),
                   "Coulomb torque on the spool rotation"),
        Hypothesis("load_torque", "effect", "load_torque",
                   Knob("T_L", -2 * T_m, 2 * T_m, False, "N m",
                        tuple(s * v for v in _geom(0.01 * T_m, 0.2 * T_m, n // 2) for s in (1, -1)),
                        scale=T_m),
                   "constant torque on the spool rotation"),
        Hypothesis("detent_torque", "effect", "detent_torque",
                   Knob("T_d", 1e-4 * T_m, 2 * T_m, True, "N m", _geom(3e-3 * T_m, 0.3 * T_m, n)),
                   "cogging of the rotor, period 1/(4Z) of a turn", rugged=True),
        Hypothesis("coil_lag", "effect", "coil_lag",
                   Knob("tau_e", 1e-4 * T, 20 * T, True, "s", _geom(T / 100, T, n)),
                   "phase currents lag the commanded field"),
        Hypothesis("coupling_compliance", "effect", "coupling_compliance",
                   Knob("k_t", k_t_min, p.k_t, True, "N m/rad", _geom(p.k_t / 3000, p.k_t / 3, n),
                        nominal=p.k_t),
                   "softer rotor-spool coupling (torsional resonance)", rugged=True),
        Hypothesis("clearance_leakage", "effect", "clearance_leakage",
                   Knob("G_l", 1e-4 * G_ref, 10 * G_ref, True, "m^3/(s Pa)", _geom(1e-3 * G_ref, 0.3 * G_ref, n)),
                   "laminar leak chamber to tank"),
        Hypothesis("supply_pressure", "effect", "supply_pressure",
                   Knob("p_s", 0.1 * p.p_s, 10 * p.p_s, True, "Pa", _factors(p.p_s, 0.1 * p.p_s, 10 * p.p_s),
                        nominal=p.p_s),
                   "the rig's supply pressure differs from nominal"),
        Hypothesis("oil_compressibility", "effect", "oil_compressibility",
                   Knob("bulk_modulus", 1e-4 * p.bulk_modulus, p.bulk_modulus / 3, True, "Pa",
                        _geom(p.bulk_modulus / 300, p.bulk_modulus / 3, n), nominal=p.bulk_modulus),
                   "compressible oil in the controlled chamber", rugged=True),
        Hypothesis("spool_friction", "effect", "spool_friction",
                   Knob("F_c", 1e-5 * F_ref, 0.9 * F_ref, True, "N", _geom(1e-3 * F_ref, 0.3 * F_ref, n)),
                   "Coulomb force on the spool slide"),
    ]
    gain_grid = (0.9, 0.95, 1.05, 1.1)
    for sig in ("theta", "x"):
        out.append(Hypothesis(f"sensor_delay[{sig}]", "effect", "sensor_delay",
                              Knob(f"tau_{sig}", 0.0, 40 * T, False, "s", _geom(T / 20, 2 * T, n), scale=T),
                              f"the {sig} sensor reports the signal late"))
        out.append(Hypothesis(f"sensor_gain[{sig}]", "effect", "sensor_gain",
                              Knob(f"k_{sig}", 0.5, 2.0, True, "", gain_grid, nominal=1.0),
                              f"the {sig} sensor is miscalibrated"))
    B_r_ref = p.B_r if p.B_r > 0 else 0.7 * math.sqrt(p.J_g * p.T_m * p.Z)
    bounds = {
        "J_g": (max(1.05 * p.J_s, 0.2 * p.J_g), 5 * p.J_g),
        "T_m": (0.2 * p.T_m, 5 * p.T_m),
        "B_r": (0.1 * B_r_ref, 10 * B_r_ref),
        "h0": (0.2 * p.h0, min(5 * p.h0, 0.95 * 2 * p.r_d)),
        "C_d": (0.2 * p.C_d, 1.0),
    }
    units = {"J_g": "kg m^2", "T_m": "N m", "B_r": "N m s/rad", "h0": "m", "C_d": ""}
    what = {"J_g": "rotor-spool inertia", "T_m": "holding torque", "B_r": "rotor damping",
            "h0": "null overlap of the holes", "C_d": "discharge coefficient (C_d/sqrt(rho))"}
    for name in RECALIBRATED:
        lo, hi = bounds[name]
        nominal = getattr(p, name) if name != "B_r" else B_r_ref
        out.append(Hypothesis(f"recalibration:{name}", "recalibration", name,
                              Knob(name, lo, hi, True, units[name], _factors(nominal, lo, hi), nominal=nominal),
                              f"the nominal {what[name]} is wrong", rugged=False))
    return out
