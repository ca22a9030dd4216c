"""The hypotheses a diagnosis tries: every effect of docs/physics.md section 6 and a
recalibration of the nominal parameters a rig most often gets wrong.

The vocabulary is one table (`TABLE`): a new effect is one `Entry`. Each entry
fits one parameter (a "knob") of one effect, or recalibrates one nominal
parameter; its range and screening grid are multiples of a reference value
computed from the valve's own nominal parameters (holding torque T_m, supply
pressure p_s, controller period T, null flow gain K_q, ...), never from a
campaign generator. An effect of the table that the simulator does not know
(sim/effects.py VOCABULARY) is left out, so the table can name an effect
before it lands. `companions` are further knobs of the same effect fitted
jointly with it once it is refined (not screened alone). Forward selection
(select.py) combines entries.

| hypothesis | knob | range (x reference) | reference |
|---|---|---|---|
| rotary_friction | T_f | 1e-4..2 (log) | T_m: friction against the stepper's holding torque |
| load_torque | T_L | -2..2 (linear, signed) | T_m |
| detent_torque | T_d | 1e-4..2 (log) | T_m |
| coil_lag | tau_e | 1e-4..20 (log) | T, the controller period |
| coupling_compliance | k_t | 1e-5..1 (log) | the nominal k_t: softer only (docs/physics.md 6) |
| clearance_leakage | G_l | 1e-4..10 (log) | G_ref = K_q h0 / (p_s/2): the leak that moves the null by h0 |
| supply_pressure | p_s | 0.1..10 (log) | the nominal p_s |
| oil_compressibility | bulk_modulus | 1e-4..1/3 (log) | the nominal bulk modulus: softer (air) (1) |
| spool_friction | F_c | 1e-5..0.9 (log) | F_ref = A_L p_s / 2, the hydraulic end force |
| flow_force | k_f | 0.01..10 (log) | 1, the sharp-edge jet of docs/physics.md 6.2 |
| laminar_transition | Re_c | 0.1..1e4 (log) | 1 (dimensionless; the documented range) |
| clearance_geometry | l_land | 0.01..10 (log) | R, the land radius |
| voltage_drive | K_b (+ L_ph) | 1e-3..20 (log) | K_ref = sqrt(B_r R_ph) (2) |
| breakaway_friction | T_s (T_f = T_s/2, w_s at its default) | 1e-4..2 (log) | T_m |
| coupling_backlash | b_l | 1e-3..2 (log) | dtheta, the step |
| cavitation | p_v | -0.045..0.45 (linear; the effect's range and p_v < p_s/2) | p_s |
| sensor_delay (theta or x) | tau | 0..40 (linear) | T |
| sensor_gain (theta or x) | k | 0.5..2 (log) | 1 |
| sensor_lowpass (theta or x) | f | 0.01..100 (log) | 1/T, the PWM frequency |
| recalibration J_g, T_m, B_r, h0, C_d | the parameter | 0.2..5 (log) | its nominal value |

C_d stands for C_d/sqrt(rho): the orifice law only sees that ratio. (1) Above a
third of the nominal 1.4 GPa the oil column rings near 7 kHz, beyond the band and
near the Nyquist limit of 20 kHz. (2) The EMF damping K_b^2/R_ph equals B_r at
R_ph = 1 ohm, K_e = 0; L_ph starts from tau_e = T/20 and is fitted with K_b.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..effects import VOCABULARY, Effect
from ..laws import null_flow_gain
from ..parameters import ValveParameters
from .replay import SENSOR_EFFECTS, Spec

__all__ = ["Knob", "Hypothesis", "Entry", "TABLE", "RECALIBRATED", "vocabulary"]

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
    """A candidate explanation: one knob of an effect of the vocabulary, or one recalibration."""

    key: str                # unique: "rotary_friction", "sensor_delay[x]", "recalibration:J_g"
    kind: str               # "effect" | "recalibration"
    name: str               # effect name, or the recalibrated parameter
    knob: Knob
    physics: str
    rugged: bool = False    # resonances, dead bands: the cost has several valleys, start twice
    fixed: tuple = ()       # ((param, value), ...) of the effect set with the knob
    derived: object = None  # value -> {param: value}: parameters that follow the knob
    companions: tuple = ()  # Hypotheses fitted jointly with this one once it is refined
    excludes: tuple = ()    # effects it cannot be combined with

    @property
    def needs_simulation(self) -> bool:
        return self.name not in SENSOR_EFFECTS

    def apply(self, spec: Spec, value: float) -> Spec:
        if self.kind == "recalibration":
            return spec.with_params(**{self.name: value})
        current = {}
        for e in spec.all_effects():
            if e.name == self.name:
                current = dict(e.params)
        params = {**dict(self.fixed), **current, self.knob.name: value}
        if self.derived is not None:
            params.update(self.derived(value))
        return spec.with_effect(Effect(self.name, params))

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


@dataclass(frozen=True)
class Entry:
    """One row of the vocabulary table."""

    key: str
    name: str
    knob: str
    unit: str
    ref: Callable[[ValveParameters], float]      # the valve's own scale of the knob
    bounds: tuple                                # (lo, hi) x ref
    grid: tuple = ()                             # (first, last) x ref of the screening grid
    log: bool = True
    signed: bool = False                         # screen both signs (linear knobs)
    nominal: bool = False                        # the reference is the knob's nominal value
    rugged: bool = False
    fixed: Callable[[ValveParameters], dict] | None = None
    derived: Callable[[float], dict] | None = None   # parameters that follow the knob's value
    companions: tuple = ()                       # further Entries of the same effect
    excludes: tuple = ()
    physics: str = ""
    kind: str = "effect"

    def hypothesis(self, p: ValveParameters, n: int) -> Hypothesis:
        ref = self.ref(p)
        lo, hi = self.bounds[0] * ref, self.bounds[1] * ref
        if self.kind == "effect":        # never beyond what the effect itself accepts
            _, v_lo, v_hi, _ = VOCABULARY[self.name].params[self.knob]
            lo = max(lo, v_lo * (1 + 1e-9) if v_lo > 0 else (v_lo if not self.log else lo))
            hi = min(hi, v_hi)
        if self.nominal:
            grid = _factors(ref, lo, hi)
        elif self.signed:
            grid = tuple(s * v for v in _geom(self.grid[0] * ref, self.grid[1] * ref, max(2, n // 2)) for s in (1, -1))
        elif self.log:
            grid = _geom(self.grid[0] * ref, self.grid[1] * ref, n)
        else:
            grid = tuple(float(v) for v in np.linspace(self.grid[0] * ref, self.grid[1] * ref, n))
        knob = Knob(self.knob, lo, hi, self.log, self.unit, grid, scale=1.0 if self.log else abs(ref),
                    nominal=ref if self.nominal else None)
        fixed = tuple(sorted((self.fixed(p) if self.fixed else {}).items()))
        comps = tuple(c.hypothesis(p, n) for c in self.companions if _known(c))
        return Hypothesis(self.key, self.kind, self.name, knob, self.physics, self.rugged, fixed, self.derived, comps,
                          self.excludes)


def _known(e: Entry) -> bool:
    return e.kind == "recalibration" or e.name in VOCABULARY


def _g_ref(p):
    return null_flow_gain(p) * p.h0 / (0.5 * p.p_s)


def _f_ref(p):
    return 0.5 * p.end_area * p.p_s


_R_PH_OHM = 1.0


def _voltage_fixed(p):
    return {"R_ph": _R_PH_OHM, "K_e": 0.0, "L_ph": _R_PH_OHM * p.T / 20.0}


TABLE: tuple[Entry, ...] = (
    Entry("rotary_friction", "rotary_friction", "T_f", "N m", lambda p: p.T_m, (1e-4, 2), (3e-3, 0.3),
          physics="Coulomb torque on the spool rotation"),
    Entry("load_torque", "load_torque", "T_L", "N m", lambda p: p.T_m, (-2, 2), (0.01, 0.2), log=False, signed=True,
          physics="constant torque on the spool rotation"),
    Entry("detent_torque", "detent_torque", "T_d", "N m", lambda p: p.T_m, (1e-4, 2), (3e-3, 0.3), rugged=True,
          physics="cogging of the rotor, period 1/(4Z) of a turn"),
    Entry("coil_lag", "coil_lag", "tau_e", "s", lambda p: p.T, (1e-4, 20), (0.01, 1), excludes=("voltage_drive",),
          physics="phase currents lag the commanded field"),
    Entry("coupling_compliance", "coupling_compliance", "k_t", "N m/rad", lambda p: p.k_t, (1e-5, 1.0),
          (1 / 3000, 1 / 3), rugged=True, physics="softer rotor-spool coupling (torsional resonance)"),
    Entry("clearance_leakage", "clearance_leakage", "G_l", "m^3/(s Pa)", _g_ref, (1e-4, 10), (1e-3, 0.3),
          physics="laminar leak chamber to tank"),
    Entry("supply_pressure", "supply_pressure", "p_s", "Pa", lambda p: p.p_s, (0.1, 10), nominal=True,
          physics="the rig's supply pressure differs from nominal"),
    Entry("oil_compressibility", "oil_compressibility", "bulk_modulus", "Pa", lambda p: p.bulk_modulus,
          (1e-4, 1 / 3), (1 / 300, 1 / 3), rugged=True, physics="compressible oil in the controlled chamber"),
    Entry("spool_friction", "spool_friction", "F_c", "N", _f_ref, (1e-5, 0.9), (1e-3, 0.3),
          physics="Coulomb force on the spool slide"),
    Entry("flow_force", "flow_force", "k_f", "", lambda p: 1.0, (0.01, 10), (0.1, 3),
          physics="steady-state flow force of the crescent jets (slide force and spool torque)"),
    Entry("laminar_transition", "laminar_transition", "Re_c", "", lambda p: 1.0, (0.1, 1e4), (1, 1000),
          physics="laminar flow through nearly closed crescents"),
    Entry("clearance_geometry", "clearance_geometry", "l_land", "m", lambda p: p.R, (0.01, 10), (0.1, 3),
          physics="leak and viscous shear from the radial clearance"),
    Entry("voltage_drive", "voltage_drive", "K_b", "V s/rad", lambda p: math.sqrt(max(p.B_r, 1e-6) * _R_PH_OHM),
          (1e-3, 20), (0.1, 3), fixed=_voltage_fixed, excludes=("coil_lag",),
          companions=(Entry("voltage_drive:L_ph", "voltage_drive", "L_ph", "H", lambda p: _R_PH_OHM * p.T,
                            (1e-4, 20), (0.01, 1)),),
          physics="the stepper's voltage balance: phase lag and back-EMF damping"),
    Entry("breakaway_friction", "breakaway_friction", "T_s", "N m", lambda p: p.T_m, (1e-4, 2), (3e-3, 0.3),
          derived=lambda v: {"T_f": 0.5 * v}, physics="static friction above Coulomb on the spool rotation (Stribeck)"),
    Entry("coupling_backlash", "coupling_backlash", "b_l", "rad", lambda p: p.dtheta, (1e-3, 2), (0.01, 0.5),
          rugged=True, physics="a dead band in the rotor-spool coupling"),
    Entry("cavitation", "cavitation", "p_v", "Pa", lambda p: p.p_s, (-0.045, 0.45), (0.0, 0.4), log=False,
          physics="the chamber pressure cannot fall below the vapour pressure"),
)


def _sensor_entries() -> tuple[Entry, ...]:
    out = []
    for sig in ("theta", "x"):
        out += [
            Entry(f"sensor_delay[{sig}]", "sensor_delay", f"tau_{sig}", "s", lambda p: p.T, (0.0, 40), (0.05, 2),
                  log=False, physics=f"the {sig} sensor reports the signal late"),
            Entry(f"sensor_gain[{sig}]", "sensor_gain", f"k_{sig}", "", lambda p: 1.0, (0.5, 2.0), nominal=True,
                  physics=f"the {sig} sensor is miscalibrated"),
            Entry(f"sensor_lowpass[{sig}]", "sensor_lowpass", f"f_{sig}", "Hz", lambda p: 1.0 / p.T, (0.01, 100),
                  (0.05, 2), physics=f"the {sig} sensor has a finite bandwidth (first-order low-pass)"),
        ]
    return tuple(out)


def _recalibration_entries(p: ValveParameters) -> tuple[Entry, ...]:
    units = {"J_g": "kg m^2", "T_m": "N m", "B_r": "N m s/rad", "h0": "m", "C_d": ""}
    what = {"J_g": "rotor-spool inertia", "T_m": "holding torque", "B_r": "rotor damping",
            "h0": "null overlap of the holes", "C_d": "discharge coefficient (C_d/sqrt(rho))"}
    b_r_ref = p.B_r if p.B_r > 0 else 0.7 * math.sqrt(p.J_g * p.T_m * p.Z)
    refs = {"J_g": p.J_g, "T_m": p.T_m, "B_r": b_r_ref, "h0": p.h0, "C_d": p.C_d}
    bounds = {"J_g": (max(1.05 * p.J_s / p.J_g, 0.2), 5.0), "T_m": (0.2, 5.0), "B_r": (0.1, 10.0),
              "h0": (0.2, min(5.0, 0.95 * 2 * p.r_d / p.h0)), "C_d": (0.2, 1.0 / p.C_d)}
    return tuple(Entry(f"recalibration:{n}", n, n, units[n], (lambda v: lambda p: v)(refs[n]), bounds[n],
                       nominal=True, kind="recalibration", physics=f"the nominal {what[n]} is wrong")
                 for n in RECALIBRATED)


def vocabulary(p: ValveParameters, quick: bool = False, only: tuple | None = None) -> list[Hypothesis]:
    """All hypotheses for the valve `p` (those the simulator knows), with `quick` coarser
    screening grids; `only` restricts them to the given keys."""
    n = 4 if quick else 6
    rows = TABLE + _sensor_entries() + _recalibration_entries(p)
    out = [e.hypothesis(p, n) for e in rows if _known(e)]
    if only is not None:
        out = [h for h in out if h.key in only]
    return out

