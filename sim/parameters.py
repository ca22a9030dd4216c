"""Nominal parameters of the 2D digital servo valve (docs/physics.md section 5).

One frozen dataclass, `ValveParameters`, holds the model of record; the named
sets `paper` (default) and `paper-as-printed` are built from it. Files and
sidecars use the same names, SI units, angles in radians.
"""
from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

from .errors import Valve2dError

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class ValveParameters:
    """The valve's nominal parameters (names of docs/physics.md section 5)."""

    # pilot stage (Tables 1-2)
    R: float = 6.0e-3                 # spool land radius [m]
    r_d: float = 1.2e-3               # radius of holes A and B [m]
    L_V: float = 1.0e-3               # depth of the left chamber [m]
    p_s: float = 21e6                 # supply pressure [Pa]
    beta: float = 45.8 * _DEG         # groove pitch angle [rad]
    h0: float = 0.11e-3               # crescent overlap height at null [m] (spool 3)
    delta: float = 5.1e-6             # radial clearance [m] (spool 3)
    # stepper and controller (Tables 3-5)
    N_0: int = 8                      # steps to full stroke
    dtheta: float = 0.9 * _DEG        # step length [rad]
    T_m: float = 0.18                 # holding torque amplitude [N m]
    Z: int = 50                       # rotor teeth
    J_g: float = 1.5e-6               # rotor + spool inertia [kg m^2] (Table 4 misprint 1.5e-5)
    T: float = 0.5e-3                 # controller sample period [s]
    theta_v: float = 0.9 * _DEG       # max command increment per sample [rad]
    # assumptions (docs/physics.md section 5)
    C_d: float = 0.61                 # discharge coefficient
    rho: float = 870.0                # oil density [kg/m^3]
    mu: float = 0.028                 # oil viscosity [Pa s]
    bulk_modulus: float = 1.4e9       # [Pa], used only by oil_compressibility
    m_s: float = 0.030                # spool mass [kg]
    J_s: float = 5.4e-7               # spool inertia [kg m^2]; J_r = J_g - J_s
    k_t: float = 100.0                # coupling torsional stiffness [N m/rad]
    c_t: float = 1e-4                 # coupling torsional damping [N m s/rad]
    k_a: float = 2.0e3                # axial centring spring [N/m]
    b_x: float = 0.0                  # axial viscous damping [N s/m]
    B_r: float = 2.57e-3              # rotor viscous damping [N m s/rad]
    B_s: float = 0.0                  # spool rotary viscous damping [N m s/rad]

    # ---- derived quantities -------------------------------------------------
    @property
    def J_r(self) -> float:
        """Rotor inertia J_g - J_s [kg m^2]."""
        return self.J_g - self.J_s

    @property
    def end_area(self) -> float:
        """Left end area A_L = pi R^2 [m^2] (the right end is A_L/2)."""
        return math.pi * self.R**2

    @property
    def screw_lead(self) -> float:
        """Servo-screw lead R tan(beta) [m/rad]: x_ref = lead * theta."""
        return self.R * math.tan(self.beta)

    @property
    def full_stroke(self) -> float:
        """Full stroke of the spool rotation N_0 * dtheta [rad]."""
        return self.N_0 * self.dtheta

    @property
    def chamber_volume(self) -> float:
        """V_0 = A_L L_V [m^3]."""
        return self.end_area * self.L_V

    def replace(self, **changes) -> "ValveParameters":
        """A copy with some parameters changed, validated."""
        unknown = sorted(set(changes) - set(parameter_names()))
        if unknown:
            raise Valve2dError(
                f"unknown parameter '{unknown[0]}' (known: {', '.join(parameter_names())})"
            )
        coerced = {k: _coerce(k, v) for k, v in changes.items()}
        new = dataclasses.replace(self, **coerced)
        new.validate()
        return new

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def validate(self, origin: str = "parameters") -> None:
        """Raise Valve2dError naming the first parameter outside its physical range."""
        for name, (lo, hi, unit) in _RANGES.items():
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise Valve2dError(f"{origin}: {name} = {value!r} is not a finite number")
            if not (lo <= value <= hi):
                raise Valve2dError(
                    f"{origin}: {name} = {value:g} {unit} is outside its physical range "
                    f"[{lo:g}, {hi:g}] {unit}"
                )
        if self.J_s >= self.J_g:
            raise Valve2dError(
                f"{origin}: J_s = {self.J_s:g} kg m^2 must be smaller than J_g = {self.J_g:g} kg m^2"
            )
        if self.h0 >= 2 * self.r_d:
            raise Valve2dError(
                f"{origin}: h0 = {self.h0:g} m must be smaller than the hole diameter 2*r_d = {2 * self.r_d:g} m"
            )


# physical ranges: (low, high, unit); generous, but excluding the unphysical
_RANGES: dict[str, tuple[float, float, str]] = {
    "R": (1e-4, 0.1, "m"),
    "r_d": (1e-5, 0.02, "m"),
    "L_V": (1e-6, 0.1, "m"),
    "p_s": (1e4, 1e9, "Pa"),
    "beta": (1e-3, math.pi / 2 - 1e-3, "rad"),
    "h0": (1e-8, 0.02, "m"),
    "delta": (0.0, 1e-3, "m"),
    "N_0": (1, 10000, "steps"),
    "dtheta": (1e-5, 0.5, "rad"),
    "T_m": (1e-6, 100.0, "N m"),
    "Z": (1, 1000, "teeth"),
    "J_g": (1e-10, 1.0, "kg m^2"),
    "T": (1e-6, 1.0, "s"),
    "theta_v": (1e-6, 1.0, "rad"),
    "C_d": (0.05, 1.0, ""),
    "rho": (100.0, 5000.0, "kg/m^3"),
    "mu": (1e-5, 10.0, "Pa s"),
    "bulk_modulus": (1e5, 1e11, "Pa"),
    "m_s": (1e-5, 10.0, "kg"),
    "J_s": (1e-12, 1.0, "kg m^2"),
    "k_t": (1e-4, 1e6, "N m/rad"),
    "c_t": (0.0, 10.0, "N m s/rad"),
    "k_a": (0.0, 1e7, "N/m"),
    "b_x": (0.0, 1e6, "N s/m"),
    "B_r": (0.0, 10.0, "N m s/rad"),
    "B_s": (0.0, 10.0, "N m s/rad"),
}

_INTEGER = {"N_0", "Z"}


def parameter_names() -> list[str]:
    return [f.name for f in fields(ValveParameters)]


def _coerce(name: str, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise Valve2dError(f"parameter {name} = {value!r} is not a number")
    try:
        number = float(value)
    except ValueError:
        raise Valve2dError(f"parameter {name} = {value!r} is not a number") from None
    if not math.isfinite(number):
        raise Valve2dError(f"parameter {name} = {value!r} is not a finite number")
    if name in _INTEGER:
        if number != round(number):
            raise Valve2dError(f"parameter {name} = {value!r} must be an integer")
        return int(round(number))
    return number


PAPER = ValveParameters()
# Exactly as printed: Table 4's J_g = 1.5e-5, with B_r giving the same xi_m = 0.35.
PAPER_AS_PRINTED = ValveParameters(J_g=1.5e-5, B_r=8.13e-3)

PARAMETER_SETS: dict[str, ValveParameters] = {
    "paper": PAPER,
    "paper-as-printed": PAPER_AS_PRINTED,
}


def parameter_set(name: str) -> ValveParameters:
    try:
        return PARAMETER_SETS[name]
    except KeyError:
        raise Valve2dError(
            f"unknown parameter set '{name}' (known: {', '.join(PARAMETER_SETS)})"
        ) from None


def load_parameter_file(path: str | Path, base: ValveParameters = PAPER) -> ValveParameters:
    """Parameters from a TOML or JSON file of docs/physics.md names (a `params` table is
    also accepted); names it does not give keep their value in `base`."""
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise Valve2dError(f"{path}: cannot read parameter file ({exc.strerror})") from None
    try:
        if path.suffix.lower() == ".toml":
            data = tomllib.loads(text.decode())
        elif path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            raise Valve2dError(f"{path}: parameter file must be .toml or .json")
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise Valve2dError(f"{path}: not valid {path.suffix[1:].upper()}: {exc}") from None
    if isinstance(data, dict) and isinstance(data.get("params"), dict):
        data = data["params"]
    if not isinstance(data, dict):
        raise Valve2dError(f"{path}: expected a table of parameter names and values")
    try:
        return base.replace(**data)
    except Valve2dError as exc:
        raise Valve2dError(f"{path}: {exc}") from None


def parse_assignment(text: str) -> tuple[str, str]:
    """'name=value' -> (name, value) for --set."""
    if "=" not in text:
        raise Valve2dError(f"--set expects name=value, got '{text}'")
    name, value = text.split("=", 1)
    return name.strip(), value.strip()
